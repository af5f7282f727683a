//! Site directories: a tiny hand-made site whose ground truth, candidate images, holes and
//! patch coverage are worked out by hand below; every validation error as one line naming
//! the file and the line or field; `site check --json`; and a rendered `synth` site that
//! loads, validates and renders the same bytes twice.

use crate::common::{reefscout, tempdir};
use reefscout::site::manifest::SiteDir;
use reefscout::store::PatchStore;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

// The tiny site: 6×6 cells of 1 m, south-west corner at (100, 200) in the site frame, so
// the grid spans x 100..106 (east) and y 200..206 (north). In the crate's frame (x east,
// y south from the north-west corner (100, 206)) a site point (X, Y) is (X − 100, 206 − Y),
// and cell (row, col) has its centre at (col + 0.5, row + 0.5).
const TINY_TOML: &str = r#"name = "tiny"
[grid]
origin = [100.0, 200.0]
cell_size = 1.0
cols = 6
rows = 6

[images]
cameras = "cameras.csv"
dir = "images"

[ground_truth]
labels = "labels.png"

[ground_truth.species]
orbicella = 2
antillogorgia = 3
gorgonia = 1

[ground_truth.substrate]
hard = [5]
"#;

// Cameras in the crate's frame: a (1, 1), b (4.5, 1.5), c (1.5, 4.5), d (4.5, 5.5).
// a, b and c see 3 m squares (holes beyond 1.5 m), d a 2 m square (beyond 1 m).
const TINY_CAMERAS: &str = "image,x,y,footprint_m
a.jpg,101.0,205.0,3.0
b.jpg,104.5,204.5,3.0
c.jpg,101.5,201.5,3.0
d.jpg,104.5,200.5,2.0
";

/// The 12×12 label raster (2×2 px per cell), row-major from the north-west corner:
/// - gorgonia (1): px 0..3 × py 0..2, so 4 px in cell (0,0) and 2 px (px 2) in cell (0,1);
/// - orbicella (2): px 4..8 × py 5..9. Columns: px 4,5 → col 2, px 6,7 → col 3. Rows:
///   py 5 → row 2 (⌊5·6/12⌋), py 6,7 → row 3, py 8 → row 4. So 2 px in each of (2,2),
///   (2,3), (4,2), (4,3) and 4 px in each of (3,2), (3,3): 16 in all;
/// - hard substrate (5): every px of py 9..12;
/// - antillogorgia (3) appears nowhere (a warning, not an error).
fn tiny_labels() -> Vec<u8> {
    let mut px = vec![0u8; 144];
    for y in 0..12 {
        for x in 0..12 {
            px[y * 12 + x] = match (x, y) {
                (0..=2, 0..=1) => 1,
                (4..=7, 5..=8) => 2,
                (_, 9..) => 5,
                _ => 0,
            };
        }
    }
    px
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap_or_else(|e| panic!("write {}: {e}", path.display()));
}

fn write_png(path: &Path, w: u32, h: u32, px: Vec<u8>) {
    image::GrayImage::from_raw(w, h, px)
        .expect("raster size")
        .save(path)
        .expect("write labels png");
}

/// Writes the tiny site into `dir`, with empty image files.
fn tiny_site(dir: &Path) -> PathBuf {
    write(&dir.join("site.toml"), TINY_TOML);
    write(&dir.join("cameras.csv"), TINY_CAMERAS);
    write_png(&dir.join("labels.png"), 12, 12, tiny_labels());
    std::fs::create_dir_all(dir.join("images")).unwrap();
    for name in ["a.jpg", "b.jpg", "c.jpg", "d.jpg"] {
        write(&dir.join("images").join(name), "");
    }
    dir.to_path_buf()
}

fn load(dir: &Path) -> SiteDir {
    SiteDir::load(dir).unwrap_or_else(|e| panic!("load {}: {e}", dir.display()))
}

fn load_err(dir: &Path) -> String {
    match SiteDir::load(dir) {
        Ok(_) => panic!("{} loaded but should not", dir.display()),
        Err(e) => e.to_string(),
    }
}

