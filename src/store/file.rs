//! The on-disk embedding store: one safetensors file, so Python reads it too, with the
//! tensor `patches` `[n_images, P, d]` (F32 or F16) and a `__metadata__` block that says
//! which model, preprocessing size and images produced it.
//!
//! Reading memory-maps the file ([`StoreFile::open`]) and hands f32 stores to the engines
//! without a copy. Writing is resumable ([`PartialStore`]): rows go into `STORE.partial`,
//! whose header (final shape and metadata) is written first; after each batch the rows are
//! fsynced and the sidecar `STORE.progress` is replaced atomically with the number of
//! completed images, a fingerprint of the header, the fingerprints of the input files and
//! the sha256 of each completed row, so a resume never continues over changed inputs or
//! changed rows. Only a complete file is ever renamed to `STORE`, so a file at `STORE` is
//! always whole.
//!
//! Metadata keys (all strings): `format` = [`FORMAT`], `model` (file name), `model_sha256`
//! (hex), `size`, `patch_size`, `grid_side`, `images` (a JSON array of names, in row order),
//! `dtype` (`F32`/`F16`), `cls` (`true`/`false`) and `registers`: the token layout the
//! model's output had; and `runtime` (`ort`/`openvino`) and `precision` (`f32`/`bf16`):
//! what ran the model. Those two are written only where they are not `ort` and `f32`, so a
//! default run's store is byte-identical to one made before they existed, and a store
//! without them reads as `ort`, `f32`.

use super::provenance::{Inference, Precision, Runtime};
use crate::store::PatchStore;
use crate::util::memory::human_bytes;
use crate::{Error, Result};
use rayon::prelude::*;
use safetensors::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The `format` metadata value of this version of the store.
pub const FORMAT: &str = "reefscout-embeddings/1";
/// The tensor that holds the embeddings.
pub const TENSOR: &str = "patches";
/// The largest number a metadata field (`size`, `patch_size`, `grid_side`, `registers`) may
/// hold, so that products of them cannot overflow.
pub const MAX_META_NUMBER: usize = 1 << 20;
const PROGRESS_FORMAT: &str = "reefscout-embeddings-progress/2";

/// The element type of the stored embeddings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreDtype {
    F32,
    F16,
}

impl StoreDtype {
    pub fn name(self) -> &'static str {
        match self {
            StoreDtype::F32 => "F32",
            StoreDtype::F16 => "F16",
        }
    }
    pub fn bytes(self) -> usize {
        match self {
            StoreDtype::F32 => 4,
            StoreDtype::F16 => 2,
        }
    }
    fn safetensors(self) -> Dtype {
        match self {
            StoreDtype::F32 => Dtype::F32,
            StoreDtype::F16 => Dtype::F16,
        }
    }
    fn parse(s: &str) -> Option<Self> {
        match s {
            "F32" => Some(StoreDtype::F32),
            "F16" => Some(StoreDtype::F16),
            _ => None,
        }
    }
}

/// What an embedding run is asked to produce; a partial store resumes only for the same job.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreJob {
    /// The model's file name (without directories).
    pub model: String,
    /// The model file's sha256, lower-case hex.
    pub model_sha256: String,
    /// The crop side in pixels.
    pub size: usize,
    /// The patch side in pixels (14 for DINOv2).
    pub patch_size: usize,
    /// The image names, in row order.
    pub images: Vec<String>,
    pub dtype: StoreDtype,
    /// The runtime and precision that ran the model.
    pub inference: Inference,
}

impl StoreJob {
    /// Patches per side of the grid: `size / patch_size`.
    pub fn grid_side(&self) -> usize {
        self.size / self.patch_size.max(1)
    }
}

/// Everything a store's header says: the job, and what the model's output turned out to be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreMeta {
    pub job: StoreJob,
    /// Patches per side; `patches() = grid_side²`.
    pub grid_side: usize,
    /// The embedding dimension d.
    pub dim: usize,
    /// The model's output had a CLS token (dropped from the store).
    pub cls: bool,
    /// Register tokens the model's output had (dropped from the store).
    pub registers: usize,
}

