//! `gp-ucb`: the information-driven baseline the paper asks for ("stronger baselines such
//! as information-driven planners would better contextualize the benefit of the context
//! model").
//!
//! A Gaussian process over cell coordinates (row, col in cells) with a zero prior mean and
//! an RBF kernel `k(a, b) = s²·exp(−|a − b|² / (2ℓ²))`, fitted to the signal's values per
//! sub-block (target counts for `gp-ucb:target`, target plus context counts for
//! `gp-ucb:target+ec`). A cell seen from several images is one training point whose value
//! is the mean of what was seen, with noise variance `σ²·s²` (`σ²` is [`GpUcb::noise`]).
//! The length scale and noise are documented defaults, not fitted. The posterior mean does
//! not depend on `s`; the posterior standard deviation is `s` times that of the unit-amplitude
//! GP, with `s = max(1, RMS of the training values)`, so no refit is needed when `s` moves.
//!
//! Each step it moves toward the unvisited cell within H moves (Chebyshev) with the best
//! `μ + β·σ − travel·s·(d − 1)`, `d` being the moves to get there.
//!
//! Updates are incremental: the cells newly seen in an image extend the Cholesky factor of
//! `K + σ²I` by a block of rows (one forward and one backward pass over the factor, O(n²)
//! for n training cells), and the posterior variance of every cell is kept and downdated
//! by their rank-|J| term, computed through the separable kernel in O(cells·(rows + cols));
//! a value that changes for a cell already seen only changes `y`, so the mean's weights are
//! two triangular solves (O(n²)). There is never a full refit.

use super::{PlanInput, Planner, PlannerKind, BLOCKS, SPLIT};
use crate::site::{Cell, Grid};
use crate::survey::planner::greedy::step_toward_nearest_unvisited;
use crate::survey::policy::StuckRule;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The `gp-ucb` planner kind and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct GpUcb {
    /// H, how many moves away a candidate cell may be (default 3; 1..=10).
    pub horizon: usize,
    /// ℓ, the RBF length scale in cells (default 2: about two thirds of a footprint).
    pub length_scale: f64,
    /// σ², the noise variance as a share of the signal variance s² (default 0.1).
    pub noise: f64,
    /// β, the weight of the posterior standard deviation (default 2).
    pub beta: f64,
    /// The cost of each move beyond the first, in units of s (default 0.1).
    pub travel: f64,
}

impl Default for GpUcb {
    fn default() -> Self {
        Self {
            horizon: 3,
            length_scale: 2.0,
            noise: 0.1,
            beta: 2.0,
            travel: 0.1,
        }
    }
}

impl GpUcb {
    /// Checks the parameters' ranges; the message names the parameter.
    pub fn validate(&self) -> crate::Result<()> {
        use crate::Error;
        if !(1..=10).contains(&self.horizon) {
            return Err(Error::config(
                "gp-ucb horizon",
                self.horizon,
                "must be in 1..=10",
            ));
        }
        for (name, v, min) in [
            ("gp-ucb length_scale", self.length_scale, 1e-3),
            ("gp-ucb noise", self.noise, 1e-6),
            ("gp-ucb beta", self.beta, 0.0),
            ("gp-ucb travel", self.travel, 0.0),
        ] {
            if !(v.is_finite() && v >= min) {
                return Err(Error::config(
                    name,
                    v,
                    format!("must be a finite number ≥ {min}"),
                ));
            }
        }
        Ok(())
    }
}

impl PlannerKind for GpUcb {
    fn name(&self) -> &'static str {
        "gp-ucb"
    }
    /// `stuck` applies when every cell within H moves is visited (boxed in, as for greedy).
    fn build(&self, grid: &Grid, stuck: StuckRule) -> Box<dyn Planner> {
        Box::new(GpUcbPlanner::new(*grid, self.clone(), stuck))
    }
    /// At most one training point per cell: the packed Cholesky factor of n = cells points,
    /// the per-cell slots and variances, the per-point sums, and an update's block of new
    /// rows.
    fn state_bytes(&self, grid: &Grid) -> u128 {
        let n = grid.cells() as u128;
        let factor = n * (n + 1) / 2 * 8;
        let per_cell = std::mem::size_of::<Option<usize>>() as u128 + 8;
        let per_point = std::mem::size_of::<Cell>() as u128 + 8 + 4;
        let update = 2 * BLOCKS as u128 * n * 8;
        factor + n * (per_cell + per_point) + update + (grid.rows + grid.cols) as u128 * 8
    }
}

