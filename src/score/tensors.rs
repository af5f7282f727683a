//! safetensors in and out for the scoring engine, for interop with Python: reading f32 or
//! f16 tensors as f32 with errors that name the file, the tensor and its shape, and
//! writing result tensors atomically (a `.tmp` file in the same directory, then a rename),
//! so a reader never sees half a file.

use crate::{Error, Result};
use safetensors::{Dtype, SafeTensors};
use std::path::{Path, PathBuf};

/// A whole safetensors file in memory.
pub struct TensorFile {
    pub path: PathBuf,
    bytes: Vec<u8>,
}

impl TensorFile {
    pub fn read(path: &Path) -> Result<Self> {
        crate::util::inputs::check_file_fits(path, "tensor file")?;
        let bytes = std::fs::read(path).map_err(|e| Error::io("read", path, e))?;
        // Parse once here so a corrupt header is reported before any other check.
        SafeTensors::deserialize(&bytes)
            .map_err(|e| Error::format(path, format!("not a safetensors file: {e}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            bytes,
        })
    }

    fn parsed(&self) -> Result<SafeTensors<'_>> {
        SafeTensors::deserialize(&self.bytes)
            .map_err(|e| Error::format(&self.path, format!("not a safetensors file: {e}")))
    }

    /// Tensor names, sorted.
    pub fn names(&self) -> Result<Vec<String>> {
        let mut v: Vec<String> = self
            .parsed()?
            .names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.sort();
        Ok(v)
    }

    /// The shape of tensor `name`, or an error listing the tensors the file holds.
    pub fn shape(&self, name: &str) -> Result<Vec<usize>> {
        let st = self.parsed()?;
        match st.tensor(name) {
            Ok(t) => Ok(t.shape().to_vec()),
            Err(_) => Err(Error::format(
                &self.path,
                format!(
                    "missing tensor `{name}` (the file holds: {})",
                    self.names()?.join(", ")
                ),
            )),
        }
    }

    /// Tensor `name` as f32 (from f32, f16 or bf16), with its shape.
    pub fn f32(&self, name: &str) -> Result<(Vec<usize>, Vec<f32>)> {
        let shape = self.shape(name)?;
        let st = self.parsed()?;
        let t = st
            .tensor(name)
            .map_err(|e| Error::format(&self.path, format!("tensor `{name}`: {e}")))?;
        let data = t.data();
        let values: Vec<f32> = match t.dtype() {
            Dtype::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(data),
            Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, half::f16>(data)
                .into_iter()
                .map(f32::from)
                .collect(),
            Dtype::BF16 => bytemuck::pod_collect_to_vec::<u8, half::bf16>(data)
                .into_iter()
                .map(f32::from)
                .collect(),
            other => {
                return Err(Error::format(
                    &self.path,
                    format!("tensor `{name}` {shape:?} is {other:?}; need F32 or F16"),
                ))
            }
        };
        Ok((shape, values))
    }
}

/// One output tensor: name, dtype, shape and little-endian bytes.
pub struct OutTensor {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl OutTensor {
    pub fn new<T: bytemuck::Pod>(
        name: &str,
        dtype: Dtype,
        shape: Vec<usize>,
        values: &[T],
    ) -> Self {
        Self {
            name: name.into(),
            dtype,
            shape,
            bytes: bytemuck::cast_slice(values).to_vec(),
        }
    }
}

/// Writes tensors to `path` atomically.
pub fn write_atomic(path: &Path, tensors: &[OutTensor]) -> Result<()> {
    let views = tensors
        .iter()
        .map(|t| {
            safetensors::tensor::TensorView::new(t.dtype, t.shape.clone(), &t.bytes)
                .map(|v| (t.name.clone(), v))
                .map_err(|e| Error::format(path, format!("tensor `{}`: {e}", t.name)))
        })
        .collect::<Result<Vec<_>>>()?;
    let bytes = safetensors::serialize(views, None)
        .map_err(|e| Error::format(path, format!("serialize: {e}")))?;
    crate::util::atomic::write_atomic(path, &bytes)
}
