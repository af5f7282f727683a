//! The AMX scoring engine: the patches × exemplarsᵀ GEMM in bf16 on the CPU's matrix units
//! (oneDNN's `dnnl_gemm_bf16bf16f32`, loaded at run time), fused with the per-class max,
//! threshold, argmax and counts, with decisions that stay exactly the f64 reference's.
//!
//! The store is normalised and rounded to bf16 once (cached by [`PatchStore::id`]), each
//! exemplar set once (cached in the set). Every score carries the proven per-row error
//! bound of [`bf16`]; a patch whose bf16 scores could decide differently within it is
//! re-scored in f32 as the fp32 engine does, and re-decided in f64 where the f32 scores are
//! within the f32 epsilon ([`super::decide`](mod@super::decide)). `class_maxima` re-scores in f32 each row's
//! exemplars that can be its class's max (bf16 dot within twice the bound of the best), so
//! its values are f32-accurate and callers (the simulator's pair cache) decide within the
//! f32 epsilon, not the much wider bf16 band. Work is split into (image, row chunk) rayon
//! tasks, each one single-threaded oneDNN call, like the fp32 engine.

pub mod bf16;
pub mod dnnl;

use super::decide::{image_score, redecide_patches, set_decision};
use super::gemm::gemm_nt as sgemm_nt;
use super::{
    decide, validate_job_dims, BackendKind, ExemplarSet, ImageScore, Job, ScoreEngine, ScoreParams,
};
use crate::store::PatchStore;
use crate::{Error, Result};
use bf16::{decide_banded, pair_bound, Bf16Rows};
use dnnl::Dnnl;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Set to 1 to force the fp32 CPU engine for `--backend cpu`.
pub const NO_AMX_ENV: &str = "REEFSCOUT_NO_AMX";

/// Patch rows per task.
pub const DEFAULT_CHUNK_ROWS: usize = 1024;

/// Stores kept converted at once.
const CACHED_STORES: usize = 2;

/// Whether this CPU and kernel let this process use AMX bf16 tiles: CPUID leaf 7 reports
/// AMX-TILE and AMX-BF16, and `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`
/// succeeds. `Err` says why not, in a few words.
pub fn amx_usable() -> std::result::Result<(), String> {
    #[cfg(target_arch = "x86_64")]
    {
        let max_leaf = std::arch::x86_64::__cpuid(0).eax;
        if max_leaf < 7 {
            return Err("the CPU has no AMX (CPUID leaf 7 missing)".into());
        }
        let l7 = std::arch::x86_64::__cpuid_count(7, 0);
        let (amx_bf16, amx_tile) = (l7.edx >> 22 & 1 == 1, l7.edx >> 24 & 1 == 1);
        if !(amx_bf16 && amx_tile) {
            return Err("the CPU has no AMX bf16".into());
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: arch_prctl with ARCH_REQ_XCOMP_PERM only asks the kernel for permission.
        let rc = unsafe {
            libc::syscall(
                libc::SYS_arch_prctl,
                ARCH_REQ_XCOMP_PERM,
                XFEATURE_XTILEDATA,
            )
        };
        if rc != 0 {
            return Err(format!(
                "the kernel refused the AMX tile state (arch_prctl: {})",
                std::io::Error::last_os_error()
            ));
        }
        Ok(())
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Err("AMX needs an x86_64 CPU".into())
    }
}

/// Counters of how decisions were made, for reports and tests.
#[derive(Debug, Default)]
pub struct AmxStats {
    /// Patches decided.
    pub patches: AtomicU64,
    /// Patches inside the bf16 band, re-scored in f32.
    pub banded: AtomicU64,
    /// Of those, patches re-decided in f64.
    pub exact: AtomicU64,
}

/// The AMX bf16 backend.
pub struct AmxEngine {
    dnnl: &'static Dnnl,
    /// Patch rows per task (default [`DEFAULT_CHUNK_ROWS`]).
    pub chunk_rows: usize,
    stores: Mutex<Vec<(u64, Arc<Bf16Rows>)>>,
    stats: AmxStats,
}

impl std::fmt::Debug for AmxEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AmxEngine")
            .field("dnnl", &self.dnnl)
            .finish()
    }
}

/// A job's classes in bf16: `[n, dim]` rows, column ranges and `(R_c, Q_c)` per class.
struct Packed {
    bits: Vec<u16>,
    ranges: Vec<(usize, usize)>,
    norms: Vec<(f64, f64)>,
}

