//! The AMX bf16 engine: classes and counts equal the f64 reference exactly on fresh seeded
//! inputs (d ∈ {48, 384, 768}, M ∈ {1, 25, 200}, sizes off every tile, patches built on a
//! threshold or on a tie), `class_maxima` is f32-accurate, the
//! re-decided share is reported, and `REEFSCOUT_NO_AMX=1` forces the fp32 engine.
//!
//! Tests skip with a printed reason where the CPU has no usable AMX; a missing oneDNN
//! skips too, except under CI (`CI` set), where setup installs it and the test fails.

use crate::common::{normal, rng, tempdir};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use reefscout::score::amx::{amx_usable, dnnl::Dnnl, AmxEngine};
use reefscout::score::{exact_class_scores, reference, ExemplarSet, Job, ScoreEngine, ScoreParams};
use reefscout::store::PatchStore;
use std::sync::atomic::Ordering;

/// The engine, or `None` with a printed reason where AMX or oneDNN is truly absent.
fn engine(test: &str) -> Option<AmxEngine> {
    if let Err(why) = amx_usable() {
        eprintln!("skipping {test}: {why}");
        return None;
    }
    if let Err(e) = Dnnl::global() {
        if std::env::var_os("CI").is_some() {
            panic!("{test}: {e}");
        }
        eprintln!("skipping {test}: {e}");
        return None;
    }
    Some(AmxEngine::new().expect("AMX usable and oneDNN loaded"))
}

fn unit(v: &[f32]) -> Vec<f32> {
    let n = v
        .iter()
        .map(|&x| (x as f64) * (x as f64))
        .sum::<f64>()
        .sqrt();
    v.iter().map(|&x| (x as f64 / n) as f32).collect()
}

/// `v` with its components along each unit row of `basis` removed (Gram–Schmidt in f64).
fn orthogonal(mut v: Vec<f32>, basis: &[&[f32]]) -> Vec<f32> {
    for b in basis {
        let d: f64 = v.iter().zip(*b).map(|(&x, &y)| x as f64 * y as f64).sum();
        let bb: f64 = b.iter().map(|&y| y as f64 * y as f64).sum();
        for (x, &y) in v.iter_mut().zip(*b) {
            *x = (*x as f64 - d / bb * y as f64) as f32;
        }
    }
    v
}

/// A patch whose cosine with unit `q` is `c` (up to f32 rounding): `c·q + √(1−c²)·n`, `n ⊥ q`.
fn at_cosine(r: &mut ChaCha8Rng, q: &[f32], c: f32, scale: f32) -> Vec<f32> {
    let n = unit(&orthogonal(normal(r, q.len()), &[q]));
    let s = (1.0 - c * c).max(0.0).sqrt();
    q.iter()
        .zip(&n)
        .map(|(&a, &b)| scale * (c * a + s * b))
        .collect()
}

/// Exemplar sets for a target and a context class, and a store whose patches are mixes of
/// exemplars and noise (cosines spread over [−0.2, 1]), with a share built to sit exactly
/// on σ_target or σ_context against one exemplar, or on a target/context tie.
struct Case {
    store: PatchStore,
    target: ExemplarSet,
    context: ExemplarSet,
}

