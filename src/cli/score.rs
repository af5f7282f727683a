//! `reefscout score`: the scoring engine as a command, for interop with Python. It reads
//! patch embeddings and per-class exemplars from safetensors, scores every image on the
//! chosen backend, and writes classes, scores and counts back as safetensors.
//!
//! The work is [`crate::score::interop`].

use super::args::{list_text, sigma_default, BackendArgs};
use crate::score::backend::make_engine;
use crate::score::interop::{load_inputs, score_to_file, ScoreRequest, DEFAULT_CLASSES};
use crate::score::ScoreParams;
use crate::util::lock::lock_output;
use std::path::PathBuf;
use std::sync::OnceLock;

/// `--classes`' default as typed, `target,context`: [`DEFAULT_CLASSES`].
fn classes_default() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| list_text(DEFAULT_CLASSES))
}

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
    #[arg(long, value_delimiter = ',', default_value = classes_default())]
    pub classes: Vec<String>,
    /// Threshold σ per class, in class order (cosine, in [0, 1]).
    #[arg(long, value_delimiter = ',', default_value = sigma_default())]
    pub sigma: Vec<f32>,
    /// Sub-blocks per side of the patch grid for `block_counts` (default 3).
    #[arg(long, default_value_t = ScoreParams::DEFAULT_SPLIT)]
    pub split: usize,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Output safetensors: `class` [n,P] u8, `score` [n,P] f32, `counts` [n,C] u32,
    /// `block_counts` [n,split,split,C] u32. Written atomically.
    // The brackets are tensor shapes in `--help`, not links.
    #[allow(rustdoc::broken_intra_doc_links)]
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: &ScoreArgs) -> anyhow::Result<()> {
    let input_paths = [args.patches.as_path(), args.exemplars.as_path()];
    crate::util::paths::check_file_output("--out", &args.out, &input_paths)?;
    // Held until the output is written: a second run writing the same file is refused.
    let _lock = lock_output("--out", &args.out, &input_paths, &mut |n| eprintln!("{n}"))?;
    let removed = crate::util::atomic::remove_leftover_temps(&args.out);
    if removed > 0 {
        eprintln!(
            "notice: removed {removed} unfinished temporary file(s) of a killed run beside {}",
            args.out.display()
        );
    }
    let inputs = load_inputs(&ScoreRequest {
        patches: args.patches.clone(),
        exemplars: args.exemplars.clone(),
        classes: args.classes.clone(),
        sigma: args.sigma.clone(),
        split: args.split,
    })?;
    for w in &inputs.warnings {
        eprintln!("{w}");
    }
    let (engine, notice) = make_engine(args.backend.backend)?;
    if let Some(n) = notice {
        eprintln!("{n}");
    }
    score_to_file(engine.as_ref(), &inputs, &args.out)?;
    Ok(())
}