/// One trial's GP-UCB planner: the training cells, the Cholesky factor and the variances.
#[derive(Debug, Clone)]
pub struct GpUcbPlanner {
    grid: Grid,
    params: GpUcb,
    stuck: StuckRule,
    /// Unit-amplitude kernel by row and column offset: `k = kr[|Δrow|]·kc[|Δcol|]`.
    kr: Vec<f64>,
    kc: Vec<f64>,
    /// Per cell, its index among the training points.
    slot: Vec<Option<usize>>,
    /// The training cells, in the order they were first seen.
    points: Vec<Cell>,
    /// Per training point, the sum and number of values seen.
    sum: Vec<f64>,
    count: Vec<u32>,
    /// Lower Cholesky factor of `K + σ²I`, packed by rows (row i holds i + 1 entries).
    chol: Vec<f64>,
    /// Per cell, the unit-amplitude posterior variance of the latent value.
    var: Vec<f64>,
}

impl GpUcbPlanner {
    pub fn new(grid: Grid, params: GpUcb, stuck: StuckRule) -> Self {
        let two_l2 = 2.0 * params.length_scale * params.length_scale;
        let k1 = |d: usize| (-((d * d) as f64) / two_l2).exp();
        Self {
            kr: (0..grid.rows).map(k1).collect(),
            kc: (0..grid.cols).map(k1).collect(),
            slot: vec![None; grid.cells()],
            points: Vec::new(),
            sum: Vec::new(),
            count: Vec::new(),
            chol: Vec::new(),
            var: vec![1.0; grid.cells()],
            grid,
            params,
            stuck,
        }
    }

    fn k(&self, a: Cell, b: Cell) -> f64 {
        self.kr[a.row.abs_diff(b.row)] * self.kc[a.col.abs_diff(b.col)]
    }

    /// Solves `L v = b` in place for several right-hand sides, in one pass over `L`.
    fn forward_many(&self, bs: &mut [Vec<f64>]) {
        let n = bs.first().map_or(0, |b| b.len());
        for i in 0..n {
            let row = &self.chol[i * (i + 1) / 2..(i + 1) * (i + 2) / 2];
            for b in bs.iter_mut() {
                let dot: f64 = row[..i].iter().zip(&b[..i]).map(|(l, v)| l * v).sum();
                b[i] = (b[i] - dot) / row[i];
            }
        }
    }

    /// Solves `Lᵀ x = v` in place for several right-hand sides, in one pass over `L`.
    fn backward_many(&self, vs: &mut [Vec<f64>]) {
        let n = vs.first().map_or(0, |v| v.len());
        for i in (0..n).rev() {
            let row = &self.chol[i * (i + 1) / 2..(i + 1) * (i + 2) / 2];
            for v in vs.iter_mut() {
                v[i] /= row[i];
                let xi = v[i];
                for (vk, l) in v[..i].iter_mut().zip(&row[..i]) {
                    *vk -= l * xi;
                }
            }
        }
    }

    /// Solves `L v = b` in place.
    fn forward(&self, b: &mut [f64]) {
        for i in 0..b.len() {
            let row = &self.chol[i * (i + 1) / 2..(i + 1) * (i + 2) / 2];
            let dot: f64 = row[..i].iter().zip(&b[..i]).map(|(l, v)| l * v).sum();
            b[i] = (b[i] - dot) / row[i];
        }
    }

    /// Solves `Lᵀ x = v` in place.
    fn backward(&self, v: &mut [f64]) {
        for i in (0..v.len()).rev() {
            let row = &self.chol[i * (i + 1) / 2..(i + 1) * (i + 2) / 2];
            v[i] /= row[i];
            let xi = v[i];
            for (vk, l) in v[..i].iter_mut().zip(&row[..i]) {
                *vk -= l * xi;
            }
        }
    }

