//! The surfel rasterizer: the f64 reference against finite differences, the
//! GPU against the reference, metamorphic properties (lavapipe).
mod common;
use glam::DVec3;
use st2dgs_vk::camera::Camera;
use st2dgs_vk::gpu::{Buffer, Context, GpuError, Recorder};
use st2dgs_vk::reference::raster::{self as cpu, Cutoff, Params};
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::{
    channel, ColorModel, RandomSurfels, Rasterizer, RenderSettings, SurfelBuffers, Surfels,
    ALPHA_MIN, STATS_FLOATS,
};

fn camera(eye: [f64; 3], width: u32, height: u32) -> Camera {
    Camera::look_at(
        DVec3::from(eye),
        DVec3::ZERO,
        DVec3::new(0.0, 0.0, 1.0),
        width,
        height,
        0.9,
    )
}

fn settings() -> RenderSettings {
    RenderSettings {
        background: [0.2, 0.5, 0.9],
        sh_degree: 3,
    }
}

fn cotangent(rng: &mut Pcg32, pixels: usize) -> Vec<f64> {
    (0..channel::OUTPUTS * pixels)
        .map(|_| rng.range_f64(-1.0, 1.0))
        .collect()
}

fn loss(params: &Params, cam: &Camera, cot: &[f64]) -> f64 {
    let maps = cpu::forward(params, cam, &settings(), Cutoff::Smooth);
    cot.iter().zip(&maps.data).map(|(c, m)| c * m).sum()
}

#[test]
fn reference_backward_matches_finite_differences() {
    let mut rng = Pcg32::new(7);
    let spec = RandomSurfels {
        half_extent: 0.5,
        scale: (0.15, 0.45),
        opacity: (0.2, 0.8),
        sh_rest: 0.3,
        ..Default::default()
    };
    for (seed, eye, model) in [
        (1, [0.3, -3.0, 0.8], ColorModel::Sh),
        (2, [2.5, 1.5, -1.0], ColorModel::Sh),
        (3, [-1.0, 2.8, 0.4], ColorModel::Rgb),
    ] {
        let mut rng_s = Pcg32::new(seed);
        let spec = RandomSurfels {
            color_model: model,
            ..spec.clone()
        };
        let surfels = Surfels::random(&mut rng_s, 7, &spec);
        let cam = camera(eye, 20, 18);
        let params = Params::from_surfels(&surfels);
        let cot = cotangent(&mut rng, 20 * 18);
        let grads = cpu::backward(&params, &cam, &settings(), Cutoff::Smooth, &cot);
        let mut probe = params.clone();
        for (array, analytic) in grads.params.arrays() {
            let mut worst = (0.0, 0usize, 0.0, 0.0);
            for i in 0..analytic.len() {
                let x = probe
                    .arrays_mut()
                    .into_iter()
                    .find(|(n, _)| *n == array)
                    .unwrap()
                    .1[i];
                let h = 1e-6 * x.abs().max(1.0);
                let mut at = |v: f64| {
                    for (n, a) in probe.arrays_mut() {
                        if n == array {
                            a[i] = v;
                        }
                    }
                    loss(&probe, &cam, &cot)
                };
                let fd = (at(x + h) - at(x - h)) / (2.0 * h);
                at(x);
                let err = (fd - analytic[i]).abs() / (1.0 + analytic[i].abs());
                if err > worst.0 {
                    worst = (err, i, fd, analytic[i]);
                }
            }
            let scale = analytic.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            eprintln!(
                "seed {seed} {array}: max |grad| {scale:.3e}, worst error {:.2e}",
                worst.0
            );
            assert!(
                worst.0 < 1e-5,
                "seed {seed} {array}[{}]: finite difference {} vs analytic {} (error {:.2e})",
                worst.1,
                worst.2,
                worst.3,
                worst.0
            );
        }
    }
}

struct GpuResult {
    tiles_touched: Vec<u32>,
    maps: Vec<f32>,
    contributors: Vec<u32>,
    grads: Surfels,
    stats: Vec<f32>,
}

const POISON: u32 = 0x7fc0_0000; // NaN

