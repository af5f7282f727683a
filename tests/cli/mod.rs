//! `reefscout demo` end to end through the built binary: determinism of `curves.csv` for a
//! seed, its exact header, rows and names, `summary.json` and the PNGs, and one-line errors
//! without a backtrace or a `summary.json` on bad input; [`defaults`] checks every command's
//! `--help` defaults against the library's.
//!
//! Each demo run is one sparse site on a 12×12 grid with 25×25 patches at d=16 and 2
//! trials (about a second); the seed-0 run is shared by the tests that only read its outputs.

mod defaults;

use crate::common::{reefscout, tempdir, CONFIGS};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;
use tempfile::TempDir;

const HEADER: &str = "site,species,policy,context,time_pct,mean_pct,std_pct,trials";
const SPECIES: [&str; 3] = ["gorgonia", "orbicella", "antillogorgia"];
const TRIALS: &str = "2";

/// Runs the demo into `dir/out` and returns the output directory and the process output.
fn demo(dir: &Path, seed: u64) -> (PathBuf, Output) {
    demo_on(dir, seed, "cpu")
}

fn demo_on(dir: &Path, seed: u64, backend: &str) -> (PathBuf, Output) {
    let out = dir.join(format!("out-{backend}"));
    let seed = seed.to_string();
    let o = reefscout(&[
        "demo",
        "--out",
        out.to_str().unwrap(),
        "--seed",
        &seed,
        "--trials",
        TRIALS,
        "--dim",
        "16",
        "--grid",
        "12",
        "--patch-side",
        "25",
        "--sites",
        "sparse",
        "--backend",
        backend,
    ]);
    assert!(
        o.status.success(),
        "demo --seed {seed} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    (out, o)
}

/// The seed-0 demo, run once for every test that reads it.
fn seed0() -> &'static (TempDir, PathBuf, Output) {
    static RUN: OnceLock<(TempDir, PathBuf, Output)> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tempdir();
        let (out, o) = demo(dir.path(), 0);
        (dir, out, o)
    })
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

#[test]
fn demo_same_seed_same_curves_other_seed_other_curves() {
    let (_, out0, _) = seed0();
    let a = read(&out0.join("curves.csv"));
    let dir = tempdir();
    let (out, _) = demo(dir.path(), 0);
    let b = read(&out.join("curves.csv"));
    assert!(a == b, "seed 0 twice gave different curves.csv");
    let dir1 = tempdir();
    let (out1, _) = demo(dir1.path(), 1);
    let c = read(&out1.join("curves.csv"));
    assert!(a != c, "seeds 0 and 1 gave the same curves.csv");
    assert_eq!(
        a.iter().filter(|&&b| b == b'\n').count(),
        c.iter().filter(|&&b| b == b'\n').count(),
        "same layout for another seed"
    );
}

#[test]
fn demo_curves_csv_has_the_header_rows_and_names() {
    let (_, out, _) = seed0();
    let text = String::from_utf8(read(&out.join("curves.csv"))).expect("UTF-8 CSV");
    assert!(text.ends_with('\n'));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(HEADER));
    // (site, species, policy, context) → rows in order.
    let mut curves: BTreeMap<(String, String, String, String), Vec<Vec<String>>> = BTreeMap::new();
    for (k, line) in lines.enumerate() {
        let f: Vec<String> = line.split(',').map(str::to_string).collect();
        assert_eq!(f.len(), 8, "row {k}: {line}");
        curves
            .entry((f[0].clone(), f[1].clone(), f[2].clone(), f[3].clone()))
            .or_default()
            .push(f);
    }
    // The sparse site, and the rendered-imagery site where ONNX Runtime was found.
    let sites: &[&str] = if curves.keys().any(|k| k.0 == "rendered-sparse") {
        &["sparse", "rendered-sparse"]
    } else {
        &["sparse"]
    };
    let want: BTreeSet<(String, String, String, String)> = sites
        .iter()
        .flat_map(|&site| SPECIES.iter().map(move |s| (site, s)))
        .flat_map(|(site, s)| {
            CONFIGS
                .iter()
                .map(move |(p, c)| (site.into(), s.to_string(), p.to_string(), c.to_string()))
        })
        .collect();
    let got: BTreeSet<_> = curves.keys().cloned().collect();
    assert_eq!(got, want, "one curve per species and configuration");
    for (key, rows) in &curves {
        assert_eq!(rows.len(), 101, "{key:?}: rows");
        let mut last = 0.0f64;
        for (t, f) in rows.iter().enumerate() {
            assert_eq!(f[4], t.to_string(), "{key:?}: time_pct in order");
            let mean: f64 = f[5].parse().unwrap();
            let std: f64 = f[6].parse().unwrap();
            assert!((0.0..=100.0).contains(&mean), "{key:?} t={t}: mean {mean}");
            assert!(mean >= last, "{key:?} t={t}: mean decreases");
            assert!(std >= 0.0, "{key:?} t={t}: std {std}");
            let want_trials = if key.2 == "lawnmower" { "1" } else { TRIALS };
            assert_eq!(f[7], want_trials, "{key:?}: trials");
            if TRIALS == "1" {
                assert_eq!(f[6], "0.0000", "{key:?}: one trial has no spread");
            }
            last = mean;
        }
        assert_eq!(rows[0][5], "0.0000", "{key:?}: nothing sampled at time 0");
        if key.2 == "lawnmower" {
            assert_eq!(
                rows[100][5], "100.0000",
                "{key:?}: the lawnmower ends at 100%"
            );
        }
    }
}