impl StoreMeta {
    pub fn images(&self) -> usize {
        self.job.images.len()
    }
    pub fn patches(&self) -> usize {
        self.grid_side * self.grid_side
    }
    /// Bytes of one image's `[P, d]` block.
    pub fn image_bytes(&self) -> usize {
        self.patches() * self.dim * self.job.dtype.bytes()
    }
    pub fn data_bytes(&self) -> usize {
        self.images() * self.image_bytes()
    }

    /// The safetensors header: its JSON (keys sorted, so the bytes are deterministic) padded
    /// with spaces to a multiple of 8, so the data starts 8-byte aligned.
    pub fn header_json(&self) -> Vec<u8> {
        let j = &self.job;
        let mut metadata: BTreeMap<&str, String> = BTreeMap::from([
            ("format", FORMAT.to_string()),
            ("model", j.model.clone()),
            ("model_sha256", j.model_sha256.clone()),
            ("size", j.size.to_string()),
            ("patch_size", j.patch_size.to_string()),
            ("grid_side", self.grid_side.to_string()),
            (
                "images",
                serde_json::to_string(&j.images).expect("strings serialise"),
            ),
            ("dtype", j.dtype.name().to_string()),
            ("cls", self.cls.to_string()),
            ("registers", self.registers.to_string()),
        ]);
        if j.inference != Inference::default() {
            metadata.insert("runtime", j.inference.runtime.name().to_string());
            metadata.insert("precision", j.inference.precision.name().to_string());
        }
        let header = serde_json::json!({
            "__metadata__": metadata,
            TENSOR: {
                "dtype": j.dtype.name(),
                "shape": [self.images(), self.patches(), self.dim],
                "data_offsets": [0, self.data_bytes()],
            }
        });
        let mut bytes = serde_json::to_vec(&header).expect("json serialises");
        bytes.resize(bytes.len().next_multiple_of(8), b' ');
        bytes
    }

    /// Reads the metadata of a parsed safetensors header, checking it against the tensor.
    fn from_safetensors(path: &Path, st: &safetensors::tensor::Metadata) -> Result<Self> {
        let bad = |why: String| Error::format(path, why);
        let info = st.info(TENSOR).ok_or_else(|| {
            let mut names: Vec<String> = st.tensors().into_keys().collect();
            names.sort();
            bad(format!(
                "no tensor `{TENSOR}` (the file holds: {})",
                names.join(", ")
            ))
        })?;
        let empty = HashMap::new();
        let md = st.metadata().as_ref().unwrap_or(&empty);
        let get = |key: &str| {
            md.get(key).ok_or_else(|| {
                bad(format!(
                    "metadata has no `{key}`; not a reefscout embedding store"
                ))
            })
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(bad(format!(
                "metadata format is `{format}`; this reader knows `{FORMAT}`"
            )));
        }
        let number = |key: &str| -> Result<usize> {
            let v = get(key)?;
            let n: usize = v
                .parse()
                .map_err(|_| bad(format!("metadata `{key}` = `{v}` is not a whole number")))?;
            if n > MAX_META_NUMBER {
                return Err(bad(format!(
                    "metadata `{key}` = {n} is over the limit of {MAX_META_NUMBER}"
                )));
            }
            Ok(n)
        };
        let dtype_s = get("dtype")?;
        let dtype = StoreDtype::parse(dtype_s)
            .ok_or_else(|| bad(format!("metadata dtype `{dtype_s}`; need F32 or F16")))?;
        if info.dtype != dtype.safetensors() {
            return Err(bad(format!(
                "tensor `{TENSOR}` is {:?} but the metadata says {}",
                info.dtype,
                dtype.name()
            )));
        }
        let images: Vec<String> = serde_json::from_str(get("images")?).map_err(|e| {
            bad(format!(
                "metadata `images` is not a JSON array of names: {e}"
            ))
        })?;
        let cls = match get("cls")?.as_str() {
            "true" => true,
            "false" => false,
            other => return Err(bad(format!("metadata cls `{other}`; need true or false"))),
        };
        let runtime = match md.get("runtime") {
            None => Runtime::default(),
            Some(v) => Runtime::parse(v)
                .ok_or_else(|| bad(format!("metadata runtime `{v}`; need ort or openvino")))?,
        };
        let precision = match md.get("precision") {
            None => Precision::default(),
            Some(v) => Precision::parse(v)
                .ok_or_else(|| bad(format!("metadata precision `{v}`; need f32 or bf16")))?,
        };
        let job = StoreJob {
            model: get("model")?.clone(),
            model_sha256: get("model_sha256")?.clone(),
            size: number("size")?,
            patch_size: number("patch_size")?,
            images,
            dtype,
            inference: Inference::new(runtime, precision),
        };
        let grid_side = number("grid_side")?;
        let meta = StoreMeta {
            grid_side,
            dim: info.shape.get(2).copied().unwrap_or(0),
            cls,
            registers: number("registers")?,
            job,
        };
        let expect = [meta.images(), meta.patches(), meta.dim];
        if info.shape[..] != expect[..] || meta.dim == 0 || meta.images() == 0 {
            return Err(bad(format!(
                "tensor `{TENSOR}` has shape {:?}; the metadata ({} images, grid side {grid_side}) needs [{}, {}, d ≥ 1]",
                info.shape,
                meta.images(),
                meta.images(),
                meta.patches()
            )));
        }
        if meta.job.patch_size == 0 || meta.job.size != grid_side * meta.job.patch_size {
            return Err(bad(format!(
                "metadata size {} is not grid_side {grid_side} × patch_size {}",
                meta.job.size, meta.job.patch_size
            )));
        }
        Ok(meta)
    }
}