    /// Adds the newly seen cells of one image as training points: a block extension of the
    /// Cholesky factor, `[[L, 0], [Vᵀ, C]]` with `V = L⁻¹·K(X, J)` and `C = chol(K(J, J) +
    /// σ²I − VᵀV)`, and the rank-|J| downdate of every cell's variance by the posterior
    /// covariance before J, `K_n(x, J) = k(x, J) − k(x, X)·W` with `W = L⁻ᵀV`.
    fn add_points(&mut self, new: &[(Cell, f64)]) {
        let (n, p) = (self.points.len(), new.len());
        if p == 0 {
            return;
        }
        let mut v: Vec<Vec<f64>> = new
            .iter()
            .map(|&(c, _)| self.points.iter().map(|&q| self.k(q, c)).collect())
            .collect();
        self.forward_many(&mut v);
        let mut w = v.clone();
        self.backward_many(&mut w);
        // S = K(J, J) + σ²I − VᵀV and its Cholesky factor C (p × p, dense).
        let mut c = vec![vec![0.0; p]; p];
        for a in 0..p {
            for b in 0..=a {
                let dot: f64 = v[a].iter().zip(&v[b]).map(|(x, y)| x * y).sum();
                let noise = if a == b { self.params.noise } else { 0.0 };
                let mut s = self.k(new[a].0, new[b].0) + noise - dot;
                s -= (0..b).map(|k| c[a][k] * c[b][k]).sum::<f64>();
                c[a][b] = if a == b { s.sqrt() } else { s / c[b][b] };
            }
        }
        // K_n(·, J) on the whole grid; k(x, X)·W by the separable kernel, as Kr·M·Kc.
        let (rows, cols) = (self.grid.rows, self.grid.cols);
        let kn: Vec<Vec<f64>> = (0..p)
            .map(|a| {
                let mut m = vec![0.0; rows * cols];
                for (q, wq) in self.points.iter().zip(&w[a]) {
                    m[q.row * cols + q.col] = *wq;
                }
                let smooth = self.separable(&m);
                (0..rows * cols)
                    .map(|i| self.k(self.grid.cell(i), new[a].0) - smooth[i])
                    .collect()
            })
            .collect();
        let mut z = vec![0.0; p];
        for (i, var) in self.var.iter_mut().enumerate() {
            // z = C⁻¹·K_n(J, x); the variance drops by |z|².
            for a in 0..p {
                let s: f64 = (0..a).map(|k| c[a][k] * z[k]).sum();
                z[a] = (kn[a][i] - s) / c[a][a];
            }
            *var -= z.iter().map(|x| x * x).sum::<f64>();
        }
        for (a, &(cell, value)) in new.iter().enumerate() {
            self.chol.extend_from_slice(&v[a]);
            self.chol.extend_from_slice(&c[a][..=a]);
            self.slot[self.grid.index(cell)] = Some(n + a);
            self.points.push(cell);
            self.sum.push(value);
            self.count.push(1);
        }
    }

    /// `Σ_{r', c'} kr[|r − r'|]·kc[|c − c'|]·m[r'][c']` for every cell: the unit kernel
    /// applied to a grid of weights, in O(rows·cols·(rows + cols)).
    fn separable(&self, m: &[f64]) -> Vec<f64> {
        let (rows, cols) = (self.grid.rows, self.grid.cols);
        let mut t = vec![0.0; rows * cols];
        for r in 0..rows {
            let src = &m[r * cols..(r + 1) * cols];
            if src.iter().all(|x| *x == 0.0) {
                continue;
            }
            for (c, out) in t[r * cols..(r + 1) * cols].iter_mut().enumerate() {
                *out = src
                    .iter()
                    .enumerate()
                    .map(|(c2, x)| self.kc[c.abs_diff(c2)] * x)
                    .sum();
            }
        }
        let mut out = vec![0.0; rows * cols];
        for r in 0..rows {
            for r2 in 0..rows {
                let k = self.kr[r.abs_diff(r2)];
                let src = &t[r2 * cols..(r2 + 1) * cols];
                let dst = &mut out[r * cols..(r + 1) * cols];
                dst.iter_mut().zip(src).for_each(|(d, s)| *d += k * s);
            }
        }
        out
    }

