//! `reefscout simulate`: the survey core replayed over a real site directory and one
//! species. Parses the flags into a [`SimulateConfig`] and runs
//! [`crate::experiment::simulate`].

use super::args::choice;
use super::args::{check_trials, BackendArgs, CacheArgs, SeedArgs, SigmaArgs, SurveyArgs};
use crate::experiment::simulate::{self, SimulateConfig};
use crate::report;
use crate::score::backend::make_engine;
use crate::sim::curves::TABLE_TIMES;
use crate::sim::SimConfig;
use crate::site::CandidateRule;
use crate::survey::policy::parse_policies;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    /// Site directory (site.toml, cameras.csv, labels, images, embedding store).
    #[arg(long)]
    pub site: PathBuf,
    /// Target species, as named in site.toml's [ground_truth.species].
    #[arg(long)]
    pub species: String,
    /// Policies, comma-separated: target, ec, target+ec, segmentation,
    /// segmentation+target, each optionally `:fixed` or `:running` (default: both where the
    /// signal uses the context buffer), optionally after a planner (`greedy:`, the default).
    /// The lawnmower always runs: it sets the time budget.
    #[arg(long, value_delimiter = ',')]
    pub policies: Vec<String>,
    /// Greedy trials per policy (the paper: 100).
    #[arg(long, default_value_t = SimConfig::PAPER_TRIALS)]
    pub trials: usize,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The operator's clicks: `{"image": "name.jpg", "pixels": [[x, y], …]}` in the original
    /// image's pixel coordinates (column, row; the pixel's centre is used), or
    /// `{"image": …, "patches": [i, …]}`. Without it, clicks are simulated from ground truth.
    #[arg(long)]
    pub exemplars: Option<PathBuf>,
    #[command(flatten)]
    pub seed: SeedArgs,
    #[command(flatten)]
    pub survey: SurveyArgs,
    #[command(flatten)]
    pub sigma: SigmaArgs,
    /// Also write every trial's path as CSV (`policy,context,trial,step,row,col`).
    #[arg(long)]
    pub trajectories: Option<PathBuf>,
    /// Which of a cell's covering images a visit observes: nearest (the image whose centre
    /// is nearest the cell's) or random (drawn per trial and visit).
    #[arg(long, value_parser = choice::<CandidateRule>(), default_value_t = CandidateRule::default())]
    pub candidates: CandidateRule,
    #[command(flatten)]
    pub cache: CacheArgs,
}

impl SimulateArgs {
    /// The validated configuration.
    pub fn to_config(&self) -> crate::Result<SimulateConfig> {
        let mut sim = SimConfig::new(1);
        sim.seed = self.seed.seed;
        check_trials(self.trials)?;
        sim.trials = self.trials;
        sim.cache_bytes = self.cache.bytes()?;
        self.survey.apply(&mut sim)?;
        sim.policies = parse_policies(&self.policies)?;
        sim.thresholds = self.sigma.thresholds()?;
        sim.candidates = self.candidates;
        sim.validate()?;
        Ok(SimulateConfig {
            site: self.site.clone(),
            species: self.species.clone(),
            sim,
            exemplars: self.exemplars.clone(),
            out: self.out.clone(),
            trajectories: self.trajectories.clone(),
        })
    }
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let cfg = args.to_config()?;
    let prepared = simulate::prepare(&cfg)?;
    let folder = simulate::begin_outputs(&cfg, &prepared, &mut |n| eprintln!("{n}"))?;
    // After the refusals, so that a refused run says one line.
    let patches = prepared.loaded.site.store.patches();
    let warnings = [
        crate::survey::policy::empty_policies_notice("--policies", &args.policies),
        crate::survey::context::k_above_patches_notice("--k", args.survey.k, patches),
        (prepared.loaded.thumbnail_warning.as_ref()).map(|w| format!("warning: {w}")),
        prepared.loaded.zero_vectors_warning(),
    ];
    for w in warnings.into_iter().flatten() {
        eprintln!("{w}");
    }
    let (engine, notice) = make_engine(args.backend.backend)?;
    if let Some(notice) = notice {
        eprintln!("{notice}");
    }
    let site = &prepared.loaded.site;
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = if show {
        ProgressBar::new(site.grid.cells() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {percent:>3}% {elapsed_precise}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("{}: {}", site.name, args.species));
    let (spec, flat) = simulate::run(&cfg, prepared, engine.as_ref(), &|n| bar.inc(n))?;
    bar.finish_and_clear();
    for notice in flat
        .runs
        .iter()
        .filter_map(|r| r.short_sample_notice(cfg.sim.survey.context.k()))
    {
        eprintln!("{notice}");
    }
    simulate::write_outputs(&cfg, &spec, &flat, folder)
        .with_context(|| "writing the simulation's outputs")?;
    println!(
        "{}",
        report::table::reward_table(&flat.curves(), &TABLE_TIMES)
    );
    println!(
        "engine: {}; trials: {}; wall time: {:.1} s; outputs in {}",
        engine.describe(),
        cfg.sim.trials,
        start.elapsed().as_secs_f64(),
        cfg.out.display()
    );
    Ok(())
}
