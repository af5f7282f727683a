//! Choosing a scoring backend from `--backend auto|gpu|cpu`, in one place, so every
//! command picks the same way and says why once.

use super::cpu::CpuEngine;
use super::gpu::{list_adapters, AdapterPreference, GpuContext, GpuEngine};
use super::ScoreEngine;
use crate::{Error, Result};

/// What `--backend` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum BackendChoice {
    /// wgpu on a hardware GPU; otherwise the CPU engine, with a notice.
    #[default]
    Auto,
    /// wgpu on any adapter, a CPU one such as lavapipe included; an error where none exists.
    Gpu,
    /// The CPU engine.
    Cpu,
}

/// Builds the engine `choice` selects, with an optional one-line notice for the user
/// (only `auto` falling back to the CPU engine prints one).
pub fn make_engine(choice: BackendChoice) -> Result<(Box<dyn ScoreEngine>, Option<String>)> {
    match choice {
        BackendChoice::Cpu => Ok((Box::new(CpuEngine::default()), None)),
        BackendChoice::Gpu => {
            let ctx = GpuContext::new(AdapterPreference::Any).map_err(|e| match e {
                Error::Gpu(why) => Error::Gpu(format!("--backend gpu: {why}")),
                other => other,
            })?;
            Ok((Box::new(GpuEngine::from_context(ctx)?), None))
        }
        BackendChoice::Auto => match GpuContext::new(AdapterPreference::HardwareOnly)
            .and_then(GpuEngine::from_context)
        {
            Ok(engine) => Ok((Box::new(engine), None)),
            Err(e) => Ok((Box::new(CpuEngine::default()), Some(fallback_notice(&e)))),
        },
    }
}

/// The one notice `auto` prints when it falls back to the CPU engine.
fn fallback_notice(err: &Error) -> String {
    let cpu_adapters: Vec<String> = list_adapters()
        .iter()
        .map(|a| a.get_info())
        .filter(|i| i.device_type == wgpu::DeviceType::Cpu)
        .map(|i| i.name)
        .collect();
    let why = match err {
        Error::Gpu(why) if why.starts_with("no hardware GPU adapter") => match cpu_adapters.first()
        {
            Some(name) => format!("no hardware GPU adapter (found {name})"),
            None => why.clone(),
        },
        other => other.to_string(),
    };
    format!(
        "notice: {why}; using the CPU engine, which is faster than a CPU Vulkan driver; \
         pass --backend gpu to force wgpu"
    )
}
