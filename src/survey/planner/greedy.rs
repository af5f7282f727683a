//! The paper's greedy myopic planner: move to the best-scoring of the 8 neighbours, from
//! the sub-blocks of the image just taken.

use super::{PlanInput, Planner, PlannerKind};
use crate::site::{Cell, Grid};
use crate::survey::policy::StuckRule;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The greedy planner kind (`greedy` in `--policies`, written as the bare signal).
#[derive(Debug, Clone, Copy, Default)]
pub struct Greedy;

impl PlannerKind for Greedy {
    fn name(&self) -> &'static str {
        "greedy"
    }
    fn build(&self, _grid: &Grid, stuck: StuckRule) -> Box<dyn Planner> {
        Box::new(GreedyPlanner { stuck })
    }
    fn state_bytes(&self, _grid: &Grid) -> u128 {
        0
    }
}

/// One trial's greedy planner: it keeps no state beyond the stuck rule.
#[derive(Debug, Clone, Copy)]
pub struct GreedyPlanner {
    pub stuck: StuckRule,
}

impl Planner for GreedyPlanner {
    fn next(&mut self, input: &PlanInput<'_>, rng: &mut ChaCha8Rng) -> Cell {
        let values = input.values;
        greedy_step(
            input.grid,
            input.here,
            input.visited,
            |r, s| values[r * super::SPLIT + s],
            self.stuck,
            rng,
        )
    }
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
