//! The command-line jobs that are more than a few lines: kept in the library
//! so tests and the C ABI can run them too.
use crate::data::{self, load_images, point_cloud, scale_views, Format, Split, TargetImage, View};
use crate::fsutil::write_atomic;
use crate::gpu::{Context, Recorder};
use crate::render::{write_images, DepthKind, RenderedImage};
use crate::rng::Pcg32;
use crate::splat::{ply, Rasterizer, RenderSettings};
use crate::train::{
    fit_static, init_from_points, psnr, random_init, rgb_mse, visual_hull, StaticConfig,
};
use std::io::IsTerminal;
use std::path::PathBuf;

pub struct StaticRun {
    pub data: PathBuf,
    pub out: PathBuf,
    pub frame: usize,
    pub scale: f64,
    pub iterations: u64,
    pub background: String,
    pub init: String,
    pub random_points: usize,
    pub seed: u64,
    /// Evaluate on this many training cameras held out of training instead
    /// of the test split (for test views without foreground masks).
    pub holdout: usize,
}

/// `--background`: black, white or r,g,b in [0, 1].
pub fn parse_color(s: &str) -> Result<[f32; 3], String> {
    match s {
        "black" => Ok([0.0; 3]),
        "white" => Ok([1.0; 3]),
        _ => {
            let v: Vec<f32> = s
                .split(',')
                .map(|x| x.trim().parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|_| format!("--background {s:?}: black, white or r,g,b"))?;
            match v.as_slice() {
                [r, g, b] if v.iter().all(|x| (0.0..=1.0).contains(x)) => Ok([*r, *g, *b]),
                _ => Err(format!("--background {s:?}: three values in [0, 1]")),
            }
        }
    }
}

/// `--background` for training: `auto` is white for D-NeRF, black otherwise.
pub fn parse_background(s: &str, format: Format) -> Result<[f32; 3], String> {
    match s {
        "auto" => Ok(if format == Format::DNerf {
            [1.0; 3]
        } else {
            [0.0; 3]
        }),
        _ => parse_color(s),
    }
}

/// The views of one timestamp (multi-view) or all of them (monocular).
fn pick_frame(views: Vec<View>, format: Format, frame: usize) -> Result<Vec<View>, String> {
    if format == Format::DNerf {
        return Ok(views);
    }
    let mut times: Vec<f64> = views.iter().map(|v| v.time).collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let t = *times.get(frame).ok_or_else(|| {
        format!(
            "--frame {frame}: the dataset has {} timestamps",
            times.len()
        )
    })?;
    Ok(views.into_iter().filter(|v| v.time == t).collect())
}

