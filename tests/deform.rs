//! The deformation field: the f64 reference against finite differences, the
//! GPU against the reference, and a fitting test (lavapipe).
mod common;
use st2dgs_vk::deform::{
    init_params, FieldConfig, OpacityMode, MAX_WIDTH, MLP_CHUNKS, MLP_CHUNK_FLOATS,
};
use st2dgs_vk::reference::deform::{self as cpu, Geometry};
use st2dgs_vk::rng::Pcg32;

fn small_config(mode: OpacityMode) -> FieldConfig {
    FieldConfig {
        channels: 3,
        spatial_resolution: 5,
        multires: vec![1, 2],
        time_resolution: 4,
        width: 6,
        opacity_mode: mode,
        aabb: ([-1.0, -0.5, -1.0], [1.0, 1.5, 0.5]),
    }
}

fn random_geometry(rng: &mut Pcg32, n: usize, spread: f64) -> Geometry {
    let mut g = Geometry::zeros(n);
    for v in g.means.iter_mut() {
        *v = rng.range_f64(-spread, spread);
    }
    for v in g.quats.iter_mut().chain(g.log_scales.iter_mut()) {
        *v = rng.range_f64(-1.0, 1.0);
    }
    for v in g.opacity_logits.iter_mut() {
        *v = rng.range_f64(-2.0, 2.0);
    }
    g
}

/// Random planes (not the init's ones, so every term has a gradient) and MLP.
fn random_params(config: &FieldConfig, rng: &mut Pcg32) -> (Vec<f64>, Vec<f64>) {
    let (planes, mlp) = init_params(config, rng);
    let planes = planes.iter().map(|_| rng.range_f64(0.3, 1.5)).collect();
    let mlp = mlp
        .iter()
        .map(|&v| v as f64 + rng.range_f64(-0.3, 0.3))
        .collect();
    (planes, mlp)
}

fn dot(a: &Geometry, b: &Geometry) -> f64 {
    let pairs = [
        (&a.means, &b.means),
        (&a.quats, &b.quats),
        (&a.log_scales, &b.log_scales),
        (&a.opacity_logits, &b.opacity_logits),
    ];
    pairs
        .iter()
        .map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| p * q).sum::<f64>())
        .sum()
}

fn check_fd(name: &str, analytic: &[f64], mut loss_at: impl FnMut(usize, f64) -> f64, x: &[f64]) {
    let mut worst = (0.0, 0);
    for i in 0..analytic.len() {
        let h = 1e-6 * x[i].abs().max(1.0);
        let fd = (loss_at(i, x[i] + h) - loss_at(i, x[i] - h)) / (2.0 * h);
        loss_at(i, x[i]);
        let err = (fd - analytic[i]).abs() / (1.0 + analytic[i].abs());
        if err > worst.0 {
            worst = (err, i);
        }
    }
    assert!(
        worst.0 < 1e-5,
        "{name}[{}]: analytic {} (error {:.2e})",
        worst.1,
        analytic[worst.1],
        worst.0
    );
}

/// Feature width and MLP width both at MAX_WIDTH.
fn widest_config() -> FieldConfig {
    FieldConfig {
        channels: 32,
        multires: vec![1, 2, 3, 4],
        width: MAX_WIDTH,
        ..small_config(OpacityMode::Composition)
    }
}

#[test]
fn the_widest_field_validate_admits_fits_the_kernels() {
    // The MLP must fit the uniform blocks the kernels read it from.
    let widest = widest_config();
    assert_eq!(widest.feature_width(), MAX_WIDTH as usize);
    widest.validate().unwrap();
    assert!(widest.mlp_layout().len <= MLP_CHUNKS * MLP_CHUNK_FLOATS);
    let wider = FieldConfig {
        width: MAX_WIDTH + 4,
        ..widest
    };
    assert!(wider.validate().is_err());
}

