//! The wgpu engine against the f64 reference and the CPU engine, on lavapipe (or any
//! adapter): fresh random inputs at awkward shapes, every kernel variant, zero vectors,
//! ties and threshold hits, the chunked path, the upload cache and bad input.
//!
//! There is no silent skip: where no adapter can be created the tests fail, naming the
//! driver to install.

mod shaders;

use crate::common::{rng, uniform};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use reefscout::score::cpu::CpuEngine;
use reefscout::score::gpu::{AdapterPreference, GpuContext, GpuEngine, Variant};
use reefscout::score::{reference, ExemplarSet, ImageScore, Job, ScoreEngine, ScoreParams};
use reefscout::store::PatchStore;
use std::sync::OnceLock;

/// Scores may differ by float summation order; decisions may not.
const SCORE_TOL: f32 = 1e-4;

/// One device for the whole module (lavapipe first), shared by every engine.
fn context() -> &'static (wgpu::Device, wgpu::Queue, wgpu::AdapterInfo) {
    static CTX: OnceLock<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo)> = OnceLock::new();
    CTX.get_or_init(|| {
        let ctx = GpuContext::new(AdapterPreference::Software).unwrap_or_else(|e| {
            panic!("GPU tests need a wgpu adapter; install lavapipe (mesa-vulkan-drivers): {e}")
        });
        (ctx.device, ctx.queue, ctx.info)
    })
}

fn engine() -> GpuEngine {
    let (d, q, i) = context();
    GpuEngine::new(d.clone(), q.clone(), i.clone()).expect("build the GPU engine")
}

/// Patches with a shared mean direction, so cosines spread over the thresholds: a third
/// lean away from the mean (they score below every threshold against exemplars, which are
/// drawn from patches leaning toward it), the rest toward it by a random weight.
fn store(rng: &mut ChaCha8Rng, images: usize, side: usize, dim: usize) -> PatchStore {
    let mean = uniform(rng, dim);
    let mut data = Vec::with_capacity(images * side * side * dim);
    for _ in 0..images * side * side {
        let w = if rng.random_bool(0.35) {
            -0.3
        } else {
            rng.random_range(0.0f32..1.2)
        };
        let noise = uniform(rng, dim);
        data.extend(mean.iter().zip(&noise).map(|(m, n)| w * m + n));
    }
    PatchStore::new("test patches", data, images, side * side, dim).unwrap()
}

/// `m` perturbed copies of random patches of the store that lean toward the mean (their
/// cosine with it is at least 0.2), or of any patch where none does.
fn exemplars(rng: &mut ChaCha8Rng, store: &PatchStore, m: usize, noise: f32) -> ExemplarSet {
    let dim = store.dim();
    let mean: Vec<f32> = (0..dim)
        .map(|k| store.data().chunks_exact(dim).map(|x| x[k]).sum::<f32>())
        .collect();
    let rows = store.images() * store.patches();
    let leaning: Vec<usize> = (0..rows)
        .filter(|&i| {
            reefscout::score::cosine_f64(&store.data()[i * dim..(i + 1) * dim], &mean) >= 0.2
        })
        .collect();
    let mut raw = Vec::with_capacity(m * dim);
    for _ in 0..m {
        let i = if leaning.is_empty() {
            rng.random_range(0..rows)
        } else {
            leaning[rng.random_range(0..leaning.len())]
        };
        let x = &store.data()[i * dim..(i + 1) * dim];
        let n = uniform(rng, dim);
        raw.extend(x.iter().zip(&n).map(|(a, b)| a + noise * b));
    }
    ExemplarSet::new("test exemplars", raw, dim).unwrap()
}

