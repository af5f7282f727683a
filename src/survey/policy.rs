//! The planners: the lawnmower baseline, and the greedy myopic policy that moves to the
//! best-scoring of its 8 neighbours under one of five signals.

use crate::site::{Cell, Grid};
use rand::Rng;

/// The boustrophedon: east along row 0 from (0, 0), west along row 1, and so on. It visits
/// every cell once; its length is every policy's time budget.
pub fn lawnmower(grid: &Grid) -> Vec<usize> {
    (0..grid.rows)
        .flat_map(|row| {
            let cols: Vec<usize> = if row % 2 == 0 {
                (0..grid.cols).collect()
            } else {
                (0..grid.cols).rev().collect()
            };
            cols.into_iter()
                .map(move |col| grid.index(Cell { row, col }))
        })
        .collect()
}

/// What the greedy policy follows in each neighbour's sub-block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Signal {
    /// Φ_target.
    Target,
    /// Φ_context.
    Ec,
    /// w_t·Φ_target + w_c·Φ_context.
    TargetEc,
    /// Patches the substrate head calls hard substrate.
    Segmentation,
    /// Hard-substrate patches plus Φ_target.
    SegmentationTarget,
}

impl Signal {
    pub const ALL: [Signal; 5] = [
        Signal::Target,
        Signal::Ec,
        Signal::TargetEc,
        Signal::Segmentation,
        Signal::SegmentationTarget,
    ];

    /// The name used in `curves.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Target => "target",
            Signal::Ec => "ec",
            Signal::TargetEc => "target+ec",
            Signal::Segmentation => "segmentation",
            Signal::SegmentationTarget => "segmentation+target",
        }
    }

    /// Whether the signal depends on the class decisions, and so on the context buffer
    /// (Φ_target does too: a patch that matches the context better is not target).
    pub fn uses_context(self) -> bool {
        self != Signal::Segmentation
    }

    /// The signal of one sub-block from its counts.
    pub fn value(self, target: u32, context: u32, hard: u32, w: SignalWeights) -> f64 {
        let (t, c, h) = (target as f64, context as f64, hard as f64);
        match self {
            Signal::Target => t,
            Signal::Ec => c,
            Signal::TargetEc => w.target * t + w.context * c,
            Signal::Segmentation => h,
            Signal::SegmentationTarget => h + w.target * t,
        }
    }
}

/// Weights of the combined signals (both 1 by default).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SignalWeights {
    pub target: f64,
    pub context: f64,
}

impl Default for SignalWeights {
    fn default() -> Self {
        Self {
            target: 1.0,
            context: 1.0,
        }
    }
}

/// What the greedy policy does when it is boxed in by visited cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum StuckRule {
    /// A seeded random step to any in-grid neighbour (default).
    RandomStep,
    /// One step toward the nearest unvisited cell (Chebyshev distance, lowest index on ties).
    NearestUnvisited,
}

/// One greedy decision. `value(r, s)` is the signal of sub-block (r, s) of the current
/// image, which scores neighbour (row + r − 1, col + s − 1). Visited cells score 0; the
/// highest wins, ties at random; if all score 0, a random unvisited neighbour; if none is
/// unvisited, the stuck rule.
pub fn greedy_step<R: Rng>(
    grid: &Grid,
    here: Cell,
    visited: &[bool],
    value: impl Fn(usize, usize) -> f64,
    stuck: StuckRule,
    rng: &mut R,
) -> Cell {
    let mut best = 0.0f64;
    let mut ties: Vec<Cell> = Vec::with_capacity(8);
    let mut unvisited: Vec<Cell> = Vec::with_capacity(8);
    let mut all: Vec<Cell> = Vec::with_capacity(8);
    for (n, r, s) in grid.neighbours(here) {
        all.push(n);
        if visited[grid.index(n)] {
            continue;
        }
        unvisited.push(n);
        let v = value(r, s);
        if v > best {
            best = v;
            ties.clear();
            ties.push(n);
        } else if v == best && v > 0.0 {
            ties.push(n);
        }
    }
    if !ties.is_empty() {
        return ties[rng.random_range(0..ties.len())];
    }
    if !unvisited.is_empty() {
        return unvisited[rng.random_range(0..unvisited.len())];
    }
    if all.is_empty() {
        return here; // a 1×1 grid: nowhere to go
    }
    match stuck {
        StuckRule::RandomStep => all[rng.random_range(0..all.len())],
        StuckRule::NearestUnvisited => step_toward_nearest_unvisited(grid, here, visited)
            .unwrap_or_else(|| all[rng.random_range(0..all.len())]),
    }
}

/// One 8-connected step toward the nearest unvisited cell, or `None` if all are visited.
pub fn step_toward_nearest_unvisited(grid: &Grid, here: Cell, visited: &[bool]) -> Option<Cell> {
    let target = (0..grid.cells())
        .filter(|&i| !visited[i])
        .min_by_key(|&i| {
            let c = grid.cell(i);
            (c.row.abs_diff(here.row)).max(c.col.abs_diff(here.col))
        })
        .map(|i| grid.cell(i))?;
    let dr = (target.row as isize - here.row as isize).signum();
    let dc = (target.col as isize - here.col as isize).signum();
    grid.offset(here, dr, dc)
}