#[test]
fn reference_backward_matches_finite_differences() {
    for mode in [
        OpacityMode::None,
        OpacityMode::Addition,
        OpacityMode::Multiplication,
        OpacityMode::Composition,
    ] {
        let mut rng = Pcg32::new(mode as u64 + 1);
        let config = small_config(mode);
        let (planes, mlp) = random_params(&config, &mut rng);
        // Means inside and outside the box (border-clamped there).
        let g = random_geometry(&mut rng, 6, 1.3);
        for t in [0.0, 0.37, 1.0] {
            let v = random_geometry(&mut rng, 6, 1.0);
            let grads = cpu::backward(&config, &planes, &mlp, &g, t, &v);
            let loss = |planes: &[f64], mlp: &[f64], g: &Geometry| {
                dot(&cpu::forward(&config, planes, mlp, g, t), &v)
            };
            let mut p = planes.clone();
            check_fd(
                "planes",
                &grads.planes,
                |i, x| {
                    p[i] = x;
                    loss(&p, &mlp, &g)
                },
                &planes,
            );
            let mut m = mlp.clone();
            check_fd(
                "mlp",
                &grads.mlp,
                |i, x| {
                    m[i] = x;
                    loss(&planes, &m, &g)
                },
                &mlp,
            );
            let mut gg = g.clone();
            check_fd(
                "means",
                &grads.geometry.means,
                |i, x| {
                    gg.means[i] = x;
                    loss(&planes, &mlp, &gg)
                },
                &g.means,
            );
            check_fd(
                "quats",
                &grads.geometry.quats,
                |i, x| {
                    gg.quats[i] = x;
                    loss(&planes, &mlp, &gg)
                },
                &g.quats,
            );
            check_fd(
                "log_scales",
                &grads.geometry.log_scales,
                |i, x| {
                    gg.log_scales[i] = x;
                    loss(&planes, &mlp, &gg)
                },
                &g.log_scales,
            );
            check_fd(
                "opacity_logits",
                &grads.geometry.opacity_logits,
                |i, x| {
                    gg.opacity_logits[i] = x;
                    loss(&planes, &mlp, &gg)
                },
                &g.opacity_logits,
            );
        }
    }
}

#[test]
fn reference_regulariser_matches_finite_differences() {
    let config = small_config(OpacityMode::Composition);
    let mut rng = Pcg32::new(9);
    let (planes, _) = random_params(&config, &mut rng);
    let weights = [1e-1, 1e-2, 1e-1];
    let (_, grad) = cpu::regularise(&config, &planes, weights);
    let mut p = planes.clone();
    check_fd(
        "regulariser",
        &grad,
        |i, x| {
            p[i] = x;
            cpu::regularise(&config, &p, weights).0
        },
        &planes,
    );
    // At initialisation the time planes are one: no L1 and no smoothness there.
    let (init, _) = init_params(&config, &mut rng);
    let init: Vec<f64> = init.iter().map(|&v| v as f64).collect();
    let (loss, _) = cpu::regularise(&config, &init, [0.0, 1.0, 1.0]);
    assert_eq!(loss, 0.0);
}

use st2dgs_vk::deform::{Field, FieldBuffers, RegulariserWeights};
use st2dgs_vk::gpu::{Buffer, Context, Recorder};
use st2dgs_vk::splat::{ColorModel, SurfelBuffers, Surfels};

fn to_surfels(g: &Geometry) -> Surfels {
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    Surfels {
        means: f(&g.means),
        quats: f(&g.quats),
        log_scales: f(&g.log_scales),
        opacity_logits: f(&g.opacity_logits),
        colors: vec![0.5; 3 * g.len()],
        color_model: ColorModel::Rgb,
    }
}

fn geometry_of(s: &Surfels) -> Geometry {
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    Geometry {
        means: f(&s.means),
        quats: f(&s.quats),
        log_scales: f(&s.log_scales),
        opacity_logits: f(&s.opacity_logits),
    }
}

fn rounded(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| x as f32 as f64).collect()
}

/// Elementwise within `tol` of the reference's magnitude, floored at the RMS.
fn check_close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let rms = (want.iter().map(|v| v * v).sum::<f64>() / want.len().max(1) as f64).sqrt();
    for i in 0..want.len() {
        let err = (got[i] - want[i]).abs() / want[i].abs().max(rms).max(1e-30);
        assert!(
            err <= tol,
            "{what}[{i}]: GPU {} vs reference {} (error {err:.2e}, RMS {rms:.2e})",
            got[i],
            want[i]
        );
    }
}

/// Every kernel variant: one surfel per invocation (GPUs) and four (CPU
/// drivers), or fewer where the loop budget needs it.
fn gpu_field_case(ctx: &Context, config: &FieldConfig, n: usize, seed: u64) {
    for spi in [1, 4] {
        gpu_field_case_with(ctx, config, n, seed, spi);
    }
}

