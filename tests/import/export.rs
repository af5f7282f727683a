//! `synth --export metashape` read back: the cameras through the Metashape reader and the
//! footprint geometry, the rasters through GDAL's own `gdalinfo` and `gdallocationinfo`,
//! the TagLab project and the colour map against `labels.png`, the CoralNet points against
//! the ground their images show, and the turned images against the orthomosaic.

use super::gdal;
use crate::common::{reefscout, tempdir};
use reefscout::import::crs::Crs;
use reefscout::import::footprint::{footprint, Seafloor};
use reefscout::import::geotiff::GeoTiff;
use reefscout::import::metashape::{read_cameras, WorldFrame};
use reefscout::import::taglab::{rasterize, read_project, Layout};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Grid 9 over 6 m, 160 px images over 3 cells: 80 px/m, a 480 px orthomosaic (2 × 2
/// tiles of 256, three of them partial) and a 61 px DEM.
const GRID: usize = 9;
const SITE_M: f64 = 6.0;
const IMAGE_PX: usize = 160;
const N: usize = 480;
const EPSG: u32 = 32755;
const OFFSET: [f64; 2] = [333_600.0, 8_376_400.0];

fn synth(dir: &Path, extra: &[&str]) -> PathBuf {
    let out = dir.join("site");
    let (grid, site_m, px) = (GRID.to_string(), SITE_M.to_string(), IMAGE_PX.to_string());
    let mut args = vec![
        "synth",
        "--site",
        "sparse",
        "--grid",
        &grid,
        "--site-m",
        &site_m,
        "--image-px",
        &px,
        "--thumb-px",
        "64",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = reefscout(&args);
    assert!(
        o.status.success(),
        "synth {extra:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

struct NativeCamera {
    image: String,
    x: f64,
    y: f64,
    footprint_m: f64,
    heading_deg: f64,
}

/// `cameras.csv`, read here (the site loader is the importer's concern).
fn native_cameras(site: &Path) -> (String, Vec<NativeCamera>) {
    let text = std::fs::read_to_string(site.join("cameras.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let cams = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f.get(i).map(|v| v.parse::<f64>().unwrap());
            NativeCamera {
                image: f[0].to_string(),
                x: num(1).unwrap(),
                y: num(2).unwrap(),
                footprint_m: num(3).unwrap(),
                heading_deg: num(4).unwrap_or(0.0),
            }
        })
        .collect();
    (header, cams)
}

/// The difference of two bearings, in (−180, 180].
fn bearing_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    if d > 180.0 {
        d - 360.0
    } else {
        d
    }
}

/// Every exported camera, through `import::metashape` (ECEF → the orthomosaic's UTM) and
/// `import::footprint` over the exported DEM, lies at its `cameras.csv` centre within 1 cm
/// and heading within 0.1°, with its footprint side.
fn cameras_round_trip(headings: &str) {
    let tmp = tempdir();
    let site = synth(
        tmp.path(),
        &["--headings", headings, "--export", "metashape"],
    );
    let (header, native) = native_cameras(&site);
    let ms = site.join("metashape");
    let set = read_cameras(&ms.join("cameras.xml")).unwrap();
    assert_eq!(set.version, "2.0.0");
    assert_eq!(set.frame, WorldFrame::Ecef);
    assert_eq!(set.reference.as_ref().unwrap().epsg, Some(EPSG));
    assert_eq!(set.skipped_count(), 0);
    assert_eq!(set.cameras.len(), GRID * GRID);
    assert_eq!(set.cameras.len(), native.len());
    let ortho = GeoTiff::open(&ms.join("ortho.tif")).unwrap();
    let crs = ortho.info().crs().unwrap();
    assert_eq!(crs, Crs::from_epsg(EPSG).unwrap());
    let g = ortho.info().geotransform;
    let origin = [g[0], g[3] + ortho.info().height as f64 * g[5]];
    assert_eq!(origin, OFFSET);
    let mut dem = GeoTiff::open(&ms.join("dem.tif")).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for (cam, want) in set.cameras.iter().zip(&native) {
        assert_eq!(format!("{}.jpg", cam.label), want.image);
        let (centre, rotation) = cam.in_crs(&set.frame, crs).unwrap();
        let mut floor = |x: f64, y: f64| dem.height_at(x, y);
        let f = footprint(
            &cam.label,
            centre,
            &rotation,
            &cam.intrinsics,
            Seafloor::Dem(&mut floor),
        )
        .unwrap();
        let (x, y) = (f.ground.x - origin[0], f.ground.y - origin[1]);
        let d = ((x - want.x).powi(2) + (y - want.y).powi(2)).sqrt();
        let h = bearing_diff(f.heading_deg, want.heading_deg).abs();
        worst = (worst.0.max(d), worst.1.max(h));
        assert!(
            d < 0.01,
            "{}: ({x}, {y}) vs ({}, {})",
            want.image,
            want.x,
            want.y
        );
        assert!(
            h < 0.1,
            "{}: heading {} vs {}",
            want.image,
            f.heading_deg,
            want.heading_deg
        );
        assert!(
            (f.side_m / want.footprint_m - 1.0).abs() < 1e-3,
            "{}: footprint {} vs {}",
            want.image,
            f.side_m,
            want.footprint_m
        );
        assert!((f.range_m - 2.0).abs() < 1e-3, "{}", f.range_m);
    }
    eprintln!(
        "{headings}: worst centre {:.2e} m, heading {:.2e}°",
        worst.0, worst.1
    );
    if headings == "north-up" {
        assert_eq!(header, "image,x,y,footprint_m");
        assert!(native.iter().all(|c| c.heading_deg == 0.0));
    } else {
        assert_eq!(header, "image,x,y,footprint_m,heading_deg");
        let spread = native.iter().filter(|c| c.heading_deg > 180.0).count();
        assert!(
            spread > 20 && spread < 61,
            "{spread} of 81 headings over 180°"
        );
    }
}

#[test]
fn exported_turned_cameras_read_back_to_their_centres_and_headings() {
    cameras_round_trip("varied");
}

#[test]
fn exported_north_up_cameras_read_back_to_their_centres_and_headings() {
    cameras_round_trip("north-up");
}

fn json(tool_out: &str) -> serde_json::Value {
    serde_json::from_str(tool_out).unwrap()
}

fn close(a: &serde_json::Value, want: &[f64]) -> bool {
    let a: Vec<f64> = a
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    a.len() == want.len() && a.iter().zip(want).all(|(x, y)| (x - y).abs() < 1e-9)
}

/// The orthomosaic and the DEM as GDAL reads them: CRS, geotransform, corners, tiles,
/// compression, sample types, nodata, and pixel values.
#[test]
fn exported_rasters_are_what_gdal_reads() {
    if !gdal::have(&["gdalinfo", "gdallocationinfo"], false) {
        return;
    }
    let tmp = tempdir();
    let site = synth(
        tmp.path(),
        &["--headings", "varied", "--export", "metashape"],
    );
    let ms = site.join("metashape");
    let pixel = SITE_M / N as f64;
    let (west, north) = (OFFSET[0], OFFSET[1] + SITE_M);

    let tif = ms.join("ortho.tif");
    let info = json(&gdal::run(
        "gdalinfo",
        &["-json", tif.to_str().unwrap()],
        "",
    ));
    assert!(
        close(&info["size"], &[N as f64, N as f64]),
        "{}",
        info["size"]
    );
    assert!(
        close(
            &info["geoTransform"],
            &[west, pixel, 0.0, north, 0.0, -pixel]
        ),
        "{}",
        info["geoTransform"]
    );
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(wkt.contains("UTM zone 55S"), "{wkt}");
    assert!(wkt.trim_end().ends_with("ID[\"EPSG\",32755]]"), "{wkt}");
    let corners = &info["cornerCoordinates"];
    assert!(close(&corners["upperLeft"], &[west, north]));
    assert!(close(&corners["lowerRight"], &[west + SITE_M, OFFSET[1]]));
    let structure = &info["metadata"]["IMAGE_STRUCTURE"];
    assert_eq!(structure["COMPRESSION"], "LZW");
    assert_eq!(structure["INTERLEAVE"], "PIXEL");
    let bands = info["bands"].as_array().unwrap();
    assert_eq!(bands.len(), 3);
    for (b, colour) in bands.iter().zip(["Red", "Green", "Blue"]) {
        assert_eq!(b["type"], "Byte");
        assert_eq!(b["colorInterpretation"], colour);
        assert!(close(&b["block"], &[256.0, 256.0]), "{}", b["block"]);
    }
    // Pixel values: GDAL's against ortho.png, in every tile, the partial ones included.
    let png = image::open(site.join("ortho.png")).unwrap().to_rgb8();
    let spots = [
        (0, 0),
        (255, 255),
        (256, 0),
        (300, 479),
        (479, 479),
        (131, 402),
    ];
    let stdin: String = spots.iter().map(|(c, r)| format!("{c} {r}\n")).collect();
    let got = gdal::rows(&gdal::run(
        "gdallocationinfo",
        &["-valonly", tif.to_str().unwrap()],
        &stdin,
    ));
    assert_eq!(got.len(), spots.len() * 3);
    for (k, &(c, r)) in spots.iter().enumerate() {
        let want = png.get_pixel(c, r).0;
        for b in 0..3 {
            assert_eq!(
                got[3 * k + b][0],
                want[b] as f64,
                "pixel ({c}, {r}) band {b}"
            );
        }
    }

    let dem = ms.join("dem.tif");
    let info = json(&gdal::run(
        "gdalinfo",
        &["-json", dem.to_str().unwrap()],
        "",
    ));
    // About 8 mosaic pixels a DEM pixel, the side prime to the mosaic's.
    let m = 61;
    let step = SITE_M / m as f64;
    assert!(close(&info["size"], &[m as f64, m as f64]));
    assert!(close(
        &info["geoTransform"],
        &[west, step, 0.0, north, 0.0, -step]
    ));
    assert!(info["coordinateSystem"]["wkt"]
        .as_str()
        .unwrap()
        .contains("ID[\"EPSG\",32755]]"));
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["COMPRESSION"], "LZW");
    let band = &info["bands"][0];
    assert_eq!(info["bands"].as_array().unwrap().len(), 1);
    assert_eq!(band["type"], "Float32");
    assert_eq!(band["noDataValue"].as_f64(), Some(-9999.0));
    assert!(close(&band["block"], &[256.0, 256.0]));
    // The seafloor plane (12 m deep at the origin, 2 cm/m deeper east, 1 cm/m shallower
    // north) at pixel centres, by map coordinates; the north-west pixel is nodata.
    let at = [(0.5, 0.5), (7.5, 3.5), (59.5, 59.5), (30.5, 12.5)];
    let stdin: String = at
        .iter()
        .map(|(c, r)| format!("{} {}\n", west + c * step, north - r * step))
        .collect();
    let got = gdal::rows(&gdal::run(
        "gdallocationinfo",
        &["-valonly", "-geoloc", dem.to_str().unwrap()],
        &stdin,
    ));
    assert_eq!(got[0][0], -9999.0);
    for (k, (c, r)) in at.iter().enumerate().skip(1) {
        let (x, y) = (c * step, SITE_M - r * step);
        let want = -12.0 - 0.02 * x + 0.01 * y;
        assert!(
            (got[k][0] - want).abs() < 1e-5,
            "({c}, {r}): {} vs {want}",
            got[k][0]
        );
    }
}

/// `labels.png`'s values by class name, from `site.toml`.
fn site_values(site: &Path) -> BTreeMap<String, u8> {
    let t: toml::Table = std::fs::read_to_string(site.join("site.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let gt = t["ground_truth"].as_table().unwrap();
    let mut out = BTreeMap::new();
    for part in ["species", "habitats"] {
        for (name, v) in gt[part].as_table().unwrap() {
            out.insert(name.clone(), v.as_integer().unwrap() as u8);
        }
    }
    out
}

/// TagLab's regions, rasterized by `import::taglab`, and the colour map through its
/// legend, both give back `labels.png` exactly; class names slug to the site's names.
#[test]
fn taglab_regions_and_the_colour_map_give_back_the_label_raster() {
    let tmp = tempdir();
    let site = synth(
        tmp.path(),
        &["--headings", "varied", "--export", "metashape"],
    );
    let ms = site.join("metashape");
    let values = site_values(&site);
    let labels = image::open(site.join("labels.png")).unwrap().to_luma8();
    assert_eq!(labels.dimensions(), (N as u32, N as u32));

    let path = ms.join("taglab.json");
    let project = read_project(&path).unwrap();
    assert_eq!(project.layout, Layout::MapsWithRegionsAndPoints);
    assert_eq!(project.labels.len(), values.len());
    let map = project.map(&path, None).unwrap();
    assert_eq!(map.size, Some((N as u32, N as u32)));
    assert!(map.regions.iter().any(|r| !r.holes.is_empty()));
    let classes: Vec<String> = project.labels.iter().map(|l| l.key.clone()).collect();
    let value_of: Vec<u8> = classes
        .iter()
        .map(|c| values[&reefscout::import::names::slug(c).unwrap()])
        .collect();
    let mut raster = vec![u16::MAX; N * N];
    rasterize(
        &path,
        map,
        &classes,
        (N as u32, N as u32),
        37,
        &mut |r0, band| {
            raster[r0 as usize * N..r0 as usize * N + band.len()].copy_from_slice(band);
            Ok(())
        },
    )
    .unwrap();
    let mut wrong = 0;
    for (i, &k) in raster.iter().enumerate() {
        assert!(k > 0, "pixel {i} under no region");
        if value_of[k as usize - 1] != labels.as_raw()[i] {
            wrong += 1;
        }
    }
    assert_eq!(wrong, 0, "{wrong} pixels differ");

    let legend = reefscout::import::coralnet::read_legend(&ms.join("legend.csv")).unwrap();
    let colour = image::open(ms.join("labels_colour.png")).unwrap().to_rgb8();
    assert_eq!(colour.dimensions(), labels.dimensions());
    let by_rgb: BTreeMap<[u8; 3], u8> = legend
        .iter()
        .map(|e| {
            (
                e.rgb,
                values[&reefscout::import::names::slug(&e.class).unwrap()],
            )
        })
        .collect();
    for (p, l) in colour.pixels().zip(labels.pixels()) {
        assert_eq!(by_rgb[&p.0], l.0[0]);
    }
}

/// The ground an image pixel shows, by this test's own reading of the heading: the image's
/// top edge lies along the bearing, clockwise from north; a pixel's centre maps to the
/// orthomosaic pixel (column, row) that holds it, if any.
fn ortho_pixel(c: &NativeCamera, u: usize, v: usize) -> Option<(usize, usize)> {
    let ppm = N as f64 / SITE_M;
    let half = IMAGE_PX as f64 / 2.0;
    let (du, dv) = (u as f64 + 0.5 - half, v as f64 + 0.5 - half);
    let (s, k) = c.heading_deg.to_radians().sin_cos();
    // Image right is the bearing h + 90° (east cos h, north −sin h); image top is h.
    let metres = c.footprint_m / IMAGE_PX as f64;
    let x = c.x + (du * k - dv * s) * metres;
    let y = c.y + (-du * s - dv * k) * metres;
    let (col, row) = (x * ppm, (SITE_M - y) * ppm);
    (col >= 0.0 && row >= 0.0 && col < N as f64 && row < N as f64)
        .then_some((col as usize, row as usize))
}

/// CoralNet's points name the images, lie inside them, use the codes its code list maps to
/// the site's names, and label the ground their image pixel shows.
#[test]
fn coralnet_points_label_the_ground_their_images_show() {
    let tmp = tempdir();
    let site = synth(
        tmp.path(),
        &["--headings", "varied", "--export", "metashape"],
    );
    let ms = site.join("metashape");
    let values = site_values(&site);
    let (_, cams) = native_cameras(&site);
    let labels = image::open(site.join("labels.png")).unwrap().to_luma8();
    let codes =
        reefscout::import::coralnet::read_label_map(&ms.join("coralnet_codes.csv")).unwrap();
    assert_eq!(codes.len(), values.len());
    let points = reefscout::import::coralnet::read_annotations(&ms.join("coralnet.csv")).unwrap();
    assert!(
        points.len() >= 30 * GRID * GRID / 8,
        "{} points",
        points.len()
    );
    let (mut inside, mut agree) = (0, 0);
    let mut images = std::collections::BTreeSet::new();
    for p in &points {
        let cam = cams
            .iter()
            .find(|c| c.image == p.image)
            .expect("a site image");
        images.insert(&p.image);
        assert!(p.x < IMAGE_PX as f64 && p.y < IMAGE_PX as f64);
        assert_eq!(p.x.fract(), 0.0);
        let value = values[&codes[&p.label]];
        if let Some((c, r)) = ortho_pixel(cam, p.x as usize, p.y as usize) {
            inside += 1;
            agree += usize::from(labels.get_pixel(c as u32, r as u32).0[0] == value);
        }
    }
    assert!(images.len() >= GRID * GRID / 8);
    // Pixel centres that fall on an orthomosaic pixel's edge may round either way.
    assert!(inside > points.len() / 2);
    assert!(agree * 1000 >= inside * 995, "{agree} of {inside} agree");
}

/// Pearson's correlation of two series.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

/// A turned image is the orthomosaic under its heading: its pixels correlate with the
/// ground this test's reading of the heading maps them to, and not with the ground under
/// the mirrored or the opposite heading.
#[test]
fn turned_images_show_the_ground_under_their_heading() {
    let tmp = tempdir();
    let site = synth(tmp.path(), &["--headings", "varied"]);
    let (_, cams) = native_cameras(&site);
    let ortho = image::open(site.join("ortho.png")).unwrap().to_luma8();
    let mut checked = 0;
    for cam in &cams {
        let h = cam.heading_deg;
        // Headings where the mirrored one differs by more than 40°.
        if bearing_diff(h, -h).abs() < 40.0 {
            continue;
        }
        let img = image::open(site.join("images").join(&cam.image))
            .unwrap()
            .to_luma8();
        let score = |heading: f64| {
            let turned = NativeCamera {
                heading_deg: heading,
                image: String::new(),
                ..*cam
            };
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for v in (0..IMAGE_PX).step_by(2) {
                for u in (0..IMAGE_PX).step_by(2) {
                    if let Some((c, r)) = ortho_pixel(&turned, u, v) {
                        a.push(img.get_pixel(u as u32, v as u32).0[0] as f64);
                        b.push(ortho.get_pixel(c as u32, r as u32).0[0] as f64);
                    }
                }
            }
            (a.len() > 1000).then(|| correlation(&a, &b))
        };
        let (Some(right), Some(mirrored), Some(opposite)) = (score(h), score(-h), score(h + 180.0))
        else {
            continue;
        };
        assert!(right > 0.6, "{}: heading {h}: r = {right}", cam.image);
        assert!(
            right > mirrored.max(opposite) + 0.2,
            "{}: heading {h}: r = {right}, mirrored {mirrored}, opposite {opposite}",
            cam.image
        );
        checked += 1;
    }
    assert!(checked >= 20, "{checked} images checked");
}

/// `--export` adds `metashape/` and changes nothing else in the site, and the reef is the
/// same whichever way its images face: the rasters are the north-up render's.
#[test]
fn the_export_and_the_headings_leave_the_site_rasters_alone() {
    let plain = tempdir();
    let exported = tempdir();
    let turned = tempdir();
    let a = synth(plain.path(), &[]);
    let b = synth(exported.path(), &["--export", "metashape"]);
    let c = synth(turned.path(), &["--headings", "varied"]);
    let mut names: Vec<PathBuf> = Vec::new();
    for e in walk(&a) {
        names.push(e.strip_prefix(&a).unwrap().to_path_buf());
    }
    assert!(names.len() > GRID * GRID);
    for rel in &names {
        let x = std::fs::read(a.join(rel)).unwrap();
        assert_eq!(x, std::fs::read(b.join(rel)).unwrap(), "{}", rel.display());
    }
    let extra: Vec<PathBuf> = walk(&b)
        .into_iter()
        .map(|p| p.strip_prefix(&b).unwrap().to_path_buf())
        .filter(|p| !names.contains(p))
        .collect();
    assert!(
        extra.iter().all(|p| p.starts_with("metashape")),
        "{extra:?}"
    );
    assert_eq!(extra.len(), 8, "{extra:?}");
    for raster in ["labels.png", "ortho.png"] {
        let (x, y) = (
            image::open(a.join(raster)).unwrap().to_rgb8(),
            image::open(c.join(raster)).unwrap().to_rgb8(),
        );
        let differ = x.pixels().zip(y.pixels()).filter(|(p, q)| p != q).count();
        assert_eq!(differ, 0, "{raster}: {differ} pixels differ");
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out.sort();
    out
}

#[test]
fn the_export_refuses_an_unknown_kind_and_a_camera_pose_reads_back_in_ecef() {
    let tmp = tempdir();
    let o = reefscout(&[
        "synth",
        "--site",
        "sparse",
        "--export",
        "pix4d",
        "--out",
        tmp.path().join("s").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("metashape"), "{e}");
    assert!(!tmp.path().join("s").exists());
    // A camera's ECEF centre is about the Earth's radius from its centre, near 14.7° S.
    let site = synth(tmp.path(), &["--export", "metashape"]);
    let set = read_cameras(&site.join("metashape/cameras.xml")).unwrap();
    let g = reefscout::import::crs::ecef_to_geodetic(set.cameras[0].centre);
    assert!(
        (g.y + 14.7).abs() < 0.1 && (g.x - 145.45).abs() < 0.1,
        "{g}"
    );
    assert!(set.cameras[0].centre.length() > 6.3e6);
}
