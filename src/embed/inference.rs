//! The one [`Runner`] that `embed` drives, whichever runtime runs the model at whichever
//! precision (`embed --runtime ort|openvino --precision f32|bf16`). The preprocessing
//! before it and the patch-token slicing inside it are shared, so only the runtime differs
//! between stores; the store records the pair ([`Inference`]).

use super::onnx::{self, PatchTokens};
#[cfg(feature = "openvino")]
use super::openvino;
use crate::store::provenance::{Inference, Precision, Runtime};
use crate::Result;
use std::path::Path;

/// An open model on one runtime, with its interface checked.
pub enum Runner {
    Ort(Box<onnx::Model>),
    #[cfg(feature = "openvino")]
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
            #[cfg(feature = "openvino")]
            Runtime::OpenVino => Runner::OpenVino(Box::new(openvino::Model::open(
                path,
                size,
                patch,
                batch,
                inference.precision,
            )?)),
            #[cfg(not(feature = "openvino"))]
            Runtime::OpenVino => {
                let _ = batch;
                return Err(crate::Error::not_built("--runtime", "openvino", "openvino"));
            }
        })
    }

    /// The batch the model's input is fixed to, if its first axis is static.
    pub fn fixed_batch(&self) -> Option<usize> {
        match self {
            Runner::Ort(m) => m.fixed_batch(),
            #[cfg(feature = "openvino")]
            Runner::OpenVino(m) => m.fixed_batch(),
        }
    }

    /// What runs: for OpenVINO, the precision the compiled model reports.
    pub fn inference(&self) -> Inference {
        match self {
            Runner::Ort(_) => Inference::new(Runtime::Ort, Precision::F32),
            #[cfg(feature = "openvino")]
            Runner::OpenVino(m) => Inference::new(Runtime::OpenVino, m.precision),
        }
    }

    /// Threads the runtime uses inside the model.
    pub fn intra_threads(&self) -> usize {
        match self {
            Runner::Ort(m) => m.intra_threads,
            #[cfg(feature = "openvino")]
            Runner::OpenVino(m) => m.intra_threads,
        }
    }

    /// Runs `images` preprocessed images (`pixels` is `[batch, 3, size, size]`, zero
    /// padding after the images) and returns their patch tokens.
    pub fn run(&mut self, pixels: &[f32], images: usize) -> Result<PatchTokens> {
        match self {
            Runner::Ort(m) => m.run(pixels, images),
            #[cfg(feature = "openvino")]
            Runner::OpenVino(m) => m.run(pixels, images),
        }
    }
}
