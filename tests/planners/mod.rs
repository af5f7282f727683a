//! The non-myopic and information-driven planners (`lookahead`, `gp-ucb`), driven directly
//! with sub-block values computed from hand-made value maps: gap crossing against greedy,
//! the belief map and GP posterior against direct computations, and determinism by seed.

mod sites;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reefscout::site::{Cell, Grid};
use reefscout::survey::planner::gp_ucb::{GpUcb, GpUcbPlanner};
use reefscout::survey::planner::greedy::greedy_step;
use reefscout::survey::planner::lookahead::{Lookahead, LookaheadPlanner};
use reefscout::survey::planner::{BlockCounts, PlanInput, Planner, PlannerKind, BLOCKS, SPLIT};
use reefscout::survey::policy::StuckRule;

fn grid(rows: usize, cols: usize) -> Grid {
    Grid {
        rows,
        cols,
        cell_m: 0.667,
    }
}

/// Greedy as a `Planner`: `survey::policy::greedy_step` on the sub-block values.
struct Greedy {
    grid: Grid,
}

impl Planner for Greedy {
    fn next(&mut self, input: &PlanInput<'_>, rng: &mut ChaCha8Rng) -> Cell {
        greedy_step(
            &self.grid,
            input.here,
            input.visited,
            |r, s| input.values[r * SPLIT + s],
            StuckRule::RandomStep,
            rng,
        )
    }
}

/// The sub-block values an image at `here` gives: each block's neighbour cell's value (0
/// outside the grid).
fn values_at(grid: &Grid, here: Cell, value: &dyn Fn(Cell) -> f64) -> [f64; BLOCKS] {
    let mut v = [0.0; BLOCKS];
    for (b, out) in v.iter_mut().enumerate() {
        let (dr, dc) = ((b / SPLIT) as isize - 1, (b % SPLIT) as isize - 1);
        if let Some(c) = grid.offset(here, dr, dc) {
            *out = value(c);
        }
    }
    v
}

/// Drives a planner for `steps` moves from `start`; returns the path (start included).
fn drive(
    planner: &mut dyn Planner,
    grid: &Grid,
    value: &dyn Fn(Cell) -> f64,
    start: Cell,
    steps: usize,
    seed: u64,
) -> Vec<Cell> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut visited = vec![false; grid.cells()];
    let mut here = start;
    let mut path = vec![here];
    let blocks: BlockCounts = [[0; 2]; BLOCKS];
    for step in 0..steps {
        visited[grid.index(here)] = true;
        let values = values_at(grid, here, value);
        let input = PlanInput {
            grid,
            here,
            visited: &visited,
            values: &values,
            blocks: &blocks,
            step,
        };
        let next = planner.next(&input, &mut rng);
        let d = next.row.abs_diff(here.row).max(next.col.abs_diff(here.col));
        assert!(
            d == 1 && next.row < grid.rows && next.col < grid.cols,
            "step {step}: {here:?} -> {next:?} is not a move to an in-grid neighbour"
        );
        here = next;
        path.push(here);
    }
    path
}

/// The path drawn over the map: `#` target, `.` sand, `o` visited, `S` the start.
fn show(grid: &Grid, value: &dyn Fn(Cell) -> f64, path: &[Cell]) -> String {
    let mut out = String::new();
    for row in 0..grid.rows {
        for col in 0..grid.cols {
            let c = Cell { row, col };
            out.push(if c == path[0] {
                'S'
            } else if path.contains(&c) {
                'o'
            } else if value(c) > 0.0 {
                '#'
            } else {
                '.'
            });
        }
        out.push('\n');
    }
    out
}

/// Two target patches, 5×5 cells each, across an 18-cell sand gap (6 footprints).
fn two_patches(c: Cell) -> f64 {
    let west = (6..=10).contains(&c.row) && (2..=6).contains(&c.col);
    let east = (6..=10).contains(&c.row) && (25..=29).contains(&c.col);
    if west || east {
        10.0
    } else {
        0.0
    }
}

fn first_east(path: &[Cell]) -> Option<usize> {
    path.iter()
        .position(|c| two_patches(*c) > 0.0 && c.col >= 25)
}

#[test]
fn lookahead_crosses_a_sand_gap_where_greedy_does_not() {
    let g = grid(16, 32);
    let start = Cell { row: 8, col: 4 };
    // Both get the same budget of moves: lookahead must cross within it, greedy must not.
    let bound = 100;
    let steps = bound;
    for seed in 0..6 {
        let mut look = LookaheadPlanner::new(g, Lookahead::default());
        let path = drive(&mut look, &g, &two_patches, start, steps, seed);
        let crossed = first_east(&path);
        println!(
            "seed {seed}: lookahead reaches the east patch at step {crossed:?}\n{}",
            show(&g, &two_patches, &path)
        );
        assert!(
            crossed.is_some_and(|s| s <= bound),
            "seed {seed}: lookahead did not cross within {bound} steps ({crossed:?})"
        );
        // It takes the whole west patch (25 cells) before it leaves.
        let west_taken = path
            .iter()
            .filter(|c| two_patches(**c) > 0.0 && c.col < 10)
            .collect::<std::collections::HashSet<_>>()
            .len();
        assert_eq!(west_taken, 25, "seed {seed}: west patch not covered");

        let mut greedy = Greedy { grid: g };
        let path = drive(&mut greedy, &g, &two_patches, start, steps, seed);
        let crossed = first_east(&path);
        println!(
            "seed {seed}: greedy reaches the east patch at step {crossed:?}\n{}",
            show(&g, &two_patches, &path)
        );
        assert!(
            crossed.is_none(),
            "seed {seed}: greedy crossed at step {crossed:?}; the test's gap is too easy"
        );
    }
}

