//! Densification on the GPU keeps every parameter and optimiser array in step.
mod common;
use st2dgs_vk::gpu::Recorder;
use st2dgs_vk::splat::{ColorModel, SurfelBuffers, Surfels};
use st2dgs_vk::train::{Densifier, DensifySettings, SurfelArrays, SurfelState};

fn logit(p: f32) -> f32 {
    (p / (1.0 - p)).ln()
}

#[test]
fn clones_splits_and_prunes_known_surfels() {
    let ctx = common::context();
    let extent = 2.0f32;
    let mut s = Surfels::empty(ColorModel::Sh);
    let quat = [0.9f32, 0.1, -0.3, 0.2];
    // (log scale, opacity, mean grad, screen radius): what each surfel tests.
    let cases = [
        ((0.01f32).ln(), 0.5, 1e-3, 3.0),  // 0 clone (small, high gradient)
        ((0.05f32).ln(), 0.5, 1e-3, 3.0),  // 1 split (large, high gradient)
        ((0.01f32).ln(), 0.01, 1e-3, 3.0), // 2 pruned: transparent
        ((0.05f32).ln(), 0.5, 1e-5, 3.0),  // 3 kept
        ((0.5f32).ln(), 0.5, 1e-5, 3.0),   // 4 pruned: larger than 0.1 extent
        ((0.05f32).ln(), 0.5, 1e-5, 50.0), // 5 pruned on screen size when enabled
    ];
    for (i, &(ls, o, _, _)) in cases.iter().enumerate() {
        let colors: Vec<f32> = (0..48).map(|k| (i * 100 + k) as f32).collect();
        s.push(
            [i as f32, 0.5, -0.25],
            quat,
            [ls, ls - 0.1],
            logit(o),
            &colors,
        );
    }
    let params = SurfelBuffers::from_surfels(&ctx, "surfels", &s).unwrap();
    // Known Adam steps, moments and statistics.
    let state = SurfelState::with_params(&ctx, params, &SurfelArrays::from_array([7; 5])).unwrap();
    for (k, g) in state.adam().iter().enumerate() {
        let len = g.m1.len();
        g.m1.upload(
            &(0..len)
                .map(|j| (k * 1000 + j) as f32 + 0.5)
                .collect::<Vec<_>>(),
        )
        .unwrap();
        g.m2.upload(
            &(0..len)
                .map(|j| (k * 1000 + j) as f32 + 0.25)
                .collect::<Vec<_>>(),
        )
        .unwrap();
    }
    let stats: Vec<f32> = cases
        .iter()
        .flat_map(|&(_, _, g, r)| [2.0 * g, 2.0, r])
        .collect();
    state.stats().upload(&stats).unwrap();
    let mut densifier = Densifier::new(&ctx).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let settings = DensifySettings::new(2e-4, 0.0);
    let next = densifier
        .densify(&mut rec, &state, extent, &settings, true, 9, 0)
        .unwrap();
    // 0 → copy + clone, 1 → two children, 3 → copy.
    assert_eq!(next.count(), 5);
    let got = next.params().download().unwrap();
    let sources = [0usize, 0, 1, 1, 3];
    let kinds = [0, 1, 2, 3, 0];
    let per = [3usize, 4, 2, 1, 48];
    let old_arrays = s.arrays();
    for (slot, (&src, &kind)) in sources.iter().zip(&kinds).enumerate() {
        for (a, ((name, new, _), (_, old, _))) in
            got.arrays().into_iter().zip(old_arrays).enumerate()
        {
            let want = &old[src * per[a]..(src + 1) * per[a]];
            let have = &new[slot * per[a]..(slot + 1) * per[a]];
            let moved = kind >= 2 && (name == "means" || name == "log_scales");
            if !moved {
                assert_eq!(have, want, "slot {slot} {name}");
            }
        }
        if kind >= 2 {
            let ls = &got.log_scales[2 * slot..2 * slot + 2];
            for (k, l) in ls.iter().enumerate() {
                assert!((l - (s.log_scales[2 * src + k] - 1.6f32.ln())).abs() < 1e-6);
            }
            // The child moved within the parent's tangent plane.
            let q = glam::Quat::from_xyzw(quat[1], quat[2], quat[3], quat[0]).normalize();
            let normal = q * glam::Vec3::Z;
            let d = glam::Vec3::from_slice(&got.means[3 * slot..3 * slot + 3])
                - glam::Vec3::from_slice(&s.means[3 * src..3 * src + 3]);
            assert!(
                d.dot(normal).abs() < 1e-5 && d.length() > 0.0 && d.length() < 0.3,
                "split offset {d:?}"
            );
        }
    }
    for (k, g) in next.adam().iter().enumerate() {
        assert_eq!(g.step, 7, "Adam steps carry over");
        let (m1, m2) = (g.m1.download().unwrap(), g.m2.download().unwrap());
        for (slot, (&src, &kind)) in sources.iter().zip(&kinds).enumerate() {
            for j in 0..per[k] {
                let (w1, w2) = if kind == 0 {
                    (
                        (k * 1000 + src * per[k] + j) as f32 + 0.5,
                        (k * 1000 + src * per[k] + j) as f32 + 0.25,
                    )
                } else {
                    (0.0, 0.0)
                };
                assert_eq!(
                    (m1[slot * per[k] + j], m2[slot * per[k] + j]),
                    (w1, w2),
                    "moments of group {k}, slot {slot}"
                );
            }
        }
    }
    assert!(next.stats().download().unwrap().iter().all(|&v| v == 0.0));
    assert!(next
        .grads()
        .download()
        .unwrap()
        .arrays()
        .iter()
        .all(|(_, v, _)| v.iter().all(|&x| x == 0.0)));

    // Without screen pruning the screen-big surfel stays.
    let again = SurfelState::new(&ctx, &s).unwrap();
    again.stats().upload(&stats).unwrap();
    let next = densifier
        .densify(&mut rec, &again, extent, &settings, false, 9, 0)
        .unwrap();
    assert_eq!(next.count(), 6);
    // Opacity reset caps opacities at 0.01 and zeroes their moments.
    densifier
        .record_opacity_reset(&mut rec, &next, 0.01)
        .unwrap();
    rec.submit().unwrap();
    let o = next.params().opacity_logits.download().unwrap();
    assert!(o.iter().all(|&l| l <= logit(0.01) + 1e-6));
}

