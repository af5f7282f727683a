//! `reefscout embed`: images → DINOv2 patch embeddings in a resumable store. The arguments
//! are checked (files exist, `--size` a multiple of 14, `--batch` ≥ 1, the output's
//! directory exists, a runtime that has the precision) before the model is loaded or any
//! image decoded; the work itself is [`crate::embed::run`].

use super::args::choice;
use crate::embed::{self, EmbedConfig};
use crate::store::file::StoreDtype;
use crate::store::provenance::{Inference, Precision, Runtime};
use crate::{Error, Result};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, clap::Args)]
pub struct EmbedArgs {
    /// ONNX model: one float input [B, 3, H, W] (usually `pixel_values`), output
    /// `last_hidden_state` (or its only output) [B, T, d].
    #[arg(long)]
    pub model: PathBuf,
    /// A directory of .jpg/.jpeg/.png/.tif/.tiff images (sorted by file name), or a text
    /// file with one image path per line (relative to the list's directory).
    #[arg(long)]
    pub images: PathBuf,
    /// The store to write (safetensors). `STORE.partial` and `STORE.progress` hold an
    /// unfinished run, which the same command resumes.
    #[arg(long)]
    pub out: PathBuf,
    /// Images per model run (default 8).
    #[arg(long, default_value_t = EmbedConfig::DEFAULT_BATCH)]
    pub batch: usize,
    /// Crop side in pixels, a multiple of the patch size 14 (default 518: 37×37 patches).
    #[arg(long, default_value_t = EmbedConfig::DEFAULT_SIZE)]
    pub size: u32,
    /// Store the embeddings as f16 instead of f32 (half the disk).
    #[arg(long)]
    pub f16: bool,
    /// The runtime that runs the model: ONNX Runtime, or OpenVINO (`pip install openvino`).
    #[arg(long, value_parser = choice::<Runtime>(), default_value_t = Inference::default().runtime)]
    pub runtime: Runtime,
    /// The model's arithmetic: f32, or bf16 (with `--runtime openvino`; AMX where the CPU
    /// has it). The store stays f32 (or f16 with `--f16`).
    #[arg(long, value_parser = choice::<Precision>(), default_value_t = Inference::default().precision)]
    pub precision: Precision,
}

fn check_file(field: &str, path: &Path) -> Result<()> {
    if !path.is_file() {
        return Err(Error::config(
            field,
            path.display(),
            if path.exists() {
                "is not a file"
            } else {
                "does not exist"
            },
        ));
    }
    Ok(())
}

/// Checks `args` into a run configuration, touching nothing.
pub fn config(args: &EmbedArgs) -> Result<EmbedConfig> {
    embed::check_size(args.size)?;
    let inference = Inference::new(args.runtime, args.precision).check()?;
    if args.batch == 0 {
        return Err(Error::config("--batch", 0, "must be at least 1"));
    }
    let side = args.size as u128;
    crate::util::memory::check_estimate(
        &format!("--batch {} --size {}", args.batch, args.size),
        "the model's input batch (f32, 3 channels)",
        args.batch as u128 * 3 * side * side * 4,
    )?;
    check_file("--model", &args.model)?;
    if !args.images.exists() {
        return Err(Error::config(
            "--images",
            args.images.display(),
            "does not exist (need a directory of images or a list file)",
        ));
    }
    if args.out.is_dir() {
        return Err(Error::config(
            "--out",
            args.out.display(),
            "is a directory; name the store file",
        ));
    }
    let dir = match args.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(Error::config(
            "--out",
            args.out.display(),
            format!("its directory {} does not exist", dir.display()),
        ));
    }
    Ok(EmbedConfig {
        model: args.model.clone(),
        images: args.images.clone(),
        out: args.out.clone(),
        batch: args.batch,
        size: args.size,
        dtype: if args.f16 {
            StoreDtype::F16
        } else {
            StoreDtype::F32
        },
        inference,
        progress: std::io::stderr().is_terminal(),
    })
}

pub fn run(args: &EmbedArgs) -> anyhow::Result<()> {
    let cfg = config(args)?;
    let summary = embed::run(&cfg, &mut |n| eprintln!("{n}"))?;
    let m = &summary.meta;
    println!(
        "{}: {} images × {} patches × d={} {} ({}), tokens {}{}",
        summary.out.display(),
        m.images(),
        m.patches(),
        m.dim,
        m.job.dtype.name(),
        m.job.model,
        crate::embed::onnx::TokenLayout {
            cls: m.cls,
            registers: m.registers,
            patches: m.patches(),
        }
        .describe(),
        if m.job.inference == Inference::default() {
            String::new()
        } else {
            format!(", {}", m.job.inference.describe())
        }
    );
    println!(
        "embedded {} images in {:.2} s: {:.2} images/s end to end, {:.2} images/s in the model{} (batch {}, {} intra-op threads){}",
        summary.embedded,
        summary.elapsed.as_secs_f64(),
        summary.images_per_s(),
        summary.model_images_per_s(),
        summary
            .steady_model_images_per_s()
            .map(|r| format!(", {r:.2} after the first batch"))
            .unwrap_or_default(),
        summary.batch,
        summary.intra_threads,
        if summary.resumed_from > 0 {
            format!("; resumed after {}", summary.resumed_from)
        } else {
            String::new()
        }
    );
    Ok(())
}
