//! Planners and rewards: the lawnmower's path and curve, every greedy rule (stay in the grid,
//! visited cells score 0, ties at random among the max, all-zero and boxed-in moves), the
//! time-point rounding and statistics of `summarise`, and the whole simulator on tiny
//! hand-made sites whose expected percentages are known exactly.
//!
//! Percentages are compared within `PCT_TOL` (1e-9): they are ratios of small integers.

use crate::common::{rng, CONFIGS};
use rand::Rng;
use reefscout::score::cpu::CpuEngine;
use reefscout::sim::{run_species, summarise, SimConfig};
use reefscout::site::{candidate_images, Cell, Covering, Grid, ImageMeta, Site};
use reefscout::store::PatchStore;
use reefscout::survey::planner::greedy::greedy_step;
use reefscout::survey::planner::lawnmower::lawnmower;
use reefscout::survey::policy::{Policy, PolicyId, StuckRule};
use std::collections::{HashMap, HashSet};

const PCT_TOL: f64 = 1e-9;

fn grid(rows: usize, cols: usize) -> Grid {
    Grid {
        rows,
        cols,
        cell_m: 1.0,
    }
}

fn cell(row: usize, col: usize) -> Cell {
    Cell { row, col }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= PCT_TOL
}

// ---------------------------------------------------------------------------------------
// Lawnmower

#[test]
fn lawnmower_is_a_boustrophedon_from_the_origin() {
    let g = grid(4, 5);
    #[rustfmt::skip]
    let want = vec![
        0, 1, 2, 3, 4,
        9, 8, 7, 6, 5,
        10, 11, 12, 13, 14,
        19, 18, 17, 16, 15,
    ];
    assert_eq!(lawnmower(&g), want);
    let g = grid(5, 4);
    #[rustfmt::skip]
    let want = vec![
        0, 1, 2, 3,
        7, 6, 5, 4,
        8, 9, 10, 11,
        15, 14, 13, 12,
        16, 17, 18, 19,
    ];
    assert_eq!(lawnmower(&g), want);
}