/// Maps a whole file read-only.
fn map_file(path: &Path) -> Result<memmap2::Mmap> {
    // Opening a FIFO would block; a device cannot be mapped as a store.
    crate::util::inputs::check_regular_file(path, "store", u64::MAX)?;
    let file = File::open(path).map_err(|e| Error::io("open", path, e))?;
    // SAFETY: the map is read-only; a store is only ever replaced by rename, never rewritten
    // in place, so the mapped bytes do not change under us.
    unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io("memory-map", path, e))
}

/// Parses the header of a store's bytes (`path` only names them in errors): its metadata,
/// checked, and the byte offset of the data. Pure, so the fuzz targets call it.
pub fn parse_store_header(path: &Path, bytes: &[u8]) -> Result<(StoreMeta, usize)> {
    parse_mapped(path, bytes)
}

/// Parses the header of a mapped store: its metadata and the byte offset of the data.
fn parse_mapped(path: &Path, map: &[u8]) -> Result<(StoreMeta, usize)> {
    let (header_len, st) = SafeTensors::read_metadata(map)
        .map_err(|e| Error::format(path, format!("not a safetensors file: {e}")))?;
    let meta = StoreMeta::from_safetensors(path, &st)?;
    let info = st.info(TENSOR).expect("checked in from_safetensors");
    Ok((meta, 8 + header_len + info.data_offsets.0))
}

/// A store file, memory-mapped, with its metadata parsed and checked.
#[derive(Debug)]
pub struct StoreFile {
    path: PathBuf,
    map: Arc<memmap2::Mmap>,
    data_offset: usize,
    meta: StoreMeta,
    index: HashMap<String, usize>,
}

