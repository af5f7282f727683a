//! The embedding stage: images → DINOv2 patch tokens → an embedding store on disk.
//!
//! [`run`] lists the images, checks every file header and the model's interface before any
//! work, then embeds batch after batch. While the runtime (ONNX Runtime or OpenVINO) runs
//! one batch, another thread decodes and preprocesses the next one with rayon, handing it
//! over through a channel that holds one batch, so decoding stays off the critical path
//! without unbounded memory. Rows are appended to a resumable [`PartialStore`], which
//! becomes the store only when complete.
//!
//! - [`preprocess`]: decoding and the exact resize/crop/normalise, and click → patch mapping;
//! - [`onnx`]: finding ONNX Runtime, checking the model, slicing the patch tokens;
//! - `openvino`: the same model on OpenVINO, in f32 or bf16 (`--runtime openvino`, with the
//!   `openvino` feature);
//! - [`inference`]: the one runner over both, for the runtime and precision that
//!   [`crate::store::provenance`] names.

pub mod inference;
pub mod integrity;
pub mod onnx;
#[cfg(feature = "openvino")]
pub mod openvino;
pub mod preprocess;

use crate::store::file::{PartialStore, Resume, StoreDtype, StoreJob, StoreMeta};
use crate::store::provenance::Inference;
use crate::util::hash::file_sha256;
use crate::{Error, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// File extensions listed from a directory (compared case-insensitively).
pub const IMAGE_EXTENSIONS: [&str; 5] = ["jpg", "jpeg", "png", "tif", "tiff"];

/// The largest `--images` list file read (64 MiB).
pub const MAX_LIST_BYTES: u64 = 64 << 20;

/// One input image: the name recorded in the store and the file it is read from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageEntry {
    /// The file name relative to the directory, or the list file's line as written.
    pub name: String,
    pub path: PathBuf,
}

/// Lists the images of `source`: a directory (its image files, by extension, sorted by
/// file name; not recursive) or a list file (one path per line, relative to the list's own
/// directory unless absolute; blank lines and lines starting with `#` are skipped).
pub fn list_images(source: &Path) -> Result<Vec<ImageEntry>> {
    let meta = std::fs::metadata(source).map_err(|e| Error::io("read", source, e))?;
    let entries = if meta.is_dir() {
        list_dir(source)?
    } else {
        list_file(source)?
    };
    if entries.is_empty() {
        return Err(Error::format(
            source,
            if meta.is_dir() {
                format!(
                    "no images here (looked for {})",
                    IMAGE_EXTENSIONS.join(", ")
                )
            } else {
                "the list names no images".to_string()
            },
        ));
    }
    Ok(entries)
}

fn list_dir(dir: &Path) -> Result<Vec<ImageEntry>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io("list", dir, e))? {
        let entry = entry.map_err(|e| Error::io("list", dir, e))?;
        let path = entry.path();
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if !is_image {
            continue;
        }
        // An image name that is not a regular file (a FIFO would block the reader, a
        // device never ends) is refused rather than skipped or read.
        crate::util::inputs::check_regular_file(&path, "image", preprocess::MAX_FILE_BYTES)?;
        let name = entry.file_name().into_string().map_err(|n| {
            Error::format(
                dir.join(&n),
                "the file name is not UTF-8, so it cannot be recorded in the store",
            )
        })?;
        out.push(ImageEntry { name, path });
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

fn list_file(list: &Path) -> Result<Vec<ImageEntry>> {
    crate::util::inputs::check_regular_file(list, "image list", MAX_LIST_BYTES)?;
    let text = std::fs::read_to_string(list).map_err(|e| Error::io("read image list", list, e))?;
    let base = list.parent().unwrap_or(Path::new(""));
    let mut seen = std::collections::HashMap::new();
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let name = line.trim();
        if name.is_empty() || name.starts_with('#') {
            continue;
        }
        if let Some(first) = seen.insert(name.to_string(), i + 1) {
            return Err(Error::format(
                list,
                format!("line {} repeats `{name}` (first on line {first})", i + 1),
            ));
        }
        out.push(ImageEntry {
            name: name.to_string(),
            path: base.join(name),
        });
    }
    Ok(out)
}

/// A checked embedding run.
#[derive(Debug, Clone)]
pub struct EmbedConfig {
    pub model: PathBuf,
    /// A directory of images or a list file.
    pub images: PathBuf,
    /// The store to write.
    pub out: PathBuf,
    /// Images per model run (a model with a fixed batch axis overrides it).
    pub batch: usize,
    /// Crop side in pixels, a multiple of [`preprocess::PATCH_SIZE`].
    pub size: u32,
    pub dtype: StoreDtype,
    /// The runtime and precision (default ONNX Runtime, f32).
    pub inference: Inference,
    /// Draw a progress bar on stderr (only shown on a terminal).
    pub progress: bool,
}

