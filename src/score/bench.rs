//! The scoring benchmark's shapes and timing: the one table of named shapes that `reefscout
//! bench` and the criterion benches share, seeded inputs for them, and the timing of an
//! engine (or of a numpy baseline) at a shape, in GFLOP/s (2·N·M·d per pass) and patches/s.

use crate::score::{ExemplarSet, Job, ScoreEngine, ScoreParams};
use crate::store::PatchStore;
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// One timed shape: `images` jobs, each one image of `side²` patches of dim `dim`, scored
/// against two classes of `target` and `context` exemplars (M = target + context).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct BenchShape {
    pub name: &'static str,
    pub images: usize,
    pub side: usize,
    pub dim: usize,
    pub target: usize,
    pub context: usize,
}

impl BenchShape {
    /// N: patches scored per pass.
    pub fn patches(&self) -> usize {
        self.images * self.side * self.side
    }
    /// M: exemplars per job.
    pub fn exemplars(&self) -> usize {
        self.target + self.context
    }
    /// 2·N·M·d.
    pub fn flops(&self) -> f64 {
        2.0 * self.patches() as f64 * self.exemplars() as f64 * self.dim as f64
    }
}

/// Timed passes per shape and backend unless told otherwise (after one untimed warm-up).
pub const DEFAULT_REPS: usize = 5;
/// The backends timed unless told otherwise, as `bench --backends` names them.
pub const DEFAULT_BACKENDS: [&str; 2] = ["cpu", "gpu"];

/// The named shapes: 4 images of 37×37 patches (DINOv2 at 518 px), ViT-S and ViT-B dims,
/// a fresh buffer (5 + 20), 200 exemplars (5 + 195) and a full one (25 + 200).
pub const SHAPES: [BenchShape; 5] = [
    BenchShape {
        name: "vits-m25",
        images: 4,
        side: 37,
        dim: 384,
        target: 5,
        context: 20,
    },
    BenchShape {
        name: "vits-m225",
        images: 4,
        side: 37,
        dim: 384,
        target: 25,
        context: 200,
    },
    BenchShape {
        name: "vitb-m25",
        images: 4,
        side: 37,
        dim: 768,
        target: 5,
        context: 20,
    },
    BenchShape {
        name: "vitb-m200",
        images: 4,
        side: 37,
        dim: 768,
        target: 5,
        context: 195,
    },
    BenchShape {
        name: "vitb-m225",
        images: 4,
        side: 37,
        dim: 768,
        target: 25,
        context: 200,
    },
];

/// Seeded inputs for a shape: a store with a shared mean direction (so DINOv2-like
/// cosines) and per-job exemplar sets that are perturbed patches.
pub struct BenchInputs {
    pub store: PatchStore,
    pub sets: Vec<[ExemplarSet; 2]>,
    pub params: ScoreParams,
}

impl BenchInputs {
    pub fn new(shape: &BenchShape, seed: u64) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, d) = (shape.patches(), shape.dim);
        let mean: Vec<f32> = (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let mut data = Vec::with_capacity(n * d);
        for _ in 0..n {
            let w = rng.random_range(-0.3f32..1.0);
            data.extend(mean.iter().map(|m| w * m + rng.random_range(-1.0f32..1.0)));
        }
        let store = PatchStore::new("bench", data, shape.images, shape.side * shape.side, d)?;
        let pick = |m: usize, noise: f32, rng: &mut ChaCha8Rng| -> Result<ExemplarSet> {
            let mut raw = Vec::with_capacity(m * d);
            for _ in 0..m {
                let x = store
                    .data()
                    .chunks_exact(d)
                    .nth(rng.random_range(0..n))
                    .unwrap_or(&[]);
                raw.extend(x.iter().map(|v| v + noise * rng.random_range(-1.0f32..1.0)));
            }
            ExemplarSet::new("bench exemplars", raw, d)
        };
        let mut sets = Vec::with_capacity(shape.images);
        for _ in 0..shape.images {
            let t = pick(shape.target, 0.6, &mut rng)?;
            let c = pick(shape.context, 1.5, &mut rng)?;
            sets.push([t, c]);
        }
        Ok(Self {
            store,
            sets,
            params: ScoreParams::paper(d),
        })
    }

    /// One job per image, as the simulator submits them.
    pub fn jobs(&self) -> Vec<Job<'_>> {
        self.sets
            .iter()
            .enumerate()
            .map(|(i, s)| Job {
                image: i,
                classes: s.iter().collect(),
            })
            .collect()
    }

    /// Times one full `score` call (the engine waits for the device before returning).
    pub fn time(&self, engine: &dyn ScoreEngine) -> Result<Duration> {
        let jobs = self.jobs();
        let t = Instant::now();
        let out = engine.score(&self.store, &jobs, &self.params)?;
        let dt = t.elapsed();
        std::hint::black_box(out);
        Ok(dt)
    }
}

