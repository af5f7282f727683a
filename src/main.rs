//! The `reefscout` binary: parses the command line, runs it, and prints any error as one
//! line with a non-zero exit code.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    #[cfg(feature = "gpu")]
    quiet_vulkan_loader();
    let cli = reefscout::cli::Cli::parse();
    match reefscout::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let err: &(dyn std::error::Error + 'static) = err.as_ref();
            eprintln!("error: {}", reefscout::error::one_line(err));
            ExitCode::FAILURE
        }
    }
}

/// Mesa's Vulkan drivers print "XDG_RUNTIME_DIR is invalid or not set" on stderr while
/// adapters are enumerated, which reads like an error of ours on headless machines. Where
/// the variable is unset, point it at a private empty directory; compute needs nothing
/// there. Runs first, before any thread exists.
#[cfg(feature = "gpu")]
fn quiet_vulkan_loader() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join("reefscout-runtime");
    if std::fs::create_dir_all(&dir).is_ok() {
        std::env::set_var("XDG_RUNTIME_DIR", &dir);
    }
}
