//! The vehicle side (`reefscout online`): one [`Survey`] driven by JSON lines. Each line
//! names the cell the vehicle is at and the image it took there; the session answers with
//! the step's counts and the next cell. Images in the site's store use their stored
//! embeddings; any other path is embedded with the model, with the store's preprocessing.
//! It needs no ground truth.

use super::clicks::read_clicks;
use super::source::SiteLayout;
use crate::embed::onnx::Model;
use crate::embed::preprocess::{preprocess_file, PATCH_SIZE};
use crate::score::ScoreEngine;
use crate::sim::{initial_sample, start_cell};
use crate::site::Cell;
use crate::survey::policy::Policy;
use crate::survey::scorer::{DirectScorer, Thresholds};
use crate::survey::{Survey, SurveyParams};
use crate::util::seeds::Key;
use crate::{Error, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A validated `online`.
#[derive(Debug, Clone)]
pub struct OnlineConfig {
    pub site: PathBuf,
    /// The target's name (only named in the output where the site has no ground truth).
    pub species: String,
    pub exemplars: PathBuf,
    pub policy: Policy,
    /// Embeds images that are not in the store.
    pub model: Option<PathBuf>,
    pub seed: u64,
    pub trial: usize,
    /// Overrides the start cell of trial `trial`.
    pub start: Option<Cell>,
    pub thresholds: Thresholds,
    pub survey: SurveyParams,
}

/// One line of input.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Report {
    cell: [usize; 2],
    image: String,
}

/// One line of output.
#[derive(Debug, serde::Serialize)]
pub struct StepLine {
    pub step: usize,
    pub cell: [usize; 2],
    pub next: [usize; 2],
    pub target: u32,
    pub context: u32,
    pub pushed: bool,
    pub blocks: Vec<[u32; 2]>,
    /// Milliseconds in decoding, preprocessing and the model (0 for a stored image).
    pub embed_ms: f64,
    /// Milliseconds in scoring and planning.
    pub survey_ms: f64,
}

/// Where a step's time went.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepTiming {
    /// Decoding, preprocessing and the model, for images outside the store.
    pub embed: Duration,
    /// Scoring and planning.
    pub survey: Duration,
}

/// A running vehicle session.
pub struct OnlineSession<'a> {
    site: &'a SiteLayout,
    survey: Survey,
    scorer: DirectScorer<'a>,
    model: Option<Model>,
    model_path: Option<PathBuf>,
    embedded: HashMap<PathBuf, usize>,
    pub last_timing: StepTiming,
}

impl<'a> OnlineSession<'a> {
    /// Reads the clicks, draws the initial sample and places the vehicle at its start.
    pub fn new(
        site: &'a SiteLayout,
        engine: &'a dyn ScoreEngine,
        cfg: &OnlineConfig,
    ) -> Result<Self> {
        let meta = site.store.meta();
        let clicks = read_clicks(
            &cfg.exemplars,
            &site.dir,
            meta.job.size as u32,
            meta.job.patch_size as u32,
        )?;
        let key = Key::new(cfg.seed, &site.dir.name, &cfg.species);
        let target = clicks.exemplars(&site.patches)?;
        let mut scorer = DirectScorer::new(
            engine,
            &site.patches,
            target,
            cfg.thresholds,
            key,
            cfg.survey.context.k(),
        )?
        .with_headings(
            &site
                .dir
                .images
                .iter()
                .map(|im| im.heading_deg)
                .collect::<Vec<_>>(),
        );
        let initial = initial_sample(&mut scorer, &clicks)?;
        let grid = site.dir.grid;
        let start = match (cfg.start, cfg.policy.planner.fixed_start(&grid)) {
            (Some(s), _) => s,
            (None, Some(s)) => s,
            (None, None) => start_cell(&grid, &key, cfg.trial),
        };
        let rng = key.rng(&cfg.policy.id.stream_name(), cfg.trial as u64);
        let survey = Survey::new(grid, start, &cfg.policy, cfg.survey, initial, rng)?;
        Ok(Self {
            site,
            survey,
            scorer,
            model: None,
            model_path: cfg.model.clone(),
            embedded: HashMap::new(),
            last_timing: StepTiming::default(),
        })
    }

