//! The experiment's files: `steps.csv` (every record), `means.csv` (the per-step means over
//! environments that the plots show), `summary.json`, and the PNG plots (feature `cli`).

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{PermapError, Result};
use crate::sim::records::{ExperimentResults, StepRecord, step_means};

/// The header of `steps.csv`.
pub const STEPS_HEADER: &str = "task,method,env,step,x,y,heading,utility,in_view,measured,missed,hidden,occlusion_hits,light_hits,mean_psi,mean_gamma,mean_noise_ratio,under_modelled,rejected,nees,rmse,confidence,accuracy";

/// The header of `means.csv`.
pub const MEANS_HEADER: &str = "task,method,step,nees,rmse,confidence,accuracy,occlusion_hits,light_hits";

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_default()
}

/// `steps.csv`: one row per (task, method, environment, step), in that order; metrics a task does
/// not have are empty.
pub fn steps_csv(records: &[StepRecord]) -> String {
    let mut s = String::with_capacity(records.len() * 160);
    s.push_str(STEPS_HEADER);
    s.push('\n');
    for r in records {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.task.name(),
            r.method.name(),
            r.env,
            r.step,
            r.pose.position.x,
            r.pose.position.y,
            r.pose.yaw,
            r.utility,
            r.in_view,
            r.measured,
            r.missed,
            r.hidden,
            r.occlusion_hits,
            r.light_hits,
            r.mean_psi,
            r.mean_gamma,
            r.mean_noise_ratio,
            r.under_modelled,
            r.rejected,
            opt(r.nees),
            opt(r.rmse),
            opt(r.confidence),
            opt(r.accuracy)
        );
    }
    s
}

/// `means.csv`: per (task, method, step), the means over environments of the metrics and of the
/// hit counts.
pub fn means_csv(records: &[StepRecord]) -> String {
    let nees = step_means(records, |r| r.nees);
    let rmse = step_means(records, |r| r.rmse);
    let conf = step_means(records, |r| r.confidence);
    let acc = step_means(records, |r| r.accuracy);
    let occ = step_means(records, |r| Some(r.occlusion_hits as f64));
    let light = step_means(records, |r| Some(r.light_hits as f64));
    let find = |v: &[(crate::vocab::Task, crate::sim::config::Method, usize, f64)],
                key: &(crate::vocab::Task, crate::sim::config::Method, usize)| {
        v.iter().find(|(t, m, s, _)| (*t, *m, *s) == *key).map(|x| x.3)
    };
    let mut s = String::new();
    s.push_str(MEANS_HEADER);
    s.push('\n');
    for (t, m, step, o) in &occ {
        let key = (*t, *m, *step);
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{}",
            t.name(),
            m.name(),
            step,
            opt(find(&nees, &key)),
            opt(find(&rmse, &key)),
            opt(find(&conf, &key)),
            opt(find(&acc, &key)),
            o,
            opt(find(&light, &key))
        );
    }
    s
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| PermapError::io(path, e))
}

/// Writes every file of the experiment into `out_dir` (created if missing).
pub fn write_all(results: &ExperimentResults, out_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(out_dir).map_err(|e| PermapError::io(out_dir, e))?;
    write(&out_dir.join("steps.csv"), &steps_csv(&results.records))?;
    write(&out_dir.join("means.csv"), &means_csv(&results.records))?;
    let json = serde_json::to_string_pretty(&results.summary.to_json())
        .map_err(|e| PermapError::InvalidRequest(format!("summary JSON: {e}")))?;
    write(&out_dir.join("summary.json"), &(json + "\n"))?;
    #[cfg(feature = "plots")]
    if results.config.plots {
        crate::sim::plots::write_plots(results, out_dir)?;
    }
    Ok(())
}
