//! `lookahead`: a non-myopic planner on greedy's signals, for the paper's stated limit that
//! "the greedy policy also cannot cross large featureless gaps between reef patches".
//!
//! It keeps a **belief map** over cells. Each observation's sub-block values are averaged
//! into the cells they cover (a cell seen from several images holds the mean of what was
//! seen). The belief of a cell that has not been seen is a kernel regression of the seen
//! cells' means with a prior of 0:
//!
//! `belief(u) = Σ_o w(u, o)·m(o) / (κ + Σ_o w(u, o))`, over seen cells `o` with
//! Chebyshev distance ≤ R from `u`, `w(u, o) = exp(−|u − o|² / (2ℓ²))` (Euclidean distance
//! in cells), and `κ` the prior's weight (pseudo-observations of value 0).
//!
//! Every step it searches every path of H moves from the vehicle and scores it by the
//! discounted belief of the unvisited cells along it (`Σ_k γ^(k−1)·belief(c_k)`, each cell
//! counted once; visited cells are worth 0), then takes the best path's first move. Where
//! the belief within H of the vehicle is flat (below `flat` times the largest value seen so
//! far), it commits to a **frontier goal** instead: the unvisited cell with the best
//! `(belief + explore·scale·unseen share of its window) / distance`, and steps straight to
//! it. That is how it crosses a featureless gap: it heads for the nearest large unseen
//! region instead of wandering at random.
//!
//! It reads only [`PlanInput`] (what the vehicle saw), so it runs on the vehicle too; the
//! RNG only breaks exact ties, so a trial is deterministic given its RNG.

use super::{PlanInput, Planner, PlannerKind, BLOCKS, SPLIT};
use crate::site::{Cell, Grid};
use crate::survey::policy::StuckRule;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The `lookahead` planner kind and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Lookahead {
    /// H, the moves per planned path (default 4; 1..=6: the search visits 8^H paths).
    pub horizon: usize,
    /// γ, the discount per move along a path (default 0.8; in (0, 1]).
    pub discount: f64,
    /// ℓ, the belief kernel's length scale in cells (default 1.5).
    pub length_scale: f64,
    /// R, the kernel's support: Chebyshev distance in cells (default 3).
    pub radius: usize,
    /// κ, the weight of the prior value 0 in the kernel regression (default 1).
    pub prior_weight: f64,
    /// The belief within H is flat below this share of the largest value seen (default
    /// 0.2, tuned on `patchy` at 20 trials: 0.05 reached gaps later; see docs/studies.md).
    pub flat: f64,
    /// Weight of a frontier cell's unseen share, in units of the largest value seen
    /// (default 1).
    pub explore: f64,
    /// Half-side in cells of the window whose unseen share a frontier cell scores (default
    /// 2: a 5×5 window, about two footprints).
    pub window: usize,
}

impl Default for Lookahead {
    fn default() -> Self {
        Self {
            horizon: 4,
            discount: 0.8,
            length_scale: 1.5,
            radius: 3,
            prior_weight: 1.0,
            flat: 0.2,
            explore: 1.0,
            window: 2,
        }
    }
}

impl Lookahead {
    /// Checks the parameters' ranges; the message names the parameter.
    pub fn validate(&self) -> crate::Result<()> {
        use crate::Error;
        if !(1..=6).contains(&self.horizon) {
            return Err(Error::config(
                "lookahead horizon",
                self.horizon,
                "must be in 1..=6",
            ));
        }
        if !(self.discount > 0.0 && self.discount <= 1.0) {
            return Err(Error::config(
                "lookahead discount",
                self.discount,
                "must be in (0, 1]",
            ));
        }
        for (name, v) in [
            ("lookahead length_scale", self.length_scale),
            ("lookahead prior_weight", self.prior_weight),
            ("lookahead flat", self.flat),
            ("lookahead explore", self.explore),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::config(name, v, "must be a finite number ≥ 0"));
            }
        }
        if self.length_scale <= 0.0 {
            return Err(Error::config(
                "lookahead length_scale",
                self.length_scale,
                "must be > 0",
            ));
        }
        Ok(())
    }
}

impl PlannerKind for Lookahead {
    fn name(&self) -> &'static str {
        "lookahead"
    }
    /// `stuck` is not used: where greedy would be stuck, lookahead heads for its frontier
    /// goal, or for the nearest unvisited cell once nothing is unseen.
    fn build(&self, grid: &Grid, _stuck: StuckRule) -> Box<dyn Planner> {
        Box::new(LookaheadPlanner::new(*grid, self.clone()))
    }
    /// The belief's four per-cell maps, the kernel, and a step's summed-area table.
    fn state_bytes(&self, grid: &Grid) -> u128 {
        let cells = grid.cells() as u128;
        let side = 2 * self.radius as u128 + 1;
        let table = (grid.rows as u128 + 1) * (grid.cols as u128 + 1);
        cells * (8 + 4 + 8 + 8) + side * side * 8 + table * 4
    }
}