/// Classes, counts and block counts equal; scores within SCORE_TOL.
fn assert_same(got: &[ImageScore], want: &[ImageScore], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: job count");
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        let bad: Vec<usize> = (0..w.class.len())
            .filter(|&i| g.class[i] != w.class[i])
            .collect();
        assert!(
            bad.is_empty(),
            "{what} job {j}: classes differ at patches {bad:?}"
        );
        for (i, (a, b)) in g.score.iter().zip(&w.score).enumerate() {
            assert!(
                (a - b).abs() <= SCORE_TOL,
                "{what} job {j} patch {i}: score {a} vs {b}"
            );
        }
        assert_eq!(g.counts, w.counts, "{what} job {j}: counts");
        assert_eq!(
            g.block_counts, w.block_counts,
            "{what} job {j}: block counts"
        );
    }
}

/// Every class occurs at least once, so the inputs exercise the thresholds.
fn assert_mixed(scores: &[ImageScore], classes: usize, what: &str) {
    let mut seen = vec![0u32; classes + 1];
    for s in scores {
        for &c in &s.class {
            seen[c as usize] += 1;
        }
    }
    assert!(
        seen.iter().all(|&n| n > 0),
        "{what}: degenerate inputs, class histogram {seen:?}"
    );
}

struct Case {
    images: usize,
    side: usize,
    dim: usize,
    m: Vec<usize>,
    sigma: Vec<f32>,
    split: usize,
}

fn run_case(engines: &[(&str, &dyn ScoreEngine)], case: &Case, seed: u64) {
    let mut r = rng(seed);
    let st = store(&mut r, case.images, case.side, case.dim);
    let sets: Vec<Vec<ExemplarSet>> = (0..case.images)
        .map(|_| {
            // Later classes are noisier copies, so the first class wins on its own sources
            // even where a large later class copies the same patches.
            case.m
                .iter()
                .enumerate()
                .map(|(c, &m)| exemplars(&mut r, &st, m, 0.6 + 0.9 * c as f32))
                .collect()
        })
        .collect();
    let jobs: Vec<Job> = (0..case.images)
        .map(|i| Job {
            image: i,
            classes: sets[i].iter().collect(),
        })
        .collect();
    let params = ScoreParams {
        sigma: case.sigma.clone(),
        split: case.split,
        epsilon: ScoreParams::epsilon_for_dim(case.dim),
    };
    let want = reference::score(&st, &jobs, &params).unwrap();
    let what = format!(
        "{}x{}² d={} m={:?}",
        case.images, case.side, case.dim, case.m
    );
    assert_mixed(&want, case.m.len(), &what);
    let cpu = CpuEngine::default().score(&st, &jobs, &params).unwrap();
    assert_same(&cpu, &want, &format!("cpu {what}"));
    for (name, e) in engines {
        let got = e.score(&st, &jobs, &params).unwrap();
        assert_same(&got, &want, &format!("{name} {what}"));
    }
}

fn cases() -> Vec<Case> {
    vec![
        // Sizes that are no multiple of any tile (rows 8/64/128, columns 4/32).
        Case {
            images: 2,
            side: 5,
            dim: 64,
            m: vec![1, 5],
            sigma: vec![0.3, 0.1],
            split: 2,
        },
        Case {
            images: 1,
            side: 13,
            dim: 384,
            m: vec![5, 25],
            sigma: vec![0.3, 0.1],
            split: 3,
        },
        Case {
            images: 1,
            side: 9,
            dim: 768,
            m: vec![5, 200],
            sigma: vec![0.3, 0.1],
            split: 3,
        },
        Case {
            images: 3,
            side: 7,
            dim: 64,
            m: vec![25],
            sigma: vec![0.25],
            split: 7,
        },
        Case {
            images: 2,
            side: 6,
            dim: 384,
            m: vec![1, 7, 3],
            sigma: vec![0.4, 0.3, 0.1],
            split: 1,
        },
        // A dim that is no multiple of 4 goes through the zero padding.
        Case {
            images: 2,
            side: 4,
            dim: 66,
            m: vec![5, 9],
            sigma: vec![0.3, 0.1],
            split: 2,
        },
    ]
}

#[test]
fn register_tile_kernel_equals_reference() {
    let e = engine().with_variant(Variant::RegisterTile).unwrap();
    for (i, case) in cases().iter().enumerate() {
        run_case(&[("gpu regtile", &e)], case, 100 + i as u64);
    }
}