impl EmbedConfig {
    /// Images per model run unless told otherwise.
    pub const DEFAULT_BATCH: usize = 8;
    /// DINOv2's crop side: 37×37 patches of 14 px.
    pub const DEFAULT_SIZE: u32 = 518;
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct EmbedSummary {
    pub out: PathBuf,
    pub meta: StoreMeta,
    /// Images that were already done in a partial store this run resumed.
    pub resumed_from: usize,
    /// Images embedded by this run.
    pub embedded: usize,
    /// Wall time from the first batch to the finished store.
    pub elapsed: Duration,
    /// Time spent inside the runtime.
    pub model_time: Duration,
    /// Images and model time after the first batch, whose run includes the runtime's
    /// one-off warm-up (what a steady-state comparison with another runner should use).
    pub steady_images: usize,
    pub steady_model_time: Duration,
    pub batch: usize,
    pub intra_threads: usize,
    /// Notices printed along the way (a partial that could not be resumed, a batch override).
    pub notices: Vec<String>,
}

impl EmbedSummary {
    /// Images per second over the whole run (decoding overlapped with the model).
    pub fn images_per_s(&self) -> f64 {
        self.embedded as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
    /// Images per second inside the model alone.
    pub fn model_images_per_s(&self) -> f64 {
        self.embedded as f64 / self.model_time.as_secs_f64().max(1e-9)
    }
    /// Images per second inside the model after the first batch, if there was more than one.
    pub fn steady_model_images_per_s(&self) -> Option<f64> {
        (self.steady_images > 0)
            .then(|| self.steady_images as f64 / self.steady_model_time.as_secs_f64().max(1e-9))
    }
}

/// Checks a `--size` value: a positive multiple of the patch size.
pub fn check_size(size: u32) -> Result<()> {
    if size == 0 || !size.is_multiple_of(preprocess::PATCH_SIZE) {
        return Err(Error::config(
            "--size",
            size,
            format!(
                "must be a positive multiple of the patch size, {}",
                preprocess::PATCH_SIZE
            ),
        ));
    }
    Ok(())
}

/// One preprocessed batch: images `first..first + count`, padded to the run batch.
struct Batch {
    first: usize,
    count: usize,
    pixels: Vec<f32>,
}

/// Embeds every image of `cfg` into the store at `cfg.out`, resuming a matching partial
/// store. `notice` receives one-line notices as they happen.
pub fn run(cfg: &EmbedConfig, notice: &mut dyn FnMut(&str)) -> Result<EmbedSummary> {
    check_size(cfg.size)?;
    if cfg.batch == 0 {
        return Err(Error::config("--batch", 0, "must be at least 1"));
    }
    let mut notices = Vec::new();
    let mut say = |s: String, notices: &mut Vec<String>| {
        notice(&s);
        notices.push(s);
    };

    let entries = list_images(&cfg.images)?;
    let input_paths: Vec<&Path> = [cfg.model.as_path(), cfg.images.as_path()]
        .into_iter()
        .chain(entries.iter().map(|e| e.path.as_path()))
        .collect();
    crate::util::paths::check_file_output("--out", &cfg.out, &input_paths)?;
    let inputs: Vec<String> = entries
        .par_iter()
        .map(|e| {
            preprocess::check_header(&e.path)?;
            integrity::fingerprint(&e.path)
        })
        .collect::<Result<_>>()?;

    let size = cfg.size as usize;
    let patch = preprocess::PATCH_SIZE as usize;
    let mut model = inference::Runner::open(&cfg.model, size, patch, cfg.batch, cfg.inference)?;
    let ran = model.inference();
    if ran != cfg.inference {
        say(
            format!(
                "{}: OpenVINO runs this CPU in {} only (no bf16 unit); the store records {}",
                cfg.model.display(),
                ran.precision.name(),
                ran.describe()
            ),
            &mut notices,
        );
    }
    let batch = match model.fixed_batch() {
        Some(b) if b != cfg.batch => {
            say(
                format!(
                    "{}: the model's batch axis is fixed to {b}; using --batch {b}",
                    cfg.model.display()
                ),
                &mut notices,
            );
            b
        }
        _ => cfg.batch,
    };

    let job = StoreJob {
        model: cfg
            .model
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        model_sha256: file_sha256(&cfg.model)?,
        size,
        patch_size: patch,
        images: entries.iter().map(|e| e.name.clone()).collect(),
        dtype: cfg.dtype,
        inference: ran,
    };
    // Held until the store is finished: a second run on the same store is refused.
    let _lock = crate::util::lock::lock_output("--out", &cfg.out, &input_paths, &mut |n| {
        say(n, &mut notices)
    })?;
    let mut store = match PartialStore::find_with_inputs(&cfg.out, &job, &inputs)? {
        Resume::Continue(p) => Some(*p),
        Resume::Fresh { notice: Some(n) } => {
            say(n, &mut notices);
            None
        }
        Resume::Fresh { notice: None } => None,
    };
    let start = store.as_ref().map_or(0, |s| s.completed());
    if start > 0 {
        say(
            format!(
                "resuming {}: {start} of {} images already embedded",
                cfg.out.display(),
                entries.len()
            ),
            &mut notices,
        );
    }

    let n = entries.len();
    let bar = progress_bar(cfg.progress, n as u64, start as u64);
    let began = Instant::now();
    let mut model_time = Duration::ZERO;
    let (mut steady_images, mut steady_model_time) = (0, Duration::ZERO);
    let mut zeros = integrity::TokenStats::default();
    let per_image = 3 * size * size;

    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Batch>>(1);
        let entries = &entries;
        scope.spawn(move || {
            for first in (start..n).step_by(batch) {
                let count = batch.min(n - first);
                let mut pixels = vec![0f32; batch * per_image];
                let decoded = pixels
                    .par_chunks_mut(per_image)
                    .zip(&entries[first..first + count])
                    .try_for_each(|(out, e)| preprocess::preprocess_file(&e.path, cfg.size, out));
                let failed = decoded.is_err();
                let msg = decoded.map(|()| Batch {
                    first,
                    count,
                    pixels,
                });
                if tx.send(msg).is_err() || failed {
                    return;
                }
            }
        });
        for msg in rx {
            let b = msg?;
            let t0 = Instant::now();
            let tokens = model.run(&b.pixels, b.count)?;
            let took = t0.elapsed();
            let names: Vec<&str> = entries[b.first..b.first + b.count]
                .iter()
                .map(|e| e.name.as_str())
                .collect();
            let patches = tokens.layout.patches;
            zeros.add(integrity::check_tokens(
                &cfg.model,
                &names,
                &tokens.values,
                patches,
                tokens.dim,
            )?);
            if model_time > Duration::ZERO {
                steady_images += b.count;
                steady_model_time += took;
            }
            model_time += took;
            let p = match store.as_mut() {
                Some(p) => {
                    let m = p.meta();
                    if (m.dim, m.cls, m.registers)
                        != (tokens.dim, tokens.layout.cls, tokens.layout.registers)
                    {
                        return Err(Error::format(
                            &cfg.model,
                            format!(
                                "output has d = {} and {}, but the partial store being resumed has d = {} (delete {} to start over)",
                                tokens.dim,
                                tokens.layout.describe(),
                                m.dim,
                                crate::store::file::partial_path(&cfg.out).display()
                            ),
                        ));
                    }
                    p
                }
                None => {
                    let meta = StoreMeta {
                        grid_side: job.grid_side(),
                        dim: tokens.dim,
                        cls: tokens.layout.cls,
                        registers: tokens.layout.registers,
                        job: job.clone(),
                    };
                    store.insert(PartialStore::create_with_inputs(
                        &cfg.out,
                        meta,
                        inputs.clone(),
                    )?)
                }
            };
            debug_assert_eq!(p.completed(), b.first);
            p.append(&tokens.values)?;
            bar.inc(b.count as u64);
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    if let Some(w) = zeros.warning(&cfg.model) {
        say(w, &mut notices);
    }

    let store = store.ok_or_else(|| {
        Error::input(
            cfg.out.display().to_string(),
            "nothing was embedded and there is no partial store to finish",
        )
    })?;
    let meta = store.meta().clone();
    let out = store.finish()?;
    Ok(EmbedSummary {
        out,
        meta,
        resumed_from: start,
        embedded: n - start,
        elapsed: began.elapsed(),
        model_time,
        steady_images,
        steady_model_time,
        batch,
        intra_threads: model.intra_threads(),
        notices,
    })
}

fn progress_bar(show: bool, len: u64, pos: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} {wide_bar} {pos}/{len} images  {per_sec}  eta {eta}",
        )
        .expect("valid template"),
    );
    bar.set_position(pos);
    bar.reset_eta();
    bar
}