fn gpu_field_case_with(ctx: &Context, config: &FieldConfig, n: usize, seed: u64, spi: u32) {
    let mut rng = Pcg32::new(seed);
    let (planes, mlp) = random_params(config, &mut rng);
    let (planes, mlp) = (rounded(&planes), rounded(&mlp));
    let canonical = to_surfels(&random_geometry(&mut rng, n, 1.4));
    let g = geometry_of(&canonical);
    let field = Field::with_surfels_per_invocation(ctx, config, spi).unwrap();
    let params = FieldBuffers::new(ctx, "field", config).unwrap();
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    params.planes.upload(&f32s(&planes)).unwrap();
    params.mlp.upload(&f32s(&mlp)).unwrap();
    let canon = SurfelBuffers::from_surfels(ctx, "canonical", &canonical).unwrap();
    let deformed = SurfelBuffers::new(ctx, "deformed", n, ColorModel::Rgb).unwrap();
    let v_def = to_surfels(&random_geometry(&mut rng, n, 1.0));
    let v_deformed = SurfelBuffers::from_surfels(ctx, "v_deformed", &v_def).unwrap();
    let offset = to_surfels(&random_geometry(&mut rng, n, 1.0));
    let v_canonical = SurfelBuffers::from_surfels(ctx, "v_canonical", &offset).unwrap();
    let v_params = FieldBuffers::new(ctx, "v_field", config).unwrap();
    let acts = Buffer::new(ctx, "activations", field.activation_floats(n)).unwrap();
    let mut rec = Recorder::new(ctx).unwrap();
    for t in [0.0f32, 0.43, 1.0] {
        v_canonical.upload(&offset).unwrap();
        v_params.record_zero(&mut rec);
        field
            .record_forward(
                &mut rec,
                &params,
                &canon.set(),
                &deformed.set(),
                t,
                Some(&acts),
            )
            .unwrap();
        field
            .record_backward(
                &mut rec,
                &params,
                &canon.set(),
                &v_deformed.set(),
                &v_canonical.set(),
                &v_params,
                &acts,
                t,
            )
            .unwrap();
        rec.submit().unwrap();
        let what = format!(
            "C{} W{} t={t}, (forward, backward) surfels per invocation {:?}",
            config.channels,
            config.width,
            field.surfels_per_invocation()
        );
        let want = cpu::forward(config, &planes, &mlp, &g, t as f64);
        let got = geometry_of(&deformed.download().unwrap());
        check_close(
            &format!("{what} deformed means"),
            &got.means,
            &want.means,
            1e-4,
        );
        check_close(
            &format!("{what} deformed quats"),
            &got.quats,
            &want.quats,
            1e-4,
        );
        check_close(
            &format!("{what} deformed log_scales"),
            &got.log_scales,
            &want.log_scales,
            1e-4,
        );
        check_close(
            &format!("{what} deformed logits"),
            &got.opacity_logits,
            &want.opacity_logits,
            1e-4,
        );
        let grads = cpu::backward(config, &planes, &mlp, &g, t as f64, &geometry_of(&v_def));
        let got = geometry_of(&v_canonical.download().unwrap());
        let base = geometry_of(&offset);
        let minus =
            |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<f64>>();
        check_close(
            &format!("{what} v_means"),
            &minus(&got.means, &base.means),
            &grads.geometry.means,
            1e-3,
        );
        check_close(
            &format!("{what} v_quats"),
            &minus(&got.quats, &base.quats),
            &grads.geometry.quats,
            1e-3,
        );
        check_close(
            &format!("{what} v_log_scales"),
            &minus(&got.log_scales, &base.log_scales),
            &grads.geometry.log_scales,
            1e-3,
        );
        check_close(
            &format!("{what} v_logits"),
            &minus(&got.opacity_logits, &base.opacity_logits),
            &grads.geometry.opacity_logits,
            1e-3,
        );
        let wide = |b: &Buffer<f32>| {
            b.download()
                .unwrap()
                .iter()
                .map(|&x| x as f64)
                .collect::<Vec<f64>>()
        };
        check_close(
            &format!("{what} v_planes"),
            &wide(&v_params.planes),
            &grads.planes,
            1e-3,
        );
        check_close(
            &format!("{what} v_mlp"),
            &wide(&v_params.mlp),
            &grads.mlp,
            1e-3,
        );
    }
}