/// Forward and backward on the GPU. Maps are poisoned first; gradients and
/// statistics start from `grad_offset` and `stats_offset`, so the test also
/// checks that the backward adds to them.
#[allow(clippy::too_many_arguments)]
fn gpu_run(
    ctx: &Context,
    raster: &mut Rasterizer,
    surfels: &Surfels,
    cam: &Camera,
    settings: &RenderSettings,
    cot: &[f64],
    grad_offset: &Surfels,
    stats_offset: &[f32],
) -> GpuResult {
    let params = SurfelBuffers::from_surfels(ctx, "surfels", surfels).unwrap();
    let grads = SurfelBuffers::from_surfels(ctx, "grads", grad_offset).unwrap();
    let stats = Buffer::from_slice(ctx, "stats", stats_offset).unwrap();
    let cot32: Vec<f32> = cot.iter().map(|&v| v as f32).collect();
    let v_maps = Buffer::from_slice(ctx, "v_maps", &cot32).unwrap();
    let mut rec = Recorder::new(ctx).unwrap();
    loop {
        grads.upload(grad_offset).unwrap();
        stats.upload(stats_offset).unwrap();
        raster
            .record_forward(&mut rec, &params.set(), cam, settings)
            .unwrap();
        rec.fill(raster.maps().unwrap(), POISON); // overwritten only by the forward below
        let forward = raster
            .record_forward(&mut rec, &params.set(), cam, settings)
            .unwrap();
        raster
            .record_backward(
                &mut rec,
                &forward,
                &params.set(),
                &v_maps,
                &grads.set(),
                &stats,
            )
            .unwrap();
        rec.submit().unwrap();
        if !raster.finish_frame().unwrap().overflowed {
            break;
        }
    }
    GpuResult {
        tiles_touched: raster
            .tiles_touched()
            .unwrap()
            .download_prefix(surfels.len())
            .unwrap(),
        maps: raster.maps().unwrap().download().unwrap(),
        contributors: raster.contributors().unwrap().download().unwrap(),
        grads: grads.download().unwrap(),
        stats: stats.download().unwrap(),
    }
}

/// A hard scene: random surfels plus ones edge-on to the camera, behind it,
/// much larger than the image, and large enough to cover many tiles.
fn hard_scene(seed: u64, n: usize, cam: &Camera) -> Surfels {
    let mut rng = Pcg32::new(seed);
    let spec = RandomSurfels {
        half_extent: 0.8,
        scale: (0.01, 0.3),
        opacity: (0.05, 0.99),
        ..Default::default()
    };
    let mut s = Surfels::random(&mut rng, n, &spec);
    let eye = cam.centre();
    // Edge-on: the normal (local z) perpendicular to the ray to the centre,
    // exactly and tilted by 1e-3 and 1e-2 radians.
    for i in 0..4 {
        let mean = DVec3::new(0.2 * i as f64 - 0.3, 0.1, 0.0);
        let ray = (mean - eye).normalize();
        let tilt = [0.0, 1e-3, 1e-2, -1e-2][i];
        let tangent = (ray.cross(DVec3::Z).normalize() + tilt * ray).normalize();
        // Quaternion rotating z onto `tangent` (a normal orthogonal to the ray).
        let axis = DVec3::Z.cross(tangent).normalize();
        let angle = DVec3::Z.dot(tangent).acos();
        let (sin, cos) = (0.5 * angle).sin_cos();
        let q = [cos, axis.x * sin, axis.y * sin, axis.z * sin].map(|v| v as f32);
        let colors: Vec<f32> = (0..48).map(|_| rng.next_f32() - 0.5).collect();
        s.push(mean.as_vec3().to_array(), q, [-2.0, -2.5], 1.5, &colors);
    }
    // Behind the camera.
    let behind = (eye + (eye - DVec3::ZERO).normalize()).as_vec3().to_array();
    s.push(behind, [1.0, 0.2, 0.1, 0.0], [0.0, 0.0], 2.0, &[0.3; 48]);
    // Much larger than the image, and a big one over many tiles.
    s.push(
        [0.0, 0.0, -0.4],
        [0.9, 0.1, 0.3, 0.2],
        [1.6, 1.2],
        -1.5,
        &[0.1; 48],
    );
    s.push(
        [0.1, -0.2, 0.2],
        [0.5, 0.5, 0.1, 0.7],
        [-0.7, -0.9],
        0.0,
        &[0.2; 48],
    );
    s
}

fn relative_range(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    (hi - lo).max(1e-6)
}

