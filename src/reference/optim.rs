//! CPU oracle of the fused Adam step.

/// One Adam step (PyTorch's formulation) on f64 arrays; returns nothing,
/// updates params/m1/m2 in place and zeroes grads. Items whose mask is false
/// are untouched.
#[allow(clippy::too_many_arguments)]
pub fn adam_step(
    params: &mut [f64],
    grads: &mut [f64],
    m1: &mut [f64],
    m2: &mut [f64],
    step: u64,
    lr: impl Fn(usize) -> f64,
    (beta1, beta2, epsilon): (f64, f64, f64),
    visible: impl Fn(usize) -> bool,
) {
    let t = step as i32;
    for i in 0..params.len() {
        if !visible(i) {
            continue;
        }
        let g = grads[i];
        m1[i] = beta1 * m1[i] + (1.0 - beta1) * g;
        m2[i] = beta2 * m2[i] + (1.0 - beta2) * g * g;
        let mhat = m1[i] / (1.0 - beta1.powi(t));
        let vhat = m2[i] / (1.0 - beta2.powi(t));
        params[i] -= lr(i) * mhat / (vhat.sqrt() + epsilon);
        grads[i] = 0.0;
    }
}
