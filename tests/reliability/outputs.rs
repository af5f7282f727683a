//! The output folders of `simulate`, `demo`, `evaluate` and the file of `score`: an output
//! over an input (any spelling or symlink), of the wrong kind or in a folder that cannot be
//! written is refused before any work; a second writer is refused naming the lock and a
//! stale lock is replaced; and kills at random moments leave each output complete, old or
//! absent, never mixed, with the killed run's leftovers removed by the next run.
//!
//! The site is a hand-made 6×6-cell directory with a store of seeded vectors (3×3 patches,
//! d = 8), so a `simulate` takes a fraction of a second and needs no ONNX Runtime.

use super::{
    assert_ok, assert_refused, mkfifo, plant_stale_lock, race, run_argv, s,
    second_while_first_runs, snapshot,
};
use crate::common::{normal, reefscout, rng, tempdir};
use crate::evaluate::write_exp;
use rand::Rng;
use reefscout::store::file::{PartialStore, StoreDtype, StoreJob, StoreMeta};
use reefscout::util::lock::{lock_path, OutputLock};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

const SITE_TOML: &str = r#"name = "small"
[grid]
origin = [0.0, 0.0]
cell_size = 1.0
cols = 6
rows = 6
[images]
cameras = "cameras.csv"
dir = "images"
[ground_truth]
labels = "labels.png"
[ground_truth.species]
gorgonia = 1
[ground_truth.habitats]
sand = 10
"#;

/// Writes the small site into `dir`: a camera over each cell, gorgonia under the four
/// centre cells and one corner, and a store whose gorgonia patches lean one way.
fn small_site(dir: &Path) {
    std::fs::create_dir_all(dir.join("images")).unwrap();
    std::fs::write(dir.join("site.toml"), SITE_TOML).unwrap();
    let mut cameras = String::from("image,x,y,footprint_m\n");
    let mut names = Vec::new();
    for r in 0..6 {
        for c in 0..6 {
            let name = format!("img_{r}_{c}.jpg");
            cameras.push_str(&format!(
                "{name},{},{},1.0\n",
                c as f64 + 0.5,
                5.5 - r as f64
            ));
            std::fs::write(dir.join("images").join(&name), b"").unwrap();
            names.push(name);
        }
    }
    std::fs::write(dir.join("cameras.csv"), cameras).unwrap();
    // 12×12 px, 2 px a cell, row-major from the north-west corner.
    let target = |x: usize, y: usize| (4..8).contains(&x) && (4..8).contains(&y) || x + y < 2;
    let px: Vec<u8> = (0..144)
        .map(|i| if target(i % 12, i / 12) { 1 } else { 10 })
        .collect();
    image::GrayImage::from_raw(12, 12, px)
        .unwrap()
        .save(dir.join("labels.png"))
        .unwrap();
    let (side, dim) = (3usize, 8usize);
    let meta = StoreMeta {
        job: StoreJob {
            model: "m.onnx".into(),
            model_sha256: "0".repeat(64),
            size: 42,
            patch_size: 14,
            images: names.clone(),
            dtype: StoreDtype::F32,
            inference: Default::default(),
        },
        grid_side: side,
        dim,
        cls: false,
        registers: 0,
    };
    let mut r = rng(131);
    let mut values = Vec::new();
    for (i, _) in names.iter().enumerate() {
        let (row, col) = (i / 6, i % 6);
        for p in 0..side * side {
            let mut v = normal(&mut r, dim);
            // The patch's pixel in the label raster (2 px a cell, 3 patches a side).
            let (x, y) = (col * 2 + (p % side) * 2 / 3, row * 2 + (p / side) * 2 / 3);
            if target(x, y) {
                v[0] += 4.0;
            }
            values.extend(v);
        }
    }
    let mut store = PartialStore::create(&dir.join("embeddings.safetensors"), meta).unwrap();
    store.append(&values).unwrap();
    store.finish().unwrap();
}

/// A temporary folder holding the small site as `site/`.
fn small_site_in_tmp() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempdir();
    let site = tmp.path().join("site");
    small_site(&site);
    (tmp, site)
}

/// `simulate` of `species` at `site` into `out` on the CPU engine, then `extra`.
fn simulate_argv(site: &Path, species: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args = vec![
        "simulate",
        "--site",
        s(site),
        "--species",
        species,
        "--out",
        s(out),
    ];
    args.extend(["--backend", "cpu"]);
    args.extend_from_slice(extra);
    args.into_iter().map(String::from).collect()
}

/// Two quick trials of the Target policy, with a context buffer that fits the store.
const QUICK_TARGET: [&str; 8] = [
    "--trials",
    "2",
    "--k",
    "4",
    "--capacity",
    "8",
    "--policies",
    "target",
];

/// An experiment of one Target trial per unit on the site folder `dir` (beside the file),
/// named `name`, with a context buffer that fits the small site's store.
fn quick_experiment(name: &str, dir: &str) -> String {
    format!(
        "name = \"e\"\ntrials = 1\nbackend = \"cpu\"\npolicies = [\"target\"]\n[[site]]\n\
         name = \"{name}\"\ndir = \"{dir}\"\n[sweep]\nk = [4]\ncapacity = [8]\n"
    )
}

/// A 3-trial `simulate` of gorgonia at `site` (K = 4, M = 8), then `extra`.
fn simulate(site: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["--trials", "3", "--k", "4", "--capacity", "8"];
    args.extend_from_slice(extra);
    run_argv(&simulate_argv(site, "gorgonia", out, &args))
}