/// Compares GPU gradients with the reference: each element within 2e-3 of the
/// reference's magnitude, floored at the array's RMS gradient (f32 sums over
/// many pixels cancel, so tiny net gradients carry the error of large terms).
/// Measured over cotangent seeds 11-15: the worst element stays under 8e-4
/// in every array but the quaternions, where one surfel in a few scenes
/// reaches 1.1e-3 (f32 sums in a different order: the pair lists change it).
fn check_gradients(what: &str, gpu: &Surfels, offset: &Surfels, reference: &Params) {
    for (((name, got, _), (_, base, _)), (_, want)) in gpu
        .arrays()
        .into_iter()
        .zip(offset.arrays())
        .zip(reference.arrays())
    {
        let scale = (want.iter().map(|v| v * v).sum::<f64>() / want.len().max(1) as f64).sqrt();
        let mut worst = (0.0, 0usize);
        for i in 0..want.len() {
            let g = (got[i] - base[i]) as f64;
            let err = (g - want[i]).abs() / want[i].abs().max(scale).max(1e-12);
            if err.is_nan() || err > worst.0 {
                worst = (err, i);
            }
        }
        let i = worst.1;
        eprintln!("{what}: {name} worst relative error {:.2e}", worst.0);
        assert!(
            worst.0 <= 2e-3,
            "{what}: {name}[{i}] GPU {} vs reference {} (relative error {:.2e}, RMS {scale:.3e})",
            (got[i] - base[i]) as f64,
            want[i],
            worst.0
        );
    }
}

#[test]
fn gpu_matches_reference_on_random_scenes() {
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    // The pixels per invocation the device does not pick (GPUs 2, CPU drivers 16).
    let other_pixels = if ctx.info().is_gpu() { 16 } else { 2 };
    let mut other = Rasterizer::with_pixels(&ctx, other_pixels).unwrap();
    assert!(Rasterizer::with_pixels(&ctx, 3).is_err());
    let mut rng = Pcg32::new(11);
    let cases = [
        (21, 300, [0.5, -3.2, 1.0], 64, 48, ColorModel::Sh),
        (22, 300, [2.6, 1.8, 0.9], 160, 120, ColorModel::Sh),
        (23, 200, [-2.0, -2.0, -1.5], 100, 70, ColorModel::Rgb),
    ];
    for (seed, n, eye, w, h, model) in cases {
        let cam = camera(eye, w, h);
        let mut surfels = hard_scene(seed, n, &cam);
        if model == ColorModel::Rgb {
            let mut r = Pcg32::new(seed);
            surfels.colors = (0..3 * surfels.len()).map(|_| r.next_f32()).collect();
            surfels.color_model = ColorModel::Rgb;
        }
        let params = Params::from_surfels(&surfels);
        let reference = cpu::forward(&params, &cam, &settings(), Cutoff::Hard);
        let pixels = (w * h) as usize;
        let mut cot = cotangent(&mut rng, pixels);
        for (p, &band) in reference.band.iter().enumerate() {
            if band {
                for c in 0..channel::OUTPUTS {
                    cot[c * pixels + p] = 0.0;
                }
            }
        }
        let offset = Surfels::random(
            &mut rng,
            surfels.len(),
            &RandomSurfels {
                color_model: model,
                ..Default::default()
            },
        );
        let stats_offset: Vec<f32> = (0..STATS_FLOATS * surfels.len())
            .map(|i| {
                if i % 3 == 1 {
                    rng.below(5) as f32
                } else {
                    4.0 * rng.next_f32()
                }
            })
            .collect();
        let got = gpu_run(
            &ctx,
            &mut raster,
            &surfels,
            &cam,
            &settings(),
            &cot,
            &offset,
            &stats_offset,
        );
        let what = format!("scene {seed} ({w}x{h}, {n} surfels)");
        let bands = reference.band.iter().filter(|&&b| b).count();
        eprintln!("{what}: {bands} band pixels");
        assert!(bands < pixels / 10, "{what}: {bands} band pixels");
        for c in 0..channel::ALL {
            let want = reference.plane(c);
            let got_plane = &got.maps[c * pixels..(c + 1) * pixels];
            let tol = 1e-4 * relative_range(want);
            for p in (0..pixels).filter(|&p| !reference.band[p]) {
                let diff = (got_plane[p] as f64 - want[p]).abs();
                assert!(
                    diff <= tol,
                    "{what}: plane {c} pixel {p}: GPU {} vs reference {} (tolerance {tol:.2e})",
                    got_plane[p],
                    want[p]
                );
            }
        }
        for p in (0..pixels).filter(|&p| !reference.band[p]) {
            assert_eq!(
                got.contributors[p], reference.last_contributor[p],
                "{what}: last contributor of pixel {p}"
            );
            assert_eq!(
                got.contributors[pixels + p],
                reference.median_contributor[p],
                "{what}: median contributor of pixel {p}"
            );
        }
        let (projected, _) = cpu::project_all(&params, &cam, &settings());
        for (i, s) in projected.iter().enumerate() {
            let want = match s {
                None => 0,
                Some(s) if s.tiles_inner == s.tiles_outer => s.tiles.count(),
                Some(_) => continue, // f32 may round the box either way
            };
            assert_eq!(
                got.tiles_touched[i], want,
                "{what}: tiles touched by surfel {i}"
            );
        }
        let behind = surfels.len() - 3;
        assert!(
            projected[behind].is_none(),
            "{what}: the surfel behind the camera is culled"
        );
        let grads = cpu::backward(&params, &cam, &settings(), Cutoff::Hard, &cot);
        check_gradients(&what, &got.grads, &offset, &grads.params);
        let by_other = gpu_run(
            &ctx,
            &mut other,
            &surfels,
            &cam,
            &settings(),
            &cot,
            &offset,
            &stats_offset,
        );
        let what_other = format!("{what}, {other_pixels} pixels per invocation");
        check_gradients(&what_other, &by_other.grads, &offset, &grads.params);
        // Each pixel blends in the same order whatever pixels an invocation holds.
        assert!(
            by_other.maps == got.maps && by_other.contributors == got.contributors,
            "{what_other}: the forward differs"
        );
        for i in 0..surfels.len() {
            let s = &got.stats[3 * i..3 * i + 3];
            let base = &stats_offset[3 * i..3 * i + 3];
            let visible = grads.radius[i] > 0.0;
            let want_norm = grads.centre_ndc_norm[i];
            let tol = 1e-3 * want_norm + 1e-6;
            assert!(
                ((s[0] - base[0]) as f64 - want_norm).abs() <= tol.max(1e-4 * want_norm.max(1.0))
                    || !visible,
                "{what}: densification gradient of surfel {i}: {} vs {want_norm}",
                s[0] - base[0]
            );
            assert_eq!(
                s[1] - base[1],
                if visible { 1.0 } else { 0.0 },
                "{what}: visibility count of surfel {i}"
            );
            assert_eq!(
                s[2],
                base[2].max(grads.radius[i] as f32),
                "{what}: radius of surfel {i}"
            );
        }
    }
}

