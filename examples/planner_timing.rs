//! Per-step latency of the `lookahead` and `gp-ucb` planners against greedy, at 30×30 and
//! 60×60, over a lawnmower's budget of steps on a seeded patchy value map:
//! `cargo run --release --example planner_timing`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reefscout::site::{Cell, Grid};
use reefscout::survey::planner::gp_ucb::GpUcb;
use reefscout::survey::planner::greedy::greedy_step;
use reefscout::survey::planner::lookahead::Lookahead;
use reefscout::survey::planner::{BlockCounts, PlanInput, PlannerKind, BLOCKS, SPLIT};
use reefscout::survey::policy::StuckRule;
use std::time::Instant;

/// Seeded discs of value 1–30 covering about a fifth of the grid.
fn value_map(grid: &Grid, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let discs: Vec<(f64, f64, f64, f64)> = (0..grid.cells() / 60)
        .map(|_| {
            (
                rng.random_range(0.0..grid.rows as f64),
                rng.random_range(0.0..grid.cols as f64),
                rng.random_range(1.0..3.5),
                rng.random_range(1.0..30.0),
            )
        })
        .collect();
    (0..grid.cells())
        .map(|i| {
            let c = grid.cell(i);
            discs
                .iter()
                .filter(|d| (c.row as f64 - d.0).hypot(c.col as f64 - d.1) < d.2)
                .map(|d| d.3)
                .sum()
        })
        .collect()
}

/// Runs `cells` steps of one planner from the centre; returns each step's seconds.
fn run(
    grid: &Grid,
    map: &[f64],
    mut step: impl FnMut(&PlanInput<'_>, &mut ChaCha8Rng) -> Cell,
) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut visited = vec![false; grid.cells()];
    let mut here = Cell {
        row: grid.rows / 2,
        col: grid.cols / 2,
    };
    let blocks: BlockCounts = [[0; 2]; BLOCKS];
    let mut times = Vec::with_capacity(grid.cells());
    for n in 0..grid.cells() {
        visited[grid.index(here)] = true;
        let mut values = [0.0; BLOCKS];
        for (b, v) in values.iter_mut().enumerate() {
            let (dr, dc) = ((b / SPLIT) as isize - 1, (b % SPLIT) as isize - 1);
            if let Some(c) = grid.offset(here, dr, dc) {
                *v = map[grid.index(c)];
            }
        }
        let input = PlanInput {
            grid,
            here,
            visited: &visited,
            values: &values,
            blocks: &blocks,
            step: n,
        };
        let t = Instant::now();
        here = step(&input, &mut rng);
        times.push(t.elapsed().as_secs_f64());
    }
    times
}

/// Median, 99th percentile and maximum, in milliseconds.
fn stats(mut t: Vec<f64>) -> (f64, f64, f64) {
    t.sort_by(f64::total_cmp);
    let at = |q: f64| t[((t.len() - 1) as f64 * q) as usize] * 1e3;
    (at(0.5), at(0.99), at(1.0))
}

fn main() {
    println!("side,planner,median_ms,p99_ms,max_ms,median_vs_greedy");
    for side in [30, 60] {
        let grid = Grid {
            rows: side,
            cols: side,
            cell_m: 20.0 / 30.0,
        };
        let map = value_map(&grid, 7);
        let greedy = stats(run(&grid, &map, |i, rng| {
            greedy_step(
                i.grid,
                i.here,
                i.visited,
                |r, s| i.values[r * SPLIT + s],
                StuckRule::RandomStep,
                rng,
            )
        }));
        println!(
            "{side},greedy,{:.4},{:.4},{:.4},1",
            greedy.0, greedy.1, greedy.2
        );
        let kinds: [Box<dyn PlannerKind>; 2] =
            [Box::new(Lookahead::default()), Box::new(GpUcb::default())];
        for kind in &kinds {
            let mut p = kind.build(&grid, StuckRule::RandomStep);
            let (med, p99, max) = stats(run(&grid, &map, |i, rng| p.next(i, rng)));
            println!(
                "{side},{},{med:.4},{p99:.4},{max:.4},{:.0}",
                kind.name(),
                med / greedy.0
            );
        }
    }
}
