//! Training losses: the f64 references against finite differences, the GPU
//! kernels against the references.
mod common;
use glam::DVec3;
use st2dgs_vk::camera::Camera;
use st2dgs_vk::reference::loss as cpu;
use st2dgs_vk::rng::Pcg32;

fn check_fd(name: &str, analytic: &[f64], x: &[f64], mut f: impl FnMut(&[f64]) -> f64) {
    let mut probe = x.to_vec();
    let mut worst = (0.0, 0);
    for i in 0..x.len() {
        let h = 1e-6;
        probe[i] = x[i] + h;
        let up = f(&probe);
        probe[i] = x[i] - h;
        let down = f(&probe);
        probe[i] = x[i];
        let fd = (up - down) / (2.0 * h);
        let scale = analytic.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = (fd - analytic[i]).abs() / scale.max(1e-12);
        if err > worst.0 {
            worst = (err, i);
        }
    }
    assert!(
        worst.0 < 1e-5,
        "{name}[{}]: analytic {} (error {:.2e} of the largest)",
        worst.1,
        analytic[worst.1],
        worst.0
    );
}

fn camera(w: u32, h: u32) -> Camera {
    Camera::look_at(DVec3::new(0.0, -3.0, 0.5), DVec3::ZERO, DVec3::Z, w, h, 0.8)
}

#[test]
fn reference_gradients_match_finite_differences() {
    let (w, h) = (14usize, 12usize);
    let n = w * h;
    let mut rng = Pcg32::new(2);
    let mut rand =
        |k: usize, lo: f64, hi: f64| (0..k).map(|_| rng.range_f64(lo, hi)).collect::<Vec<f64>>();
    let (render, target) = (rand(3 * n, 0.0, 1.0), rand(3 * n, 0.0, 1.0));
    let (_, grad) = cpu::photometric(&render, &target, w, h, 0.2);
    check_fd("photometric", &grad, &render, |x| {
        cpu::photometric(x, &target, w, h, 0.2).0
    });
    let (alpha, mask) = (
        rand(n, 0.0, 1.0),
        rand(n, 0.0, 1.0)
            .iter()
            .map(|v| v.round())
            .collect::<Vec<f64>>(),
    );
    let (_, grad) = cpu::mask_loss(&alpha, &mask);
    check_fd("mask", &grad, &alpha, |a| cpu::mask_loss(a, &mask).0);
    let cam = camera(w as u32, h as u32);
    let normal = rand(3 * n, -1.0, 1.0);
    let depth = rand(n, 2.0, 3.0);
    let (_, v_normal, v_depth) = cpu::normal_consistency(&cam, &normal, &depth, &alpha);
    check_fd("normal consistency / normal", &v_normal, &normal, |x| {
        cpu::normal_consistency(&cam, x, &depth, &alpha).0
    });
    check_fd("normal consistency / depth", &v_depth, &depth, |d| {
        cpu::normal_consistency(&cam, &normal, d, &alpha).0
    });
}

#[test]
fn ssim_of_an_image_with_itself_is_one() {
    let (w, h) = (20usize, 16usize);
    let mut rng = Pcg32::new(5);
    let img: Vec<f64> = (0..3 * w * h).map(|_| rng.next_f64()).collect();
    let (loss, grad) = cpu::photometric(&img, &img, w, h, 1.0);
    assert!(loss.abs() < 1e-12, "1 - SSIM(x, x) = {loss}");
    assert!(grad.iter().all(|g| g.abs() < 1e-9));
}

use st2dgs_vk::gpu::{Buffer, Recorder};
use st2dgs_vk::loss::{slot, DepthSource, LossWeights, Losses};
use st2dgs_vk::splat::channel;

fn close(what: &str, got: &[f32], want: &[f64]) {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-30);
    for i in 0..want.len() {
        let err = (got[i] as f64 - want[i]).abs() / scale;
        assert!(
            err < 2e-4,
            "{what}[{i}]: GPU {} vs reference {} (error {err:.2e} of the largest)",
            got[i],
            want[i]
        );
    }
}

