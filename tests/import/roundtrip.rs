//! The whole way in, through the binary: a rendered reef exported as a survey
//! (`synth --export metashape`), rebuilt by `import metashape`, gives back the native site:
//! its cameras within 1 cm and 0.1°, its label raster class for class, and with north-up
//! images and the `nearest` rule the same `curves.csv` from `simulate`. Then `evaluate`
//! runs every policy on the imported site under both candidate rules.

use crate::common::{reefscout, tempdir};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const SPECIES: &str = "gorgonia,orbicella,antillogorgia";
/// The rendered reef's hard bottom: its hard habitats and the colonies, which cover it.
const SUBSTRATE: &str = "pavement,reef,sponge,rock,gorgonia,orbicella,antillogorgia";

fn run_ok(args: &[&str]) -> String {
    let o = reefscout(args);
    assert!(
        o.status.success(),
        "reefscout {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A rendered 8×8 site with its export, and the site `import metashape` makes of it.
fn native_and_imported(root: &Path, headings: &str) -> (PathBuf, PathBuf) {
    let native = root.join("native").join("sparse");
    let imported = root.join("imported").join("sparse");
    let n = native.to_str().unwrap();
    run_ok(&[
        "synth",
        "--site",
        "sparse",
        "--grid",
        "8",
        "--image-px",
        "112",
        "--thumb-px",
        "64",
        "--headings",
        headings,
        "--export",
        "metashape",
        "--out",
        n,
    ]);
    let m = native.join("metashape");
    let p = |f: &str| m.join(f).to_str().unwrap().to_string();
    let images = native.join("images");
    let manifest: toml::Table = std::fs::read_to_string(native.join("site.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let cell = manifest["grid"]["cell_size"]
        .as_float()
        .unwrap()
        .to_string();
    run_ok(&[
        "import",
        "metashape",
        "--cameras",
        &p("cameras.xml"),
        "--images",
        images.to_str().unwrap(),
        "--ortho",
        &p("ortho.tif"),
        "--dem",
        &p("dem.tif"),
        "--taglab",
        &p("taglab.json"),
        "--species",
        SPECIES,
        "--substrate",
        SUBSTRATE,
        "--cell-m",
        &cell,
        "--out",
        imported.to_str().unwrap(),
    ]);
    (native, imported)
}

/// `cameras.csv` rows: image and (x, y, footprint, heading; 0 without the column).
fn cameras(site: &Path) -> Vec<(String, [f64; 4])> {
    let text = std::fs::read_to_string(site.join("cameras.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f.get(i).map_or(0.0, |v| v.parse::<f64>().unwrap());
            (f[0].to_string(), [num(1), num(2), num(3), num(4)])
        })
        .collect()
}

fn assert_cameras_match(native: &Path, imported: &Path) {
    let (a, b) = (cameras(native), cameras(imported));
    assert_eq!(a.len(), b.len());
    for ((na, ca), (nb, cb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        let d = ((ca[0] - cb[0]).powi(2) + (ca[1] - cb[1]).powi(2)).sqrt();
        assert!(d <= 0.01, "{na}: centre {d} m off");
        assert!(
            (ca[2] - cb[2]).abs() <= 0.01,
            "{na}: footprint {} vs {}",
            ca[2],
            cb[2]
        );
        let turn = (ca[3] - cb[3]).rem_euclid(360.0);
        assert!(
            turn.min(360.0 - turn) <= 0.1,
            "{na}: heading {} vs {}",
            ca[3],
            cb[3]
        );
    }
}

/// The label raster as class names per pixel (label values may be numbered otherwise).
fn classes(site: &Path) -> (u32, u32, Vec<String>) {
    let t: toml::Table = std::fs::read_to_string(site.join("site.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let gt = t["ground_truth"].as_table().unwrap();
    let mut name = BTreeMap::new();
    for part in ["species", "habitats"] {
        for (n, v) in gt[part].as_table().unwrap() {
            name.insert(v.as_integer().unwrap() as u8, n.clone());
        }
    }
    let img = image::open(site.join(gt["labels"].as_str().unwrap()))
        .unwrap()
        .into_luma8();
    let px = img
        .pixels()
        .map(|p| name.get(&p.0[0]).cloned().unwrap_or_default())
        .collect();
    (img.width(), img.height(), px)
}

#[test]
fn an_exported_reef_imports_back_to_the_same_site_and_the_same_curves() {
    let tmp = tempdir();
    let (native, imported) = native_and_imported(tmp.path(), "north-up");
    assert_cameras_match(&native, &imported);
    let (a, b) = (classes(&native), classes(&imported));
    assert_eq!((a.0, a.1), (b.0, b.1), "label raster size");
    let differ = a.2.iter().zip(&b.2).filter(|(x, y)| x != y).count();
    assert_eq!(differ, 0, "{differ} label pixels change class");
    run_ok(&["site", "check", imported.to_str().unwrap()]);

    let store = native.join("embeddings.safetensors");
    run_ok(&[
        "embed",
        "--model",
        concat!(env!("CARGO_MANIFEST_DIR"), "/assets/descriptor.onnx"),
        "--images",
        native.join("images").to_str().unwrap(),
        "--size",
        "112",
        "--out",
        store.to_str().unwrap(),
    ]);
    std::fs::copy(&store, imported.join("embeddings.safetensors")).unwrap();
    let curves = |site: &Path, out: &str| {
        let out = tmp.path().join(out);
        run_ok(&[
            "simulate",
            "--site",
            site.to_str().unwrap(),
            "--species",
            "orbicella",
            "--trials",
            "3",
            "--sigma",
            "0.5,0.5",
            "--backend",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ]);
        std::fs::read(out.join("curves.csv")).unwrap()
    };
    assert_eq!(
        curves(&native, "sim-native"),
        curves(&imported, "sim-imported")
    );

    // Every policy on the imported site, under both rules: each rule its own curves.
    let exp = tmp.path().join("exp.toml");
    std::fs::write(
        &exp,
        format!(
            "name = \"imported\"\ntrials = 2\nbackend = \"cpu\"\npolicies = \"all\"\n\n[[site]]\nname = \"sparse\"\ndir = {:?}\nspecies = [\"orbicella\"]\nsigma_target = 0.5\nsigma_context = 0.5\n\n[sweep]\ncandidates = [\"nearest\", \"random\"]\n",
            imported.to_str().unwrap()
        ),
    )
    .unwrap();
    let out = tmp.path().join("eval");
    run_ok(&[
        "evaluate",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mut curves: BTreeMap<(String, String, String), Vec<String>> = BTreeMap::new();
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        curves
            .entry((f[8].into(), f[9].into(), f[f.len() - 1].into()))
            .or_default()
            .push(f[11].into());
    }
    let policies: Vec<&(String, String, String)> =
        curves.keys().filter(|k| k.2 == "nearest").collect();
    assert!(policies.len() >= 10, "{policies:?}");
    let moved = policies
        .iter()
        .filter(|k| curves[k] != curves[&(k.0.clone(), k.1.clone(), "random".into())])
        .count();
    assert!(
        moved >= policies.len() / 2,
        "only {moved} curves move under random"
    );
}

#[test]
fn turned_images_import_with_their_headings() {
    let tmp = tempdir();
    let (native, imported) = native_and_imported(tmp.path(), "varied");
    assert!(
        cameras(&native).iter().filter(|(_, c)| c[3] > 1.0).count() > 32,
        "the headings vary"
    );
    assert_cameras_match(&native, &imported);
    let check = run_ok(&["site", "check", imported.to_str().unwrap()]);
    assert!(check.contains("64 of 64 images turned"), "{check}");
}