impl StoreFile {
    /// Maps `path` and checks its header and metadata; every error names the file.
    pub fn open(path: &Path) -> Result<Self> {
        let map = map_file(path)?;
        let (meta, data_offset) = parse_mapped(path, &map)?;
        let mut index = HashMap::with_capacity(meta.images());
        for (i, name) in meta.job.images.iter().enumerate() {
            if index.insert(name.clone(), i).is_some() {
                return Err(Error::format(
                    path,
                    format!("metadata `images` lists `{name}` twice"),
                ));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            map: Arc::new(map),
            data_offset,
            meta,
            index,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn meta(&self) -> &StoreMeta {
        &self.meta
    }
    /// The file's size in bytes.
    pub fn file_bytes(&self) -> usize {
        self.map.len()
    }
    /// The byte offset of the first embedding value (8 + header length).
    pub fn data_offset(&self) -> usize {
        self.data_offset
    }
    /// The row of image `name` (as listed in the metadata), if the store has it.
    pub fn image_index(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// The embeddings of the images `order` (row indices, in that order) as a
    /// [`PatchStore`]. An F32 store read whole in its own order (`0..n`) is borrowed from
    /// the map without a copy; anything else is converted into an owned copy.
    pub fn patch_store(&self, order: &[usize]) -> Result<PatchStore> {
        let m = &self.meta;
        let (n, p, d) = (m.images(), m.patches(), m.dim);
        let what = format!("{}: tensor `{TENSOR}` [{n}, {p}, {d}]", self.path.display());
        if let Some(&bad) = order.iter().find(|&&i| i >= n) {
            return Err(Error::input(
                what,
                format!("image row {bad} requested; the store has {n} images"),
            ));
        }
        let identity = order.len() == n && order.iter().enumerate().all(|(k, &i)| k == i);
        if identity && m.job.dtype == StoreDtype::F32 {
            return PatchStore::mapped(&what, self.map.clone(), self.data_offset, n, p, d)
                .map_err(|e| self.name_non_finite(order).unwrap_or(e));
        }
        let per = p * d;
        let mut values = Vec::with_capacity(order.len() * per);
        for &i in order {
            let start = self.data_offset + i * m.image_bytes();
            let bytes = &self.map[start..start + m.image_bytes()];
            match m.job.dtype {
                StoreDtype::F32 => values.extend(
                    bytes
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                ),
                StoreDtype::F16 => values.extend(
                    bytes
                        .chunks_exact(2)
                        .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()),
                ),
            }
        }
        PatchStore::new(&what, values, order.len(), p, d)
            .map_err(|e| self.name_non_finite(order).unwrap_or(e))
    }

    /// The error for the first NaN or Inf among the rows `order`, naming the image by the
    /// name the store records for it and its row, or `None` where every value is finite.
    /// Only called once a check has failed, so the common path scans the values once.
    fn name_non_finite(&self, order: &[usize]) -> Option<Error> {
        let m = &self.meta;
        let d = m.dim.max(1);
        order.iter().find_map(|&i| {
            let start = self.data_offset + i * m.image_bytes();
            let bytes = &self.map[start..start + m.image_bytes()];
            let pos = match m.job.dtype {
                StoreDtype::F32 => bytes
                    .chunks_exact(4)
                    .position(|b| !f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite()),
                StoreDtype::F16 => bytes
                    .chunks_exact(2)
                    .position(|b| !half::f16::from_le_bytes([b[0], b[1]]).is_finite()),
            }?;
            Some(Error::format(
                &self.path,
                format!(
                    "image {} (row {i}) holds a NaN or Inf at patch {}, dim {}; NaN and Inf are refused",
                    m.job.images[i],
                    pos / d,
                    pos % d
                ),
            ))
        })
    }
}

/// `STORE.partial`: where rows are written until the store is complete.
pub fn partial_path(out: &Path) -> PathBuf {
    with_suffix(out, ".partial")
}

/// `STORE.progress`: the sidecar that says how many rows of the partial are durable.
pub fn progress_path(out: &Path) -> PathBuf {
    with_suffix(out, ".progress")
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The sidecar's contents.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Progress {
    format: String,
    header_sha256: String,
    completed: usize,
    images: usize,
    /// A fingerprint of each input image file (size, mtime, sampled content), in row order;
    /// a resume continues only where every one still matches.
    inputs: Vec<String>,
    /// The sha256 of each completed row's bytes, so a partial whose rows changed on disk
    /// (another writer, a disk fault, a hand edit) is not continued.
    rows_sha256: Vec<String>,
}

/// What [`PartialStore::find`] found.
pub enum Resume {
    /// A partial store of the same job, with some rows done.
    Continue(Box<PartialStore>),
    /// Nothing to resume; `notice` says why a partial that was there is not used.
    Fresh { notice: Option<String> },
}

/// A store being written: `STORE.partial` plus its `STORE.progress` sidecar.
#[derive(Debug)]
pub struct PartialStore {
    out: PathBuf,
    partial: PathBuf,
    progress: PathBuf,
    file: File,
    meta: StoreMeta,
    header_sha256: String,
    data_offset: usize,
    completed: usize,
    inputs: Vec<String>,
    rows_sha256: Vec<String>,
}

impl PartialStore {
    /// Looks for a partial store of `job` at `out`. It resumes only where the sidecar's
    /// fingerprint matches the partial's header and that header records the same model
    /// file hash, size, patch size, dtype and image list; anything else starts over. A
    /// partial that differs only in its runtime or precision is refused with an error, so
    /// its rows are not thrown away by a rerun that forgot the flags.
    pub fn find(out: &Path, job: &StoreJob) -> Result<Resume> {
        Self::find_with_inputs(out, job, &[])
    }

    /// [`PartialStore::find`], also requiring the fingerprints of the input files
    /// (`inputs`, one per image, in row order) to match those the partial was begun with,
    /// and every completed row's bytes to match the sha256 the sidecar recorded for it.
    pub fn find_with_inputs(out: &Path, job: &StoreJob, inputs: &[String]) -> Result<Resume> {
        let partial = partial_path(out);
        let progress = progress_path(out);
        if !partial.exists() {
            return Ok(Resume::Fresh { notice: None });
        }
        let start_over = |why: &str| {
            Ok(Resume::Fresh {
                notice: Some(format!("{}: {why}; starting over", partial.display())),
            })
        };
        let Ok(text) = std::fs::read_to_string(&progress) else {
            return start_over("no readable progress file next to it");
        };
        let Ok(state) = serde_json::from_str::<Progress>(&text) else {
            return start_over("its progress file is not valid");
        };
        let map = match map_file(&partial) {
            Ok(m) => m,
            Err(_) => return start_over("cannot be read"),
        };
        let Ok((meta, data_offset)) = parse_mapped(&partial, &map) else {
            return start_over("its header is not a valid store header");
        };
        // The header on disk must be exactly the one this crate writes for its metadata, so
        // the finished file is byte-identical to one written in a single run.
        let on_disk = &map[8..data_offset];
        let header_sha256 = crate::util::hash::sha256_hex(on_disk);
        if state.format != PROGRESS_FORMAT
            || state.header_sha256 != header_sha256
            || on_disk != meta.header_json().as_slice()
        {
            return start_over("its progress file belongs to another header");
        }
        if meta.job != *job {
            // Only the runtime or precision differs: the rows already made are good, so
            // refuse rather than throw them away.
            let other = meta.job.inference;
            let same_else = StoreJob {
                inference: job.inference,
                ..meta.job.clone()
            } == *job;
            if same_else {
                return Err(Error::format(
                    &partial,
                    format!(
                        "was begun with --runtime {} --precision {}, and this run asks for {}; rerun with those flags to resume it, or delete it to start over",
                        other.runtime.name(),
                        other.precision.name(),
                        job.inference.describe()
                    ),
                ));
            }
            return start_over("it was made with another model, size, dtype or image list");
        }
        if state.completed > meta.images()
            || state.images != meta.images()
            || state.rows_sha256.len() != state.completed
        {
            return start_over("its progress file counts more images than it holds");
        }
        if let Some(i) = (0..meta.images()).find(|&i| state.inputs.get(i) != inputs.get(i)) {
            let name = job.images.get(i).map_or("?", String::as_str);
            return start_over(&format!(
                "image {name} (row {i}) changed since it was begun (size, modification time or content)"
            ));
        }
        if map.len() != data_offset + meta.data_bytes() {
            return start_over(&format!(
                "it is {}, but its header needs {}",
                human_bytes(map.len() as u128),
                human_bytes((data_offset + meta.data_bytes()) as u128)
            ));
        }
        let row = meta.image_bytes();
        let changed = (0..state.completed).into_par_iter().find_first(|&i| {
            let start = data_offset + i * row;
            crate::util::hash::sha256_hex(&map[start..start + row]) != state.rows_sha256[i]
        });
        if let Some(i) = changed {
            return start_over(&format!(
                "the bytes of row {i} ({}) no longer match its progress file",
                job.images[i]
            ));
        }
        drop(map);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&partial)
            .map_err(|e| Error::io("open for writing", &partial, e))?;
        Ok(Resume::Continue(Box::new(Self {
            out: out.to_path_buf(),
            partial,
            progress,
            file,
            meta,
            header_sha256,
            data_offset,
            completed: state.completed,
            inputs: state.inputs,
            rows_sha256: state.rows_sha256,
        })))
    }

    /// Starts `out.partial` afresh for `meta`: header first, the file sized to its final
    /// length, then a sidecar saying 0 images are done.
    pub fn create(out: &Path, meta: StoreMeta) -> Result<Self> {
        Self::create_with_inputs(out, meta, Vec::new())
    }

    /// [`PartialStore::create`], recording the fingerprints of the input files (one per
    /// image, in row order) for [`PartialStore::find_with_inputs`].
    pub fn create_with_inputs(out: &Path, meta: StoreMeta, inputs: Vec<String>) -> Result<Self> {
        let partial = partial_path(out);
        let progress = progress_path(out);
        match std::fs::remove_file(&progress) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io("remove", &progress, e)),
        }
        if let Ok(m) = std::fs::symlink_metadata(&partial) {
            if !m.is_file() {
                return Err(Error::format(
                    &partial,
                    format!(
                        "is {}, not a regular file; remove it to write the store",
                        crate::util::paths::file_kind(&m)
                    ),
                ));
            }
        }
        let header = meta.header_json();
        let data_offset = 8 + header.len();
        let total = data_offset + meta.data_bytes();
        let write = |file: &File| -> std::io::Result<()> {
            use std::os::unix::fs::FileExt;
            file.write_all_at(&(header.len() as u64).to_le_bytes(), 0)?;
            file.write_all_at(&header, 8)?;
            file.set_len(total as u64)?;
            file.sync_all()
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&partial)
            .map_err(|e| Error::io("create", &partial, e))?;
        write(&file).map_err(|e| Error::io("write", &partial, e))?;
        let mut store = Self {
            out: out.to_path_buf(),
            partial,
            progress,
            file,
            header_sha256: crate::util::hash::sha256_hex(&header),
            meta,
            data_offset,
            completed: 0,
            inputs,
            rows_sha256: Vec::new(),
        };
        store.write_progress()?;
        Ok(store)
    }

