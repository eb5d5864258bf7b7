//! The `st2dgs-vk` command line.
use clap::{Parser, Subcommand};
use st2dgs_vk::gpu::{Context, ContextOptions, DeviceInfo};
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
