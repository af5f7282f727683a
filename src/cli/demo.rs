//! `reefscout demo`: the embedded default end to end. Generates both synthetic sites, runs
//! every species and policy, prints the reward table, and writes `curves.csv`,
//! `summary.json`, and per site and species a reward plot, a per-cell heatmap and the
//! context-vs-target scatter into `--out`.

use crate::report::{self, write_atomic};
use crate::score::backend::{make_engine, BackendChoice};
use crate::score::ScoreEngine;
use crate::sim::curves::RewardCurve;
use crate::sim::{hard_substrate_blocks, run_species, SimConfig, SpeciesRun};
use crate::site::synthetic::{generate, SiteKind, SyntheticSpec};
use crate::survey::context::ContextParams;
use crate::survey::policy::StuckRule;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Default greedy trials of the demo (the paper uses 100: pass `--trials 100`).
pub const DEMO_TRIALS: usize = 15;
/// Default embedding dimension of the demo (ViT-S/14).
pub const DEMO_DIM: usize = 384;
/// Times at which the table reports the percent sampled.
pub const TABLE_TIMES: [usize; 4] = [25, 40, 50, 100];

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Directory for curves.csv, summary.json and the PNGs (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Greedy trials per configuration (the paper: 100).
    #[arg(long, default_value_t = DEMO_TRIALS)]
    pub trials: usize,
    /// Embedding dimension of the synthetic patches (384 ViT-S, 768 ViT-B).
    #[arg(long, default_value_t = DEMO_DIM)]
    pub dim: usize,
    /// Sites to run (default: the paper's two, sparse and uniform; also patchy, drift).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = SiteKind::PAPER)]
    pub sites: Vec<SiteKind>,
    #[command(flatten)]
    pub survey: SurveyArgs,
    /// Scoring backend: wgpu on a hardware GPU, the CPU engine otherwise (auto).
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Cells per side of each site's grid (the paper's sites: 30 over 20 m).
    #[arg(long, default_value_t = 30)]
    pub grid: usize,
    /// Patches per side of each image (DINOv2 at 518 px: 37).
    #[arg(long, default_value_t = 37)]
    pub patch_side: usize,
    /// Skip the rendered-imagery site (the sparse site rendered as JPEGs, embedded by the
    /// bundled descriptor model through ONNX Runtime, then replayed).
    #[arg(long)]
    pub no_imagery: bool,
}

/// The survey settings `demo` and `simulate` share: the context buffer and the stuck rule.
#[derive(Debug, Clone, clap::Args)]
pub struct SurveyArgs {
    /// What a greedy trial boxed in by visited cells does.
    #[arg(long, value_enum, default_value_t = StuckRule::RandomStep)]
    pub stuck: StuckRule,
    /// Context patches sampled per buffer update, K.
    #[arg(long, default_value_t = 25)]
    pub k: usize,
    /// Context buffer capacity, M (a multiple of K).
    #[arg(long, default_value_t = 200)]
    pub capacity: usize,
    /// Target patches an observation needs to update a running buffer, τ.
    #[arg(long, default_value_t = 5)]
    pub tau: u32,
}

impl SurveyArgs {
    /// Copies the settings into `cfg`.
    pub fn apply(&self, cfg: &mut SimConfig) {
        cfg.stuck = self.stuck;
        cfg.context = ContextParams {
            k: self.k,
            capacity: self.capacity,
            tau: self.tau,
        };
    }
}

/// The demo as a validated, typed configuration.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    pub out: PathBuf,
    pub sites: Vec<SyntheticSpec>,
    pub sim: SimConfig,
    /// Render, embed and replay the small imagery site too.
    pub imagery: bool,
}

impl DemoArgs {
    pub fn to_config(&self) -> crate::Result<DemoConfig> {
        if self.dim == 0 {
            return Err(crate::Error::config("--dim", 0, "must be ≥ 1"));
        }
        if self.grid < 3 {
            return Err(crate::Error::config("--grid", self.grid, "must be ≥ 3"));
        }
        if self.patch_side < 3 {
            return Err(crate::Error::config(
                "--patch-side",
                self.patch_side,
                "must be ≥ 3 so every image has 3×3 sub-blocks",
            ));
        }
        if self.sites.is_empty() {
            return Err(crate::Error::config(
                "--sites",
                "",
                "name at least one site",
            ));
        }
        let mut sim = SimConfig::new(self.dim);
        sim.seed = self.seed;
        sim.trials = self.trials;
        self.survey.apply(&mut sim);
        sim.validate()?;
        let sites = self
            .sites
            .iter()
            .map(|&kind| SyntheticSpec {
                seed: self.seed,
                dim: self.dim,
                grid: self.grid,
                patch_side: self.patch_side,
                ..SyntheticSpec::new(kind)
            })
            .collect();
        Ok(DemoConfig {
            out: self.out.clone(),
            sites,
            sim,
            imagery: !self.no_imagery,
        })
    }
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
pub const DESCRIPTOR_SIGMA: [f32; 2] = [0.5, 0.5];
/// The descriptor model of `assets/`, bundled so the demo needs no files beside the binary.
static DESCRIPTOR_ONNX: &[u8] = include_bytes!("../../assets/descriptor.onnx");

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
            progress: false,
        },
        &mut |_| {},
    )?;
    let mut loaded = crate::cli::simulate::load_site(&site_dir)?;
    loaded.site.name = IMAGERY_SITE.to_string();
    let site = &loaded.site;
    let mut sim = cfg.sim.clone();
    sim.params.sigma = DESCRIPTOR_SIGMA.to_vec();
    sim.params.epsilon = crate::score::ScoreParams::epsilon_for_dim(site.store.dim());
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
        "sigma": sim.params.sigma,
        "embed_images_per_s": embedded.images_per_s(),
        "wall_s": start.elapsed().as_secs_f64(),
    });
    Ok(ImageryPart {
        runs,
        thumbnail: loaded.thumbnail,
        summary,
    })
}

