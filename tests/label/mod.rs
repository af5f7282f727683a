//! `reefscout label`: the HTTP API on an ephemeral port (every route, the saved clicks with
//! their σ and file read back by `simulate --exemplars`, `online` and `[site.clicks]`, the
//! shown command run as shown, traversal, body cap, 400s naming the field, loopback by
//! default, Ctrl-C), a new survey (TIFF images checked against GDAL, no ground truth, nothing
//! written but `clicks/`), the site map against the simulator's own per-cell maps, and the
//! page in headless Chromium ([`browser`]) and Firefox ([`firefox`]).
//!
//! The site is a small rendered sparse site (6×6 cells, 126-px images, so 9×9 patches) whose
//! store holds the synthetic reef's embeddings of the same layout at d = 32, written with the
//! store writer: no ONNX Runtime is needed. [`Variant::NEW_SURVEY`] converts its images and
//! thumbnail to TIFF and drops its `[ground_truth]` and label raster.

mod browser;
mod firefox;
mod speed;

use crate::common::{reefscout, tempdir};
use reefscout::label::images::THUMB_PX;
use reefscout::label::{check_host, LabelConfig, LabelState, Server, BODY_LIMIT};
use reefscout::score::backend::BackendChoice;
use reefscout::site::manifest::SiteDir;
use reefscout::site::render::{render_site, RenderSpec};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
use reefscout::store::file::{PartialStore, StoreDtype, StoreJob, StoreMeta};
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const GRID: usize = 6;
pub const SIDE: usize = 9;
const DIM: usize = 32;

/// The variants of the test site: its image format and whether it has ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Variant {
    /// Images (and the orthomosaic thumbnail) as TIFF instead of the rendered JPEG (PNG).
    pub tiff: bool,
    /// `site.toml` keeps `[ground_truth]` (without it the label raster is removed too).
    pub ground_truth: bool,
}

impl Variant {
    pub const RENDERED: Variant = Variant {
        tiff: false,
        ground_truth: true,
    };
    /// A new survey: TIFF imagery, no ground truth.
    pub const NEW_SURVEY: Variant = Variant {
        tiff: true,
        ground_truth: false,
    };
}

/// Renders the test site into `dir` and writes its store; returns the site directory.
pub fn make_site(dir: &Path) -> PathBuf {
    make_site_as(dir, Variant::RENDERED)
}

/// Re-encodes `from` (any format the image crate reads) as an uncompressed TIFF at `to`,
/// and removes `from`.
fn to_tiff(from: &Path, to: &Path) {
    let img = image::open(from).unwrap_or_else(|e| panic!("decode {}: {e}", from.display()));
    img.to_rgb8()
        .save_with_format(to, image::ImageFormat::Tiff)
        .unwrap();
    std::fs::remove_file(from).unwrap();
}

/// The test site in `variant`: rendered, then its images converted and its ground truth
/// removed as asked, then its store written under the final image names.
pub fn make_site_as(dir: &Path, variant: Variant) -> PathBuf {
    let site = dir.join("site");
    let spec = RenderSpec {
        grid: GRID,
        site_m: 4.0,
        image_px: SIDE * 14,
        thumb_px: 96,
        ..RenderSpec::new(SiteKind::Sparse)
    };
    render_site(&spec, &site).expect("render the test site");
    let manifest = site.join("site.toml");
    let mut toml = std::fs::read_to_string(&manifest).unwrap();
    if variant.tiff {
        let csv = std::fs::read_to_string(site.join("cameras.csv")).unwrap();
        for c in SiteDir::load(&site).unwrap().cameras {
            let tif = Path::new(&c.image).with_extension("tif");
            to_tiff(
                &site.join("images").join(&c.image),
                &site.join("images").join(tif),
            );
        }
        std::fs::write(site.join("cameras.csv"), csv.replace(".jpg,", ".tif,")).unwrap();
        to_tiff(&site.join("ortho_thumb.png"), &site.join("ortho_thumb.tif"));
        toml = toml.replace("ortho_thumb.png", "ortho_thumb.tif");
    }
    if !variant.ground_truth {
        let at = toml
            .find("[ground_truth]")
            .expect("a rendered site has ground truth");
        toml.truncate(at);
        std::fs::remove_file(site.join("labels.png")).unwrap();
    }
    std::fs::write(&manifest, toml).unwrap();
    let names: Vec<String> = SiteDir::load_layout(&site)
        .expect("load the site")
        .cameras
        .iter()
        .map(|c| c.image.clone())
        .collect();
    if variant.tiff {
        assert!(names.iter().all(|n| n.ends_with(".tif")), "{names:?}");
    }
    let synthetic = generate(&SyntheticSpec {
        grid: GRID,
        site_m: 4.0,
        patch_side: SIDE,
        dim: DIM,
        ..SyntheticSpec::new(SiteKind::Sparse)
    })
    .expect("generate the embeddings");
    assert_eq!(synthetic.store.images(), names.len());
    let meta = StoreMeta {
        job: StoreJob {
            model: "synthetic".into(),
            model_sha256: "0".repeat(64),
            size: SIDE * 14,
            patch_size: 14,
            images: names,
            dtype: StoreDtype::F32,
            inference: Default::default(),
        },
        grid_side: SIDE,
        dim: DIM,
        cls: false,
        registers: 0,
    };
    let mut store = PartialStore::create(&site.join("embeddings.safetensors"), meta).unwrap();
    store.append(synthetic.store.data()).unwrap();
    store.finish().unwrap();
    site
}

