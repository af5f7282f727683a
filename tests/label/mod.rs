//! `reefscout label`: the HTTP API on an ephemeral port (every route, the saved clicks read
//! back by `simulate --exemplars`, traversal, body cap, 400s naming the field, loopback by
//! default, Ctrl-C), the site map against the simulator's own per-cell maps, and the page in
//! headless Chromium ([`browser`]).
//!
//! The site is a small rendered sparse site (6×6 cells, 126-px images, so 9×9 patches) whose
//! store holds the synthetic reef's embeddings of the same layout at d = 32, written with the
//! store writer: no ONNX Runtime is needed.

mod browser;
mod firefox;
mod speed;

use crate::common::{reefscout, tempdir};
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

/// Renders the test site into `dir` and writes its store; returns the site directory.
pub fn make_site(dir: &Path) -> PathBuf {
    let site = dir.join("site");
    let spec = RenderSpec {
        grid: GRID,
        site_m: 4.0,
        image_px: SIDE * 14,
        thumb_px: 96,
        ..RenderSpec::new(SiteKind::Sparse)
    };
    render_site(&spec, &site).expect("render the test site");
    let names: Vec<String> = SiteDir::load(&site)
        .expect("load the rendered site")
        .cameras
        .iter()
        .map(|c| c.image.clone())
        .collect();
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

/// A species of the test site with ground truth, and the image richest in it.
pub fn species_and_image(state: &LabelState) -> (String, usize) {
    let site = &state.site;
    let s = (0..site.species.len())
        .max_by(|&a, &b| site.gt_total(a).total_cmp(&site.gt_total(b)))
        .unwrap();
    assert!(site.gt_total(s) > 0.0, "the test site has no target area");
    let p = site.store.patches();
    let n = site.species.len();
    let image = (0..site.store.images())
        .max_by_key(|&i| {
            (0..p)
                .map(|q| site.patch_cover[(i * p + q) * n + s] as u32)
                .sum::<u32>()
        })
        .unwrap();
    (site.species[s].clone(), image)
}

/// The patches of `image` most covered by `species`.
pub fn covered_patches(state: &LabelState, species: &str, image: usize, k: usize) -> Vec<usize> {
    let site = &state.site;
    let s = site.species.iter().position(|x| x == species).unwrap();
    let (p, n) = (site.store.patches(), site.species.len());
    let mut qs: Vec<usize> = (0..p).collect();
    qs.sort_by_key(|&q| std::cmp::Reverse(site.patch_cover[(image * p + q) * n + s]));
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
    assert_eq!(site["name"], json!(state.site.name));
    assert_eq!(site["rows"], json!(GRID));
    assert_eq!(site["cols"], json!(GRID));
    assert_eq!(site["grid_side"], json!(SIDE));
    assert_eq!(site["size"], json!(SIDE * 14));
    assert_eq!(site["species"], json!(state.site.species));
    assert_eq!(site["images"], json!(state.names));
    assert_eq!(site["thumbnail"], json!(true));
    assert_eq!(site["candidate"], json!(state.site.candidate));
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
    assert_eq!(file, json!({"image": name, "patches": clicks}));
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
    let (species, image) = species_and_image(&state);
    let s = state.species_index(&species).unwrap();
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
        let hard = vec![0u32; state.site.store.images() * 9];
        let run = run_species(&state.site, s, &hard, &engine, &cfg, &|_| {}).unwrap();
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

/// Clicks saved through the page drive `simulate --exemplars` to the same curves as the
/// same patches written by hand.
#[test]
fn label_saved_clicks_give_the_same_curves_as_by_hand() {
    let tmp = tempdir();
    let dir = own_site(tmp.path());
    let state = load_state(&dir, None);
    let (species, image) = species_and_image(&state);
    let clicks = covered_patches(&state, &species, image, 4);
    let name = state.names[image].clone();
    let server = start(state);
    let (st, saved) = post_json(
        server.addr(),
        "/api/clicks",
        &json!({"species": species, "image": name, "patches": clicks}),
    );
    assert_eq!(st, 200, "{saved}");
    server.stop().unwrap();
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
    let curves = |exemplars: &str, out: &str| {
        let out = tmp.path().join(out);
        let o = reefscout(&[
            "simulate",
            "--site",
            dir.to_str().unwrap(),
            "--species",
            &species,
            "--exemplars",
            exemplars,
            "--policies",
            "target+ec:fixed,ec:running",
            "--trials",
            "3",
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "simulate: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let summary: Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        let got = &summary["runs"][0]["clicks"];
        (std::fs::read(out.join("curves.csv")).unwrap(), got.clone())
    };
    let (a, clicks_a) = curves(saved["path"].as_str().unwrap(), "saved");
    let (b, clicks_b) = curves(by_hand.to_str().unwrap(), "by-hand");
    assert_eq!(clicks_a, clicks_b);
    assert!(a == b, "the saved clicks gave other curves than by hand");
    assert!(a.len() > 200, "curves.csv is too short");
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
    let species = state.site.species[0].clone();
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
