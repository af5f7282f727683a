//! The ONNX side of `embed`: finding the ONNX Runtime library (`ort` is built with
//! `load-dynamic`, so nothing is linked at build time), opening a DINOv2-like model, checking
//! its interface before any work, and slicing the patch tokens out of its output.
//!
//! A model qualifies when it has exactly one input, a float tensor `[B, 3, H, W]` (usually
//! `pixel_values`), and an output `last_hidden_state` (or a single output of any name) of
//! shape `[B, T, d]`. The token layout is read from T for P = (size / 14)² patches:
//! T = P is patches only, T = 1 + P is CLS then patches, and T = 1 + R + P (R ≥ 1) is CLS,
//! R register tokens (4 for DINOv2 with registers), then patches.
//!
//! The interface check ([`check_interface`]) and the slicing ([`slice_patch_tokens`]) are
//! runtime-neutral: the OpenVINO runner ([`super::openvino`]) calls the same two.

use crate::{Error, Result};
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The command that installs the runtime this crate is tested with.
pub const INSTALL_HINT: &str = "install ONNX Runtime with `python3 -m pip install onnxruntime==1.31.1`, or set ORT_DYLIB_PATH to its libonnxruntime.so";

/// The output read when a model has several.
pub const OUTPUT_NAME: &str = "last_hidden_state";

/// Finds the ONNX Runtime shared library: `ORT_DYLIB_PATH` first (which must then exist),
/// then the `onnxruntime` package of `python3` (`…/onnxruntime/capi/libonnxruntime.so*`),
/// then `/usr/lib`, `/usr/local/lib`, `/usr/lib/x86_64-linux-gnu` and `ldconfig -p`.
pub fn find_onnxruntime() -> Result<PathBuf> {
    crate::util::dylib::Library {
        stem: "libonnxruntime.so",
        env: "ORT_DYLIB_PATH",
        python: "import onnxruntime, os; print(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi'))",
        python_what: "python3's onnxruntime package",
        hint: INSTALL_HINT,
    }
    .find()
}

/// The process-wide ONNX Runtime environment, loaded once from [`find_onnxruntime`]. A
/// failure is remembered, so every caller sees the same one-line error.
pub fn environment() -> Result<Environment> {
    static ENV: OnceLock<std::result::Result<Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = find_onnxruntime().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| {
            format!(
                "ONNX Runtime: cannot load {}: {e}; {INSTALL_HINT}",
                path.display()
            )
        })?;
        builder.with_name("reefscout").build().map_err(|e| {
            format!(
                "ONNX Runtime: cannot create the environment from {}: {e}",
                path.display()
            )
        })
    })
    .clone()
    .map_err(Error::Runtime)
}

/// Where the patch tokens sit among a model's output tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TokenLayout {
    /// A CLS token comes first.
    pub cls: bool,
    /// Register tokens after CLS (DINOv2 with registers has 4).
    pub registers: usize,
    /// Patch tokens, last: (size / patch)².
    pub patches: usize,
}

impl TokenLayout {
    /// The layout for `tokens` output tokens when the image has `patches` patches: T = P,
    /// T = 1 + P, or T = 1 + R + P with R ≥ 1. `None` for any other T.
    pub fn from_tokens(tokens: usize, patches: usize) -> Option<Self> {
        if patches == 0 || tokens < patches {
            return None;
        }
        let extra = tokens - patches;
        Some(Self {
            cls: extra > 0,
            registers: extra.saturating_sub(1),
            patches,
        })
    }
    /// All tokens per image.
    pub fn tokens(&self) -> usize {
        self.cls as usize + self.registers + self.patches
    }
    /// Tokens before the first patch token.
    pub fn skip(&self) -> usize {
        self.cls as usize + self.registers
    }
    /// "CLS + 4 registers + 1369 patches", for messages.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.cls {
            parts.push("CLS".to_string());
        }
        if self.registers > 0 {
            parts.push(format!(
                "{} register{}",
                self.registers,
                if self.registers == 1 { "" } else { "s" }
            ));
        }
        parts.push(format!("{} patches", self.patches));
        parts.join(" + ")
    }
}