#[test]
fn workgroup_tile_kernels_equal_reference() {
    let tiled = engine().with_variant(Variant::WorkgroupTile).unwrap();
    let mut engines: Vec<(&str, &dyn ScoreEngine)> = vec![("gpu tiled", &tiled)];
    // lavapipe offers subgroups of 8 lanes; where an adapter has none, say so and go on.
    let sg = engine().with_variant(Variant::WorkgroupTileSubgroup);
    match &sg {
        Ok(e) => engines.push(("gpu tiled+subgroups", e)),
        Err(e) => eprintln!("subgroup kernel not tested: {e}"),
    }
    for (i, case) in cases().iter().enumerate() {
        run_case(&engines, case, 200 + i as u64);
    }
}

#[test]
fn default_variant_follows_adapter_type() {
    let e = engine();
    let want = if e.adapter_info().device_type == wgpu::DeviceType::Cpu {
        Variant::RegisterTile
    } else {
        Variant::WorkgroupTileSubgroup
    };
    // A real GPU without subgroups gets the plain tiled kernel.
    assert!(
        e.variant() == want || e.variant() == Variant::WorkgroupTile,
        "{:?}",
        e.variant()
    );
    assert!(e.describe().starts_with("gpu: "), "{}", e.describe());
}

#[test]
fn zero_vectors_empty_classes_and_zero_exemplars() {
    let mut r = rng(7);
    let dim = 64;
    let st0 = store(&mut r, 2, 6, dim);
    let mut data = st0.data().to_vec();
    for p in [0usize, 5, 17, 35, 40] {
        data[p * dim..(p + 1) * dim].fill(0.0);
    }
    let st = PatchStore::new("zeros", data, 2, 36, dim).unwrap();
    let mut target = exemplars(&mut r, &st, 5, 0.5).raw().to_vec();
    target[..dim].fill(0.0); // one zero exemplar
    let target = ExemplarSet::new("target", target, dim).unwrap();
    let context = exemplars(&mut r, &st, 12, 0.5);
    let empty = ExemplarSet::new("empty", Vec::new(), dim).unwrap();
    let jobs = vec![
        Job {
            image: 0,
            classes: vec![&target, &context],
        },
        Job {
            image: 1,
            classes: vec![&empty, &context],
        },
        Job {
            image: 1,
            classes: vec![&target, &empty],
        },
        Job {
            image: 0,
            classes: vec![&empty, &empty],
        },
    ];
    let params = ScoreParams::paper(dim);
    let want = reference::score(&st, &jobs, &params).unwrap();
    let e = engine();
    let got = e.score(&st, &jobs, &params).unwrap();
    assert_same(&got, &want, "zeros");
    for p in [0usize, 5, 17, 35] {
        assert_eq!(got[0].class[p], 0, "zero patch {p} has no class");
        assert_eq!(got[0].score[p], 0.0);
    }
    assert!(
        got[3].class.iter().all(|&c| c == 0),
        "two empty classes score nothing"
    );
    assert!(
        got[1].class.iter().all(|&c| c != 1),
        "an empty class is never chosen"
    );
}