    /// Folds one image's sub-block values into the GP.
    pub fn observe(&mut self, here: Cell, values: &[f64; BLOCKS]) {
        let mut new = Vec::with_capacity(BLOCKS);
        for (b, &v) in values.iter().enumerate() {
            let (dr, dc) = ((b / SPLIT) as isize - 1, (b % SPLIT) as isize - 1);
            let Some(c) = self.grid.offset(here, dr, dc) else {
                continue;
            };
            match self.slot[self.grid.index(c)] {
                Some(i) => {
                    self.sum[i] += v;
                    self.count[i] += 1;
                }
                None => new.push((c, v)),
            }
        }
        self.add_points(&new);
    }

    /// The training values: each seen cell's mean.
    fn targets(&self) -> Vec<f64> {
        self.sum
            .iter()
            .zip(&self.count)
            .map(|(s, &n)| s / n as f64)
            .collect()
    }

    /// `(K + σ²I)⁻¹ y`.
    fn weights(&self) -> Vec<f64> {
        let mut a = self.targets();
        self.forward(&mut a);
        self.backward(&mut a);
        a
    }

    /// s: the signal's scale, `max(1, RMS of the training values)`.
    pub fn scale(&self) -> f64 {
        let y = self.targets();
        if y.is_empty() {
            return 1.0;
        }
        (y.iter().map(|v| v * v).sum::<f64>() / y.len() as f64)
            .sqrt()
            .max(1.0)
    }

    fn mean_with(&self, x: Cell, alpha: &[f64]) -> f64 {
        self.points
            .iter()
            .zip(alpha)
            .map(|(&p, a)| self.k(x, p) * a)
            .sum()
    }

    /// The posterior at a cell: the mean, and the variance of the unit-amplitude GP (times
    /// `scale()²` for the signal's units).
    pub fn posterior(&self, x: Cell) -> (f64, f64) {
        let alpha = self.weights();
        (self.mean_with(x, &alpha), self.var[self.grid.index(x)])
    }

    /// The training cells, in the order they were first seen.
    pub fn points(&self) -> &[Cell] {
        &self.points
    }
}

fn chebyshev(a: Cell, b: Cell) -> usize {
    a.row.abs_diff(b.row).max(a.col.abs_diff(b.col))
}

impl Planner for GpUcbPlanner {
    fn next(&mut self, input: &PlanInput<'_>, rng: &mut ChaCha8Rng) -> Cell {
        let here = input.here;
        self.observe(here, input.values);
        let all: Vec<Cell> = self.grid.neighbours(here).map(|(n, _, _)| n).collect();
        if all.is_empty() {
            return here; // a 1×1 grid
        }
        let alpha = self.weights();
        let s = self.scale();
        let h = self.params.horizon as isize;
        let mut best = f64::NEG_INFINITY;
        let mut ties: Vec<Cell> = Vec::new();
        for dr in -h..=h {
            for dc in -h..=h {
                let Some(x) = self.grid.offset(here, dr, dc) else {
                    continue;
                };
                if x == here || input.visited[self.grid.index(x)] {
                    continue;
                }
                let d = chebyshev(here, x) as f64;
                let sd = self.var[self.grid.index(x)].max(0.0).sqrt();
                let ucb = self.mean_with(x, &alpha) + self.params.beta * s * sd
                    - self.params.travel * s * (d - 1.0);
                if ucb > best {
                    best = ucb;
                    ties.clear();
                    ties.push(x);
                } else if ucb == best {
                    ties.push(x);
                }
            }
        }
        if ties.is_empty() {
            // Boxed in within H: the user's stuck rule, as for greedy.
            return match self.stuck {
                StuckRule::NearestUnvisited => {
                    step_toward_nearest_unvisited(&self.grid, here, input.visited)
                        .unwrap_or_else(|| all[rng.random_range(0..all.len())])
                }
                StuckRule::RandomStep => all[rng.random_range(0..all.len())],
            };
        }
        let goal = ties[rng.random_range(0..ties.len())];
        // One move toward the goal: the neighbours that bring it closest, unvisited first.
        let dist = |n: Cell| chebyshev(n, goal);
        let closest = all.iter().map(|&n| dist(n)).min().unwrap_or(0);
        let near: Vec<Cell> = all
            .iter()
            .copied()
            .filter(|&n| dist(n) == closest)
            .collect();
        let fresh: Vec<Cell> = near
            .iter()
            .copied()
            .filter(|n| !input.visited[self.grid.index(*n)])
            .collect();
        let pool = if fresh.is_empty() { near } else { fresh };
        pool[rng.random_range(0..pool.len())]
    }
}
