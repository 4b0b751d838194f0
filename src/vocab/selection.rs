//! Which target(s) a grid or a map shows: one target, or a reduction of `Ψ` over all of them.

use std::str::FromStr;

use crate::error::{PermapError, Result};

/// How a grid combines the targets: one chosen target, or a reduction of `Ψ` over all of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetSelection {
    Target(usize),
    Reduce(Reduction),
}

impl TargetSelection {
    /// Checks that the selection names a target of a scene with `n_targets` targets.
    pub fn check(self, n_targets: usize) -> Result<()> {
        if let TargetSelection::Target(k) = self
            && k >= n_targets
        {
            return Err(PermapError::InvalidRequest(format!(
                "target {k} does not exist; the scene has {n_targets} targets (0..{})",
                n_targets.saturating_sub(1)
            )));
        }
        Ok(())
    }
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
        super::parse_named(&Reduction::ALL, Reduction::name, s, "reduction")
    }
}
