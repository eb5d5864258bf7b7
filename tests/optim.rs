//! The fused Adam kernel against the CPU reference over ten steps.
mod common;
use st2dgs_vk::gpu::{Buffer, Recorder};
use st2dgs_vk::optim::{log_linear, Adam, AdamGroup, AdamSettings, ParamGroup};
use st2dgs_vk::reference::optim::adam_step;
use st2dgs_vk::rng::Pcg32;

#[test]
fn adam_matches_cpu_over_ten_steps_with_two_rates_and_a_mask() {
    let ctx = common::context();
    let mut rng = Pcg32::new(4);
    let (items, per) = (300usize, 48usize);
    let n = items * per;
    let mut params: Vec<f64> = (0..n)
        .map(|_| rng.range_f64(-1.0, 1.0) as f32 as f64)
        .collect();
    let mask: Vec<u32> = (0..items).map(|i| (i % 3 != 0) as u32).collect();
    let gpu_params = Buffer::from_slice(
        &ctx,
        "params",
        &params.iter().map(|&x| x as f32).collect::<Vec<_>>(),
    )
    .unwrap();
    let gpu_grads = Buffer::<f32>::new(&ctx, "grads", n).unwrap();
    let gpu_mask = Buffer::from_slice(&ctx, "mask", &mask).unwrap();
    let mut state = AdamGroup::new(&ctx, "test", n).unwrap();
    let adam = Adam::new(&ctx, AdamSettings::default()).unwrap();
    let (mut m1, mut m2) = (vec![0.0; n], vec![0.0; n]);
    let mut rec = Recorder::new(&ctx).unwrap();
    let s = AdamSettings::default();
    for step in 1..=10u64 {
        let grads: Vec<f32> = (0..n).map(|_| rng.range_f64(-2.0, 2.0) as f32).collect();
        gpu_grads.upload(&grads).unwrap();
        let (lr_dc, lr_rest) = (log_linear(1e-2, 1e-4, step, 10), 5e-4);
        adam.record(
            &mut rec,
            &mut [ParamGroup {
                params: &gpu_params,
                grads: &gpu_grads,
                state: &mut state,
                per_item: per as u32,
                first_count: 3,
                lr_first: lr_dc,
                lr_rest,
                mask: Some(&gpu_mask),
            }],
        )
        .unwrap();
        rec.submit().unwrap();
        let mut g64: Vec<f64> = grads.iter().map(|&x| x as f64).collect();
        adam_step(
            &mut params,
            &mut g64,
            &mut m1,
            &mut m2,
            step,
            |i| {
                if i % per < 3 {
                    lr_dc as f32 as f64
                } else {
                    lr_rest as f32 as f64
                }
            },
            (s.beta1, s.beta2, s.epsilon),
            |i| mask[i / per] != 0,
        );
        let got = gpu_params.download().unwrap();
        for i in 0..n {
            assert!(
                (got[i] as f64 - params[i]).abs() <= 1e-5 * (1.0 + params[i].abs()),
                "step {step} param {i}: {} vs {}",
                got[i],
                params[i]
            );
        }
        let left = gpu_grads.download().unwrap();
        for i in 0..n {
            let want = if mask[i / per] != 0 { 0.0 } else { grads[i] };
            assert_eq!(left[i], want, "step {step}: gradient {i} after the update");
        }
    }
    assert_eq!(state.step, 10);
}

#[test]
fn log_linear_schedule_ends_where_it_should() {
    assert!((log_linear(1.6e-4, 1.6e-6, 0, 100) - 1.6e-4).abs() < 1e-12);
    assert!((log_linear(1.6e-4, 1.6e-6, 50, 100) - 1.6e-5).abs() < 1e-12);
    assert!((log_linear(1.6e-4, 1.6e-6, 200, 100) - 1.6e-6).abs() < 1e-14);
}