#[test]
fn demo_writes_summary_json_and_pngs() {
    let (_, out, o) = seed0();
    let json: serde_json::Value =
        serde_json::from_slice(&read(&out.join("summary.json"))).expect("summary.json parses");
    assert_eq!(json["seed"], 0);
    assert_eq!(json["trials"], TRIALS.parse::<u64>().unwrap());
    assert_eq!(json["format"], 2);
    let names: Vec<&str> = json["sites"]
        .as_array()
        .expect("sites is an array")
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["sparse", "rendered-sparse"]);
    assert_eq!(json["sites"][0]["dim"], 16);
    assert_eq!(json["sites"][0]["sigma"], serde_json::json!([0.3, 0.1]));
    assert_eq!(json["sites"][1]["sigma"], serde_json::json!([0.5, 0.5]));
    let runs = json["runs"].as_array().expect("runs is an array");
    // The sparse site, then (where ONNX Runtime is found) the rendered-imagery site.
    let imagery = json["sites"][1]["skipped"].is_null();
    if !imagery {
        assert!(std::env::var_os("CI").is_none(), "imagery skipped under CI");
    }
    let sites: &[&str] = if imagery {
        &["sparse", "rendered-sparse"]
    } else {
        &["sparse"]
    };
    assert_eq!(runs.len(), 3 * sites.len(), "one run per site and species");
    for (k, run) in runs.iter().enumerate() {
        let (site, species) = (sites[k / 3], SPECIES[k % 3]);
        assert_eq!(
            (run["site"].as_str(), run["species"].as_str()),
            (Some(site), Some(species))
        );
        assert_eq!(run["curves"].as_array().map(Vec::len), Some(CONFIGS.len()));
        for kind in ["reward", "heatmap", "scatter"] {
            let png = read(&out.join(format!("{kind}_{site}_{species}.png")));
            assert!(
                png.len() > 1000,
                "{kind} {site} {species}: PNG of {} bytes",
                png.len()
            );
            assert_eq!(
                &png[..8],
                b"\x89PNG\r\n\x1a\n",
                "{kind} {species}: not a PNG"
            );
        }
        let fit = &run["monotonicity"];
        let cells = if site == "sparse" { 12 * 12 } else { 15 * 15 };
        assert!(fit["slope"].is_number(), "{site} {species}: {fit}");
        assert_eq!(fit["n"], cells, "{site} {species}: one point per cell");
    }
    if imagery {
        assert_eq!(json["sites"][1]["dim"], 48);
        assert_eq!(json["sites"][1]["patches_per_image"], 18 * 18);
        // The rendered site's heatmaps carry its orthomosaic: four panels, not three.
        let h = image::open(out.join("heatmap_rendered-sparse_gorgonia.png")).unwrap();
        let s = image::open(out.join("heatmap_sparse_gorgonia.png")).unwrap();
        assert!(h.width() > s.width(), "{} vs {}", h.width(), s.width());
        assert!(out
            .join("rendered-sparse/site/embeddings.safetensors")
            .is_file());
    }
    // The reward figures are evaluate's panels: a row per site, a column per species.
    let panel = image::open(out.join("reward_sparse_gorgonia.png")).unwrap();
    for grid in ["reward_grid.png", "fixed_vs_running.png"] {
        let g = image::open(out.join(grid)).unwrap();
        assert_eq!(
            (g.width(), g.height()),
            (3 * panel.width(), sites.len() as u32 * panel.height()),
            "{grid}"
        );
    }
    // No temp files are left behind by the atomic writes.
    let names: Vec<String> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    // Quiet on a non-terminal: nothing on stderr but notices; the table on stdout.
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.lines().all(|l| l.starts_with("notice: ")),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("target+ec"), "{stdout}");
}

#[test]
fn demo_bad_input_is_one_line_without_backtrace_or_summary() {
    for bad in [["--trials", "0"], ["--dim", "0"]] {
        let dir = tempdir();
        let out = dir.path().join("out");
        let mut args = vec!["demo", "--out", out.to_str().unwrap(), "--sites", "sparse"];
        args.extend(bad);
        let o = reefscout(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{bad:?} succeeded");
        assert_eq!(o.status.code(), Some(1), "{bad:?}: exit code ({stderr})");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{bad:?}: {stderr}");
        assert!(stderr.starts_with("error:"), "{bad:?}: {stderr}");
        assert!(
            stderr.contains(bad[0].trim_start_matches('-')),
            "{bad:?}: {stderr}"
        );
        assert!(
            !stderr.contains("panicked") && !stderr.contains("backtrace"),
            "{bad:?}: {stderr}"
        );
        assert!(
            !out.join("summary.json").exists(),
            "{bad:?}: summary.json written"
        );
    }
}

#[cfg(feature = "gpu")]
#[test]
fn demo_curves_are_identical_on_cpu_and_gpu() {
    let dir = tempdir();
    let (cpu, _) = demo_on(dir.path(), 3, "cpu");
    let (gpu, o) = demo_on(dir.path(), 3, "gpu");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("engine: gpu"), "{stdout}");
    assert_eq!(
        read(&cpu.join("curves.csv")),
        read(&gpu.join("curves.csv")),
        "curves.csv differs between the cpu and gpu backends"
    );
}

