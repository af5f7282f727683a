//! `reefscout score`: the scoring engine as a command, for interop with Python. It reads
//! patch embeddings and per-class exemplars from safetensors, scores every image on the
//! chosen backend, and writes classes, scores and counts back as safetensors.
//!
//! Every input check happens before any scoring, and each failure is one line naming the
//! file, the tensor and its shape.

use crate::score::backend::{make_engine, BackendChoice};
use crate::score::tensors::{write_atomic, OutTensor, TensorFile};
use crate::score::{ExemplarSet, Job, ScoreParams};
use crate::store::PatchStore;
use crate::{Error, Result};
use safetensors::Dtype;
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct ScoreArgs {
    /// safetensors file with the tensor `patches` [n_images, P, d], f32 or f16; P must be a
    /// square (the patch grid side²).
    #[arg(long)]
    pub patches: PathBuf,
    /// safetensors file with one 2-D tensor [m_c, d] per class, named as in --classes.
    #[arg(long)]
    pub exemplars: PathBuf,
    /// Class tensor names, in class order (class k in the output is the k-th, 1-based).
    #[arg(long, value_delimiter = ',', default_value = "target,context")]
    pub classes: Vec<String>,
    /// Threshold σ per class, in class order (cosine, in [0, 1]).
    #[arg(long, value_delimiter = ',', default_value = "0.3,0.1")]
    pub sigma: Vec<f32>,
    /// Sub-blocks per side of the patch grid for `block_counts` (default 3).
    #[arg(long, default_value_t = 3)]
    pub split: usize,
    /// Scoring backend: auto (a hardware GPU, else the CPU engine), gpu, or cpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Output safetensors: `class` [n,P] u8, `score` [n,P] f32, `counts` [n,C] u32,
    /// `block_counts` [n,split,split,C] u32. Written atomically.
    #[arg(long)]
    pub out: PathBuf,
}

/// The inputs of `score`, read and checked.
pub struct ScoreInputs {
    pub store: PatchStore,
    pub classes: Vec<ExemplarSet>,
    pub params: ScoreParams,
}

/// Reads and checks every input of `args` (no scoring).
pub fn load_inputs(args: &ScoreArgs) -> Result<ScoreInputs> {
    let pf = TensorFile::read(&args.patches)?;
    let pshape = pf.shape("patches")?;
    let where_p = format!("{}: tensor `patches` {pshape:?}", args.patches.display());
    let [images, patches, dim] = pshape[..] else {
        return Err(Error::input(where_p, "need 3 axes [n_images, P, d]"));
    };
    crate::store::grid_side(&where_p, patches)?;
    let (_, data) = pf.f32("patches")?;
    let store = PatchStore::new(&where_p, data, images, patches, dim)?;

    if args.classes.is_empty() || args.classes.len() > 255 {
        return Err(Error::config(
            "classes",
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
        classes.push(ExemplarSet::new(&what, raw, dim)?);
    }
    let params = ScoreParams {
        sigma: args.sigma.clone(),
        split: args.split,
        epsilon: ScoreParams::epsilon_for_dim(dim),
    };
    params.validate(patches, classes.len())?;
    Ok(ScoreInputs {
        store,
        classes,
        params,
    })
}

pub fn run(args: &ScoreArgs) -> anyhow::Result<()> {
    let inputs = load_inputs(args)?;
    let (engine, notice) = make_engine(args.backend)?;
    if let Some(n) = notice {
        eprintln!("{n}");
    }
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
        args.split,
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
        &args.out,
        &[
            OutTensor::new("class", Dtype::U8, vec![n, p], &class),
            OutTensor::new("score", Dtype::F32, vec![n, p], &score),
            OutTensor::new("counts", Dtype::U32, vec![n, c], &counts),
            OutTensor::new("block_counts", Dtype::U32, vec![n, s, s, c], &blocks),
        ],
    )?;
    Ok(())
}
