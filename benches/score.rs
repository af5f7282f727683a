//! Criterion benches of the fused scoring on every available backend, at the shapes of
//! `reefscout::score::bench::SHAPES` (the table `reefscout bench` uses). Each sample times
//! whole `score` calls, which wait for the device before returning; the backend is part
//! of the benchmark id, and throughput is in patches.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use reefscout::score::backend::{make_engine, BackendChoice};
use reefscout::score::bench::{BenchInputs, SHAPES};
use reefscout::score::ScoreEngine;
use std::time::Duration;

fn engines() -> Vec<Box<dyn ScoreEngine>> {
    let mut v = vec![make_engine(BackendChoice::Cpu).expect("cpu engine").0];
    match make_engine(BackendChoice::Gpu) {
        Ok((e, _)) => v.push(e),
        Err(e) => eprintln!("gpu benches skipped: {e}"),
    }
    v
}

fn fused_score(c: &mut Criterion) {
    let engines = engines();
    let mut group = c.benchmark_group("fused_score");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(3));
    for shape in &SHAPES {
        let inputs = BenchInputs::new(shape, 42).expect("bench inputs");
        group.throughput(Throughput::Elements(shape.patches() as u64));
        for e in &engines {
            let id = BenchmarkId::new(e.kind().as_str(), shape.name);
            inputs.time(e.as_ref()).expect("warm-up pass"); // uploads the store once
            group.bench_function(id, |b| {
                b.iter_custom(|iters| {
                    (0..iters)
                        .map(|_| inputs.time(e.as_ref()).expect("timed pass"))
                        .sum()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, fused_score);
criterion_main!(benches);