/// The names under `dir` (not recursive), sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn simulate_and_score_refuse_an_output_over_an_input_or_of_the_wrong_kind_before_any_work() {
    let (tmp, site) = small_site_in_tmp();
    let inputs = snapshot(&site);
    std::os::unix::fs::symlink(&site, tmp.path().join("link")).unwrap();
    let fifo = tmp.path().join("fifo");
    mkfifo(&fifo);
    let file = tmp.path().join("a_file");
    std::fs::write(&file, b"keep").unwrap();
    // A folder of the user's own: the run would replace it whole.
    let mine = tmp.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), b"mine").unwrap();
    std::fs::write(mine.join("curves.csv"), b"an old run's").unwrap();
    let out = tmp.path().join("out");
    let traj = |p: &Path| vec!["--trajectories".to_string(), s(p).to_string()];
    let cases: Vec<(PathBuf, Vec<String>, Vec<&str>)> = vec![
        // The site folder itself, through a symlink, and its images folder.
        (
            tmp.path().join("link"),
            vec![],
            vec!["--out", "holds the input"],
        ),
        (site.join("images"), vec![], vec!["--out", "is the input"]),
        (
            file.clone(),
            vec![],
            vec!["--out", "is a file; name a folder"],
        ),
        (
            fifo.clone(),
            vec![],
            vec!["--out", "is a FIFO; name a folder"],
        ),
        (
            mine.clone(),
            vec![],
            vec!["--out", "holds notes.txt, which no run writes"],
        ),
        (
            PathBuf::from("/proc/reefscout-out"),
            vec![],
            vec!["--out", "cannot be written"],
        ),
        (
            out.clone(),
            traj(&tmp.path().join("link/./images/../cameras.csv")),
            vec!["--trajectories", "is the input"],
        ),
        (
            out.clone(),
            traj(&site.join("embeddings.safetensors")),
            vec!["is the input"],
        ),
        (
            out.clone(),
            traj(&tmp.path().join("link")),
            vec!["is a directory; name a file"],
        ),
        (
            out.clone(),
            traj(&tmp.path().join("none/t.csv")),
            vec!["does not exist"],
        ),
        (
            out.clone(),
            traj(Path::new("/proc/reefscout-t.csv")),
            vec!["--trajectories", "its folder cannot be written"],
        ),
    ];
    // 40000 trials would take this site well over 5 s, so a refusal inside 5 s came before
    // the trials.
    for (o, extra, fragments) in &cases {
        let mut args = vec!["--trials", "40000"];
        args.extend(extra.iter().map(String::as_str));
        let t0 = std::time::Instant::now();
        assert_refused(
            &run_argv(&simulate_argv(&site, "gorgonia", o, &args)),
            fragments,
        );
        assert!(t0.elapsed().as_secs() < 5, "{o:?}: refused only after work");
        assert!(!out.exists(), "{o:?}: wrote {out:?}");
        assert_eq!(snapshot(&site), inputs, "{o:?}: an input changed");
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
    assert_eq!(names(&mine), ["curves.csv", "notes.txt"]);

    // score: its --out over the patches (by another spelling) or a FIFO.
    let patches = site.join("embeddings.safetensors");
    for (o, fragment) in [
        (
            tmp.path().join("link/embeddings.safetensors"),
            "is the input",
        ),
        (fifo.clone(), "is a FIFO; name a file"),
        (site.clone(), "is a directory; name a file"),
        (
            PathBuf::from("/proc/reefscout.safetensors"),
            "its folder cannot be written",
        ),
    ] {
        let r = reefscout(&[
            "score",
            "--patches",
            s(&patches),
            "--exemplars",
            s(&patches),
            "--out",
            s(&o),
        ]);
        assert_refused(&r, &["--out", fragment]);
        assert_eq!(snapshot(&site), inputs);
    }
}

#[test]
fn evaluate_refuses_an_output_over_an_input_or_of_the_wrong_kind_before_any_work() {
    let (tmp, site) = small_site_in_tmp();
    let inputs = snapshot(&site);
    let exp_text = "name = \"e\"\ntrials = 2\nbackend = \"cpu\"\n[[site]]\nname = \"s\"\n\
                    dir = \"site\"\n[sweep]\nk = [4]\ncapacity = [8]\n";
    let exp = write_exp(tmp.path(), exp_text);
    let file = tmp.path().join("a_file");
    std::fs::write(&file, b"keep").unwrap();
    // The experiment file where the report's summary goes.
    let over = tmp.path().join("over");
    std::fs::create_dir(&over).unwrap();
    let exp2 = write_exp(&over, &exp_text.replace("\"site\"", "\"../site\""));
    std::fs::rename(&exp2, over.join("summary.json")).unwrap();
    for (e, o, fragment) in [
        (exp.clone(), site.clone(), "is the input"),
        (exp.clone(), file.clone(), "name a folder"),
        (
            exp.clone(),
            PathBuf::from("/proc/reefscout-eval"),
            "cannot be written",
        ),
        (
            over.join("summary.json"),
            over.clone(),
            "would write over the input",
        ),
    ] {
        assert_refused(
            &reefscout(&["evaluate", s(&e), "--out", s(&o)]),
            &["--out", fragment],
        );
        assert_eq!(snapshot(&site), inputs);
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
    assert_eq!(names(&over), ["summary.json"]);
}

#[test]
fn a_second_writer_of_an_output_folder_is_refused_naming_the_lock_and_a_stale_lock_is_replaced() {
    let (tmp, site) = small_site_in_tmp();
    let out = tmp.path().join("out");
    assert_ok(&simulate(&site, &out, &[]));
    let before = snapshot(&out);

    // This process holds the folder's lock, as a running simulate or demo would.
    let held = OutputLock::acquire(&out, &mut |n| panic!("{n}")).unwrap();
    let pid = std::process::id().to_string();
    for r in [
        simulate(&site, &out, &[]),
        reefscout(&["demo", "--out", s(&out), "--no-imagery", "--trials", "1"]),
    ] {
        assert_refused(&r, &["out.lock", &format!("locked by pid {pid}")]);
        assert_eq!(snapshot(&out), before);
    }
    drop(held);

    // A lock left by a process that is gone is replaced, with a notice.
    let dead_pid = plant_stale_lock(&out);
    let notices = assert_ok(&simulate(&site, &out, &[]));
    assert!(
        notices.contains(&format!("replaced a stale lock left by pid {dead_pid}")),
        "{notices}"
    );
    assert!(!lock_path(&out).exists());
    assert_eq!(names(tmp.path()), ["out", "site"]);

    // evaluate: a whole run holds its folder alone, a shard shares it but holds its own.
    let exp = write_exp(tmp.path(), crate::evaluate::TINY);
    let ev = tmp.path().join("ev");
    std::fs::create_dir(&ev).unwrap();
    let run = |extra: &[&str]| {
        let mut a = vec!["evaluate", s(&exp), "--out", s(&ev)];
        a.extend_from_slice(extra);
        reefscout(&a)
    };
    let held = OutputLock::acquire_file(
        ev.join(".lock"),
        &ev,
        reefscout::util::lock::LockMode::Exclusive,
        &mut |n| panic!("{n}"),
    )
    .unwrap();
    assert_refused(&run(&[]), &[".lock", &format!("locked by pid {pid}")]);
    assert_refused(&run(&["--shard", "0/2"]), &[".lock", "locked by pid"]);
    assert_refused(&reefscout(&["evaluate", "report", s(&ev)]), &[".lock"]);
    drop(held);
    let shard = OutputLock::acquire_file(
        ev.join(".shard-0-of-6.lock"),
        &ev,
        reefscout::util::lock::LockMode::Exclusive,
        &mut |n| panic!("{n}"),
    )
    .unwrap();
    assert_refused(
        &run(&["--shard", "0/6"]),
        &[".shard-0-of-6.lock", "locked by pid"],
    );
    assert!(!ev.join("units").exists() || names(&ev.join("units")).is_empty());
    // Another shard runs beside the held one.
    assert_ok(&run(&["--shard", "1/6"]));
    assert_eq!(names(&ev.join("units")).len(), 2);
    drop(shard);
    // The report after a killed whole run: its lock is replaced, with a notice.
    std::fs::write(ev.join(".lock"), format!("{dead_pid}\n")).unwrap();
    let notices = assert_ok(&reefscout(&["evaluate", "report", s(&ev)]));
    assert!(
        notices.contains(&format!("replaced a stale lock left by pid {dead_pid}")),
        "{notices}"
    );
    assert!(!ev.join(".lock").exists());
}

/// A safetensors file of one `[1, 8]` exemplar per class, `target` and `context`.
fn write_exemplars(path: &Path) {
    let t: Vec<u8> = bytemuck::cast_slice(&[4.0f32, 0., 0., 0., 0., 0., 0., 0.]).to_vec();
    let c: Vec<u8> = bytemuck::cast_slice(&[0.0f32, 1., 0., 0., 0., 0., 0., 0.]).to_vec();
    fn view(b: &[u8]) -> safetensors::tensor::TensorView<'_> {
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 8], b).unwrap()
    }
    let (tv, cv) = (view(&t), view(&c));
    std::fs::write(
        path,
        safetensors::serialize([("target", tv), ("context", cv)], None).unwrap(),
    )
    .unwrap();
}

