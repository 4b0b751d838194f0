//! The planning task: the metric (EKF) information gain or the semantic (categorical) one.

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};

/// The planning task: the metric (EKF) information gain or the semantic (categorical) one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Task {
    /// The metric (EKF) information gain.
    #[default]
    Metric,
    /// The semantic (categorical) information gain; needs `class_probs` on every target.
    Semantic,
}

impl Task {
    /// Both tasks, in their order of the outputs.
    pub const ALL: [Task; 2] = [Task::Metric, Task::Semantic];

    /// The name the command line, the JSON outputs and [`FromStr`] use: `metric` or `semantic`.
    pub fn name(self) -> &'static str {
        match self {
            Task::Metric => "metric",
            Task::Semantic => "semantic",
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Task {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Self> {
        super::parse_named(&Task::ALL, Task::name, s, "task")
    }
}