fn case(seed: u64, images: usize, side: usize, dim: usize, m: usize) -> Case {
    let mut r = rng(seed);
    let base: Vec<Vec<f32>> = (0..4).map(|_| unit(&normal(&mut r, dim))).collect();
    let exemplar = |r: &mut ChaCha8Rng, k: usize| -> Vec<f32> {
        let n = normal(r, dim);
        let w = r.random_range(0.3f32..1.0);
        let s = r.random_range(0.05f32..3.0);
        base[k]
            .iter()
            .zip(&n)
            .map(|(&b, &e)| s * (w * b + (1.0 - w) * e / (dim as f32).sqrt()))
            .collect()
    };
    let t: Vec<Vec<f32>> = (0..m)
        .map(|_| {
            let k = r.random_range(0..2);
            exemplar(&mut r, k)
        })
        .collect();
    let c: Vec<Vec<f32>> = (0..m)
        .map(|_| {
            let k = r.random_range(1..4);
            exemplar(&mut r, k)
        })
        .collect();
    let (tu, cu): (Vec<Vec<f32>>, Vec<Vec<f32>>) = (
        t.iter().map(|v| unit(v)).collect(),
        c.iter().map(|v| unit(v)).collect(),
    );
    let rows = images * side * side;
    let mut data = Vec::with_capacity(rows * dim);
    for _ in 0..rows {
        let scale = r.random_range(0.01f32..20.0);
        let kind = r.random_range(0..10);
        let x = match kind {
            0 => {
                let j = r.random_range(0..m);
                at_cosine(&mut r, &tu[j], 0.3, scale)
            }
            1 => {
                let j = r.random_range(0..m);
                at_cosine(&mut r, &cu[j], 0.1, scale)
            }
            2 => {
                // On a tie: equal cosines with one target and one context exemplar.
                let (a, b) = (&tu[r.random_range(0..m)], &cu[r.random_range(0..m)]);
                let sum: Vec<f32> = a.iter().zip(b).map(|(x, y)| x + y).collect();
                let noise = unit(&orthogonal(normal(&mut r, dim), &[a, b]));
                let w = r.random_range(0.0f32..0.5);
                unit(&sum)
                    .iter()
                    .zip(&noise)
                    .map(|(&s, &n)| scale * (s + w * n))
                    .collect()
            }
            3 => normal(&mut r, dim).iter().map(|v| v * scale).collect(),
            _ => {
                let k = r.random_range(0..4);
                let w = r.random_range(0.0f32..1.0);
                let n = normal(&mut r, dim);
                base[k]
                    .iter()
                    .zip(&n)
                    .map(|(&b, &e)| scale * (w * b + (1.0 - w) * e / (dim as f32).sqrt() * 2.0))
                    .collect()
            }
        };
        data.extend(x);
    }
    Case {
        store: PatchStore::new("amx test patches", data, images, side * side, dim).unwrap(),
        target: ExemplarSet::new("target", t.concat(), dim).unwrap(),
        context: ExemplarSet::new("context", c.concat(), dim).unwrap(),
    }
}

/// Scores `case` with `e` and with the reference; asserts equal classes and counts and
/// returns (patches, banded) for this call.
fn check(e: &AmxEngine, case: &Case, what: &str) -> (u64, u64) {
    let dim = case.store.dim();
    let jobs: Vec<Job> = (0..case.store.images())
        .map(|image| Job {
            image,
            classes: if image % 2 == 0 {
                vec![&case.target, &case.context]
            } else {
                vec![&case.context, &case.target, &case.context]
            },
        })
        .collect();
    let (p0, b0) = (
        e.stats().patches.load(Ordering::Relaxed),
        e.stats().banded.load(Ordering::Relaxed),
    );
    for split in [1, 3] {
        for job_set in [&jobs[..], &jobs[..1]] {
            let classes = job_set.iter().map(|j| j.classes.len()).max().unwrap();
            let sigma = if classes == 2 {
                vec![0.3, 0.1]
            } else {
                vec![0.1, 0.3, 0.1]
            };
            for job in job_set {
                let params = ScoreParams {
                    sigma: sigma[..job.classes.len()].to_vec(),
                    split,
                    epsilon: ScoreParams::epsilon_for_dim(dim),
                };
                let one = std::slice::from_ref(job);
                let want = reference::score(&case.store, one, &params).unwrap();
                let got = e.score(&case.store, one, &params).unwrap();
                for (g, w) in got.iter().zip(&want) {
                    let bad = (0..g.class.len()).find(|&i| g.class[i] != w.class[i]);
                    if let Some(i) = bad {
                        let x = case.store.patch(job.image, i);
                        panic!(
                            "{what}: image {} patch {i}: class {} but the reference says {} (exact scores {:?})",
                            job.image,
                            g.class[i],
                            w.class[i],
                            exact_class_scores(x, &job.classes)
                        );
                    }
                    assert_eq!(g.counts, w.counts, "{what}: counts");
                    assert_eq!(g.block_counts, w.block_counts, "{what}: block counts");
                    for i in 0..g.score.len() {
                        // Decided scores are f32-accurate, not bf16 (the fp32 engine's tolerance).
                        let bound = 1e-4;
                        assert!(
                            (g.score[i] - w.score[i]).abs() <= bound,
                            "{what}: score {} vs {}",
                            g.score[i],
                            w.score[i]
                        );
                    }
                }
            }
        }
    }
    (
        e.stats().patches.load(Ordering::Relaxed) - p0,
        e.stats().banded.load(Ordering::Relaxed) - b0,
    )
}