#[test]
fn a_second_score_writing_the_same_file_is_refused_naming_the_lock() {
    let (tmp, site) = small_site_in_tmp();
    let patches = site.join("embeddings.safetensors");
    let exemplars = site.join("exemplars.safetensors");
    write_exemplars(&exemplars);
    let inputs = snapshot(&site);
    std::os::unix::fs::symlink(tmp.path(), tmp.path().join("link")).unwrap();
    let score = |out: &Path, p: &Path| {
        reefscout(&[
            "score",
            "--patches",
            s(p),
            "--exemplars",
            s(&exemplars),
            "--backend",
            "cpu",
            "--out",
            s(out),
        ])
    };
    let out = tmp.path().join("scores.safetensors");
    assert_ok(&score(&out, &patches));
    let before = std::fs::read(&out).unwrap();
    assert!(!lock_path(&out).exists());

    // This process holds the output's lock, as a running score would: a second writer is
    // refused, by any spelling of the output, before it reads anything.
    let held = OutputLock::acquire(&out, &mut |n| panic!("{n}")).unwrap();
    let pid = std::process::id().to_string();
    for o in [
        out.clone(),
        tmp.path().join("link/./site/../scores.safetensors"),
    ] {
        assert_refused(
            &score(&o, &patches),
            &["scores.safetensors.lock", &format!("locked by pid {pid}")],
        );
        assert_eq!(std::fs::read(&out).unwrap(), before, "{o:?}");
        assert_eq!(snapshot(&site), inputs);
    }
    drop(held);

    // A lock left by a process that is gone is replaced, with a notice, and removed after.
    let dead_pid = plant_stale_lock(&out);
    let notices = assert_ok(&score(&out, &patches));
    assert!(
        notices.contains(&format!("replaced a stale lock left by pid {dead_pid}")),
        "{notices}"
    );
    assert!(!lock_path(&out).exists());
    assert_eq!(std::fs::read(&out).unwrap(), before);

    // A killed run's temporary file beside the output is removed by the next run; other
    // files that only look alike are kept.
    let leftover = tmp.path().join(".scores.safetensors.4242.7.tmp");
    let kept = [
        ".other.safetensors.4242.0.tmp",
        ".scores.safetensors.x.1.tmp",
    ];
    std::fs::write(&leftover, b"half").unwrap();
    for k in kept {
        std::fs::write(tmp.path().join(k), b"not ours").unwrap();
    }
    let notices = assert_ok(&score(&out, &patches));
    assert!(
        notices.contains("removed 1 unfinished temporary file(s) of a killed run"),
        "{notices}"
    );
    assert!(!leftover.exists());
    for k in kept {
        assert_eq!(std::fs::read(tmp.path().join(k)).unwrap(), b"not ours");
    }
    assert_eq!(std::fs::read(&out).unwrap(), before);

    // An output whose lock file would be an input: taking the lock would overwrite it.
    let p_lock = tmp.path().join("p.lock");
    std::fs::copy(&patches, &p_lock).unwrap();
    let p_bytes = std::fs::read(&p_lock).unwrap();
    assert_refused(
        &score(&tmp.path().join("p"), &p_lock),
        &["--out", "its lock file", "is the input"],
    );
    assert_eq!(std::fs::read(&p_lock).unwrap(), p_bytes);
    assert!(!tmp.path().join("p").exists());
    assert_eq!(snapshot(&site), inputs);
}

