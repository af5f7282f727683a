//! The lawnmower baseline: a boustrophedon that visits every cell once. Its length is every
//! policy's time budget; it follows no signal and runs one deterministic trial from (0, 0).

use super::{PlanInput, Planner, PlannerKind};
use crate::site::{Cell, Grid};
use crate::survey::policy::StuckRule;
use rand_chacha::ChaCha8Rng;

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

/// The lawnmower planner kind.
#[derive(Debug, Clone, Copy, Default)]
pub struct LawnmowerKind;

impl PlannerKind for LawnmowerKind {
    fn name(&self) -> &'static str {
        "lawnmower"
    }
    fn build(&self, grid: &Grid, _stuck: StuckRule) -> Box<dyn Planner> {
        Box::new(Lawnmower {
            order: lawnmower(grid),
            cols: grid.cols,
        })
    }
    fn fixed_start(&self, _grid: &Grid) -> Option<Cell> {
        Some(Cell { row: 0, col: 0 })
    }
    fn uses_signal(&self) -> bool {
        false
    }
    /// Its visiting order, one index per cell.
    fn state_bytes(&self, grid: &Grid) -> u128 {
        grid.cells() as u128 * std::mem::size_of::<usize>() as u128
    }
}

/// One lawnmower trajectory: the `step`-th observation is taken at `order[step]`.
#[derive(Debug, Clone)]
pub struct Lawnmower {
    order: Vec<usize>,
    cols: usize,
}

impl Planner for Lawnmower {
    fn next(&mut self, input: &PlanInput<'_>, _rng: &mut ChaCha8Rng) -> Cell {
        match self.order.get(input.step + 1) {
            Some(&i) => Cell {
                row: i / self.cols,
                col: i % self.cols,
            },
            None => input.here,
        }
    }
}