/// One line of `--json`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct BenchRecord {
    /// `cpu`, `gpu` or `numpy` (the baseline).
    pub backend: String,
    pub adapter: String,
    pub shape: String,
    pub images: usize,
    pub patches: usize,
    pub d: usize,
    pub exemplars: usize,
    /// Median seconds per pass.
    pub seconds: f64,
    pub gflops: f64,
    pub patches_per_s: f64,
}

/// Which baseline to run beside the engines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    /// `python3 tools/numpy_baseline.py`: `x @ q.T`, per-class max, argmax.
    Numpy,
}

impl Baseline {
    pub const ALL: [Baseline; 1] = [Baseline::Numpy];

    pub fn name(self) -> &'static str {
        match self {
            Baseline::Numpy => "numpy",
        }
    }
}

crate::util::choice::named_choice!(Baseline, {
    Baseline::Numpy => "`python3 tools/numpy_baseline.py`: `x @ q.T`, per-class max, argmax",
});

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn record(backend: &str, adapter: &str, shape: &BenchShape, seconds: f64) -> BenchRecord {
    BenchRecord {
        backend: backend.into(),
        adapter: adapter.into(),
        shape: shape.name.into(),
        images: shape.images,
        patches: shape.patches(),
        d: shape.dim,
        exemplars: shape.exemplars(),
        seconds,
        gflops: shape.flops() / seconds / 1e9,
        patches_per_s: shape.patches() as f64 / seconds,
    }
}

/// Times `engine` at `shape`: one warm-up (uploads and pipeline caches), then the median of
/// `reps` passes.
pub fn bench_engine(
    engine: &dyn ScoreEngine,
    shape: &BenchShape,
    reps: usize,
) -> Result<BenchRecord> {
    let inputs = BenchInputs::new(shape, 42)?;
    inputs.time(engine)?;
    let times = (0..reps.max(1))
        .map(|_| inputs.time(engine).map(|d| d.as_secs_f64()))
        .collect::<Result<Vec<_>>>()?;
    Ok(record(
        engine.kind().as_str(),
        &engine.describe(),
        shape,
        median(times),
    ))
}

/// Runs `python3 tools/numpy_baseline.py` on the same shapes; `Err` holds a one-line reason.
pub fn numpy_baseline(
    shapes: &[BenchShape],
    reps: usize,
) -> std::result::Result<Vec<BenchRecord>, String> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/numpy_baseline.py");
    let spec = serde_json::to_string(shapes).map_err(|e| e.to_string())?;
    let out = std::process::Command::new("python3")
        .arg(&script)
        .args([
            "--shapes-json",
            &spec,
            "--reps",
            &reps.to_string(),
            "--json",
            "-",
        ])
        .output()
        .map_err(|e| format!("cannot run python3: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(err.lines().last().unwrap_or("failed").to_string());
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("unreadable output: {e}"))
}

/// The shapes named in `names` (all of [`SHAPES`] when empty); `flag` names the source.
pub fn select_shapes(flag: &str, names: &[String]) -> Result<Vec<BenchShape>> {
    if names.is_empty() {
        return Ok(SHAPES.to_vec());
    }
    names
        .iter()
        .map(|name| {
            SHAPES
                .iter()
                .find(|s| s.name == name)
                .copied()
                .ok_or_else(|| {
                    let known: Vec<&str> = SHAPES.iter().map(|s| s.name).collect();
                    Error::config(flag, name, format!("known shapes: {}", known.join(", ")))
                })
        })
        .collect()
}
