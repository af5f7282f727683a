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
    Gpu(GpuError),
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

/// An error and its causes as one line, `outer: cause: …`, where a cause whose text its
/// outer message already ends with (an I/O error that prints its OS error, then carries it
/// as its source) is said once, and line breaks inside messages become spaces.
pub fn one_line(err: &(dyn std::error::Error + 'static)) -> String {
    let mut line = String::new();
    let mut next = Some(err);
    while let Some(e) = next {
        let text = e.to_string().replace(['\r', '\n'], " ");
        if !line.ends_with(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
        next = e.source();
    }
    line
}

/// Why the GPU backend is unavailable or failed.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No wgpu adapter at all.
    #[error(
        "no wgpu adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers for lavapipe)"
    )]
    NoAdapter,
    /// Only CPU adapters (such as lavapipe), where a hardware GPU was asked for.
    #[error("no hardware GPU adapter (found {found})")]
    NoHardwareAdapter { found: String },
    /// A device request, validation error, out-of-memory or lost device, in words.
    #[error("{0}")]
    Failed(String),
}

impl Error {
    /// A GPU failure described in words.
    pub fn gpu(why: impl Into<String>) -> Self {
        Error::Gpu(GpuError::Failed(why.into()))
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_error_said_once() {
        let e = Error::io(
            "read",
            "/x/site.toml",
            std::io::Error::from(std::io::ErrorKind::NotFound),
        );
        let wrapped = anyhow::Error::from(e).context("loading the site");
        let line = one_line(wrapped.as_ref());
        assert_eq!(line.matches("entity not found").count(), 1, "{line}");
        assert!(
            line.starts_with("loading the site: read /x/site.toml: "),
            "{line}"
        );
    }
}