fn zeros_like(s: &Surfels) -> Surfels {
    let mut z = s.clone();
    for v in [
        &mut z.means,
        &mut z.quats,
        &mut z.log_scales,
        &mut z.opacity_logits,
        &mut z.colors,
    ] {
        v.iter_mut().for_each(|x| *x = 0.0);
    }
    z
}

fn run_plain(
    ctx: &Context,
    raster: &mut Rasterizer,
    s: &Surfels,
    cam: &Camera,
    cot: &[f64],
) -> GpuResult {
    let stats = vec![0.0; STATS_FLOATS * s.len()];
    gpu_run(
        ctx,
        raster,
        s,
        cam,
        &settings(),
        cot,
        &zeros_like(s),
        &stats,
    )
}

fn random_scene(seed: u64, n: usize) -> Surfels {
    let spec = RandomSurfels {
        half_extent: 0.8,
        scale: (0.02, 0.3),
        ..Default::default()
    };
    Surfels::random(&mut Pcg32::new(seed), n, &spec)
}

#[test]
fn zero_opacity_surfels_change_nothing() {
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let cam = camera([0.4, -3.0, 1.2], 80, 64);
    let base = random_scene(31, 200);
    let mut more = base.clone();
    let ghosts = random_scene(32, 60);
    for i in 0..ghosts.len() {
        let c = &ghosts.colors[48 * i..48 * i + 48];
        let m = &ghosts.means[3 * i..3 * i + 3];
        more.push(
            [m[0], m[1], m[2]],
            [1.0, 0.0, 0.0, 0.0],
            [-1.0, -1.0],
            -40.0,
            c,
        );
    }
    let cot = cotangent(&mut Pcg32::new(3), 80 * 64);
    let a = run_plain(&ctx, &mut raster, &base, &cam, &cot);
    let b = run_plain(&ctx, &mut raster, &more, &cam, &cot);
    assert_eq!(
        a.maps, b.maps,
        "maps change when invisible surfels are added"
    );
    let n = base.len();
    let head = b.grads.permuted(&(0..n).collect::<Vec<_>>());
    check_gradients(
        "with invisible surfels",
        &head,
        &zeros_like(&base),
        &Params::from_surfels(&a.grads),
    );
    let tail = b.grads.permuted(&(n..more.len()).collect::<Vec<_>>());
    for (name, v, _) in tail.arrays() {
        assert!(
            v.iter().all(|&x| x == 0.0),
            "invisible surfels got {name} gradients"
        );
    }
}

