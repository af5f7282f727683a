//! The survey core as the vehicle runs it: one `Survey` through the direct scorer replays
//! the lockstep simulator's trials exactly; a planner added in one file runs in the
//! simulator unchanged; and `reefscout online` replays a `simulate --trajectories` path on a
//! rendered site directory, embeds an image outside the store, and answers bad lines with
//! error lines.

use reefscout::score::cpu::CpuEngine;
use reefscout::sim::{
    hard_substrate_blocks, initial_sample, run_species, species_key, start_cell, summarise,
    SimConfig,
};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
use reefscout::site::{Cell, Grid, Site};
use reefscout::survey::context::ContextParams;
use reefscout::survey::planner::{PlanInput, Planner, PlannerKind};
use reefscout::survey::policy::{Policy, PolicyId, Signal, StuckRule};
use reefscout::survey::scorer::DirectScorer;
use reefscout::survey::Survey;
use std::sync::{Arc, OnceLock};

fn small_site() -> &'static Site {
    static SITE: OnceLock<Site> = OnceLock::new();
    SITE.get_or_init(|| {
        generate(&SyntheticSpec {
            grid: 10,
            patch_side: 13,
            dim: 32,
            ..SyntheticSpec::new(SiteKind::Sparse)
        })
        .unwrap()
    })
}

/// Drives one `Survey` over `site` through a [`DirectScorer`], as the vehicle would, for
/// trial `k` of `policy`; returns the path and the cumulative first-visit reward.
fn replay(
    site: &Site,
    species: usize,
    policy: &Policy,
    cfg: &SimConfig,
    clicks: &reefscout::survey::clicks::Clicks,
    hard: &[u32],
    k: usize,
) -> (Vec<Cell>, Vec<f64>) {
    let engine = CpuEngine::default();
    let key = species_key(cfg.seed, site, species);
    let mut scorer = DirectScorer::new(
        &engine,
        &site.store,
        clicks.exemplars(&site.store).unwrap(),
        cfg.thresholds,
        key,
        cfg.survey.context.k(),
    )
    .unwrap()
    .with_hard_blocks(hard.to_vec())
    .unwrap();
    let initial = initial_sample(&mut scorer, clicks).unwrap();
    let grid = site.grid;
    let start = policy
        .planner
        .fixed_start(&grid)
        .unwrap_or_else(|| start_cell(&grid, &key, k));
    let rng = key.rng(&policy.id.stream_name(), k as u64);
    let mut survey = Survey::new(grid, start, policy, cfg.survey, initial, rng).unwrap();
    let (mut path, mut cum) = (Vec::new(), vec![0.0]);
    for t in 0..grid.cells() {
        let here = survey.position();
        let gain = if survey.is_visited(here) {
            0.0
        } else {
            site.gt(grid.index(here), species)
        };
        cum.push(cum.last().unwrap() + gain);
        path.push(here);
        if t + 1 == grid.cells() {
            break;
        }
        let image = site.candidate[grid.index(here)];
        survey.observe(&mut scorer, image).unwrap();
    }
    (path, cum)
}

#[test]
fn one_survey_through_the_direct_scorer_replays_each_lockstep_trial() {
    let site = small_site();
    let mut cfg = SimConfig::new(site.store.dim());
    cfg.trials = 3;
    cfg.survey.context = ContextParams::new(10, 30, cfg.survey.context.tau()).unwrap();
    // The non-myopic planners replay the same way.
    let extra = [
        "lookahead:target+ec:running",
        "gp-ucb:target",
        "gp-ucb:target+ec:fixed",
        "ec:running-novel",
        "target+ec:running-keep",
    ];
    let more = reefscout::survey::policy::parse_policies(&extra.map(String::from)).unwrap();
    cfg.policies.extend(more.into_iter().skip(1));
    let hard = hard_substrate_blocks(site, &cfg).unwrap();
    let engine = CpuEngine::default();
    for species in 0..site.species.len() {
        let run = run_species(site, species, &hard, &engine, &cfg, &|_| {}).unwrap();
        for policy in &cfg.policies {
            let mut cums = Vec::new();
            for path in run.paths.iter().filter(|p| p.policy == policy.id) {
                let (got, cum) =
                    replay(site, species, policy, &cfg, &run.clicks, &hard, path.trial);
                assert_eq!(
                    got, path.cells,
                    "species {species} {} trial {}",
                    policy.id, path.trial
                );
                cums.push(cum);
            }
            let runs: Vec<&[f64]> = cums.iter().map(|c| c.as_slice()).collect();
            let (mean, std) = summarise(&runs, site.gt_total(species));
            let curve = run.curves.iter().find(|c| c.policy == policy.id).unwrap();
            assert_eq!(
                (mean, std),
                (curve.mean_pct.clone(), curve.std_pct.clone()),
                "{}",
                policy.id
            );
        }
        assert!(
            run.stats.pushes > 0,
            "species {species}: the running buffers never updated"
        );
    }
}

