//! Scoring (Eq. 4–8): the CPU engine against the naive f64 reference on fresh clustered
//! inputs of several shapes, the tie rule, sub-block boundaries, zero vectors, NaN/Inf and
//! shape refusal, parameter validation, and chunking invariance.
//!
//! Tolerances: a patch whose reference f64 score of some class lies within `NEAR` (1e-6)
//! of its threshold, or whose top two thresholded scores lie within `NEAR`, may take either
//! class; every other patch must take the reference's class exactly. Chosen-class scores of
//! agreeing patches must agree within `SCORE_TOL` (1e-4, far above f32 dot error at d=384).

use crate::common::{normal, rng};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use reefscout::score::cpu::CpuEngine;
use reefscout::score::{
    block_bounds, block_of_patch, cosine_f64, exact_class_scores, reference, ExemplarSet,
    ImageScore, Job, ScoreEngine, ScoreParams,
};
use reefscout::store::{grid_side, PatchStore};

const NEAR: f64 = 1e-6;
const SCORE_TOL: f32 = 1e-4;
/// The cluster id of background patches.
const BACKGROUND: usize = usize::MAX;

fn unit(mut v: Vec<f32>) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter_mut().for_each(|x| *x /= n);
    v
}

/// `v` minus its component along the unit vector `mean`.
fn off_mean(v: Vec<f32>, mean: &[f32]) -> Vec<f32> {
    let d: f32 = v.iter().zip(mean).map(|(a, b)| a * b).sum();
    v.iter().zip(mean).map(|(a, b)| a - d * b).collect()
}

/// Clustered patches: `a·mean + b·prototype[k] + noise`, with `a`, `b` and the noise level
/// drawn per patch, plus a fifth of background patches leaning away from the mean, so
/// cosines against perturbed copies of clustered patches spread from negative to near 1. Returns the store and each patch's cluster, `[images·patches]`.
struct Clustered {
    store: PatchStore,
    cluster: Vec<usize>,
    mean: Vec<f32>,
}

fn clustered(r: &mut ChaCha8Rng, images: usize, side: usize, dim: usize) -> Clustered {
    const CLUSTERS: usize = 4;
    let mean = unit(normal(r, dim));
    // Prototypes and noise are orthogonal to the mean, so background patches stay below
    // every threshold.
    let protos: Vec<Vec<f32>> = (0..CLUSTERS)
        .map(|_| unit(off_mean(normal(r, dim), &mean)))
        .collect();
    let rows = images * side * side;
    let mut data = Vec::with_capacity(rows * dim);
    let mut cluster = Vec::with_capacity(rows);
    let scale = 1.0 / (dim as f32).sqrt();
    for _ in 0..rows {
        let n = off_mean(normal(r, dim), &mean);
        let s = r.random_range(0.2f32..1.5) * scale;
        if r.random_bool(0.2) {
            // Background: leans away from the mean, in no cluster, never copied.
            data.extend((0..dim).map(|i| -mean[i] + 0.2 * s * n[i]));
            cluster.push(BACKGROUND);
            continue;
        }
        let k = r.random_range(0..CLUSTERS);
        let a = r.random_range(0.1f32..0.8);
        let b = r.random_range(0.0f32..1.2);
        data.extend((0..dim).map(|i| a * mean[i] + b * protos[k][i] + s * n[i]));
        cluster.push(k);
    }
    Clustered {
        store: PatchStore::new("clustered test patches", data, images, side * side, dim).unwrap(),
        cluster,
        mean,
    }
}

