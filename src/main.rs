//! `permap`: perceptual maps, next best views and the paper's experiments from the command line.
//!
//! Every error is printed as one line on stderr with a non-zero exit status, and no output file is
//! created (or half written) when an input is bad.

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Perceptual maps for active perception: occlusion, back-lighting and redundancy factors on the
/// GPU (wgpu) or the CPU, with next-best-view planning.
#[derive(Parser, Debug)]
#[command(name = "permap", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// The most memory any one request may take (e.g. 512MiB, 4G; K, M, G are powers of 1024). A
    /// larger request is refused before it starts; without it, what the machine has available.
    #[arg(long, global = true, value_name = "SIZE", value_parser = parse_memory)]
    max_memory: Option<u64>,
}

/// A size such as `512MiB`, `4G` or `1000000` (bytes).
fn parse_memory(text: &str) -> Result<u64, String> {
    let bytes = parse_size::Config::new()
        .with_binary()
        .parse_size(text)
        .map_err(|e| format!("'{text}' is not a size such as 512MiB or 4G ({e})"))?;
    if bytes == 0 { Err("a memory limit of 0 bytes allows nothing".into()) } else { Ok(bytes) }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Draw a heatmap PNG of Ψ, ln Ψ or the utility over a scene.
    Map(cli::map::MapArgs),
    /// Ψ for every (candidate, target) pair of a candidate file, as CSV.
    Eval(cli::eval::EvalArgs),
    /// The GPU adapters wgpu sees, the one `auto` picks, and its limits.
    Info,
    /// Check the GPU and fast CPU paths against the f64 reference on random scenes.
    Verify(cli::verify::VerifyArgs),
    /// The next best view from a pose.
    Plan(cli::plan::PlanArgs),
    /// Run the paper's simulated experiments (metric and semantic tasks, five methods).
    Experiment(cli::experiment::ExperimentArgs),
    /// Fit the factors' parameters to a measurement log (simulated, or a robot's with --log).
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Write the heatmaps of the example scenes, a utility map and a short experiment.
    Demo(cli::demo::DemoArgs),
    /// Time the standard workload on the reference, fast CPU and GPU paths.
    Bench(cli::bench::BenchArgs),
}

fn main() -> ExitCode {
    quiet_mesa_device_select();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            let text = e.to_string();
            let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("invalid arguments");
            let first = first.trim_start_matches("error: ");
            eprintln!("error: {first} (see `permap --help`)");
            return ExitCode::from(2);
        }
    };
    permap::set_process_memory_limit(cli.max_memory);
    let result = match &cli.command {
        Command::Map(args) => cli::map::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Info => cli::info::run(),
        Command::Verify(args) => cli::verify::run(args),
        Command::Plan(args) => cli::plan::run(args),
        Command::Experiment(args) => cli::experiment::run(args),
        Command::Calibrate(args) => cli::calibrate::run(args),
        Command::Demo(args) => cli::demo::run(args),
        Command::Bench(args) => cli::bench::run_bench(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line.
fn one_line(e: &anyhow::Error) -> String {
    let text = format!("{e:#}");
    text.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join("; ")
}

/// Mesa's Vulkan device-select layer prints "XDG_RUNTIME_DIR is invalid or not set" to stderr on
/// headless machines; it only reorders adapters, so it is switched off there to keep errors one line.
fn quiet_mesa_device_select() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() && std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: called first thing in `main`, before any other thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}