#[test]
fn ties_and_threshold_hits_are_redecided_exactly() {
    let mut r = rng(8);
    let dim = 384;
    let st = store(&mut r, 1, 5, dim);
    // Class 1 and 2 hold the same exemplars: every patch above threshold is a tie, which
    // goes to class 1. Exemplars that are patches themselves score 1 against σ = 1.
    let rows: Vec<&[f32]> = (0..6).map(|p| st.patch(0, p)).collect();
    let a = ExemplarSet::from_rows("a", rows.iter().copied(), dim).unwrap();
    let b = ExemplarSet::from_rows("b", rows.iter().copied(), dim).unwrap();
    let jobs = vec![Job {
        image: 0,
        classes: vec![&a, &b],
    }];
    let params = ScoreParams {
        sigma: vec![0.2, 0.2],
        split: 1,
        epsilon: ScoreParams::epsilon_for_dim(dim),
    };
    let e = engine();
    let got = e.score(&st, &jobs, &params).unwrap();
    let want = reference::score(&st, &jobs, &params).unwrap();
    assert_same(&got, &want, "ties");
    assert!(
        got[0].class.iter().all(|&c| c != 2),
        "a tie goes to the lower class"
    );
    let above = got[0].class.iter().filter(|&&c| c == 1).count() as u32;
    assert!(
        above >= 6 && got[0].redecided >= above,
        "{} tied patches, {} redecided",
        above,
        got[0].redecided
    );

    let params = ScoreParams {
        sigma: vec![1.0],
        split: 1,
        epsilon: ScoreParams::epsilon_for_dim(dim),
    };
    let jobs = vec![Job {
        image: 0,
        classes: vec![&a],
    }];
    let got = e.score(&st, &jobs, &params).unwrap();
    let want = reference::score(&st, &jobs, &params).unwrap();
    assert_same(&got, &want, "σ = 1");
    assert!(
        got[0].redecided >= 6,
        "patches at cosine 1 lie on σ = 1: {}",
        got[0].redecided
    );
    assert_eq!(
        got[0].counts,
        CpuEngine::default().score(&st, &jobs, &params).unwrap()[0].counts
    );
}

#[test]
fn chunked_path_with_small_limits_equals_reference() {
    let mut r = rng(9);
    let dim = 64;
    let st = store(&mut r, 5, 7, dim); // 245 rows of 256 bytes
                                       // 8 KiB: 32 rows per slab, so images straddle slabs, and two jobs' exemplars
                                       // (25 rows of 256 bytes each) overflow one binding, so jobs go in several batches.
    let e = engine().with_chunk_limit_bytes(8 << 10);
    assert_eq!(e.chunk_limit_bytes(), 8 << 10);
    assert_eq!(e.slab_count(&st).unwrap(), 8);
    let sets: Vec<[ExemplarSet; 2]> = (0..7)
        .map(|_| {
            [
                exemplars(&mut r, &st, 5, 0.6),
                exemplars(&mut r, &st, 20, 0.6),
            ]
        })
        .collect();
    let jobs: Vec<Job> = (0..7)
        .map(|j| Job {
            image: (j * 3) % 5,
            classes: sets[j].iter().collect(),
        })
        .collect();
    let params = ScoreParams {
        sigma: vec![0.3, 0.1],
        split: 3,
        epsilon: ScoreParams::epsilon_for_dim(dim),
    };
    let want = reference::score(&st, &jobs, &params).unwrap();
    assert_mixed(&want, 2, "chunked");
    let got = e.score(&st, &jobs, &params).unwrap();
    assert_same(&got, &want, "chunked");
    // Tiled kernels over the same slabs.
    let t = engine()
        .with_chunk_limit_bytes(8 << 10)
        .with_variant(Variant::WorkgroupTile)
        .unwrap();
    assert_same(
        &t.score(&st, &jobs, &params).unwrap(),
        &want,
        "chunked tiled",
    );
    // A cache smaller than one call's slabs still gives the right answer.
    let tight = engine()
        .with_chunk_limit_bytes(8 << 10)
        .with_cache_budget_bytes(1);
    assert_same(
        &tight.score(&st, &jobs, &params).unwrap(),
        &want,
        "chunked, no cache",
    );
    assert_same(
        &tight.score(&st, &jobs, &params).unwrap(),
        &want,
        "chunked, no cache, again",
    );
}

#[test]
fn a_row_larger_than_the_binding_is_an_error() {
    let mut r = rng(10);
    let st = store(&mut r, 1, 2, 64);
    let set = exemplars(&mut r, &st, 2, 0.5);
    let e = engine().with_chunk_limit_bytes(128);
    let jobs = vec![Job {
        image: 0,
        classes: vec![&set],
    }];
    let params = ScoreParams {
        sigma: vec![0.3],
        split: 1,
        epsilon: 1e-4,
    };
    let err = e.score(&st, &jobs, &params).unwrap_err();
    assert!(err.to_string().starts_with("gpu: "), "{err}");
}

