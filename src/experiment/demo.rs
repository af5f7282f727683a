//! The embedded default experiment (`reefscout demo`): both synthetic sites, every species
//! and policy, then the sparse site rendered as imagery, embedded with the bundled
//! descriptor model and replayed, so images → embeddings → scores → decisions → rewards →
//! reports run end to end.

use super::outputs::{begin_folder, write_run_outputs};
use super::summary::{SourceSummary, Summary};
use crate::score::ScoreEngine;
use crate::sim::curves::RewardCurve;
use crate::sim::{hard_substrate_blocks, run_species, SimConfig, SpeciesRun};
use crate::site::synthetic::{generate, SiteKind, SyntheticSpec};
use crate::survey::scorer::Thresholds;
use crate::util::atomic::write_atomic;
use crate::util::folder::StagedFolder;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Default greedy trials of the demo (the paper uses 100: pass `--trials 100`).
pub const DEMO_TRIALS: usize = 15;
/// Default embedding dimension of the demo (ViT-S/14).
pub const DEMO_DIM: usize = 384;

/// The demo as a validated, typed configuration.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    pub out: PathBuf,
    pub sites: Vec<SyntheticSpec>,
    pub sim: SimConfig,
    /// Render, embed and replay the small imagery site too.
    pub imagery: bool,
}

/// What one demo run produced.
#[derive(Debug, Clone)]
pub struct DemoOutput {
    pub runs: Vec<SpeciesRun>,
    pub wall_s: f64,
    pub engine: String,
    /// The imagery site's orthomosaic thumbnail, for its heatmaps.
    pub thumbnail: Option<image::RgbImage>,
    /// What the imagery part did, or why it was skipped.
    pub imagery: serde_json::Value,
}

impl DemoOutput {
    pub fn curves(&self) -> Vec<RewardCurve> {
        self.runs.iter().flat_map(|r| r.curves.clone()).collect()
    }
}

/// Runs every site and species of the demo on `engine`.
pub fn run_demo(
    cfg: &DemoConfig,
    engine: &dyn ScoreEngine,
    show_progress: bool,
) -> crate::Result<DemoOutput> {
    let start = Instant::now();
    let imagery_steps = if cfg.imagery {
        (IMAGERY_GRID * IMAGERY_GRID * 3) as u64
    } else {
        0
    };
    let steps: u64 = cfg
        .sites
        .iter()
        .map(|s| (s.grid * s.grid * 3) as u64)
        .sum::<u64>()
        + imagery_steps;
    let bar = if show_progress {
        ProgressBar::new(steps)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:24} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    let mut runs = Vec::new();
    for spec in &cfg.sites {
        bar.set_message(format!("{}: generating", spec.kind.name()));
        let site = generate(spec)?;
        let hard = hard_substrate_blocks(&site, &cfg.sim)?;
        for species in 0..site.species.len() {
            bar.set_message(format!("{}: {}", site.name, site.species[species]));
            runs.push(run_species(
                &site,
                species,
                &hard,
                engine,
                &cfg.sim,
                &|n| bar.inc(n),
            )?);
        }
    }
    let (mut thumbnail, mut imagery) = (None, serde_json::Value::Null);
    if cfg.imagery {
        bar.set_message(format!("{IMAGERY_SITE}: rendering"));
        match crate::embed::onnx::find_onnxruntime() {
            Err(e) => {
                imagery = serde_json::json!({"skipped": e.to_string()});
            }
            Ok(_) => {
                let part = run_imagery(&cfg.out.join(IMAGERY_SITE), cfg, engine, &|n| bar.inc(n))?;
                runs.extend(part.runs);
                thumbnail = part.thumbnail;
                imagery = part.summary;
            }
        }
    }
    bar.finish_and_clear();
    Ok(DemoOutput {
        runs,
        wall_s: start.elapsed().as_secs_f64(),
        engine: engine.describe(),
        thumbnail,
        imagery,
    })
}

/// The imagery site's name in the outputs.
pub const IMAGERY_SITE: &str = "rendered-sparse";
/// Its grid (15×15 cells over 10 m) and image side (252 px, 18×18 patches): small enough to
/// render, embed and replay in seconds.
pub const IMAGERY_GRID: usize = 15;
const IMAGERY_SITE_M: f64 = 10.0;
const IMAGERY_PX: usize = 252;
/// Thresholds for the descriptor model, whose cosines run higher than DINOv2's.
pub const DESCRIPTOR_SIGMA: Thresholds = Thresholds::new_const(0.5, 0.5);
/// The descriptor model of `assets/`, bundled so the demo needs no files beside the binary.
pub static DESCRIPTOR_ONNX: &[u8] = include_bytes!("../../assets/descriptor.onnx");

struct ImageryPart {
    runs: Vec<SpeciesRun>,
    thumbnail: Option<image::RgbImage>,
    summary: serde_json::Value,
}