/// `m` perturbed copies of random patches whose cluster is in `from`; the perturbation is
/// orthogonal to the mean.
fn copies(
    r: &mut ChaCha8Rng,
    c: &Clustered,
    from: &[usize],
    m: usize,
    noise: f32,
    what: &str,
) -> ExemplarSet {
    let dim = c.store.dim();
    let pool: Vec<usize> = (0..c.cluster.len())
        .filter(|&i| from.contains(&c.cluster[i]))
        .collect();
    let scale = noise / (dim as f32).sqrt();
    let mut raw = Vec::with_capacity(m * dim);
    for _ in 0..m {
        let i = pool[r.random_range(0..pool.len())];
        let x = &c.store.data()[i * dim..(i + 1) * dim];
        let n = off_mean(normal(r, dim), &c.mean);
        raw.extend(x.iter().zip(&n).map(|(a, b)| a + scale * b));
    }
    ExemplarSet::new(what, raw, dim).unwrap()
}

/// Whether a reference f64 score vector lies within `NEAR` of a threshold or of a tie.
fn near_boundary(scores: &[f64], sigma: &[f32]) -> bool {
    if scores
        .iter()
        .zip(sigma)
        .any(|(&s, &t)| (s - t as f64).abs() <= NEAR)
    {
        return true;
    }
    let mut t: Vec<f64> = scores
        .iter()
        .zip(sigma)
        .map(|(&s, &g)| if s >= g as f64 { s } else { 0.0 })
        .collect();
    t.sort_by(|a, b| b.total_cmp(a));
    t.len() >= 2 && t[0] > 0.0 && t[0] - t[1] <= NEAR
}

/// Sub-block boundaries computed independently: `round(k·side/split)` in f64.
fn my_bounds(side: usize, split: usize) -> Vec<usize> {
    (0..=split)
        .map(|k| ((k * side) as f64 / split as f64).round() as usize)
        .collect()
}

/// Counts per class and per sub-block from classes, computed independently of the library.
fn my_counts(class: &[u8], side: usize, split: usize, classes: usize) -> (Vec<u32>, Vec<u32>) {
    let b = my_bounds(side, split);
    let band = |i: usize| (0..split).rev().find(|&k| i >= b[k]).unwrap();
    let mut counts = vec![0u32; classes];
    let mut blocks = vec![0u32; split * split * classes];
    for (p, &c) in class.iter().enumerate() {
        if c == 0 {
            continue;
        }
        let blk = band(p / side) * split + band(p % side);
        counts[c as usize - 1] += 1;
        blocks[blk * classes + c as usize - 1] += 1;
    }
    (counts, blocks)
}

struct Shape {
    images: usize,
    side: usize,
    dim: usize,
    m_target: usize,
    m_context: usize,
    split: usize,
}

/// Scores one shape on the CPU and with the reference; returns the class histogram of the
/// reference and the number of near-boundary patches.
fn check_shape(sh: &Shape, seed: u64) -> (Vec<usize>, usize) {
    let mut r = rng(seed);
    let c = clustered(&mut r, sh.images, sh.side, sh.dim);
    // Each image gets its own exemplar sets: target from cluster 0, context from 1 and 2.
    let sets: Vec<(ExemplarSet, ExemplarSet)> = (0..sh.images)
        .map(|_| {
            (
                copies(&mut r, &c, &[0], sh.m_target, 0.6, "target"),
                copies(&mut r, &c, &[1, 2], sh.m_context, 1.0, "context"),
            )
        })
        .collect();
    let jobs: Vec<Job> = sets
        .iter()
        .enumerate()
        .map(|(image, (t, x))| Job {
            image,
            classes: vec![t, x],
        })
        .collect();
    let params = ScoreParams {
        split: sh.split,
        ..ScoreParams::paper(sh.dim)
    };
    let want = reference::score(&c.store, &jobs, &params).unwrap();
    let got = CpuEngine::default()
        .score(&c.store, &jobs, &params)
        .unwrap();
    let what = format!(
        "{} images, side {}, dim {}, m {}+{}, split {}",
        sh.images, sh.side, sh.dim, sh.m_target, sh.m_context, sh.split
    );
    assert_eq!(got.len(), jobs.len(), "{what}: one result per job");
    let mut hist = vec![0usize; 3];
    let mut near = 0;
    for (j, (g, w)) in got.iter().zip(&want).enumerate() {
        let exact = reference::class_scores(&c.store, &jobs[j]);
        let p = sh.side * sh.side;
        assert_eq!(g.class.len(), p, "{what}: class per patch");
        assert_eq!(g.score.len(), p, "{what}: score per patch");
        for i in 0..p {
            hist[w.class[i] as usize] += 1;
            if near_boundary(&exact[i], &params.sigma) {
                near += 1;
                continue;
            }
            assert_eq!(
                g.class[i], w.class[i],
                "{what} job {j} patch {i}: cpu class {} vs reference {} (scores {:?})",
                g.class[i], w.class[i], exact[i]
            );
            assert!(
                (g.score[i] - w.score[i]).abs() <= SCORE_TOL,
                "{what} job {j} patch {i}: score {} vs {}",
                g.score[i],
                w.score[i]
            );
        }
        let (counts, blocks) = my_counts(&g.class, sh.side, sh.split, 2);
        assert_eq!(g.counts, counts, "{what} job {j}: counts from classes");
        assert_eq!(g.block_counts, blocks, "{what} job {j}: block counts");
        assert_eq!(
            g.counts.iter().sum::<u32>(),
            g.class.iter().filter(|&&k| k > 0).count() as u32,
            "{what} job {j}: counts add up to the classed patches"
        );
    }
    (hist, near)
}