/// The test site's ground truth per patch (for choosing clicks), from the site itself.
fn patch_truth(state: &LabelState) -> reefscout::site::manifest::PatchTruth {
    state.dir.patch_truth(state.side)
}

/// A species of the test site with ground truth, and the image richest in it.
pub fn species_and_image(state: &LabelState) -> (String, usize) {
    let totals = state.dir.gt_total();
    let s = (0..state.species.len()).max_by_key(|&a| totals[a]).unwrap();
    assert!(totals[s] > 0, "the test site has no target area");
    let truth = patch_truth(state);
    let p = state.store.patches();
    let n = state.species.len();
    let image = (0..state.store.images())
        .max_by_key(|&i| {
            (0..p)
                .map(|q| truth.cover[(i * p + q) * n + s] as u32)
                .sum::<u32>()
        })
        .unwrap();
    (state.species[s].clone(), image)
}

/// The patches of `image` most covered by `species`.
pub fn covered_patches(state: &LabelState, species: &str, image: usize, k: usize) -> Vec<usize> {
    let s = state.species_index(species).unwrap();
    let truth = patch_truth(state);
    let (p, n) = (state.store.patches(), state.species.len());
    let mut qs: Vec<usize> = (0..p).collect();
    qs.sort_by_key(|&q| std::cmp::Reverse(truth.cover[(image * p + q) * n + s]));
    qs.truncate(k);
    qs
}

pub fn load_state(site: &Path, species: Option<&str>) -> Arc<LabelState> {
    let mut cfg = LabelConfig::new(site);
    cfg.backend = BackendChoice::Cpu;
    cfg.species = species.map(String::from);
    Arc::new(LabelState::load(cfg).expect("load the label state"))
}

pub fn start(state: Arc<LabelState>) -> Server {
    Server::start(state, "127.0.0.1:0".parse().unwrap()).expect("start the label server")
}

/// One HTTP/1.1 exchange over a fresh connection, with the request target sent verbatim
/// (so `..` and `%2F` reach the server as written). Returns (status, content type, body).
pub fn http(
    addr: SocketAddr,
    method: &str,
    target: &str,
    body: Option<&[u8]>,
) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(addr).expect("connect to the label server");
    s.set_read_timeout(Some(std::time::Duration::from_secs(60)))
        .unwrap();
    let mut head = format!("{method} {target} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    if let Some(b) = body {
        head += &format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        );
    }
    head += "\r\n";
    // The server may answer (413) and close before it has read a large body.
    let _ = s.write_all(head.as_bytes());
    if let Some(b) = body {
        let _ = s.write_all(b);
    }
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("no HTTP head in {:?}", String::from_utf8_lossy(&raw)));
    let head = String::from_utf8_lossy(&raw[..split]).to_string();
    let status: u16 = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("bad status line in {head}"));
    let header = |name: &str| {
        head.lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                k.eq_ignore_ascii_case(name).then(|| v.trim().to_string())
            })
            .unwrap_or_default()
    };
    assert!(
        !header("transfer-encoding").contains("chunked"),
        "chunked answer to {target}"
    );
    (status, header("content-type"), raw[split + 4..].to_vec())
}

pub fn get_json(addr: SocketAddr, target: &str) -> (u16, Value) {
    let (status, _, body) = http(addr, "GET", target, None);
    (
        status,
        serde_json::from_slice(&body).expect("a JSON answer"),
    )
}

pub fn post_json(addr: SocketAddr, target: &str, body: &Value) -> (u16, Value) {
    let bytes = serde_json::to_vec(body).unwrap();
    let (status, _, body) = http(addr, "POST", target, Some(&bytes));
    (
        status,
        serde_json::from_slice(&body)
            .unwrap_or_else(|_| panic!("not JSON: {}", String::from_utf8_lossy(&body))),
    )
}

