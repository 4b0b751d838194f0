//! The memory a request may take: what the machine has available (`MemAvailable` of
//! `/proc/meminfo` on Linux), or a smaller limit the caller sets. A request larger than that is
//! refused before anything is allocated, instead of being killed or aborted on allocation.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{PermapError, Result};

/// The process-wide limit of [`set_process_memory_limit`] (`u64::MAX`: none).
static PROCESS_LIMIT: AtomicU64 = AtomicU64::new(u64::MAX);

/// Caps every request of this process (Evaluator requests, map files, experiments) at `bytes`, as
/// the command line's `--max-memory` does; `None` removes the cap.
pub fn set_process_memory_limit(bytes: Option<u64>) {
    PROCESS_LIMIT.store(bytes.unwrap_or(u64::MAX), Ordering::Relaxed);
}

/// The limit of [`set_process_memory_limit`], if one is set.
pub fn process_memory_limit() -> Option<u64> {
    let l = PROCESS_LIMIT.load(Ordering::Relaxed);
    (l != u64::MAX).then_some(l)
}

/// The bytes this machine can still give a process without swapping (Linux `MemAvailable`), if
/// known.
pub fn available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// Requests up to this size are not checked against the machine (reading `/proc/meminfo` would cost
/// more than a small request itself).
const UNCHECKED_BYTES: u128 = 64 << 20;

/// Checks that a request taking `bytes` for `what` fits in the smallest of `limit`, the process's
/// limit and the memory available.
pub fn check(bytes: u128, limit: Option<u64>, what: &str) -> Result<()> {
    let limit = match (limit, process_memory_limit()) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    let machine = if bytes > UNCHECKED_BYTES { available() } else { None };
    let (budget, source) = match (limit, machine) {
        (Some(l), Some(a)) if a < l => (a, "available on this machine"),
        (Some(l), _) => (l, "the memory limit"),
        (None, Some(a)) => (a, "available on this machine"),
        (None, None) => return Ok(()),
    };
    if bytes > budget as u128 {
        return Err(PermapError::OutOfMemory(format!("{what} needs {} and {} is {source}", human(bytes), human(budget as u128))));
    }
    Ok(())
}

/// `bytes` in binary units, e.g. `3.2 GiB`.
fn human(bytes: u128) -> String {
    let units = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 { format!("{bytes} bytes") } else { format!("{v:.1} {}", units[u]) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_read_and_limits_hold() {
        assert_eq!(human(512), "512 bytes");
        assert_eq!(human(3 << 30), "3.0 GiB");
        assert!(check(100, Some(1000), "x").is_ok());
        let err = check(900, Some(500), "a grid").unwrap_err().to_string();
        assert_eq!(err, "not enough memory: a grid needs 900 bytes and 500 bytes is the memory limit");
        let err = check(3 << 20, Some(1 << 20), "a grid").unwrap_err().to_string();
        assert_eq!(err, "not enough memory: a grid needs 3.0 MiB and 1.0 MiB is the memory limit");
        if let Some(a) = available() {
            assert!(a > 0);
            assert!(check(a as u128 * 2, None, "twice the machine").is_err());
        }
        assert!(check(UNCHECKED_BYTES, None, "a small request").is_ok());
    }
}