/// The patch tokens of one batch: `[images, layout.patches, dim]` f32, row-major.
#[derive(Debug)]
pub struct PatchTokens {
    pub layout: TokenLayout,
    pub dim: usize,
    pub images: usize,
    pub values: Vec<f32>,
}

/// One model input or output as a runtime reports it, for [`check_interface`].
#[derive(Debug, Clone)]
pub struct Outlet {
    pub name: String,
    /// `name (f32 [-1, 3, 518, 518])`, for messages.
    pub desc: String,
    /// A floating-point tensor of any width.
    pub float: bool,
    /// An f32 tensor.
    pub f32: bool,
    /// The dimensions, -1 for a dynamic one; `None` where the rank is unknown.
    pub shape: Option<Vec<i64>>,
}

/// What [`check_interface`] accepted: the input and output read, and the patches per image.
#[derive(Debug, Clone)]
pub struct Interface {
    pub input: String,
    pub output: String,
    /// The batch the input is fixed to, if its first axis is static.
    pub fixed_batch: Option<usize>,
    pub patches: usize,
}

/// Checks a model's inputs and outputs against `size` (a multiple of `patch`): exactly one
/// input, an f32 `[B, 3, size, size]`; the output `last_hidden_state`, or the only one, f32
/// `[B, T, d]` with a token count T that [`TokenLayout::from_tokens`] accepts. Every runtime
/// calls this one check, so a model qualifies alike on each. Every refusal is one line
/// naming the file and the shapes seen.
pub fn check_interface(
    path: &Path,
    size: usize,
    patch: usize,
    inputs: &[Outlet],
    outputs: &[Outlet],
) -> Result<Interface> {
    let floats: Vec<&Outlet> = inputs.iter().filter(|o| o.float).collect();
    if floats.len() != 1 || inputs.len() != 1 {
        let names: Vec<&str> = inputs.iter().map(|o| o.desc.as_str()).collect();
        return Err(Error::format(
            path,
            format!(
                "need exactly one input, a float image tensor [B, 3, H, W]; the model has {} float input(s) among: {}",
                floats.len(),
                if names.is_empty() { "none".to_string() } else { names.join(", ") }
            ),
        ));
    }
    let input = floats[0];
    let in_desc = &input.desc;
    if !input.f32 {
        return Err(Error::format(path, format!("input {in_desc} must be f32")));
    }
    let in_shape: &[i64] = input.shape.as_deref().unwrap_or_default();
    let shape_ok = in_shape.len() == 4
        && fixed(in_shape[1]).is_none_or(|c| c == 3)
        && fixed(in_shape[2]).is_none_or(|h| h == size)
        && fixed(in_shape[3]).is_none_or(|w| w == size);
    if !shape_ok {
        return Err(Error::format(
            path,
            format!("input {in_desc} does not take [B, 3, {size}, {size}] images (--size {size})"),
        ));
    }
    let fixed_batch = fixed(in_shape[0]).filter(|&b| b > 0);

    let output = outputs
        .iter()
        .find(|o| o.name == OUTPUT_NAME)
        .or_else(|| (outputs.len() == 1).then(|| &outputs[0]))
        .ok_or_else(|| {
            let names: Vec<&str> = outputs.iter().map(|o| o.desc.as_str()).collect();
            Error::format(
                path,
                format!(
                    "no output named `{OUTPUT_NAME}`, and {} outputs to choose from: {}",
                    outputs.len(),
                    names.join(", ")
                ),
            )
        })?;
    let out_desc = &output.desc;
    if !output.f32 {
        return Err(Error::format(
            path,
            format!("output {out_desc} must be f32"),
        ));
    }
    let patches = (size / patch) * (size / patch);
    if let Some(shape) = &output.shape {
        if shape.len() != 3 {
            return Err(Error::format(
                path,
                format!(
                    "output {out_desc} has rank {}; need [B, T, d] tokens (input {in_desc})",
                    shape.len()
                ),
            ));
        }
        if let Some(t) = fixed(shape[1]) {
            if TokenLayout::from_tokens(t, patches).is_none() {
                return Err(Error::format(
                    path,
                    format!(
                        "output {out_desc} has {t} tokens; {}",
                        layout_rule(patches, size, patch)
                    ),
                ));
            }
        }
    }
    Ok(Interface {
        input: input.name.clone(),
        output: output.name.clone(),
        fixed_batch,
        patches,
    })
}