/// Renders the sparse site as imagery into `dir`, embeds it with the descriptor model and
/// runs every species on it: images → embeddings → scores → decisions → rewards, end to end.
fn run_imagery(
    dir: &Path,
    cfg: &DemoConfig,
    engine: &dyn ScoreEngine,
    progress: &dyn Fn(u64),
) -> crate::Result<ImageryPart> {
    use crate::embed::EmbedConfig;
    use crate::site::render::{render_site, RenderSpec};
    use crate::store::file::StoreDtype;
    let start = Instant::now();
    let spec = RenderSpec {
        seed: cfg.sim.seed,
        grid: IMAGERY_GRID,
        site_m: IMAGERY_SITE_M,
        image_px: IMAGERY_PX,
        ..RenderSpec::new(SiteKind::Sparse)
    };
    let site_dir = dir.join("site");
    render_site(&spec, &site_dir)?;
    let model = dir.join("descriptor.onnx");
    write_atomic(&model, DESCRIPTOR_ONNX)?;
    let embedded = crate::embed::run(
        &EmbedConfig {
            model,
            images: site_dir.join("images"),
            out: site_dir.join(crate::site::manifest::DEFAULT_STORE),
            batch: 8,
            size: IMAGERY_PX as u32,
            dtype: StoreDtype::F32,
            inference: Default::default(),
            progress: false,
        },
        &mut |_| {},
    )?;
    let mut loaded = super::source::load_site(&site_dir)?;
    loaded.site.name = IMAGERY_SITE.to_string();
    let site = &loaded.site;
    let mut sim = cfg.sim.clone();
    sim.thresholds = DESCRIPTOR_SIGMA;
    sim.epsilon = crate::score::ScoreParams::epsilon_for_dim(site.store.dim());
    let hard = hard_substrate_blocks(site, &sim)?;
    let runs = (0..site.species.len())
        .map(|species| run_species(site, species, &hard, engine, &sim, progress))
        .collect::<crate::Result<Vec<_>>>()?;
    let meta = loaded.store.meta();
    let summary = serde_json::json!({
        "site": IMAGERY_SITE,
        "dir": site_dir.display().to_string(),
        "grid": IMAGERY_GRID,
        "site_m": IMAGERY_SITE_M,
        "image_px": IMAGERY_PX,
        "model": meta.job.model,
        "model_sha256": meta.job.model_sha256,
        "dim": meta.dim,
        "patches_per_image": meta.patches(),
        "sigma": [sim.thresholds.target(), sim.thresholds.context()],
        "embed_images_per_s": embedded.images_per_s(),
        "wall_s": start.elapsed().as_secs_f64(),
    });
    Ok(ImageryPart {
        runs,
        thumbnail: loaded.thumbnail,
        summary,
    })
}

/// Checks, locks and stages the demo's output folder, before any work (see
/// [`begin_folder`]); the demo has no inputs but its flags.
pub fn begin(cfg: &DemoConfig, notice: &mut dyn FnMut(String)) -> crate::Result<StagedFolder> {
    begin_folder("--out", &cfg.out, &[], &[], notice)
}

/// The whole demo into its output folder, staged by [`begin`]: the run (the rendered site
/// included) and its outputs go into the staged copy, which then replaces the folder whole.
pub fn run_into_folder(
    cfg: &DemoConfig,
    folder: StagedFolder,
    engine: &dyn ScoreEngine,
    show_progress: bool,
) -> crate::Result<DemoOutput> {
    let staged = DemoConfig {
        out: folder.path().to_path_buf(),
        ..cfg.clone()
    };
    let mut out = run_demo(&staged, engine, show_progress)?;
    // The summary names the rendered site where it will be, not where it was staged.
    if let Some(dir) = out.imagery.get_mut("dir") {
        let final_dir = cfg.out.join(IMAGERY_SITE).join("site");
        *dir = serde_json::Value::String(final_dir.display().to_string());
    }
    write_outputs(cfg, &out, folder.path())?;
    folder.commit()?;
    Ok(out)
}

/// Writes every output file atomically; `summary.json` goes last, so its presence marks a
/// complete run.
pub fn write_outputs(cfg: &DemoConfig, out: &DemoOutput, dir: &Path) -> crate::Result<()> {
    let source = SourceSummary::Embedded {
        dim: cfg.sites.first().map_or(0, |s| s.dim),
        sites: cfg
            .sites
            .iter()
            .map(|s| s.kind.name().to_string())
            .collect(),
        grid: cfg.sites.first().map_or(0, |s| s.grid),
        patches_per_image: cfg.sites.first().map_or(0, |s| s.patch_side * s.patch_side),
        imagery: out.imagery.clone(),
    };
    // The grids first: `summary.json`, written last by `write_run_outputs`, marks the end.
    crate::report::grid::write_run_grids(dir, &out.runs)?;
    write_run_outputs(
        dir,
        &out.runs,
        |run| out.thumbnail.as_ref().filter(|_| run.site == IMAGERY_SITE),
        |fits| {
            Summary::new(
                &cfg.sim,
                out.engine.clone(),
                out.wall_s,
                source,
                &out.runs,
                fits,
            )
        },
    )
}