#[test]
fn cpu_equals_f64_reference_on_clustered_inputs() {
    let shapes = [
        Shape {
            images: 3,
            side: 5,
            dim: 8,
            m_target: 1,
            m_context: 5,
            split: 3,
        },
        Shape {
            images: 2,
            side: 7,
            dim: 64,
            m_target: 5,
            m_context: 25,
            split: 3,
        },
        Shape {
            images: 1,
            side: 37,
            dim: 384,
            m_target: 5,
            m_context: 200,
            split: 3,
        },
        Shape {
            images: 2,
            side: 37,
            dim: 64,
            m_target: 25,
            m_context: 200,
            split: 3,
        },
        Shape {
            images: 4,
            side: 7,
            dim: 8,
            m_target: 200,
            m_context: 1,
            split: 2,
        },
    ];
    for (k, sh) in shapes.iter().enumerate() {
        let (hist, near) = check_shape(sh, 100 + k as u64);
        let total: usize = hist.iter().sum();
        // Guard against degenerate inputs: every class occurs, and few patches are near.
        assert!(
            hist.iter().all(|&n| n > 0),
            "shape {k}: degenerate inputs, reference class histogram {hist:?}"
        );
        assert!(near * 10 < total, "shape {k}: {near} of {total} near");
    }
}

#[test]
fn exact_tie_goes_to_the_lower_class() {
    let mut r = rng(7);
    let c = clustered(&mut r, 1, 7, 16);
    let q = copies(&mut r, &c, &[0], 1, 0.3, "q");
    // The same exemplar in both classes: every patch scores identically for both.
    let target = ExemplarSet::new("target", q.raw().to_vec(), 16).unwrap();
    let context = ExemplarSet::new("context", q.raw().to_vec(), 16).unwrap();
    for sigma in [vec![0.3, 0.1], vec![0.2, 0.2], vec![0.0, 0.0]] {
        let params = ScoreParams {
            sigma: sigma.clone(),
            ..ScoreParams::paper(16)
        };
        let jobs = [Job {
            image: 0,
            classes: vec![&target, &context],
        }];
        let want = reference::score(&c.store, &jobs, &params).unwrap();
        let got = CpuEngine::default()
            .score(&c.store, &jobs, &params)
            .unwrap();
        let exact = reference::class_scores(&c.store, &jobs[0]);
        let mut first = 0;
        for (i, s) in exact.iter().enumerate() {
            assert_eq!(s[0], s[1], "patch {i}: both classes score alike");
            // Expected by Eq. 6–7 with target-first tie breaking.
            let expect = if s[0] >= sigma[0] as f64 {
                1
            } else if s[1] >= sigma[1] as f64 {
                2
            } else {
                0
            };
            first += (expect == 1) as usize;
            assert_eq!(
                want[0].class[i], expect,
                "reference, sigma {sigma:?} patch {i}"
            );
            assert_eq!(got[0].class[i], expect, "cpu, sigma {sigma:?} patch {i}");
        }
        assert!(first > 0, "sigma {sigma:?}: no patch reached the tie");
    }
}

