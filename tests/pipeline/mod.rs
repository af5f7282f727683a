//! The whole pipeline on rendered imagery: `synth` a small sparse site, `embed` it with the
//! descriptor model from `assets/`, `simulate` every species, and check that Target+EC beats
//! the lawnmower at time 40; plus `--exemplars` clicks in pixel coordinates mapped through
//! the resize and crop of a non-square image, and `simulate`'s refusals.

use crate::common::{reefscout, tempdir};
use crate::embed::have_onnxruntime;
use reefscout::experiment::clicks::read_clicks;
use reefscout::site::manifest::SiteDir;
use std::collections::HashMap;
use std::path::Path;
use std::process::Output;

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A sparse site of 15×15 cells over 10 m with 252-px images (18×18 patches).
fn render(dir: &Path, image_px: &str) {
    let d = dir.to_str().unwrap();
    let o = reefscout(&[
        "synth",
        "--site",
        "sparse",
        "--out",
        d,
        "--grid",
        "15",
        "--site-m",
        "10",
        "--image-px",
        image_px,
    ]);
    ok(&o, "synth");
}

fn embed(dir: &Path, size: &str) {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/descriptor.onnx");
    let images = dir.join("images");
    let store = dir.join("embeddings.safetensors");
    let o = reefscout(&[
        "embed",
        "--model",
        model.to_str().unwrap(),
        "--images",
        images.to_str().unwrap(),
        "--out",
        store.to_str().unwrap(),
        "--size",
        size,
    ]);
    ok(&o, "embed");
}

/// `curves.csv` as (policy, context) → mean percent per time point.
fn curves(path: &Path) -> HashMap<(String, String), Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (p, c, t, m) = (
        col("policy"),
        col("context"),
        col("time_pct"),
        col("mean_pct"),
    );
    let mut out: HashMap<(String, String), Vec<f64>> = HashMap::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let v = out.entry((f[p].into(), f[c].into())).or_default();
        assert_eq!(
            v.len(),
            f[t].parse::<usize>().unwrap(),
            "rows in time order"
        );
        v.push(f[m].parse().unwrap());
    }
    out
}

#[test]
fn rendered_site_synth_embed_simulate_target_ec_beats_the_lawnmower() {
    if !have_onnxruntime("rendered_site_synth_embed_simulate") {
        return;
    }
    let tmp = tempdir();
    let site = tmp.path().join("site");
    render(&site, "252");
    embed(&site, "252");
    let check = reefscout(&["site", "check", site.to_str().unwrap(), "--json"]);
    ok(&check, "site check");
    let json: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(
        (json["rows"].clone(), json["holes"].clone()),
        (15.into(), 0.into())
    );
    for species in ["gorgonia", "orbicella", "antillogorgia"] {
        let out = tmp.path().join(format!("out_{species}"));
        let o = reefscout(&[
            "simulate",
            "--site",
            site.to_str().unwrap(),
            "--species",
            species,
            "--trials",
            "20",
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ]);
        ok(&o, "simulate");
        let c = curves(&out.join("curves.csv"));
        let at40 = |p: &str, ctx: &str| c[&(p.to_string(), ctx.to_string())][40];
        let lawnmower = at40("lawnmower", "none");
        assert_eq!(c[&("lawnmower".into(), "none".into())][100], 100.0);
        for ctx in ["fixed", "running"] {
            let ours = at40("target+ec", ctx);
            eprintln!("{species}: t=40 target+ec ({ctx}) {ours:.1}% vs lawnmower {lawnmower:.1}%");
            assert!(
                ours > lawnmower + 10.0,
                "{species} ({ctx}): target+ec {ours:.1}% vs lawnmower {lawnmower:.1}% at t=40"
            );
        }
        for kind in ["reward", "heatmap", "scatter"] {
            let png = out.join(format!("{kind}_sparse_{species}.png"));
            assert!(png.is_file(), "{} missing", png.display());
        }
        // The heatmap carries the orthomosaic thumbnail: a wider figure than 3 panels.
        let heatmap = image::open(out.join(format!("heatmap_sparse_{species}.png"))).unwrap();
        assert!(heatmap.width() > 4 * 300, "width {}", heatmap.width());
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["format"], 2);
        assert_eq!(summary["sites"][0]["dim"], 48);
        assert_eq!(summary["sites"][0]["patches_per_image"], 18 * 18);
        assert!(summary["runs"][0]["monotonicity"]["slope"].is_number());
    }
}

/// A site whose first camera's image is a 700×400 photo (the rest are unused here).
fn site_with_wide_image(dir: &Path) -> SiteDir {
    render(dir, "140");
    let site = SiteDir::load(dir).unwrap();
    let first = site.image_dir.join(&site.cameras[0].image);
    image::RgbImage::from_pixel(700, 400, image::Rgb([90, 120, 60]))
        .save_with_format(&first, image::ImageFormat::Jpeg)
        .unwrap();
    site
}

