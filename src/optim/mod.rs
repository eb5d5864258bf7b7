//! Optimisation: the fused Adam kernel and learning-rate schedules.
mod adam;

pub use adam::{Adam, AdamGroup, AdamPush, AdamSettings, ParamGroup};

/// Log-linear interpolation from `start` to `end` over `steps` (docs/method.md §2:
/// position, grid and MLP learning rates), constant `end` afterwards.
pub fn log_linear(start: f64, end: f64, step: u64, steps: u64) -> f64 {
    if steps == 0 || start <= 0.0 || end <= 0.0 {
        return end.max(0.0);
    }
    let t = (step as f64 / steps as f64).clamp(0.0, 1.0);
    (start.ln() * (1.0 - t) + end.ln() * t).exp()
}
