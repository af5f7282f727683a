//! `reefscout online`: the vehicle side. Reads `{"cell":[r,c],"image":"…"}` lines on stdin
//! and answers each with one JSON line on stdout (see [`crate::experiment::online`]).

use super::args::{BackendArgs, SigmaArgs, SurveyArgs};
use crate::experiment::online::{OnlineConfig, OnlineSession};
use crate::experiment::source::SiteLayout;
use crate::score::backend::make_engine;
use crate::sim::SimConfig;
use crate::site::Cell;
use crate::survey::policy::{parse_policy, VEHICLE_POLICY};
use crate::Error;
use std::io::{BufRead, Write};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct OnlineArgs {
    /// Site directory (site.toml, cameras.csv, images, embedding store); ground truth is
    /// not needed.
    #[arg(long)]
    pub site: PathBuf,
    /// The target species (names the target; it need not be in site.toml).
    #[arg(long)]
    pub species: String,
    /// The operator's clicks file, as `simulate --exemplars` reads it.
    #[arg(long)]
    pub exemplars: PathBuf,
    /// The policy, in `--policies` syntax.
    #[arg(long, default_value = VEHICLE_POLICY)]
    pub policy: String,
    /// ONNX model that embeds images outside the store (the store's preprocessing).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Master seed, as in `simulate --seed`.
    #[arg(long, default_value_t = SimConfig::DEFAULT_SEED)]
    pub seed: u64,
    /// Which trial's start cell and random stream to use, as in `simulate`.
    #[arg(long, default_value_t)]
    pub trial: usize,
    /// Start cell ROW,COL (overrides the trial's).
    #[arg(long, value_delimiter = ',', num_args = 2)]
    pub start: Option<Vec<usize>>,
    #[command(flatten)]
    pub sigma: SigmaArgs,
    #[command(flatten)]
    pub survey: SurveyArgs,
    #[command(flatten)]
    pub backend: BackendArgs,
}

impl OnlineArgs {
    pub fn to_config(&self) -> crate::Result<OnlineConfig> {
        let mut sim = SimConfig::new(1);
        self.survey.apply(&mut sim)?;
        let start = match self.start.as_deref() {
            None => None,
            Some([row, col]) => Some(Cell {
                row: *row,
                col: *col,
            }),
            Some(other) => {
                return Err(Error::config(
                    "--start",
                    format!("{other:?}"),
                    "write ROW,COL",
                ))
            }
        };
        Ok(OnlineConfig {
            site: self.site.clone(),
            species: self.species.clone(),
            exemplars: self.exemplars.clone(),
            policy: parse_policy("--policy", &self.policy)?,
            model: self.model.clone(),
            seed: self.seed,
            trial: self.trial,
            start,
            thresholds: self.sigma.thresholds()?,
            survey: sim.survey,
        })
    }
}

pub fn run(args: &OnlineArgs) -> anyhow::Result<()> {
    let cfg = args.to_config()?;
    let site = SiteLayout::load(&cfg.site)?;
    let patches = site.patches.patches();
    if let Some(w) = crate::survey::context::k_above_patches_notice("--k", args.survey.k, patches) {
        eprintln!("{w}");
    }
    let (engine, notice) = make_engine(args.backend.backend)?;
    if let Some(notice) = notice {
        eprintln!("{notice}");
    }
    let mut session = OnlineSession::new(&site, engine.as_ref(), &cfg)?;
    let start = session.position();
    eprintln!(
        "online: {} {}: start at [{},{}]; send {{\"cell\":[r,c],\"image\":\"…\"}} lines",
        site.dir.name, cfg.species, start.row, start.col
    );
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for line in std::io::stdin().lock().lines() {
        let line = line.map_err(|e| Error::io("read", "stdin", e))?;
        if line.trim().is_empty() {
            continue;
        }
        writeln!(out, "{}", session.answer(&line))?;
        out.flush()?;
    }
    Ok(())
}