#[test]
fn three_class_tie_goes_to_the_lowest_index() {
    // Class 1 is orthogonal to the patch; classes 2 and 3 hold the patch itself.
    let dim = 4;
    let mut data = Vec::new();
    for _ in 0..9 {
        data.extend([1.0f32, 1.0, 0.0, 0.0]);
    }
    let store = PatchStore::new("tie patches", data, 1, 9, dim).unwrap();
    let a = ExemplarSet::new("a", vec![0.0, 0.0, 1.0, 0.0], dim).unwrap();
    let b = ExemplarSet::new("b", vec![2.0, 2.0, 0.0, 0.0], dim).unwrap();
    let c = ExemplarSet::new("c", vec![0.5, 0.5, 0.0, 0.0], dim).unwrap();
    let params = ScoreParams {
        sigma: vec![0.1, 0.1, 0.1],
        split: 3,
        epsilon: ScoreParams::epsilon_for_dim(dim),
    };
    let jobs = [Job {
        image: 0,
        classes: vec![&a, &b, &c],
    }];
    for got in [
        CpuEngine::default().score(&store, &jobs, &params).unwrap(),
        reference::score(&store, &jobs, &params).unwrap(),
    ] {
        assert_eq!(got[0].class, vec![2u8; 9]);
        assert_eq!(got[0].counts, vec![0, 9, 0]);
        assert!(got[0].score.iter().all(|&s| (s - 1.0).abs() <= 1e-6));
    }
}

#[test]
fn block_bounds_of_side_37_and_generalisation() {
    assert_eq!(block_bounds(37, 3), vec![0, 12, 25, 37]);
    // Halves round up: 9/6 = 1.5 → 2, 4.5 → 5, 7.5 → 8; 3/2 = 1.5 → 2.
    assert_eq!(block_bounds(9, 6), vec![0, 2, 3, 5, 6, 8, 9]);
    assert_eq!(block_bounds(3, 2), vec![0, 2, 3]);
    for side in 1..=40 {
        for split in 1..=side.min(8) {
            let b = block_bounds(side, split);
            assert_eq!(b, my_bounds(side, split), "side {side} split {split}");
            assert!(
                b.windows(2).all(|w| w[0] < w[1]),
                "side {side} split {split}: bounds {b:?} not strictly increasing"
            );
            let of = block_of_patch(side, split);
            assert_eq!(of.len(), side * side);
            for (p, &blk) in of.iter().enumerate() {
                let (r, c) = (p / side, p % side);
                let (br, bc) = (blk as usize / split, blk as usize % split);
                assert!(
                    b[br] <= r && r < b[br + 1] && b[bc] <= c && c < b[bc + 1],
                    "side {side} split {split}: patch ({r}, {c}) in block ({br}, {bc})"
                );
            }
        }
    }
}

#[test]
fn block_of_patch_on_a_5x5_grid() {
    // Bounds round(k·5/3) = 0, 2, 3, 5: row/col bands 0,0,1,2,2.
    assert_eq!(block_bounds(5, 3), vec![0, 2, 3, 5]);
    #[rustfmt::skip]
    let want: Vec<u32> = vec![
        0, 0, 1, 2, 2,
        0, 0, 1, 2, 2,
        3, 3, 4, 5, 5,
        6, 6, 7, 8, 8,
        6, 6, 7, 8, 8,
    ];
    assert_eq!(block_of_patch(5, 3), want);
}

