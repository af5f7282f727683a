//! `reefscout store info STORE [--json]`: what an embedding store holds, read from its
//! header alone (the file is memory-mapped, the embeddings are not touched).

use crate::embed::onnx::TokenLayout;
use crate::store::file::{StoreFile, FORMAT};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct StoreArgs {
    #[command(subcommand)]
    pub command: StoreCommand,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum StoreCommand {
    /// Print a store's shape, dtype, model and hash, preprocessing size, token layout,
    /// runtime and precision, and images.
    Info {
        /// The store (a safetensors file written by `reefscout embed`).
        store: PathBuf,
        /// Print one JSON object instead (with every image name).
        #[arg(long)]
        json: bool,
    },
}

/// Names shown at each end of the image list in the text output.
const SHOWN: usize = 3;

/// The text or JSON report of `store info`.
pub fn info(store: &StoreFile, json: bool) -> String {
    let m = store.meta();
    let layout = TokenLayout {
        cls: m.cls,
        registers: m.registers,
        patches: m.patches(),
    };
    let names = &m.job.images;
    if json {
        let v = serde_json::json!({
            "path": store.path().display().to_string(),
            "bytes": store.file_bytes(),
            "format": FORMAT,
            "tensor": "patches",
            "shape": [m.images(), m.patches(), m.dim],
            "dtype": m.job.dtype.name(),
            "model": m.job.model,
            "model_sha256": m.job.model_sha256,
            "size": m.job.size,
            "patch_size": m.job.patch_size,
            "grid_side": m.grid_side,
            "cls": m.cls,
            "registers": m.registers,
            "runtime": m.job.inference.runtime.name(),
            "precision": m.job.inference.precision.name(),
            "images": m.images(),
            "names": names,
        });
        return serde_json::to_string_pretty(&v).expect("json serialises");
    }
    let listed = if names.len() <= 2 * SHOWN {
        names.join(", ")
    } else {
        format!(
            "{}, …, {}",
            names[..SHOWN].join(", "),
            names[names.len() - SHOWN..].join(", ")
        )
    };
    [
        format!(
            "store    {} ({})",
            store.path().display(),
            human_bytes(store.file_bytes())
        ),
        format!("format   {FORMAT}"),
        format!(
            "shape    patches [{}, {}, {}] {} (images, patches, d)",
            m.images(),
            m.patches(),
            m.dim,
            m.job.dtype.name()
        ),
        format!("model    {} (sha256 {})", m.job.model, m.job.model_sha256),
        format!(
            "pixels   {} px crop, {} px patches, {}×{} grid",
            m.job.size, m.job.patch_size, m.grid_side, m.grid_side
        ),
        format!("tokens   {} (patches kept)", layout.describe()),
        format!(
            "runtime  {}, precision {}",
            m.job.inference.runtime.name(),
            m.job.inference.precision.name()
        ),
        format!("images   {}: {listed}", m.images()),
    ]
    .join("\n")
}

/// The store's size, compact and exact: `3.5 GiB = 3800000000 bytes`.
fn human_bytes(n: usize) -> String {
    let compact = crate::util::memory::human_bytes(n as u128);
    if n < 1024 {
        compact
    } else {
        format!("{compact} = {n} bytes")
    }
}

pub fn run(args: &StoreArgs) -> anyhow::Result<()> {
    match &args.command {
        StoreCommand::Info { store, json } => {
            let file = StoreFile::open(store)?;
            println!("{}", info(&file, *json));
        }
    }
    Ok(())
}
