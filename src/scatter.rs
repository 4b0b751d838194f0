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