#[test]
fn gpu_field_matches_reference() {
    let ctx = common::context();
    for (i, mode) in [
        OpacityMode::Composition,
        OpacityMode::Addition,
        OpacityMode::Multiplication,
        OpacityMode::None,
    ]
    .into_iter()
    .enumerate()
    {
        let config = FieldConfig {
            channels: 4,
            spatial_resolution: 6,
            time_resolution: 5,
            // A width that is not a multiple of 8 too (the kernels compute
            // two blocks of four outputs per pass).
            width: if i % 2 == 0 { 16 } else { 12 },
            ..small_config(mode)
        };
        gpu_field_case(&ctx, &config, 150, 40 + i as u64);
    }
    // The data-type defaults: every kernel array at full width, other staging group sizes.
    let aabb = ([-1.3f32; 3], [1.3f32; 3]);
    gpu_field_case(&ctx, &FieldConfig::dnerf(50, aabb), 70, 50);
    gpu_field_case(&ctx, &FieldConfig::multiview(aabb), 40, 51);
    // The widest field validate() admits: within lavapipe's loop budget in
    // one pass (a loop cut short would drop gradients).
    gpu_field_case(&ctx, &widest_config(), 24, 52);
}

#[test]
fn gpu_regulariser_matches_reference() {
    let ctx = common::context();
    let config = FieldConfig {
        channels: 4,
        spatial_resolution: 6,
        time_resolution: 5,
        width: 8,
        ..small_config(OpacityMode::Composition)
    };
    let mut rng = Pcg32::new(77);
    let (planes, _) = random_params(&config, &mut rng);
    let planes = rounded(&planes);
    let weights = RegulariserWeights {
        spatial_smoothness: 0.3,
        time_smoothness: 0.2,
        time_l1: 0.1,
    };
    let (loss, grad) = cpu::regularise(&config, &planes, [0.3, 0.2, 0.1]);
    let field = Field::new(&ctx, &config).unwrap();
    let params = FieldBuffers::new(&ctx, "field", &config).unwrap();
    params
        .planes
        .upload(&planes.iter().map(|&x| x as f32).collect::<Vec<_>>())
        .unwrap();
    let v_params = FieldBuffers::new(&ctx, "v_field", &config).unwrap();
    let loss_buf = Buffer::<f32>::from_slice(&ctx, "loss", &[0.0]).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    v_params.record_zero(&mut rec);
    field
        .record_regularise(&mut rec, &params, &v_params, &loss_buf, weights)
        .unwrap();
    rec.submit().unwrap();
    let got = loss_buf.download().unwrap()[0] as f64;
    assert!((got - loss).abs() <= 1e-4 * loss, "loss {got} vs {loss}");
    let g: Vec<f64> = v_params
        .planes
        .download()
        .unwrap()
        .iter()
        .map(|&x| x as f64)
        .collect();
    check_close("regulariser gradient", &g, &grad, 1e-3);
}

use st2dgs_vk::optim::{Adam, AdamGroup, AdamSettings, ParamGroup};

