//! Which evaluator runs a request: a GPU adapter, the fast CPU path, the `f64` reference, or
//! whichever of the first two is there.

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};

/// Which evaluator to use: `auto` takes a GPU adapter when there is one and the fast CPU path
/// otherwise; `gpu` requires an adapter; `cpu` is the fast CPU path; `reference` the `f64` model
/// (slow; the truth the other paths are checked against).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum BackendChoice {
    /// A GPU adapter when there is one, the fast CPU path otherwise.
    #[default]
    Auto,
    /// The GPU path; an error when there is no adapter.
    Gpu,
    /// The fast CPU path (all cores).
    Cpu,
    /// The `f64` reference (MODEL.md), much slower.
    Reference,
}

impl BackendChoice {
    /// Every choice, in the order the help text lists them.
    pub const ALL: [BackendChoice; 4] = [BackendChoice::Auto, BackendChoice::Gpu, BackendChoice::Cpu, BackendChoice::Reference];

    /// The name the command line and [`FromStr`] use: `auto`, `gpu`, `cpu` or `reference`.
    pub fn name(self) -> &'static str {
        match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Gpu => "gpu",
            BackendChoice::Cpu => "cpu",
            BackendChoice::Reference => "reference",
        }
    }
}

impl fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BackendChoice {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Self> {
        super::parse_named(&BackendChoice::ALL, BackendChoice::name, s, "backend")
    }
}
