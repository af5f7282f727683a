//! Which runtime runs the model, at which precision (`embed --runtime ort|openvino
//! --precision f32|bf16`), and the one [`Runner`] that `embed` drives whichever it is. The
//! preprocessing before it and the patch-token slicing inside it are shared, so only the
//! runtime differs between stores; the store records the pair ([`Inference`]).

use super::onnx::{self, PatchTokens};
use super::openvino;
use crate::{Error, Result};
use std::path::Path;

/// The runtime that runs the ONNX model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Runtime {
    /// ONNX Runtime's CPU provider (f32 only).
    #[default]
    Ort,
    /// OpenVINO's CPU plugin (f32, or bf16 on AMX / AVX-512 BF16).
    #[value(name = "openvino")]
    OpenVino,
}

impl Runtime {
    pub fn name(self) -> &'static str {
        match self {
            Runtime::Ort => "ort",
            Runtime::OpenVino => "openvino",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "ort" => Some(Runtime::Ort),
            "openvino" => Some(Runtime::OpenVino),
            _ => None,
        }
    }
}

/// The precision the model's arithmetic runs in (inputs and outputs stay f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Precision {
    #[default]
    F32,
    Bf16,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }
    /// `f32`/`bf16`, as written on the command line, in the store and by OpenVINO.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "f32" => Some(Precision::F32),
            "bf16" => Some(Precision::Bf16),
            _ => None,
        }
    }
}

/// A runtime and a precision: what made a store's rows. The default, ONNX Runtime in f32,
/// is what every store made before these fields existed was made with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Inference {
    pub runtime: Runtime,
    pub precision: Precision,
}

impl Inference {
    pub fn new(runtime: Runtime, precision: Precision) -> Self {
        Self { runtime, precision }
    }
    /// Refuses a pair no runtime here runs: ONNX Runtime's CPU provider has no bf16 mode
    /// on x86, so `--precision bf16` needs `--runtime openvino`.
    pub fn check(self) -> Result<Self> {
        if self == Self::new(Runtime::Ort, Precision::Bf16) {
            return Err(Error::config(
                "--precision",
                "bf16",
                "needs --runtime openvino (ONNX Runtime's CPU provider runs f32 only)",
            ));
        }
        Ok(self)
    }
    /// `ort f32`, `openvino bf16`, for messages.
    pub fn describe(self) -> String {
        format!("{} {}", self.runtime.name(), self.precision.name())
    }
}

/// An open model on one runtime, with its interface checked.
pub enum Runner {
    Ort(Box<onnx::Model>),
    OpenVino(Box<openvino::Model>),
}

impl Runner {
    /// Opens `path` on `inference.runtime`. OpenVINO also fixes the input to `batch` (the
    /// model's own fixed batch wins, as [`Runner::fixed_batch`] reports).
    pub fn open(
        path: &Path,
        size: usize,
        patch: usize,
        batch: usize,
        inference: Inference,
    ) -> Result<Self> {
        let inference = inference.check()?;
        Ok(match inference.runtime {
            Runtime::Ort => Runner::Ort(Box::new(onnx::Model::open(path, size, patch)?)),
            Runtime::OpenVino => Runner::OpenVino(Box::new(openvino::Model::open(
                path,
                size,
                patch,
                batch,
                inference.precision,
            )?)),
        })
    }

    /// The batch the model's input is fixed to, if its first axis is static.
    pub fn fixed_batch(&self) -> Option<usize> {
        match self {
            Runner::Ort(m) => m.fixed_batch(),
            Runner::OpenVino(m) => m.fixed_batch(),
        }
    }

    /// What runs: for OpenVINO, the precision the compiled model reports.
    pub fn inference(&self) -> Inference {
        match self {
            Runner::Ort(_) => Inference::new(Runtime::Ort, Precision::F32),
            Runner::OpenVino(m) => Inference::new(Runtime::OpenVino, m.precision),
        }
    }

    /// Threads the runtime uses inside the model.
    pub fn intra_threads(&self) -> usize {
        match self {
            Runner::Ort(m) => m.intra_threads,
            Runner::OpenVino(m) => m.intra_threads,
        }
    }

    /// Runs `images` preprocessed images (`pixels` is `[batch, 3, size, size]`, zero
    /// padding after the images) and returns their patch tokens.
    pub fn run(&mut self, pixels: &[f32], images: usize) -> Result<PatchTokens> {
        match self {
            Runner::Ort(m) => m.run(pixels, images),
            Runner::OpenVino(m) => m.run(pixels, images),
        }
    }
}