#[test]
fn amx_decisions_equal_the_f64_reference() {
    let Some(mut e) = engine("amx_decisions_equal_the_f64_reference") else {
        return;
    };
    // Chunks of 37 rows: sizes that are multiples of no tile (16 rows, 32 bf16 pairs).
    e.chunk_rows = 37;
    for (k, &dim) in [48usize, 384, 768].iter().enumerate() {
        for (j, &m) in [1usize, 25, 200].iter().enumerate() {
            let seed = 1400 + 10 * k as u64 + j as u64;
            let c = case(seed, 2, 11, dim, m);
            let (patches, banded) = check(&e, &c, &format!("d={dim} M={m}"));
            eprintln!(
                "amx d={dim} M={m}: {banded} of {patches} patch decisions re-checked ({:.1}%)",
                100.0 * banded as f64 / patches as f64
            );
        }
    }
}

#[test]
fn amx_one_patch_grid_and_empty_class() {
    let Some(e) = engine("amx_one_patch_grid_and_empty_class") else {
        return;
    };
    let c = case(77, 3, 1, 40, 3);
    let empty = ExemplarSet::new("empty", Vec::new(), 40).unwrap();
    let jobs: Vec<Job> = (0..3)
        .map(|image| Job {
            image,
            classes: vec![&c.target, &empty],
        })
        .collect();
    let params = ScoreParams {
        split: 1,
        ..ScoreParams::paper(40)
    };
    let want = reference::score(&c.store, &jobs, &params).unwrap();
    let got = e.score(&c.store, &jobs, &params).unwrap();
    for (g, w) in got.iter().zip(&want) {
        assert_eq!((&g.class, &g.counts), (&w.class, &w.counts));
    }
}

/// `class_maxima` is f32-accurate (its candidates for the max re-scored in f32), so the
/// simulator decides from it within the f32 epsilon, as on the fp32 engine.
#[test]
fn amx_class_maxima_are_f32_accurate() {
    let Some(e) = engine("amx_class_maxima_are_f32_accurate") else {
        return;
    };
    for dim in [384usize, 768] {
        let c = case(900 + dim as u64, 2, 9, dim, 25);
        let jobs: Vec<Job> = (0..2)
            .map(|image| Job {
                image,
                classes: vec![&c.target, &c.context],
            })
            .collect();
        let got = e.class_maxima(&c.store, &jobs).unwrap();
        let bound = e.epsilon(dim) as f64;
        assert_eq!(e.epsilon(dim), ScoreParams::epsilon_for_dim(dim));
        let p = c.store.patches();
        let mut worst = 0.0f64;
        for (j, job) in jobs.iter().enumerate() {
            assert_eq!(got[j].len(), 2 * p);
            for q in 0..p {
                let exact = exact_class_scores(c.store.patch(job.image, q), &job.classes);
                for k in 0..2 {
                    let err = (got[j][k * p + q] as f64 - exact[k].max(0.0)).abs();
                    worst = worst.max(err);
                    assert!(
                        err <= bound,
                        "d={dim}: error {err} above the f32 bound {bound}"
                    );
                }
            }
        }
        eprintln!("amx d={dim}: largest class-max error {worst:.2e}, f32 bound {bound:.2e}");
    }
}