#[test]
fn cache_follows_the_store_and_many_jobs_share_one_call() {
    let mut r = rng(11);
    let dim = 64;
    let e = engine();
    let params = ScoreParams::paper(dim);
    for round in 0..3 {
        // A fresh store each round (new id): a stale upload would give wrong answers.
        let st = store(&mut r, 3, 6, dim);
        let sets: Vec<[ExemplarSet; 2]> = (0..40)
            .map(|_| {
                [
                    exemplars(&mut r, &st, 5, 0.6),
                    exemplars(&mut r, &st, 30, 0.6),
                ]
            })
            .collect();
        let jobs: Vec<Job> = sets
            .iter()
            .enumerate()
            .map(|(j, s)| Job {
                image: j % 3,
                classes: s.iter().collect(),
            })
            .collect();
        let want = CpuEngine::default().score(&st, &jobs, &params).unwrap();
        for again in 0..2 {
            let got = e.score(&st, &jobs, &params).unwrap();
            assert_same(&got, &want, &format!("round {round} call {again}"));
        }
    }
}

#[test]
fn bad_jobs_are_errors_not_panics() {
    let mut r = rng(12);
    let st = store(&mut r, 1, 3, 64);
    let set = exemplars(&mut r, &st, 2, 0.5);
    let other = ExemplarSet::new("d32", uniform(&mut r, 64), 32).unwrap();
    let e = engine();
    let params = ScoreParams::paper(64);
    let bad_image = [Job {
        image: 1,
        classes: vec![&set, &set],
    }];
    assert!(e.score(&st, &bad_image, &params).is_err());
    let bad_dim = [Job {
        image: 0,
        classes: vec![&set, &other],
    }];
    let err = e.score(&st, &bad_dim, &params).unwrap_err().to_string();
    assert!(err.contains("dim 32"), "{err}");
    let bad_classes = [Job {
        image: 0,
        classes: vec![&set],
    }];
    assert!(e.score(&st, &bad_classes, &params).is_err());
    assert!(e.score(&st, &[], &params).unwrap().is_empty());
}

// ---- `reefscout score` through safetensors ----

use reefscout::score::backend::BackendChoice;
use reefscout::score::interop::{load_inputs, score_to_file, ScoreRequest};

/// The flags of `reefscout score`, as the command takes them.
struct ScoreArgs {
    patches: PathBuf,
    exemplars: PathBuf,
    classes: Vec<String>,
    sigma: Vec<f32>,
    split: usize,
    backend: BackendChoice,
    out: PathBuf,
}

/// What `reefscout score` runs, through the library.
fn score_run(a: &ScoreArgs) -> reefscout::Result<()> {
    let inputs = load_inputs(&ScoreRequest {
        patches: a.patches.clone(),
        exemplars: a.exemplars.clone(),
        classes: a.classes.clone(),
        sigma: a.sigma.clone(),
        split: a.split,
    })?;
    let (engine, _) = reefscout::score::backend::make_engine(a.backend)?;
    score_to_file(engine.as_ref(), &inputs, &a.out)
}
use safetensors::{Dtype, SafeTensors};
use std::path::{Path, PathBuf};