/// One shared site for the API tests (rendering takes a moment).
fn shared_site() -> &'static (tempfile::TempDir, PathBuf) {
    static SITE: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    SITE.get_or_init(|| {
        let tmp = tempdir();
        let site = make_site(tmp.path());
        (tmp, site)
    })
}

/// A copy of the shared site, so a test that saves clicks writes into its own directory.
fn own_site(tmp: &Path) -> PathBuf {
    let (_, shared) = shared_site();
    let dst = tmp.join("site");
    copy_dir(shared, &dst);
    dst
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), to).unwrap();
        }
    }
}

#[test]
fn label_every_route_answers() {
    let tmp = tempdir();
    let dir = own_site(tmp.path());
    let state = load_state(&dir, None);
    let (species, image) = species_and_image(&state);
    let clicks = covered_patches(&state, &species, image, 3);
    let name = state.names[image].clone();
    let server = start(state.clone());
    let addr = server.addr();

    let (st, ty, html) = http(addr, "GET", "/", None);
    assert_eq!((st, ty.as_str()), (200, "text/html; charset=utf-8"));
    assert!(String::from_utf8_lossy(&html).contains("/app.js"));
    let (st, ty, js) = http(addr, "GET", "/app.js", None);
    assert_eq!(st, 200);
    assert!(ty.starts_with("text/javascript"), "{ty}");
    assert!(String::from_utf8_lossy(&js).contains("/api/score"));
    let (st, ty, _) = http(addr, "GET", "/style.css", None);
    assert_eq!((st, ty.starts_with("text/css")), (200, true));

    let (st, site) = get_json(addr, "/api/site");
    assert_eq!(st, 200);
    assert_eq!(site["name"], json!(state.name()));
    assert_eq!(site["rows"], json!(GRID));
    assert_eq!(site["cols"], json!(GRID));
    assert_eq!(site["grid_side"], json!(SIDE));
    assert_eq!(site["size"], json!(SIDE * 14));
    assert_eq!(site["species"], json!(state.dir.species));
    assert_eq!(site["images"], json!(state.names));
    assert_eq!(site["thumbnail"], json!(true));
    assert_eq!(site["candidate"], json!(state.dir.candidate));
    assert_eq!(site["ground_truth"], json!(true));
    assert_eq!(
        site["gt"][&species].as_array().unwrap().len(),
        GRID * GRID,
        "per-cell ground truth"
    );

    let (st, ty, bytes) = http(addr, "GET", &format!("/api/images/{name}"), None);
    assert_eq!((st, ty.as_str()), (200, "image/jpeg"));
    assert_eq!(
        bytes,
        std::fs::read(dir.join("images").join(&name)).unwrap()
    );
    let (st, ty, thumb) = http(addr, "GET", "/api/thumbnail", None);
    assert_eq!((st, ty.as_str()), (200, "image/png"));
    assert_eq!(thumb, std::fs::read(dir.join("ortho_thumb.png")).unwrap());
    let (st, ty, small) = http(addr, "GET", &format!("/api/thumbs/{name}"), None);
    assert_eq!((st, ty.as_str()), (200, "image/jpeg"));
    let small = image::load_from_memory(&small).expect("a thumbnail that decodes");
    let big = image::open(dir.join("images").join(&name)).unwrap();
    assert_eq!(
        small.width().max(small.height()),
        big.width().max(big.height()).min(THUMB_PX)
    );

    let (st, scored) = post_json(
        addr,
        "/api/score",
        &json!({"image": name, "patches": clicks, "sigma": [0.3, 0.1]}),
    );
    assert_eq!(st, 200, "{scored}");
    let target = scored["target"].as_array().unwrap();
    assert_eq!(target.len(), SIDE * SIDE);
    for &q in &clicks {
        let s = target[q].as_f64().unwrap();
        assert!((s - 1.0).abs() < 1e-5, "a clicked patch scores {s}, not 1");
        assert_eq!(scored["classes"][q], json!(1), "a clicked patch is target");
    }
    assert_eq!(scored["classes"].as_array().unwrap().len(), SIDE * SIDE);
    assert_eq!(
        scored["cells"]["target"].as_array().unwrap().len(),
        GRID * GRID
    );
    assert_eq!(
        scored["cells"]["context"].as_array().unwrap().len(),
        GRID * GRID
    );
    let (st, quick) = post_json(
        addr,
        "/api/score",
        &json!({"image": name, "patches": clicks, "map": false}),
    );
    assert_eq!(st, 200);
    assert_eq!(quick["target"], scored["target"]);
    assert_eq!(quick["classes"], scored["classes"]);
    assert!(quick["cells"].is_null());

    let (st, saved) = post_json(
        addr,
        "/api/clicks",
        &json!({"species": species, "image": name, "patches": clicks}),
    );
    assert_eq!(st, 200, "{saved}");
    let path = PathBuf::from(saved["path"].as_str().unwrap());
    assert_eq!(
        std::fs::canonicalize(&path).unwrap(),
        std::fs::canonicalize(dir.join("clicks").join(format!("{species}.json"))).unwrap()
    );
    let file: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(
        file,
        json!({"image": name, "patches": clicks, "sigma": [0.3, 0.1],
               "file": format!("images/{name}")})
    );
    let command = saved["command"].as_str().unwrap();
    assert!(
        command.starts_with("reefscout simulate --site ") && command.contains("--exemplars "),
        "{command}"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.join("clicks"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 1, "atomic write left {leftovers:?}");
    server.stop().unwrap();
}

/// The page's site map is the simulator's per-cell map under the Fixed buffer for the same
/// clicks: target and context detections in the centre sub-block of each candidate image.
#[test]
fn label_site_map_equals_the_simulators_cell_maps() {
    use reefscout::sim::{run_species, SimConfig};
    use reefscout::survey::clicks::Clicks;
    use reefscout::survey::policy::parse_policies;
    use reefscout::survey::scorer::Thresholds;
    let (_, dir) = shared_site();
    let state = load_state(dir, None);
    let site = reefscout::experiment::source::load_site(dir).unwrap().site;
    let (species, image) = species_and_image(&state);
    let s = state.species_index(&species).unwrap();
    assert_eq!(site.species[s], species);
    let engine = reefscout::score::cpu::CpuEngine::default();
    for (k, sigma) in [(3usize, [0.3f32, 0.1]), (5, [0.5, 0.3])] {
        let clicks = covered_patches(&state, &species, image, k);
        let req = reefscout::label::scoring::ScoreRequest {
            image,
            patches: clicks.clone(),
            sigma,
            species: s,
            map: true,
        };
        let scored = reefscout::label::scoring::score(&state, &req).unwrap();
        let mut cfg = SimConfig::new(DIM);
        cfg.trials = 1;
        cfg.thresholds = Thresholds::from_slice("sigma", &sigma).unwrap();
        cfg.policies = parse_policies(&["target+ec:fixed".to_string()]).unwrap();
        cfg.given_clicks = Some(Clicks {
            image,
            patches: clicks,
        });
        let hard = vec![0u32; site.store.images() * 9];
        let run = run_species(&site, s, &hard, &engine, &cfg, &|_| {}).unwrap();
        let (t, c) = scored.cells.unwrap();
        assert_eq!(t, run.maps.target, "target detections, σ {sigma:?}");
        assert_eq!(c, run.maps.context, "context detections, σ {sigma:?}");
        assert_eq!(
            scored.context_sample, run.context_sample,
            "the Fixed sample"
        );
        assert!(t.iter().sum::<u32>() > 0, "no target detection at all");
    }
}

/// The paths the shown survey command names (`--site`, `--exemplars`, `--out`), which must
/// all be absolute, so the command runs from any directory.
pub fn command_paths(command: &str) -> Vec<String> {
    let words: Vec<&str> = command.split_whitespace().collect();
    let paths: Vec<String> = words
        .windows(2)
        .filter(|w| ["--site", "--exemplars", "--out"].contains(&w[0]))
        .map(|w| w[1].trim_matches('\'').to_string())
        .collect();
    for p in &paths {
        assert!(Path::new(p).is_absolute(), "{p} in {command}");
    }
    paths
}

/// Runs the command the page shows with the built binary, from `cwd`, with its `--out` (if
/// any) replaced by `out` and `extra` flags appended; stdin is empty.
pub fn run_shown(
    command: &str,
    cwd: &Path,
    out: Option<&Path>,
    extra: &str,
) -> std::process::Output {
    command_paths(command);
    let rest = command
        .strip_prefix("reefscout ")
        .unwrap_or_else(|| panic!("not a reefscout command: {command}"));
    let rest = match out {
        Some(o) => format!(
            "{} --out '{}'",
            rest.split(" --out ").next().unwrap(),
            o.display()
        ),
        None => rest.to_string(),
    };
    std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("\"$0\" {rest} {extra}"))
        .arg(env!("CARGO_BIN_EXE_reefscout"))
        .current_dir(cwd)
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap()
}

