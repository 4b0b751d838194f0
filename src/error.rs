//! The library's error type: every failure says what was wrong, where, and what was expected.

use std::path::PathBuf;

/// Everything that can go wrong in the library.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PermapError {
    /// A scene (JSON) that is malformed or inconsistent. `source_name` is the file (or `<scene>`),
    /// `path` the JSON path of the offending field (`targets[3].position`).
    #[error("{source_name}: {path}: {message}")]
    Scene { source_name: String, path: String, message: String },

    /// A candidate file (CSV) that is malformed: `row` counts data rows from 1 (the header is row 0).
    #[error("{source_name}: row {row}, column {column}: {message}")]
    Candidates { source_name: String, row: usize, column: String, message: String },

    /// A map file (MAPS.md) that is missing, malformed or inconsistent: `file` is the file, `key` the
    /// YAML key, header field or element that is wrong (`image`, `occupied_thresh`, `vertex.x`...).
    #[error("{}: {key}: {message}", file.display())]
    Map { file: PathBuf, key: String, message: String },

    /// A measurement log (JSON Lines, LOG.md) that is malformed: `line` counts from 1, `field` is the
    /// JSON path of the offending field in that line (`z.range`).
    #[error("{source_name}: line {line}: {field}: {message}")]
    Log { source_name: String, line: usize, field: String, message: String },

    /// A request that is invalid in itself (a target index out of range, an empty grid...).
    #[error("invalid request: {0}")]
    InvalidRequest(String),

    /// A request too large for the chosen device, even when split.
    #[error("does not fit on the device: {0}")]
    DoesNotFit(String),

    /// A request that needs more memory than this machine (or the set limit) leaves it; refused
    /// before anything is allocated.
    #[error("not enough memory: {0}")]
    OutOfMemory(String),

    /// No GPU adapter was found when one was required.
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),

    /// A wgpu failure (device request, validation, mapping).
    #[error("GPU error: {0}")]
    Gpu(String),

    /// A numerical failure in an estimator (singular innovation covariance, underflowing belief).
    #[error("numerical failure: {0}")]
    Numerical(String),

    /// An I/O failure, naming the file.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// Shorthand for the library's results.
pub type Result<T> = std::result::Result<T, PermapError>;

impl PermapError {
    /// A scene error at `path` in the scene called `source_name`.
    pub fn scene(source_name: &str, path: impl Into<String>, message: impl Into<String>) -> Self {
        PermapError::Scene { source_name: source_name.to_string(), path: path.into(), message: message.into() }
    }

    /// A map-file error in `file` at `key`.
    pub fn map(file: impl Into<PathBuf>, key: impl Into<String>, message: impl Into<String>) -> Self {
        PermapError::Map { file: file.into(), key: key.into(), message: message.into() }
    }

    /// A measurement-log error at `field` of line `line` in the log called `source_name`.
    pub fn log(source_name: &str, line: usize, field: impl Into<String>, message: impl Into<String>) -> Self {
        PermapError::Log { source_name: source_name.to_string(), line, field: field.into(), message: message.into() }
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        PermapError::Io { path: path.into(), source }
    }
}