#[test]
fn zero_patch_and_zero_exemplar_have_cosine_zero() {
    let dim = 8;
    let mut r = rng(11);
    let mut data = normal(&mut r, 9 * dim);
    data[4 * dim..5 * dim].fill(0.0); // patch 4 is the zero vector
    let x4: Vec<f32> = data[..dim].to_vec();
    let store = PatchStore::new("zero patches", data, 1, 9, dim).unwrap();
    assert_eq!(store.inv_norms(0)[4], 0.0);
    let zero = vec![0.0f32; dim];
    assert_eq!(cosine_f64(&zero, &x4), 0.0);
    assert_eq!(cosine_f64(&x4, &zero), 0.0);
    assert_eq!(cosine_f64(&zero, &zero), 0.0);

    // Exemplar sets: patch 0 itself for the target, a zero exemplar for the context.
    let target = ExemplarSet::new("target", x4.clone(), dim).unwrap();
    let context = ExemplarSet::new("context", zero.clone(), dim).unwrap();
    assert!(context.unit().iter().all(|&v| v == 0.0));
    let jobs = [Job {
        image: 0,
        classes: vec![&target, &context],
    }];
    let exact = reference::class_scores(&store, &jobs[0]);
    assert_eq!(
        exact[4],
        vec![0.0, 0.0],
        "zero patch scores 0 for every class"
    );
    assert!(exact.iter().all(|s| s[1] == 0.0), "zero exemplar scores 0");
    let params = ScoreParams::paper(dim);
    for got in [
        CpuEngine::default().score(&store, &jobs, &params).unwrap(),
        reference::score(&store, &jobs, &params).unwrap(),
    ] {
        assert_eq!(got[0].class[4], 0, "zero patch is class none");
        assert_eq!(got[0].score[4], 0.0);
        assert_eq!(got[0].class[0], 1, "patch 0 matches itself");
        assert!(
            got[0].class.iter().all(|&c| c != 2),
            "zero exemplar never wins"
        );
        assert!(got[0].score.iter().all(|s| s.is_finite()));
    }

    // A class of only zero exemplars, and a zero patch, with zero thresholds: score 0 ≥ 0
    // but a thresholded 0 is still "none".
    let only_zero = ExemplarSet::new("zeros", vec![0.0; 3 * dim], dim).unwrap();
    let jobs = [Job {
        image: 0,
        classes: vec![&only_zero],
    }];
    let params = ScoreParams {
        sigma: vec![0.0],
        ..ScoreParams::paper(dim)
    };
    let got = CpuEngine::default().score(&store, &jobs, &params).unwrap();
    assert_eq!(got[0].class, vec![0u8; 9]);
    assert_eq!(got[0].counts, vec![0]);
    assert_eq!(exact_class_scores(&zero, &[&only_zero]), vec![0.0]);
}

#[test]
fn nan_and_inf_are_refused_naming_the_source() {
    let dim = 4;
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut data = vec![0.5f32; 2 * 9 * dim];
        // image 1, patch 2, dim 3
        data[(9 + 2) * dim + 3] = bad;
        let err = PatchStore::new("embeddings.safetensors:patches", data, 2, 9, dim)
            .expect_err("a non-finite patch is refused")
            .to_string();
        assert!(err.contains("embeddings.safetensors:patches"), "{err}");
        assert!(err.contains("image 1, patch 2, dim 3"), "{err}");
        assert!(err.contains(&bad.to_string()), "{err}");

        let mut raw = vec![0.25f32; 3 * dim];
        raw[dim + 1] = bad;
        let err = ExemplarSet::new("clicks of image 7", raw, dim)
            .expect_err("a non-finite exemplar is refused")
            .to_string();
        assert!(err.contains("clicks of image 7"), "{err}");
        assert!(err.contains(&bad.to_string()), "{err}");
    }
    // A shape mismatch is refused too, naming the source.
    let err = PatchStore::new("short.bin", vec![0.0; 35], 1, 9, 4)
        .unwrap_err()
        .to_string();
    assert!(err.contains("short.bin"), "{err}");
    let err = ExemplarSet::new("ragged", vec![0.0; 7], 4)
        .unwrap_err()
        .to_string();
    assert!(err.contains("ragged"), "{err}");
}