/// Every file under `dir` with its size and modification time, for "nothing was written".
pub fn tree(dir: &Path) -> std::collections::BTreeMap<PathBuf, (u64, std::time::SystemTime)> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap();
            let meta = e.metadata().unwrap();
            let rel = e.path().strip_prefix(dir).unwrap().to_path_buf();
            if meta.is_dir() {
                stack.push(e.path());
            }
            out.insert(rel, (meta.len(), meta.modified().unwrap()));
        }
    }
    out
}

/// Asserts that the page left `dir` as `before` but for what it wrote under `clicks/`.
pub fn only_clicks_written(
    dir: &Path,
    before: &std::collections::BTreeMap<PathBuf, (u64, std::time::SystemTime)>,
) {
    let after = tree(dir);
    let changed: Vec<&PathBuf> = after
        .iter()
        .filter(|(p, v)| before.get(*p) != Some(v))
        .map(|(p, _)| p)
        .filter(|p| !p.starts_with("clicks"))
        .collect();
    assert!(
        changed.is_empty(),
        "the page wrote {changed:?} into the site"
    );
    let gone: Vec<&PathBuf> = before.keys().filter(|p| !after.contains_key(*p)).collect();
    assert!(gone.is_empty(), "the page removed {gone:?}");
}

/// Clicks saved through the page record the thresholds of the moment and the image's file;
/// `simulate --exemplars` reads them to the same curves as the same patches written by hand,
/// at its own `--sigma` (the stored σ never overrides it); and the command the page shows,
/// with the σ of the moment, runs from another directory.
#[test]
fn label_saved_clicks_give_the_same_curves_as_by_hand() {
    let tmp = tempdir();
    let dir = own_site(tmp.path());
    let state = load_state(&dir, None);
    let (species, image) = species_and_image(&state);
    let clicks = covered_patches(&state, &species, image, 4);
    let name = state.names[image].clone();
    let server = start(state);
    let sigma = [0.45f32, 0.2];
    let (st, saved) = post_json(
        server.addr(),
        "/api/clicks",
        &json!({"species": species, "image": name, "patches": clicks, "sigma": sigma}),
    );
    assert_eq!(st, 200, "{saved}");
    let command = saved["command"].as_str().unwrap().to_string();
    assert!(command.contains(" --sigma 0.45,0.2 "), "{command}");
    assert_eq!(command_paths(&command).len(), 3, "{command}");
    // The command follows the thresholds of the moment.
    let (st, later) = post_json(
        server.addr(),
        "/api/command",
        &json!({"species": species, "sigma": [0.6, 0.05]}),
    );
    assert_eq!(st, 200, "{later}");
    let later = later["command"].as_str().unwrap();
    assert!(later.contains(" --sigma 0.6,0.05 "), "{later}");
    assert_eq!(later.replace("0.6,0.05", "0.45,0.2"), command);
    server.stop().unwrap();

    let saved_path = saved["path"].as_str().unwrap().to_string();
    let file: Value = serde_json::from_slice(&std::fs::read(&saved_path).unwrap()).unwrap();
    assert_eq!(file["sigma"], json!([0.45, 0.2]));
    assert_eq!(file["file"], json!(format!("images/{name}")));
    assert_eq!(file["image"], json!(name));
    let by_hand = tmp.path().join("by-hand.json");
    std::fs::write(
        &by_hand,
        format!(
            "{{\"image\": \"{name}\", \"patches\": [{}]}}",
            clicks
                .iter()
                .map(|q| q.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    )
    .unwrap();
    const FLAGS: [&str; 6] = [
        "--policies",
        "target+ec:fixed,ec:running",
        "--trials",
        "3",
        "--backend",
        "cpu",
    ];
    let read = |out: &Path| {
        let summary: Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        let got = &summary["runs"][0]["clicks"];
        (std::fs::read(out.join("curves.csv")).unwrap(), got.clone())
    };
    let curves = |exemplars: &str, sigma: Option<&str>, out: &str| {
        let out = tmp.path().join(out);
        let mut args = vec![
            "simulate",
            "--site",
            dir.to_str().unwrap(),
            "--species",
            &species,
            "--exemplars",
            exemplars,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(FLAGS);
        if let Some(s) = sigma {
            args.extend(["--sigma", s]);
        }
        let o = reefscout(&args);
        assert!(
            o.status.success(),
            "simulate: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        read(&out)
    };
    let (a, clicks_a) = curves(&saved_path, None, "saved");
    let (b, clicks_b) = curves(by_hand.to_str().unwrap(), None, "by-hand");
    assert_eq!(clicks_a, clicks_b);
    assert!(a == b, "the saved clicks gave other curves than by hand");
    assert!(a.len() > 200, "curves.csv is too short");
    let (c, _) = curves(by_hand.to_str().unwrap(), Some("0.45,0.2"), "by-hand-sigma");
    assert!(
        c != a,
        "σ 0.45,0.2 gives the default's curves: the test cannot tell"
    );
    // The shown command, from another directory, runs at the σ it shows.
    let elsewhere = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let shown_out = tmp.path().join("shown");
    let o = run_shown(&command, &elsewhere, Some(&shown_out), &FLAGS.join(" "));
    assert!(
        o.status.success(),
        "{command}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        read(&shown_out).0 == c,
        "the shown command gave other curves"
    );

    // An experiment's [site.clicks] reads the page's file too.
    let exp = tmp.path().join("exp.toml");
    std::fs::write(
        &exp,
        format!(
            "name = \"page\"\ntrials = 2\nbackend = \"cpu\"\npolicies = [\"target+ec:fixed\"]\n\n\
             [[site]]\nname = \"s\"\ndir = {:?}\nspecies = [{species:?}]\n[site.clicks]\n\
             {species} = [{saved_path:?}]\n",
            dir.display().to_string()
        ),
    )
    .unwrap();
    let out = tmp.path().join("evaluated");
    let o = reefscout(&[
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "evaluate: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The clicks reader takes the page's `sigma` and `file` as information, checks their shape,
/// and reads the same clicks as without them.
#[test]
fn label_clicks_readers_accept_sigma_and_file() {
    use reefscout::experiment::clicks::parse_clicks;
    let images = ["a.tif", "b.tif"];
    let parse = |text: &str| {
        parse_clicks(
            Path::new("c.json"),
            text,
            &images,
            Path::new("cameras.csv"),
            126,
            14,
            |_| Ok((126, 126)),
        )
    };
    let plain = parse(r#"{"image": "b.tif", "patches": [3, 4]}"#).unwrap();
    let full = parse(
        r#"{"image": "b.tif", "patches": [3, 4], "sigma": [0.45, 0.2], "file": "images/b.tif"}"#,
    )
    .unwrap();
    assert_eq!(plain, full);
    for (bad, field) in [
        (
            r#"{"image": "b.tif", "patches": [3], "sigma": [0.3]}"#,
            "sigma",
        ),
        (
            r#"{"image": "b.tif", "patches": [3], "sigma": "0.3,0.1"}"#,
            "sigma",
        ),
        (r#"{"image": "b.tif", "patches": [3], "file": 7}"#, "file"),
        (
            r#"{"image": "b.tif", "patches": [3], "colour": 7}"#,
            "colour",
        ),
    ] {
        let e = parse(bad).unwrap_err().to_string();
        assert!(e.contains("c.json") && !e.contains('\n'), "{e}");
        assert!(e.contains(field) || field != "colour", "{e}");
    }
}

/// A new survey: TIFF imagery and no ground truth. The page opens it with one target, sends
/// every image as PNG (pixel for pixel the TIFF, by GDAL), thumbnails as small JPEGs, has no
/// ground truth to show, scores and saves, the vehicle's `online` reads the saved clicks,
/// and nothing but `clicks/` is written into the site.
#[test]
fn label_a_new_survey_without_ground_truth_and_with_tiff_images() {
    let tmp = tempdir();
    let dir = make_site_as(tmp.path(), Variant::NEW_SURVEY);
    let before = tree(&dir);
    let e = LabelState::load(LabelConfig {
        species: Some("../x".into()),
        ..LabelConfig::new(&dir)
    })
    .err()
    .expect("a species that cannot name a file")
    .to_string();
    assert!(e.contains("--species") && !e.contains('\n'), "{e}");
    let named = load_state(&dir, Some("acropora"));
    assert_eq!(named.species, ["acropora"]);
    let state = load_state(&dir, None);
    assert_eq!(state.species, [LabelConfig::DEFAULT_TARGET]);
    assert!(state.truth.is_none());
    let server = start(state.clone());
    let addr = server.addr();
    let (st, site) = get_json(addr, "/api/site");
    assert_eq!(st, 200);
    assert_eq!(site["ground_truth"], json!(false));
    assert!(site["gt"].is_null(), "{}", site["gt"]);
    assert_eq!(site["species"], json!(["target"]));
    assert_eq!(site["species_default"], json!("target"));

    let name = state.names[GRID + 1].clone();
    assert!(name.ends_with(".tif"));
    let (st, ty, png) = http(addr, "GET", &format!("/api/images/{name}"), None);
    assert_eq!((st, ty.as_str()), (200, "image/png"));
    let served = tmp.path().join("served.png");
    std::fs::write(&served, &png).unwrap();
    let (st, ty, ortho) = http(addr, "GET", "/api/thumbnail", None);
    assert_eq!((st, ty.as_str()), (200, "image/png"));
    let served_ortho = tmp.path().join("served-ortho.png");
    std::fs::write(&served_ortho, &ortho).unwrap();
    let gdal = std::process::Command::new("/usr/bin/python3")
        .arg("-c")
        .arg(
            "import sys\nfrom osgeo import gdal\nimport numpy as np\n\
             for a, b in zip(sys.argv[1::2], sys.argv[2::2]):\n\
             \x20   x = gdal.Open(a).ReadAsArray(); y = gdal.Open(b).ReadAsArray()\n\
             \x20   assert gdal.Open(a).GetDriver().ShortName == 'PNG', a\n\
             \x20   assert gdal.Open(b).GetDriver().ShortName == 'GTiff', b\n\
             \x20   assert x.shape == y.shape and np.array_equal(x, y), (a, x.shape, y.shape)\n\
             print('same')",
        )
        .arg(&served)
        .arg(dir.join("images").join(&name))
        .arg(&served_ortho)
        .arg(dir.join("ortho_thumb.tif"))
        .output()
        .expect("python3 with GDAL (tools/setup.sh installs python3-gdal)");
    assert!(
        gdal.status.success() && String::from_utf8_lossy(&gdal.stdout).contains("same"),
        "GDAL: {}",
        String::from_utf8_lossy(&gdal.stderr)
    );
    let (st, ty, small) = http(addr, "GET", &format!("/api/thumbs/{name}"), None);
    assert_eq!((st, ty.as_str()), (200, "image/jpeg"));
    let small = image::load_from_memory(&small).unwrap();
    assert!(small.width() <= THUMB_PX && small.width() > 0);
    let (st, _, again) = http(addr, "GET", &format!("/api/thumbs/{name}"), None);
    assert_eq!(st, 200);
    assert_eq!(image::load_from_memory(&again).unwrap(), small);

    let clicks = [SIDE + 1, 2 * SIDE + 4, 5 * SIDE + 5];
    let (st, scored) = post_json(
        addr,
        "/api/score",
        &json!({"image": name, "patches": clicks, "sigma": [0.3, 0.1]}),
    );
    assert_eq!(st, 200, "{scored}");
    assert_eq!(scored["classes"][clicks[0]], json!(1));
    assert_eq!(
        scored["cells"]["target"].as_array().unwrap().len(),
        GRID * GRID
    );
    let (st, v) = post_json(
        addr,
        "/api/score",
        &json!({"image": name, "patches": clicks, "species": "acropora"}),
    );
    assert_eq!((st, v["field"].as_str()), (400, Some("species")), "{v}");
    let (st, saved) = post_json(
        addr,
        "/api/clicks",
        &json!({"species": "target", "image": name, "patches": clicks, "sigma": [0.4, 0.2]}),
    );
    assert_eq!(st, 200, "{saved}");
    server.stop().unwrap();
    let path = PathBuf::from(saved["path"].as_str().unwrap());
    assert_eq!(
        path,
        std::path::absolute(dir.join("clicks/target.json")).unwrap()
    );
    let file: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(
        file,
        json!({"image": name, "patches": clicks, "sigma": [0.4, 0.2],
               "file": format!("images/{name}")})
    );
    let command = saved["command"].as_str().unwrap();
    assert!(
        command.starts_with("reefscout online --site ")
            && command.contains(" --sigma 0.4,0.2")
            && !command.contains("--out"),
        "{command}"
    );
    assert_eq!(command_paths(command).len(), 2);
    let o = run_shown(command, tmp.path(), None, "--backend cpu");
    assert!(
        o.status.success(),
        "{command}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("start at"));
    only_clicks_written(&dir, &before);
}

#[test]
fn label_path_traversal_is_a_404() {
    let (_, dir) = shared_site();
    let server = start(load_state(dir, None));
    let addr = server.addr();
    for target in [
        "/api/images/..",
        "/api/images/../site.toml",
        "/api/images/..%2Fsite.toml",
        "/api/images/..%2F..%2Fetc%2Fpasswd",
        "/api/images/%2Fetc%2Fpasswd",
        "/api/images//etc/passwd",
        "/api/images/%2e%2e%2fsite.toml",
        "/api/images/images%2F",
        "/../site.toml",
        "/site.toml",
        "/api/images/",
        "/assets/label/app.js",
    ] {
        let (st, _, body) = http(addr, "GET", target, None);
        assert_eq!(st, 404, "{target}: {}", String::from_utf8_lossy(&body));
        let v: Value = serde_json::from_slice(&body).expect("a JSON 404");
        assert!(v["error"].is_string(), "{target}: {v}");
    }
    server.stop().unwrap();
}

#[test]
fn label_oversized_body_is_a_413() {
    let (_, dir) = shared_site();
    let state = load_state(dir, None);
    let name = state.names[0].clone();
    let server = start(state);
    let pad = " ".repeat(BODY_LIMIT + 1);
    let body = format!("{{\"image\": \"{name}\", \"patches\": [0]{pad}}}");
    let (st, _, answer) = http(server.addr(), "POST", "/api/score", Some(body.as_bytes()));
    assert_eq!(st, 413, "{}", String::from_utf8_lossy(&answer));
    let (st, _, _) = http(server.addr(), "POST", "/api/clicks", Some(body.as_bytes()));
    assert_eq!(st, 413);
    server.stop().unwrap();
}

#[test]
fn label_bad_requests_are_400s_naming_the_field() {
    let (_, dir) = shared_site();
    let state = load_state(dir, None);
    let name = state.names[0].clone();
    let species = state.species[0].clone();
    let server = start(state);
    let addr = server.addr();
    let raw = |route: &str, body: &str| {
        let (st, _, b) = http(addr, "POST", route, Some(body.as_bytes()));
        (
            st,
            serde_json::from_slice::<Value>(&b).expect("a JSON error"),
        )
    };
    let p = SIDE * SIDE;
    let cases: Vec<(&str, String, &str)> = vec![
        ("/api/score", "{\"image\": ".into(), "body"),
        ("/api/score", "not json".into(), "body"),
        ("/api/score", "{\"patches\": [1]}".into(), "image"),
        (
            "/api/score",
            "{\"image\": \"nope.jpg\", \"patches\": [1]}".into(),
            "image",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": [1, {p}]}}"),
            "patches[1]",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": [-1]}}"),
            "patches[0]",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": \"7\"}}"),
            "patches",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": [1], \"sigma\": [2, 0.1]}}"),
            "sigma",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": [1], \"sigma\": [0.3]}}"),
            "sigma",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": [1], \"species\": \"kelp\"}}"),
            "species",
        ),
        (
            "/api/score",
            format!("{{\"image\": \"{name}\", \"patches\": [1], \"extra\": 1}}"),
            "extra",
        ),
        ("/api/clicks", "[]".into(), "body"),
        (
            "/api/clicks",
            format!(
                "{{\"species\": \"{species}\", \"image\": \"../site.toml\", \"patches\": [1]}}"
            ),
            "image",
        ),
        (
            "/api/clicks",
            format!("{{\"species\": \"{species}\", \"image\": \"{name}\", \"patches\": [{p}]}}"),
            "patches[0]",
        ),
        (
            "/api/clicks",
            format!("{{\"species\": \"{species}\", \"image\": \"{name}\", \"patches\": []}}"),
            "patches",
        ),
        (
            "/api/clicks",
            format!("{{\"species\": \"../x\", \"image\": \"{name}\", \"patches\": [1]}}"),
            "species",
        ),
    ];
    for (route, body, field) in cases {
        let (st, v) = raw(route, &body);
        assert_eq!(st, 400, "{route} {body}: {v}");
        assert_eq!(v["field"], json!(field), "{route} {body}: {v}");
        let msg = v["error"].as_str().unwrap();
        assert!(
            msg.starts_with(&format!("field {field}: ")) && !msg.contains('\n'),
            "{msg}"
        );
    }
    assert!(!dir.join("clicks").exists(), "a refused save wrote a file");
    server.stop().unwrap();
}

#[test]
fn label_binds_loopback_by_default_and_refuses_remote_without_the_flag() {
    assert!(check_host("127.0.0.1", false).unwrap().is_loopback());
    assert!(check_host("::1", false).unwrap().is_loopback());
    assert!(check_host("localhost", false).unwrap().is_loopback());
    for host in ["0.0.0.0", "192.168.1.10", "::"] {
        let e = check_host(host, false).unwrap_err().to_string();
        assert!(e.contains("--allow-remote") && e.contains(host), "{e}");
        assert!(check_host(host, true).is_ok());
    }
    assert!(check_host("example.org", true).is_err());

    let (_, dir) = shared_site();
    let d = dir.to_str().unwrap();
    let o = reefscout(&["label", "--site", d, "--host", "0.0.0.0", "--port", "0"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--allow-remote"), "{err}");

    // The binary with its defaults (but a free port) binds loopback and stops on Ctrl-C.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args(["label", "--site", d, "--port", "0", "--backend", "cpu"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    std::io::BufRead::read_line(&mut out, &mut first).unwrap();
    let url = first
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {first:?}"));
    assert!(url.starts_with("http://127.0.0.1:"), "{first}");
    let addr: SocketAddr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .parse()
        .unwrap();
    let (st, site) = get_json(addr, "/api/site");
    assert_eq!(st, 200);
    assert_eq!(site["rows"], json!(GRID));
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    let mut rest = String::new();
    out.read_to_string(&mut rest).unwrap();
    assert!(status.success(), "Ctrl-C gave {status}");
    assert!(rest.contains("stopped"), "{rest}");
}
