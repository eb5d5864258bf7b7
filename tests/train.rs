//! The static fit end to end on a tiny synthetic multi-view scene.
mod common;
use st2dgs_vk::data::{load_images, load_views, point_cloud, Split};
use st2dgs_vk::gpu::Recorder;
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::{Rasterizer, RenderSettings};
use st2dgs_vk::synth::{write_dataset, Format, SynthOptions};
use st2dgs_vk::train::{fit_static, init_from_points, psnr, rgb_mse, StaticConfig};

/// A synthetic multi-view scene: its views, decoded images and the surfels
/// initialised from its point cloud.
struct Scene {
    train: Vec<st2dgs_vk::data::View>,
    test: Vec<st2dgs_vk::data::View>,
    train_images: Vec<st2dgs_vk::data::TargetImage>,
    test_images: Vec<st2dgs_vk::data::TargetImage>,
    initial: st2dgs_vk::splat::Surfels,
}

fn scene(name: &str, opts: SynthOptions) -> Scene {
    let dir = std::env::temp_dir().join(format!("st2dgs-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, &opts, &mut |_| {}).unwrap();
    let train = load_views(&dir, Split::Train).unwrap();
    let test = load_views(&dir, Split::Test).unwrap();
    let (train_images, test_images) = (load_images(&train).unwrap(), load_images(&test).unwrap());
    let initial =
        init_from_points(&point_cloud(&dir).unwrap().unwrap(), &mut Pcg32::new(1)).unwrap();
    Scene {
        train,
        test,
        train_images,
        test_images,
        initial,
    }
}

#[test]
fn static_fit_raises_test_psnr() {
    let ctx = common::context();
    let Scene {
        train,
        test,
        train_images,
        test_images,
        initial,
    } = scene(
        "static",
        SynthOptions {
            format: Format::Panoptic,
            width: 64,
            height: 48,
            frames: 1,
            cameras: 10,
            test_views: 2,
            gt_points: 3000,
            ..SynthOptions::default()
        },
    );
    let cameras: Vec<_> = train.iter().map(|v| v.camera.clone()).collect();
    let config = StaticConfig {
        iterations: 400,
        densify_from: 100,
        densify_every: 50,
        ..StaticConfig::default()
    };
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let settings = RenderSettings {
        background: [0.0; 3],
        sh_degree: 3,
    };
    let test_psnr =
        |raster: &mut Rasterizer, rec: &mut Recorder, s: &st2dgs_vk::splat::SurfelBuffers| {
            let mut sum = 0.0;
            for (v, img) in test.iter().zip(&test_images) {
                let maps = raster.render(rec, &s.set(), &v.camera, &settings).unwrap();
                sum += psnr(rgb_mse(
                    &maps,
                    &img.planes([0.0; 3]),
                    (v.camera.width * v.camera.height) as usize,
                ));
            }
            sum / test.len() as f64
        };
    let start = st2dgs_vk::splat::SurfelBuffers::from_surfels(&ctx, "initial", &initial).unwrap();
    let before = test_psnr(&mut raster, &mut rec, &start);
    let fit = fit_static(
        &ctx,
        &cameras,
        &train_images,
        &initial,
        &config,
        &mut |_| {},
    )
    .unwrap();
    let after = test_psnr(&mut raster, &mut rec, &fit.trainer.state.params);
    eprintln!(
        "static fit: test PSNR {before:.2} -> {after:.2} dB, {} -> {} surfels",
        initial.len(),
        fit.trainer.state.count()
    );
    assert!(
        after > before + 3.0 && after > 25.0,
        "test PSNR {before:.2} -> {after:.2}"
    );
    assert!(
        fit.trainer.state.count() != initial.len(),
        "densification never changed the surfels"
    );
    assert!(fit.log.iter().all(|l| l.loss.is_finite()));
}

use st2dgs_vk::deform::{FieldConfig, OpacityMode};
use st2dgs_vk::train::fit_dynamic;

/// On a moving synthetic scene the space-time fit (field on) renders the
/// test views at their times better than a static fit of as many iterations.
#[test]
fn dynamic_fit_beats_a_static_fit_of_equal_length() {
    let ctx = common::context();
    let Scene {
        train,
        test,
        train_images,
        test_images,
        initial,
    } = scene(
        "dynamic",
        SynthOptions {
            format: Format::Panoptic,
            width: 48,
            height: 36,
            frames: 3,
            cameras: 8,
            test_views: 2,
            gt_points: 2000,
            ..SynthOptions::default()
        },
    );
    let cameras: Vec<_> = train.iter().map(|v| v.camera.clone()).collect();
    let times: Vec<f32> = train.iter().map(|v| v.time as f32).collect();
    let config = StaticConfig {
        iterations: 250,
        densify_from: 50,
        densify_every: 50,
        lr_planes: (1e-2, 1e-3),
        lr_mlp: (1e-3, 1e-4),
        // Photometric only, as this compares the fits' motion, not geometry.
        distortion_start: 1.0,
        normal_start: 1.0,
        ..StaticConfig::default()
    };
    let field = FieldConfig {
        channels: 8,
        spatial_resolution: 16,
        multires: vec![1, 2],
        time_resolution: 3,
        width: 16,
        opacity_mode: OpacityMode::Composition,
        aabb: ([-1.3; 3], [1.3; 3]),
    };
    let settings = RenderSettings {
        background: [0.0; 3],
        sh_degree: 3,
    };
    let mut raster = Rasterizer::new(&ctx).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let mut warm = fit_dynamic(
        &ctx,
        &cameras,
        &times,
        &train_images,
        &initial,
        &StaticConfig {
            iterations: 0,
            ..config.clone()
        },
        400,
        &field,
        &mut |_| {},
    )
    .unwrap();
    warm.trainer.field = None; // static surfels only, 400 iterations
    let fit = fit_dynamic(
        &ctx,
        &cameras,
        &times,
        &train_images,
        &initial,
        &config,
        150,
        &field,
        &mut |_| {},
    )
    .unwrap();
    // Test PSNR with each model at the test views' times.
    let mut score = |trainer: &st2dgs_vk::train::Trainer| {
        let mut sum = 0.0;
        let (deformed, f) = match &trainer.field {
            Some(f) => (
                Some(
                    st2dgs_vk::splat::SurfelBuffers::new(
                        &ctx,
                        "d",
                        trainer.state.count(),
                        trainer.state.params.color_model,
                    )
                    .unwrap(),
                ),
                Some(f),
            ),
            None => (None, None),
        };
        for (v, img) in test.iter().zip(&test_images) {
            let canonical = trainer.state.params.set();
            let set = match (&deformed, f) {
                (Some(d), Some(f)) => {
                    f.field
                        .record_forward(
                            &mut rec,
                            &f.params,
                            &canonical,
                            &d.set(),
                            v.time as f32,
                            None,
                        )
                        .unwrap();
                    st2dgs_vk::splat::SurfelSet {
                        colors: canonical.colors,
                        ..d.set()
                    }
                }
                _ => canonical,
            };
            let maps = raster.render(&mut rec, &set, &v.camera, &settings).unwrap();
            sum += psnr(rgb_mse(
                &maps,
                &img.planes([0.0; 3]),
                (v.camera.width * v.camera.height) as usize,
            ));
        }
        sum / test.len() as f64
    };
    let (before, after) = (score(&warm.trainer), score(&fit.trainer));
    eprintln!(
        "space-time fit: test PSNR static {before:.2} dB, warm-up 150 + joint 250 {after:.2} dB"
    );
    assert!(
        after > before + 1.0,
        "space-time {after:.2} dB vs static {before:.2} dB"
    );
    assert!(fit.log.iter().all(|l| l.loss.is_finite()));
}