#[test]
fn surfel_order_does_not_matter() {
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let cam = camera([-2.5, 1.0, 1.5], 96, 80);
    let scene = random_scene(41, 300);
    let mut order: Vec<usize> = (0..scene.len()).collect();
    let mut rng = Pcg32::new(5);
    for i in (1..order.len()).rev() {
        order.swap(i, rng.below(i as u32 + 1) as usize);
    }
    let cot = cotangent(&mut rng, 96 * 80);
    let a = run_plain(&ctx, &mut raster, &scene, &cam, &cot);
    let b = run_plain(&ctx, &mut raster, &scene.permuted(&order), &cam, &cot);
    for (i, (x, y)) in a.maps.iter().zip(&b.maps).enumerate() {
        assert!(
            (x - y).abs() <= 1e-5 * x.abs().max(1.0),
            "map value {i}: {x} vs {y}"
        );
    }
    let expected = Params::from_surfels(&a.grads.permuted(&order));
    check_gradients("permuted", &b.grads, &zeros_like(&scene), &expected);
}

#[test]
fn empty_scene_is_background_and_runs_are_deterministic() {
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let cam = camera([0.0, -3.0, 0.0], 40, 24);
    let pixels = 40 * 24;
    let cot = cotangent(&mut Pcg32::new(1), pixels);
    let empty = run_plain(
        &ctx,
        &mut raster,
        &Surfels::empty(ColorModel::Sh),
        &cam,
        &cot,
    );
    for c in 0..channel::ALL {
        let want = match c {
            0..=2 => settings().background[c],
            channel::FINAL_T => 1.0,
            _ => 0.0,
        };
        assert!(
            empty.maps[c * pixels..(c + 1) * pixels]
                .iter()
                .all(|&v| v == want),
            "plane {c} of an empty scene"
        );
    }
    let scene = random_scene(51, 250);
    let a = run_plain(&ctx, &mut raster, &scene, &cam, &cot);
    let b = run_plain(&ctx, &mut raster, &scene, &cam, &cot);
    assert_eq!(a.maps, b.maps, "same inputs, different maps");
    assert_eq!(a.contributors, b.contributors);
}

#[test]
fn a_backward_takes_the_latest_forward_only() {
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let cam = camera([0.0, -2.5, 0.0], 32, 32);
    let scene = random_scene(5, 20);
    let surfels = SurfelBuffers::from_surfels(&ctx, "surfels", &scene).unwrap();
    let grads = SurfelBuffers::from_surfels(&ctx, "grads", &zeros_like(&scene)).unwrap();
    let v_maps = Buffer::<f32>::new(&ctx, "v_maps", channel::OUTPUTS * 32 * 32).unwrap();
    let stats = Buffer::<f32>::new(&ctx, "stats", STATS_FLOATS * scene.len()).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let first = raster
        .record_forward(&mut rec, &surfels.set(), &cam, &settings())
        .unwrap();
    let second = raster
        .record_forward(&mut rec, &surfels.set(), &cam, &settings())
        .unwrap();
    let stale = raster.record_backward(
        &mut rec,
        &first,
        &surfels.set(),
        &v_maps,
        &grads.set(),
        &stats,
    );
    assert!(
        matches!(stale, Err(GpuError::StaleRecord { .. })),
        "a replaced forward's backward was recorded"
    );
    raster
        .record_backward(
            &mut rec,
            &second,
            &surfels.set(),
            &v_maps,
            &grads.set(),
            &stats,
        )
        .unwrap();
    rec.submit().unwrap();
}