/// A planner added in one file: sweep east along the row, then step south.
#[derive(Debug)]
struct EastThenSouth;

impl PlannerKind for EastThenSouth {
    fn name(&self) -> &'static str {
        "east-then-south"
    }
    fn build(&self, _grid: &Grid, _stuck: StuckRule) -> Box<dyn Planner> {
        Box::new(EastThenSouth)
    }
    fn state_bytes(&self, _grid: &Grid) -> u128 {
        0
    }
}

impl Planner for EastThenSouth {
    fn next(&mut self, input: &PlanInput<'_>, _rng: &mut rand_chacha::ChaCha8Rng) -> Cell {
        let g = input.grid;
        let h = input.here;
        if h.col + 1 < g.cols {
            Cell {
                col: h.col + 1,
                ..h
            }
        } else if h.row + 1 < g.rows {
            Cell {
                row: h.row + 1,
                col: h.col,
            }
        } else {
            h
        }
    }
}

#[test]
fn a_planner_added_in_one_file_runs_in_the_simulator() {
    let site = small_site();
    let mut cfg = SimConfig::new(site.store.dim());
    cfg.trials = 2;
    cfg.survey.context = ContextParams::new(10, 20, cfg.survey.context.tau()).unwrap();
    let walker = Policy::new(Arc::new(EastThenSouth), Some(Signal::Target), None);
    cfg.policies = vec![Policy::lawnmower(), walker.clone()];
    let hard = hard_substrate_blocks(site, &cfg).unwrap();
    let run = run_species(site, 0, &hard, &CpuEngine::default(), &cfg, &|_| {}).unwrap();
    let names: Vec<String> = run.curves.iter().map(|c| c.policy.to_string()).collect();
    assert_eq!(names, ["lawnmower", "east-then-south:target"]);
    assert_eq!(
        walker.id,
        PolicyId {
            planner: "east-then-south",
            signal: Some(Signal::Target),
            context: None
        }
    );
    for path in run.paths.iter().filter(|p| p.policy == walker.id) {
        for w in path.cells.windows(2) {
            let (a, b) = (w[0], w[1]);
            let east = b.row == a.row && b.col == a.col + 1;
            let south = b.col == a.col && b.row == a.row + 1 && a.col + 1 == site.grid.cols;
            let stay = a == b && a.row + 1 == site.grid.rows && a.col + 1 == site.grid.cols;
            assert!(east || south || stay, "{a:?} → {b:?}");
        }
    }
}

// ---- `reefscout online` on a rendered site directory ----

use crate::common::{reefscout, tempdir};
use reefscout::site::manifest::SiteDir;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

fn ok(o: &std::process::Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Renders a 9×9-cell sparse site with 126-px images (9×9 patches) and embeds it.
fn rendered_site(dir: &Path) {
    let d = dir.to_str().unwrap();
    let args = [
        "synth", "--site", "sparse", "--out", d, "--grid", "9", "--site-m", "6",
    ];
    ok(
        &reefscout(&[&args[..], &["--image-px", "126"]].concat()),
        "synth",
    );
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/descriptor.onnx");
    let o = reefscout(&[
        "embed",
        "--model",
        model.to_str().unwrap(),
        "--images",
        dir.join("images").to_str().unwrap(),
        "--out",
        dir.join("embeddings.safetensors").to_str().unwrap(),
        "--size",
        "126",
    ]);
    ok(&o, "embed");
}

/// Rows of a trajectories file for one (policy, context, trial).
fn trajectory(path: &Path, policy: &str, context: &str, trial: usize) -> Vec<Cell> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("policy,context,trial,step,row,col"));
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[0] == policy && f[1] == context && f[2] == trial.to_string())
        .enumerate()
        .map(|(i, f)| {
            assert_eq!(f[3], i.to_string(), "steps in order");
            Cell {
                row: f[4].parse().unwrap(),
                col: f[5].parse().unwrap(),
            }
        })
        .collect()
}