#[test]
fn a_shard_removes_the_leftovers_of_its_own_shard_and_of_whole_runs_but_not_a_live_siblings() {
    let tmp = tempdir();
    let exp = write_exp(tmp.path(), crate::evaluate::TINY);
    let ev = tmp.path().join("ev");
    let run = |extra: &[&str]| {
        let mut a = vec!["evaluate", s(&exp), "--out", s(&ev)];
        a.extend_from_slice(extra);
        reefscout(&a)
    };
    assert_ok(&run(&["--shard", "1/4"]));
    let units = ev.join("units");
    let done = names(&units);
    assert!(!done.is_empty() && done.iter().all(|n| !n.starts_with('.')));
    // What killed runs left: half-written unit folders, each named after its writer.
    let id = &done[0];
    let left = |tag: &str| {
        let d = units.join(format!(".tmp-{tag}-{id}-4194301-0"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("curves.csv"), "half").unwrap();
    };
    for tag in [
        "whole",
        "shard-0-of-4",
        "shard-2-of-4",
        "shard-0-of-40",
        "shard-10-of-4",
    ] {
        left(tag);
    }
    // Shard 2/4 is alive (this process holds its locks), writing its unit folder now.
    let sibling = [
        (".lock", reefscout::util::lock::LockMode::Shared),
        (
            ".shard-2-of-4.lock",
            reefscout::util::lock::LockMode::Exclusive,
        ),
    ]
    .map(|(f, mode)| {
        OutputLock::acquire_file(ev.join(f), &ev, mode, &mut |n| panic!("{n}")).unwrap()
    });
    // Shard 0/4 removes its own shard's leftover and the whole run's, and nothing else.
    let notices = assert_ok(&run(&["--shard", "0/4"]));
    assert!(
        notices.contains("removed 2 unfinished unit folders of a killed run"),
        "{notices}"
    );
    let hidden = |d: &Path| -> Vec<String> {
        names(d)
            .into_iter()
            .filter(|n| n.starts_with('.'))
            .collect()
    };
    let kept: Vec<String> = ["shard-0-of-40", "shard-10-of-4", "shard-2-of-4"]
        .iter()
        .map(|t| format!(".tmp-{t}-{id}-4194301-0"))
        .collect();
    assert_eq!(hidden(&units), kept);
    assert_eq!(
        std::fs::read(units.join(&kept[2]).join("curves.csv")).unwrap(),
        b"half",
        "a live sibling's folder was touched"
    );
    // A second run of the sibling's shard is refused; the report waits for every shard.
    assert_refused(&run(&["--shard", "2/4"]), &[".shard-2-of-4.lock"]);
    assert_refused(&reefscout(&["evaluate", "report", s(&ev)]), &[".lock"]);
    assert_eq!(hidden(&units), kept);
    drop(sibling);
    // With the folder alone, the report removes the rest.
    let notices = assert_ok(&reefscout(&["evaluate", "report", s(&ev)]));
    assert!(
        notices.contains("removed 3 unfinished unit folders of a killed run"),
        "{notices}"
    );
    assert!(hidden(&units).is_empty(), "{:?}", names(&units));
}

/// A `simulate` folder's files, with `summary.json` (which holds the wall time) reduced
/// to its keys.
fn comparable(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut m = BTreeMap::new();
    for (p, bytes) in snapshot(dir) {
        let rel = p.strip_prefix(dir).unwrap().to_path_buf();
        let bytes = if rel == Path::new("summary.json") {
            let v: serde_json::Value = serde_json::from_slice(&bytes).expect("a whole summary");
            let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
            format!("{keys:?}").into_bytes()
        } else {
            bytes
        };
        m.insert(rel, bytes);
    }
    m
}

/// Kills `args` at `kills` seeded random moments within the time of a whole run
/// (`full_ms`), calling `check()` after each.
fn kill_at_random(args: &[String], full_ms: u64, seed: u64, kills: usize, mut check: impl FnMut()) {
    let mut r = rng(seed);
    for _ in 0..kills {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
            .args(args)
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(r.random_range(0..full_ms)));
        let _ = child.kill(); // SIGKILL, or nothing if it already finished
        child.wait().unwrap();
        check();
    }
}

