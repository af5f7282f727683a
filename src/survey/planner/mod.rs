//! The planners: each turns one observation at a time into the next cell, from what the
//! vehicle has observed only, so the same code runs on the vehicle and in the simulator.
//! A planner kind is one file implementing [`PlannerKind`] and [`Planner`], and one entry in
//! [`planner_kind`].

pub mod gp_ucb;
pub mod greedy;
pub mod lawnmower;
pub mod lookahead;

use crate::site::{Cell, Grid};
use crate::survey::policy::StuckRule; // stays where it is today
use rand_chacha::ChaCha8Rng;

/// Sub-blocks per side of an image's patch grid: sub-block (r, s) covers the neighbour cell
/// (row + r − 1, col + s − 1).
pub const SPLIT: usize = crate::score::ScoreParams::DEFAULT_SPLIT;
/// Sub-blocks per image.
pub const BLOCKS: usize = SPLIT * SPLIT;
/// The sub-block that covers the cell the image was taken at.
pub const CENTRE_BLOCK: usize = BLOCKS / 2;

/// Target and context patch counts per sub-block, row-major: `blocks[b] = [target, context]`.
pub type BlockCounts = [[u32; 2]; BLOCKS];

/// What a planner sees at one step.
pub struct PlanInput<'a> {
    pub grid: &'a Grid,
    /// Where the image was taken.
    pub here: Cell,
    /// Cells visited so far (row-major, `grid.cells()` long), `here` included.
    pub visited: &'a [bool],
    /// The policy's signal per sub-block of the image just taken (see `Signal::value`);
    /// entries whose neighbour lies outside the grid are present but meaningless.
    pub values: &'a [f64; BLOCKS],
    /// The raw class counts behind `values` (zeros for signals that use no classes).
    pub blocks: &'a BlockCounts,
    /// Observations made before this one (0 at the start cell).
    pub step: usize,
}

/// One trial's planner: turns each observation into the next cell. It sees only what the
/// vehicle has observed, so the same code runs on the vehicle and in the simulator.
pub trait Planner: Send {
    /// The next cell: one of `here`'s 8 neighbours inside the grid (or `here` on a 1×1 grid).
    fn next(&mut self, input: &PlanInput<'_>, rng: &mut ChaCha8Rng) -> Cell;
}

/// A kind of planner, named in `--policies`: makes one planner per trial.
pub trait PlannerKind: Send + Sync + std::fmt::Debug {
    /// The name in `--policies` and in `curves.csv` (`greedy`, `lawnmower`, `lookahead`,
    /// `gp-ucb`, …).
    fn name(&self) -> &'static str;
    /// A fresh planner for one trial on `grid`; `stuck` is the user's `--stuck` rule.
    fn build(&self, grid: &Grid, stuck: StuckRule) -> Box<dyn Planner>;
    /// For a deterministic planner, the start cell of its single trial (the lawnmower's
    /// (0, 0)); `None` runs every trial from its random start.
    fn fixed_start(&self, _grid: &Grid) -> Option<Cell> {
        None
    }
    /// Whether it follows a signal (the lawnmower does not, so nothing is scored for it).
    fn uses_signal(&self) -> bool {
        true
    }
    /// An upper bound on the bytes one trial's planner holds on `grid` at its largest, for
    /// the memory estimate a run makes before it starts (computed wide: no overflow).
    fn state_bytes(&self, grid: &Grid) -> u128;
}

/// The planner kind named `name` in `--policies`, with its default settings.
pub fn planner_kind(name: &str) -> Option<std::sync::Arc<dyn PlannerKind>> {
    use std::sync::Arc;
    match name {
        "greedy" => Some(Arc::new(greedy::Greedy)),
        "lawnmower" => Some(Arc::new(lawnmower::LawnmowerKind)),
        "lookahead" => Some(Arc::new(lookahead::Lookahead::default())),
        "gp-ucb" => Some(Arc::new(gp_ucb::GpUcb::default())),
        _ => None,
    }
}

/// Every name [`planner_kind`] knows, for error messages.
pub const PLANNER_NAMES: [&str; 4] = ["greedy", "lawnmower", "lookahead", "gp-ucb"];