/// An open model with a checked interface, for one `--size`.
pub struct Model {
    path: PathBuf,
    session: Session,
    input: String,
    output: String,
    size: usize,
    patch: usize,
    patches: usize,
    fixed_batch: Option<usize>,
    /// Threads ONNX Runtime uses inside an operator.
    pub intra_threads: usize,
}

/// `name (f32 [-1, 3, 518, 518])` for messages.
fn describe_outlet(name: &str, ty: &ValueType) -> String {
    match ty {
        ValueType::Tensor { ty, shape, .. } => format!("{name} ({ty} {shape:?})"),
        other => format!("{name} ({other})"),
    }
}

fn is_float(ty: &ValueType) -> bool {
    matches!(
        ty.tensor_type(),
        Some(
            TensorElementType::Float32
                | TensorElementType::Float16
                | TensorElementType::Float64
                | TensorElementType::Bfloat16
        )
    )
}

/// A static (non-negative) dimension, or None for a dynamic one.
fn fixed(dim: i64) -> Option<usize> {
    (dim >= 0).then_some(dim as usize)
}

impl Model {
    /// Opens `path` with graph optimisation level "all" and one intra-op thread per
    /// available core (sequential execution), and checks its input and output against
    /// `size` (a multiple of `patch`). Every refusal is one line naming the file and the
    /// shapes seen.
    pub fn open(path: &Path, size: usize, patch: usize) -> Result<Self> {
        let env = environment()?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let ort_err = |e: ort::Error<_>| Error::format(path, format!("ONNX Runtime: {e}"));
        let mut builder = Session::builder(&env)
            .map_err(|e| Error::format(path, format!("ONNX Runtime: {e}")))?
            .with_optimization_level(GraphOptimizationLevel::All)
            .map_err(ort_err)?
            .with_intra_threads(threads)
            .map_err(ort_err)?
            .with_inter_threads(1)
            .map_err(ort_err)?;
        let session = builder
            .commit_from_file(path)
            .map_err(|e| Error::format(path, format!("cannot load the ONNX model: {e}")))?;

        let outlet = |o: &ort::value::Outlet| Outlet {
            name: o.name().to_string(),
            desc: describe_outlet(o.name(), o.dtype()),
            float: is_float(o.dtype()),
            f32: o.dtype().tensor_type() == Some(TensorElementType::Float32),
            shape: o.dtype().tensor_shape().map(|s| s.to_vec()),
        };
        let inputs: Vec<Outlet> = session.inputs().iter().map(outlet).collect();
        let outputs: Vec<Outlet> = session.outputs().iter().map(outlet).collect();
        let io = check_interface(path, size, patch, &inputs, &outputs)?;
        Ok(Self {
            path: path.to_path_buf(),
            input: io.input,
            output: io.output,
            session,
            size,
            patch,
            patches: io.patches,
            fixed_batch: io.fixed_batch,
            intra_threads: threads,
        })
    }

    /// The batch the model's input is fixed to, if its first axis is static.
    pub fn fixed_batch(&self) -> Option<usize> {
        self.fixed_batch
    }

