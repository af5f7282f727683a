//! `reefscout evaluate` through the built binary: sharding merges byte-identically, resume
//! redoes no completed unit, a unit agrees with `simulate`/`run_species`, every bad
//! experiment file gets one line naming the key and the line, and a real single-node Slurm
//! runs the array and the dependent report.
//!
//! Sites are tiny synthetic reefs (10×10 cells, 9×9 patches, d=32) with 2 trials.

mod slurm;

use crate::common::{reefscout, tempdir};
use std::path::{Path, PathBuf};

const HEADER: &str = "site,species,init,sigma_target,sigma_context,tau,k,capacity,policy,context,time_pct,mean_pct,std_pct,trials,lookahead_horizon,lookahead_flat,lookahead_length_scale,gp_ucb_length_scale,gp_ucb_noise,gp_ucb_beta,candidates";

/// A small experiment: one sparse site, 3 species, 2 initial images, τ ∈ {5, 25}: 12 units.
pub(crate) const TINY: &str = r#"name = "tiny"
seed = 0
trials = 2
backend = "cpu"
initial_images = 2

[[site]]
name = "sparse"
synthetic = "sparse"
dim = 32
grid = 10
patch_side = 9

[sweep]
tau = [5, 25]
"#;

pub(crate) fn write_exp(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("exp.toml");
    std::fs::write(&p, text).unwrap();
    p
}

pub(crate) fn ok(args: &[&str]) -> String {
    let o = reefscout(args);
    assert!(
        o.status.success(),
        "reefscout {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `reefscout evaluate EXP --out OUT EXTRA…`, which must succeed; returns stdout.
pub(crate) fn evaluate_ok(exp: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&args)
}

fn units_in(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(out.join("units"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    v.sort();
    v
}

/// The whole experiment in one run, once for the tests that compare against it.
pub(crate) fn whole() -> &'static (tempfile::TempDir, Vec<u8>) {
    static RUN: std::sync::OnceLock<(tempfile::TempDir, Vec<u8>)> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tempdir();
        let exp = write_exp(dir.path(), TINY);
        let out = dir.path().join("out");
        evaluate_ok(&exp, &out, &[]);
        let csv = std::fs::read(out.join("results.csv")).unwrap();
        (dir, csv)
    })
}

#[test]
fn whole_run_writes_results_summary_figures_and_report() {
    let (dir, csv) = whole();
    let out = dir.path().join("out");
    let text = String::from_utf8(csv.clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], HEADER);
    // 12 units × 10 curves × 101 rows.
    assert_eq!(lines.len(), 1 + 12 * 10 * 101);
    assert_eq!(units_in(&out).len(), 12);
    for f in [
        "summary.json",
        "report.md",
        "reward_grid.png",
        "sensitivity.png",
        "fixed_vs_running.png",
        "sweep_tau.png",
        "heatmap_sparse_gorgonia.png",
        "scatter_sparse_gorgonia.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for claim in [
        "lawnmower at t=40",
        "Target alone",
        "Segmentation",
        "Running",
        "initial image",
    ] {
        assert!(md.contains(claim), "report.md lacks {claim}");
    }
    assert!(md.contains("**holds**") || md.contains("**fails**"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["format"], 2);
    assert_eq!(summary["complete"], 12);
    assert!(summary["stats"]["pairs_scored"].as_u64().unwrap() > 0);
    assert!(summary["units"][0]["curves"][0]["at"]["t40"]["mean_pct"].is_number());
    // Sorted: (site, species, init, …) never decreases along the rows.
    let keys: Vec<(String, String, u32)> = lines[1..]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), f[1].to_string(), f[2].parse().unwrap())
        })
        .collect();
    assert!(keys.windows(2).all(|w| w[0] <= w[1]));
    // The plan sees every unit done.
    let plan = evaluate_ok(&dir.path().join("exp.toml"), &out, &["--plan", "--json"]);
    let plan: serde_json::Value = serde_json::from_str(&plan).unwrap();
    assert_eq!(plan["units"], 12);
    assert_eq!(plan["done"], 12);
}

