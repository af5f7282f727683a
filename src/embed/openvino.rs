//! The OpenVINO side of `embed` (`--runtime openvino`), so the ViT can run in bf16 on the
//! CPU's matrix units (AMX), which ONNX Runtime's CPU provider leaves idle. The `openvino`
//! crate is built with `runtime-linking`: `libopenvino_c.so` is found at run time the way
//! ONNX Runtime is (an environment variable, then python3's `openvino` wheel), and nothing
//! is linked at build time.
//!
//! The same ONNX file is read and compiled for the CPU with `INFERENCE_PRECISION_HINT`
//! (`f32`, or `bf16`), read back after compiling to say what actually runs. The interface
//! check and the patch-token slicing are [`super::onnx`]'s, so a model qualifies and its
//! tokens are read exactly as with ONNX Runtime; only the runtime differs.

use super::onnx::{check_interface, slice_patch_tokens, Outlet, PatchTokens};
use crate::store::provenance::Precision;
use crate::{Error, Result};
use ::openvino::{
    Core, DeviceType, ElementType, InferRequest, Node, PartialShape, PropertyKey, RwPropertyKey,
    Shape,
};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The command that installs the runtime this crate is tested with.
pub const INSTALL_HINT: &str = "install OpenVINO with `python3 -m pip install openvino==2026.4.1`, or set OPENVINO_DYLIB_PATH to its libopenvino_c.so";

/// Finds OpenVINO's C library: `OPENVINO_DYLIB_PATH` first (which must then exist), then
/// the `openvino` package of `python3` (`…/openvino/libs/libopenvino_c.so*`, found without
/// importing it), then the system folders and `ldconfig -p`.
pub fn find_openvino() -> Result<PathBuf> {
    crate::util::dylib::Library {
        stem: "libopenvino_c.so",
        env: "OPENVINO_DYLIB_PATH",
        python: "import importlib.util, os; s = importlib.util.find_spec('openvino'); print(os.path.join(os.path.dirname(s.origin), 'libs') if s and s.origin else '')",
        python_what: "python3's openvino package",
        hint: INSTALL_HINT,
    }
    .find()
}

/// Loads the library once per process; a failure is remembered, so every caller sees the
/// same one-line error.
fn load() -> Result<()> {
    static LOADED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    LOADED
        .get_or_init(|| {
            let path = find_openvino().map_err(|e| e.to_string())?;
            openvino_sys::library::load_from(&path).map_err(|e| {
                format!(
                    "OpenVINO: cannot load {}: {e}; {INSTALL_HINT}",
                    path.display()
                )
            })
        })
        .clone()
        .map_err(Error::Runtime)
}

fn type_name(t: ElementType) -> String {
    match t {
        ElementType::F32 => "f32".into(),
        ElementType::F16 => "f16".into(),
        ElementType::Bf16 => "bf16".into(),
        ElementType::F64 => "f64".into(),
        other => other.to_string().to_lowercase(),
    }
}

/// A port as [`check_interface`] reads it: dynamic dimensions as -1.
fn outlet(path: &Path, node: &Node) -> Result<Outlet> {
    let err = |e: ::openvino::InferenceError| Error::format(path, format!("OpenVINO: {e}"));
    let name = node.get_name().map_err(err)?;
    let ty = node.get_element_type().map_err(err)?;
    let partial = node.get_partial_shape().map_err(err)?;
    let shape: Option<Vec<i64>> = (!partial.get_rank().is_dynamic()).then(|| {
        partial
            .get_dimensions()
            .iter()
            .map(|d| if d.is_dynamic() { -1 } else { d.get_min() })
            .collect()
    });
    let desc = match &shape {
        Some(s) => format!("{name} ({} {s:?})", type_name(ty)),
        None => format!("{name} ({} of dynamic rank)", type_name(ty)),
    };
    Ok(Outlet {
        name,
        desc,
        float: matches!(
            ty,
            ElementType::F32 | ElementType::F16 | ElementType::F64 | ElementType::Bf16
        ),
        f32: ty == ElementType::F32,
        shape,
    })
}

/// An ONNX model compiled by OpenVINO for the CPU, with a checked interface, for one
/// `--size` and one batch.
pub struct Model {
    path: PathBuf,
    // The request borrows nothing from these in Rust's eyes, but OpenVINO keeps them alive
    // by reference count; they are held so their lifetime is plain.
    _core: Core,
    _compiled: ::openvino::CompiledModel,
    request: InferRequest,
    input: String,
    output: String,
    size: usize,
    patch: usize,
    patches: usize,
    batch: usize,
    fixed_batch: Option<usize>,
    /// The precision the compiled model reports it runs in.
    pub precision: Precision,
    /// Threads OpenVINO uses for inference.
    pub intra_threads: usize,
}