    pub fn meta(&self) -> &StoreMeta {
        &self.meta
    }
    /// Images whose rows are durable.
    pub fn completed(&self) -> usize {
        self.completed
    }

    /// Writes the rows of images `completed()..completed() + k` from `values`
    /// (`[k, P, d]` f32, converted to the store's dtype), makes them durable, then records
    /// them in the sidecar.
    pub fn append(&mut self, values: &[f32]) -> Result<()> {
        use std::os::unix::fs::FileExt;
        let per = self.meta.patches() * self.meta.dim;
        let k = values.len() / per;
        if values.len() != k * per || self.completed + k > self.meta.images() {
            return Err(Error::input(
                self.partial.display().to_string(),
                format!(
                    "{} values do not make whole rows of {per}, or overrun {} images",
                    values.len(),
                    self.meta.images()
                ),
            ));
        }
        let bytes: Vec<u8> = match self.meta.job.dtype {
            StoreDtype::F32 => bytemuck::cast_slice(values).to_vec(),
            StoreDtype::F16 => values
                .iter()
                .flat_map(|&v| half::f16::from_f32(v).to_le_bytes())
                .collect(),
        };
        let offset = self.data_offset + self.completed * self.meta.image_bytes();
        self.file
            .write_all_at(&bytes, offset as u64)
            .and_then(|()| self.file.sync_data())
            .map_err(|e| Error::io("write", &self.partial, e))?;
        self.rows_sha256.extend(
            bytes
                .chunks_exact(self.meta.image_bytes().max(1))
                .map(crate::util::hash::sha256_hex),
        );
        self.completed += k;
        self.write_progress()
    }

