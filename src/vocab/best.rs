//! The chosen candidate and the one argmax rule every path follows: the larger utility wins, a tie
//! goes to the lower index, and NaN never wins.

use crate::error::PermapError;

/// The chosen candidate: its index in the candidate list and its utility.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Best {
    pub index: usize,
    pub utility: f64,
}

/// Whether `(v1, i1)` beats `(v2, i2)`: a larger value, or an equal one at a lower index (twin of
/// `argmax_better` in utility.wgsl). NaN never wins.
#[inline(always)]
pub fn better<T: PartialOrd>(v1: T, i1: usize, v2: T, i2: usize) -> bool {
    v1 > v2 || (v1 == v2 && i1 < i2)
}

/// The largest of `values` and its index (ties: the lowest index; NaN is skipped), or `None` when
/// there is none (an empty or all-NaN slice).
pub fn argmax<T: Copy + PartialOrd + Into<f64>>(values: &[T]) -> Option<Best> {
    let mut best: Option<(T, usize)> = None;
    for (i, &u) in values.iter().enumerate() {
        #[allow(clippy::eq_op)]
        let is_nan = u != u;
        if is_nan {
            continue;
        }
        if best.is_none_or(|(v, j)| better(u, i, v, j)) {
            best = Some((u, i));
        }
    }
    best.map(|(v, i)| Best { index: i, utility: v.into() })
}

/// The error of every path when no candidate has a finite utility to choose.
pub(crate) fn no_finite_utility() -> PermapError {
    PermapError::Numerical("no candidate has a finite utility".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_prefers_the_lowest_index_and_skips_nan() {
        let b = argmax(&[1.0, f32::NAN, 3.0, 3.0, -1.0]).unwrap();
        assert_eq!((b.index, b.utility), (2, 3.0));
        assert!(argmax(&[f32::NAN]).is_none());
        assert!(argmax::<f32>(&[]).is_none());
    }
}