    /// Where the vehicle should take its next image.
    pub fn position(&self) -> Cell {
        self.survey.position()
    }

    /// Answers one input line with one output line: the step, or `{"error": …}`.
    pub fn answer(&mut self, line: &str) -> String {
        match self.step_line(line) {
            Ok(step) => serde_json::to_string(&step).expect("JSON of plain values"),
            Err(e) => serde_json::json!({ "error": e.to_string() }).to_string(),
        }
    }

    /// Runs one input line.
    pub fn step_line(&mut self, line: &str) -> Result<StepLine> {
        let report: Report = serde_json::from_str(line)
            .map_err(|e| Error::input("input line", format!("not a step report: {e}")))?;
        let [row, col] = report.cell;
        let grid = self.survey.grid();
        if row >= grid.rows || col >= grid.cols {
            return Err(Error::input(
                "field cell",
                format!(
                    "[{row},{col}] is outside the {}×{} grid",
                    grid.rows, grid.cols
                ),
            ));
        }
        let cell = Cell { row, col };
        if cell != self.survey.position() {
            let p = self.survey.position();
            return Err(Error::input(
                "field cell",
                format!(
                    "[{row},{col}], but the vehicle was sent to [{},{}]",
                    p.row, p.col
                ),
            ));
        }
        let t0 = Instant::now();
        let image = self.image_index(&report.image)?;
        let t1 = Instant::now();
        let step = self.survey.observe(&mut self.scorer, image)?;
        self.last_timing = StepTiming {
            embed: t1 - t0,
            survey: t1.elapsed(),
        };
        Ok(StepLine {
            step: step.step,
            cell: [step.cell.row, step.cell.col],
            next: [step.next.row, step.next.col],
            target: step.target,
            context: step.context,
            pushed: step.pushed,
            blocks: step.blocks.to_vec(),
            embed_ms: self.last_timing.embed.as_secs_f64() * 1e3,
            survey_ms: self.last_timing.survey.as_secs_f64() * 1e3,
        })
    }

    /// The scorer's index of a stored image by name, or of an image file embedded now.
    fn image_index(&mut self, name: &str) -> Result<usize> {
        if let Some(i) = self.site.dir.cameras.iter().position(|c| c.image == name) {
            return Ok(i);
        }
        let path = PathBuf::from(name);
        if let Some(&i) = self.embedded.get(&path) {
            return Ok(i);
        }
        if !path.is_file() {
            return Err(Error::input(
                "field image",
                format!("{name} is neither an image of the site's store nor a file"),
            ));
        }
        let patches = self.embed(&path)?;
        let i = self.scorer.add_image(name, patches)?;
        self.embedded.insert(path, i);
        Ok(i)
    }

    /// Embeds one image file with the model, preprocessed as the store was.
    fn embed(&mut self, path: &Path) -> Result<Vec<f32>> {
        let meta = self.site.store.meta();
        let size = meta.job.size;
        if self.model.is_none() {
            let model_path = self.model_path.as_ref().ok_or_else(|| {
                Error::config(
                    "--model",
                    "",
                    format!(
                        "{} is not in the store; pass --model to embed it",
                        path.display()
                    ),
                )
            })?;
            self.model = Some(Model::open(model_path, size, PATCH_SIZE as usize)?);
        }
        let model = self.model.as_mut().expect("opened above");
        let batch = model.fixed_batch().unwrap_or(1);
        let per = 3 * size * size;
        let mut pixels = vec![0.0f32; per * batch];
        preprocess_file(path, size as u32, &mut pixels[..per])?;
        let tokens = model.run(&pixels, 1)?;
        let (p, d) = (self.site.patches.patches(), self.site.patches.dim());
        if tokens.dim != d || tokens.layout.patches != p {
            return Err(Error::input(
                path.display().to_string(),
                format!(
                    "the model gives {} patches of dim {}, the store holds {p} of dim {d}",
                    tokens.layout.patches, tokens.dim
                ),
            ));
        }
        Ok(tokens.values[..p * d].to_vec())
    }
}
