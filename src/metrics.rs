//! Image metrics for evaluation: PSNR and SSIM (11x11 Gaussian window,
//! sigma 1.5, zero padding, as 3DGS and the losses), on RGB planes.
use crate::reference::loss::blur;

/// Mean squared error over the RGB planes (3 x pixels, planar).
pub fn mse(a: &[f32], b: &[f32], pixels: usize) -> f64 {
    crate::train::rgb_mse(a, b, pixels)
}

pub fn psnr(a: &[f32], b: &[f32], pixels: usize) -> f64 {
    crate::train::psnr(mse(a, b, pixels))
}

/// Mean SSIM over the three planes of two planar RGB images.
pub fn ssim(a: &[f32], b: &[f32], width: usize, height: usize) -> f64 {
    const C1: f64 = 0.01 * 0.01;
    const C2: f64 = 0.03 * 0.03;
    let n = width * height;
    let mut total = 0.0;
    for c in 0..3 {
        let x: Vec<f64> = a[c * n..(c + 1) * n].iter().map(|&v| v as f64).collect();
        let y: Vec<f64> = b[c * n..(c + 1) * n].iter().map(|&v| v as f64).collect();
        let prod = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(u, v)| u * v).collect::<Vec<_>>();
        let (mx, my) = (blur(&x, width, height), blur(&y, width, height));
        let (exx, eyy, exy) = (
            blur(&prod(&x, &x), width, height),
            blur(&prod(&y, &y), width, height),
            blur(&prod(&x, &y), width, height),
        );
        for i in 0..n {
            let (vx, vy, cxy) = (
                exx[i] - mx[i] * mx[i],
                eyy[i] - my[i] * my[i],
                exy[i] - mx[i] * my[i],
            );
            total += (2.0 * mx[i] * my[i] + C1) * (2.0 * cxy + C2)
                / ((mx[i] * mx[i] + my[i] * my[i] + C1) * (vx + vy + C2));
        }
    }
    total / (3 * n) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssim_is_one_for_equal_images_and_drops_with_noise() {
        let (w, h) = (24, 20);
        let mut rng = crate::rng::Pcg32::new(3);
        // A smooth image: noise of a similar variance halves the structure term.
        let a: Vec<f32> = (0..3 * w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, ((i / w) % h) as f32);
                0.5 + 0.2 * (x / 3.0).sin() * (y / 4.0).cos()
            })
            .collect();
        assert!((ssim(&a, &a, w, h) - 1.0).abs() < 1e-12);
        let b: Vec<f32> = a.iter().map(|v| v + 0.2 * (rng.next_f32() - 0.5)).collect();
        let s = ssim(&a, &b, w, h);
        assert!(s < 0.9 && s > 0.2, "{s}");
        assert!(psnr(&a, &b, w * h) > 20.0);
    }
}