/// A random observation sequence on a small grid: where each image was taken and its
/// sub-block values (out-of-grid blocks hold junk, which must be ignored).
fn observations(g: &Grid, n: usize, seed: u64) -> Vec<(Cell, [f64; BLOCKS])> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let c = Cell {
                row: rng.random_range(0..g.rows),
                col: rng.random_range(0..g.cols),
            };
            let mut v = [0.0; BLOCKS];
            for x in &mut v {
                *x = if rng.random::<f64>() < 0.4 {
                    0.0
                } else {
                    rng.random_range(0.0..40.0)
                };
            }
            (c, v)
        })
        .collect()
}

/// Every (cell, value) that the observations give, out-of-grid blocks dropped.
fn seen(g: &Grid, obs: &[(Cell, [f64; BLOCKS])]) -> Vec<Vec<f64>> {
    let mut per = vec![Vec::new(); g.cells()];
    for (here, v) in obs {
        for dr in -1isize..=1 {
            for dc in -1isize..=1 {
                let r = here.row as isize + dr;
                let c = here.col as isize + dc;
                if r < 0 || c < 0 || r >= g.rows as isize || c >= g.cols as isize {
                    continue;
                }
                per[r as usize * g.cols + c as usize].push(v[((dr + 1) * 3 + dc + 1) as usize]);
            }
        }
    }
    per
}

#[test]
#[allow(clippy::needless_range_loop)] // the direct computation, index by index
fn belief_map_equals_the_direct_kernel_regression() {
    let g = grid(7, 9);
    let params = [
        Lookahead::default(),
        Lookahead {
            length_scale: 2.5,
            radius: 4,
            prior_weight: 0.3,
            ..Lookahead::default()
        },
    ];
    for (k, p) in params.iter().enumerate() {
        for seed in 0..3 {
            let obs = observations(&g, 6 + 4 * seed as usize, 100 + seed);
            let mut planner = LookaheadPlanner::new(g, p.clone());
            for (here, v) in &obs {
                planner.observe(*here, v);
            }
            let per = seen(&g, &obs);
            let mean = |i: usize| per[i].iter().sum::<f64>() / per[i].len() as f64;
            for i in 0..g.cells() {
                let u = g.cell(i);
                let want = if !per[i].is_empty() {
                    mean(i)
                } else {
                    let (mut num, mut den) = (0.0, 0.0);
                    for o in 0..g.cells() {
                        let oc = g.cell(o);
                        let (dr, dc) = (oc.row as f64 - u.row as f64, oc.col as f64 - u.col as f64);
                        if per[o].is_empty() || dr.abs().max(dc.abs()) > p.radius as f64 {
                            continue;
                        }
                        let w = (-(dr * dr + dc * dc) / (2.0 * p.length_scale.powi(2))).exp();
                        num += w * mean(o);
                        den += w;
                    }
                    num / (p.prior_weight + den)
                };
                let got = planner.belief(u);
                assert!(
                    (got - want).abs() <= 1e-9 * (1.0 + want.abs()),
                    "params {k} seed {seed} cell {u:?}: belief {got}, direct {want}"
                );
            }
        }
    }
}