#[test]
fn gpu_losses_match_reference() {
    let ctx = common::context();
    let mut losses = Losses::new(&ctx).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    for (seed, (w, h), depth) in [
        (1, (40u32, 30u32), DepthSource::Median),
        (2, (67, 45), DepthSource::Expected),
        (3, (9, 5), DepthSource::Median), // smaller than a blur strip and its window
    ] {
        let n = (w * h) as usize;
        let cam = camera(w, h);
        let mut rng = Pcg32::new(seed);
        let mut maps: Vec<f32> = (0..channel::ALL * n).map(|_| rng.next_f32()).collect();
        for p in 0..n {
            maps[channel::ALPHA * n + p] = 0.2 + 0.8 * rng.next_f32();
            let d = 2.0 + rng.next_f32();
            maps[channel::MEDIAN_DEPTH * n + p] = d;
            maps[channel::DEPTH * n + p] = d * maps[channel::ALPHA * n + p];
            for c in 0..3 {
                maps[(channel::NORMAL + c) * n + p] = 2.0 * rng.next_f32() - 1.0;
            }
        }
        let target: Vec<f32> = (0..4 * n)
            .map(|i| {
                if i >= 3 * n {
                    (rng.next_f32() > 0.5) as u8 as f32
                } else {
                    rng.next_f32()
                }
            })
            .collect();
        let weights = LossWeights {
            ssim: 0.2,
            normal: 0.3,
            mask: 0.7,
            distortion: 5.0,
        };
        let maps_buf = Buffer::from_slice(&ctx, "maps", &maps).unwrap();
        let target_buf = Buffer::from_slice(&ctx, "target", &target).unwrap();
        let v_maps =
            Buffer::from_slice(&ctx, "v_maps", &vec![f32::NAN; channel::OUTPUTS * n]).unwrap();
        let loss = Buffer::from_slice(&ctx, "loss", &[0.0f32; slot::COUNT]).unwrap();
        losses
            .record(
                &mut rec,
                &cam,
                &maps_buf,
                &target_buf,
                weights,
                depth,
                &v_maps,
                &loss,
            )
            .unwrap();
        rec.submit().unwrap();
        let got = v_maps.download().unwrap();
        let got_loss = loss.download().unwrap();
        let wide = |c: usize, k: usize| {
            maps[c * n..(c + k) * n]
                .iter()
                .map(|&x| x as f64)
                .collect::<Vec<f64>>()
        };
        let tgt: Vec<f64> = target.iter().map(|&x| x as f64).collect();
        let (photo, v_rgb) =
            cpu::photometric(&wide(0, 3), &tgt[..3 * n], w as usize, h as usize, 0.2);
        close("dL/drgb", &got[..3 * n], &v_rgb);
        assert!(
            (got_loss[slot::PHOTOMETRIC] as f64 - photo).abs() < 1e-4 * photo,
            "photometric {} vs {photo}",
            got_loss[0]
        );
        let alpha = wide(channel::ALPHA, 1);
        let depth_plane: Vec<f64> = match depth {
            DepthSource::Median => wide(channel::MEDIAN_DEPTH, 1),
            DepthSource::Expected => (0..n)
                .map(|p| maps[channel::DEPTH * n + p] as f64 / alpha[p])
                .collect(),
        };
        let (normal, v_normal, v_depth) =
            cpu::normal_consistency(&cam, &wide(channel::NORMAL, 3), &depth_plane, &alpha);
        let scaled = |v: &[f64], k: f64| v.iter().map(|x| x * k).collect::<Vec<f64>>();
        close(
            "dL/dnormal",
            &got[channel::NORMAL * n..(channel::NORMAL + 3) * n],
            &scaled(&v_normal, 0.3),
        );
        assert!((got_loss[slot::NORMAL] as f64 - normal).abs() < 1e-4 * normal);
        let (mask, v_mask) = cpu::mask_loss(&alpha, &tgt[3 * n..]);
        assert!((got_loss[slot::MASK] as f64 - mask).abs() < 1e-4 * mask);
        let mut v_alpha = scaled(&v_mask, 0.7);
        let v_d = scaled(&v_depth, 0.3);
        match depth {
            DepthSource::Median => {
                close(
                    "dL/dmedian",
                    &got[channel::MEDIAN_DEPTH * n..(channel::MEDIAN_DEPTH + 1) * n],
                    &v_d,
                );
            }
            DepthSource::Expected => {
                let v_sum: Vec<f64> = (0..n).map(|p| v_d[p] / alpha[p]).collect();
                close(
                    "dL/d(sum w z)",
                    &got[channel::DEPTH * n..(channel::DEPTH + 1) * n],
                    &v_sum,
                );
                for p in 0..n {
                    v_alpha[p] -=
                        v_d[p] * maps[channel::DEPTH * n + p] as f64 / (alpha[p] * alpha[p]);
                }
            }
        }
        close(
            "dL/dalpha",
            &got[channel::ALPHA * n..(channel::ALPHA + 1) * n],
            &v_alpha,
        );
        let dist_mean = wide(channel::DISTORTION, 1).iter().sum::<f64>() / n as f64;
        assert!((got_loss[slot::DISTORTION] as f64 - dist_mean).abs() < 1e-4 * dist_mean);
        assert!(got[channel::DISTORTION * n..(channel::DISTORTION + 1) * n]
            .iter()
            .all(|&v| (v as f64 - 5.0 / n as f64).abs() < 1e-9));
    }
}
