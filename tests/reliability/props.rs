//! A short property-test smoke over the parsers the fuzz targets in `fuzz/` cover, on random
//! and mutated input: none may panic, and the CSV writer's quoting must round-trip any name.
//! About 20 s of CI time (150 000 cases per parser); the fuzz targets run the same functions
//! for an hour each.

use proptest::prelude::*;
use reefscout::embed::onnx::slice_patch_tokens;
use reefscout::experiment::clicks::parse_clicks;
use reefscout::experiment::spec::ExperimentSpec;
use reefscout::report::csv::{curves_csv, HEADER};
use reefscout::sim::curves::{RewardCurve, TIME_POINTS};
use reefscout::site::manifest::{decode_labels, parse_cameras, parse_manifest};
use reefscout::site::Grid;
use reefscout::store::file::{parse_store_header, PartialStore, StoreDtype, StoreJob, StoreMeta};
use std::path::Path;

fn seed(name: &str) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fuzz/corpus")
            .join(name),
    )
    .unwrap_or_else(|e| panic!("seed {name}: {e}"))
}

/// `bytes` with up to a few random byte edits (overwrite, insert, delete).
fn mutated(name: &'static str) -> impl Strategy<Value = Vec<u8>> {
    let base = seed(name);
    let len = base.len().max(1);
    proptest::collection::vec((0..3u8, 0..len, any::<u8>()), 0..6).prop_map(move |edits| {
        let mut b = base.clone();
        for (kind, at, v) in edits {
            let at = at.min(b.len());
            match kind {
                0 if at < b.len() => b[at] = v,
                1 => b.insert(at, v),
                _ if at < b.len() => {
                    b.remove(at);
                }
                _ => {}
            }
        }
        b
    })
}

/// Cases per parser: sized so the eight together take some tens of seconds of CI time;
/// `REEFSCOUT_SMOKE_CASES` overrides it.
fn smoke_cases() -> u32 {
    std::env::var("REEFSCOUT_SMOKE_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(150_000)
}

fn grid() -> Grid {
    Grid {
        rows: 4,
        cols: 4,
        cell_m: 1.0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: smoke_cases(), ..ProptestConfig::default() })]

    #[test]
    fn site_toml_never_panics(bytes in mutated("site_toml/tiny.toml")) {
        let _ = parse_manifest(Path::new("site.toml"), &String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn cameras_csv_never_panics(bytes in mutated("cameras_csv/cameras.csv"), x0 in -1e3f64..1e3) {
        let _ = parse_cameras(Path::new("cameras.csv"), &String::from_utf8_lossy(&bytes), &grid(), (x0, 0.0));
    }

    #[test]
    fn label_raster_never_panics(bytes in mutated("labels/labels.png")) {
        let _ = decode_labels(Path::new("labels.png"), &bytes, &grid());
    }

    #[test]
    fn store_header_never_panics(bytes in mutated("store/tiny.safetensors")) {
        let _ = parse_store_header(Path::new("s.safetensors"), &bytes);
    }

    #[test]
    fn clicks_json_never_panics(
        bytes in prop_oneof![mutated("clicks_json/pixels.json"), mutated("clicks_json/patches.json")],
    ) {
        let images = ["a.jpg", "b.jpg", "c.png"];
        let text = String::from_utf8_lossy(&bytes);
        let p = Path::new("clicks.json");
        if let Ok(c) = parse_clicks(p, &text, &images, Path::new("cameras.csv"), 56, 14, |_| Ok((100, 80))) {
            prop_assert!(c.image < images.len() && !c.patches.is_empty());
            prop_assert!(c.patches.iter().all(|&q| q < 16), "{:?}", c.patches);
        }
    }

    #[test]
    fn experiment_file_never_panics(
        bytes in prop_oneof![mutated("experiment_toml/tiny.toml"), mutated("experiment_toml/full.toml")],
    ) {
        let _ = ExperimentSpec::parse(&String::from_utf8_lossy(&bytes), Path::new("/exp/experiment.toml"));
    }

    #[test]
    fn token_slicing_never_panics(
        shape in proptest::collection::vec(-2i64..40, 0..5),
        len in 0usize..400,
        batch in 0usize..4,
        images in 0usize..5,
        patches in 0usize..10,
    ) {
        let data = vec![0.5f32; len];
        if let Ok(t) = slice_patch_tokens(&shape, &data, batch, images, patches, 28, 14) {
            prop_assert_eq!(t.values.len(), images * patches * t.dim);
        }
    }

    #[test]
    fn csv_names_round_trip(site in any::<String>(), species in "[a-z,\"\n\r ]{0,12}") {
        let c = RewardCurve {
            site: site.clone(),
            species: species.clone(),
            policy: reefscout::survey::policy::PolicyId::from_columns("target", "fixed").unwrap(),
            mean_pct: vec![1.0; TIME_POINTS],
            std_pct: vec![0.0; TIME_POINTS],
            trials: 3,
        };
        let text = curves_csv(&[c]);
        let mut r = csv::Reader::from_reader(text.as_bytes());
        prop_assert_eq!(r.headers().unwrap().iter().collect::<Vec<_>>().join(","), HEADER);
        let rows: Vec<csv::StringRecord> = r.records().map(|r| r.unwrap()).collect();
        prop_assert_eq!(rows.len(), TIME_POINTS);
        prop_assert_eq!(&rows[50][0], site.as_str());
        prop_assert_eq!(&rows[50][1], species.as_str());
    }
}

/// Writes the seed store of `fuzz/corpus/store/` (run with `--ignored` to refresh it).
#[test]
#[ignore]
fn write_store_seed() {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/store/tiny.safetensors");
    let job = StoreJob {
        model: "tokens_p.onnx".into(),
        model_sha256: "ab".repeat(32),
        size: 28,
        patch_size: 14,
        images: vec!["a.jpg".into(), "b,c.jpg".into()],
        dtype: StoreDtype::F16,
        inference: Default::default(),
    };
    let meta = StoreMeta {
        job,
        grid_side: 2,
        dim: 2,
        cls: true,
        registers: 4,
    };
    let mut w = PartialStore::create(&out, meta).unwrap();
    w.append(&[0.25f32; 2 * 4 * 2]).unwrap();
    w.finish().unwrap();
}