#[test]
fn non_square_patch_count_is_refused() {
    assert_eq!(grid_side("p", 1369).unwrap(), 37);
    assert_eq!(grid_side("p", 1).unwrap(), 1);
    for p in [2, 10, 1368, 1370] {
        let err = grid_side("the store", p).unwrap_err().to_string();
        assert!(
            err.contains("the store") && err.contains(&p.to_string()),
            "{err}"
        );
    }
    let dim = 3;
    let store = PatchStore::new("ten patches", vec![1.0; 10 * dim], 1, 10, dim).unwrap();
    let q = ExemplarSet::new("q", vec![1.0; dim], dim).unwrap();
    let jobs = [Job {
        image: 0,
        classes: vec![&q],
    }];
    let params = ScoreParams {
        sigma: vec![0.3],
        split: 1,
        epsilon: 0.0,
    };
    assert!(CpuEngine::default().score(&store, &jobs, &params).is_err());
    assert!(reference::score(&store, &jobs, &params).is_err());
    assert!(params.validate(10, 1).is_err());
    assert_eq!(params.validate(9, 1).unwrap(), 3);
}

#[test]
fn score_params_validate_refuses_bad_settings() {
    let ok = ScoreParams::paper(64);
    assert_eq!(ok.sigma, vec![0.3, 0.1]);
    assert_eq!(ok.split, 3);
    assert_eq!(ok.validate(1369, 2).unwrap(), 37);
    assert_eq!(ok.validate(9, 2).unwrap(), 3);
    let bad: Vec<(ScoreParams, usize, usize, &str)> = vec![
        (ok.clone(), 1369, 1, "sigma"), // one class, two thresholds
        (ok.clone(), 1369, 3, "sigma"),
        (ok.clone(), 1369, 0, "classes"),
        (
            ScoreParams {
                sigma: vec![0.3; 256],
                ..ok.clone()
            },
            1369,
            256,
            "classes",
        ),
        (
            ScoreParams {
                sigma: vec![1.5, 0.1],
                ..ok.clone()
            },
            1369,
            2,
            "sigma",
        ),
        (
            ScoreParams {
                sigma: vec![0.3, -0.1],
                ..ok.clone()
            },
            1369,
            2,
            "sigma",
        ),
        (
            ScoreParams {
                sigma: vec![f32::NAN, 0.1],
                ..ok.clone()
            },
            1369,
            2,
            "sigma",
        ),
        (
            ScoreParams {
                split: 0,
                ..ok.clone()
            },
            1369,
            2,
            "split",
        ),
        (ok.clone(), 4, 2, "split"), // split 3 on a 2×2 grid
        (
            ScoreParams {
                epsilon: -1e-6,
                ..ok.clone()
            },
            1369,
            2,
            "epsilon",
        ),
        (
            ScoreParams {
                epsilon: f32::NAN,
                ..ok.clone()
            },
            1369,
            2,
            "epsilon",
        ),
        (ok.clone(), 1000, 2, "patches"),
    ];
    for (k, (p, patches, classes, field)) in bad.into_iter().enumerate() {
        let err = p
            .validate(patches, classes)
            .expect_err(&format!("case {k} ({field}) must be refused"))
            .to_string();
        assert!(err.contains(field), "case {k}: {err} does not name {field}");
    }
    // The edges are allowed.
    let edge = ScoreParams {
        sigma: vec![0.0, 1.0],
        split: 37,
        epsilon: 0.0,
    };
    assert_eq!(edge.validate(1369, 2).unwrap(), 37);
}