fn write_tensors(path: &Path, tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)>) {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.to_string(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    bytemuck::cast_slice(v).to_vec()
}

fn f16_bytes(v: &[f32]) -> Vec<u8> {
    let h: Vec<half::f16> = v.iter().map(|&x| half::f16::from_f32(x)).collect();
    bytemuck::cast_slice(&h).to_vec()
}

fn args(dir: &Path, backend: BackendChoice) -> ScoreArgs {
    ScoreArgs {
        patches: dir.join("patches.safetensors"),
        exemplars: dir.join("exemplars.safetensors"),
        classes: vec!["target".into(), "context".into()],
        sigma: vec![0.3, 0.1],
        split: 3,
        backend,
        out: dir.join("out.safetensors"),
    }
}

struct Outputs {
    class: Vec<u8>,
    score: Vec<f32>,
    counts: Vec<u32>,
    blocks: Vec<u32>,
    shapes: Vec<Vec<usize>>,
}

fn read_out(path: &PathBuf) -> Outputs {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let t = |n: &str| st.tensor(n).unwrap();
    let shapes = ["class", "score", "counts", "block_counts"]
        .map(|n| t(n).shape().to_vec())
        .to_vec();
    assert_eq!(t("class").dtype(), Dtype::U8);
    assert_eq!(t("score").dtype(), Dtype::F32);
    assert_eq!(t("counts").dtype(), Dtype::U32);
    assert_eq!(t("block_counts").dtype(), Dtype::U32);
    Outputs {
        class: t("class").data().to_vec(),
        score: bytemuck::pod_collect_to_vec(t("score").data()),
        counts: bytemuck::pod_collect_to_vec(t("counts").data()),
        blocks: bytemuck::pod_collect_to_vec(t("block_counts").data()),
        shapes,
    }
}

/// Writes a 3-image 7×7 store (d = 64) and two exemplar tensors; f16 rounds both
/// through half precision. Returns the values as the engine will see them.
fn write_inputs(dir: &Path, f16: bool, seed: u64) -> (PatchStore, ExemplarSet, ExemplarSet) {
    let mut r = rng(seed);
    let st = store(&mut r, 3, 7, 64);
    let t = exemplars(&mut r, &st, 5, 0.6);
    let c = exemplars(&mut r, &st, 30, 1.5);
    let round = |v: &[f32]| -> Vec<f32> {
        if f16 {
            v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect()
        } else {
            v.to_vec()
        }
    };
    type Encode = fn(&[f32]) -> Vec<u8>;
    let (dt, bytes): (Dtype, Encode) = if f16 {
        (Dtype::F16, f16_bytes)
    } else {
        (Dtype::F32, f32_bytes)
    };
    write_tensors(
        &dir.join("patches.safetensors"),
        vec![("patches", dt, vec![3, 49, 64], bytes(st.data()))],
    );
    write_tensors(
        &dir.join("exemplars.safetensors"),
        vec![
            ("target", dt, vec![5, 64], bytes(t.raw())),
            ("context", dt, vec![30, 64], bytes(c.raw())),
            ("unused", Dtype::F32, vec![1, 64], f32_bytes(&[0.0; 64])),
        ],
    );
    let st = PatchStore::new("seen", round(st.data()), 3, 49, 64).unwrap();
    let t = ExemplarSet::new("t", round(t.raw()), 64).unwrap();
    let c = ExemplarSet::new("c", round(c.raw()), 64).unwrap();
    (st, t, c)
}

fn check_round_trip(f16: bool) {
    let dir = crate::common::tempdir();
    let (st, t, c) = write_inputs(dir.path(), f16, 21 + f16 as u64);
    let jobs: Vec<Job> = (0..3)
        .map(|i| Job {
            image: i,
            classes: vec![&t, &c],
        })
        .collect();
    let want = reference::score(&st, &jobs, &ScoreParams::paper(64)).unwrap();
    assert_mixed(&want, 2, "score round trip");
    for backend in [BackendChoice::Gpu, BackendChoice::Cpu] {
        let a = args(dir.path(), backend);
        score_run(&a).unwrap_or_else(|e| panic!("score --backend {backend:?}: {e}"));
        assert!(
            !dir.path().join("out.safetensors.tmp").exists(),
            "temporary file left behind"
        );
        let out = read_out(&a.out);
        assert_eq!(
            out.shapes,
            vec![vec![3, 49], vec![3, 49], vec![3, 2], vec![3, 3, 3, 2]]
        );
        let got: Vec<ImageScore> = (0..3)
            .map(|i| ImageScore {
                class: out.class[i * 49..(i + 1) * 49].to_vec(),
                score: out.score[i * 49..(i + 1) * 49].to_vec(),
                counts: out.counts[i * 2..(i + 1) * 2].to_vec(),
                block_counts: out.blocks[i * 18..(i + 1) * 18].to_vec(),
                redecided: 0,
            })
            .collect();
        assert_same(&got, &want, &format!("score f16={f16} {backend:?}"));
    }
}

#[test]
fn score_round_trips_f32_through_safetensors() {
    check_round_trip(false);
}

#[test]
fn score_round_trips_f16_through_safetensors() {
    check_round_trip(true);
}

fn score_error(dir: &Path, edit: impl FnOnce(&mut ScoreArgs)) -> String {
    let mut a = args(dir, BackendChoice::Cpu);
    edit(&mut a);
    let err = score_run(&a)
        .expect_err("bad input must be refused")
        .to_string();
    eprintln!("{err}");
    assert!(!err.contains('\n'), "one line: {err}");
    assert!(!a.out.exists(), "no output on bad input");
    err
}

#[test]
fn score_refuses_bad_input_in_one_line() {
    let dir = crate::common::tempdir();
    let d = dir.path();
    write_inputs(d, false, 30);
    let err = score_error(d, |a| a.classes = vec!["target".into(), "reef".into()]);
    assert!(
        err.contains("missing tensor `reef`") && err.contains("context"),
        "{err}"
    );

    write_tensors(
        &d.join("bad_d.safetensors"),
        vec![
            ("target", Dtype::F32, vec![2, 32], f32_bytes(&[0.1; 64])),
            ("context", Dtype::F32, vec![1, 64], f32_bytes(&[0.1; 64])),
        ],
    );
    let err = score_error(d, |a| a.exemplars = d.join("bad_d.safetensors"));
    assert!(
        err.contains("`target` [2, 32]") && err.contains("d = 64"),
        "{err}"
    );

    let mut v = vec![0.5f32; 2 * 9 * 64];
    v[3 * 64 + 5] = f32::NAN;
    write_tensors(
        &d.join("nan.safetensors"),
        vec![("patches", Dtype::F32, vec![2, 9, 64], f32_bytes(&v))],
    );
    let err = score_error(d, |a| a.patches = d.join("nan.safetensors"));
    assert!(
        err.contains("`patches` [2, 9, 64]") && err.contains("NaN") && err.contains("patch 3"),
        "{err}"
    );

    write_tensors(
        &d.join("p10.safetensors"),
        vec![(
            "patches",
            Dtype::F32,
            vec![1, 10, 64],
            f32_bytes(&[0.5; 640]),
        )],
    );
    let err = score_error(d, |a| a.patches = d.join("p10.safetensors"));
    assert!(
        err.contains("`patches` [1, 10, 64]") && err.contains("not a square"),
        "{err}"
    );

    write_tensors(
        &d.join("no_patches.safetensors"),
        vec![("x", Dtype::F32, vec![1, 4, 64], f32_bytes(&[0.5; 256]))],
    );
    let err = score_error(d, |a| a.patches = d.join("no_patches.safetensors"));
    assert!(err.contains("missing tensor `patches`"), "{err}");

    let err = score_error(d, |a| a.sigma = vec![0.3]);
    assert!(err.contains("sigma"), "{err}");
    let err = score_error(d, |a| a.split = 8);
    assert!(err.contains("split"), "{err}");
}

// ---- backend choice and the bench command ----

use reefscout::score::backend::make_engine;
use reefscout::score::BackendKind;

#[test]
fn backend_choice_gives_the_engine_it_names() {
    // cpu: the fastest exact CPU engine, with one notice saying which.
    let (cpu, notice) = make_engine(BackendChoice::Cpu).unwrap();
    assert_eq!(cpu.kind(), BackendKind::Cpu);
    let n = notice.expect("cpu says which engine");
    assert!(n.starts_with("notice: ") && !n.contains('\n'), "{n}");
    let (f32_engine, notice) = make_engine(BackendChoice::CpuF32).unwrap();
    assert_eq!((f32_engine.kind(), notice), (BackendKind::Cpu, None));
    // --backend gpu takes any adapter, lavapipe included.
    let (gpu, notice) = make_engine(BackendChoice::Gpu).unwrap();
    assert_eq!((gpu.kind(), notice), (BackendKind::Gpu, None));
    // auto: a hardware GPU silently, or the CPU engine with one notice saying why.
    let (auto, notice) = make_engine(BackendChoice::Auto).unwrap();
    match auto.kind() {
        BackendKind::Gpu => {
            assert!(notice.is_none());
            assert!(!auto.describe().contains("(Cpu,"), "{}", auto.describe());
        }
        BackendKind::Cpu => {
            let n = notice.expect("a fallback says why");
            assert!(
                n.starts_with("notice: ") && n.contains("--backend gpu"),
                "{n}"
            );
            assert!(!n.contains('\n'), "{n}");
        }
    }
}

#[test]
fn bench_writes_json_records_for_both_backends() {
    use reefscout::score::bench::BenchRecord;
    let dir = crate::common::tempdir();
    let json = dir.path().join("bench.json");
    let json_arg = json.display().to_string();
    let out = crate::common::reefscout(&[
        "bench",
        "--backends",
        "cpu,gpu",
        "--shapes",
        "vits-m25",
        "--reps",
        "1",
        "--json",
        &json_arg,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let recs: Vec<BenchRecord> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let backends: Vec<&str> = recs.iter().map(|r| r.backend.as_str()).collect();
    assert_eq!(backends, ["cpu", "gpu"]);
    for r in &recs {
        assert_eq!((r.images, r.patches, r.d, r.exemplars), (4, 5476, 384, 25));
        let want = 2.0 * 5476.0 * 25.0 * 384.0 / r.seconds / 1e9;
        assert!(
            (r.gflops - want).abs() <= 1e-9 * want && r.gflops > 0.0,
            "{r:?}"
        );
        assert!((r.patches_per_s - 5476.0 / r.seconds).abs() < 1e-6 * r.patches_per_s);
    }
    assert!(recs[1].adapter.starts_with("gpu: "), "{}", recs[1].adapter);
    let bad = crate::common::reefscout(&["bench", "--shapes", "nope", "--reps", "1"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("vits-m25"));
}

/// `class_maxima`: the CPU engine's fused version, the GPU engine (through the trait's
/// default, one-class jobs at threshold 0) and the f64 reference agree within 1e-4.
#[test]
fn class_maxima_equal_reference_on_both_backends() {
    let mut r = rng(77);
    let store = store(&mut r, 3, 7, 66);
    let sets: Vec<ExemplarSet> = [1usize, 25, 0, 9]
        .iter()
        .map(|&m| exemplars(&mut r, &store, m, 0.5))
        .collect();
    let jobs: Vec<Job> = (0..3)
        .map(|image| Job {
            image,
            classes: sets.iter().skip(image % 2).collect(),
        })
        .collect();
    let gpu = engine();
    let cpu = CpuEngine::default();
    let got_cpu = cpu.class_maxima(&store, &jobs).unwrap();
    let got_gpu = gpu.class_maxima(&store, &jobs).unwrap();
    let p = store.patches();
    let mut positive = 0;
    for (j, job) in jobs.iter().enumerate() {
        let exact = reference::class_scores(&store, job);
        assert_eq!(got_cpu[j].len(), job.classes.len() * p);
        assert_eq!(got_gpu[j].len(), job.classes.len() * p);
        for c in 0..job.classes.len() {
            for q in 0..p {
                let want = exact[q][c].max(0.0);
                positive += (want > 0.1) as usize;
                for (name, got) in [("cpu", &got_cpu), ("gpu", &got_gpu)] {
                    let v = got[j][c * p + q] as f64;
                    assert!(
                        (v - want).abs() <= 1e-4,
                        "{name} job {j} class {c} patch {q}: {v} vs {want}"
                    );
                }
            }
        }
    }
    assert!(
        positive > 20,
        "inputs too weak: {positive} scores above 0.1"
    );
}
