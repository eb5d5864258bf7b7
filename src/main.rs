//! The `st2dgs-vk` command line.
use clap::{Parser, Subcommand};
use st2dgs_vk::gpu::{Context, ContextOptions, DeviceInfo};
use st2dgs_vk::synth::{write_dataset, Format, SynthOptions};
use std::io::IsTerminal;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "st2dgs-vk",
    version,
    about = "Space-time 2D Gaussian Splatting on raw Vulkan"
)]
struct Cli {
    /// Vulkan device to use: an index from `st2dgs-vk info` or a name substring
    /// (default: discrete > integrated > CPU). Also ST2DGS_DEVICE.
    #[arg(long, global = true)]
    device: Option<String>,
    /// Enable the Khronos validation layer; validation errors become failures.
    /// Also ST2DGS_VALIDATION=1.
    #[arg(long, global = true)]
    validation: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print every Vulkan device, the chosen one, its limits and required features.
    Info,
    /// Run scan, radix sort and compaction on random data, check them against
    /// the CPU reference and print their GPU times.
    Selftest {
        /// Number of elements per primitive.
        #[arg(long, default_value_t = 1 << 20)]
        elements: usize,
    },
    /// Write a built-in synthetic dynamic scene as a dataset (D-NeRF or the
    /// Dynamic 3D Gaussians / CMU Panoptic layout) with per-timestamp
    /// ground-truth surface points and normals under gt/.
    Synth {
        /// Scene preset: simple (one deforming object), occlusion (objects
        /// crossing, one appearing at t = 0.5) or thin (thin parts).
        #[arg(long, default_value = "simple")]
        preset: String,
        /// dnerf (monocular: one moving camera) or panoptic (multi-view ring).
        #[arg(long, default_value = "dnerf")]
        format: String,
        /// Output folder (created).
        #[arg(long)]
        out: std::path::PathBuf,
        #[arg(long, default_value_t = 200)]
        width: u32,
        #[arg(long, default_value_t = 200)]
        height: u32,
        /// Timestamps, evenly spaced over [0, 1].
        #[arg(long, default_value_t = 24)]
        frames: u32,
        /// Training cameras of the multi-view ring.
        #[arg(long, default_value_t = 12)]
        cameras: u32,
        /// Test cameras (panoptic) or test and val views (dnerf).
        #[arg(long, default_value_t = 4)]
        test_views: u32,
        /// Ground-truth surface points per timestamp.
        #[arg(long, default_value_t = 20000)]
        gt_points: usize,
        /// Same seed, byte-identical output.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn open(cli: &Cli) -> Result<Context, String> {
    let mut options = ContextOptions::from_env();
    if cli.device.is_some() {
        options.device = cli.device.clone();
    }
    options.validation |= cli.validation;
    Context::new(&options).map_err(|e| e.to_string())
}

fn print_device(info: &DeviceInfo) {
    println!(
        "device            {}: {} ({})",
        info.index,
        info.name,
        info.kind_name()
    );
    println!("driver            {}", info.driver);
    println!("Vulkan API        {}", info.api_version_string());
    println!("subgroup size     {}", info.subgroup_size);
    println!("shared memory     {} KiB", info.max_shared_memory / 1024);
    println!(
        "buffer range      {} MiB (maxStorageBufferRange)",
        info.max_storage_buffer_range >> 20
    );
    println!("max allocation    {} MiB", info.max_allocation_size >> 20);
    println!(
        "workgroups        {:?} per dimension, {} invocations each",
        info.max_workgroup_count, info.max_workgroup_invocations
    );
    println!(
        "timestamps        {} valid bits, {} ns per tick",
        info.timestamp_valid_bits, info.timestamp_period_ns
    );
    println!("required features");
    for (name, ok) in &info.features {
        println!("  [{}] {name}", if *ok { "x" } else { " " });
    }
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Info => {
            let all = Context::list_devices().map_err(|e| e.to_string())?;
            println!("{} Vulkan device(s):", all.len());
            for d in &all {
                let missing = d.missing();
                let status = if missing.is_empty() {
                    "usable".to_string()
                } else {
                    format!("missing {}", missing.join(", "))
                };
                println!("  {}: {} ({}) - {status}", d.index, d.name, d.kind_name());
            }
            println!();
            let ctx = open(&cli)?;
            print_device(ctx.info());
            Ok(())
        }
        Command::Synth {
            preset,
            format,
            out,
            width,
            height,
            frames,
            cameras,
            test_views,
            gt_points,
            seed,
        } => {
            let format = match format.as_str() {
                "dnerf" => Format::DNerf,
                "panoptic" => Format::Panoptic,
                other => return Err(format!("unknown format {other:?} (dnerf or panoptic)")),
            };
            let options = SynthOptions {
                preset,
                format,
                width,
                height,
                frames,
                cameras,
                test_views,
                gt_points,
                seed,
            };
            // A one-line progress display on a terminal; quiet in logs.
            let live = std::io::stderr().is_terminal();
            let files = write_dataset(&out, &options, &mut |step| {
                if live {
                    eprint!("\r\x1b[K{step}");
                }
            })
            .map_err(|e| e.to_string())?;
            if live {
                eprintln!();
            }
            println!("wrote {files} files to {}", out.display());
            Ok(())
        }
        Command::Selftest { elements } => {
            let ctx = open(&cli)?;
            println!("device: {} ({})", ctx.info().name, ctx.info().driver);
            let results = st2dgs_vk::selftest::run(&ctx, elements).map_err(|e| e.to_string())?;
            println!(
                "{:<36} {:>10} {:>10} {:>12} {:>6}",
                "primitive", "elements", "GPU ms", "M elem/s", "check"
            );
            let mut failed = 0;
            for r in &results {
                println!(
                    "{:<36} {:>10} {:>10.3} {:>12.1} {:>6}",
                    r.name,
                    r.elements,
                    r.gpu_ms,
                    r.elements as f64 / r.gpu_ms.max(1e-9) / 1e3,
                    if r.ok { "ok" } else { "FAIL" }
                );
                failed += (!r.ok) as usize;
            }
            if failed > 0 {
                return Err(format!(
                    "{failed} primitive(s) disagree with the CPU reference"
                ));
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