#[test]
fn shards_merge_byte_identical_and_split_evenly() {
    let (_, reference) = whole();
    for n in [1usize, 2, 3, 7] {
        let dir = tempdir();
        let exp = write_exp(dir.path(), TINY);
        let out = dir.path().join("out");
        let mut sizes = Vec::new();
        // Shards in reverse order, so the finish order differs from the unit order.
        for i in (0..n).rev() {
            let before = units_in_or_empty(&out);
            let shard = format!("{i}/{n}");
            let stdout = evaluate_ok(&exp, &out, &["--shard", &shard]);
            assert!(
                !out.join("results.csv").exists(),
                "a shard wrote a report: {stdout}"
            );
            sizes.push(units_in(&out).len() - before);
        }
        let (lo, hi) = (*sizes.iter().min().unwrap(), *sizes.iter().max().unwrap());
        assert!(hi - lo <= 1, "N={n}: shard sizes {sizes:?}");
        assert_eq!(sizes.iter().sum::<usize>(), 12);
        ok(&["evaluate", "report", out.to_str().unwrap()]);
        let merged = std::fs::read(out.join("results.csv")).unwrap();
        assert!(
            merged == *reference,
            "N={n}: merged results.csv differs from the whole run"
        );
    }
}

fn units_in_or_empty(out: &Path) -> usize {
    if out.join("units").is_dir() {
        units_in(out).len()
    } else {
        0
    }
}

#[test]
fn resume_after_a_partial_run_recomputes_nothing_done() {
    let (_, reference) = whole();
    let dir = tempdir();
    let exp = write_exp(dir.path(), TINY);
    let out = dir.path().join("out");
    let (e, o) = (exp.to_str().unwrap(), out.to_str().unwrap());
    ok(&["evaluate", e, "--out", o, "--shard", "1/3"]);
    let done = units_in(&out);
    assert_eq!(done.len(), 4);
    let stamp = |id: &str| {
        std::fs::metadata(out.join("units").join(id).join("unit.json"))
            .unwrap()
            .modified()
            .unwrap()
    };
    let before: Vec<_> = done.iter().map(|id| stamp(id)).collect();
    let stdout = ok(&["evaluate", e, "--out", o]);
    assert!(
        stdout.contains("computed 8 units, 4 already complete"),
        "{stdout}"
    );
    let after: Vec<_> = done.iter().map(|id| stamp(id)).collect();
    assert_eq!(before, after, "completed units were rewritten");
    assert!(std::fs::read(out.join("results.csv")).unwrap() == *reference);
    // A third run computes nothing.
    let stdout = ok(&["evaluate", e, "--out", o]);
    assert!(
        stdout.contains("computed 0 units, 12 already complete"),
        "{stdout}"
    );
}