/// One trial's lookahead planner: its belief map and its frontier goal.
#[derive(Debug, Clone)]
pub struct LookaheadPlanner {
    grid: Grid,
    params: Lookahead,
    /// Kernel weights by offset, `(2R + 1)²`, row-major from (−R, −R).
    kernel: Vec<f64>,
    /// Per cell: the sum and number of sub-block values seen of it.
    sum: Vec<f64>,
    count: Vec<u32>,
    /// Per cell: `Σ w·m` and `Σ w` over the seen cells within R (itself excluded).
    num: Vec<f64>,
    den: Vec<f64>,
    /// The largest cell mean seen so far (the scale of "flat" and of exploration).
    top: f64,
    goal: Option<Cell>,
}

impl LookaheadPlanner {
    pub fn new(grid: Grid, params: Lookahead) -> Self {
        let r = params.radius as isize;
        let two_l2 = 2.0 * params.length_scale * params.length_scale;
        let kernel = (-r..=r)
            .flat_map(|dr| (-r..=r).map(move |dc| (dr, dc)))
            .map(|(dr, dc)| (-((dr * dr + dc * dc) as f64) / two_l2).exp())
            .collect();
        let n = grid.cells();
        Self {
            grid,
            params,
            kernel,
            sum: vec![0.0; n],
            count: vec![0; n],
            num: vec![0.0; n],
            den: vec![0.0; n],
            top: 0.0,
            goal: None,
        }
    }

    /// The belief of a cell: its mean if seen, else the kernel regression of the seen cells
    /// around it.
    pub fn belief(&self, cell: Cell) -> f64 {
        let i = self.grid.index(cell);
        if self.count[i] > 0 {
            self.sum[i] / self.count[i] as f64
        } else {
            self.num[i] / (self.params.prior_weight + self.den[i])
        }
    }

    /// The frontier goal the planner is heading for, if the belief near it was flat.
    pub fn goal(&self) -> Option<Cell> {
        self.goal
    }

    /// Folds one image's sub-block values into the belief map.
    pub fn observe(&mut self, here: Cell, values: &[f64; BLOCKS]) {
        for (b, &v) in values.iter().enumerate() {
            let (dr, dc) = ((b / SPLIT) as isize - 1, (b % SPLIT) as isize - 1);
            let Some(c) = self.grid.offset(here, dr, dc) else {
                continue;
            };
            let i = self.grid.index(c);
            let old = (self.count[i] > 0).then(|| self.sum[i] / self.count[i] as f64);
            self.sum[i] += v;
            self.count[i] += 1;
            let new = self.sum[i] / self.count[i] as f64;
            self.top = self.top.max(new);
            self.spread(c, old, new);
        }
    }

    /// Moves seen cell `c`'s contribution to its neighbours' regression from `old` to `new`.
    fn spread(&mut self, c: Cell, old: Option<f64>, new: f64) {
        let r = self.params.radius as isize;
        let side = 2 * self.params.radius + 1;
        for dr in -r..=r {
            for dc in -r..=r {
                if (dr, dc) == (0, 0) {
                    continue;
                }
                let Some(u) = self.grid.offset(c, dr, dc) else {
                    continue;
                };
                let w = self.kernel[(dr + r) as usize * side + (dc + r) as usize];
                let j = self.grid.index(u);
                match old {
                    Some(m) => self.num[j] += w * (new - m),
                    None => {
                        self.num[j] += w * new;
                        self.den[j] += w;
                    }
                }
            }
        }
    }

    /// A cell's worth to a path: its belief if unvisited, else 0.
    fn worth(&self, cell: Cell, visited: &[bool]) -> f64 {
        if visited[self.grid.index(cell)] {
            0.0
        } else {
            self.belief(cell)
        }
    }

    /// The best discounted path value per first move (in `grid.neighbours` order).
    fn plan(&self, here: Cell, visited: &[bool]) -> Vec<(Cell, f64)> {
        let h = self.params.horizon;
        let g = self.params.discount;
        // The largest worth within H bounds what any remaining move can add.
        let hr = h as isize;
        let mut vmax = 0.0f64;
        for dr in -hr..=hr {
            for dc in -hr..=hr {
                if let Some(c) = self.grid.offset(here, dr, dc) {
                    vmax = vmax.max(self.worth(c, visited));
                }
            }
        }
        // tail[k]: Σ of the discounts of moves k..h (0-based), times vmax.
        let mut tail = vec![0.0; h + 1];
        for k in (0..h).rev() {
            tail[k] = tail[k + 1] + g.powi(k as i32) * vmax;
        }
        let mut path = Vec::with_capacity(h);
        self.grid
            .neighbours(here)
            .map(|(first, _, _)| {
                path.clear();
                path.push(first);
                let v0 = self.worth(first, visited);
                let mut best = v0;
                self.search(&mut path, v0, &tail, visited, &mut best);
                (first, best)
            })
            .collect()
    }