#[test]
fn lawnmower_visits_every_cell_once_by_unit_steps() {
    for (rows, cols) in [(1, 1), (1, 7), (7, 1), (2, 2), (3, 8), (30, 30)] {
        let g = grid(rows, cols);
        let path = lawnmower(&g);
        assert_eq!(path.len(), g.cells(), "{rows}×{cols}: length is W·H");
        let distinct: HashSet<usize> = path.iter().copied().collect();
        assert_eq!(
            distinct.len(),
            g.cells(),
            "{rows}×{cols}: a cell visited twice"
        );
        assert_eq!(path[0], 0, "{rows}×{cols}: starts at (0, 0)");
        for w in path.windows(2) {
            let (a, b) = (g.cell(w[0]), g.cell(w[1]));
            assert_eq!(
                a.row.abs_diff(b.row) + a.col.abs_diff(b.col),
                1,
                "{rows}×{cols}: jump from {a:?} to {b:?}"
            );
        }
        if cols > 1 {
            assert_eq!(
                g.cell(path[1]),
                cell(0, 1),
                "{rows}×{cols}: heads east first"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// Greedy

/// A 3×3 table of sub-block values, `t[r][s]` scoring neighbour (row + r − 1, col + s − 1).
fn table(t: [[f64; 3]; 3]) -> impl Fn(usize, usize) -> f64 {
    move |r, s| t[r][s]
}

fn neighbours(g: &Grid, here: Cell) -> Vec<(Cell, usize, usize)> {
    g.neighbours(here).collect()
}

fn chebyshev(a: Cell, b: Cell) -> usize {
    a.row.abs_diff(b.row).max(a.col.abs_diff(b.col))
}

#[test]
fn greedy_stays_in_the_grid_and_follows_the_rules() {
    for seed in 0..3000u64 {
        let mut r = rng(seed);
        let (rows, cols) = loop {
            let rc = (r.random_range(1..=6), r.random_range(1..=6));
            if rc.0 * rc.1 >= 2 {
                break rc;
            }
        };
        let g = grid(rows, cols);
        // Corners and edges often: pick a coordinate at an end with probability 1/2.
        let pick = |r: &mut rand_chacha::ChaCha8Rng, n: usize| {
            if r.random_bool(0.5) {
                [0, n - 1][r.random_range(0..2)]
            } else {
                r.random_range(0..n)
            }
        };
        let here = cell(pick(&mut r, rows), pick(&mut r, cols));
        let p_visit = r.random_range(0.0..1.0);
        let mut visited: Vec<bool> = (0..g.cells()).map(|_| r.random_bool(p_visit)).collect();
        visited[g.index(here)] = true;
        // Small integer values make ties common; huge values sit on some visited cells.
        let mut t = [[0.0; 3]; 3];
        for row in &mut t {
            for v in row.iter_mut() {
                *v = r.random_range(0..4) as f64;
            }
        }
        for (n, a, b) in neighbours(&g, here) {
            if visited[g.index(n)] && r.random_bool(0.5) {
                t[a][b] = 1e12;
            }
        }
        let stuck = if r.random_bool(0.5) {
            StuckRule::RandomStep
        } else {
            StuckRule::NearestUnvisited
        };
        let next = greedy_step(&g, here, &visited, table(t), stuck, &mut r);
        let ctx = format!("seed {seed}: {rows}×{cols} at {here:?} → {next:?} ({stuck:?})");
        assert!(next.row < rows && next.col < cols, "{ctx}: left the grid");
        assert_eq!(chebyshev(here, next), 1, "{ctx}: not a neighbour");
        let open: Vec<(Cell, usize, usize)> = neighbours(&g, here)
            .into_iter()
            .filter(|(n, _, _)| !visited[g.index(*n)])
            .collect();
        if !open.is_empty() {
            assert!(!visited[g.index(next)], "{ctx}: moved to a visited cell");
            let best = open.iter().map(|&(_, a, b)| t[a][b]).fold(0.0, f64::max);
            let (_, a, b) = neighbours(&g, here)
                .into_iter()
                .find(|(n, _, _)| *n == next)
                .unwrap();
            if best > 0.0 {
                assert_eq!(t[a][b], best, "{ctx}: not the best unvisited neighbour");
            }
        }
    }
}

#[test]
fn greedy_ignores_a_visited_cells_value() {
    let g = grid(5, 5);
    let here = cell(2, 2);
    let mut visited = vec![false; 25];
    visited[g.index(here)] = true;
    visited[g.index(cell(1, 3))] = true; // sub-block (0, 2)
    let huge = table([[1.0, 2.0, 1e12], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]]);
    for seed in 0..200 {
        let next = greedy_step(
            &g,
            here,
            &visited,
            &huge,
            StuckRule::RandomStep,
            &mut rng(seed),
        );
        assert_eq!(
            next,
            cell(1, 2),
            "seed {seed}: the best unvisited is (1, 2)"
        );
    }
    // With every unvisited neighbour at 0, the visited one still counts as 0: the move is a
    // random unvisited neighbour, never the visited cell.
    let only_visited = table([[0.0, 0.0, 1e12], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
    let mut seen = HashSet::new();
    for seed in 0..300 {
        let next = greedy_step(
            &g,
            here,
            &visited,
            &only_visited,
            StuckRule::RandomStep,
            &mut rng(seed),
        );
        assert_ne!(next, cell(1, 3), "seed {seed}: moved to the visited cell");
        assert_eq!(chebyshev(here, next), 1);
        seen.insert(next);
    }
    assert_eq!(
        seen.len(),
        7,
        "every unvisited neighbour is drawn: {seen:?}"
    );
}

#[test]
fn greedy_breaks_ties_at_random_among_the_max_only() {
    let g = grid(5, 5);
    let here = cell(2, 2);
    let mut visited = vec![false; 25];
    visited[g.index(here)] = true;
    // (1, 1) and (3, 3) tie at 5; (1, 2) is close behind; the rest are lower.
    let t = table([[5.0, 4.999, 1.0], [1.0, 9.0, 1.0], [1.0, 1.0, 5.0]]);
    let mut counts: HashMap<Cell, usize> = HashMap::new();
    let draws = 400;
    for seed in 0..draws {
        let next = greedy_step(
            &g,
            here,
            &visited,
            &t,
            StuckRule::RandomStep,
            &mut rng(seed),
        );
        *counts.entry(next).or_default() += 1;
    }
    assert_eq!(counts.len(), 2, "only the tied cells: {counts:?}");
    // Each should get about half (binomial sd 10 around 200): 130 is 7 sd out.
    for c in [cell(1, 1), cell(3, 3)] {
        let n = counts.get(&c).copied().unwrap_or(0);
        assert!(n >= 130, "{c:?} drawn {n} of {draws}: {counts:?}");
    }
}

#[test]
fn greedy_with_all_zero_moves_to_a_random_unvisited_neighbour() {
    let g = grid(4, 4);
    let here = cell(0, 1); // on the north edge: 5 neighbours
    let mut visited = vec![false; 16];
    visited[g.index(here)] = true;
    visited[g.index(cell(1, 1))] = true;
    let zero = table([[0.0; 3]; 3]);
    let mut seen = HashSet::new();
    for seed in 0..300 {
        let next = greedy_step(
            &g,
            here,
            &visited,
            &zero,
            StuckRule::RandomStep,
            &mut rng(seed),
        );
        assert!(!visited[g.index(next)], "seed {seed}: {next:?} was visited");
        seen.insert(next);
    }
    let want: HashSet<Cell> = [cell(0, 0), cell(0, 2), cell(1, 0), cell(1, 2)].into();
    assert_eq!(seen, want);
}

#[test]
fn greedy_boxed_in_takes_an_in_grid_step() {
    // All of (r, c)'s neighbours visited, at a corner, an edge and the interior.
    let g = grid(6, 6);
    for here in [cell(0, 0), cell(5, 5), cell(0, 3), cell(3, 0), cell(2, 3)] {
        let mut visited = vec![false; 36];
        visited[g.index(here)] = true;
        let around: HashSet<Cell> = g.neighbours(here).map(|(n, _, _)| n).collect();
        for &n in &around {
            visited[g.index(n)] = true;
        }
        let big = table([[7.0; 3]; 3]);
        let mut seen = HashSet::new();
        for seed in 0..300 {
            let next = greedy_step(
                &g,
                here,
                &visited,
                &big,
                StuckRule::RandomStep,
                &mut rng(seed),
            );
            assert!(
                around.contains(&next),
                "{here:?}: {next:?} is no in-grid neighbour"
            );
            seen.insert(next);
        }
        assert_eq!(
            seen, around,
            "{here:?}: the random step reaches every neighbour"
        );
    }
}

#[test]
fn greedy_boxed_in_heads_for_the_nearest_unvisited_cell() {
    let g = grid(7, 7);
    let here = cell(3, 3);
    // Everything visited but (0, 6): step north-east.
    let mut visited = vec![true; 49];
    visited[g.index(cell(0, 6))] = false;
    for seed in 0..20 {
        let next = greedy_step(
            &g,
            here,
            &visited,
            table([[0.0; 3]; 3]),
            StuckRule::NearestUnvisited,
            &mut rng(seed),
        );
        assert_eq!(next, cell(2, 4), "seed {seed}");
    }
    // (0, 3), (6, 3) and (6, 0) are all 3 away (Chebyshev); the lowest index, (0, 3), wins:
    // step north. Then (5, 5), 2 away, is nearer than all: step south-east.
    let mut visited = vec![true; 49];
    for c in [cell(6, 3), cell(0, 3), cell(6, 0)] {
        visited[g.index(c)] = false;
    }
    let step = |visited: &[bool]| {
        greedy_step(
            &g,
            here,
            visited,
            table([[0.0; 3]; 3]),
            StuckRule::NearestUnvisited,
            &mut rng(1),
        )
    };
    assert_eq!(step(&visited), cell(2, 3));
    visited[g.index(cell(5, 5))] = false;
    assert_eq!(step(&visited), cell(4, 4));
    // Nothing left: still an in-grid neighbour.
    let all = vec![true; 49];
    let next = step(&all);
    assert_eq!(chebyshev(here, next), 1);
}

// ---------------------------------------------------------------------------------------
// Reward accounting

/// A hand-made site: one image per cell (centred on it, 3×3 patches of dimension 4),
/// ground truth `gt[c][s]`, and embeddings and coverage from `patch(image, p)`.
fn hand_site(
    rows: usize,
    cols: usize,
    gt: &[Vec<f64>],
    patch: impl Fn(usize, usize) -> ([f32; 4], [u8; 2], bool),
) -> Site {
    let g = grid(rows, cols);
    let images: Vec<ImageMeta> = (0..g.cells())
        .map(|i| ImageMeta::north_up(g.centre(g.cell(i)), 3.0))
        .collect();
    let (mut data, mut cover, mut hard) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..g.cells() {
        for p in 0..9 {
            let (x, c, h) = patch(i, p);
            data.extend(x);
            cover.extend(c);
            hard.push(h);
        }
    }
    let site = Site {
        name: "tiny".into(),
        candidate: candidate_images(&g, &images),
        covering: Covering::new(&g, &images),
        grid: g,
        images,
        store: PatchStore::new("tiny patches", data, g.cells(), 9, 4).unwrap(),
        species: vec!["coral".into(), "absent".into()],
        gt_area: gt.iter().flatten().copied().collect(),
        patch_cover: cover,
        hard_substrate: hard,
    };
    site.validate().unwrap();
    site
}

/// Plain embeddings: patch 4 of every image is the target (e0, fully covered), even
/// patches are context-like (e1), odd ones background (e2); each image tilts them a little.
fn plain_patch(i: usize, p: usize) -> ([f32; 4], [u8; 2], bool) {
    let tilt = 0.05 * i as f32;
    match p {
        4 => ([1.0, 0.0, 0.0, tilt], [255, 0], true),
        p if p % 2 == 0 => ([0.0, 1.0, 0.0, tilt], [0, 0], true),
        _ => ([0.0, 0.0, 1.0, tilt], [0, 0], false),
    }
}

#[test]
fn site_candidates_are_the_cells_own_images() {
    let gt: Vec<Vec<f64>> = (0..9).map(|c| vec![c as f64, 0.0]).collect();
    let site = hand_site(3, 3, &gt, plain_patch);
    assert_eq!(site.candidate, (0..9).collect::<Vec<_>>());
    assert_eq!(site.gt_total(0), 36.0);
    assert_eq!(site.gt(5, 0), 5.0);
}

#[test]
fn lawnmower_curve_on_a_hand_made_site() {
    // gt of species 0 is c + 1 at cell c, of species 1 it is 9 − c; both total 45. The
    // path is 0 1 2 5 4 3 6 7 8, so the cumulative areas are
    //   species 0: 1 3 6 12 17 21 28 36 45
    //   species 1: 9 17 24 28 33 39 42 44 45
    // and time p reads them after round(9p/100) visits (halves up): p 5 → 0, p 6 → 1,
    // p 50 → 5 (4.5 rounds up), p 61 → 5, p 62 → 6, p 100 → 9.
    let gt: Vec<Vec<f64>> = (0..9)
        .map(|c| vec![c as f64 + 1.0, 9.0 - c as f64])
        .collect();
    let site = hand_site(3, 3, &gt, plain_patch);
    let cum = [
        [0.0, 1.0, 3.0, 6.0, 12.0, 17.0, 21.0, 28.0, 36.0, 45.0],
        [0.0, 9.0, 17.0, 24.0, 28.0, 33.0, 39.0, 42.0, 44.0, 45.0],
    ];
    for (s, cum) in cum.iter().enumerate() {
        let total = site.gt_total(s);
        assert_eq!(total, 45.0);
        // The lawnmower runs through the same lockstep loop, rewards and curves as every
        // other policy.
        let mut cfg = small_cfg(3, 0);
        cfg.policies = vec![Policy::lawnmower()];
        cfg.given_clicks = Some(reefscout::survey::clicks::Clicks {
            image: 0,
            patches: vec![4],
        });
        let hard = vec![0u32; 81];
        let run = run_species(&site, s, &hard, &CpuEngine::default(), &cfg, &|_| {}).unwrap();
        assert_eq!(run.curves.len(), 1);
        let curve = &run.curves[0];
        assert_eq!(
            (
                curve.policy.policy_name().as_str(),
                curve.policy.context_name()
            ),
            ("lawnmower", "none")
        );
        assert_eq!(curve.trials, 1);
        assert_eq!(curve.mean_pct.len(), 101);
        assert_eq!(curve.std_pct, vec![0.0; 101]);
        assert_eq!(curve.mean_pct[0], 0.0, "0 at time 0");
        assert!(close(curve.mean_pct[100], 100.0), "100% at time 100");
        for (p, visits) in [(5, 0), (6, 1), (50, 5), (61, 5), (62, 6), (89, 8), (100, 9)] {
            let want = 100.0 * cum[visits] / 45.0;
            assert!(
                close(curve.mean_pct[p], want),
                "species {s} time {p}: {} vs {want}",
                curve.mean_pct[p]
            );
        }
        assert!(curve.mean_pct.windows(2).all(|w| w[0] <= w[1]));
    }
}

#[test]
fn summarise_rounds_time_points_and_takes_population_std() {
    // T = 4: time p reads index round(4p/100) = (4p + 50) / 100.
    let a = [0.0, 1.0, 2.0, 3.0, 4.0];
    let b = [0.0, 3.0, 3.0, 3.0, 4.0];
    let (mean, std) = summarise(&[&a, &b], 4.0);
    assert_eq!((mean.len(), std.len()), (101, 101));
    let at = |p: usize, m: f64, s: f64| {
        assert!(close(mean[p], m), "time {p}: mean {} vs {m}", mean[p]);
        assert!(close(std[p], s), "time {p}: std {} vs {s}", std[p]);
    };
    at(0, 0.0, 0.0);
    at(12, 0.0, 0.0); // 0.48 → 0 visits
    at(13, 50.0, 25.0); // 0.52 → 1: 25% and 75%
    at(50, 62.5, 12.5); // 2: 50% and 75%
    at(62, 62.5, 12.5); // 2.48 → 2
    at(63, 75.0, 0.0); // 2.52 → 3: 75% and 75%
    at(100, 100.0, 0.0);

    // T = 10: halves round up (p 5 → 0.5 → 1, p 15 → 1.5 → 2, p 25 → 2.5 → 3).
    let c: Vec<f64> = (0..=10).map(|k| (k * k) as f64).collect();
    let (mean, std) = summarise(&[&c], 100.0);
    for (p, visits) in [(4, 0), (5, 1), (14, 1), (15, 2), (25, 3), (95, 10)] {
        let want = (visits * visits) as f64;
        assert!(close(mean[p], want), "T=10 time {p}: {} vs {want}", mean[p]);
    }
    assert!(std.iter().all(|&s| s == 0.0), "one run has no spread");

    // Three runs: population (not sample) std. At T = 1 and p = 100: 10, 20, 60 percent of
    // 100 → mean 30, population variance (400 + 100 + 900) / 3.
    let runs: [&[f64]; 3] = [&[0.0, 10.0], &[0.0, 20.0], &[0.0, 60.0]];
    let (mean, std) = summarise(&runs, 100.0);
    assert!(close(mean[100], 30.0));
    assert!(
        close(std[100], (1400.0f64 / 3.0).sqrt()),
        "std {}",
        std[100]
    );
    assert!(
        close(mean[49], 0.0) && close(mean[50], 30.0),
        "T = 1: 0.5 rounds up"
    );
}

/// A 1×5 corridor with 1 unit of target per cell: any start but an end must revisit a cell
/// within the 5-step budget, so a first-visit-only reward stays below 100%.
fn corridor() -> Site {
    let gt: Vec<Vec<f64>> = (0..5).map(|_| vec![1.0, 0.0]).collect();
    hand_site(1, 5, &gt, plain_patch)
}

fn small_cfg(trials: usize, seed: u64) -> SimConfig {
    let mut cfg = SimConfig::new(4);
    cfg.trials = trials;
    cfg.seed = seed;
    cfg
}

#[test]
fn run_species_on_a_hand_made_corridor() {
    let site = corridor();
    let hard: Vec<u32> = (0..5 * 9).map(|k| (k % 3) as u32).collect();
    let cfg = small_cfg(20, 3);
    let run = run_species(&site, 0, &hard, &CpuEngine::default(), &cfg, &|_| {}).unwrap();
    assert_eq!(run.site, "tiny");
    assert_eq!(run.species, "coral");
    // The clicks: the only fully covered patch is patch 4 of each image.
    assert_eq!(run.clicks.patches, vec![4]);
    let owned: Vec<(String, &str)> = run
        .curves
        .iter()
        .map(|c| (c.policy.policy_name(), c.policy.context_name()))
        .collect();
    let names: Vec<(&str, &str)> = owned.iter().map(|(p, c)| (p.as_str(), *c)).collect();
    let want = CONFIGS.to_vec();
    let (mut got_sorted, mut want_sorted) = (names.clone(), want.clone());
    got_sorted.sort_unstable();
    want_sorted.sort_unstable();
    assert_eq!(got_sorted, want_sorted, "one curve per configuration");
    for c in &run.curves {
        let what = c.policy.to_string();
        assert_eq!(c.mean_pct.len(), 101, "{what}");
        assert_eq!(c.std_pct.len(), 101, "{what}");
        assert_eq!(
            c.trials,
            if c.policy == PolicyId::LAWNMOWER {
                1
            } else {
                20
            },
            "{what}"
        );
        assert_eq!(c.mean_pct[0], 0.0, "{what}: starts at 0");
        assert!(
            c.mean_pct.windows(2).all(|w| w[0] <= w[1] + PCT_TOL),
            "{what}: decreasing"
        );
        assert!(c.mean_pct[100] <= 100.0 + PCT_TOL, "{what}: above 100%");
        assert!(
            c.std_pct.iter().all(|&s| s >= 0.0 && s.is_finite()),
            "{what}"
        );
        // T = 5, one unit per cell: the first visit is 20% (time 10 rounds 0.5 up to 1
        // visit), the second always goes to a fresh neighbour (40% by time 30).
        for (p, want) in [(9, 0.0), (10, 20.0), (29, 20.0), (30, 40.0), (49, 40.0)] {
            assert!(
                close(c.mean_pct[p], want),
                "{what} time {p}: {}",
                c.mean_pct[p]
            );
            assert!(
                close(c.std_pct[p], 0.0),
                "{what} time {p}: std {}",
                c.std_pct[p]
            );
        }
        if c.policy == PolicyId::LAWNMOWER {
            assert!(
                close(c.mean_pct[100], 100.0),
                "{what}: lawnmower ends at 100%"
            );
        } else {
            // Revisits add nothing: a trial from a middle cell cannot cover the corridor in
            // 5 steps, and every trial covers at least 3 cells.
            assert!(c.mean_pct[100] < 100.0 - 1.0, "{what}: revisits counted?");
            assert!(
                c.mean_pct[100] >= 60.0 - PCT_TOL,
                "{what}: {}",
                c.mean_pct[100]
            );
            assert!(c.std_pct[100] > 0.0, "{what}: trials all alike");
        }
    }
    // The same seed gives the same run.
    let again = run_species(&site, 0, &hard, &CpuEngine::default(), &cfg, &|_| {}).unwrap();
    assert_eq!(run.curves, again.curves);
    assert_eq!(run.clicks, again.clicks);
}

#[test]
fn run_species_rewards_a_first_visit_once_on_a_3x3_site() {
    // gt 1..9 (total 45). After n visits a trial holds at most the n largest cells (more
    // would mean a cell counted twice), and at least the min(n, 2) smallest (the first two
    // visits always reach distinct cells).
    let gt: Vec<Vec<f64>> = (0..9).map(|c| vec![c as f64 + 1.0, 0.0]).collect();
    let site = hand_site(3, 3, &gt, plain_patch);
    let hard = vec![1u32; 81];
    let run = run_species(
        &site,
        0,
        &hard,
        &CpuEngine::default(),
        &small_cfg(30, 9),
        &|_| {},
    )
    .unwrap();
    let mut desc: Vec<f64> = (1..=9).map(|v| v as f64).collect();
    desc.reverse();
    for c in &run.curves {
        for p in 0..=100 {
            let visits = (9 * p + 50) / 100;
            let bound = 100.0 * desc[..visits].iter().sum::<f64>() / 45.0;
            let low = 100.0 * (1..=visits.min(2)).map(|v| v as f64).sum::<f64>() / 45.0;
            let what = format!("{} time {p}", c.policy);
            assert!(
                c.mean_pct[p] <= bound + PCT_TOL,
                "{what}: {} > {bound}",
                c.mean_pct[p]
            );
            assert!(
                c.mean_pct[p] + PCT_TOL >= low,
                "{what}: {} < {low}",
                c.mean_pct[p]
            );
        }
    }
}

#[test]
fn run_species_refuses_a_species_without_ground_truth() {
    let site = corridor();
    let hard = vec![0u32; 45];
    let err = run_species(
        &site,
        1,
        &hard,
        &CpuEngine::default(),
        &small_cfg(2, 0),
        &|_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("tiny") && err.contains("absent"), "{err}");
}

#[test]
fn run_species_refuses_bad_configs() {
    let site = corridor();
    let hard = vec![0u32; 45];
    let e = CpuEngine::default();
    let mut zero = small_cfg(0, 0);
    zero.trials = 0;
    assert!(run_species(&site, 0, &hard, &e, &zero, &|_| {}).is_err());
    // Thresholds and buffer sizes out of range cannot be built.
    assert!(reefscout::survey::scorer::Thresholds::new(0.3, 1.5).is_err());
    let c = small_cfg(2, 0).survey.context;
    assert!(reefscout::survey::context::ContextParams::new(c.k(), 30, c.tau()).is_err());
    let mut none = small_cfg(2, 0);
    none.policies.clear();
    assert!(run_species(&site, 0, &hard, &e, &none, &|_| {}).is_err());
}

#[test]
fn greedy_on_a_one_cell_grid_stays_put() {
    let grid = Grid {
        rows: 1,
        cols: 1,
        cell_m: 1.0,
    };
    let here = Cell { row: 0, col: 0 };
    for stuck in [StuckRule::RandomStep, StuckRule::NearestUnvisited] {
        let next = greedy_step(&grid, here, &[true], |_, _| 1.0, stuck, &mut rng(1));
        assert_eq!(next, here);
    }
}

#[test]
fn reward_figures_show_the_papers_set_of_policies_in_evaluates_panels() {
    use reefscout::report::grid::{
        paper_set, write_fixed_vs_running, write_reward_grid, RunCurves,
    };
    use reefscout::sim::curves::{RewardCurve, TIME_POINTS};
    use reefscout::survey::policy::Policy;
    let curve = |policy, level: f64| RewardCurve {
        site: "sparse".into(),
        species: "gorgonia".into(),
        policy,
        mean_pct: (0..TIME_POINTS)
            .map(|t| (t as f64 * level).min(100.0))
            .collect(),
        std_pct: vec![3.0; TIME_POINTS],
        trials: 5,
    };
    let mut all: Vec<RewardCurve> = Policy::paper()
        .iter()
        .enumerate()
        .map(|(i, p)| curve(p.id, 0.5 + i as f64 / 10.0))
        .collect();
    all.push(curve(
        reefscout::survey::policy::parse_policy("p", "ec:running-novel")
            .unwrap()
            .id,
        1.0,
    ));
    // The lawnmower and each of the five signals once, with the Running buffer.
    let shown = paper_set(&all);
    let names: Vec<String> = shown.iter().map(|c| c.policy.to_string()).collect();
    assert_eq!(
        names,
        [
            "lawnmower",
            "target:running",
            "ec:running",
            "target+ec:running",
            "segmentation",
            "segmentation+target:running"
        ]
    );
    // One panel per site and species, `cols` to a row.
    let dir = crate::common::tempdir();
    let runs: Vec<RunCurves> = (0..4)
        .map(|i| RunCurves {
            title: format!("panel {i}"),
            curves: all.clone(),
        })
        .collect();
    let path = dir.path().join("grid.png");
    write_reward_grid(&path, &runs, 2).unwrap();
    let one = image::open(&path).unwrap();
    write_reward_grid(&path, &runs[..1], 1).unwrap();
    let single = image::open(&path).unwrap();
    assert_eq!(
        (one.width(), one.height()),
        (2 * single.width(), 2 * single.height())
    );
    assert!(write_fixed_vs_running(&path, &runs, 2).unwrap());
    let lawnmower_only = [RunCurves {
        title: "none".into(),
        curves: vec![all[0].clone()],
    }];
    let none = dir.path().join("none.png");
    assert!(!write_fixed_vs_running(&none, &lawnmower_only, 1).unwrap());
    assert!(!none.exists());
}