#[test]
fn pixel_clicks_map_through_the_resize_and_crop_of_a_non_square_image() {
    let tmp = tempdir();
    let site = site_with_wide_image(tmp.path());
    let name = site.cameras[0].image.clone();
    let clicks = tmp.path().join("clicks.json");
    // 700×400 at --size 252: scale 252/400 = 0.63 to 441×252, crop x from floor(189/2) = 94.
    // A click's pixel centre (x + 0.5, y + 0.5) lands at (0.63·(x + 0.5) − 94, 0.63·(y + 0.5))
    // in the crop, in patch (⌊·/14⌋) of an 18-patch-wide grid:
    // - (350, 200) → (126.8, 126.3) → col 9, row 9 → 171;
    // - (500, 50) → (221.3, 31.8) → col 15, row 2 → 51;
    // - (160, 399) → (7.1, 251.7) → col 0, row 17 → 306;
    // - (351, 201) → (127.5, 126.9) → patch 171 again, merged.
    let body = format!(
        r#"{{"image": "{name}", "pixels": [[350, 200], [500, 50], [160, 399], [351, 201]]}}"#
    );
    std::fs::write(&clicks, body).unwrap();
    let got = read_clicks(&clicks, &site, 252, 14).unwrap();
    assert_eq!(got.image, 0);
    assert_eq!(got.patches, vec![171, 51, 306]);

    // Outside the centre crop: x = 10 maps to 0.63·10.5 − 94 < 0.
    let body = format!(r#"{{"image": "{name}", "pixels": [[350, 200], [10, 10]]}}"#);
    std::fs::write(&clicks, body).unwrap();
    let err = read_clicks(&clicks, &site, 252, 14)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("clicks.json") && err.contains("pixels[1]"),
        "{err}"
    );
    assert!(err.contains("700×400"), "{err}");

    // Patch indices pass through; an image that is not a camera, both fields, or a patch
    // beyond the grid are refused, naming the file and field.
    std::fs::write(
        &clicks,
        format!(r#"{{"image": "{name}", "patches": [3, 4]}}"#),
    )
    .unwrap();
    assert_eq!(
        read_clicks(&clicks, &site, 252, 14).unwrap().patches,
        vec![3, 4]
    );
    for (body, needle) in [
        (
            r#"{"image": "nope.jpg", "patches": [1]}"#.to_string(),
            "nope.jpg",
        ),
        (
            format!(r#"{{"image": "{name}", "patches": [1], "pixels": [[1, 1]]}}"#),
            "exactly one",
        ),
        (format!(r#"{{"image": "{name}", "patches": [324]}}"#), "324"),
        (
            format!(r#"{{"image": "{name}", "patches": []}}"#),
            "no patch",
        ),
        ("{\"image\": 3}".to_string(), "not a clicks file"),
    ] {
        std::fs::write(&clicks, &body).unwrap();
        let err = read_clicks(&clicks, &site, 252, 14)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("clicks.json") && err.contains(needle),
            "{body}: {err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

#[test]
fn simulate_refuses_bad_input_in_one_line_before_writing() {
    let tmp = tempdir();
    let site = tmp.path().join("site");
    render(&site, "140");
    let out = tmp.path().join("out");
    let s = site.to_str().unwrap();
    let o = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        // No embedding store yet.
        (vec!["--species", "gorgonia"], "embeddings.safetensors"),
        (
            vec!["--species", "gorgonia", "--policies", "zigzag"],
            "zigzag",
        ),
        (
            vec!["--species", "gorgonia", "--policies", "segmentation:fixed"],
            "segmentation",
        ),
        (vec!["--species", "gorgonia", "--sigma", "0.3"], "sigma"),
        (vec!["--species", "gorgonia", "--sigma", "0.3,1.5"], "sigma"),
        (vec!["--species", "gorgonia", "--trials", "0"], "trials"),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["simulate", "--site", s, "--out", o];
        args.extend(&extra);
        let r = reefscout(&args);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{extra:?} succeeded");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{extra:?}: {stderr}");
        assert!(stderr.contains(needle), "{extra:?}: {stderr}");
        assert!(
            !out.join("summary.json").exists(),
            "{extra:?}: wrote a summary"
        );
    }
}

#[test]
fn simulate_refuses_an_unknown_species() {
    if !have_onnxruntime("simulate_refuses_an_unknown_species") {
        return;
    }
    let tmp = tempdir();
    let site = tmp.path().join("site");
    render(&site, "140");
    embed(&site, "140");
    let out = tmp.path().join("out");
    let r = reefscout(&[
        "simulate",
        "--site",
        site.to_str().unwrap(),
        "--species",
        "acropora",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        stderr.contains("acropora") && stderr.contains("gorgonia"),
        "{stderr}"
    );
    assert!(!out.join("summary.json").exists());
}