    /// Depth-first search over the rest of a path, with a bound from `tail`.
    fn search(
        &self,
        path: &mut Vec<Cell>,
        value: f64,
        tail: &[f64],
        visited: &[bool],
        best: &mut f64,
    ) {
        let k = path.len();
        if value > *best {
            *best = value;
        }
        if k == tail.len() - 1 || value + tail[k] <= *best {
            return;
        }
        let last = path[k - 1];
        let d = self.params.discount.powi(k as i32);
        let next: Vec<Cell> = self.grid.neighbours(last).map(|(n, _, _)| n).collect();
        for n in next {
            let fresh = !path.contains(&n);
            let v = if fresh { self.worth(n, visited) } else { 0.0 };
            path.push(n);
            self.search(path, value + d * v, tail, visited, best);
            path.pop();
        }
    }

    /// The unvisited cell with the best frontier score, ties at random; `None` when no
    /// unvisited cell is left or none scores above 0.
    fn frontier(&self, here: Cell, visited: &[bool], rng: &mut ChaCha8Rng) -> Option<Cell> {
        let (rows, cols) = (self.grid.rows, self.grid.cols);
        // Summed-area table of unseen cells.
        let mut sat = vec![0u32; (rows + 1) * (cols + 1)];
        for r in 0..rows {
            for c in 0..cols {
                let unseen = (self.count[r * cols + c] == 0) as u32;
                sat[(r + 1) * (cols + 1) + c + 1] =
                    unseen + sat[r * (cols + 1) + c + 1] + sat[(r + 1) * (cols + 1) + c]
                        - sat[r * (cols + 1) + c];
            }
        }
        let w = self.params.window;
        let scale = self.top.max(1.0);
        let mut best = 0.0f64;
        let mut ties: Vec<Cell> = Vec::new();
        for (i, &done) in visited.iter().enumerate() {
            let f = self.grid.cell(i);
            if done || f == here {
                continue;
            }
            let (r0, r1) = (f.row.saturating_sub(w), (f.row + w + 1).min(rows));
            let (c0, c1) = (f.col.saturating_sub(w), (f.col + w + 1).min(cols));
            let at = |r: usize, c: usize| sat[r * (cols + 1) + c] as f64;
            let unseen = at(r1, c1) - at(r0, c1) - at(r1, c0) + at(r0, c0);
            let share = unseen / ((r1 - r0) * (c1 - c0)) as f64;
            let d = chebyshev(here, f) as f64;
            let score = (self.belief(f) + self.params.explore * scale * share) / d;
            if score > best {
                best = score;
                ties.clear();
                ties.push(f);
            } else if score == best && score > 0.0 {
                ties.push(f);
            }
        }
        (!ties.is_empty()).then(|| ties[rng.random_range(0..ties.len())])
    }

    /// One move toward `goal`: a neighbour that brings it closest, unvisited ones first,
    /// ties at random.
    fn step_toward(&self, here: Cell, goal: Cell, visited: &[bool], rng: &mut ChaCha8Rng) -> Cell {
        let mut best = usize::MAX;
        let mut ties: Vec<(Cell, bool)> = Vec::with_capacity(8);
        for (n, _, _) in self.grid.neighbours(here) {
            let d = chebyshev(n, goal);
            if d < best {
                best = d;
                ties.clear();
            }
            if d == best {
                ties.push((n, visited[self.grid.index(n)]));
            }
        }
        let fresh: Vec<Cell> = ties.iter().filter(|t| !t.1).map(|t| t.0).collect();
        let pool: Vec<Cell> = if fresh.is_empty() {
            ties.iter().map(|t| t.0).collect()
        } else {
            fresh
        };
        pool[rng.random_range(0..pool.len())]
    }

    /// With no frontier left: one move toward the nearest unvisited cell, or a random move
    /// once every cell is visited.
    fn fallback(&self, here: Cell, visited: &[bool], rng: &mut ChaCha8Rng) -> Cell {
        super::greedy::step_toward_nearest_unvisited(&self.grid, here, visited).unwrap_or_else(
            || {
                let all: Vec<Cell> = self.grid.neighbours(here).map(|(n, _, _)| n).collect();
                all[rng.random_range(0..all.len())]
            },
        )
    }
}

fn chebyshev(a: Cell, b: Cell) -> usize {
    a.row.abs_diff(b.row).max(a.col.abs_diff(b.col))
}

impl Planner for LookaheadPlanner {
    fn next(&mut self, input: &PlanInput<'_>, rng: &mut ChaCha8Rng) -> Cell {
        let here = input.here;
        self.observe(here, input.values);
        if self.grid.neighbours(here).next().is_none() {
            return here; // a 1×1 grid
        }
        let plans = self.plan(here, input.visited);
        let top = plans.iter().map(|p| p.1).fold(0.0f64, f64::max);
        let flat = top <= self.params.flat * self.top.max(1.0) || top <= 0.0;
        if !flat {
            self.goal = None;
            let ties: Vec<Cell> = plans
                .iter()
                .filter(|p| p.1 >= top - 1e-12 * top.abs())
                .map(|p| p.0)
                .collect();
            return ties[rng.random_range(0..ties.len())];
        }
        let keep = self
            .goal
            .filter(|g| *g != here && !input.visited[self.grid.index(*g)]);
        self.goal = keep.or_else(|| self.frontier(here, input.visited, rng));
        match self.goal {
            Some(g) => self.step_toward(here, g, input.visited, rng),
            None => self.fallback(here, input.visited, rng),
        }
    }
}
