//! Parallel writes into disjoint slots of one output (a counting sort's scatter, a permuted
//! result): tasks share the output and each writes only its own slots.

use std::marker::PhantomData;
use std::mem::MaybeUninit;

/// An output that parallel tasks write slot by slot; the caller guarantees that no two tasks
/// write the same slot.
pub struct DisjointSlots<'a, T> {
    ptr: *mut T,
    len: usize,
    _out: PhantomData<&'a mut [T]>,
}

// SAFETY: tasks write disjoint slots (the contract of `write`), and the output stays mutably
// borrowed for as long as it is shared.
unsafe impl<T: Send> Sync for DisjointSlots<'_, T> {}

impl<'a, T> DisjointSlots<'a, T> {
    pub fn new(out: &'a mut [T]) -> DisjointSlots<'a, T> {
        DisjointSlots { ptr: out.as_mut_ptr(), len: out.len(), _out: PhantomData }
    }

    /// Over the `len` slots from `ptr` (memory that may be written but not read: a mapped
    /// buffer's write-only view).
    ///
    /// # Safety
    /// `ptr` must be aligned and valid for writes of `len` values for `'a`, and nothing else may
    /// access that memory meanwhile.
    pub unsafe fn from_raw(ptr: *mut T, len: usize) -> DisjointSlots<'a, T> {
        DisjointSlots { ptr, len, _out: PhantomData }
    }

    /// How many slots there are.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no slots.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Over memory not yet initialised (a `Vec`'s spare capacity).
    pub fn uninit(out: &'a mut [MaybeUninit<T>]) -> DisjointSlots<'a, T> {
        DisjointSlots { ptr: out.as_mut_ptr().cast(), len: out.len(), _out: PhantomData }
    }

    /// Writes `value` into slot `i` (without dropping what was there).
    ///
    /// # Safety
    /// No other task may read or write slot `i` while the output is shared.
    #[inline(always)]
    pub unsafe fn write(&self, i: usize, value: T) {
        assert!(i < self.len, "slot {i} of {}", self.len);
        // SAFETY: in bounds (asserted); exclusive by the caller's promise.
        unsafe { self.ptr.add(i).write(value) };
    }
}

/// The memory of [`counting_sort`], kept between calls.
#[derive(Clone, Debug, Default)]
pub struct SortScratch {
    keys: Vec<u32>,
    /// Per part and key: the next slot.
    next: Vec<u32>,
}

/// Items `0..n` sorted stably by `key(i)` (below `n_keys`) into `out` as `item(i)`, in parallel:
/// the keys and a histogram per part of `0..n`, then every part writes its items into its own
/// slots, reading its part in order. `starts` receives, per key, the first slot of its items, and
/// `n` at the end (`n_keys + 1` entries).
pub fn counting_sort<T: Send>(
    n: usize,
    n_keys: usize,
    key: impl Fn(usize) -> u32 + Sync,
    item: impl Fn(usize) -> T + Sync,
    scratch: &mut SortScratch,
    out: &mut Vec<T>,
    starts: &mut Vec<u32>,
) {
    out.clear();
    out.reserve(n);
    let slots = DisjointSlots::uninit(&mut out.spare_capacity_mut()[..n]);
    // SAFETY: `counting_sort_with` hands every slot of 0..n to exactly one call.
    counting_sort_with(n, n_keys, key, scratch, starts, || (), |_, i, slot| unsafe { slots.write(slot, item(i)) });
    // SAFETY: the slots of all parts and keys cover 0..n exactly once, so all n were written.
    unsafe { out.set_len(n) };
}

/// The slots of [`counting_sort`] without its output: calls `place(state, i, slot)` once for
/// every item `i`, the slots being a permutation of `0..n` (sorted stably by key), each part of
/// `0..n` in order on one task with a `state` of its own (from `part_state`), and returns the
/// parts' states in order.
pub fn counting_sort_with<S: Send>(
    n: usize,
    n_keys: usize,
    key: impl Fn(usize) -> u32 + Sync,
    scratch: &mut SortScratch,
    starts: &mut Vec<u32>,
    part_state: impl Fn() -> S + Sync,
    place: impl Fn(&mut S, usize, usize) + Sync,
) -> Vec<S> {
    use rayon::prelude::*;
    assert!(n <= u32::MAX as usize, "a counting sort of {n} items exceeds u32 slots");
    let part = n.div_ceil(rayon::current_num_threads()).max(4096);
    let n_parts = n.div_ceil(part);
    let SortScratch { keys, next } = scratch;
    keys.clear();
    keys.par_extend((0..n).into_par_iter().with_min_len(4096).map(&key));
    next.clear();
    next.resize(n_parts * n_keys, 0);
    next.par_chunks_mut(n_keys).zip(keys.par_chunks(part)).for_each(|(counts, keys)| {
        for &k in keys {
            counts[k as usize] += 1;
        }
    });
    // Each part's first slot per key: keys in order, parts in order within a key (stable).
    starts.clear();
    let mut slot = 0;
    for k in 0..n_keys {
        starts.push(slot);
        for p in 0..n_parts {
            let count = next[p * n_keys + k];
            next[p * n_keys + k] = slot;
            slot += count;
        }
    }
    starts.push(slot);
    let keys = &keys[..];
    next.par_chunks_mut(n_keys)
        .enumerate()
        .map(|(p, next)| {
            let mut state = part_state();
            for i in p * part..((p + 1) * part).min(n) {
                let slot = &mut next[keys[i] as usize];
                place(&mut state, i, *slot as usize);
                *slot += 1;
            }
            state
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counting_sort_is_a_stable_sort() {
        for n in [0usize, 1, 5, 4096, 4097, 50_000] {
            let key = |i: usize| ((i * 7919) % 13) as u32;
            let (mut scratch, mut out, mut starts) = (SortScratch::default(), Vec::new(), Vec::new());
            counting_sort(n, 13, key, |i| i, &mut scratch, &mut out, &mut starts);
            let mut expected: Vec<usize> = (0..n).collect();
            expected.sort_by_key(|&i| key(i));
            assert_eq!(out, expected, "n = {n}");
            assert_eq!(starts.len(), 14);
            for k in 0..13 {
                assert!(out[starts[k] as usize..starts[k + 1] as usize].iter().all(|&i| key(i) == k as u32));
            }
        }
    }
}
