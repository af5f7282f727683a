//! What made a store's rows: the runtime that ran the model and the precision it ran in.
//! The store records the pair and refuses to mix rows of two pairs; `embed` picks it.

use crate::{Error, Result};

/// The runtime that runs the ONNX model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Runtime {
    /// ONNX Runtime's CPU provider (f32 only).
    #[default]
    Ort,
    /// OpenVINO's CPU plugin (f32, or bf16 on AMX / AVX-512 BF16).
    OpenVino,
}

impl Runtime {
    pub const ALL: [Runtime; 2] = [Runtime::Ort, Runtime::OpenVino];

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    #[default]
    F32,
    Bf16,
}

impl Precision {
    pub const ALL: [Precision; 2] = [Precision::F32, Precision::Bf16];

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

crate::util::choice::named_choice!(Runtime, {
    Runtime::Ort => "ONNX Runtime's CPU provider (f32 only)",
    Runtime::OpenVino => "OpenVINO's CPU plugin (f32, or bf16 on AMX / AVX-512 BF16)",
});

crate::util::choice::named_choice!(Precision, {
    Precision::F32 => "",
    Precision::Bf16 => "",
});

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