/// Writes a `score` command's inputs: 2 images of 5×5 patches, d = 32.
fn score_inputs(dir: &std::path::Path) {
    let mut r = rng(5);
    let patches = normal(&mut r, 2 * 25 * 32);
    let target: Vec<f32> = patches[..3 * 32].to_vec();
    let context: Vec<f32> = patches[10 * 32..20 * 32].to_vec();
    let view = |v: &[f32], shape: Vec<usize>| -> Vec<u8> {
        let _ = shape;
        bytemuck::cast_slice(v).to_vec()
    };
    let write = |path: std::path::PathBuf, items: Vec<(&str, Vec<usize>, Vec<u8>)>| {
        let views: Vec<(String, safetensors::tensor::TensorView)> = items
            .iter()
            .map(|(n, s, b)| {
                (
                    n.to_string(),
                    safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                        .unwrap(),
                )
            })
            .collect();
        std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
    };
    write(
        dir.join("patches.safetensors"),
        vec![("patches", vec![2, 25, 32], view(&patches, vec![]))],
    );
    write(
        dir.join("exemplars.safetensors"),
        vec![
            ("target", vec![3, 32], view(&target, vec![])),
            ("context", vec![10, 32], view(&context, vec![])),
        ],
    );
}

fn run_score(dir: &std::path::Path, backend: &str, no_amx: bool, out: &str) -> (String, Vec<u8>) {
    let runtime = std::env::temp_dir().join("reefscout-test-xdg");
    std::fs::create_dir_all(&runtime).unwrap();
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"));
    cmd.args(["score", "--patches"])
        .arg(dir.join("patches.safetensors"))
        .arg("--exemplars")
        .arg(dir.join("exemplars.safetensors"))
        .args(["--backend", backend, "--out"])
        .arg(dir.join(out))
        .env("XDG_RUNTIME_DIR", &runtime)
        .env_remove("REEFSCOUT_NO_AMX");
    if no_amx {
        cmd.env("REEFSCOUT_NO_AMX", "1");
    }
    let o = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "score --backend {backend}: {stderr}");
    let bytes = std::fs::read(dir.join(out)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut decisions = st.tensor("class").unwrap().data().to_vec();
    decisions.extend_from_slice(st.tensor("counts").unwrap().data());
    decisions.extend_from_slice(st.tensor("block_counts").unwrap().data());
    (stderr, decisions)
}

#[test]
fn amx_fallback_forced_by_the_environment() {
    let dir = tempdir();
    score_inputs(dir.path());
    let (forced, forced_out) = run_score(dir.path(), "cpu", true, "forced.safetensors");
    assert!(
        forced.contains("REEFSCOUT_NO_AMX is set; scoring on the fp32 CPU engine"),
        "{forced}"
    );
    assert_eq!(forced.matches("notice:").count(), 1, "one notice: {forced}");
    let (_, f32_out) = run_score(dir.path(), "cpu-f32", false, "f32.safetensors");
    assert_eq!(forced_out, f32_out, "forced fallback = cpu-f32");
    let (plain, plain_out) = run_score(dir.path(), "cpu", false, "plain.safetensors");
    assert_eq!(plain.matches("notice:").count(), 1, "one notice: {plain}");
    if engine("amx_fallback_forced_by_the_environment").is_some() {
        assert!(plain.contains("bf16 on AMX"), "{plain}");
    } else {
        assert!(plain.contains("fp32 CPU engine"), "{plain}");
    }
    assert_eq!(plain_out, f32_out, "AMX decisions = fp32 decisions");
}

/// Runs a small demo (d = 64, no imagery) on `backend` and returns its `curves.csv`.
fn demo_curves(dir: &std::path::Path, backend: &str) -> String {
    let out = dir.join(format!("demo-{backend}"));
    let o = crate::common::reefscout(&[
        "demo",
        "--out",
        out.to_str().unwrap(),
        "--seed",
        "4",
        "--trials",
        "2",
        "--dim",
        "64",
        "--grid",
        "12",
        "--patch-side",
        "25",
        "--sites",
        "sparse,uniform",
        "--no-imagery",
        "--backend",
        backend,
    ]);
    assert!(
        o.status.success(),
        "demo --backend {backend}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::read_to_string(out.join("curves.csv")).unwrap()
}

#[test]
fn amx_demo_curves_equal_the_fp32_engine() {
    if engine("amx_demo_curves_equal_the_fp32_engine").is_none() {
        return;
    }
    let dir = tempdir();
    let amx = demo_curves(dir.path(), "cpu");
    let f32_curves = demo_curves(dir.path(), "cpu-f32");
    assert!(amx.lines().count() > 101, "curves were written");
    assert_eq!(
        amx, f32_curves,
        "curves.csv differs between cpu (AMX) and cpu-f32"
    );
}
