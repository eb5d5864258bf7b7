//! The command-line jobs that are more than a few lines: kept in the library
//! so tests and the C ABI can run them too.
use crate::data::{self, load_images, scale_views, Format, Split, View};
use crate::fsutil::write_atomic;
use crate::gpu::Context;
use crate::rng::Pcg32;
use crate::train::StaticConfig;
use std::path::PathBuf;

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
    let (initial, _) = crate::train::run::initial_surfels(
        "auto", 20_000, format, &run.data, &cameras, &images, &mut rng,
    )?;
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