#[test]
fn simulate_killed_at_random_moments_leaves_the_folder_complete_old_or_new() {
    let (tmp, site) = small_site_in_tmp();
    let inputs = snapshot(&site);
    let args = |out: &Path| -> Vec<String> {
        [
            "simulate",
            "--site",
            s(&site),
            "--species",
            "gorgonia",
            "--out",
            s(out),
            "--trials",
            "12",
            "--k",
            "4",
            "--capacity",
            "8",
            "--backend",
            "cpu",
            "--trajectories",
            &format!("{}/paths.csv", s(out)),
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let full = tmp.path().join("full");
    let t0 = std::time::Instant::now();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args(args(&full))
        .output()
        .unwrap();
    assert_ok(&o);
    let full_ms = t0.elapsed().as_millis().max(50) as u64;
    let want = comparable(&full);
    assert!(
        want.contains_key(Path::new("paths.csv")),
        "{:?}",
        want.keys()
    );

    // An old complete folder of another run sits at the output first.
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("curves.csv"), b"old curves").unwrap();
    std::fs::write(out.join("summary.json"), b"{\"old\": true}").unwrap();
    let old = comparable(&out);
    let mut staged = 0;
    let staging = |dir: &Path| {
        names(dir)
            .into_iter()
            .filter(|n| n.starts_with(".out."))
            .count()
    };
    kill_at_random(&args(&out), full_ms, 132, 10, || {
        let now = comparable(&out);
        assert!(
            now == old || now == want,
            "after a kill the folder is neither old nor new: {:?}",
            now.keys()
        );
        staged += staging(tmp.path());
    });
    assert!(
        staged >= 1,
        "no kill landed while the folder was being written"
    );
    // The next run removes what the killed ones left, and finishes the folder.
    let left = staging(tmp.path()) > 0;
    let notices = assert_ok(
        &std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
            .args(args(&out))
            .output()
            .unwrap(),
    );
    assert!(
        staging(tmp.path()) == 0 && !lock_path(&out).exists(),
        "{:?}",
        names(tmp.path())
    );
    assert!(
        !left || notices.contains("removed the unfinished output of a killed run"),
        "{notices}"
    );
    assert_eq!(comparable(&out), want);
    assert_eq!(snapshot(&site), inputs);
}

#[test]
fn evaluate_killed_at_random_moments_leaves_units_whole_and_the_report_old_or_new() {
    let tmp = tempdir();
    let exp = write_exp(
        tmp.path(),
        &crate::evaluate::TINY.replace("tau = [5, 25]", "tau = [5]"),
    );
    let exp_bytes = std::fs::read(&exp).unwrap();
    let args = |out: &Path| -> Vec<String> {
        ["evaluate", s(&exp), "--out", s(out)]
            .iter()
            .map(|a| a.to_string())
            .collect()
    };
    let full = tmp.path().join("full");
    let t0 = std::time::Instant::now();
    assert_ok(
        &std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
            .args(args(&full))
            .output()
            .unwrap(),
    );
    let full_ms = t0.elapsed().as_millis().max(50) as u64;
    let want_csv = std::fs::read(full.join("results.csv")).unwrap();
    let unit_csv =
        |out: &Path, id: &str| std::fs::read(out.join("units").join(id).join("curves.csv"));

    // The old report: shard 0 of 2 and its report, half the units.
    let out = tmp.path().join("out");
    let mut a = args(&out);
    a.extend(["--shard".into(), "0/2".into()]);
    assert_ok(
        &std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
            .args(&a)
            .output()
            .unwrap(),
    );
    assert_ok(&reefscout(&["evaluate", "report", s(&out)]));
    let old_csv = std::fs::read(out.join("results.csv")).unwrap();
    let summary_complete = |out: &Path| -> u64 {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        v["complete"].as_u64().unwrap()
    };
    let old_complete = summary_complete(&out);
    let all_units = names(&full.join("units")).len() as u64;
    assert!(old_complete < all_units && old_csv != want_csv);

    // Kills that caught a unit half-written, or landed after a unit or the new report.
    let (mut mattered, mut done) = (0, names(&out.join("units")).len());
    kill_at_random(&args(&out), full_ms, 133, 8, || {
        let now = names(&out.join("units"));
        mattered += usize::from(now.len() > done || now.iter().any(|id| id.starts_with('.')));
        done = now.len();
        for id in now {
            if id.starts_with('.') {
                continue;
            }
            assert!(
                out.join("units").join(&id).join("unit.json").is_file(),
                "{id} not whole"
            );
            assert_eq!(
                unit_csv(&out, &id).unwrap(),
                unit_csv(&full, &id).unwrap(),
                "{id}"
            );
        }
        // The report is one set: results.csv and summary.json of the same merge.
        let csv = std::fs::read(out.join("results.csv")).unwrap();
        let complete = summary_complete(&out);
        if csv == old_csv {
            assert_eq!(
                complete, old_complete,
                "a new summary beside the old results"
            );
        } else {
            assert_eq!(csv, want_csv, "results.csv neither old nor new");
            assert_eq!(complete, all_units, "an old summary beside the new results");
            mattered += 1;
        }
    });
    assert!(mattered >= 1, "no kill landed late enough to matter");
    let notices = assert_ok(
        &std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
            .args(args(&out))
            .output()
            .unwrap(),
    );
    assert_eq!(
        std::fs::read(out.join("results.csv")).unwrap(),
        want_csv,
        "{notices}"
    );
    assert_eq!(summary_complete(&out), all_units);
    let hidden: Vec<String> = names(&out.join("units"))
        .into_iter()
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
    let reports: Vec<String> = names(&out)
        .into_iter()
        .filter(|n| n.starts_with(".report-"))
        .collect();
    assert_eq!(reports.len(), 1, "{:?}", names(&out));
    assert!(!out.join(".lock").exists());
    assert_eq!(std::fs::read(&exp).unwrap(), exp_bytes);
}

#[test]
fn flags_are_named_as_typed_and_empty_policies_or_a_k_above_the_patches_warn() {
    let (tmp, site) = small_site_in_tmp();
    let inputs = snapshot(&site);
    let run = |out: &Path, extra: &[&str]| run_argv(&simulate_argv(&site, "gorgonia", out, extra));
    let out = tmp.path().join("out");
    let refusals: [(&[&str], &[&str]); 3] = [
        (&["--trials", "0"], &["invalid setting --trials=0", "≥ 1"]),
        (&["--k", "0"], &["invalid setting --k=0", "≥ 1"]),
        (
            &["--k", "4", "--capacity", "6"],
            &["invalid setting --capacity=6", "multiple of --k (4)"],
        ),
    ];
    for (extra, fragments) in refusals {
        assert_refused(&run(&out, extra), fragments);
        assert!(!out.exists(), "{extra:?}: wrote {out:?}");
        assert_eq!(snapshot(&site), inputs, "{extra:?}: an input changed");
    }

    // The small site's store has 9 patches per image.
    let warned = tmp.path().join("warned");
    let notices = assert_ok(&run(
        &warned,
        &[
            "--trials",
            "2",
            "--k",
            "16",
            "--capacity",
            "16",
            "--policies",
            "",
        ],
    ));
    let empty = "warning: --policies names no policy, so the paper's policies run";
    let above = "warning: --k 16 is above the 9 patches per image";
    assert!(notices.contains(empty), "{notices}");
    assert!(notices.contains(above), "{notices}");
    let curves = std::fs::read_to_string(warned.join("curves.csv")).unwrap();
    assert!(
        curves.contains(",segmentation+target,"),
        "the paper's set ran"
    );

    let quiet = tmp.path().join("quiet");
    let notices = assert_ok(&run(&quiet, &QUICK_TARGET));
    assert!(
        !notices.contains(empty) && !notices.contains(above),
        "{notices}"
    );

    // The vehicle's `online` and an experiment file's `k` warn the same way.
    let clicks = tmp.path().join("clicks.json");
    std::fs::write(&clicks, r#"{"image": "img_2_2.jpg", "patches": [4]}"#).unwrap();
    let online = |k: &str| {
        reefscout(&[
            "online",
            "--site",
            s(&site),
            "--species",
            "gorgonia",
            "--exemplars",
            s(&clicks),
            "--k",
            k,
            "--capacity",
            "16",
            "--backend",
            "cpu",
        ])
    };
    let notices = assert_ok(&online("16"));
    assert!(notices.contains(above), "{notices}");
    let notices = assert_ok(&online("4"));
    assert!(!notices.contains("is above the"), "{notices}");
    for (k, warns) in [(16, true), (4, false)] {
        let text = format!(
            "name = \"e\"\ntrials = 1\nbackend = \"cpu\"\npolicies = [\"target+ec:fixed\"]\n\
             [[site]]\nname = \"s\"\ndir = \"site\"\n[sweep]\nk = [{k}]\ncapacity = [16]\n"
        );
        let exp = tmp.path().join(format!("k{k}.toml"));
        std::fs::write(&exp, text).unwrap();
        let o = reefscout(&[
            "evaluate",
            s(&exp),
            "--out",
            s(&tmp.path().join(format!("ev{k}"))),
        ]);
        let notices = assert_ok(&o);
        let line = format!(
            "warning: {}: k {k} is above the 9 patches per image",
            s(&exp)
        );
        assert_eq!(notices.contains(&line), warns, "{notices}");
    }
    // An experiment file's empty policy lists are refused, naming the key and its line.
    for (key, line) in [("policies", 3), ("initial_image_policies", 4)] {
        let text = format!(
            "name = \"e\"\ntrials = 1\n{}{key} = []\n[[site]]\nname = \"s\"\ndir = \"site\"\n",
            if line == 4 {
                "initial_images = 2\n"
            } else {
                ""
            }
        );
        let exp = tmp.path().join(format!("{key}.toml"));
        std::fs::write(&exp, text).unwrap();
        let ev = tmp.path().join(format!("ev-{key}"));
        let o = reefscout(&["evaluate", s(&exp), "--out", s(&ev)]);
        let want = format!("line {line}: key {key}: the list is empty");
        assert_refused(&o, &[s(&exp), &want]);
        assert!(!ev.exists());
    }
    assert_eq!(snapshot(&site), inputs);
}

#[test]
fn a_clicks_experiment_or_tensor_file_that_is_not_a_regular_file_is_refused_unread() {
    let (tmp, site) = small_site_in_tmp();
    let inputs = snapshot(&site);
    let fifo = tmp.path().join("fifo");
    mkfifo(&fifo);
    let out = tmp.path().join("out");
    // A FIFO would block a reader forever and /dev/zero never ends: both are refused
    // before they are opened.
    for bad in [fifo.as_path(), Path::new("/dev/zero")] {
        let kind = if bad == fifo {
            "a FIFO"
        } else {
            "a character device"
        };
        let o = simulate(&site, &out, &["--exemplars", s(bad)]);
        assert_refused(&o, &[s(bad), "clicks file is not a regular file", kind]);
        let o = reefscout(&["evaluate", s(bad), "--out", s(&out)]);
        assert_refused(&o, &[s(bad), "experiment file is not a regular file", kind]);
        let patches = site.join("embeddings.safetensors");
        let scores = tmp.path().join("scores.safetensors");
        for args in [
            ["--patches", s(bad), "--exemplars", s(&patches)],
            ["--patches", s(&patches), "--exemplars", s(bad)],
        ] {
            let mut argv = vec!["score", "--out", s(&scores)];
            argv.extend_from_slice(&args);
            let o = reefscout(&argv);
            assert_refused(&o, &[s(bad), "tensor file is not a regular file", kind]);
            assert!(!scores.exists());
        }
        assert!(!out.exists());
        assert_eq!(snapshot(&site), inputs);
    }
}

#[test]
fn trial_counts_sites_and_cache_caps_that_cannot_fit_in_memory_are_refused_before_any_work() {
    let (tmp, site) = small_site_in_tmp();
    let out = tmp.path().join("out");
    let huge = "1000000000000";
    let exp_text = |trials: &str, site_table: &str| {
        format!(
            "name = \"e\"\ntrials = {trials}\nbackend = \"cpu\"\n[[site]]\n{site_table}\n\
             [sweep]\nk = [4]\ncapacity = [8]\n"
        )
    };
    let many_trials = write_exp(tmp.path(), &exp_text(huge, "name = \"s\"\ndir = \"site\""));
    let big_grid = tmp.path().join("big_grid.toml");
    std::fs::write(
        &big_grid,
        exp_text("2", "name = \"b\"\nsynthetic = \"sparse\"\ngrid = 100000"),
    )
    .unwrap();
    let inputs = snapshot(tmp.path());
    // A 6×6 site's trial holds about 1.5 KB, so 10¹² trials is petabytes on any machine.
    let cases: Vec<(Vec<&str>, Vec<String>)> = vec![
        (
            vec!["--trials", huge],
            vec![
                format!("--trials {huge} on site small"),
                "the trials' state".into(),
                "on a 6×6 grid".into(),
            ],
        ),
        (
            vec!["--cache-mib", huge],
            vec![format!("--cache-mib {huge}"), "pair-score cache".into()],
        ),
    ];
    for (extra, fragments) in &cases {
        let f: Vec<&str> = fragments.iter().map(String::as_str).collect();
        let o = run_argv(&simulate_argv(&site, "gorgonia", &out, extra));
        assert_refused(&o, &[&f[..], &["of memory"]].concat());
    }
    let demo = reefscout(&["demo", "--no-imagery", "--trials", huge, "--out", s(&out)]);
    assert_refused(
        &demo,
        &[
            &format!("--trials {huge} --grid 30"),
            "trials' state",
            "of memory",
        ],
    );
    let e = reefscout(&["evaluate", s(&many_trials), "--out", s(&out)]);
    assert_refused(
        &e,
        &[
            s(&many_trials),
            &format!("trials = {huge} on site s"),
            "of memory",
        ],
    );
    let e = reefscout(&["evaluate", s(&big_grid), "--out", s(&out), "--plan"]);
    assert_refused(
        &e,
        &[
            s(&big_grid),
            "site b grid = 100000, patch_side = 37, dim = 384",
            "embedding store",
        ],
    );
    let e = reefscout(&[
        "evaluate",
        s(&big_grid),
        "--out",
        s(&out),
        "--cache-mib",
        huge,
    ]);
    assert_refused(&e, &["of memory"]);
    assert!(!out.exists(), "a refused run wrote {out:?}");
    assert_eq!(snapshot(tmp.path()), inputs, "an input changed");
}

#[test]
fn site_files_that_are_not_regular_files_are_refused_unread_and_a_bad_thumbnail_warns() {
    let tmp = tempdir();
    let out = tmp.path().join("out");
    let fresh = |name: &str| {
        let site = tmp.path().join(name);
        small_site(&site);
        let manifest = std::fs::read_to_string(site.join("site.toml")).unwrap();
        let manifest = manifest.replace(
            "dir = \"images\"",
            "dir = \"images\"\nthumbnail = \"thumb.png\"",
        );
        std::fs::write(site.join("site.toml"), manifest).unwrap();
        image::RgbImage::new(12, 12)
            .save(site.join("thumb.png"))
            .unwrap();
        site
    };
    let fifo = |path: &Path| {
        std::fs::remove_file(path).unwrap();
        mkfifo(path);
    };
    // Each as a FIFO, which a reader would block on forever.
    for (file, what) in [
        ("site.toml", "file is not a regular file (it is a FIFO)"),
        ("cameras.csv", "file is not a regular file (it is a FIFO)"),
        (
            "labels.png",
            "label raster is not a regular file (it is a FIFO)",
        ),
        (
            "embeddings.safetensors",
            "store is not a regular file (it is a FIFO)",
        ),
        ("thumb.png", "field images.thumbnail"),
    ] {
        let site = fresh(&format!("site-{file}"));
        fifo(&site.join(file));
        let inputs = snapshot(&site);
        let o = simulate(&site, &out, &[]);
        assert_refused(&o, &[s(&site.join(file)), what]);
        assert!(!out.exists(), "{file}: wrote {out:?}");
        assert_eq!(snapshot(&site), inputs, "{file}: an input changed");
    }
    // A thumbnail that does not decode only costs the figures it: the run goes on, as
    // `site check` says.
    let site = fresh("site-thumb-garbage");
    let thumb = site.join("thumb.png");
    std::fs::write(&thumb, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let inputs = snapshot(&site);
    let run_out = tmp.path().join("out-garbage");
    let notices = assert_ok(&simulate(&site, &run_out, &[]));
    let line = format!("warning: {}: cannot decode the thumbnail", s(&thumb));
    assert!(notices.contains(&line), "{notices}");
    assert!(notices.contains("the figures go without it"), "{notices}");
    assert!(run_out.join("curves.csv").is_file());
    assert_eq!(snapshot(&site), inputs);
    // The control: a good thumbnail gives no warning.
    let site = fresh("site-good");
    let notices = assert_ok(&simulate(&site, &tmp.path().join("out-good"), &[]));
    assert!(!notices.contains("thumbnail"), "{notices}");
}

#[test]
fn two_real_writers_of_one_folder_leave_one_whole_output_and_the_second_is_told_the_lock() {
    let (tmp, site) = small_site_in_tmp();
    let inputs = snapshot(&site);
    let out = tmp.path().join("out");
    // Enough trials that a run holds its lock for a while after taking it.
    let long = ["--trials", "1500", "--k", "4", "--capacity", "8"];
    let args = simulate_argv(&site, "gorgonia", &out, &long);
    let lone = tmp.path().join("lone");
    assert_ok(&run_argv(&simulate_argv(&site, "gorgonia", &lone, &long)));
    let whole = comparable(&lone);

    second_while_first_runs(&args, &lock_path(&out), "out.lock", 5, || {
        assert_eq!(comparable(&out), whole, "the first run's output is whole");
        std::fs::remove_dir_all(&out).unwrap();
    });
    let refused = race(&args, "out.lock", 3, || {
        assert_eq!(comparable(&out), whole, "never a mix of two runs");
        assert!(!lock_path(&out).exists());
    });
    eprintln!("simultaneous starts: one refused in {refused} of 3 rounds");

    // evaluate's folder: a whole run holds `.lock` until its report is written.
    let exp_text = "name = \"e\"\ntrials = 600\nbackend = \"cpu\"\npolicies = [\"target\"]\n\
                    [[site]]\nname = \"s\"\ndir = \"site\"\n[sweep]\nk = [4]\ncapacity = [8]\n";
    let exp = write_exp(tmp.path(), exp_text);
    let ev = tmp.path().join("ev");
    let ev_args: Vec<String> = ["evaluate", s(&exp), "--out", s(&ev)]
        .map(String::from)
        .to_vec();
    let lone_exp = tmp.path().join("lone-exp");
    std::fs::create_dir(&lone_exp).unwrap();
    let lone_exp = write_exp(&lone_exp, &exp_text.replace("\"site\"", "\"../site\""));
    let lone_ev = tmp.path().join("lone-ev");
    assert_ok(&reefscout(&[
        "evaluate",
        s(&lone_exp),
        "--out",
        s(&lone_ev),
    ]));
    let results = std::fs::read(lone_ev.join("results.csv")).unwrap();
    second_while_first_runs(&ev_args, &ev.join(".lock"), ".lock", 5, || {
        assert_eq!(std::fs::read(ev.join("results.csv")).unwrap(), results);
        std::fs::remove_dir_all(&ev).unwrap();
    });
    race(&ev_args, ".lock", 2, || {
        assert_eq!(std::fs::read(ev.join("results.csv")).unwrap(), results);
    });
    assert_eq!(snapshot(&site), inputs);
}

/// Overwrites floats of the small site's store in place: `values` from dim 0 of
/// (image, patch) on (3×3 patches, d = 8).
fn poke_store(site: &Path, image: usize, patch: usize, values: &[f32]) {
    let path = site.join("embeddings.safetensors");
    let offset = reefscout::store::file::StoreFile::open(&path)
        .unwrap()
        .data_offset();
    let mut bytes = std::fs::read(&path).unwrap();
    let at = offset + (image * 9 + patch) * 8 * 4;
    bytes[at..at + values.len() * 4].copy_from_slice(bytemuck::cast_slice(values));
    std::fs::write(&path, bytes).unwrap();
}

fn write_rows(path: &Path, tensors: &[(&str, Vec<f32>)]) {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, v)| bytemuck::cast_slice(v).to_vec())
        .collect();
    let views = tensors.iter().zip(&bytes).map(|((name, v), b)| {
        let shape = vec![v.len() / 8, 8];
        let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape, b);
        (name.to_string(), view.unwrap())
    });
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

#[test]
fn non_finite_values_in_a_store_or_exemplar_file_are_refused_and_zero_vectors_warn() {
    let tmp = tempdir();
    let out = tmp.path().join("out");
    let score = |patches: &Path, exemplars: &Path| {
        reefscout(&[
            "score",
            "--patches",
            s(patches),
            "--exemplars",
            s(exemplars),
            "--backend",
            "cpu",
            "--out",
            s(&out),
        ])
    };
    let unit = |i: usize| {
        (0..8)
            .map(|d| f32::from(u8::from(d == i)))
            .collect::<Vec<_>>()
    };
    let good_exemplars = tmp.path().join("good.safetensors");
    write_rows(
        &good_exemplars,
        &[("target", unit(0)), ("context", unit(1))],
    );

    let clean = tmp.path().join("clean-site");
    small_site(&clean);
    let clean_store = clean.join("embeddings.safetensors");

    // NaN in the store: image 7 is img_1_1.jpg in camera order.
    let bad = tmp.path().join("nan-site");
    small_site(&bad);
    poke_store(&bad, 7, 2, &[0.5, f32::NAN]);
    let store = bad.join("embeddings.safetensors");
    let inputs = snapshot(tmp.path());
    let o = simulate(&bad, &out, &[]);
    assert_refused(
        &o,
        &[
            s(&store),
            "image img_1_1.jpg (row 7)",
            "patch 2, dim 1",
            "NaN and Inf are refused",
        ],
    );
    let o = score(&store, &good_exemplars);
    assert_refused(
        &o,
        &[
            s(&store),
            "image 7, patch 2, dim 1",
            "NaN and Inf are refused",
        ],
    );
    // Inf and −Inf among the exemplars.
    for v in [f32::INFINITY, f32::NEG_INFINITY] {
        let ex = tmp.path().join("inf.safetensors");
        let mut ctx = unit(1);
        ctx.extend([0., 0., 0., v, 0., 0., 0., 0.]);
        write_rows(&ex, &[("target", unit(0)), ("context", ctx)]);
        let inputs = snapshot(tmp.path());
        let o = score(&clean_store, &ex);
        assert_refused(
            &o,
            &[
                s(&ex),
                "tensor `context` [2, 8]",
                "exemplar 1, index 3",
                "NaN and Inf",
            ],
        );
        assert_eq!(snapshot(tmp.path()), inputs);
        std::fs::remove_file(&ex).unwrap();
    }
    assert!(!out.exists());
    assert_eq!(snapshot(tmp.path()), inputs);

    // Zero vectors warn and the run goes on: two in the store, one among the exemplars.
    let zero = tmp.path().join("zero-site");
    small_site(&zero);
    poke_store(&zero, 7, 2, &[0.0; 8]);
    poke_store(&zero, 9, 0, &[0.0; 8]);
    let store = zero.join("embeddings.safetensors");
    let inputs = snapshot(&zero);
    let line = format!(
        "warning: {}: 2 vectors are all zero (first: image img_1_1.jpg, patch 2); they match nothing",
        s(&store)
    );
    let notices = assert_ok(&simulate(&zero, &out, &[]));
    assert!(notices.contains(&line), "{notices}");
    let exp = write_exp(tmp.path(), &quick_experiment("z", "zero-site"));
    let notices = assert_ok(&reefscout(&[
        "evaluate",
        s(&exp),
        "--out",
        s(&tmp.path().join("ev")),
    ]));
    assert!(notices.contains(&line), "{notices}");
    let ex = tmp.path().join("zero-ex.safetensors");
    let mut ctx = unit(1);
    ctx.extend([0.0; 8]);
    write_rows(&ex, &[("target", unit(0)), ("context", ctx)]);
    std::fs::remove_dir_all(&out).unwrap();
    let notices = assert_ok(&score(&store, &ex));
    let patches_line = "2 vectors are all zero (first: image 7, patch 2)";
    let ex_line = format!(
        "warning: {}: tensor `context` [2, 8]: 1 vector is all zero (first: row 1)",
        s(&ex)
    );
    assert!(notices.contains(patches_line), "{notices}");
    assert!(notices.contains(&ex_line), "{notices}");
    assert_eq!(snapshot(&zero), inputs);

    // The control: a clean site and clean exemplars give no such warning.
    let notices = assert_ok(&simulate(&clean, &tmp.path().join("out-clean"), &[]));
    assert!(!notices.contains("all zero"), "{notices}");
    std::fs::remove_file(&out).unwrap();
    let notices = assert_ok(&score(
        &clean.join("embeddings.safetensors"),
        &good_exemplars,
    ));
    assert!(!notices.contains("all zero"), "{notices}");
}

#[test]
fn names_with_commas_and_quotes_go_through_simulate_and_evaluate_quoted_and_dotted_names_are_refused(
) {
    let (tmp, site) = small_site_in_tmp();
    let manifest = std::fs::read_to_string(site.join("site.toml")).unwrap();
    let (site_name, species) = ("reef, \"north\"", "gorgonia, \"ventalina\"");
    let renamed = manifest
        .replace("name = \"small\"", "name = 'reef, \"north\"'")
        .replace("gorgonia = 1", "'gorgonia, \"ventalina\"' = 1");
    std::fs::write(site.join("site.toml"), renamed).unwrap();
    let inputs = snapshot(&site);
    let out = tmp.path().join("out");
    assert_ok(&run_argv(&simulate_argv(
        &site,
        species,
        &out,
        &QUICK_TARGET,
    )));
    // Read back by a CSV reader, the names are whole fields.
    let mut rows = csv::Reader::from_path(out.join("curves.csv")).unwrap();
    let headers = rows.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let (sc, pc) = (col("site"), col("species"));
    let mut n = 0;
    for r in rows.records() {
        let r = r.unwrap();
        assert_eq!((&r[sc], &r[pc]), (site_name, species));
        n += 1;
    }
    assert!(n >= 2, "{n} rows");
    // Every file stays inside the output folder.
    for p in snapshot(tmp.path()).keys() {
        assert!(p.starts_with(&out) || p.starts_with(&site), "{p:?} outside");
    }

    let exp = write_exp(tmp.path(), &quick_experiment("s", "site"));
    let ev = tmp.path().join("ev");
    assert_ok(&reefscout(&["evaluate", s(&exp), "--out", s(&ev)]));
    let mut rows = csv::Reader::from_path(ev.join("results.csv")).unwrap();
    let headers = rows.headers().unwrap().clone();
    let spc = headers.iter().position(|h| h == "species").unwrap();
    let records: Vec<_> = rows.records().map(Result::unwrap).collect();
    assert!(!records.is_empty());
    assert!(records.iter().all(|r| &r[spc] == species));
    assert_eq!(snapshot(&site), inputs);

    // A species named `..` or with a slash would name files outside: refused at load.
    for bad in ["..", "a/b"] {
        let text = manifest.replace("gorgonia = 1", &format!("\"{bad}\" = 1"));
        std::fs::write(site.join("site.toml"), text).unwrap();
        let o = run_argv(&simulate_argv(&site, bad, &tmp.path().join("bad"), &[]));
        assert_refused(
            &o,
            &["site.toml", "ground_truth.species", "names output files"],
        );
        assert!(!tmp.path().join("bad").exists());
    }
}

#[test]
fn score_and_bench_refusals_name_their_flags_as_typed() {
    let (tmp, site) = small_site_in_tmp();
    let patches = site.join("embeddings.safetensors");
    let exemplars = tmp.path().join("ex.safetensors");
    write_exemplars(&exemplars);
    let out = tmp.path().join("scores.safetensors");
    let cases: [(&[&str], &str); 3] = [
        (
            &["--sigma", "2,0.1"],
            "invalid setting --sigma=2: thresholds lie in [0, 1]",
        ),
        (
            &["--sigma", "0.3"],
            "invalid setting --sigma=0.3: need one threshold per class (2)",
        ),
        (
            &["--split", "0"],
            "invalid setting --split=0: must lie in 1..=3",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec![
            "score",
            "--patches",
            s(&patches),
            "--exemplars",
            s(&exemplars),
        ];
        args.extend(["--backend", "cpu", "--out", s(&out)]);
        args.extend_from_slice(extra);
        assert_refused(&reefscout(&args), &[want]);
        assert!(!out.exists());
    }
    let o = reefscout(&["bench", "--reps", "0"]);
    assert_refused(&o, &["invalid setting --reps=0"]);
    let o = reefscout(&["bench", "--shapes", "0x0"]);
    assert_refused(&o, &["invalid setting --shapes=0x0: known shapes"]);
    // One threshold where two are needed, shown as typed (not `[7.0]`).
    let two = "invalid setting --sigma=0.7: the survey needs two thresholds";
    #[cfg(feature = "label")]
    assert_refused(
        &reefscout(&["label", "--site", s(&site), "--sigma", "0.7"]),
        &[two],
    );
    assert_refused(
        &simulate(&site, &tmp.path().join("o"), &["--sigma", "0.7"]),
        &[two],
    );
}

#[test]
fn evaluate_refuses_a_species_it_cannot_run_before_any_unit_of_its_site_runs() {
    let (tmp, site) = small_site_in_tmp();
    // `zoanthus` is declared but never occurs in the labels: its rewards are undefined. Its
    // unit sorts after gorgonia's, which used to run and be written first.
    let manifest = std::fs::read_to_string(site.join("site.toml")).unwrap();
    let manifest = manifest.replace("gorgonia = 1", "gorgonia = 1\nzoanthus = 2");
    std::fs::write(site.join("site.toml"), manifest).unwrap();
    let inputs = snapshot(&site);
    let exp = write_exp(tmp.path(), &quick_experiment("s", "site"));
    let ev = tmp.path().join("ev");
    let plan = reefscout(&["evaluate", s(&exp), "--out", s(&ev), "--plan"]);
    let plan = String::from_utf8_lossy(&plan.stdout).into_owned();
    let (g, z) = (
        plan.find("s-gorgonia").unwrap(),
        plan.find("s-zoanthus").unwrap(),
    );
    assert!(g < z, "{plan}");
    let o = reefscout(&["evaluate", s(&exp), "--out", s(&ev)]);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    let line = stderr.lines().last().unwrap_or("");
    assert!(
        line.starts_with("error: ") && line.contains("species zoanthus: has no ground-truth area"),
        "{stderr}"
    );
    let units = ev.join("units");
    assert!(
        !units.exists() || names(&units).is_empty(),
        "a unit ran before the refusal: {:?}",
        names(&units)
    );
    assert_eq!(snapshot(&site), inputs);
}
