//! `permap bench`: the standard workload on every available path, as a table and optionally JSON.

mod maps3d;
mod measure;
mod runner;
mod tree;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use measure::{BenchConfig, Workload};
use permap::BackendChoice;
use runner::{Report, ratios, run};

use crate::cli::output::{check_output_file, write_text};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Candidate-set sizes (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = [1_000usize, 10_000, 100_000, 1_000_000])]
    sizes: Vec<usize>,
    /// Sides of the 2D grids (cells per side).
    #[arg(long, value_delimiter = ',', default_values_t = [512usize, 2048])]
    grid2d: Vec<usize>,
    /// Sides of the 3D grids (cells per side).
    #[arg(long, value_delimiter = ',', default_values_t = [128usize, 256])]
    grid3d: Vec<usize>,
    /// Paths to run: reference, cpu, gpu (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [BackendChoice::Reference, BackendChoice::Cpu, BackendChoice::Gpu])]
    paths: Vec<BackendChoice>,
    /// Workloads to run (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Workload::Psi, Workload::Utility, Workload::Grid2d, Workload::Grid3d, Workload::MapsPsi, Workload::MapsUtility, Workload::Maps3dRead, Workload::Maps3dPsi, Workload::Maps3dUtility])]
    workloads: Vec<Workload>,
    /// Timed runs per measurement (the median is reported), after one warm-up run.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// The slow f64 reference runs only up to this many (candidate, target) pairs or grid cells.
    #[arg(long, default_value_t = 1_000_000)]
    reference_limit: usize,
}

pub fn run_bench(args: &BenchArgs) -> Result<()> {
    if let Some(path) = &args.json {
        check_output_file(path, "--json", &["json"])?;
    }
    if args.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let config = BenchConfig {
        candidate_sizes: args.sizes.clone(),
        grid2d_sides: args.grid2d.clone(),
        grid3d_sides: args.grid3d.clone(),
        paths: args.paths.clone(),
        workloads: args.workloads.clone(),
        repeats: args.repeats,
        reference_limit: args.reference_limit,
    };
    println!("machine: {}", runner::machine_description());
    println!("{:<9} {:<12} {:>10} {:>13} {:>20} {:>28}", "path", "workload", "size", "median", "items/s", "factor evals/s");
    let report: Report = run(&config, |line| println!("{line}"))?;
    println!("adapter: {}", report.adapter);
    println!("ratios (same run; > 1 means the second path is faster):");
    for (workload, size, name, ratio) in ratios(&report) {
        println!("  {:<12} {:>10}  {:<14} {:>9.2}", workload.name(), size, name, ratio);
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).context("serialising the report")?;
        write_text(path, &text)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
