//! `permap verify`: the GPU and fast CPU paths against the f64 reference on random scenes.

use anyhow::{Result, bail};
use clap::Args;

use crate::cli::common::evaluator;
use permap::{BackendChoice, Evaluator};

/// Arguments of `permap verify`.
#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// Number of random scenes (2D and 3D, every ablation and both profiles cycle every 32).
    #[arg(long, default_value_t = 32)]
    pub scenes: usize,
    /// The seed of the scenes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Paths to check: auto = the fast CPU path and the GPU when there is one; gpu = both, the GPU
    /// required; cpu = the fast CPU path only (reference is refused: it is what they are checked against).
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
}

/// `permap verify`.
pub fn run(args: &VerifyArgs) -> Result<()> {
    if args.scenes == 0 {
        bail!("--scenes must be at least 1");
    }
    let mut cpu = Evaluator::new(BackendChoice::Cpu)?;
    let mut gpu = match args.backend {
        BackendChoice::Reference => {
            bail!("--backend reference: verify checks the fast paths against the f64 reference; choose auto, gpu or cpu")
        }
        BackendChoice::Cpu => None,
        BackendChoice::Gpu => Some(evaluator(args.backend)?),
        BackendChoice::Auto => match Evaluator::new(BackendChoice::Gpu) {
            Ok(ev) => Some(ev),
            Err(e) => {
                println!("no GPU path to check ({e}); checking the fast CPU path only");
                None
            }
        },
    };
    println!("{}", cpu.describe());
    if let Some(g) = &gpu {
        println!("{}", g.describe());
    }
    let mut evaluators: Vec<&mut Evaluator> = vec![&mut cpu];
    if let Some(g) = gpu.as_mut() {
        evaluators.push(g);
    }
    let start = std::time::Instant::now();
    let report = permap::testkit::verify::run(args.scenes, args.seed, &mut evaluators)?;
    println!(
        "verify: {} random scenes, seed {}, tolerance |Δ| <= 1e-4·max(1, |ref|), boundary points excluded ({:.1} s)",
        report.scenes,
        report.seed,
        start.elapsed().as_secs_f64()
    );
    print!("{}", report.table());
    if report.passed() {
        println!("verify: PASS");
        Ok(())
    } else {
        let failed: Vec<String> =
            report.rows.iter().filter(|r| !r.passed()).map(|r| format!("{}/{}", r.path, r.workload)).collect();
        println!("verify: FAIL");
        bail!("verify failed on {}", failed.join(", "))
    }
}