/// Points on a ring in the xy plane that turns a quarter turn about z over
/// t in [0, 1]: the field alone (no rasterizer) must learn the motion.
#[test]
fn field_learns_a_rotating_ring() {
    let ctx = common::context();
    let config = FieldConfig {
        channels: 8,
        spatial_resolution: 16,
        multires: vec![1, 2],
        time_resolution: 16,
        width: 32,
        opacity_mode: OpacityMode::Composition,
        aabb: ([-1.0; 3], [1.0; 3]),
    };
    let n = 256;
    let mut canonical = Surfels::empty(ColorModel::Rgb);
    for i in 0..n {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        canonical.push(
            [0.6 * a.cos(), 0.6 * a.sin(), 0.1],
            [1.0, 0.0, 0.0, 0.0],
            [-3.0, -3.0],
            0.0,
            &[0.5; 3],
        );
    }
    let target = |t: f32, i: usize| {
        let (x, y) = (canonical.means[3 * i], canonical.means[3 * i + 1]);
        let th = t * std::f32::consts::FRAC_PI_2;
        [
            x * th.cos() - y * th.sin(),
            x * th.sin() + y * th.cos(),
            0.1,
        ]
    };
    let mut rng = Pcg32::new(1);
    let (planes, mlp) = init_params(&config, &mut rng);
    let field = Field::new(&ctx, &config).unwrap();
    let params = FieldBuffers::new(&ctx, "field", &config).unwrap();
    params.planes.upload(&planes).unwrap();
    params.mlp.upload(&mlp).unwrap();
    let grads = FieldBuffers::new(&ctx, "v_field", &config).unwrap();
    let canon = SurfelBuffers::from_surfels(&ctx, "canonical", &canonical).unwrap();
    let deformed = SurfelBuffers::new(&ctx, "deformed", n, ColorModel::Rgb).unwrap();
    let v_deformed = SurfelBuffers::new(&ctx, "v_deformed", n, ColorModel::Rgb).unwrap();
    let v_canonical = SurfelBuffers::new(&ctx, "v_canonical", n, ColorModel::Rgb).unwrap();
    let acts = Buffer::new(&ctx, "activations", field.activation_floats(n)).unwrap();
    let adam = Adam::new(&ctx, AdamSettings::default()).unwrap();
    let mut plane_state = AdamGroup::new(&ctx, "planes", config.plane_floats()).unwrap();
    let mut mlp_state = AdamGroup::new(&ctx, "mlp", config.mlp_layout().len).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let zeros = Surfels {
        means: vec![0.0; 3 * n],
        quats: vec![0.0; 4 * n],
        log_scales: vec![0.0; 2 * n],
        opacity_logits: vec![0.0; n],
        colors: vec![0.0; 3 * n],
        color_model: ColorModel::Rgb,
    };
    grads.record_zero(&mut rec);
    rec.submit().unwrap();
    let rms_error = |rec: &mut Recorder| -> f32 {
        let mut sum = 0.0;
        for k in 0..5 {
            let t = k as f32 / 4.0;
            field
                .record_forward(rec, &params, &canon.set(), &deformed.set(), t, None)
                .unwrap();
            rec.submit().unwrap();
            let got = deformed.means.download().unwrap();
            for i in 0..n {
                let want = target(t, i);
                sum += (0..3)
                    .map(|c| (got[3 * i + c] - want[c]).powi(2))
                    .sum::<f32>();
            }
        }
        (sum / (5 * n) as f32).sqrt()
    };
    let before = rms_error(&mut rec);
    for step in 0..500 {
        let t = rng.next_f32();
        field
            .record_forward(
                &mut rec,
                &params,
                &canon.set(),
                &deformed.set(),
                t,
                Some(&acts),
            )
            .unwrap();
        rec.submit().unwrap();
        let got = deformed.means.download().unwrap();
        let mut v = zeros.clone();
        for i in 0..n {
            let want = target(t, i);
            for c in 0..3 {
                v.means[3 * i + c] = 2.0 * (got[3 * i + c] - want[c]) / n as f32;
            }
        }
        v_deformed.upload(&v).unwrap();
        v_canonical.upload(&zeros).unwrap();
        field
            .record_backward(
                &mut rec,
                &params,
                &canon.set(),
                &v_deformed.set(),
                &v_canonical.set(),
                &grads,
                &acts,
                t,
            )
            .unwrap();
        let lr = st2dgs_vk::optim::log_linear(3e-2, 1e-3, step, 500);
        adam.record(
            &mut rec,
            &mut [
                ParamGroup {
                    params: &params.planes,
                    grads: &grads.planes,
                    state: &mut plane_state,
                    per_item: 1,
                    first_count: 1,
                    lr_first: lr,
                    lr_rest: lr,
                    mask: None,
                },
                ParamGroup {
                    params: &params.mlp,
                    grads: &grads.mlp,
                    state: &mut mlp_state,
                    per_item: 1,
                    first_count: 1,
                    lr_first: lr,
                    lr_rest: lr,
                    mask: None,
                },
            ],
        )
        .unwrap();
        rec.submit().unwrap();
    }
    let after = rms_error(&mut rec);
    eprintln!("rotating ring: RMS position error {before:.4} -> {after:.4}");
    assert!(
        after < 0.04 && after < before / 10.0,
        "RMS position error {before} -> {after}"
    );
}

#[test]
fn field_activations_of_the_wrong_size_are_errors() {
    let ctx = common::context();
    let config = FieldConfig {
        channels: 4,
        width: 8,
        ..small_config(OpacityMode::Composition)
    };
    let n = 10;
    let field = Field::new(&ctx, &config).unwrap();
    let params = FieldBuffers::new(&ctx, "field", &config).unwrap();
    let canonical = to_surfels(&random_geometry(&mut Pcg32::new(3), n, 1.0));
    let canon = SurfelBuffers::from_surfels(&ctx, "canonical", &canonical).unwrap();
    let deformed = SurfelBuffers::new(&ctx, "deformed", n, ColorModel::Rgb).unwrap();
    let short = Buffer::new(&ctx, "short activations", field.activation_floats(n) - 4).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let err = field
        .record_forward(
            &mut rec,
            &params,
            &canon.set(),
            &deformed.set(),
            0.5,
            Some(&short),
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("short activations"), "{err}");
    let err = field
        .record_backward(
            &mut rec,
            &params,
            &canon.set(),
            &deformed.set(),
            &deformed.set(),
            &params,
            &short,
            0.5,
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("short activations"), "{err}");
}
