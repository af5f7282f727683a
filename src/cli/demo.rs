//! `reefscout demo`: the embedded default experiment, end to end. Parses the flags into a
//! [`DemoConfig`] and runs [`crate::experiment::demo`].

use super::args::{check_trials, choice, list_text, BackendArgs, CacheArgs, SeedArgs, SurveyArgs};
use crate::experiment::demo::{self, run_into_folder, synthetic_defaults, DemoConfig};
use crate::report;
use crate::score::backend::make_engine;
use crate::sim::budget::{check_synthetic_store_fits, check_trials_fit, synthetic_grid};
use crate::sim::curves::TABLE_TIMES;
use crate::sim::SimConfig;
use crate::site::synthetic::SiteKind;
use std::path::PathBuf;
use std::sync::OnceLock;

/// `--sites`' default as typed, `sparse,uniform`: the preset's synthetic sites.
pub fn sites_default() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| list_text(synthetic_defaults().kinds.iter().map(|k| k.name())))
}

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Directory for curves.csv, summary.json and the PNGs (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub seed: SeedArgs,
    /// Greedy trials per configuration (the paper: 100).
    #[arg(long, default_value_t = demo::preset().trials)]
    pub trials: usize,
    /// Embedding dimension of the synthetic patches (384 ViT-S, 768 ViT-B).
    #[arg(long, default_value_t = synthetic_defaults().dim)]
    pub dim: usize,
    /// Sites to run (default: the paper's two, sparse and uniform; also patchy, drift).
    #[arg(
        long,
        value_parser = choice::<SiteKind>(),
        value_delimiter = ',',
        default_value = sites_default()
    )]
    pub sites: Vec<SiteKind>,
    #[command(flatten)]
    pub survey: SurveyArgs,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Cells per side of each site's grid (the paper's sites: 30 over 20 m).
    #[arg(long, default_value_t = synthetic_defaults().grid)]
    pub grid: usize,
    /// Patches per side of each image (DINOv2 at 518 px: 37).
    #[arg(long, default_value_t = synthetic_defaults().patch_side)]
    pub patch_side: usize,
    /// Skip the rendered-imagery site (the sparse site rendered as JPEGs, embedded by the
    /// bundled descriptor model through ONNX Runtime, then replayed).
    #[arg(long)]
    pub no_imagery: bool,
    #[command(flatten)]
    pub cache: CacheArgs,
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
        check_synthetic_store_fits(
            &format!(
                "--grid {} --patch-side {} --dim {}",
                self.grid, self.patch_side, self.dim
            ),
            self.grid,
            self.patch_side,
            self.dim,
        )?;
        let mut sim = SimConfig::new(self.dim);
        check_trials(self.trials)?;
        sim.trials = self.trials;
        let cache_bytes = self.cache.bytes()?;
        self.survey.apply(&mut sim)?;
        sim.validate()?;
        check_trials_fit(
            &format!("--trials {} --grid {}", self.trials, self.grid),
            &synthetic_grid(self.grid),
            &sim.policies,
            self.trials,
        )?;
        let edits = demo::DemoEdits {
            seed: self.seed.seed,
            trials: self.trials,
            sites: self.sites.clone(),
            dim: self.dim,
            grid: self.grid,
            patch_side: self.patch_side,
            context: sim.survey.context,
            stuck: sim.survey.stuck,
            backend: self.backend.backend,
            imagery: !self.no_imagery,
            cache_bytes,
        };
        Ok(DemoConfig {
            out: self.out.clone(),
            spec: edits.apply(),
        })
    }
}

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let cfg = args.to_config()?;
    let folder = demo::begin(&cfg, &mut |n| eprintln!("{n}"))?;
    let patches = args.patch_side * args.patch_side;
    if let Some(w) = crate::survey::context::k_above_patches_notice("--k", args.survey.k, patches) {
        eprintln!("{w}");
    }
    let (engine, notice) = make_engine(args.backend.backend)?;
    if let Some(notice) = notice {
        eprintln!("{notice}");
    }
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let out = run_into_folder(&cfg, folder, engine.as_ref(), show)?;
    for why in out
        .sites
        .iter()
        .filter_map(|s| s.info.get("skipped").and_then(|v| v.as_str()))
    {
        eprintln!("notice: skipping the rendered-imagery site: {why}");
    }
    for notice in out
        .runs
        .iter()
        .filter_map(|r| r.short_sample_notice(args.survey.k))
    {
        eprintln!("{notice}");
    }
    println!(
        "{}",
        report::table::reward_table(&out.curves(), &TABLE_TIMES)
    );
    println!(
        "engine: {}; trials: {}; wall time: {:.1} s; outputs in {}",
        out.engine,
        cfg.spec.trials,
        out.wall_s,
        cfg.out.display()
    );
    Ok(())
}