pub fn train_static(ctx: &Context, run: &StaticRun) -> Result<(), String> {
    let started = std::time::Instant::now();
    let format = data::detect_format(&run.data).map_err(|e| e.to_string())?;
    let background = parse_background(&run.background, format)?;
    let mut train = pick_frame(
        data::load_views(&run.data, Split::Train).map_err(|e| e.to_string())?,
        format,
        run.frame,
    )?;
    let mut test = pick_frame(
        data::load_views(&run.data, Split::Test).map_err(|e| e.to_string())?,
        format,
        run.frame,
    )?;
    if run.holdout > 0 {
        if run.holdout >= train.len() {
            return Err(format!(
                "--holdout {}: only {} training views",
                run.holdout,
                train.len()
            ));
        }
        // Every k-th view, spread over the rig.
        let step = train.len() / run.holdout;
        let held: Vec<usize> = (0..run.holdout).map(|i| i * step + step / 2).collect();
        test = held.iter().map(|&i| train[i].clone()).collect();
        train = train
            .into_iter()
            .enumerate()
            .filter(|(i, _)| !held.contains(i))
            .map(|(_, v)| v)
            .collect();
    }
    scale_views(&mut train, run.scale);
    scale_views(&mut test, run.scale);
    eprintln!(
        "decoding {} training and {} test images",
        train.len(),
        test.len()
    );
    let train_images = load_images(&train).map_err(|e| e.to_string())?;
    let test_images = load_images(&test).map_err(|e| e.to_string())?;
    let masked_training = train_images.iter().all(|i| i.has_mask);
    if masked_training && test_images.iter().any(|i| !i.has_mask) {
        eprintln!(
            "warning: training targets are masked foregrounds but some test views have no mask, so their \
             PSNR compares against the full image; --holdout N evaluates on masked training views instead"
        );
    }
    let cameras: Vec<_> = train.iter().map(|v| v.camera.clone()).collect();
    let mut rng = Pcg32::new(run.seed);
    let cloud = point_cloud(&run.data).map_err(|e| e.to_string())?;
    let masks = train_images.iter().all(|i| i.has_mask) && train.len() >= 3;
    let method = match run.init.as_str() {
        "auto" if cloud.is_some() => "points",
        "auto" if masks && format == Format::Panoptic => "hull",
        "auto" => "random",
        m @ ("points" | "hull" | "random") => m,
        other => return Err(format!("--init {other:?}: auto, points, hull or random")),
    };
    let initial = match method {
        "points" => {
            let pts = cloud.ok_or("--init points: the dataset has no init_pt_cld.npz")?;
            init_from_points(&pts, &mut rng).map_err(|e| e.to_string())?
        }
        "hull" => {
            visual_hull(&cameras, &train_images, 96, 3, &mut rng)
                .map_err(|e| e.to_string())?
                .0
        }
        _ => {
            // D-NeRF's box (NOTES §2), else the region every camera looks at.
            let (lo, hi) = if format == Format::DNerf {
                ([-1.3; 3], [1.3; 3])
            } else {
                let e = crate::train::camera_extent(&cameras) as f32 * 0.3;
                ([-e; 3], [e; 3])
            };
            random_init(run.random_points, lo, hi, &mut rng).map_err(|e| e.to_string())?
        }
    };
    eprintln!("initialised {} surfels ({method})", initial.len());
    std::fs::create_dir_all(&run.out).map_err(|e| format!("{}: {e}", run.out.display()))?;
    let config = StaticConfig {
        iterations: run.iterations,
        background,
        seed: run.seed,
        ..StaticConfig::default()
    };
    let live = std::io::stderr().is_terminal();
    let mut log_lines = String::new();
    let total = run.iterations;
    let fit = fit_static(ctx, &cameras, &train_images, &initial, &config, &mut |s| {
        log_lines += &format!(
            "{{\"iteration\": {}, \"loss\": {:.6}, \"photometric\": {:.6}, \"psnr\": {:.3}, \"surfels\": {}, \"step_ms\": {:.2}}}\n",
            s.iteration, s.loss, s.photometric, s.psnr, s.surfels, s.step_ms
        );
        if live || s.iteration % 100 == 0 || s.iteration == total {
            let eta = s.step_ms * (total - s.iteration) as f64 / 1e3;
            let line = format!(
                "iter {}/{total}  loss {:.4}  PSNR {:.2}  surfels {}  {:.1} it/s  ETA {:.0} s",
                s.iteration,
                s.loss,
                s.psnr,
                s.surfels,
                1e3 / s.step_ms.max(1e-3),
                eta
            );
            if live {
                eprint!("\r\x1b[K{line}");
            } else {
                eprintln!("{line}");
            }
        }
    })
    .map_err(|e| e.to_string())?;
    if live {
        eprintln!();
    }
    write_atomic(&run.out.join("log.jsonl"), log_lines.as_bytes()).map_err(|e| e.to_string())?;
    let surfels = fit
        .trainer
        .state
        .params
        .download()
        .map_err(|e| e.to_string())?;
    ply::write(&run.out.join("surfels.ply"), &surfels).map_err(|e| e.to_string())?;
    // Test renders and PSNR.
    let mut raster = Rasterizer::new(ctx).map_err(|e| e.to_string())?;
    let mut rec = Recorder::new(ctx).map_err(|e| e.to_string())?;
    let settings = RenderSettings {
        background,
        sh_degree: 3,
    };
    let mut scores = Vec::new();
    for (i, (view, img)) in test.iter().zip(&test_images).enumerate() {
        let maps = raster
            .render(
                &mut rec,
                &fit.trainer.state.params.set(),
                &view.camera,
                &settings,
            )
            .map_err(|e| e.to_string())?;
        let pixels = (view.camera.width * view.camera.height) as usize;
        let target: Vec<f32> = TargetImage::planes(img, background);
        scores.push(psnr(rgb_mse(&maps, &target, pixels)));
        let image = RenderedImage {
            width: view.camera.width,
            height: view.camera.height,
            maps: &maps,
        };
        write_images(
            &run.out.join("test"),
            &format!("{i:03}_"),
            &image,
            DepthKind::Median,
        )?;
    }
    let mean = scores.iter().sum::<f64>() / scores.len().max(1) as f64;
    let per_view: Vec<String> = scores.iter().map(|p| format!("{p:.4}")).collect();
    let metrics = format!(
        "{{\"test_psnr\": {mean:.4}, \"test_psnr_per_view\": [{}], \"evaluated_on\": \"{}\", \"iterations\": {}, \"surfels\": {}, \"wall_seconds\": {:.1}, \"device\": {}}}\n",
        per_view.join(", "),
        if run.holdout > 0 { "held-out training views" } else { "test split" },
        run.iterations,
        surfels.len(),
        started.elapsed().as_secs_f64(),
        crate::gpu::json_string(&ctx.info().name)
    );
    write_atomic(&run.out.join("metrics.json"), metrics.as_bytes()).map_err(|e| e.to_string())?;
    println!(
        "test PSNR {mean:.2} dB over {} views; {} surfels; results in {}",
        scores.len(),
        surfels.len(),
        run.out.display()
    );
    Ok(())
}