    fn write_progress(&mut self) -> Result<()> {
        let state = Progress {
            format: PROGRESS_FORMAT.into(),
            header_sha256: self.header_sha256.clone(),
            completed: self.completed,
            images: self.meta.images(),
            inputs: self.inputs.clone(),
            rows_sha256: self.rows_sha256.clone(),
        };
        let text = serde_json::to_string(&state).expect("json serialises");
        crate::util::atomic::write_atomic(&self.progress, text.as_bytes())
    }

    /// Makes the complete store durable, renames it to `STORE` and removes the sidecar.
    pub fn finish(self) -> Result<PathBuf> {
        if self.completed != self.meta.images() {
            return Err(Error::input(
                self.partial.display().to_string(),
                format!(
                    "only {} of {} images are written",
                    self.completed,
                    self.meta.images()
                ),
            ));
        }
        self.file
            .sync_all()
            .map_err(|e| Error::io("fsync", &self.partial, e))?;
        drop(self.file);
        std::fs::rename(&self.partial, &self.out)
            .map_err(|e| Error::io("rename into place", &self.out, e))?;
        let dir = match self.out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        crate::util::atomic::sync_dir(&dir);
        match std::fs::remove_file(&self.progress) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io("remove", &self.progress, e)),
        }
        Ok(self.out)
    }
}