#[test]
fn a_surfel_limit_keeps_the_largest_gradients() {
    let ctx = common::context();
    // 20 small surfels, all clone candidates, surfel i with mean gradient (i + 1) mNDC.
    let mut s = Surfels::empty(ColorModel::Sh);
    for i in 0..20 {
        let colors: Vec<f32> = (0..48).map(|k| (i * 100 + k) as f32).collect();
        let ls = (0.01f32).ln();
        s.push(
            [i as f32, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
            [ls, ls],
            logit(0.5),
            &colors,
        );
    }
    let stats: Vec<f32> = (0..20)
        .flat_map(|i| [(i + 1) as f32 * 1e-3, 1.0, 1.0])
        .collect();
    let mut densifier = Densifier::new(&ctx).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let settings = DensifySettings::new(2e-4, 0.0);
    let run = |densifier: &mut Densifier, rec: &mut Recorder, max_count: usize| {
        let state = SurfelState::new(&ctx, &s).unwrap();
        state.stats().upload(&stats).unwrap();
        densifier
            .densify(rec, &state, 2.0, &settings, false, 1, max_count)
            .unwrap()
            .params()
            .download()
            .unwrap()
    };
    assert_eq!(
        run(&mut densifier, &mut rec, 0).len(),
        40,
        "no limit: every surfel clones"
    );
    let capped = run(&mut densifier, &mut rec, 30);
    assert_eq!(capped.len(), 30);
    // Each slot's source, read from its colours: every surfel, and the 10 largest gradients again.
    let mut sources: Vec<usize> = (0..30)
        .map(|k| capped.colors[48 * k] as usize / 100)
        .collect();
    sources.sort();
    let mut want: Vec<usize> = (0..20).chain(10..20).collect();
    want.sort();
    assert_eq!(sources, want);
    // A limit below what pruning alone leaves: nothing grows, nothing is lost.
    assert_eq!(run(&mut densifier, &mut rec, 5).len(), 20);
}
