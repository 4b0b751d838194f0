//! The shared vocabulary: the task, the backend choice, the chosen candidate and its tie rule, and
//! which target(s) a grid shows. Every other module speaks these; they depend on nothing else.

pub mod backend;
pub mod best;
pub mod selection;
pub mod task;

pub use backend::BackendChoice;
pub use best::{Best, argmax, better};
pub use selection::{Reduction, TargetSelection};
pub use task::Task;
