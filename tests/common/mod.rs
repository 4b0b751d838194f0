//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod cli;
pub mod gpu;

use std::path::Path;
use std::process::{Command, Output};

/// Runs the built `permap` binary with `args` and extra environment variables.
pub fn permap_with_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_permap")).args(args).envs(env.iter().copied()).output().expect("the permap binary runs")
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}
