//! The simulator at scale: the pair-score cache's byte cap evicts and re-scores without
//! changing a result, and a bad `--cache-mib` is refused with one line naming the flag.

use crate::common::{reefscout, tempdir};
use rand::{Rng, SeedableRng};
use reefscout::report::csv::curves_csv;
use reefscout::score::cosine_f64;
use reefscout::score::cpu::CpuEngine;
use reefscout::score::decide::{max_cosine_f64, sq_norm_f64};
use reefscout::sim::{hard_substrate_blocks, run_species, SimConfig, SpeciesRun};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};

fn run(cache_bytes: usize, species: usize) -> SpeciesRun {
    let site = generate(&SyntheticSpec {
        seed: 3,
        dim: 32,
        grid: 10,
        patch_side: 9,
        ..SyntheticSpec::new(SiteKind::Sparse)
    })
    .unwrap();
    let mut cfg = SimConfig::new(32);
    cfg.trials = 6;
    cfg.cache_bytes = cache_bytes;
    let hard = hard_substrate_blocks(&site, &cfg).unwrap();
    run_species(&site, species, &hard, &CpuEngine::default(), &cfg, &|_| {}).unwrap()
}

#[test]
fn a_tiny_cache_cap_gives_the_same_curves_paths_and_maps() {
    for species in 0..3 {
        let full = run(SimConfig::new(32).cache_bytes, species);
        // About 20 pairs of 81 patches: far below one step's working set.
        let tiny = run(8 << 10, species);
        assert_eq!(full.stats.evicted, 0, "the default cap holds a small site");
        assert!(
            tiny.stats.evicted > 0,
            "species {species}: the tiny cap evicts"
        );
        assert!(
            tiny.stats.pairs_scored > full.stats.pairs_scored,
            "species {species}: evicted pairs are scored again ({} vs {})",
            tiny.stats.pairs_scored,
            full.stats.pairs_scored
        );
        assert_eq!(curves_csv(&tiny.curves), curves_csv(&full.curves));
        assert_eq!(tiny.paths, full.paths);
        assert_eq!(tiny.maps, full.maps);
        assert_eq!(tiny.context_sample, full.context_sample);
        assert_eq!(tiny.stats.samples, full.stats.samples);
    }
}

#[test]
fn a_cache_cap_below_one_mib_is_refused_by_flag() {
    let dir = tempdir();
    let out = dir.path().join("out");
    let o = reefscout(&[
        "demo",
        "--out",
        out.to_str().unwrap(),
        "--cache-mib",
        "0",
        "--no-imagery",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--cache-mib"), "{err}");
    assert!(!out.exists(), "refused before any work");
    // simulate and evaluate refuse it the same way, before reading the site or the file's
    // sites.
    let exp = dir.path().join("exp.toml");
    std::fs::write(
        &exp,
        "name = \"x\"\n[[site]]\nname = \"s\"\nsynthetic = \"sparse\"\n",
    )
    .unwrap();
    let out_s = out.to_str().unwrap();
    for args in [
        vec![
            "simulate",
            "--site",
            "no-such-dir",
            "--species",
            "x",
            "--out",
            out_s,
        ],
        vec!["evaluate", exp.to_str().unwrap(), "--out", out_s],
    ] {
        let mut args = args;
        args.extend(["--cache-mib", "0"]);
        let o = reefscout(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains("--cache-mib"), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?}: refused before any work");
    }
}

/// The simulator's f64 re-decision sums several exemplars at once; every cosine must stay
/// bit-identical to the reference's `cosine_f64`, so decisions do too.
#[test]
fn max_cosine_is_bit_identical_to_cosine_f64() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for (dim, m) in [(1usize, 1usize), (7, 3), (48, 8), (384, 25), (768, 17)] {
        let x: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let mut rows: Vec<f32> = (0..m * dim)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        rows[..dim].iter_mut().for_each(|v| *v = 0.0); // a zero row: cosine 0
        let qq: Vec<f64> = rows.chunks_exact(dim).map(sq_norm_f64).collect();
        let cos: Vec<f64> = rows.chunks_exact(dim).map(|q| cosine_f64(&x, q)).collect();
        let want = cos.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let got = max_cosine_f64(&x, sq_norm_f64(&x), &rows, &qq).unwrap();
        assert_eq!(got.to_bits(), want.to_bits(), "dim {dim}, m {m}");
        // Each row alone too, so a wrong row cannot hide behind the max.
        for (j, &c) in cos.iter().enumerate() {
            let one = max_cosine_f64(
                &x,
                sq_norm_f64(&x),
                &rows[j * dim..(j + 1) * dim],
                &qq[j..=j],
            );
            assert_eq!(
                one.map(f64::to_bits),
                Some(c.to_bits()),
                "dim {dim}, row {j}"
            );
        }
    }
    assert_eq!(max_cosine_f64(&[1.0], 1.0, &[], &[]), None);
}
