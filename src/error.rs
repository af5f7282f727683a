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

    /// A setting out of range; a huge or tiny number is shown compactly ([`compact_number`]).
    pub fn config(field: impl Into<String>, value: impl ToString, why: impl Into<String>) -> Self {
        Error::Config {
            field: field.into(),
            value: compact_number(value.to_string()),
            why: why.into(),
        }
    }

    /// `flag value` needs a cargo feature this build left out.
    pub fn not_built(flag: &str, value: &str, feature: &str) -> Self {
        Error::config(
            flag,
            value,
            format!("this reefscout was built without the {feature} feature"),
        )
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

/// A list setting as the user types it, comma-separated (`0.3,0.1`), for an error's value.
pub fn typed_list<T: ToString>(items: &[T]) -> String {
    items
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// `text` unchanged, unless it is a number written in more than 16 characters (`1e300` as
/// f64 prints 301 digits): then its exponent form to 6 significant figures, trailing zeros
/// dropped (`1e300`, `1.84467e19`, `3e-1`).
pub fn compact_number(text: String) -> String {
    if text.len() <= 16 {
        return text;
    }
    let Ok(v) = text.parse::<f64>() else {
        return text;
    };
    if !v.is_finite() {
        return text;
    }
    let e = format!("{v:.5e}");
    let (mantissa, exponent) = e.split_once('e').unwrap_or((&e, "0"));
    let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
    format!("{mantissa}e{exponent}")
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
    #[test]
    fn huge_and_tiny_numbers_print_compactly() {
        use super::compact_number as c;
        assert_eq!(c(1e300f64.to_string()), "1e300");
        assert_eq!(c(u64::MAX.to_string()), "1.84467e19");
        assert_eq!(c(1.5e-20f64.to_string()), "1.5e-20");
        assert_eq!(c("0.30000000000000004".into()), "3e-1");
        // Short numbers and words stay as written.
        assert_eq!(c("123456789012".into()), "123456789012");
        assert_eq!(c("0.000001".into()), "0.000001");
        assert_eq!(c("a name that is long".into()), "a name that is long");
        let e = super::Error::config("--site-m", 1e300f64, "must be small").to_string();
        assert_eq!(e, "invalid setting --site-m=1e300: must be small");
    }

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