#[test]
fn resume_after_a_kill_equals_one_run() {
    let (_, reference) = whole();
    let dir = tempdir();
    let exp = write_exp(dir.path(), TINY);
    let out = dir.path().join("out");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args([
            "evaluate",
            exp.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once the first unit is complete (or when it has finished).
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() && start.elapsed().as_secs() < 60 {
        if out.join("units").is_dir() && units_in(&out).len() >= 3 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
    let complete = units_in(&out).len();
    let stdout = evaluate_ok(&exp, &out, &[]);
    let expected = format!(
        "computed {} units, {complete} already complete",
        12 - complete
    );
    assert!(stdout.contains(&expected), "{stdout} (expected {expected})");
    assert!(std::fs::read(out.join("results.csv")).unwrap() == *reference);
}

#[test]
fn a_unit_agrees_with_run_species() {
    use reefscout::score::cpu::CpuEngine;
    use reefscout::sim::{hard_substrate_blocks, run_species, SimConfig};
    use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
    let (dir, _) = whole();
    let spec = SyntheticSpec {
        seed: 0,
        dim: 32,
        grid: 10,
        patch_side: 9,
        ..SyntheticSpec::new(SiteKind::Sparse)
    };
    let site = generate(&spec).unwrap();
    let mut cfg = SimConfig::new(32);
    cfg.trials = 2;
    let c = cfg.survey.context;
    cfg.survey.context =
        reefscout::survey::context::ContextParams::new(c.k(), c.capacity(), 25).unwrap();
    let hard = hard_substrate_blocks(&site, &cfg).unwrap();
    let run = run_species(&site, 1, &hard, &CpuEngine::default(), &cfg, &|_| {}).unwrap();
    let want = reefscout::report::csv::curves_csv(&run.curves);
    // The unit's curves.csv holds the results columns; drop the unit's own fields.
    let unit = dir
        .path()
        .join("out/units/sparse-orbicella-i0-st0.3-sc0.1-tau25-k25-m200/unit.json");
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(unit).unwrap()).unwrap();
    let mut got = Vec::new();
    for c in rec["curves"].as_array().unwrap() {
        let mean: Vec<f64> = serde_json::from_value(c["mean_pct"].clone()).unwrap();
        let std: Vec<f64> = serde_json::from_value(c["std_pct"].clone()).unwrap();
        got.push(reefscout::sim::curves::RewardCurve {
            site: "sparse".into(),
            species: "orbicella".into(),
            policy: reefscout::survey::policy::PolicyId::from_columns(
                c["policy"].as_str().unwrap(),
                c["context"].as_str().unwrap(),
            )
            .unwrap(),
            mean_pct: mean,
            std_pct: std,
            trials: c["trials"].as_u64().unwrap() as usize,
        });
    }
    assert_eq!(reefscout::report::csv::curves_csv(&got), want);
    assert_eq!(
        rec["clicks_image"].as_u64().unwrap() as usize,
        run.clicks.image
    );
}

/// Runs `evaluate` on a bad file and returns its stderr, which must be one error line.
fn refused(text: &str, out: Option<&Path>) -> String {
    let dir = tempdir();
    let exp = write_exp(dir.path(), text);
    let default_out = dir.path().join("out");
    let out = out.unwrap_or(&default_out);
    let o = reefscout(&[
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--plan",
    ]);
    assert!(!o.status.success(), "accepted:\n{text}");
    let err = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "not one line: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn bad_experiment_files_name_the_key_and_the_line() {
    let base = "name = \"bad\"\ntrials = 2\n\n[[site]]\nname = \"s\"\nsynthetic = \"sparse\"\n";
    let cases: Vec<(String, &[&str])> = vec![
        (format!("{base}colour = 3\n"), &["line 7", "colour"]),
        (
            format!("{base}[sweep]\ntau = []\n"),
            &["line 8", "sweep.tau", "empty"],
        ),
        (
            format!("{base}dir = \"x\"\n"),
            &["line 7", "site.dir", "not both"],
        ),
        (
            "name = \"bad\"\n[[site]]\nname = \"d\"\ndir = \"no/such/site\"\n".to_string(),
            &["line 4", "site.dir", "no/such/site"],
        ),
        (
            format!("{base}species = [\"gorgonia\", \"nemo\"]\n"),
            &["line 7", "site.species", "nemo"],
        ),
        (
            format!("{base}[sweep]\nk = [25]\ncapacity = [210]\n"),
            &["line 9", "sweep.capacity", "210"],
        ),
        (
            format!("{base}[sweep]\nsigma_context = [0.1, 1.5]\n"),
            &["line 8", "sweep.sigma_context", "1.5"],
        ),
        (
            format!("{base}[sweep]\nsigma_target = -0.2\n"),
            &["line 8", "sweep.sigma_target"],
        ),
        (
            base.replace("sparse", "reefy"),
            &["line 6", "site.synthetic", "reefy"],
        ),
    ];
    for (text, needles) in &cases {
        let err = refused(text, None);
        for n in *needles {
            assert!(err.contains(n), "error {err:?} lacks {n:?} for:\n{text}");
        }
    }
}

#[test]
fn a_dir_from_another_experiment_is_refused() {
    let (dir, _) = whole();
    let out = dir.path().join("out");
    let other = TINY.replace("tau = [5, 25]", "tau = [5, 100]");
    let d2 = tempdir();
    let exp = write_exp(d2.path(), &other);
    let o = reefscout(&[
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        "0/2",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("experiment.json") && err.contains("another experiment"),
        "{err}"
    );
}

#[test]
fn initial_cols_restricts_the_initial_images_and_is_validated() {
    let base = "name = \"cols\"\ntrials = 1\ninitial_images = 2\npolicies = [\"target:fixed\"]\n\n[[site]]\nname = \"drift\"\nsynthetic = \"drift\"\ndim = 16\ngrid = 10\npatch_side = 9\n";
    for (cols, needles) in [
        ("[5, 2]", &["line 12", "site.initial_cols", "exceeds"][..]),
        ("[0, 10]", &["line 12", "site.initial_cols", "outside"][..]),
        (
            "[3]",
            &["line 12", "site.initial_cols", "[first, last]"][..],
        ),
    ] {
        let err = refused(&format!("{base}initial_cols = {cols}\n"), None);
        for n in needles {
            assert!(err.contains(n), "{cols}: {err:?} lacks {n:?}");
        }
    }
    // Both initial images of every species lie in columns 0–6 (one image per cell here);
    // without the key, three of the six lie in column 8.
    let dir = tempdir();
    let exp = write_exp(dir.path(), &format!("{base}initial_cols = [0, 6]\n"));
    let out = dir.path().join("out");
    evaluate_ok(&exp, &out, &[]);
    let units = units_in(&out);
    assert_eq!(units.len(), 6, "{units:?}");
    for u in units {
        let rec: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("units").join(&u).join("unit.json")).unwrap(),
        )
        .unwrap();
        let image = rec["clicks_image"].as_u64().unwrap() as usize;
        assert!(
            image % 10 <= 6,
            "{u}: initial image {image} lies east of column 6"
        );
    }
}

#[test]
fn initial_image_policies_narrow_the_later_initial_images_only() {
    let base = "name = \"sens\"\ntrials = 2\ninitial_images = 2\npolicies = [\"lawnmower\", \"target:fixed\", \"target+ec:fixed\"]\n";
    let site = "\n[[site]]\nname = \"sparse\"\nsynthetic = \"sparse\"\ndim = 32\ngrid = 10\npatch_side = 9\nspecies = [\"gorgonia\"]\n";
    for (value, needles) in [
        ("[]", &["line 5", "initial_image_policies", "empty"][..]),
        (
            "[\"target+ec:sideways\"]",
            &["line 5", "initial_image_policies", "sideways"][..],
        ),
    ] {
        let err = refused(
            &format!("{base}initial_image_policies = {value}\n{site}"),
            None,
        );
        for n in needles {
            assert!(err.contains(n), "{value}: {err:?} lacks {n:?}");
        }
    }
    let run = |text: &str| {
        let dir = tempdir();
        let exp = write_exp(dir.path(), text);
        let out = dir.path().join("out");
        evaluate_ok(&exp, &out, &[]);
        let plan = evaluate_ok(&exp, &out, &["--plan", "--json"]);
        let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
        // No Running buffer ran, so the Running-against-Fixed finding has nothing to check
        // (it once compared the Fixed curve with itself).
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        let running = md
            .lines()
            .find(|l| l.contains("Running context is at least as good as Fixed"))
            .expect("the Running finding's row");
        assert!(running.contains("not checked"), "{running}");
        (
            csv,
            serde_json::from_str::<serde_json::Value>(&plan).unwrap(),
        )
    };
    let (all_csv, _) = run(&format!("{base}{site}"));
    let (narrow_csv, plan) = run(&format!(
        "{base}initial_image_policies = \"target+ec:fixed\"\n{site}"
    ));
    let rows = |csv: &str, init: &str| -> Vec<String> {
        csv.lines()
            .filter(|l| l.split(',').nth(2) == Some(init))
            .map(String::from)
            .collect()
    };
    // Initial image 0 runs every policy, exactly as without the key.
    assert_eq!(rows(&narrow_csv, "0"), rows(&all_csv, "0"));
    assert!(!rows(&all_csv, "0").is_empty());
    // Initial image 1 runs Target+EC (and the lawnmower, which every run holds), with the
    // same curves as when all ran beside them.
    let later = rows(&narrow_csv, "1");
    assert_eq!(later.len(), 2 * 101, "two curves of 101 rows");
    assert!(
        later
            .iter()
            .all(|l| l.contains(",target+ec,fixed,") || l.contains(",lawnmower,")),
        "{later:?}"
    );
    let same: Vec<String> = rows(&all_csv, "1")
        .into_iter()
        .filter(|l| l.contains(",target+ec,fixed,") || l.contains(",lawnmower,"))
        .collect();
    assert_eq!(later, same);
    // The plan counts each unit's own trials: 2 trials × 3 policies, then 2 × 2.
    let trials: Vec<u64> = plan["plan"]
        .as_array()
        .expect("a list of units")
        .iter()
        .map(|u| u["trials"].as_u64().unwrap())
        .collect();
    let mut sorted = trials.clone();
    sorted.sort();
    assert_eq!(sorted, vec![4, 6], "{plan}");
}

#[test]
fn a_sites_own_sigma_replaces_the_sweeps_and_equal_units_run_once() {
    let base = "name = \"own-sigma\"\ntrials = 1\npolicies = [\"target:fixed\"]\n\n[sweep]\nsigma_target = [0.3, 0.4]\n\n[[site]]\nname = \"a\"\nsynthetic = \"sparse\"\ndim = 16\ngrid = 10\npatch_side = 9\nspecies = [\"gorgonia\"]\n";
    let own = format!("{base}sigma_target = 0.5\nsigma_context = 0.45\n");
    let dir = tempdir();
    let exp = write_exp(dir.path(), &format!("{own}\n[[site]]\nname = \"b\"\nsynthetic = \"sparse\"\ndim = 16\ngrid = 10\npatch_side = 9\nspecies = [\"gorgonia\"]\n"));
    let plan = ok(&[
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        dir.path().join("o").to_str().unwrap(),
        "--plan",
        "--json",
    ]);
    let plan: serde_json::Value = serde_json::from_str(&plan).unwrap();
    let mut ids: Vec<&str> = plan["plan"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["id"].as_str().unwrap())
        .collect();
    ids.sort();
    // Site a: its own σ replaces both sweep points, so the two collapse into one unit;
    // site b sweeps σ_target as the file says.
    assert_eq!(
        ids,
        [
            "a-gorgonia-i0-st0.5-sc0.45-tau5-k25-m200",
            "b-gorgonia-i0-st0.3-sc0.1-tau5-k25-m200",
            "b-gorgonia-i0-st0.4-sc0.1-tau5-k25-m200",
        ]
    );
    let out = dir.path().join("out");
    evaluate_ok(&exp, &out, &[]);
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(
        csv.lines()
            .any(|l| l.starts_with("a,gorgonia,0,0.5,0.45,5,25,200,")),
        "{csv:.300}"
    );
    for (value, needle) in [
        ("1.5", "lies outside [0, 1]"),
        ("-0.1", "lies outside [0, 1]"),
    ] {
        let err = refused(&format!("{base}sigma_context = {value}\n"), None);
        for n in ["line 15", "site.sigma_context", needle] {
            assert!(err.contains(n), "{value}: {err:?} lacks {n:?}");
        }
    }
}

#[test]
fn planner_parameters_are_set_in_the_file_and_land_in_results_columns() {
    let base = "name = \"planners\"\ntrials = 2\npolicies = [\"lookahead:target:fixed\", \"gp-ucb:target:fixed\", \"target:fixed\"]\n\n[[site]]\nname = \"s\"\nsynthetic = \"sparse\"\ndim = 16\ngrid = 10\npatch_side = 9\nspecies = [\"gorgonia\"]\n";
    let run = |extra: &str| {
        let dir = tempdir();
        let exp = write_exp(dir.path(), &format!("{base}{extra}"));
        let out = dir.path().join("out");
        evaluate_ok(&exp, &out, &[]);
        std::fs::read_to_string(out.join("results.csv")).unwrap()
    };
    let field = |csv: &str, policy: &str, col: &str| -> String {
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let (p, c) = (
            header.iter().position(|h| *h == "policy").unwrap(),
            header.iter().position(|h| *h == col).unwrap(),
        );
        let row: Vec<&str> = lines
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|f| f[p] == policy)
            .unwrap();
        row[c].to_string()
    };
    let default = run("");
    assert_eq!(
        field(&default, "lookahead:target", "lookahead_horizon"),
        "4"
    );
    assert_eq!(field(&default, "gp-ucb:target", "gp_ucb_beta"), "2");
    // Empty where the planner takes none, so the header is the same for every experiment.
    assert_eq!(field(&default, "target", "lookahead_horizon"), "");
    assert_eq!(field(&default, "lookahead:target", "gp_ucb_beta"), "");
    let set =
        run("\n[planners.lookahead]\nhorizon = 2\nflat = 0.5\n\n[planners.gp-ucb]\nbeta = 0.5\n");
    assert_eq!(field(&set, "lookahead:target", "lookahead_horizon"), "2");
    assert_eq!(field(&set, "lookahead:target", "lookahead_flat"), "0.5");
    assert_eq!(field(&set, "gp-ucb:target", "gp_ucb_beta"), "0.5");
    assert_eq!(default.lines().next(), set.lines().next());
    let curve = |csv: &str, policy: &str| -> Vec<String> {
        csv.lines()
            .filter(|l| l.split(',').nth(8) == Some(policy))
            .map(|l| l.split(',').nth(11).unwrap().to_string())
            .collect()
    };
    // The parameters reach the planners: the greedy curve is the same, the others move.
    assert_eq!(curve(&default, "target"), curve(&set, "target"));
    assert_ne!(
        curve(&default, "gp-ucb:target"),
        curve(&set, "gp-ucb:target")
    );
    let err = refused(
        &format!("{base}\n[planners.lookahead]\nhorizon = 9\n"),
        None,
    );
    for n in ["planners.lookahead", "horizon", "1..=6"] {
        assert!(err.contains(n), "{err:?} lacks {n:?}");
    }
    let err = refused(&format!("{base}\n[planners.gp-ucb]\nkappa = 1\n"), None);
    assert!(err.contains("kappa"), "{err:?}");
}

