//! `reefscout bench`: times the fused scoring (GEMM, max, threshold, argmax, counts) on
//! every available backend at the named shapes of [`SHAPES`](crate::score::bench::SHAPES),
//! the one table the criterion benches use too, optionally beside a numpy baseline measured
//! in the same run.

use super::args::{choice, list_text};
use crate::score::backend::{make_engine, BackendChoice};
use crate::score::bench::{
    bench_engine, numpy_baseline, select_shapes, Baseline, BenchRecord, DEFAULT_BACKENDS,
    DEFAULT_REPS,
};
use crate::score::ScoreEngine;
use crate::util::atomic::write_atomic;
use crate::Error;
use std::path::PathBuf;
use std::sync::OnceLock;

/// `--backends`' default as typed, `cpu,gpu`: [`DEFAULT_BACKENDS`].
fn backends_default() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| list_text(DEFAULT_BACKENDS))
}

#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Backends to time, comma-separated (`cpu`, `gpu`; `gpu` uses any adapter, lavapipe
    /// included, and is skipped with a notice where none exists). Default: both.
    #[arg(long, value_delimiter = ',', value_parser = choice::<BackendChoice>(), default_value = backends_default())]
    pub backends: Vec<BackendChoice>,
    /// Only the shapes with these names (default: every shape of the table).
    #[arg(long, value_delimiter = ',')]
    pub shapes: Vec<String>,
    /// Timed passes per shape and backend, after one untimed warm-up (default 5).
    #[arg(long, default_value_t = DEFAULT_REPS)]
    pub reps: usize,
    /// Also time a baseline in the same run.
    #[arg(long, value_parser = choice::<Baseline>())]
    pub baseline: Option<Baseline>,
    /// Write the records as a JSON list to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let shapes = select_shapes("--shapes", &args.shapes)?;
    if args.reps == 0 {
        return Err(Error::config("--reps", 0, "need at least one timed pass").into());
    }
    let mut engines: Vec<Box<dyn ScoreEngine>> = Vec::new();
    for &b in &args.backends {
        match b {
            BackendChoice::Auto => {
                let (e, notice) = make_engine(b)?;
                if let Some(n) = notice {
                    eprintln!("{n}");
                }
                engines.push(e);
            }
            BackendChoice::Cpu | BackendChoice::CpuF32 | BackendChoice::Gpu => match make_engine(b)
            {
                Ok((e, _)) => engines.push(e),
                Err(e) if b == BackendChoice::Gpu => eprintln!("notice: gpu skipped: {e}"),
                Err(e) => return Err(e.into()),
            },
        }
    }
    let mut records = Vec::new();
    for shape in &shapes {
        for e in &engines {
            records.push(bench_engine(e.as_ref(), shape, args.reps)?);
        }
    }
    if args.baseline == Some(Baseline::Numpy) {
        match numpy_baseline(&shapes, args.reps) {
            Ok(r) => records.extend(r),
            Err(why) => eprintln!("notice: numpy baseline skipped: {why}"),
        }
    }
    print_table(&records);
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&records)?;
        write_atomic(path, (text + "\n").as_bytes())?;
    }
    Ok(())
}

fn print_table(records: &[BenchRecord]) {
    println!(
        "{:<10} {:<7} {:>7} {:>4} {:>4} {:>9} {:>8} {:>12}  adapter",
        "shape", "backend", "N", "d", "M", "ms", "GFLOP/s", "patches/s"
    );
    for r in records {
        println!(
            "{:<10} {:<7} {:>7} {:>4} {:>4} {:>9.2} {:>8.1} {:>12.0}  {}",
            r.shape,
            r.backend,
            r.patches,
            r.d,
            r.exemplars,
            r.seconds * 1e3,
            r.gflops,
            r.patches_per_s,
            r.adapter
        );
    }
}