/// Asserts a one-line message mentioning every fragment.
fn assert_mentions(msg: &str, fragments: &[&str]) {
    assert_eq!(msg.trim_end().lines().count(), 1, "not one line: {msg}");
    for f in fragments {
        assert!(msg.contains(f), "{msg:?} does not mention {f:?}");
    }
}

/// Runs `site check` on `dir` and asserts it fails with one line on stderr mentioning
/// every fragment.
fn check_fails(dir: &Path, fragments: &[&str]) {
    let o = reefscout(&["site", "check", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "site check succeeded; stderr {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert_mentions(&stderr, fragments);
}

#[test]
fn tiny_site_ground_truth_candidates_and_holes() {
    let tmp = tempdir();
    let site = load(&tiny_site(tmp.path()));
    // Species are ordered by label value, not as written or alphabetically.
    assert_eq!(site.species, ["gorgonia", "orbicella", "antillogorgia"]);
    assert_eq!(site.species_labels, [1, 2, 3]);
    assert_eq!(site.grid.rows, 6);
    assert_eq!(site.grid.cols, 6);
    assert_eq!(site.images[0].centre, (1.0, 1.0));
    assert_eq!(site.images[3].centre, (4.5, 5.5));

    let gt = site.gt_area();
    let at = |row: usize, col: usize, s: usize| gt[(row * 6 + col) * 3 + s];
    assert_eq!(at(0, 0, 0), 4.0);
    assert_eq!(at(0, 1, 0), 2.0);
    for (row, col, px) in [
        (2, 2, 2.0),
        (2, 3, 2.0),
        (3, 2, 4.0),
        (3, 3, 4.0),
        (4, 2, 2.0),
        (4, 3, 2.0),
    ] {
        assert_eq!(at(row, col, 1), px, "orbicella in ({row}, {col})");
    }
    assert_eq!(site.gt_total(), [6, 16, 0]);
    let sum: Vec<f64> = (0..3)
        .map(|s| (0..36).map(|c| gt[c * 3 + s]).sum())
        .collect();
    assert_eq!(sum, [6.0, 16.0, 0.0], "no other cell holds species pixels");

    // Squared distances from each cell centre (col + .5, row + .5) to a (1,1), b (4.5,1.5),
    // c (1.5,4.5), d (4.5,5.5). Rows 0–2 are nearest a (cols 0–2) or b (cols 3–5); rows
    // 4–5 nearest c or d. Row 3, cols 3–5: b and d are equally far (e.g. (3,4) centre
    // (4.5, 3.5): 2² to both), so the tie goes to b, the earlier row of cameras.csv.
    #[rustfmt::skip]
    let want = [
        0, 0, 0, 1, 1, 1,
        0, 0, 0, 1, 1, 1,
        0, 0, 0, 1, 1, 1,
        2, 2, 2, 1, 1, 1,
        2, 2, 2, 3, 3, 3,
        2, 2, 2, 3, 3, 3,
    ];
    assert_eq!(site.candidate, want);

    // Holes: farther than half the candidate's footprint (1.5 m for a, b, c, so d² > 2.25;
    // 1 m for d, so d² > 1). a: (0,2), (1,2), (2,0), (2,1) at 2.5 and (2,2) at 4.5.
    // b: (3,3), (3,5) at 5 and (3,4) at 4; (0,3), (0,5), (2,3), (2,5) at 2 are not.
    // c: its farthest cells are at 2, none. d: (4,3), (4,5) at 2.
    let holes: Vec<(usize, usize)> = site.hole_cells().iter().map(|&c| (c / 6, c % 6)).collect();
    assert_eq!(
        holes,
        [
            (0, 2),
            (1, 2),
            (2, 0),
            (2, 1),
            (2, 2),
            (3, 3),
            (3, 4),
            (3, 5),
            (4, 3),
            (4, 5)
        ]
    );

    let warnings = site.warnings();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert_mentions(&warnings[0], &["antillogorgia", "label 3", "never occurs"]);
    site.check_images().expect("every image file exists");
}

#[test]
fn tiny_site_patch_coverage() {
    let tmp = tempdir();
    let site = load(&tiny_site(tmp.path()));
    // Label pixels are 0.5 m; pixel (px, py) has its centre at ((px + .5)/2, (py + .5)/2).
    //
    // 2×2 patches. Camera c (1.5, 4.5) sees x 0..3, y 3..6; patch (0,1) is x 1.5..3,
    // y 3..4.5: px 3,4,5 × py 6,7,8, of which px 4,5 are orbicella: 6 of 9 = 170/255.
    // Its patch (1,0), py 9,10,11, is all hard substrate.
    // Camera d (4.5, 5.5) sees x 3.5..5.5, y 4.5..6.5; patch (1,0) is px 7,8 × py 11,12,
    // and py 12 lies outside the raster: 2 hard of 4 positions is not mostly hard. Its
    // patch (0,0), py 9,10, is.
    let t = site.patch_truth(2);
    let cover = |img: usize, patch: usize, s: usize| t.cover[(img * 4 + patch) * 3 + s];
    assert_eq!(cover(2, 1, 1), 170);
    assert_eq!(cover(2, 1, 0), 0);
    assert_eq!(cover(2, 0, 1), 0);
    assert!(t.hard[2 * 4 + 2] && t.hard[2 * 4 + 3]);
    assert!(!t.hard[2 * 4] && !t.hard[2 * 4 + 1]);
    assert!(t.hard[3 * 4], "d patch (0,0)");
    assert!(!t.hard[3 * 4 + 2], "d patch (1,0): half outside the raster");
    // Camera a (1, 1) sees x −0.5..2.5, y −0.5..2.5; patch (0,0) is x −.5..1, y −.5..1:
    // 3×3 positions of which px 0,1 × py 0,1 lie in the raster, all gorgonia: 4/9 = 113.
    assert_eq!(cover(0, 0, 0), 113);

    // 3×3 patches of 1 m on camera c: patch (r, k) is px 2k, 2k+1 × py 6+2r, 7+2r. Patch
    // (0,2), px 4,5 × py 6,7, is all orbicella; (1,2), py 8,9, half; (2,2) all hard.
    let store = PatchStore::new("tiny store", vec![1.0; 4 * 9 * 2], 4, 9, 2).unwrap();
    let s = site.into_site(store).expect("into_site");
    assert_eq!(s.cover(2, 2, 1), 1.0);
    assert_eq!(s.cover(2, 5, 1), 128.0 / 255.0);
    assert!(!s.hard_substrate[2 * 9 + 5]);
    assert!(s.hard_substrate[2 * 9 + 8]);
    assert_eq!(s.candidate, site.candidate);
    assert_eq!(s.gt(3 * 6 + 2, 1), 4.0);
    assert_eq!(s.species_index("orbicella").unwrap(), 1);

    // Patches wholly outside the raster are unlabelled: camera b with a 5 m footprint sees
    // x 2..7, y −1..4, so with 10×10 patches of 0.5 m its columns 8 and 9 (x 6..7) lie east
    // of the grid and its rows 0 and 1 (y −1..0) north of it.
    write(
        &tmp.path().join("cameras.csv"),
        &TINY_CAMERAS.replace("b.jpg,104.5,204.5,3.0", "b.jpg,104.5,204.5,5.0"),
    );
    let t = load(tmp.path()).patch_truth(10);
    let b = |row: usize, col: usize| 100 + row * 10 + col;
    for k in 0..10 {
        for patch in [b(k, 8), b(k, 9), b(0, k), b(1, k)] {
            assert_eq!(
                t.cover[patch * 3..patch * 3 + 3],
                [0, 0, 0],
                "patch {patch}"
            );
            assert!(!t.hard[patch]);
        }
    }
    // Its patch (8, 2) is x 3..3.5, y 3..3.5: the one pixel (6, 6), orbicella.
    assert_eq!(t.cover[b(8, 2) * 3 + 1], 255);
}

#[test]
fn site_check_json_on_the_tiny_site() {
    let tmp = tempdir();
    let dir = tiny_site(tmp.path());
    let o = reefscout(&["site", "check", dir.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let want = concat!(
        r#"{"rows":6,"cols":6,"images":4,"holes":10,"#,
        r#""gt_total":{"gorgonia":6,"orbicella":16,"antillogorgia":0},"#,
        r#""candidate":[[0,0,0,1,1,1],[0,0,0,1,1,1],[0,0,0,1,1,1],[2,2,2,1,1,1],[2,2,2,3,3,3],[2,2,2,3,3,3]]"#,
    );
    assert!(text.starts_with(want), "got {text}");
    let v: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    assert_eq!(v["hole_cells"][0], serde_json::json!([0, 2]));
    assert_eq!(v["hard_labels"], serde_json::json!([5]));
    assert!(v["store_images"].is_null(), "no store yet");

    let human = reefscout(&["site", "check", dir.to_str().unwrap()]);
    assert!(human.status.success());
    let text = String::from_utf8(human.stdout).unwrap();
    assert!(text.contains("holes: 10 cells"), "{text}");
    assert!(text.contains("warning: species antillogorgia"), "{text}");
}

/// A real (tiny) embedding store whose metadata lists `images`: one 14-px patch of d = 2 each.
fn fake_store(path: &Path, images: &[&str]) {
    use reefscout::store::file::{PartialStore, StoreDtype, StoreJob, StoreMeta};
    let meta = StoreMeta {
        job: StoreJob {
            model: "test.onnx".into(),
            model_sha256: "0".repeat(64),
            size: 14,
            patch_size: 14,
            images: images.iter().map(|s| s.to_string()).collect(),
            dtype: StoreDtype::F32,
            inference: Default::default(),
        },
        grid_side: 1,
        dim: 2,
        cls: false,
        registers: 0,
    };
    let mut store = PartialStore::create(path, meta).unwrap();
    store.append(&vec![1.0; images.len() * 2]).unwrap();
    store.finish().unwrap();
}

#[test]
fn store_must_hold_every_camera_image() {
    let tmp = tempdir();
    let dir = tiny_site(tmp.path());
    let store = dir.join("embeddings.safetensors");
    fake_store(&store, &["d.jpg", "c.jpg", "b.jpg", "a.jpg", "extra.jpg"]);
    let o = reefscout(&["site", "check", dir.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["store_images"], 5);

    let site = load(&dir);
    let names: Vec<String> = ["d.jpg", "c.jpg", "b.jpg", "a.jpg"]
        .map(String::from)
        .to_vec();
    assert_eq!(site.store_order(&names, &store).unwrap(), [3, 2, 1, 0]);
    let err = site
        .store_order(&names[..2], &store)
        .unwrap_err()
        .to_string();
    assert_mentions(
        &err,
        &["embeddings.safetensors", "2 of 4", "a.jpg", "b.jpg"],
    );

    fake_store(&store, &["a.jpg", "b.jpg", "c.jpg"]);
    check_fails(
        &dir,
        &["embeddings.safetensors", "d.jpg", "not in the store"],
    );
}

#[test]
fn missing_files_name_the_file() {
    let tmp = tempdir();
    let dir = tiny_site(tmp.path());
    std::fs::remove_file(dir.join("site.toml")).unwrap();
    check_fails(&dir, &["site.toml"]);

    let dir = tiny_site(tmp.path());
    std::fs::remove_file(dir.join("cameras.csv")).unwrap();
    assert_mentions(&load_err(&dir), &["cameras.csv"]);

    let dir = tiny_site(tmp.path());
    std::fs::remove_file(dir.join("labels.png")).unwrap();
    assert_mentions(&load_err(&dir), &["labels.png"]);

    let dir = tiny_site(tmp.path());
    std::fs::remove_file(dir.join("images").join("c.jpg")).unwrap();
    let err = load(&dir).check_images().unwrap_err().to_string();
    assert_mentions(&err, &["images", "1 of 4", "c.jpg", "cameras.csv line 4"]);
    check_fails(&dir, &["c.jpg", "missing"]);
}

#[test]
fn camera_errors_name_the_line_and_field() {
    let tmp = tempdir();
    let dir = tiny_site(tmp.path());
    let csv = dir.join("cameras.csv");
    let cases: [(&str, &[&str]); 9] = [
        (
            "image,x,y,footprint_m\na.jpg,101,205,3\nb.jpg,104,204,3\na.jpg,102,203,3\n",
            &["cameras.csv", "line 4", "a.jpg", "line 2"],
        ),
        (
            "image,x,y,footprint_m\na.jpg,101,205,3\nb.jpg,107,204,3\n",
            &["cameras.csv", "line 3", "b.jpg", "outside the grid"],
        ),
        (
            "image,x,y,footprint_m\na.jpg,101,199.5,3\n",
            &["cameras.csv", "line 2", "outside the grid"],
        ),
        (
            "image,x,y,footprint_m,heading_deg\na.jpg,101,205,3,north\n",
            &[
                "cameras.csv",
                "line 2",
                "field heading_deg",
                "not a finite number",
            ],
        ),
        (
            "img,x,y,footprint\na.jpg,101,205,3\n",
            &["cameras.csv", "line 1", "header"],
        ),
        (
            "image,x,y,footprint_m\na.jpg,NaN,205,3\n",
            &["cameras.csv", "line 2", "field x"],
        ),
        (
            "image,x,y,footprint_m\na.jpg,101,205,-2\n",
            &["cameras.csv", "line 2", "footprint_m", "> 0"],
        ),
        (
            "image,x,y,footprint_m\na.jpg,101,205\n",
            &["cameras.csv", "line 2", "3 fields"],
        ),
        ("image,x,y,footprint_m\n", &["cameras.csv", "no cameras"]),
    ];
    for (text, fragments) in cases {
        write(&csv, text);
        assert_mentions(&load_err(&dir), fragments);
    }
    write(
        &csv,
        "image,x,y,footprint_m\na.jpg,101,205,3\nb.jpg,104,204,3\na.jpg,102,203,3\n",
    );
    check_fails(&dir, &["cameras.csv", "line 4", "line 2"]);
    write(&csv, "image,x,y,footprint_m,heading_deg\na.jpg,101,205,3\n");
    check_fails(&dir, &["cameras.csv", "line 2", "4 fields", "heading_deg"]);
}

/// A turned image sees what a north-up image sees in the world turned the other way: the
/// tiny site's labels turned 90° counter-clockwise (R[r][c] = L[c][11 − r]) under a
/// north-up camera give the same patch truth as the original labels under the camera at
/// the matching place with heading 90°. Two code paths (the axis-aligned spans and the
/// turned squares) must agree pixel for pixel; the camera sits so that no patch edge passes
/// through a pixel centre.
#[test]
fn a_turned_image_sees_the_turned_world() {
    let (turned, upright) = (tempdir(), tempdir());
    let labels = tiny_labels();
    let toml = TINY_TOML.replace("origin = [100.0, 200.0]", "origin = [0.0, 0.0]");
    for dir in [turned.path(), upright.path()] {
        tiny_site(dir);
        write(&dir.join("site.toml"), &toml);
    }
    // Crate frame (2.6, 3.1) is site (2.6, 2.9); turned counter-clockwise it is crate
    // (3.1, 6 − 2.6) = site (3.1, 2.6).
    write(
        &turned.path().join("cameras.csv"),
        "image,x,y,footprint_m,heading_deg\na.jpg,2.6,2.9,3.0,90\n",
    );
    write(
        &upright.path().join("cameras.csv"),
        "image,x,y,footprint_m\na.jpg,3.1,2.6,3.0\n",
    );
    let rotated: Vec<u8> = (0..144)
        .map(|i| labels[(i % 12) * 12 + 11 - i / 12])
        .collect();
    write_png(&upright.path().join("labels.png"), 12, 12, rotated);
    let a = load(turned.path());
    let b = load(upright.path());
    assert_eq!(a.cameras[0].heading_deg, 90.0);
    for side in [3, 6, 7] {
        let (ta, tb) = (a.patch_truth(side), b.patch_truth(side));
        assert_eq!(ta, tb, "{side}×{side} patches");
    }
    // Not trivially equal: the same camera north-up on the original labels sees otherwise.
    write(
        &turned.path().join("cameras.csv"),
        "image,x,y,footprint_m,heading_deg\na.jpg,2.6,2.9,3.0,0\n",
    );
    assert_ne!(load(turned.path()).patch_truth(3), b.patch_truth(3));
}

#[test]
fn manifest_errors_name_the_field() {
    let tmp = tempdir();
    let dir = tiny_site(tmp.path());
    let toml = dir.join("site.toml");
    let cases: [(&str, &str, &[&str]); 8] = [
        (
            "cell_size = 1.0",
            "cell_size = 0.0",
            &["site.toml", "grid.cell_size"],
        ),
        (
            "cell_size = 1.0",
            "cell_size = nan",
            &["site.toml", "grid.cell_size"],
        ),
        (
            "cell_size = 1.0",
            "cell_size = -1.0",
            &["site.toml", "grid.cell_size"],
        ),
        ("rows = 6", "rows = 0", &["site.toml", "grid.rows", "≥ 1"]),
        ("cols = 6", "cols = -3", &["site.toml", "grid.cols"]),
        (
            "gorgonia = 1",
            "gorgonia = 300",
            &["site.toml", "ground_truth.species.gorgonia", "0..=255"],
        ),
        (
            "gorgonia = 1",
            "gorgonia = 2",
            &["site.toml", "label value already used"],
        ),
        ("cols = 6", "cols = \"six\"", &["site.toml", "line 5"]),
    ];
    for (from, to, fragments) in cases {
        write(&toml, &TINY_TOML.replace(from, to));
        assert_mentions(&load_err(&dir), fragments);
    }
    write(&toml, &TINY_TOML.replace("hard = [5]", "hard = [5, 256]"));
    assert_mentions(
        &load_err(&dir),
        &["site.toml", "ground_truth.substrate.hard[1]"],
    );
    write(
        &toml,
        &TINY_TOML.replace("rows = 6", "rows = 6\nspacing = 2"),
    );
    assert_mentions(&load_err(&dir), &["site.toml", "line 7", "spacing"]);
    write(&toml, &TINY_TOML.replace("rows = 6", "rows = 0"));
    check_fails(&dir, &["site.toml", "grid.rows"]);

    // An unknown species: a name the site does not define.
    write(&toml, TINY_TOML);
    let err = load(&dir)
        .species_index("acropora")
        .unwrap_err()
        .to_string();
    assert_mentions(
        &err,
        &["site.toml", "ground_truth.species", "acropora", "gorgonia"],
    );
    // Without a substrate list the site loads, with a warning.
    write(
        &toml,
        &TINY_TOML.replace("[ground_truth.substrate]\nhard = [5]\n", ""),
    );
    let site = load(&dir);
    assert!(site.hard_labels.is_none());
    assert!(site
        .warnings()
        .iter()
        .any(|w| w.contains("no patch counts as hard")));
    assert!(site.patch_truth(2).hard.iter().all(|&h| !h));
}

#[test]
fn label_raster_errors_name_the_file() {
    let tmp = tempdir();
    let dir = tiny_site(tmp.path());
    let png = dir.join("labels.png");
    // 12×13 is within a pixel of the grid's square aspect; 12×10 is not.
    write_png(&png, 12, 13, vec![0; 12 * 13]);
    let site = load(&dir);
    assert_eq!((site.labels.width, site.labels.height), (12, 13));
    write_png(&png, 12, 10, vec![0; 120]);
    assert_mentions(&load_err(&dir), &["labels.png", "12×10", "aspect"]);
    check_fails(&dir, &["labels.png", "aspect"]);
    image::RgbImage::new(12, 12).save(&png).unwrap();
    assert_mentions(&load_err(&dir), &["labels.png", "8-bit greyscale"]);
    write(&png, "not a png");
    assert_mentions(&load_err(&dir), &["labels.png"]);
}

/// Renders a small sparse site into `dir` through the binary.
fn synth(dir: &Path, seed: &str) {
    let o = reefscout(&[
        "synth",
        "--site",
        "sparse",
        "--out",
        dir.to_str().unwrap(),
        "--grid",
        "12",
        "--image-px",
        "140",
        "--seed",
        seed,
    ]);
    assert!(
        o.status.success(),
        "synth: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Every file under `dir`, by relative path.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn rendered_site_loads_and_is_deterministic() {
    let tmp = tempdir();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    synth(&a, "0");
    synth(&b, "0");
    synth(&c, "1");
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert_eq!(
        fa.len(),
        5 + 144,
        "site.toml, cameras.csv, labels, ortho, thumb, 144 images"
    );
    assert!(fa == fb, "same seed, different bytes");
    assert!(
        fa[Path::new("labels.png")] != fc[Path::new("labels.png")],
        "seeds 0 and 1 alike"
    );

    let site = load(&a);
    assert_eq!(
        (site.grid.rows, site.grid.cols, site.cameras.len()),
        (12, 12, 144)
    );
    assert_eq!(site.species, ["gorgonia", "orbicella", "antillogorgia"]);
    assert!(
        site.gt_total().iter().all(|&t| t > 0),
        "{:?}",
        site.gt_total()
    );
    assert!(site.hole_cells().is_empty());
    assert!(site.warnings().is_empty(), "{:?}", site.warnings());
    site.check_images().unwrap();
    // One camera per cell, near its centre (jitter ≤ 3 cm plus half a pixel).
    for (cell, &cand) in site.candidate.iter().enumerate() {
        assert_eq!(cand, cell);
        let (x, y) = site.grid.centre(site.grid.cell(cell));
        let im = &site.images[cell];
        let d = (im.centre.0 - x).abs().max((im.centre.1 - y).abs());
        assert!(d <= 0.03 + 0.5 / 28.0, "cell {cell}: camera {d} m off");
    }
    let img = image::open(a.join("images").join(&site.cameras[0].image)).unwrap();
    assert_eq!((img.width(), img.height()), (140, 140));
    // Every label value is a species or a named habitat.
    let named: Vec<u8> = site
        .species_labels
        .iter()
        .copied()
        .chain(site.habitat_labels.iter().map(|&(_, v)| v))
        .collect();
    assert!(site.labels.pixels.iter().all(|v| named.contains(v)));
    let store = PatchStore::new("synth store", vec![1.0; 144 * 784 * 2], 144, 784, 2).unwrap();
    let s = site.into_site(store).expect("into_site validates");
    for sp in 0..3 {
        let best = (0..144 * 784)
            .map(|i| s.cover(i / 784, i % 784, sp))
            .fold(0.0f32, f32::max);
        assert!(best >= 0.5, "species {sp}: no patch half covered");
    }
    assert!(s.hard_substrate.iter().any(|&h| h) && !s.hard_substrate.iter().all(|&h| h));

    let o = reefscout(&["site", "check", a.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn synth_refuses_bad_settings_in_one_line() {
    let tmp = tempdir();
    let out = tmp.path().join("x");
    // Each setting is named by its flag and the value as typed (centimetres for the jitter).
    for (flag, value, fragments) in [
        (
            "--image-px",
            "4",
            ["invalid setting --image-px=4", "16..=4096"],
        ),
        (
            "--jitter-cm",
            "500",
            ["invalid setting --jitter-cm=500", "half a cell"],
        ),
        ("--quality", "0", ["invalid setting --quality=0", "1..=100"]),
        // A huge number prints compactly, as the user could have typed it.
        (
            "--site-m",
            "1e300",
            ["invalid setting --site-m=1e300", "1 cm to 100 m"],
        ),
    ] {
        let o = reefscout(&[
            "synth",
            "--site",
            "uniform",
            "--out",
            out.to_str().unwrap(),
            flag,
            value,
        ]);
        assert!(!o.status.success());
        assert_mentions(&String::from_utf8_lossy(&o.stderr), &fragments);
        assert!(!out.join("site.toml").exists());
    }
}