impl Model {
    /// Reads `path`, checks its interface against `size` like [`super::onnx::Model::open`],
    /// fixes its input to `[batch, 3, size, size]` (or the model's own fixed batch) and
    /// compiles it for the CPU with the precision hint and one inference thread per
    /// available core.
    pub fn open(
        path: &Path,
        size: usize,
        patch: usize,
        batch: usize,
        precision: Precision,
    ) -> Result<Self> {
        load()?;
        let err = |e: ::openvino::InferenceError| Error::format(path, format!("OpenVINO: {e}"));
        let mut core =
            Core::new().map_err(|e| Error::Runtime(format!("OpenVINO: {e}; {INSTALL_HINT}")))?;
        let file = path
            .to_str()
            .ok_or_else(|| Error::format(path, "the path is not UTF-8, which OpenVINO needs"))?;
        let mut model = core
            .read_model_from_file(file, "")
            .map_err(|e| Error::format(path, format!("cannot load the ONNX model: {e}")))?;
        let inputs = (0..model.get_inputs_len().map_err(err)?)
            .map(|i| outlet(path, &model.get_input_by_index(i).map_err(err)?))
            .collect::<Result<Vec<_>>>()?;
        let outputs = (0..model.get_outputs_len().map_err(err)?)
            .map(|i| outlet(path, &model.get_output_by_index(i).map_err(err)?))
            .collect::<Result<Vec<_>>>()?;
        let io = check_interface(path, size, patch, &inputs, &outputs)?;
        let batch = io.fixed_batch.unwrap_or(batch);
        // A static shape lets the CPU plugin pick its kernels once.
        let dims = [batch, 3, size, size].map(|d| d as i64);
        let shape = PartialShape::new_static(4, &dims).map_err(err)?;
        model
            .reshape_input_by_name(&io.input, &shape)
            .map_err(|e| {
                Error::format(
                    path,
                    format!("OpenVINO cannot fix the input to {dims:?}: {e}"),
                )
            })?;

        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpu = DeviceType::CPU;
        let threads_s = threads.to_string();
        core.set_properties(
            &cpu,
            [
                (RwPropertyKey::HintInferencePrecision, precision.name()),
                (RwPropertyKey::InferenceNumThreads, threads_s.as_str()),
                (RwPropertyKey::HintPerformanceMode, "LATENCY"),
            ],
        )
        .map_err(|e| Error::Runtime(format!("OpenVINO CPU plugin: {e}")))?;
        let mut compiled = core
            .compile_model(&model, cpu)
            .map_err(|e| Error::format(path, format!("OpenVINO cannot compile the model: {e}")))?;
        let ran = compiled
            .get_property(&PropertyKey::Rw(RwPropertyKey::HintInferencePrecision))
            .map_err(err)?
            .to_string();
        let ran = Precision::parse(&ran).ok_or_else(|| {
            Error::format(
                path,
                format!("OpenVINO compiled the model for precision `{ran}`, not f32 or bf16"),
            )
        })?;
        let request = compiled.create_infer_request().map_err(err)?;
        Ok(Self {
            path: path.to_path_buf(),
            _core: core,
            _compiled: compiled,
            request,
            input: io.input,
            output: io.output,
            size,
            patch,
            patches: io.patches,
            batch,
            fixed_batch: io.fixed_batch,
            precision: ran,
            intra_threads: threads,
        })
    }

    /// The batch the model's input is fixed to, if its first axis is static.
    pub fn fixed_batch(&self) -> Option<usize> {
        self.fixed_batch
    }

    /// Runs `images` preprocessed images (`pixels` is `[batch, 3, size, size]`, zero
    /// padding after the images) and returns their patch tokens.
    pub fn run(&mut self, pixels: &[f32], images: usize) -> Result<PatchTokens> {
        let per = 3 * self.size * self.size;
        if pixels.len() != self.batch * per || images == 0 || images > self.batch {
            return Err(Error::input(
                "embed batch",
                format!(
                    "{} values for {images} images of {per} in a batch of {}",
                    pixels.len(),
                    self.batch
                ),
            ));
        }
        let path = self.path.clone();
        let in_shape = [self.batch, 3, self.size, self.size];
        let err = |e: ::openvino::InferenceError| {
            Error::format(&path, format!("OpenVINO run on input {in_shape:?}: {e}"))
        };
        let dims = in_shape.map(|d| d as i64);
        let mut tensor =
            ::openvino::Tensor::new(ElementType::F32, &Shape::new(&dims).map_err(err)?)
                .map_err(err)?;
        tensor
            .get_data_mut::<f32>()
            .map_err(err)?
            .copy_from_slice(pixels);
        self.request.set_tensor(&self.input, &tensor).map_err(err)?;
        self.request.infer().map_err(err)?;
        let out = self.request.get_tensor(&self.output).map_err(err)?;
        let output_name = &self.output;
        let ty = out.get_element_type().map_err(err)?;
        if ty != ElementType::F32 {
            return Err(Error::format(
                &path,
                format!("output `{output_name}` is {}, not f32", type_name(ty)),
            ));
        }
        let shape: Vec<i64> = out.get_shape().map_err(err)?.get_dimensions().to_vec();
        let data = out.get_data::<f32>().map_err(err)?;
        slice_patch_tokens(
            &shape,
            data,
            self.batch,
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
