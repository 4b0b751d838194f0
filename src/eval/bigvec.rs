//! Large result vectors on transparent huge pages, where the operating system offers them.
//!
//! A fresh 40 MB result (ln Ψ of 10⁶ candidates × 10 targets) is filled through ≈ 10 000 page
//! faults of 4 KiB; advised as huge pages before its first touch, through ≈ 20 (Linux with
//! `transparent_hugepage` in `madvise` or `always` mode; elsewhere a plain allocation):
//! BENCHMARKS.md#transparent-huge-pages-for-large-outputs.

/// Below this a vector is allocated plainly (no whole huge page inside it).
const ADVISE_FROM_BYTES: usize = 4 << 20;

/// `n` zeros (`f32`), on huge pages where possible.
pub fn zeroed_f32(n: usize) -> Vec<f32> {
    let v = vec![0.0f32; n];
    advise_huge_pages(v.as_ptr().cast(), n * size_of::<f32>());
    v
}

/// `v` made `n` values long for a caller that overwrites all of them: a vector too small is
/// replaced by [`zeroed_f32`] (on huge pages, so its first fill takes few page faults), otherwise
/// it keeps its memory.
pub fn resize_f32(v: &mut Vec<f32>, n: usize) {
    if v.capacity() < n {
        *v = zeroed_f32(n);
    } else {
        v.resize(n, 0.0);
    }
}

/// An empty vector with room for `n` values (`f32`), on huge pages where possible.
pub fn with_capacity_f32(n: usize) -> Vec<f32> {
    let v: Vec<f32> = Vec::with_capacity(n);
    advise_huge_pages(v.as_ptr().cast(), n * size_of::<f32>());
    v
}

/// Advises the whole 2 MiB pages inside `bytes` from `ptr` as huge pages (a hint: failure is
/// harmless and ignored).
#[cfg(target_os = "linux")]
fn advise_huge_pages(ptr: *const u8, bytes: usize) {
    const HUGE: usize = 2 << 20;
    if bytes < ADVISE_FROM_BYTES {
        return;
    }
    let start = (ptr as usize).next_multiple_of(HUGE);
    let end = (ptr as usize + bytes) & !(HUGE - 1);
    if end > start {
        // SAFETY: the range lies inside one live allocation; MADV_HUGEPAGE changes no contents.
        unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE) };
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_huge_pages(_ptr: *const u8, _bytes: usize) {}

#[cfg(test)]
mod tests {
    #[test]
    fn large_and_small_vectors_hold_what_they_should() {
        for n in [0usize, 10, 3 << 20] {
            let z = super::zeroed_f32(n);
            assert_eq!(z.len(), n);
            assert!(z.iter().all(|&x| x == 0.0));
            let mut v = super::with_capacity_f32(n);
            assert!(v.is_empty() && v.capacity() >= n);
            v.extend((0..n).map(|i| i as f32));
            assert!(v.iter().enumerate().all(|(i, &x)| x == i as f32));
            for m in [n / 2, n, n + 7] {
                let mut w = v.clone();
                super::resize_f32(&mut w, m);
                assert_eq!(w.len(), m);
            }
        }
    }
}