fn pack(classes: &[&ExemplarSet], dim: usize) -> Packed {
    let total: usize = classes.iter().map(|s| s.len()).sum();
    let mut bits = Vec::with_capacity(total * dim);
    let mut ranges = Vec::with_capacity(classes.len());
    let mut norms = Vec::with_capacity(classes.len());
    for set in classes {
        let rows = set.bf16();
        let start = bits.len() / dim;
        bits.extend_from_slice(&rows.bits);
        ranges.push((start, start + set.len()));
        norms.push(rows.class_norms(0, rows.rows()));
    }
    Packed {
        bits,
        ranges,
        norms,
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl AmxEngine {
    /// The engine where AMX is usable and oneDNN loads; `Err` says why not in one line.
    pub fn new() -> Result<Self> {
        amx_usable().map_err(Error::Runtime)?;
        let dnnl = Dnnl::global()?;
        Ok(Self {
            dnnl,
            chunk_rows: DEFAULT_CHUNK_ROWS,
            stores: Mutex::new(Vec::new()),
            stats: AmxStats::default(),
        })
    }

    /// The loaded oneDNN.
    pub fn dnnl(&self) -> &Dnnl {
        self.dnnl
    }

    pub fn stats(&self) -> &AmxStats {
        &self.stats
    }

    /// The store's unit rows in bf16, converted on first use.
    pub fn store_rows(&self, store: &PatchStore) -> Arc<Bf16Rows> {
        let mut cache = self.stores.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, rows)) = cache.iter().find(|(id, _)| *id == store.id()) {
            return rows.clone();
        }
        let dim = store.dim();
        let parts: Vec<Bf16Rows> = (0..store.images())
            .into_par_iter()
            .map(|image| {
                let raw = store.image(image);
                let inv = store.inv_norms(image);
                let mut rows = Bf16Rows {
                    dim,
                    ..Default::default()
                };
                let mut unit = vec![0.0f32; dim];
                for (row, &s) in raw.chunks_exact(dim).zip(inv) {
                    for (u, &v) in unit.iter_mut().zip(row) {
                        *u = (v as f64 * s as f64) as f32;
                    }
                    rows.push_row(&unit);
                }
                rows
            })
            .collect();
        let mut all = Bf16Rows {
            dim,
            ..Default::default()
        };
        for part in parts {
            all.bits.extend_from_slice(&part.bits);
            all.resid.extend_from_slice(&part.resid);
            all.norm.extend_from_slice(&part.norm);
        }
        let all = Arc::new(all);
        if cache.len() >= CACHED_STORES {
            cache.remove(0);
        }
        cache.push((store.id(), all.clone()));
        all
    }

    /// Runs the bf16 GEMM for rows `first..first+rows` of one image and calls
    /// `visit(r, maxima, bounds, dots)` with each row's per-class cosine-max (0 for an
    /// empty class), its error bounds and the row's bf16 dots with every exemplar.
    #[allow(clippy::too_many_arguments)]
    fn row_maxima(
        &self,
        rows_bf16: &Bf16Rows,
        patches: usize,
        image: usize,
        packed: &Packed,
        first: usize,
        rows: usize,
        mut visit: impl FnMut(usize, &[f32], &[f32], &[f32]),
    ) -> Result<()> {
        let dim = rows_bf16.dim;
        let n = packed.bits.len() / dim;
        let base = image * patches + first;
        let a = &rows_bf16.bits[base * dim..(base + rows) * dim];
        self.dnnl.single_threaded_here();
        SCRATCH.with(|cell| {
            let mut tile = cell.borrow_mut();
            tile.clear();
            tile.resize(rows * n, 0.0);
            self.dnnl
                .gemm_nt(a, &packed.bits, rows, n, dim, &mut tile)?;
            let classes = packed.ranges.len();
            let mut per_class = vec![0.0f32; classes];
            let mut bounds = vec![0.0f32; classes];
            for r in 0..rows {
                let dots = &tile[r * n..(r + 1) * n];
                let (rx, nx) = (rows_bf16.resid[base + r], rows_bf16.norm[base + r]);
                for (c, &(lo, hi)) in packed.ranges.iter().enumerate() {
                    if lo == hi {
                        per_class[c] = 0.0;
                        bounds[c] = 0.0;
                    } else {
                        per_class[c] = dots[lo..hi].iter().copied().fold(f32::MIN, f32::max);
                        let (rq, nq) = packed.norms[c];
                        bounds[c] = pair_bound(rx, nx, rq, nq, dim);
                    }
                }
                visit(r, &per_class, &bounds, dots);
            }
            Ok(())
        })
    }

    /// Re-scores the banded patches of one job in f32 as the fp32 engine does, sets the
    /// decisions that f32 settles, and returns those still within the f32 epsilon. Only the
    /// classes that can change a row's outcome are re-scored (see [`relevant_classes`]);
    /// the others enter the f32 decision as −1, below every threshold.
    #[allow(clippy::too_many_arguments)]
    fn refine_f32(
        &self,
        store: &PatchStore,
        job: &Job<'_>,
        params: &ScoreParams,
        banded: &[Banded],
        block_of: &[u32],
        out: &mut ImageScore,
    ) -> Vec<usize> {
        if banded.is_empty() {
            return Vec::new();
        }
        let dim = store.dim();
        let classes = job.classes.len();
        let inv = store.inv_norms(job.image);
        // Per (banded row, class): the f32 score, or −1 where the class cannot matter.
        let mut scores = vec![-1.0f32; banded.len() * classes];
        for (c, set) in job.classes.iter().enumerate() {
            let rows: Vec<usize> = (0..banded.len())
                .filter(|&k| banded[k].relevant & (1u64 << c.min(63)) != 0 || c >= 64)
                .collect();
            if rows.is_empty() {
                continue;
            }
            if set.is_empty() {
                rows.iter().for_each(|&k| scores[k * classes + c] = 0.0);
                continue;
            }
            let mut a = Vec::with_capacity(rows.len() * dim);
            for &k in &rows {
                a.extend_from_slice(store.patch(job.image, banded[k].patch));
            }
            let m = set.len();
            let mut dots = vec![0.0f32; rows.len() * m];
            sgemm_nt(&a, set.unit(), rows.len(), m, dim, &mut dots);
            for (r, &k) in rows.iter().enumerate() {
                let best = dots[r * m..(r + 1) * m]
                    .iter()
                    .copied()
                    .fold(f32::MIN, f32::max);
                scores[k * classes + c] = best * inv[banded[k].patch];
            }
        }
        let mut exact = Vec::new();
        for (k, b) in banded.iter().enumerate() {
            let d = decide(
                &scores[k * classes..(k + 1) * classes],
                &params.sigma,
                params.epsilon,
            );
            if d.near {
                exact.push(b.patch);
            } else {
                set_decision(out, block_of, b.patch, d.class, d.score);
            }
        }
        exact
    }
}