#[test]
fn online_replays_a_simulate_trajectory_and_embeds_images_outside_the_store() {
    if !crate::embed::have_onnxruntime("online_replays_a_simulate_trajectory") {
        return;
    }
    let tmp = tempdir();
    let site_dir = tmp.path().join("site");
    rendered_site(&site_dir);
    let site = SiteDir::load(&site_dir).unwrap();
    // The operator's clicks: three patches of the image of the middle cell.
    let clicked = &site.cameras[site.candidate[4 * 9 + 4]].image;
    let clicks = tmp.path().join("clicks.json");
    std::fs::write(
        &clicks,
        format!(r#"{{"image":"{clicked}","patches":[30,40,50]}}"#),
    )
    .unwrap();
    let traj = tmp.path().join("paths.csv");
    let out = tmp.path().join("sim");
    let o = reefscout(&[
        "simulate",
        "--site",
        site_dir.to_str().unwrap(),
        "--species",
        "gorgonia",
        "--policies",
        "target+ec:running",
        "--trials",
        "3",
        "--sigma",
        "0.5,0.5",
        "--exemplars",
        clicks.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--trajectories",
        traj.to_str().unwrap(),
    ]);
    ok(&o, "simulate");
    let want = trajectory(&traj, "target+ec", "running", 2);
    assert_eq!(want.len(), 81);
    assert_eq!(trajectory(&traj, "lawnmower", "none", 0).len(), 81);

    // The vehicle's site: the same layout and store, no ground truth.
    let vehicle = tmp.path().join("vehicle");
    std::fs::create_dir(&vehicle).unwrap();
    let toml = std::fs::read_to_string(site_dir.join("site.toml")).unwrap();
    let cut = toml.find("[ground_truth]").expect("a ground truth section");
    let rest = &toml[cut..];
    let after = rest.find("\n[embeddings]").map_or("", |i| &rest[i..]);
    std::fs::write(
        vehicle.join("site.toml"),
        format!("{}{after}", &toml[..cut]),
    )
    .unwrap();
    for f in ["cameras.csv", "embeddings.safetensors", "ortho_thumb.png"] {
        std::fs::copy(site_dir.join(f), vehicle.join(f)).unwrap();
    }
    std::os::unix::fs::symlink(site_dir.join("images"), vehicle.join("images")).unwrap();
    // One image the store does not hold: a copy of a stored one, under another name.
    let stranger = tmp.path().join("taken-now.jpg");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/descriptor.onnx");

    let runtime = std::env::temp_dir().join("reefscout-test-xdg");
    std::fs::create_dir_all(&runtime).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args([
            "online",
            "--site",
            vehicle.to_str().unwrap(),
            "--species",
            "gorgonia",
            "--exemplars",
            clicks.to_str().unwrap(),
            "--policy",
            "target+ec:running",
            "--sigma",
            "0.5,0.5",
            "--trial",
            "2",
            "--model",
            model.to_str().unwrap(),
        ])
        .env("XDG_RUNTIME_DIR", &runtime)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut ask = |line: &str| -> serde_json::Value {
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
        let mut answer = String::new();
        stdout.read_line(&mut answer).unwrap();
        serde_json::from_str(&answer).unwrap_or_else(|e| panic!("{answer:?}: {e}"))
    };
    // Bad lines get error lines, and the session goes on.
    let (r0, c0) = (want[0].row, want[0].col);
    let elsewhere = format!(r#"{{"cell":[{},{c0}],"image":"x.jpg"}}"#, (r0 + 1) % 9);
    let unknown = format!(r#"{{"cell":[{r0},{c0}],"image":"no-such-image.jpg"}}"#);
    for (bad, names) in [
        ("not json", "input line"),
        (r#"{"cell":[99,0],"image":"x.jpg"}"#, "outside the 9×9 grid"),
        (elsewhere.as_str(), "the vehicle was sent to"),
        (unknown.as_str(), "field image"),
    ] {
        let v = ask(bad);
        let err = v["error"].as_str().unwrap_or_else(|| panic!("{bad}: {v}"));
        assert!(err.contains(names), "{bad}: {err}");
    }
    let mut cell = want[0];
    let mut pushed = 0;
    for (step, &expected) in want.iter().enumerate().take(80) {
        assert_eq!(cell, expected, "step {step}");
        let name = site.cameras[site.candidate[cell.row * 9 + cell.col]]
            .image
            .clone();
        let image = if step == 7 {
            std::fs::copy(site.image_dir.join(&name), &stranger).unwrap();
            stranger.display().to_string()
        } else {
            name
        };
        let v = ask(&format!(
            r#"{{"cell":[{},{}],"image":"{image}"}}"#,
            cell.row, cell.col
        ));
        assert_eq!(v["step"], step, "{v}");
        assert_eq!(v["blocks"].as_array().map(|b| b.len()), Some(9), "{v}");
        pushed += v["pushed"].as_bool().unwrap() as usize;
        let next = v["next"].as_array().unwrap();
        cell = Cell {
            row: next[0].as_u64().unwrap() as usize,
            col: next[1].as_u64().unwrap() as usize,
        };
    }
    assert_eq!(cell, want[80]);
    assert!(pushed > 0, "the running buffer never updated");
    drop(stdin);
    let status = child.wait().unwrap();
    assert!(status.success());
}
