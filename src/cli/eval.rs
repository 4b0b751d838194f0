//! `permap eval`: Ψ for every (candidate, target) pair of a candidate file, as CSV.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::cli::common::{evaluator, load_candidates, load_scene};
use crate::cli::output;
use permap::BackendChoice;

/// Arguments of `permap eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The scene (JSON; see "Scene files" in the README).
    #[arg(long)]
    pub scene: PathBuf,
    /// The candidates (CSV: x,y,heading in 2D; x,y,z,yaw,pitch in 3D).
    #[arg(long)]
    pub candidates: PathBuf,
    /// The CSV to write: candidate,target,psi,log_psi.
    #[arg(long)]
    pub out: PathBuf,
    /// Which evaluator computes Ψ.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

/// The CSV of SCENE.md from candidate-major `ln Ψ` values (`[c * targets + k]`).
pub fn to_csv(log_psi: &[f32], targets: usize) -> String {
    let mut s = String::with_capacity(32 * log_psi.len() + 32);
    s.push_str("candidate,target,psi,log_psi\n");
    for (i, &l) in log_psi.iter().enumerate() {
        let l = l as f64;
        let _ = writeln!(s, "{},{},{},{}", i / targets, i % targets, l.exp(), l);
    }
    s
}

/// `permap eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let cands = load_candidates(&args.candidates, scene.dims)?;
    output::check_output_file(&args.out, "--out", &[])?;
    let mut ev = evaluator(args.backend)?;
    let values = ev.log_psi_candidates(&scene, &cands)?;
    output::write_text(&args.out, &to_csv(&values, scene.targets.len()))?;
    println!("{}: Ψ for {} candidates × {} targets ({})", args.out.display(), cands.len(), scene.targets.len(), ev.describe());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_numbers_candidates_and_targets_and_round_trips() {
        let csv = to_csv(&[0.0, 1.5, 0.25, 2.0], 2);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "candidate,target,psi,log_psi");
        assert_eq!(lines[1], "0,0,1,0");
        assert!(lines[2].starts_with("0,1,"));
        assert!(lines[3].starts_with("1,0,"));
        let cells: Vec<f64> = lines[2].split(',').map(|c| c.parse().unwrap()).collect();
        assert_eq!(cells[2], 1.5f64.exp());
        assert_eq!(cells[3], 1.5);
    }
}