/// The f32 cosine-max of raw row `x` (inverse norm `inv`) against `set`, as the fp32
/// engine computes it (raw dot with the unit exemplar, times `inv`), over only the
/// exemplars whose bf16 dot `dots[j]` lies within `2e` of the best: the others cannot be
/// the max. So the reported score of a decided patch is f32-accurate, not bf16.
fn f32_class_max(x: &[f32], inv: f32, set: &ExemplarSet, dots: &[f32], e: f32) -> f32 {
    let best = dots.iter().copied().fold(f32::MIN, f32::max);
    let mut out = f32::MIN;
    for (j, &v) in dots.iter().enumerate() {
        if v >= best - 2.0 * e {
            out = out.max(dot16(x, &set.unit()[j * set.dim()..(j + 1) * set.dim()]));
        }
    }
    out * inv
}

/// A dot product with 16 accumulators, so it vectorises.
fn dot16(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..16 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f32 = ta.iter().zip(tb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

/// A patch inside the bf16 band, with the classes (bit c for class c; classes past 63 are
/// always re-scored) whose exact score can change its outcome.
#[derive(Debug, Clone, Copy)]
struct Banded {
    patch: usize,
    relevant: u64,
}

/// The classes whose exact score can change a row's outcome, from bf16 scores `s` with
/// bounds `e`: a class surely below its threshold (`s + e < σ`) scores 0 whatever its exact
/// value, and a class surely below the lower bound `L` of some surely-kept class (`s + e <
/// L`, `L = max(s_k − e_k)` over classes with `s_k − e_k > σ_k`) can neither win nor tie.
pub fn relevant_classes(s: &[f32], sigma: &[f32], e: &[f32]) -> u64 {
    let lower = s
        .iter()
        .zip(sigma)
        .zip(e)
        .filter(|((&v, &sig), &ec)| v - ec > sig)
        .map(|((&v, _), &ec)| v - ec)
        .fold(f32::NEG_INFINITY, f32::max);
    let mut mask = 0u64;
    for (c, ((&v, &sig), &ec)) in s.iter().zip(sigma).zip(e).enumerate().take(64) {
        if v + ec >= sig && v + ec >= lower {
            mask |= 1 << c;
        }
    }
    mask
}

impl ScoreEngine for AmxEngine {
    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn describe(&self) -> String {
        format!(
            "cpu ({} threads, amx-bf16, oneDNN {})",
            rayon::current_num_threads(),
            self.dnnl.version_string()
        )
    }

    fn score_checked(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Result<Vec<ImageScore>> {
        let p = store.patches();
        let chunk = self.chunk_rows.max(1);
        let dim = store.dim();
        let rows = self.store_rows(store);
        jobs.par_iter()
            .map(|job| {
                let packed = pack(&job.classes, dim);
                let mut class = vec![0u8; p];
                let mut score = vec![0.0f32; p];
                let banded: Vec<Vec<Banded>> = class
                    .par_chunks_mut(chunk)
                    .zip(score.par_chunks_mut(chunk))
                    .enumerate()
                    .map(|(i, (cls, sc))| {
                        let first = i * chunk;
                        let mut near = Vec::new();
                        self.row_maxima(
                            &rows,
                            p,
                            job.image,
                            &packed,
                            first,
                            cls.len(),
                            |r, s, e, dots| {
                                let d = decide_banded(s, &params.sigma, e);
                                cls[r] = d.class;
                                sc[r] = d.score;
                                if d.class > 0 && !d.near {
                                    let c = d.class as usize - 1;
                                    sc[r] = f32_class_max(
                                        store.patch(job.image, first + r),
                                        store.inv_norms(job.image)[first + r],
                                        job.classes[c],
                                        &dots[packed.ranges[c].0..packed.ranges[c].1],
                                        e[c],
                                    );
                                }
                                if d.near {
                                    near.push(Banded {
                                        patch: first + r,
                                        relevant: relevant_classes(s, &params.sigma, e),
                                    });
                                }
                            },
                        )?;
                        Ok(near)
                    })
                    .collect::<Result<_>>()?;
                let banded = banded.concat();
                let mut out = image_score(class, score, block_of, job.classes.len(), params.split);
                let exact = self.refine_f32(store, job, params, &banded, block_of, &mut out);
                redecide_patches(store, job, &params.sigma, block_of, &exact, &mut out);
                out.redecided = banded.len() as u32;
                self.stats.patches.fetch_add(p as u64, Ordering::Relaxed);
                self.stats
                    .banded
                    .fetch_add(banded.len() as u64, Ordering::Relaxed);
                self.stats
                    .exact
                    .fetch_add(exact.len() as u64, Ordering::Relaxed);
                Ok(out)
            })
            .collect()
    }

    fn class_maxima(&self, store: &PatchStore, jobs: &[Job<'_>]) -> Result<Vec<Vec<f32>>> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        validate_job_dims(store, jobs)?;
        let p = store.patches();
        let chunk = self.chunk_rows.max(1);
        let dim = store.dim();
        let rows = self.store_rows(store);
        jobs.par_iter()
            .map(|job| {
                let classes = job.classes.len();
                let packed = pack(&job.classes, dim);
                let mut by_patch = vec![0.0f32; p * classes];
                by_patch
                    .par_chunks_mut(chunk * classes.max(1))
                    .enumerate()
                    .try_for_each(|(i, out)| {
                        let n_rows = out.len() / classes.max(1);
                        let first = i * chunk;
                        let inv = store.inv_norms(job.image);
                        self.row_maxima(
                            &rows,
                            p,
                            job.image,
                            &packed,
                            first,
                            n_rows,
                            |r, _, e, dots| {
                                // f32-accurate, so callers decide within the f32 epsilon.
                                let x = store.patch(job.image, first + r);
                                let row = &mut out[r * classes..(r + 1) * classes];
                                for (c, o) in row.iter_mut().enumerate() {
                                    let (lo, hi) = packed.ranges[c];
                                    *o = if lo == hi {
                                        0.0
                                    } else {
                                        let set = job.classes[c];
                                        let v = f32_class_max(
                                            x,
                                            inv[first + r],
                                            set,
                                            &dots[lo..hi],
                                            e[c],
                                        );
                                        v.max(0.0)
                                    };
                                }
                            },
                        )
                    })?;
                let mut by_class = vec![0.0f32; p * classes];
                for q in 0..p {
                    for c in 0..classes {
                        by_class[c * p + q] = by_patch[q * classes + c];
                    }
                }
                Ok(by_class)
            })
            .collect()
    }
}
