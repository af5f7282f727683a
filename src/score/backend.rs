//! Choosing a scoring backend from `--backend auto|gpu|cpu|cpu-f32`, in one place, so
//! every command picks the same way and says why once.

use super::amx::{AmxEngine, NO_AMX_ENV};
use super::cpu::CpuEngine;
#[cfg(feature = "gpu")]
use super::gpu::{list_adapters, AdapterPreference, GpuContext, GpuEngine};
use super::ScoreEngine;
#[cfg(feature = "gpu")]
use crate::GpuError;
use crate::{Error, Result};

/// What `--backend` asks for. A build without the `gpu` feature refuses `gpu` in one line,
/// and `auto` there is the fp32 CPU engine, with a notice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// wgpu on a hardware GPU; otherwise the fp32 CPU engine, with a notice.
    #[default]
    Auto,
    /// wgpu on any adapter, a CPU one such as lavapipe included; an error where none exists.
    Gpu,
    /// The fastest exact CPU engine: AMX bf16 where the CPU and oneDNN allow it, otherwise
    /// the fp32 engine; one notice says which.
    Cpu,
    /// The fp32 CPU engine, always.
    CpuF32,
}

impl BackendChoice {
    pub const ALL: [BackendChoice; 4] = [
        BackendChoice::Auto,
        BackendChoice::Gpu,
        BackendChoice::Cpu,
        BackendChoice::CpuF32,
    ];

    /// The name `--backend` and the experiment file's `backend` take.
    pub fn name(self) -> &'static str {
        match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Gpu => "gpu",
            BackendChoice::Cpu => "cpu",
            BackendChoice::CpuF32 => "cpu-f32",
        }
    }

    /// The choice named `name` (as [`Self::name`] spells it).
    pub fn from_name(name: &str) -> Option<BackendChoice> {
        <Self as crate::util::choice::Choice>::from_choice_name(name)
    }
}

crate::util::choice::named_choice!(BackendChoice, {
    BackendChoice::Auto => "wgpu on a hardware GPU; otherwise the fp32 CPU engine, with a notice",
    BackendChoice::Gpu => "wgpu on any adapter, a CPU one such as lavapipe included; an error where none exists",
    BackendChoice::Cpu => "The fastest exact CPU engine: AMX bf16 where the CPU and oneDNN allow it, otherwise the fp32 engine; one notice says which",
    BackendChoice::CpuF32 => "The fp32 CPU engine, always",
});

/// The fastest exact CPU engine and the one notice saying which it is: the AMX bf16 engine
/// unless `REEFSCOUT_NO_AMX=1`, AMX is absent or oneDNN cannot load; else the fp32 one.
pub fn make_cpu_engine() -> (Box<dyn ScoreEngine>, String) {
    if std::env::var(NO_AMX_ENV).is_ok_and(|v| !v.is_empty() && v != "0") {
        return (
            Box::new(CpuEngine::default()),
            format!("notice: {NO_AMX_ENV} is set; scoring on the fp32 CPU engine"),
        );
    }
    match AmxEngine::new() {
        Ok(engine) => {
            let notice = format!(
                "notice: scoring on the CPU in bf16 on AMX (oneDNN {} from {}), decisions re-checked exactly",
                engine.dnnl().version_string(),
                engine.dnnl().path().display()
            );
            (Box::new(engine), notice)
        }
        Err(e) => (
            Box::new(CpuEngine::default()),
            format!("notice: no AMX bf16 scoring ({e}); using the fp32 CPU engine"),
        ),
    }
}

/// Builds the engine `choice` selects, with an optional one-line notice for the user
/// (`cpu` says which CPU engine it picked; `auto` says so when it falls back to the CPU).
pub fn make_engine(choice: BackendChoice) -> Result<(Box<dyn ScoreEngine>, Option<String>)> {
    match choice {
        BackendChoice::CpuF32 => Ok((Box::new(CpuEngine::default()), None)),
        BackendChoice::Cpu => {
            let (engine, notice) = make_cpu_engine();
            Ok((engine, Some(notice)))
        }
        #[cfg(not(feature = "gpu"))]
        BackendChoice::Gpu => Err(Error::not_built("--backend", "gpu", "gpu")),
        #[cfg(not(feature = "gpu"))]
        BackendChoice::Auto => Ok((
            Box::new(CpuEngine::default()),
            Some(
                "notice: this reefscout was built without the gpu feature; using the CPU engine"
                    .to_string(),
            ),
        )),
        #[cfg(feature = "gpu")]
        BackendChoice::Gpu => {
            let ctx = GpuContext::new(AdapterPreference::Any).map_err(|e| match e {
                Error::Gpu(why) => Error::gpu(format!("--backend gpu: {why}")),
                other => other,
            })?;
            Ok((Box::new(GpuEngine::from_context(ctx)?), None))
        }
        #[cfg(feature = "gpu")]
        BackendChoice::Auto => match GpuContext::new(AdapterPreference::HardwareOnly)
            .and_then(GpuEngine::from_context)
        {
            Ok(engine) => Ok((Box::new(engine), None)),
            // The fp32 engine: inside the simulator the AMX engine's f32 re-check of its
            // class maxima costs about what its GEMM saves (one protocol unit at d = 768:
            // 496 s on `cpu`, 428 s on `cpu-f32`), so `auto` keeps fp32; `cpu` picks AMX.
            Err(e) => Ok((Box::new(CpuEngine::default()), Some(fallback_notice(&e)))),
        },
    }
}

/// The one notice `auto` prints when it falls back to the CPU engine.
#[cfg(feature = "gpu")]
fn fallback_notice(err: &Error) -> String {
    let cpu_adapters: Vec<String> = list_adapters()
        .iter()
        .map(|a| a.get_info())
        .filter(|i| i.device_type == wgpu::DeviceType::Cpu)
        .map(|i| i.name)
        .collect();
    let why = match err {
        Error::Gpu(why @ GpuError::NoHardwareAdapter { .. }) => match cpu_adapters.first() {
            Some(name) => format!("no hardware GPU adapter (found {name})"),
            None => why.to_string(),
        },
        other => other.to_string(),
    };
    format!(
        "notice: {why}; using the CPU engine, which is faster than a CPU Vulkan driver; \
         pass --backend gpu to force wgpu"
    )
}