    /// The input and output names read.
    pub fn io_names(&self) -> (&str, &str) {
        (&self.input, &self.output)
    }

    /// Runs `images` preprocessed images (`pixels` is `[images, 3, size, size]`, possibly
    /// followed by zero padding up to a fixed batch) and returns their patch tokens.
    pub fn run(&mut self, pixels: &[f32], images: usize) -> Result<PatchTokens> {
        let per = 3 * self.size * self.size;
        let batch = pixels.len() / per;
        if pixels.len() != batch * per || images == 0 || images > batch {
            return Err(Error::input(
                "embed batch",
                format!("{} values for {images} images of {per}", pixels.len()),
            ));
        }
        let in_shape = [batch, 3, self.size, self.size];
        let tensor = TensorRef::from_array_view((in_shape, pixels))
            .map_err(|e| Error::format(&self.path, format!("ONNX Runtime: {e}")))?;
        let path = self.path.clone();
        let output_name = self.output.clone();
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| {
                Error::format(
                    &path,
                    format!("ONNX Runtime run on input {in_shape:?}: {e}"),
                )
            })?;
        let value = outputs.get(&output_name).ok_or_else(|| {
            Error::format(&path, format!("the run returned no output `{output_name}`"))
        })?;
        let (shape, data) = value.try_extract_tensor::<f32>().map_err(|e| {
            Error::format(
                &path,
                format!("output `{output_name}` is not an f32 tensor: {e}"),
            )
        })?;
        let shape: Vec<i64> = shape.to_vec();
        slice_patch_tokens(
            &shape,
            data,
            batch,
            images,
            self.patches,
            self.size,
            self.patch,
        )
        .map_err(|why| {
            Error::format(
                &path,
                format!("output `{output_name}` has shape {shape:?} for input {in_shape:?}: {why}"),
            )
        })
    }
}

/// Slices the patch tokens of the first `images` images out of a model output: `shape` must
/// be `[batch, T, d]` with `d ≥ 1` and a token count T that [`TokenLayout::from_tokens`]
/// accepts for `patches`, and `data` must hold exactly `batch · T · d` values. The error
/// says why not (the caller names the model and the shapes). Pure, so the fuzz targets
/// call it; it never panics on any input.
pub fn slice_patch_tokens(
    shape: &[i64],
    data: &[f32],
    batch: usize,
    images: usize,
    patches: usize,
    size: usize,
    patch: usize,
) -> std::result::Result<PatchTokens, String> {
    let [b, t, d] = shape[..] else {
        return Err(format!("rank {}; need [B, T, d] tokens", shape.len()));
    };
    let axis = |v: i64| usize::try_from(v).map_err(|_| format!("axis of size {v}"));
    let (b, t, d) = (axis(b)?, axis(t)?, axis(d)?);
    if b != batch {
        return Err(format!("need B = {batch}"));
    }
    if d == 0 {
        return Err("d = 0".into());
    }
    if images > batch {
        return Err(format!("{images} images asked of a batch of {batch}"));
    }
    let layout =
        TokenLayout::from_tokens(t, patches).ok_or_else(|| layout_rule(patches, size, patch))?;
    let per_image = t.checked_mul(d);
    if per_image.and_then(|p| p.checked_mul(b)) != Some(data.len()) {
        return Err(format!("it holds {} values, not B · T · d", data.len()));
    }
    let per_image = t * d;
    let mut values = Vec::with_capacity(images * patches * d);
    for image in 0..images {
        let start = image * per_image + layout.skip() * d;
        values.extend_from_slice(&data[start..start + patches * d]);
    }
    Ok(PatchTokens {
        layout,
        dim: d,
        images,
        values,
    })
}

fn layout_rule(patches: usize, size: usize, patch: usize) -> String {
    format!(
        "need T = P, 1 + P or 1 + R + P tokens with P = {patches} ({side}×{side} patches of {patch} px at --size {size})",
        side = size / patch.max(1)
    )
}
