//! Times the CPU engine's GEMM kernels against each other on one thread, interleaved, at
//! the scoring shapes (a 512-row chunk of one image against 25 and 225 exemplars).
//!
//!     cargo run --release --example gemm_kernels [reps]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reefscout::score::gemm::{gemm_nt_with, GemmKernel};
use std::time::Instant;

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let kernels: Vec<GemmKernel> = [GemmKernel::Packing, GemmKernel::Avx2Fma]
        .into_iter()
        .filter(|k| k.available())
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    println!("rows     k     n  kernel            GFLOP/s (best of 3 rounds of {reps})");
    for &(rows, k, n) in &[
        (512, 768, 25),
        (345, 768, 25),
        (512, 768, 225),
        (512, 384, 25),
    ] {
        let a: Vec<f32> = (0..rows * k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..n * k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut c = vec![0.0f32; rows * n];
        let mut best = vec![0.0f64; kernels.len()];
        for _round in 0..3 {
            for (slot, &kernel) in kernels.iter().enumerate() {
                let t = Instant::now();
                for _ in 0..reps {
                    gemm_nt_with(kernel, &a, &b, rows, n, k, &mut c);
                }
                let gflops = 2.0 * (rows * n * k * reps) as f64 / t.elapsed().as_secs_f64() / 1e9;
                best[slot] = best[slot].max(gflops);
            }
        }
        for (kernel, g) in kernels.iter().zip(&best) {
            println!("{rows:4} {k:5} {n:5}  {:16} {g:8.1}", kernel.as_str());
        }
    }
}
