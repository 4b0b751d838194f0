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

use crate::error::{PermapError, Result};

/// The one of `all` whose `name` is `s` (ignoring ASCII case), or an error naming `what` and the
/// names it takes ("expected a, b or c"): the `FromStr` of every named choice.
pub(crate) fn parse_named<T: Copy>(all: &[T], name: fn(T) -> &'static str, s: &str, what: &str) -> Result<T> {
    all.iter().copied().find(|&v| name(v).eq_ignore_ascii_case(s)).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|&v| name(v)).collect();
        let expected = match names.split_last() {
            Some((last, [])) => last.to_string(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        };
        PermapError::InvalidRequest(format!("unknown {what} {s:?}; expected {expected}"))
    })
}
