//! `permap eval`: Ψ for every (candidate, target) pair of a candidate file, as CSV.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use crate::cli::common::{evaluator, load_scene};
use crate::cli::output;
use permap::BackendChoice;
use permap::scene::candidates::CandidateReader;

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

/// Candidates read and evaluated at a time: a file of any size takes constant memory.
const EVAL_BATCH: usize = 1 << 16;

/// The CSV header of SCENE.md's Ψ file.
const HEADER: &str = "candidate,target,psi,log_psi\n";

/// CSV rows from candidate-major `ln Ψ` values (`[c * targets + k]`) of candidates `first..`.
fn csv_rows(first: usize, log_psi: &[f32], targets: usize) -> String {
    let mut s = String::with_capacity(32 * log_psi.len());
    for (i, &l) in log_psi.iter().enumerate() {
        let l = l as f64;
        let _ = writeln!(s, "{},{},{},{}", first + i / targets, i % targets, l.exp(), l);
    }
    s
}

/// Beyond this `ln Ψ`, Ψ exceeds the range of `f32` and the fast paths hold only `ln Ψ` to the
/// tolerance (MODEL.md, the project note on numerics).
const LN_F32_MAX: f32 = 88.7;

/// `permap eval`: the candidates are read, evaluated and written batch by batch into a staged
/// file, which replaces `--out` only once the whole file has been read without an error.
pub fn run(args: &EvalArgs) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let mut reader = CandidateReader::open(&args.candidates, scene.dims)?;
    output::check_output_file(&args.out, "--out", &[])?;
    let mut ev = evaluator(args.backend)?;
    let mut out = output::Staged::create(&args.out)?;
    out.write(HEADER.as_bytes())?;
    let (mut cands, mut values) = (Vec::new(), Vec::new());
    let mut beyond_f32 = 0usize;
    loop {
        cands.clear();
        let first = reader.rows_read();
        if reader.read_into(EVAL_BATCH, &mut cands)? == 0 {
            break;
        }
        ev.log_psi_candidates_into(&scene, &cands, &mut values)?;
        beyond_f32 += values.iter().filter(|&&l| l > LN_F32_MAX).count();
        out.write(csv_rows(first, &values, scene.targets.len()).as_bytes())?;
    }
    if reader.rows_read() == 0 {
        bail!("{}: has no candidate rows", args.candidates.display());
    }
    output::commit_all(vec![out])?;
    let n = reader.rows_read();
    println!("{}: Ψ for {} candidates × {} targets ({})", args.out.display(), n, scene.targets.len(), ev.describe());
    if beyond_f32 > 0 && ev.backend() != BackendChoice::Reference {
        println!(
            "  note: ln Ψ > {LN_F32_MAX} (Ψ beyond f32's range) at {beyond_f32} pairs: there the f32 paths give ln Ψ to 1e-4 \
             relative and Ψ only to about ln Ψ · 1e-6 relative; --backend reference gives Ψ in f64"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_numbers_candidates_and_targets_and_round_trips() {
        let csv = format!("{HEADER}{}", csv_rows(0, &[0.0, 1.5, 0.25, 2.0], 2));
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
