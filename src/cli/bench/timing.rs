//! The timing of a benchmark row: the median of repeated runs after a warm-up.

use std::time::Instant;

use permap::Result;

/// The median of `repeats` runs of `f` after one warm-up run.
pub(super) fn median_seconds(repeats: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(|a, b| a.total_cmp(b));
    Ok(times[times.len() / 2])
}