#[test]
fn the_candidate_rule_is_a_sweep_key_with_its_own_units_curves_and_column() {
    let base = "name = \"rules\"\ntrials = 3\nbackend = \"cpu\"\npolicies = [\"target:fixed\", \"target+ec:fixed\"]\n\n[[site]]\nname = \"s\"\nsynthetic = \"sparse\"\ndim = 16\ngrid = 10\npatch_side = 9\nspecies = [\"gorgonia\"]\n";
    let dir = tempdir();
    let exp = write_exp(
        dir.path(),
        &format!("{base}\n[sweep]\ncandidates = [\"nearest\", \"random\"]\n"),
    );
    let out = dir.path().join("out");
    evaluate_ok(&exp, &out, &[]);
    let units = units_in(&out);
    assert_eq!(units.len(), 2, "{units:?}");
    assert!(units.iter().any(|u| u.ends_with("-crandom")), "{units:?}");
    assert!(units.iter().any(|u| !u.contains("-c")), "{units:?}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some(HEADER));
    let curve = |rule: &str, policy: &str| -> Vec<String> {
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[f.len() - 1] == rule && f[8] == policy)
            .map(|f| f[11].to_string())
            .collect()
    };
    for policy in ["target", "target+ec"] {
        let (near, random) = (curve("nearest", policy), curve("random", policy));
        assert_eq!((near.len(), random.len()), (101, 101), "{policy}");
        // Each cell is covered by up to nine images, so another image is usually seen.
        assert_ne!(near, random, "{policy}");
    }
    // The nearest unit is the one an experiment without the key runs, byte for byte.
    let plain_dir = tempdir();
    let plain = write_exp(plain_dir.path(), base);
    let plain_out = plain_dir.path().join("out");
    evaluate_ok(&plain, &plain_out, &[]);
    let plain_csv = std::fs::read_to_string(plain_out.join("results.csv")).unwrap();
    let nearest_rows: Vec<&str> = csv.lines().filter(|l| l.ends_with(",nearest")).collect();
    assert_eq!(nearest_rows, plain_csv.lines().skip(1).collect::<Vec<_>>());
    // The random draw is seeded: a second run, sharded, gives the same bytes.
    let again = dir.path().join("again");
    for shard in ["0/2", "1/2"] {
        evaluate_ok(&exp, &again, &["--shard", shard]);
    }
    ok(&["evaluate", "report", again.to_str().unwrap()]);
    assert_eq!(
        std::fs::read_to_string(again.join("results.csv")).unwrap(),
        csv
    );

    let err = refused(
        &format!("{base}\n[sweep]\ncandidates = [\"closest\"]\n"),
        None,
    );
    for n in ["sweep.candidates", "closest", "nearest or random", "line"] {
        assert!(err.contains(n), "{err:?} lacks {n:?}");
    }
}
