//! Which target(s) a grid or a map shows: one target, or a reduction of `Ψ` over all of them.

use std::str::FromStr;

use crate::error::{PermapError, Result};

/// How a grid combines the targets: one chosen target, or a reduction of `Ψ` over all of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetSelection {
    Target(usize),
    Reduce(Reduction),
}

/// A reduction of `Ψ` over targets. `Mean` is the mean of `Ψ` (returned as `ln(mean Ψ)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Reduction {
    /// The smallest Ψ over targets.
    Min,
    /// The largest Ψ over targets.
    Max,
    /// The mean of Ψ over targets (ln of the mean for ln Ψ).
    Mean,
}

impl Reduction {
    /// Every reduction.
    pub const ALL: [Reduction; 3] = [Reduction::Min, Reduction::Max, Reduction::Mean];

    /// The name the command line and [`FromStr`] use: `min`, `max` or `mean`.
    pub fn name(self) -> &'static str {
        match self {
            Reduction::Min => "min",
            Reduction::Max => "max",
            Reduction::Mean => "mean",
        }
    }
}

impl FromStr for Reduction {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Self> {
        Reduction::ALL
            .into_iter()
            .find(|r| r.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| PermapError::InvalidRequest(format!("unknown reduction {s:?}; expected min, max or mean")))
    }
}