#[test]
fn pair_buffers_grow_when_a_frame_overflows() {
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let start = raster.pair_capacity();
    let cam = camera([0.0, -2.5, 0.0], 160, 120);
    // Large surfels near the centre: each touches most of the 80 tiles.
    let spec = RandomSurfels {
        half_extent: 0.2,
        scale: (0.6, 1.0),
        opacity: (0.01, 0.05),
        ..Default::default()
    };
    let scene = Surfels::random(&mut Pcg32::new(61), 1200, &spec);
    let surfels = SurfelBuffers::from_surfels(&ctx, "surfels", &scene).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    raster
        .record_forward(&mut rec, &surfels.set(), &cam, &settings())
        .unwrap();
    rec.submit().unwrap();
    let frame = raster.finish_frame().unwrap();
    assert!(
        frame.overflowed && frame.pairs as usize > start,
        "{frame:?}"
    );
    assert!(raster.pair_capacity() >= frame.pairs as usize);
    let maps = raster
        .render(&mut rec, &surfels.set(), &cam, &settings())
        .unwrap();
    let reference = cpu::forward(
        &Params::from_surfels(&scene),
        &cam,
        &settings(),
        Cutoff::Hard,
    );
    let pixels = 160 * 120;
    for c in 0..3 {
        let want = reference.plane(c);
        for p in (0..pixels).filter(|&p| !reference.band[p]) {
            assert!(
                (maps[c * pixels + p] as f64 - want[p]).abs() < 1e-4,
                "plane {c} pixel {p}"
            );
        }
    }
}

#[test]
fn tile_lists_past_the_loop_budget_are_an_error_not_a_cut_image() {
    let ctx = common::context();
    let Some(budget) = ctx.info().loop_budget() else {
        eprintln!("skipped: {} has no loop budget", ctx.info().name);
        return;
    };
    let cam = camera([0.0, -3.0, 0.0], 16, 16);
    let spec = RandomSurfels {
        half_extent: 0.01,
        scale: (0.01, 0.02),
        // Faint (just above the 1/255 that reaches nothing): the list is long.
        opacity: (0.005, 0.01),
        ..Default::default()
    };
    let scene = Surfels::random(&mut Pcg32::new(3), budget as usize, &spec);
    let surfels = SurfelBuffers::from_surfels(&ctx, "surfels", &scene).unwrap();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let err = raster
        .render(&mut rec, &surfels.set(), &cam, &settings())
        .unwrap_err();
    assert!(err.to_string().contains("stops shader loops"), "{err}");
}

