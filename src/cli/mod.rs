//! The command-line tool's modules (binary only): one module per subcommand, plus rendering and I/O.

pub mod bench;
pub mod calibrate;
pub mod common;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod heatmap;
pub mod info;
pub mod map;
pub mod npy;
pub mod output;
pub mod plan;
pub mod plan_horizon;
pub mod verify;
