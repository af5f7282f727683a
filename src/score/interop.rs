//! The scoring engine as a file-to-file operation, for interop with Python (`reefscout
//! score`): patch embeddings and per-class exemplars from safetensors in, classes, scores
//! and counts as safetensors out. Every input check happens before any scoring, and each
//! failure is one line naming the file, the tensor and its shape. The output is locked for
//! the whole run, so two runs writing one file never mix.

use crate::score::tensors::{write_atomic, OutTensor, TensorFile};
use crate::score::{ExemplarSet, Job, ScoreEngine, ScoreParams};
use crate::store::PatchStore;
use crate::{Error, Result};
use safetensors::Dtype;
use std::path::{Path, PathBuf};

/// The class tensor names read unless told otherwise, in class order.
pub const DEFAULT_CLASSES: [&str; 2] = ["target", "context"];

/// What to score: the two files, the class tensor names, thresholds and split.
#[derive(Debug, Clone)]
pub struct ScoreRequest {
    pub patches: PathBuf,
    pub exemplars: PathBuf,
    pub classes: Vec<String>,
    pub sigma: Vec<f32>,
    pub split: usize,
}

/// The inputs of `score`, read and checked.
pub struct ScoreInputs {
    pub store: PatchStore,
    pub classes: Vec<ExemplarSet>,
    pub params: ScoreParams,
    /// Zero vectors among the patches or the exemplars, one line each.
    pub warnings: Vec<String>,
}

/// Reads and checks every input of `args` (no scoring).
pub fn load_inputs(args: &ScoreRequest) -> Result<ScoreInputs> {
    let pf = TensorFile::read(&args.patches)?;
    let pshape = pf.shape("patches")?;
    let where_p = format!("{}: tensor `patches` {pshape:?}", args.patches.display());
    let [images, patches, dim] = pshape[..] else {
        return Err(Error::input(where_p, "need 3 axes [n_images, P, d]"));
    };
    crate::store::grid_side(&where_p, patches)?;
    let (_, data) = pf.f32("patches")?;
    let store = PatchStore::new(&where_p, data, images, patches, dim)?;
    let mut warnings = Vec::new();
    let (zeros, first) = store.zero_vectors();
    let first = first.map_or(String::new(), |(i, p)| format!("image {i}, patch {p}"));
    warnings.extend(crate::store::zero_vectors_warning(&where_p, zeros, &first));

    if args.classes.is_empty() || args.classes.len() > 255 {
        return Err(Error::config(
            "--classes",
            args.classes.join(","),
            "need 1 to 255 classes",
        ));
    }
    let ef = TensorFile::read(&args.exemplars)?;
    let mut classes = Vec::with_capacity(args.classes.len());
    for name in &args.classes {
        let shape = ef.shape(name)?;
        let what = format!("{}: tensor `{name}` {shape:?}", args.exemplars.display());
        let [_, d] = shape[..] else {
            return Err(Error::input(what, "need 2 axes [m, d]"));
        };
        if d != dim {
            return Err(Error::input(
                what,
                format!("has d = {d} but `patches` {pshape:?} has d = {dim}"),
            ));
        }
        let (_, raw) = ef.f32(name)?;
        let (zeros, first) = crate::store::zero_rows(&raw, dim);
        let first = first.map_or(String::new(), |r| format!("row {r}"));
        warnings.extend(crate::store::zero_vectors_warning(&what, zeros, &first));
        classes.push(ExemplarSet::new(&what, raw, dim)?);
    }
    let params = ScoreParams {
        sigma: args.sigma.clone(),
        split: args.split,
        epsilon: ScoreParams::epsilon_for_dim(dim),
    };
    params.validate_named(patches, classes.len(), ["--classes", "--sigma", "--split"])?;
    Ok(ScoreInputs {
        store,
        classes,
        params,
        warnings,
    })
}

/// Scores every image of `inputs` on `engine` and writes the decisions to `out`.
pub fn score_to_file(engine: &dyn ScoreEngine, inputs: &ScoreInputs, out: &Path) -> Result<()> {
    let store = &inputs.store;
    let jobs: Vec<Job> = (0..store.images())
        .map(|image| Job {
            image,
            classes: inputs.classes.iter().collect(),
        })
        .collect();
    let results = engine.score(store, &jobs, &inputs.params)?;

    let (n, p, c, s) = (
        store.images(),
        store.patches(),
        inputs.classes.len(),
        inputs.params.split,
    );
    let class: Vec<u8> = results
        .iter()
        .flat_map(|r| r.class.iter().copied())
        .collect();
    let score: Vec<f32> = results
        .iter()
        .flat_map(|r| r.score.iter().copied())
        .collect();
    let counts: Vec<u32> = results
        .iter()
        .flat_map(|r| r.counts.iter().copied())
        .collect();
    let blocks: Vec<u32> = results
        .iter()
        .flat_map(|r| r.block_counts.iter().copied())
        .collect();
    write_atomic(
        out,
        &[
            OutTensor::new("class", Dtype::U8, vec![n, p], &class),
            OutTensor::new("score", Dtype::F32, vec![n, p], &score),
            OutTensor::new("counts", Dtype::U32, vec![n, c], &counts),
            OutTensor::new("block_counts", Dtype::U32, vec![n, s, s, c], &blocks),
        ],
    )
}