#[test]
fn tile_lists_hold_every_pixel_a_surfel_reaches() {
    // A surfel is listed in the tiles its footprint reaches within its box:
    // the 3-sigma box per axis (narrower than 2DGS's square for elongated
    // surfels), shrunk for faint surfels to where alpha can reach ALPHA_MIN.
    // Every pixel within the cutoff (3-sigma on the surfel or the low-pass
    // radius) where alpha >= ALPHA_MIN must lie in a listed tile, but for the
    // box's last pixel column and row, which 2DGS's rounding leaves out.
    let (w, h) = (160u32, 120u32);
    let (mut narrower, mut cut, mut shrunk) = (0, 0, 0);
    for (seed, eye) in [(31, [0.5, -3.2, 1.0]), (32, [2.6, 1.8, 0.9])] {
        let cam = camera(eye, w, h);
        let mut surfels = hard_scene(seed, 300, &cam);
        // Faint ones down to the limit (opacity 1/255 reaches nothing).
        let mut rng = Pcg32::new(seed + 100);
        for i in 0..surfels.len() {
            if i % 3 == 0 {
                let opacity = (1.0 / 255.0) * (1.0 + 40.0 * rng.next_f32());
                surfels.opacity_logits[i] = (opacity / (1.0 - opacity)).ln();
            }
        }
        let params = Params::from_surfels(&surfels);
        let (projected, _) = cpu::project_all(&params, &cam, &settings());
        let area = |r: [u32; 4]| (r[2] - r[0]) * (r[3] - r[1]);
        for s in projected.iter().flatten() {
            let r = glam::DVec2::splat(s.radius);
            narrower +=
                (area(s.rect) < area(cpu::tile_box(s.centre - r, s.centre + r, (10, 8)))) as usize;
            cut += (s.tiles.count() < area(s.rect)) as usize;
            let [tu, tv, tw] = s.t;
            for py in 0..h {
                for px in 0..w {
                    let pix = glam::DVec2::new(px as f64, py as f64);
                    let p = (pix.x * tw - tu).cross(pix.y * tw - tv);
                    if p.z == 0.0 {
                        continue;
                    }
                    let rho3d = (p.x / p.z).powi(2) + (p.y / p.z).powi(2);
                    let rho2d = 2.0 * (s.centre - pix).length_squared();
                    let rho = rho3d.min(rho2d);
                    let alpha = s.opacity * (-0.5 * rho).exp();
                    if rho > 9.0 * (1.0 - 1e-6) || alpha < ALPHA_MIN * (1.0 + 1e-6) {
                        continue;
                    }
                    if pix.x > s.box_hi.x - 1.0 || pix.y > s.box_hi.y - 1.0 {
                        continue;
                    }
                    let tile = (px / 16, py / 16);
                    assert!(
                        s.tiles.contains(tile),
                        "pixel ({px}, {py}) is reached (alpha {alpha:.2e}, rho {rho:.3}) by a \
                         surfel centred at {:?} but its tile {tile:?} is not listed: {:?}",
                        s.centre,
                        s.tiles
                    );
                }
            }
        }
        // Faint surfels' lists shrink, opaque ones' never grow.
        let mut opaque = params.clone();
        opaque.opacity_logits.iter_mut().for_each(|o| *o = 10.0);
        let (full, _) = cpu::project_all(&opaque, &cam, &settings());
        for (s, f) in projected.iter().zip(&full) {
            match (s, f) {
                (Some(s), Some(f)) => {
                    let (n, m) = (s.tiles.count(), f.tiles.count());
                    assert!(n <= m, "{:?} has more tiles than {:?}", s.tiles, f.tiles);
                    shrunk += (n < m) as usize;
                }
                (Some(_), None) => panic!("a surfel shown when faint is culled when opaque"),
                _ => {}
            }
        }
    }
    assert!(
        narrower > 20,
        "only {narrower} rectangles are narrower than the square"
    );
    assert!(
        cut > 20,
        "only {cut} footprints list fewer tiles than their rectangle"
    );
    assert!(shrunk > 20, "only {shrunk} faint surfels' lists shrank");
}

#[test]
fn long_tile_lists_backpropagate_to_their_last_entry() {
    // One tile whose list is thousands of faint surfels, so every pixel's
    // replay starts deep in the list. Lavapipe stops a shader's loops after
    // 65,535 iterations in all, so a loop per pixel inside the replay (16
    // pixels per invocation there) would cut it short. With a cotangent of 1
    // on the red channel only, the red gradients sum to the blend weights
    // over all pixels and surfels, which is the alpha map's sum.
    let ctx = common::context();
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let cam = camera([0.0, -3.0, 0.0], 16, 16);
    let spec = RandomSurfels {
        half_extent: 1.2,
        scale: (0.02, 0.06),
        opacity: (0.01, 0.03),
        color_model: ColorModel::Rgb,
        ..Default::default()
    };
    let mut surfels = Surfels::random(&mut Pcg32::new(5), 4_000, &spec);
    surfels.colors.iter_mut().for_each(|c| *c = 0.5);
    let pixels = 16 * 16;
    let mut cot = vec![0.0; channel::OUTPUTS * pixels];
    cot[channel::RED * pixels..(channel::RED + 1) * pixels].fill(1.0);
    let zeros = zeros_like(&surfels);
    let got = gpu_run(
        &ctx,
        &mut raster,
        &surfels,
        &cam,
        &settings(),
        &cot,
        &zeros,
        &vec![0.0; STATS_FLOATS * surfels.len()],
    );
    let deep = got.contributors[..pixels]
        .iter()
        .filter(|&&last| last > 3_000)
        .count();
    assert!(deep >= pixels / 4, "{deep} pixels end past entry 3,000");
    let alpha: f64 = got.maps[channel::ALPHA * pixels..(channel::ALPHA + 1) * pixels]
        .iter()
        .map(|&a| a as f64)
        .sum();
    let red: f64 = got.grads.colors.iter().step_by(3).map(|&g| g as f64).sum();
    assert!(
        (red - alpha).abs() <= 1e-3 * alpha,
        "red gradients sum to {red}, the alpha map to {alpha}"
    );
}