#[cfg(feature = "gpu")]
#[test]
fn demo_auto_backend_gives_one_notice_on_a_cpu_adapter() {
    let dir = tempdir();
    let (_, o) = demo_on(dir.path(), 0, "auto");
    let stderr = String::from_utf8_lossy(&o.stderr);
    // lavapipe is the only adapter in CI: auto falls back to the CPU engine and says so once
    // (other notices are about the runs, e.g. a short context buffer on the imagery site).
    let backend: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("adapter") || l.contains("backend"))
        .collect();
    assert_eq!(backend.len(), 1, "{stderr}");
    assert!(
        backend[0].starts_with("notice: no hardware GPU adapter"),
        "{stderr}"
    );
    assert!(
        stderr.lines().all(|l| l.starts_with("notice: ")),
        "{stderr}"
    );
}

/// The rows of a `curves.csv` or `results.csv` as the demo's columns (site, species,
/// policy, context, time, mean, std, trials), sorted.
fn curve_rows(csv: &str, columns: &[&str]) -> Vec<Vec<String>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at: Vec<usize> = columns
        .iter()
        .map(|c| {
            header
                .iter()
                .position(|h| h == c)
                .unwrap_or_else(|| panic!("no {c}"))
        })
        .collect();
    let mut rows: Vec<Vec<String>> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            at.iter().map(|&i| f[i].to_string()).collect()
        })
        .collect();
    rows.sort();
    rows
}

#[test]
fn evaluate_on_the_demo_preset_gives_the_demos_curves() {
    let (_, out, _) = seed0();
    let demo_csv = String::from_utf8(read(&out.join("curves.csv"))).unwrap();
    // experiments/demo.toml with the test demo's flags written into it.
    let mut text = include_str!("../../experiments/demo.toml").to_string();
    for (from, to) in [
        ("trials = 15", "trials = 2"),
        (
            "[[site]]\nname = \"uniform\"\nsynthetic = \"uniform\"\n\n",
            "",
        ),
        (
            "synthetic = \"sparse\"\n",
            "synthetic = \"sparse\"\ndim = 16\ngrid = 12\npatch_side = 25\n",
        ),
    ] {
        assert!(text.contains(from), "experiments/demo.toml lacks {from:?}");
        text = text.replacen(from, to, 1);
    }
    let dir = tempdir();
    let exp = dir.path().join("demo.toml");
    std::fs::write(&exp, &text).unwrap();
    let skipped = !demo_csv.contains("rendered-sparse");
    if skipped {
        // The demo skipped its rendered site (no ONNX Runtime): so must the comparison.
        assert!(std::env::var_os("CI").is_none(), "imagery skipped under CI");
        let at = text.find("[[site]]\nname = \"rendered-sparse\"").unwrap();
        text.truncate(at);
        std::fs::write(&exp, &text).unwrap();
    }
    let eval = dir.path().join("eval");
    let o = reefscout(&[
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        eval.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = std::fs::read_to_string(eval.join("results.csv")).unwrap();
    let want = curve_rows(&demo_csv, &HEADER.split(',').collect::<Vec<_>>());
    let got = curve_rows(
        &results,
        &[
            "site", "species", "policy", "context", "time_pct", "mean_pct", "std_pct", "trials",
        ],
    );
    assert_eq!(got.len(), want.len());
    assert!(got == want, "evaluate's curves differ from the demo's");
}

/// A build without a feature refuses what needs it in one line, naming the feature.
#[cfg(not(all(feature = "gpu", feature = "label")))]
#[test]
fn a_command_that_needs_a_left_out_feature_refuses_in_one_line() {
    let dir = tempdir();
    let out = dir.path().join("out");
    let mut refusals = Vec::new();
    if cfg!(not(feature = "gpu")) {
        let args = ["demo", "--out", out.to_str().unwrap(), "--backend", "gpu"];
        let want = "error: invalid setting --backend=gpu: this reefscout was built without the gpu feature";
        refusals.push((reefscout(&args), want));
    }
    if cfg!(not(feature = "label")) {
        let args = ["label", "--site", "x"];
        let want = "error: label: this reefscout was built without the label feature";
        refusals.push((reefscout(&args), want));
    }
    for (o, want) in refusals {
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        assert_eq!(stderr.trim_end(), want);
    }
    assert!(!out.exists());
}