#[test]
fn cpu_chunking_does_not_change_results() {
    let mut r = rng(23);
    let c = clustered(&mut r, 3, 37, 48);
    let t = copies(&mut r, &c, &[0], 5, 0.6, "target");
    let x = copies(&mut r, &c, &[1, 2], 60, 1.0, "context");
    let t2 = copies(&mut r, &c, &[3], 2, 0.6, "target 2");
    let jobs = [
        Job {
            image: 0,
            classes: vec![&t, &x],
        },
        Job {
            image: 2,
            classes: vec![&t2, &x],
        },
        Job {
            image: 1,
            classes: vec![&t, &x],
        },
        Job {
            image: 0,
            classes: vec![&t2, &t],
        },
    ];
    let params = ScoreParams::paper(48);
    let runs: Vec<Vec<ImageScore>> = [1, 7, 256, 5000]
        .iter()
        .map(|&chunk_rows| {
            CpuEngine { chunk_rows }
                .score(&c.store, &jobs, &params)
                .unwrap()
        })
        .collect();
    for (k, run) in runs.iter().enumerate().skip(1) {
        assert_eq!(
            run, &runs[0],
            "chunking variant {k} differs from chunk_rows 1"
        );
    }
    // The results are not trivial, and jobs of the same image with other classes differ.
    assert!(
        runs[0][0].counts.iter().all(|&n| n > 0),
        "{:?}",
        runs[0][0].counts
    );
    assert_ne!(runs[0][0].class, runs[0][3].class);
}

#[test]
fn cpu_refuses_bad_jobs() {
    let mut r = rng(5);
    let c = clustered(&mut r, 1, 3, 8);
    let t = copies(&mut r, &c, &[0, 1, 2, 3], 2, 0.5, "t");
    let wrong_dim = ExemplarSet::new("wrong dim", vec![1.0; 6], 6).unwrap();
    let params = ScoreParams::paper(8);
    let e = CpuEngine::default();
    let out_of_range = [Job {
        image: 1,
        classes: vec![&t, &t],
    }];
    assert!(e.score(&c.store, &out_of_range, &params).is_err());
    let mismatch = [Job {
        image: 0,
        classes: vec![&t, &wrong_dim],
    }];
    let err = e
        .score(&c.store, &mismatch, &params)
        .unwrap_err()
        .to_string();
    assert!(err.contains("dim 6") && err.contains("dim 8"), "{err}");
    assert!(e.score(&c.store, &[], &params).unwrap().is_empty());
}

#[test]
fn score_exactly_at_threshold_passes_it() {
    // cos((1,1,1,1), (2,0,0,0)) = 2 / (2·2) = 0.5 exactly, in f32 and f64; Eq. 6 keeps
    // S ≥ σ, so σ = 0.5 is met and σ = 0.5 + 1 ulp is not.
    let dim = 4;
    let store = PatchStore::new("ones", vec![1.0; 9 * dim], 1, 9, dim).unwrap();
    let q = ExemplarSet::new("q", vec![2.0, 0.0, 0.0, 0.0], dim).unwrap();
    let jobs = [Job {
        image: 0,
        classes: vec![&q],
    }];
    for (sigma, want) in [(0.5f32, 1u8), (f32::from_bits(0.5f32.to_bits() + 1), 0)] {
        let params = ScoreParams {
            sigma: vec![sigma],
            split: 3,
            epsilon: ScoreParams::epsilon_for_dim(dim),
        };
        for got in [
            CpuEngine::default().score(&store, &jobs, &params).unwrap(),
            reference::score(&store, &jobs, &params).unwrap(),
        ] {
            assert_eq!(got[0].class, vec![want; 9], "sigma {sigma}");
            assert_eq!(got[0].counts, vec![9 * want as u32]);
            assert_eq!(got[0].block_counts, vec![want as u32; 9]);
        }
    }
}