pub struct ProfileRun {
    pub data: PathBuf,
    pub out: Option<PathBuf>,
    pub frame: usize,
    pub scale: f64,
    pub steps: u64,
    /// Steps run before measuring (densification is off while profiling).
    pub warmup: u64,
}

/// Runs static training steps and reports GPU time per pass (mean, min, max,
/// share of the step), host time, surfel and pair counts; writes
/// profile.json and a Chrome trace when `out` is given.
pub fn profile_static(ctx: &Context, run: &ProfileRun) -> Result<(), String> {
    let format = data::detect_format(&run.data).map_err(|e| e.to_string())?;
    let background = parse_background("auto", format)?;
    let mut train = pick_frame(
        data::load_views(&run.data, Split::Train).map_err(|e| e.to_string())?,
        format,
        run.frame,
    )?;
    scale_views(&mut train, run.scale);
    let images = load_images(&train).map_err(|e| e.to_string())?;
    let cameras: Vec<_> = train.iter().map(|v| v.camera.clone()).collect();
    let mut rng = Pcg32::new(0);
    let initial = match point_cloud(&run.data).map_err(|e| e.to_string())? {
        Some(p) => init_from_points(&p, &mut rng).map_err(|e| e.to_string())?,
        None if format == Format::DNerf => {
            random_init(20_000, [-1.3; 3], [1.3; 3], &mut rng).map_err(|e| e.to_string())?
        }
        None => {
            visual_hull(&cameras, &images, 96, 3, &mut rng)
                .map_err(|e| e.to_string())?
                .0
        }
    };
    let config = StaticConfig {
        iterations: run.warmup + run.steps,
        background,
        densify_from: u64::MAX,
        ..StaticConfig::default()
    };
    let mut trainer =
        crate::train::Trainer::new(ctx, &cameras, &initial, &config).map_err(|e| e.to_string())?;
    let mut profile = crate::gpu::Profile::default();
    let mut frames = Vec::new();
    let mut host_ms = Vec::new();
    for i in 0..run.warmup + run.steps {
        let v = rng.below(cameras.len() as u32) as usize;
        let start = std::time::Instant::now();
        trainer
            .step(&cameras[v], &images[v], 0.0, v)
            .map_err(|e| e.to_string())?;
        if i >= run.warmup {
            host_ms.push(start.elapsed().as_secs_f64() * 1e3);
            profile.add_frame(&trainer.last_times);
            frames.push(trainer.last_times.clone());
        }
    }
    let cam = &cameras[0];
    println!(
        "device: {}; {} steps at {}x{} on {} views, {} surfels, {} surfel-tile pairs in the last frame",
        ctx.info().name,
        run.steps,
        cam.width,
        cam.height,
        cameras.len(),
        trainer.state.count(),
        trainer.last_pairs
    );
    print!("{}", profile.table());
    let mean_host = host_ms.iter().sum::<f64>() / host_ms.len().max(1) as f64;
    println!("host time per step (submit to results, incl. GPU): {mean_host:.1} ms");
    if let Some(out) = &run.out {
        std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
        let json = format!(
            "{{\"device\": {}, \"steps\": {}, \"surfels\": {}, \"pairs\": {}, \"host_ms_mean\": {mean_host:.3}, \"gpu\": {}}}\n",
            crate::gpu::json_string(&ctx.info().name),
            run.steps,
            trainer.state.count(),
            trainer.last_pairs,
            profile.to_json()
        );
        write_atomic(&out.join("profile.json"), json.as_bytes()).map_err(|e| e.to_string())?;
        write_atomic(
            &out.join("trace.json"),
            crate::gpu::chrome_trace(&frames).as_bytes(),
        )
        .map_err(|e| e.to_string())?;
        println!(
            "wrote {} and {}",
            out.join("profile.json").display(),
            out.join("trace.json").display()
        );
    }
    Ok(())
}
