//! [`Survey`], the online core of the method: one vehicle's search for one target. Each
//! [`Survey::observe`] takes the image taken at the current cell and returns the next cell,
//! the class counts per sub-block, Φ_target and whether the context buffer was updated. It
//! never reads ground truth: the vehicle, the simulator and the label page all drive it.

use super::context::{ContextBuffer, ContextMode, ContextParams, SampleId};
use super::planner::{BlockCounts, PlanInput, Planner, BLOCKS};
use super::policy::{Policy, PolicyId, SignalWeights, StuckRule};
use super::scorer::Scorer;
use crate::site::{Cell, Grid};
use crate::{Error, Result};
use rand_chacha::ChaCha8Rng;
use std::collections::HashSet;

/// The survey's settings beyond the policy. Defaults follow the paper.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SurveyParams {
    /// K, M and τ of the context buffer (25, 200, 5).
    pub context: ContextParams,
    /// Weights of the combined signals (1, 1).
    pub weights: SignalWeights,
    /// What a planner boxed in by visited cells does (a random step).
    pub stuck: StuckRule,
}

/// What one observation did.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observations before this one.
    pub step: usize,
    /// Where the image was taken.
    pub cell: Cell,
    /// Where the planner goes next.
    pub next: Cell,
    /// Target and context patches per sub-block.
    pub blocks: BlockCounts,
    /// Φ_target and Φ_context of the image.
    pub target: u32,
    pub context: u32,
    /// Whether the running buffer took a sample from this image.
    pub pushed: bool,
}

/// An observation recorded but not yet planned from ([`Survey::record`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Seen {
    /// The signal's value per sub-block, as the planner reads it.
    pub values: [f64; BLOCKS],
    pub blocks: BlockCounts,
    pub target: u32,
    pub context: u32,
    pub pushed: bool,
}

/// One vehicle's survey for one target.
pub struct Survey {
    policy: PolicyId,
    params: SurveyParams,
    uses_signal: bool,
    buffer: ContextBuffer,
    planner: Box<dyn Planner>,
    grid: Grid,
    visited: Vec<bool>,
    here: Cell,
    rng: ChaCha8Rng,
    steps: usize,
    /// Images this survey took a sample from (for the `running-novel` rule).
    sampled: HashSet<usize>,
}

impl Survey {
    /// A survey of `grid` under `policy`, starting at `start` with the initial sample in its
    /// buffer; `rng` drives the planner's random choices.
    pub fn new(
        grid: Grid,
        start: Cell,
        policy: &Policy,
        params: SurveyParams,
        initial: SampleId,
        rng: ChaCha8Rng,
    ) -> Result<Self> {
        if start.row >= grid.rows || start.col >= grid.cols {
            return Err(Error::config(
                "start",
                format!("{},{}", start.row, start.col),
                format!("outside the {}×{} grid", grid.rows, grid.cols),
            ));
        }
        let buffer = ContextBuffer::new(&params.context, initial);
        let buffer = match policy.id.context {
            Some(ContextMode::RunningKeep) => buffer.keeping_initial(),
            _ => buffer,
        };
        Ok(Self {
            policy: policy.id,
            params,
            uses_signal: policy.planner.uses_signal(),
            buffer,
            planner: policy.planner.build(&grid, params.stuck),
            visited: vec![false; grid.cells()],
            grid,
            here: start,
            rng,
            steps: 0,
            sampled: HashSet::new(),
        })
    }

    /// The cell where the next image is to be taken.
    pub fn position(&self) -> Cell {
        self.here
    }
    /// Whether `cell` has been observed.
    pub fn is_visited(&self, cell: Cell) -> bool {
        self.visited[self.grid.index(cell)]
    }
    pub fn grid(&self) -> &Grid {
        &self.grid
    }
    pub fn policy(&self) -> PolicyId {
        self.policy
    }
    /// Observations so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Whether observations need class decisions (not for the lawnmower or Segmentation).
    pub fn uses_classes(&self) -> bool {
        self.uses_signal && self.policy.context.is_some()
    }

    /// The samples the next observation scores against (oldest first).
    pub fn live(&self) -> Vec<SampleId> {
        self.buffer.live()
    }

    /// Observes `image`, taken at [`Survey::position`]: classifies it, updates a running
    /// buffer where Φ_target ≥ τ, and moves to the planner's next cell.
    pub fn observe(&mut self, scorer: &mut dyn Scorer, image: usize) -> Result<Step> {
        let seen = self.record(scorer, image)?;
        Ok(self.plan(seen))
    }

    /// The first half of [`Survey::observe`]: classifies `image` and updates the buffer.
    /// [`Survey::plan`] then moves; the simulator plans its trials in parallel between the
    /// two, since planning touches only the trial's own state.
    pub fn record(&mut self, scorer: &mut dyn Scorer, image: usize) -> Result<Seen> {
        let here = self.here;
        let index = self.grid.index(here);
        self.visited[index] = true;
        let mode = self.policy.context;
        // The running-novel rule does not ask a sampled image for a second sample.
        let running = mode.is_some_and(ContextMode::updates)
            && !(mode == Some(ContextMode::RunningNovel) && self.sampled.contains(&image));
        let obs = if self.uses_classes() {
            let live = self.buffer.live();
            let tau = running.then_some(self.params.context.tau());
            Some(scorer.observe(image, &live, tau)?)
        } else {
            None
        };
        let blocks = obs.as_ref().map_or([[0; 2]; BLOCKS], |o| o.blocks);
        let pushed = match obs.as_ref().and_then(|o| o.sample).filter(|_| running) {
            Some(sample) => {
                self.buffer.push(sample);
                self.sampled.insert(image);
                true
            }
            None => false,
        };
        let mut values = [0.0f64; BLOCKS];
        if let Some(signal) = self.policy.signal.filter(|_| self.uses_signal) {
            let hard = if signal.counts_hard_patches() {
                scorer.hard_blocks(image).ok_or_else(|| {
                    Error::config(
                        "policy",
                        self.policy,
                        "needs a substrate head, which only the simulator fits (from ground truth)",
                    )
                })?
            } else {
                [0; BLOCKS]
            };
            for (b, v) in values.iter_mut().enumerate() {
                let [t, c] = blocks[b];
                *v = signal.value(t, c, hard[b], self.params.weights);
            }
        }
        Ok(Seen {
            values,
            blocks,
            target: obs.as_ref().map_or(0, |o| o.target),
            context: obs.as_ref().map_or(0, |o| o.context),
            pushed,
        })
    }

    /// The second half of [`Survey::observe`]: the planner's move after `seen`.
    pub fn plan(&mut self, seen: Seen) -> Step {
        let here = self.here;
        let next = self.planner.next(
            &PlanInput {
                grid: &self.grid,
                here,
                visited: &self.visited,
                values: &seen.values,
                blocks: &seen.blocks,
                step: self.steps,
            },
            &mut self.rng,
        );
        let step = Step {
            step: self.steps,
            cell: here,
            next,
            blocks: seen.blocks,
            target: seen.target,
            context: seen.context,
            pushed: seen.pushed,
        };
        self.here = next;
        self.steps += 1;
        step
    }
}