/// The value of a curve at an integer time percent.
fn at(curve: &RewardCurve, time: usize) -> f64 {
    curve.mean_pct[time.min(curve.mean_pct.len() - 1)]
}

/// One run's part of `summary.json`: its clicks, counters, monotonicity fit, and each
/// curve's mean and std at the table's times.
pub fn run_json(run: &SpeciesRun, fit: Option<report::heatmap::Fit>) -> serde_json::Value {
    let curves: Vec<serde_json::Value> = run
        .curves
        .iter()
        .map(|c| {
            let times: serde_json::Map<String, serde_json::Value> = TABLE_TIMES
                .iter()
                .map(|&t| {
                    (
                        format!("t{t}"),
                        serde_json::json!({"mean_pct": at(c, t), "std_pct": c.std_pct[t]}),
                    )
                })
                .collect();
            serde_json::json!({
                "policy": c.policy, "context": c.context, "trials": c.trials, "at": times
            })
        })
        .collect();
    serde_json::json!({
        "site": run.site, "species": run.species, "clicks": run.clicks,
        "context_sample": run.context_sample,
        "stats": run.stats, "curves": curves,
        "monotonicity": fit,
    })
}

/// `summary.json`: the configuration, each experiment's clicks and counters, and each
/// curve's mean and std at the table's times.
pub fn summary_json(
    cfg: &DemoConfig,
    out: &DemoOutput,
    fits: &[Option<report::heatmap::Fit>],
) -> serde_json::Value {
    let sim = &cfg.sim;
    let runs: Vec<serde_json::Value> = out
        .runs
        .iter()
        .zip(fits.iter().chain(std::iter::repeat(&None)))
        .map(|(run, fit)| run_json(run, *fit))
        .collect();
    serde_json::json!({
        "reefscout": env!("CARGO_PKG_VERSION"),
        "engine": out.engine,
        "wall_s": out.wall_s,
        "seed": sim.seed,
        "trials": sim.trials,
        "dim": cfg.sites.first().map(|s| s.dim),
        "sites": cfg.sites.iter().map(|s| s.kind.name()).collect::<Vec<_>>(),
        "grid": cfg.sites.first().map(|s| s.grid),
        "patches_per_image": cfg.sites.first().map(|s| s.patch_side * s.patch_side),
        "sigma": sim.params.sigma,
        "epsilon": sim.params.epsilon,
        "context": {"k": sim.context.k, "capacity": sim.context.capacity, "tau": sim.context.tau},
        "clicks": {"clicks": sim.clicks.clicks, "min_cover": sim.clicks.min_cover, "richest": sim.clicks.richest},
        "weights": sim.weights,
        "stuck": sim.stuck,
        "imagery": out.imagery,
        "runs": runs,
    })
}

/// Writes every output file atomically; `summary.json` goes last, so its presence marks a
/// complete run.
pub fn write_outputs(cfg: &DemoConfig, out: &DemoOutput, dir: &Path) -> crate::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| crate::Error::io("create directory", dir, e))?;
    let curves = out.curves();
    write_atomic(
        &dir.join("curves.csv"),
        report::csv::curves_csv(&curves).as_bytes(),
    )?;
    let mut fits = Vec::new();
    for run in &out.runs {
        let thumbnail = out.thumbnail.as_ref().filter(|_| run.site == IMAGERY_SITE);
        fits.push(report::write_run_figures(dir, run, thumbnail)?);
    }
    let json =
        serde_json::to_string_pretty(&summary_json(cfg, out, &fits)).expect("JSON of plain values");
    write_atomic(&dir.join("summary.json"), json.as_bytes())
}

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let cfg = args.to_config()?;
    let (engine, notice) = make_engine(args.backend)?;
    if let Some(notice) = notice {
        eprintln!("{notice}");
    }
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let out = run_demo(&cfg, engine.as_ref(), show)?;
    if let Some(why) = out.imagery.get("skipped").and_then(|v| v.as_str()) {
        eprintln!("notice: skipping the rendered-imagery site: {why}");
    }
    for notice in out
        .runs
        .iter()
        .filter_map(|r| r.short_sample_notice(cfg.sim.context.k))
    {
        eprintln!("{notice}");
    }
    write_outputs(&cfg, &out, &cfg.out).with_context(|| "writing the demo's outputs")?;
    println!(
        "{}",
        report::table::reward_table(&out.curves(), &TABLE_TIMES)
    );
    println!(
        "engine: {}; trials: {}; wall time: {:.1} s; outputs in {}",
        out.engine,
        cfg.sim.trials,
        out.wall_s,
        cfg.out.display()
    );
    Ok(())
}
