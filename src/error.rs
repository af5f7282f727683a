//! One error type for the library, so every failure names the operation, the value and the
//! file or tensor it came from, and the binary can print it as a single line.

use std::path::PathBuf;

/// Everything the library can refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A tensor, vector or field holds a value the method cannot use (NaN, Inf, bad shape).
    #[error("invalid input {what}: {why}")]
    Input { what: String, why: String },
    /// A configuration value is out of range.
    #[error("invalid setting {field}={value}: {why}")]
    Config {
        field: String,
        value: String,
        why: String,
    },
    /// A file could not be read or written.
    #[error("{op} {}: {source}", path.display())]
    Io {
        op: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its contents are not what the format requires.
    #[error("{}: {why}", path.display())]
    Format { path: PathBuf, why: String },
    /// The GPU backend failed (no adapter, a validation error, out of memory, a lost device).
    #[error("gpu: {0}")]
    Gpu(String),
    /// ONNX Runtime is missing or could not be loaded; the message says how to install it.
    #[error("{0}")]
    Runtime(String),
}

impl Error {
    pub fn input(what: impl Into<String>, why: impl Into<String>) -> Self {
        Error::Input {
            what: what.into(),
            why: why.into(),
        }
    }

    pub fn config(field: impl Into<String>, value: impl ToString, why: impl Into<String>) -> Self {
        Error::Config {
            field: field.into(),
            value: value.to_string(),
            why: why.into(),
        }
    }

    pub fn io(op: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            op,
            path: path.into(),
            source,
        }
    }

    pub fn format(path: impl Into<PathBuf>, why: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            why: why.into(),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