#[allow(clippy::needless_range_loop)]
/// Solves `a x = b` by Gaussian elimination with partial pivoting (dense, unoptimised).
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for col in 0..n {
        let p = (col..n)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap();
        a.swap(col, p);
        b.swap(col, p);
        for r in col + 1..n {
            let f = a[r][col] / a[col][col];
            for c in col..n {
                a[r][c] -= f * a[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x
}

#[test]
fn gp_posterior_equals_the_direct_computation() {
    let g = grid(6, 7);
    let params = [
        GpUcb::default(),
        GpUcb {
            length_scale: 1.2,
            noise: 0.5,
            ..GpUcb::default()
        },
    ];
    for (k, p) in params.iter().enumerate() {
        for seed in 0..3 {
            let obs = observations(&g, 3 + 3 * seed as usize, 200 + seed);
            let mut planner = GpUcbPlanner::new(g, p.clone(), StuckRule::RandomStep);
            for (here, v) in &obs {
                planner.observe(*here, v);
            }
            let per = seen(&g, &obs);
            let pts: Vec<usize> = (0..g.cells()).filter(|&i| !per[i].is_empty()).collect();
            assert_eq!(planner.points().len(), pts.len());
            let kern = |a: usize, b: usize| {
                let (ca, cb) = (g.cell(a), g.cell(b));
                let d2 = (ca.row as f64 - cb.row as f64).powi(2)
                    + (ca.col as f64 - cb.col as f64).powi(2);
                (-d2 / (2.0 * p.length_scale.powi(2))).exp()
            };
            let a: Vec<Vec<f64>> = pts
                .iter()
                .map(|&i| {
                    pts.iter()
                        .map(|&j| kern(i, j) + if i == j { p.noise } else { 0.0 })
                        .collect()
                })
                .collect();
            let y: Vec<f64> = pts
                .iter()
                .map(|&i| per[i].iter().sum::<f64>() / per[i].len() as f64)
                .collect();
            let alpha = solve(a.clone(), y);
            for x in 0..g.cells() {
                let kx: Vec<f64> = pts.iter().map(|&i| kern(x, i)).collect();
                let mean: f64 = kx.iter().zip(&alpha).map(|(k, a)| k * a).sum();
                let ak = solve(a.clone(), kx.clone());
                let var = 1.0 - kx.iter().zip(&ak).map(|(k, a)| k * a).sum::<f64>();
                let (gm, gv) = planner.posterior(g.cell(x));
                assert!(
                    (gm - mean).abs() <= 1e-8 * (1.0 + mean.abs()),
                    "params {k} seed {seed} cell {x}: mean {gm}, direct {mean}"
                );
                assert!(
                    (gv - var).abs() <= 1e-9,
                    "params {k} seed {seed} cell {x}: variance {gv}, direct {var}"
                );
            }
        }
    }
}

/// A seeded random value map: sparse positive values.
fn random_map(g: &Grid, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..g.cells())
        .map(|_| {
            if rng.random::<f64>() < 0.2 {
                rng.random_range(1.0..30.0)
            } else {
                0.0
            }
        })
        .collect()
}

#[test]
fn planners_are_deterministic_by_seed_and_move_to_neighbours() {
    let g = grid(12, 14);
    let map = random_map(&g, 7);
    let value = |c: Cell| map[g.index(c)];
    let kinds: [Box<dyn PlannerKind>; 2] =
        [Box::new(Lookahead::default()), Box::new(GpUcb::default())];
    for kind in &kinds {
        for stuck in [StuckRule::RandomStep, StuckRule::NearestUnvisited] {
            let start = Cell { row: 5, col: 6 };
            let steps = g.cells();
            let a = drive(kind.build(&g, stuck).as_mut(), &g, &value, start, steps, 11);
            let b = drive(kind.build(&g, stuck).as_mut(), &g, &value, start, steps, 11);
            assert_eq!(a, b, "{} is not deterministic by seed", kind.name());
            let distinct: std::collections::HashSet<_> = a.iter().collect();
            assert!(
                distinct.len() * 10 >= g.cells() * 7,
                "{}: {} of {} cells in a lawnmower's budget",
                kind.name(),
                distinct.len(),
                g.cells()
            );
        }
    }
    assert_eq!(kinds[0].name(), "lookahead");
    assert_eq!(kinds[1].name(), "gp-ucb");
    assert!(Lookahead::default().validate().is_ok() && GpUcb::default().validate().is_ok());
    let bad = Lookahead {
        horizon: 9,
        ..Lookahead::default()
    };
    assert!(bad.validate().unwrap_err().to_string().contains("horizon"));
}

#[test]
fn gp_ucb_collects_more_than_a_random_walk_on_a_patchy_map() {
    // On a map with a few bright patches, following the GP's mean beats wandering.
    let g = grid(20, 20);
    let value = |c: Cell| {
        let d =
            |r: f64, col: f64| ((c.row as f64 - r).powi(2) + (c.col as f64 - col).powi(2)).sqrt();
        if d(4.0, 4.0) < 3.0 || d(14.0, 12.0) < 3.5 {
            20.0
        } else {
            0.0
        }
    };
    let total: f64 = (0..g.cells()).map(|i| value(g.cell(i))).sum();
    let collected = |path: &[Cell]| {
        let set: std::collections::HashSet<_> = path.iter().collect();
        set.iter().map(|c| value(**c)).sum::<f64>() / total
    };
    let start = Cell { row: 3, col: 6 };
    let steps = 100;
    let mut gp = GpUcbPlanner::new(g, GpUcb::default(), StuckRule::RandomStep);
    let gp_share = collected(&drive(&mut gp, &g, &value, start, steps, 3));
    let mut look = LookaheadPlanner::new(g, Lookahead::default());
    let look_share = collected(&drive(&mut look, &g, &value, start, steps, 3));
    let zero = |_: Cell| 0.0;
    let walk_share = collected(&drive(&mut Greedy { grid: g }, &g, &zero, start, steps, 3));
    println!("share in {steps} steps: gp-ucb {gp_share:.2}, lookahead {look_share:.2}, random walk {walk_share:.2}");
    assert!(
        gp_share > walk_share,
        "gp-ucb {gp_share} vs walk {walk_share}"
    );
    assert!(
        look_share > walk_share,
        "lookahead {look_share} vs walk {walk_share}"
    );
}
