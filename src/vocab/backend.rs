//! Which evaluator runs a request: a GPU adapter, the fast CPU path, or whichever is there.

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};

/// Which evaluator to use: `auto` takes a GPU adapter when there is one and the fast CPU path
/// otherwise; `gpu` requires an adapter; `cpu` is the fast CPU path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum BackendChoice {
    /// A GPU adapter when there is one, the fast CPU path otherwise.
    #[default]
    Auto,
    /// The GPU path; an error when there is no adapter.
    Gpu,
    /// The fast CPU path (all cores).
    Cpu,
}

impl BackendChoice {
    /// Every choice, in the order the help text lists them.
    pub const ALL: [BackendChoice; 3] = [BackendChoice::Auto, BackendChoice::Gpu, BackendChoice::Cpu];

    /// The name the command line and [`FromStr`] use: `auto`, `gpu` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Gpu => "gpu",
            BackendChoice::Cpu => "cpu",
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
        BackendChoice::ALL
            .into_iter()
            .find(|b| b.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| PermapError::InvalidRequest(format!("unknown backend {s:?}; expected auto, gpu or cpu")))
    }
}
