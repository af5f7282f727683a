//! The label page's speed on a 30×30 site at d = 768 with 37×37 patches (a 3.8 GB store),
//! each figure beside `reefscout score` doing the same scoring in the same run. Ignored by
//! default (it writes the store and needs a release build to mean anything):
//!
//! ```sh
//! cargo test --release --test tests label_speed -- --ignored --nocapture
//! ```
//!
//! It prints the load average, since on a shared machine the times scale with it.

use super::{covered_patches, http, load_state, species_and_image, start};
use crate::common::{reefscout, tempdir};
use reefscout::site::manifest::SiteDir;
use reefscout::site::render::{render_site, RenderSpec};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
use reefscout::store::file::{PartialStore, StoreDtype, StoreJob, StoreMeta};
use safetensors::tensor::{serialize_to_file, Dtype, TensorView};
use serde_json::{json, Value};
use std::path::Path;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn write_tensors(path: &Path, tensors: &[(&str, Vec<f32>, Vec<usize>)]) {
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(name, data, shape)| {
            (
                name.to_string(),
                TensorView::new(Dtype::F32, shape.clone(), bytemuck::cast_slice(data)).unwrap(),
            )
        })
        .collect();
    serialize_to_file(views, None, path).unwrap();
}

/// Wall seconds of one `reefscout score` run.
fn score_cli(patches: &Path, exemplars: &Path, classes: &str, sigma: &str, out: &Path) -> f64 {
    let start = Instant::now();
    let o = reefscout(&[
        "score",
        "--patches",
        patches.to_str().unwrap(),
        "--exemplars",
        exemplars.to_str().unwrap(),
        "--classes",
        classes,
        "--sigma",
        sigma,
        "--backend",
        "cpu",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = start.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    s
}

#[test]
#[ignore = "writes a 3.8 GB store; run with --release --ignored"]
fn label_speed_on_a_30x30_site_at_d768() {
    let tmp = tempdir();
    let dir = tmp.path().join("site");
    // The imagery only has to exist: small images, the store says 518 px.
    let spec = RenderSpec {
        image_px: 64,
        thumb_px: 256,
        ..RenderSpec::new(SiteKind::Sparse)
    };
    render_site(&spec, &dir).unwrap();
    let names: Vec<String> = SiteDir::load(&dir)
        .unwrap()
        .cameras
        .iter()
        .map(|c| c.image.clone())
        .collect();
    {
        let site = generate(&SyntheticSpec::new(SiteKind::Sparse)).unwrap();
        let meta = StoreMeta {
            job: StoreJob {
                model: "synthetic".into(),
                model_sha256: "0".repeat(64),
                size: 518,
                patch_size: 14,
                images: names,
                dtype: StoreDtype::F32,
                inference: Default::default(),
            },
            grid_side: 37,
            dim: 768,
            cls: false,
            registers: 0,
        };
        let mut store = PartialStore::create(&dir.join("embeddings.safetensors"), meta).unwrap();
        store.append(site.store.data()).unwrap();
        store.finish().unwrap();
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "load average: {}",
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    let t = Instant::now();
    let state = load_state(&dir, None);
    println!(
        "load and precompute: {:.1} s (engine {})",
        t.elapsed().as_secs_f64(),
        state.engine.describe()
    );
    let (species, image) = species_and_image(&state);
    let clicks = covered_patches(&state, &species, image, 5);
    let name = state.names[image].clone();
    let server = start(state.clone());
    let post = |map: bool| {
        let body =
            serde_json::to_vec(&json!({"image": name, "patches": clicks, "map": map})).unwrap();
        let start = Instant::now();
        let (st, _, answer) = http(server.addr(), "POST", "/api/score", Some(&body));
        let wall = start.elapsed().as_secs_f64() * 1e3;
        assert_eq!(st, 200);
        let v: Value = serde_json::from_slice(&answer).unwrap();
        (v, wall)
    };
    let (mut overlay, mut overlay_wall, mut map, mut map_wall) = (vec![], vec![], vec![], vec![]);
    let mut last = Value::Null;
    for _ in 0..7 {
        let (v, w) = post(false);
        overlay.push(v["timing_ms"]["overlay"].as_f64().unwrap());
        overlay_wall.push(w);
        let (v, w) = post(true);
        map.push(
            v["timing_ms"]["overlay"].as_f64().unwrap() + v["timing_ms"]["map"].as_f64().unwrap(),
        );
        map_wall.push(w);
        last = v;
    }
    server.stop().unwrap();

    // The same scoring through `reefscout score`: the clicked image against the clicks, and
    // every image against the clicks and the Fixed sample.
    let store = &state.store;
    let rows = |image: usize, qs: &[usize]| -> Vec<f32> {
        qs.iter()
            .flat_map(|&q| store.patch(image, q).to_vec())
            .collect()
    };
    let sample: Vec<usize> = serde_json::from_value(last["context_sample"].clone()).unwrap();
    let exemplars = tmp.path().join("exemplars.safetensors");
    write_tensors(
        &exemplars,
        &[
            ("target", rows(image, &clicks), vec![clicks.len(), 768]),
            ("context", rows(image, &sample), vec![sample.len(), 768]),
        ],
    );
    let one = tmp.path().join("one.safetensors");
    write_tensors(
        &one,
        &[("patches", store.image(image).to_vec(), vec![1, 1369, 768])],
    );
    let out = tmp.path().join("scores.safetensors");
    let cli_one: Vec<f64> = (0..3)
        .map(|_| score_cli(&one, &exemplars, "target", "0.3", &out) * 1e3)
        .collect();
    let whole = dir.join("embeddings.safetensors");
    let cli_all: Vec<f64> = (0..3)
        .map(|_| score_cli(&whole, &exemplars, "target,context", "0.3,0.1", &out) * 1e3)
        .collect();
    println!(
        "click → overlay: server {:.1} ms (HTTP round trip {:.1} ms); `reefscout score` of the \
         image against the clicks: {:.0} ms; ratio {:.1}×",
        median(overlay.clone()),
        median(overlay_wall.clone()),
        median(cli_one.clone()),
        median(cli_one.clone()) / median(overlay.clone())
    );
    println!(
        "click → site map: server {:.0} ms (HTTP round trip {:.0} ms); `reefscout score` of all \
         {} images against the clicks and the Fixed sample: {:.0} ms; ratio {:.1}×",
        median(map.clone()),
        median(map_wall.clone()),
        store.images(),
        median(cli_all.clone()),
        median(cli_all.clone()) / median(map.clone())
    );
    // The targets (100 ms, 1 s) are for a quiet 2-core machine; a shared one is judged by
    // the ratio to `reefscout score` in the same run.
    assert!(median(overlay) < 100.0, "the overlay took over 100 ms");
    assert!(
        median(map) < median(cli_all),
        "the site map was no faster than `reefscout score`"
    );
}
