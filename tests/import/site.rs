//! `reefscout import metashape` and `import coralnet` end to end: a small survey built here
//! (a UTM orthomosaic, a DEM and a colour label map written by GDAL's Python bindings, a
//! Metashape camera XML whose ECEF poses come from `gdaltransform`, a few images), imported
//! through the binary, and the site held against GDAL's tools, `site check` and the clicks
//! reader; then each bad input, refused in one line with nothing written.

use super::gdal;
use crate::common::{reefscout, tempdir};
use glam::{DMat3, DMat4, DVec3};
use std::path::{Path, PathBuf};

/// The orthomosaic (300 × 240 px at 5 cm, EPSG:32755, tiled LZW, RGB in 3 × 3 blocks of
/// flat colour), the DEM (150 × 120 px at 10 cm, −12 m, nodata in its south-east corner)
/// and the label map (150 × 120 px, half the mosaic's resolution: a 10 px black border of
/// "Background", sand, a rectangle of Acropora, one of Sea Star, and 6 px of a colour the
/// legend lacks).
const MAKE: &str = r#"
import sys, numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
d = sys.argv[1]
s = osr.SpatialReference(); s.ImportFromEPSG(32755); utm = s.ExportToWkt()
def tif(name, w, h, bands, dtype, gt, arrays, opts, nodata=None):
    ds = gdal.GetDriverByName('GTiff').Create(d + '/' + name, w, h, bands, dtype, opts)
    ds.SetGeoTransform(gt); ds.SetProjection(utm)
    for b in range(bands):
        band = ds.GetRasterBand(b + 1)
        if nodata is not None: band.SetNoDataValue(nodata)
        band.WriteArray(arrays[b])
    ds = None
yy, xx = np.mgrid[0:240, 0:300]
rgb = [(40 + 60 * (xx // 100)).astype(np.uint8), (30 + 70 * (yy // 80)).astype(np.uint8),
       np.full((240, 300), 120, np.uint8)]
tif('ortho.tif', 300, 240, 3, gdal.GDT_Byte, [500000, 0.05, 0, 8200000, 0, -0.05], rgb,
    ['TILED=YES', 'BLOCKXSIZE=64', 'BLOCKYSIZE=64', 'COMPRESS=LZW'])
dem = np.full((120, 150), -12.0, np.float32); dem[110:, 140:] = -9999
tif('dem.tif', 150, 120, 1, gdal.GDT_Float32, [500000, 0.1, 0, 8200000, 0, -0.1], [dem],
    ['COMPRESS=DEFLATE'], nodata=-9999)
lab = np.zeros((120, 150, 3), np.uint8)
lab[10:110, 10:140] = (200, 200, 100)
lab[30:60, 20:70] = (255, 0, 0)
lab[70:100, 90:130] = (0, 0, 255)
lab[50, 100:106] = (1, 2, 3)
mem = gdal.GetDriverByName('MEM').Create('', 150, 120, 3, gdal.GDT_Byte)
for b in range(3): mem.GetRasterBand(b + 1).WriteArray(lab[:, :, b])
gdal.GetDriverByName('PNG').CreateCopy(d + '/labels-map.png', mem)
"#;

const LEGEND: &str =
    "class,r,g,b\nSand,200,200,100\nAcropora,255,0,0\nSea Star,0,0,255\nBackground,0,0,0\n";
const WGS84: &str = r#"GEOGCS["WGS 84",DATUM["World Geodetic System 1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],UNIT["degree",0.01745329251994328,AUTHORITY["EPSG","9102"]],AUTHORITY["EPSG","4326"]]"#;

/// A camera of the survey: its UTM position and height, the bearing of its image's top,
/// and a tilt towards the top.
#[derive(Debug, Clone, Copy)]
struct Cam {
    e: f64,
    n: f64,
    h: f64,
    heading: f64,
    tilt: f64,
}

/// 12 cameras on a 4 × 3 lattice inside the labelled part, 2 m above the DEM, headings
/// every 30°, one tilted 10°; and one over the black border, outside the labelled part.
fn cameras() -> Vec<Cam> {
    let mut v = Vec::new();
    for j in 0..3 {
        for i in 0..4 {
            let k = v.len();
            v.push(Cam {
                e: 500_002.5 + 3.0 * i as f64,
                n: 8_199_997.5 - 3.0 * j as f64,
                h: -10.0,
                heading: 30.0 * k as f64 + 7.25,
                tilt: if k == 5 { 10.0 } else { 0.0 },
            });
        }
    }
    v.push(Cam {
        e: 500_000.3,
        n: 8_199_999.7,
        h: -10.0,
        heading: 0.0,
        tilt: 0.0,
    });
    v
}

/// Each camera's centre and camera → ECEF rotation (OpenCV's axes), from `gdaltransform`:
/// the centre and the points 1 m grid-east, grid-north and up of it.
fn ecef_poses(cams: &[Cam]) -> Vec<(DVec3, DMat3)> {
    let mut input = String::new();
    for c in cams {
        for (de, dn, dh) in [
            (0.0, 0.0, 0.0),
            (1.0, 0.0, 0.0),
            (0.0, 1.0, 0.0),
            (0.0, 0.0, 1.0),
        ] {
            input += &format!("{} {} {}\n", c.e + de, c.n + dn, c.h + dh);
        }
    }
    let out = gdal::run(
        "gdaltransform",
        &["-s_srs", "EPSG:32755", "-t_srs", "EPSG:4978"],
        &input,
    );
    let rows = gdal::rows(&out);
    assert_eq!(rows.len(), 4 * cams.len());
    cams.iter()
        .zip(rows.chunks_exact(4))
        .map(|(c, r)| {
            let p = |k: usize| DVec3::new(r[k][0], r[k][1], r[k][2]);
            let centre = p(0);
            let up = (p(3) - centre).normalize();
            let north = {
                let n = p(2) - centre;
                (n - up * n.dot(up)).normalize()
            };
            let east = north.cross(up);
            let (s, co) = c.heading.to_radians().sin_cos();
            let top = east * s + north * co;
            let right = east * co - north * s;
            // Nadir, then tilted about the camera's x axis towards its top.
            let nadir = DMat3::from_cols(right, -top, -up);
            (centre, nadir * DMat3::from_rotation_x(c.tilt.to_radians()))
        })
        .collect()
}

fn row_major(m: &DMat4) -> String {
    let c = m.to_cols_array_2d();
    let mut out = Vec::new();
    for r in 0..4 {
        for col in c.iter() {
            out.push(format!("{:e}", col[r]));
        }
    }
    out.join(" ")
}

/// The camera XML: a chunk transform (rotation, scale 2.5, translation), the cameras'
/// transforms in its frame, an unaligned and a disabled camera, labels without extensions
/// and one as a full path.
fn camera_xml(poses: &[(DVec3, DMat3)]) -> String {
    let rc = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
    let (s, t) = (2.5, poses[0].0 + DVec3::new(3.0, -4.0, 5.0));
    let chunk = DMat4::from_cols(
        (rc.x_axis * s).extend(0.0),
        (rc.y_axis * s).extend(0.0),
        (rc.z_axis * s).extend(0.0),
        t.extend(1.0),
    );
    let mut cams = String::new();
    for (k, (c, r)) in poses.iter().enumerate() {
        let world = DMat4::from_cols(
            r.x_axis.extend(0.0),
            r.y_axis.extend(0.0),
            r.z_axis.extend(0.0),
            c.extend(1.0),
        );
        let local = chunk.inverse() * world;
        let label = if k == 1 {
            "D:/survey/dive 3/IMG_0001.JPG".to_string()
        } else {
            format!("IMG_{k:04}")
        };
        cams += &format!(
            "<camera id=\"{k}\" sensor_id=\"0\" label=\"{label}\"><transform>{}</transform></camera>\n",
            row_major(&local)
        );
    }
    cams += "<camera id=\"98\" sensor_id=\"0\" label=\"IMG_0098\" enabled=\"false\"><transform>1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</transform></camera>\n";
    cams += "<camera id=\"99\" sensor_id=\"0\" label=\"IMG_0099\"/>\n";
    let rot: Vec<String> = (0..3)
        .flat_map(|r| (0..3).map(move |c| (r, c)))
        .map(|(r, c)| format!("{:e}", rc.col(c)[r]))
        .collect();
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<document version="1.5.0"><chunk label="Chunk 1" enabled="true">
<sensors><sensor id="0" label="cam" type="frame"><resolution width="400" height="300"/>
<calibration type="frame" class="adjusted"><resolution width="400" height="300"/><f>500</f><cx>0</cx><cy>0</cy></calibration></sensor></sensors>
<cameras>
{cams}</cameras>
<reference>{WGS84}</reference>
<transform><rotation>{}</rotation><translation>{:e} {:e} {:e}</translation><scale>{s}</scale></transform>
</chunk></document>
"#,
        rot.join(" "),
        t.x,
        t.y,
        t.z
    )
}

/// A small JPEG.
fn jpeg(path: &Path, w: u32, h: u32) {
    let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 5) as u8, (y * 7) as u8, 90]));
    img.save(path).unwrap();
}

/// The survey's files in a temporary folder.
struct Survey {
    _dir: tempfile::TempDir,
    root: PathBuf,
    cams: Vec<Cam>,
}

impl Survey {
    fn new() -> Option<Survey> {
        if !gdal::have(&["gdaltransform", "gdallocationinfo"], true) {
            return None;
        }
        let dir = tempdir();
        let root = dir.path().to_path_buf();
        gdal::python(MAKE, &[&root]);
        std::fs::write(root.join("legend.csv"), LEGEND).unwrap();
        let cams = cameras();
        let poses = ecef_poses(&cams);
        std::fs::write(root.join("cameras.xml"), camera_xml(&poses)).unwrap();
        let images = root.join("images");
        std::fs::create_dir(&images).unwrap();
        for k in 0..cams.len() {
            jpeg(&images.join(format!("IMG_{k:04}.JPG")), 40, 30);
        }
        Some(Survey {
            _dir: dir,
            root,
            cams,
        })
    }

    fn p(&self, name: &str) -> String {
        self.root.join(name).display().to_string()
    }

    /// `import metashape` with the survey's cameras, images and orthomosaic, then `extra`.
    fn import(&self, extra: &[&str]) -> std::process::Output {
        let (cameras, images, ortho) =
            (self.p("cameras.xml"), self.p("images"), self.p("ortho.tif"));
        let mut args = vec![
            "import",
            "metashape",
            "--cameras",
            &cameras,
            "--images",
            &images,
            "--ortho",
            &ortho,
        ];
        args.extend(extra);
        reefscout(&args)
    }
}

fn text(o: &std::process::Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `cameras.csv`'s rows: image, x, y, footprint, heading.
fn read_cameras(site: &Path) -> Vec<(String, [f64; 4])> {
    let t = std::fs::read_to_string(site.join("cameras.csv")).unwrap();
    let mut lines = t.lines();
    assert_eq!(lines.next(), Some("image,x,y,footprint_m,heading_deg"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 5, "{l}");
            let v = |i: usize| f[i].parse::<f64>().unwrap();
            (f[0].to_string(), [v(1), v(2), v(3), v(4)])
        })
        .collect()
}

fn manifest(site: &Path) -> toml::Value {
    let t = std::fs::read_to_string(site.join("site.toml")).unwrap();
    toml::from_str(&t).unwrap()
}

fn angle_gap(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[test]
fn a_utm_survey_imports_where_gdal_puts_it() {
    let Some(s) = Survey::new() else {
        return;
    };
    let out = s.root.join("site");
    let o = s.import(&[
        "--dem",
        &s.p("dem.tif"),
        "--labels",
        &s.p("labels-map.png"),
        "--legend",
        &s.p("legend.csv"),
        "--species",
        "acropora,Sea Star",
        "--substrate",
        "sand",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    // Skipped cameras are counted and named.
    assert!(stdout.contains("left out 3 cameras"), "{stdout}");
    assert!(stdout.contains("disabled: 1: IMG_0098"), "{stdout}");
    assert!(
        stdout.contains("not aligned (no transform): 1: IMG_0099"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ground point outside the grid: 1: IMG_0012"),
        "{stdout}"
    );
    // The stray colour warns with its pixel count.
    assert!(
        stderr.contains("warning: ") && stderr.contains("6 pixels carry colours absent from"),
        "{stderr}"
    );

    let m = manifest(&out);
    let made = std::fs::read_to_string(out.join("site.toml")).unwrap();
    let first = made.lines().next().unwrap();
    assert!(
        first.starts_with("# made by: reefscout import metashape --cameras "),
        "{first}"
    );
    for flag in [
        "--images",
        "--ortho",
        "--dem",
        "--labels",
        "--legend",
        "--species 'acropora,Sea Star'",
        "--substrate sand",
        "--out",
    ] {
        assert!(first.contains(flag), "{flag}: {first}");
    }
    // The labelled part: the map's inner 130 × 100 px at 10 cm, from (500001, 8199999).
    let grid = &m["grid"];
    let cell = grid["cell_size"].as_float().unwrap();
    assert!(
        (cell - 0.4).abs() < 1e-9,
        "a third of the 1.2 m footprint: {cell}"
    );
    assert_eq!(grid["cols"].as_integer(), Some(33));
    assert_eq!(grid["rows"].as_integer(), Some(25));
    assert_eq!(m["georef"]["crs"].as_str(), Some("EPSG:32755"));
    let off = m["georef"]["offset"].as_array().unwrap();
    let (oe, on) = (off[0].as_float().unwrap(), off[1].as_float().unwrap());
    assert!((oe - 500_001.0).abs() < 1e-6 && (on - (8_199_999.0 - 25.0 * 0.4)).abs() < 1e-6);
    assert_eq!(
        m["images"]["dir"].as_str(),
        Some(
            std::fs::canonicalize(s.root.join("images"))
                .unwrap()
                .to_str()
                .unwrap()
        )
    );
    let gt = &m["ground_truth"];
    assert_eq!(gt["species"]["acropora"].as_integer(), Some(2));
    assert_eq!(gt["species"]["sea-star"].as_integer(), Some(3));
    assert_eq!(gt["habitats"]["sand"].as_integer(), Some(1));
    assert_eq!(
        gt["substrate"]["hard"].as_array().unwrap()[0].as_integer(),
        Some(1)
    );
    assert_eq!(gt["display"]["sea-star"].as_str(), Some("Sea Star"));

    // Each image where it was placed: within 1 cm and 0.1°, its footprint 1.2 m at 2 m.
    let rows = read_cameras(&out);
    assert_eq!(rows.len(), 12);
    for (k, c) in s.cams.iter().take(12).enumerate() {
        let (name, [x, y, f, h]) = &rows[k];
        assert_eq!(*name, format!("IMG_{k:04}.JPG"));
        let ahead = 2.0 * c.tilt.to_radians().tan();
        let (s_, c_) = c.heading.to_radians().sin_cos();
        let (e, n) = (c.e + ahead * s_, c.n + ahead * c_);
        let d = ((x + oe - e).powi(2) + (y + on - n).powi(2)).sqrt();
        assert!(d < 0.01, "{name}: {d} m off");
        assert!(
            angle_gap(*h, c.heading) < 0.1,
            "{name}: heading {h}, want {}",
            c.heading
        );
        if c.tilt == 0.0 {
            assert!((f - 1.2).abs() < 1e-3, "{name}: footprint {f}");
        } else {
            assert!(*f > 1.2 * 1.01, "{name}: footprint {f}");
        }
    }

    // labels.png over the grid: each pixel's centre, through the site offset and
    // gdallocationinfo's pixel of the orthomosaic, lands on the map pixel of its value.
    let labels = image::open(out.join("labels.png")).unwrap();
    let image::DynamicImage::ImageLuma8(labels) = labels else {
        panic!("labels.png is not 8-bit grey");
    };
    assert_eq!(labels.dimensions(), (132, 100));
    let map = image::open(s.root.join("labels-map.png"))
        .unwrap()
        .to_rgb8();
    let value_of = |rgb: [u8; 3]| match rgb {
        [200, 200, 100] => 1,
        [255, 0, 0] => 2,
        [0, 0, 255] => 3,
        _ => 0,
    };
    let mut probes = String::new();
    let mut at = Vec::new();
    for py in (0..100).step_by(7) {
        for px in (0..132).step_by(5) {
            let e = oe + (px as f64 + 0.5) * 0.1;
            let n = on + 25.0 * 0.4 - (py as f64 + 0.5) * 0.1;
            probes += &format!("{e} {n}\n");
            at.push((px, py));
        }
    }
    let ortho = s.p("ortho.tif");
    let loc = gdal::run("gdallocationinfo", &["-geoloc", "-xml", &ortho], &probes);
    let pixels: Vec<(i64, i64)> = loc
        .split("<Report ")
        .skip(1)
        .map(|r| {
            let attr = |k: &str| -> i64 {
                let a = r.find(&format!("{k}=\"")).unwrap() + k.len() + 2;
                r[a..a + r[a..].find('"').unwrap()].parse().unwrap()
            };
            (attr("pixel"), attr("line"))
        })
        .collect();
    assert_eq!(pixels.len(), at.len());
    let mut labelled = 0;
    for ((px, py), (p, l)) in at.iter().zip(pixels) {
        let (mx, my) = (p / 2, l / 2);
        let want = if (0..150).contains(&mx) && (0..120).contains(&my) {
            value_of(map.get_pixel(mx as u32, my as u32).0)
        } else {
            0
        };
        let got = labels.get_pixel(*px, *py).0[0];
        assert_eq!(got, want, "labels.png ({px}, {py}) = ortho ({p}, {l})");
        labelled += (got > 0) as usize;
    }
    assert!(labelled > at.len() / 2, "{labelled} of {}", at.len());

    // ortho_thumb.png over the grid: its pixels away from the flat blocks' edges are the
    // orthomosaic's values there.
    let thumb = image::open(out.join("ortho_thumb.png")).unwrap().to_rgb8();
    assert_eq!(
        thumb.dimensions(),
        (264, 200),
        "the grid's extent in mosaic pixels"
    );
    let mut probes = String::new();
    let mut at = Vec::new();
    for (tx, ty) in [(10, 10), (150, 20), (250, 190), (60, 120), (200, 100)] {
        let e = oe + (tx as f64 + 0.5) * 0.05;
        let n = on + 10.0 - (ty as f64 + 0.5) * 0.05;
        probes += &format!("{e} {n}\n");
        at.push((tx, ty));
    }
    for b in 1..=3 {
        let band = b.to_string();
        let v = gdal::run(
            "gdallocationinfo",
            &["-geoloc", "-valonly", "-b", &band, &ortho],
            &probes,
        );
        for (line, (tx, ty)) in v.lines().zip(&at) {
            let want: u8 = line.trim().parse().unwrap();
            assert_eq!(
                thumb.get_pixel(*tx, *ty).0[b - 1],
                want,
                "thumb ({tx}, {ty}) band {b}"
            );
        }
    }

    // The site loads, as every command reads it.
    let o = reefscout(&["site", "check", out.to_str().unwrap(), "--json"]);
    let (so, se) = text(&o);
    assert!(o.status.success(), "site check: {so}\n{se}");
    let j: serde_json::Value = serde_json::from_str(so.trim()).unwrap();
    eprintln!("site check: {j}");
    // CoralNet points on the imported site (40 × 30 images: the crop is x in [5, 35)).
    let ann = s.root.join("points.csv");
    std::fs::write(
        &ann,
        "Name,Row,Column,Label\nIMG_0004.JPG,12,20,Acropora\nIMG_0004.JPG,3,2,Acropora\n",
    )
    .unwrap();
    let o = reefscout(&[
        "import",
        "coralnet",
        "--annotations",
        ann.to_str().unwrap(),
        "--site",
        out.to_str().unwrap(),
    ]);
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}\n{se}");
    assert!(
        so.contains("acropora: 1 points on 1 images; acropora.json is IMG_0004.JPG"),
        "{so}"
    );
    assert!(out.join("clicks/acropora/IMG_0004.JPG.json").is_file());
}

#[test]
fn without_ground_truth_the_grid_covers_the_whole_orthomosaic() {
    let Some(s) = Survey::new() else {
        return;
    };
    let out = s.root.join("bare");
    let o = s.import(&[
        "--altitude-m",
        "2",
        "--cell-m",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(
        stderr
            .contains("warning: --cell-m 0.5: the median footprint (1.200 m) is 2.40 cells, not 3"),
        "{stderr}"
    );
    let m = manifest(&out);
    assert_eq!(m["grid"]["cols"].as_integer(), Some(30));
    assert_eq!(m["grid"]["rows"].as_integer(), Some(24));
    let off = m["georef"]["offset"].as_array().unwrap();
    assert_eq!(off[0].as_float(), Some(500_000.0));
    assert_eq!(off[1].as_float(), Some(8_200_000.0 - 12.0));
    assert!(m.get("ground_truth").is_none());
    assert!(!out.join("labels.png").exists());
    let rows = read_cameras(&out);
    // The camera over the border is inside the whole mosaic.
    assert_eq!(rows.len(), 13);
    let (_, [x, y, f, _]) = rows[12];
    assert!((x - 0.3).abs() < 0.01 && (y - 11.7).abs() < 0.01 && (f - 1.2).abs() < 1e-3);
    let thumb = image::open(out.join("ortho_thumb.png")).unwrap();
    assert_eq!((thumb.width(), thumb.height()), (300, 240));
    // Importing again into the folder an import wrote replaces it.
    let o = s.import(&["--altitude-m", "2", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o).1);
    assert!((manifest(&out)["grid"]["cell_size"].as_float().unwrap() - 0.4).abs() < 1e-9);
}

/// GDAL writes the JPEGs' EXIF (a 35 mm equivalent), and the reference CSV gives each
/// camera's UTM position and yaw, pitch and roll.
#[test]
fn an_export_reference_csv_with_exif_focal_lengths() {
    let Some(s) = Survey::new() else {
        return;
    };
    // 400 × 300 at f = 500 px: f35 = 500 · 43.27 / 500 = 43.27 mm; GDAL writes it whole,
    // so 43 mm: f = 43 · 500 / 43.2666 px.
    let images = s.root.join("exif");
    std::fs::create_dir(&images).unwrap();
    let script = r#"
import sys, numpy as np
from osgeo import gdal
gdal.UseExceptions()
mem = gdal.GetDriverByName('MEM').Create('', 400, 300, 3, gdal.GDT_Byte)
for b in range(3): mem.GetRasterBand(b + 1).WriteArray(np.full((300, 400), 60 * b, np.uint8))
mem.SetMetadataItem('EXIF_FocalLengthIn35mmFilm', '43')
for k in range(4):
    gdal.GetDriverByName('JPEG').CreateCopy(sys.argv[1] + '/DSC_%02d.jpg' % k, mem)
"#;
    gdal::python(script, &[&images]);
    let mut csv = String::from("# Cameras (5)\n# CoordinateSystem: PROJCS[\"WGS 84 / UTM zone 55S\",AUTHORITY[\"EPSG\",\"32755\"]]\n#Label,X/Easting,Y/Northing,Z/Altitude,Yaw,Pitch,Roll,X_est,Y_est,Z_est,Yaw_est,Pitch_est,Roll_est\n");
    for (k, c) in s.cams.iter().take(4).enumerate() {
        csv += &format!(
            "DSC_{k:02}.jpg,0,0,0,0,0,0,{},{},{},{},0,0\n",
            c.e, c.n, c.h, c.heading
        );
    }
    csv += "DSC_09.jpg,0,0,0,0,0,0,,,,,,\n";
    let reference = s.root.join("reference.csv");
    std::fs::write(&reference, &csv).unwrap();
    let out = s.root.join("ref-site");
    let (r, im, or, dem) = (
        reference.display().to_string(),
        images.display().to_string(),
        s.p("ortho.tif"),
        s.p("dem.tif"),
    );
    let args = |angles: Option<&'static str>| {
        let mut a = vec![
            "import",
            "metashape",
            "--cameras",
            &r,
            "--images",
            &im,
            "--ortho",
            &or,
            "--dem",
            &dem,
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(x) = angles {
            a.extend(["--angles", x]);
        }
        a
    };
    let o = reefscout(&args(None));
    let e = text(&o).1;
    assert!(!o.status.success());
    assert!(
        e.contains("reference.csv: is an Export Reference CSV: give --angles ypr or --angles opk"),
        "{e}"
    );
    assert!(!out.exists());
    let o = reefscout(&args(Some("ypr")));
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}\n{se}");
    assert!(
        so.contains("not aligned (no transform): 1: DSC_09.jpg"),
        "{so}"
    );
    let m = manifest(&out);
    let off = m["georef"]["offset"].as_array().unwrap();
    let (oe, on) = (off[0].as_float().unwrap(), off[1].as_float().unwrap());
    let want_f = 400.0 * 2.0 * 36f64.hypot(24.0) / (43.0 * 500.0);
    for (k, (name, [x, y, f, h])) in read_cameras(&out).iter().enumerate() {
        let c = &s.cams[k];
        assert_eq!(*name, format!("DSC_{k:02}.jpg"));
        assert!(((x + oe - c.e).powi(2) + (y + on - c.n).powi(2)).sqrt() < 0.01);
        assert!(
            angle_gap(*h, c.heading) < 0.1,
            "{name}: {h} vs {}",
            c.heading
        );
        assert!(
            (f - want_f * 300.0 / 400.0).abs() < 1e-3,
            "{name}: {f} vs {}",
            want_f * 0.75
        );
    }
    // The XML refuses --angles.
    let o = s.import(&[
        "--angles",
        "opk",
        "--altitude-m",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let e = text(&o).1;
    assert!(
        e.contains("--angles=opk: applies to an Export Reference CSV"),
        "{e}"
    );
}

/// The real Metashape 2.0 export (no `<reference>`; its component maps into ECEF) over an
/// orthomosaic in its UTM zone: the imported ground point, 1 mm below the camera, lies
/// where `gdaltransform` puts the camera's own measured reference.
#[test]
fn the_real_drone_export_lands_on_its_measured_reference() {
    const REAL: &str = "/work/shared/data/metashape/cameras-2.0-drone.xml";
    if !Path::new(REAL).exists() {
        eprintln!("skipped: {REAL} is absent (the shared data folder is not on this machine)");
        return;
    }
    if !gdal::have(&["gdaltransform"], true) {
        return;
    }
    let set = reefscout::import::metashape::read_cameras(Path::new(REAL)).unwrap();
    let label = &set.cameras[0].label;
    let name = label.rsplit(['/', '\\']).next().unwrap();
    let reference = "-120.417985477 39.41191747 2420.109\n";
    let utm = gdal::rows(&gdal::run(
        "gdaltransform",
        &["-s_srs", "EPSG:4979", "-t_srs", "EPSG:32610"],
        reference,
    ))[0]
        .clone();
    let dir = tempdir();
    let d = dir.path();
    let ortho = d.join("ortho.tif");
    let script = r#"
import sys, numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
e, n = float(sys.argv[2]), float(sys.argv[3])
s = osr.SpatialReference(); s.ImportFromEPSG(32610)
ds = gdal.GetDriverByName('GTiff').Create(sys.argv[1], 200, 200, 1, gdal.GDT_Byte)
ds.SetGeoTransform([round(e) - 5, 0.05, 0, round(n) + 5, 0, -0.05]); ds.SetProjection(s.ExportToWkt())
ds.GetRasterBand(1).WriteArray(np.full((200, 200), 77, np.uint8)); ds = None
"#;
    let (es, ns) = (utm[0].to_string(), utm[1].to_string());
    gdal::python(script, &[&ortho, Path::new(&es), Path::new(&ns)]);
    std::fs::create_dir(d.join("images")).unwrap();
    jpeg(&d.join("images").join(name), 32, 24);
    let out = d.join("site");
    let o = reefscout(&[
        "import",
        "metashape",
        "--cameras",
        REAL,
        "--images",
        d.join("images").to_str().unwrap(),
        "--ortho",
        ortho.to_str().unwrap(),
        "--altitude-m",
        "0.001",
        "--cell-m",
        "0.1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}\n{se}");
    assert!(
        se.contains("no <reference> CRS; the cameras lie at the Earth's radius"),
        "{se}"
    );
    let m = manifest(&out);
    assert_eq!(m["georef"]["crs"].as_str(), Some("EPSG:32610"));
    let off = m["georef"]["offset"].as_array().unwrap();
    let (oe, on) = (off[0].as_float().unwrap(), off[1].as_float().unwrap());
    let (_, [x, y, _, _]) = read_cameras(&out)[0].clone();
    let (de, dn) = (x + oe - utm[0], y + on - utm[1]);
    eprintln!("imported − measured: east {de:.4} m, north {dn:.4} m");
    assert!(de.hypot(dn) < 0.05, "{de}, {dn}");
}

/// Runs an import that must fail: one line naming `file` and `element`, nothing written.
fn refused(s: &Survey, args: &[&str], file: &str, element: &str) {
    let out = s.root.join("refused");
    let mut a: Vec<&str> = vec!["import", "metashape"];
    a.extend(args);
    let o_str = out.display().to_string();
    a.extend(["--out", &o_str]);
    let o = reefscout(&a);
    let (so, se) = text(&o);
    assert!(!o.status.success(), "{args:?} succeeded: {so}");
    let lines: Vec<&str> = se.lines().filter(|l| !l.starts_with("warning: ")).collect();
    assert_eq!(lines.len(), 1, "{args:?}: not one line: {se}");
    let line = lines[0];
    assert!(line.starts_with("error: "), "{line}");
    assert!(line.contains(file), "{args:?}: {line} does not name {file}");
    assert!(
        line.contains(element),
        "{args:?}: {line} does not name {element:?}"
    );
    assert!(!line.contains("panicked"), "{line}");
    assert!(!out.exists(), "{args:?}: {} was written", out.display());
    let leftovers: Vec<String> = std::fs::read_dir(&s.root)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".refused"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bad_input_is_refused_in_one_line_before_anything_is_written() {
    let Some(s) = Survey::new() else {
        return;
    };
    let (cams, images, ortho) = (s.p("cameras.xml"), s.p("images"), s.p("ortho.tif"));
    let (map, legend) = (s.p("labels-map.png"), s.p("legend.csv"));
    let xml = std::fs::read_to_string(&cams).unwrap();
    let write = |name: &str, text: &str| {
        let p = s.root.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let base = |c: &str, o: &str| -> Vec<String> {
        [
            "--cameras",
            c,
            "--images",
            &images,
            "--ortho",
            o,
            "--altitude-m",
            "2",
        ]
        .iter()
        .map(|v| v.to_string())
        .collect()
    };
    let run = |args: Vec<String>, file: &str, element: &str| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&s, &a, file, element);
    };

    // A missing sensor; a NaN and a singular transform.
    let bad = write(
        "no-sensor.xml",
        &xml.replacen(
            "sensor_id=\"0\" label=\"IMG_0003\"",
            "sensor_id=\"7\" label=\"IMG_0003\"",
            1,
        ),
    );
    run(
        base(&bad, &ortho),
        "no-sensor.xml",
        "camera \"IMG_0003\" (id 3): sensor 7 is not in <sensors>",
    );
    let first = xml.find("<transform>").unwrap() + "<transform>".len();
    let mut nan = xml.clone();
    nan.replace_range(first..first + nan[first..].find(' ').unwrap(), "NaN");
    let bad = write("nan.xml", &nan);
    run(
        base(&bad, &ortho),
        "nan.xml",
        "camera \"IMG_0000\" (id 0): transform holds NaN",
    );
    let end = xml[first..].find("</transform>").unwrap() + first;
    let mut singular = xml.clone();
    singular.replace_range(first..end, "1 0 0 0 0 1 0 0 0 0 0 0 0 0 0 1");
    let bad = write("singular.xml", &singular);
    run(
        base(&bad, &ortho),
        "singular.xml",
        "camera \"IMG_0000\" (id 0): pose is singular",
    );

    // An unknown CRS: the cameras' reference, and the mosaic's.
    let bad = write("vert.xml", &xml.replace(WGS84, "VERTCS[\"height\"]"));
    run(
        base(&bad, &ortho),
        "vert.xml",
        "reference: unknown CRS kind",
    );
    gdal::python(
        r#"
import sys, numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
d = sys.argv[1]
def make(name, epsg, gt):
    ds = gdal.GetDriverByName('GTiff').Create(d + '/' + name, 20, 16, 1, gdal.GDT_Byte)
    if gt: ds.SetGeoTransform(gt)
    if epsg:
        s = osr.SpatialReference(); s.ImportFromEPSG(epsg); ds.SetProjection(s.ExportToWkt())
    ds = None
make('mercator.tif', 3857, [1.6e7, 1, 0, -2e6, 0, -1])
make('nogeo.tif', None, None)
make('local.tif', None, [0, 0.5, 0, 10, 0, -0.5])
ds = gdal.Open(d + '/local.tif', gdal.GA_Update); ds.SetProjection('LOCAL_CS["site",UNIT["metre",1]]'); ds = None
make('geographic.tif', 4326, [147.0, 1e-6, 0, -16.3, 0, -1e-6])
"#,
        &[&s.root],
    );
    run(
        base(&cams, &s.p("mercator.tif")),
        "mercator.tif",
        "EPSG:3857",
    );
    // An orthomosaic without georeferencing, and one in degrees.
    run(
        base(&cams, &s.p("nogeo.tif")),
        "nogeo.tif",
        "no georeferencing",
    );
    run(
        base(&cams, &s.p("geographic.tif")),
        "geographic.tif",
        "gdalwarp -t_srs EPSG:32755",
    );
    // Cameras and mosaic in different CRSs with no conversion: ECEF cameras over a local
    // frame; a local chunk over UTM; a reference CSV in another CRS; a DEM in another CRS.
    run(
        base(&cams, &s.p("local.tif")),
        "cameras.xml",
        "placed in ECEF, which converts to no local frame",
    );
    let local_cs = write(
        "local.xml",
        &xml.replace(
            WGS84,
            "LOCAL_CS[\"Local Coordinates (m)\",LOCAL_DATUM[\"Local Datum\",0],UNIT[\"metre\",1]]",
        ),
    );
    run(
        base(&local_cs, &ortho),
        "local.xml",
        "placed in a local frame (LOCAL_CS)",
    );
    let csv = write(
        "wgs.csv",
        "# CoordinateSystem: GEOGCS[\"WGS 84\",AUTHORITY[\"EPSG\",\"4326\"]]\n#Label,X,Y,Z,Yaw,Pitch,Roll\nIMG_0000.JPG,147.1,-16.3,-10,0,0,0\n",
    );
    let mut a = base(&csv, &ortho);
    a.extend(["--angles".into(), "ypr".into()]);
    run(a, "wgs.csv", "CoordinateSystem is EPSG:4326");
    let mut a = base(&cams, &ortho);
    a.retain(|v| v != "--altitude-m" && v != "2");
    a.extend(["--dem".into(), s.p("mercator.tif")]);
    run(a, "mercator.tif", "is in EPSG:3857, the orthomosaic");

    // Labels that lie outside the mosaic; a legend colour absent from the map.
    let with_labels = |m: &str, l: &str| {
        let mut a = base(&cams, &ortho);
        a.extend([
            "--labels".into(),
            m.to_string(),
            "--legend".into(),
            l.to_string(),
        ]);
        a
    };
    let img = image::RgbImage::from_pixel(151, 120, image::Rgb([200, 200, 100]));
    let wide = s.root.join("wide.png");
    img.save(&wide).unwrap();
    run(
        with_labels(wide.to_str().unwrap(), &legend),
        "wide.png",
        "lies outside the orthomosaic",
    );
    let extra = write("legend-extra.csv", &format!("{LEGEND}Porites,9,9,9\n"));
    run(
        with_labels(&map, &extra),
        "legend-extra.csv",
        "line 6: the colour [9, 9, 9] of class \"Porites\" is absent from",
    );
    // A TagLab JSON of an unsupported layout, and one whose region lies outside the map.
    let mut tl = base(&cams, &ortho);
    let unsupported = write("old.json", r#"{"labels": {}}"#);
    tl.extend(["--taglab".into(), unsupported]);
    run(tl, "old.json", "unsupported TagLab layout");
    let outside = write(
        "outside.json",
        r#"{"labels": {"A": {"name": "A", "fill": [1, 2, 3]}}, "images": [{"id": "m", "width": 300, "height": 240,
            "annotations": [{"id": 5, "class name": "A", "contour": [[10, 10], [400, 10], [400, 50]], "inner contours": []}]}]}"#,
    );
    let mut tl = base(&cams, &ortho);
    tl.extend(["--taglab".into(), outside]);
    run(
        tl,
        "outside.json",
        "map \"m\": region 5 lies outside the orthomosaic",
    );

    // Images missing from --images; an ambiguous match.
    let few = s.root.join("few");
    std::fs::create_dir(&few).unwrap();
    jpeg(&few.join("IMG_0000.JPG"), 8, 8);
    let mut a = base(&cams, &ortho);
    a[3] = few.display().to_string();
    run(a, "few", "12 of 13 cameras of");
    jpeg(&few.join("IMG_0002.png"), 8, 8);
    jpeg(&few.join("IMG_0002.jpg"), 8, 8);
    let mut a = base(&cams, &ortho);
    a[3] = few.display().to_string();
    run(a, "cameras.xml", "camera \"IMG_0002\" matches 2 files");

    // A TIFF header claiming 2³¹ pixels a side.
    let mut t = b"II*\0".to_vec();
    t.extend(8u32.to_le_bytes());
    let entries: [(u16, u16, u32); 8] = [
        (256, 4, 1 << 31),
        (257, 4, 16),
        (258, 3, 8),
        (262, 3, 1),
        (273, 4, 0),
        (277, 3, 1),
        (278, 4, 16),
        (279, 4, 0),
    ];
    t.extend((entries.len() as u16).to_le_bytes());
    for (tag, ty, v) in entries {
        t.extend(tag.to_le_bytes());
        t.extend(ty.to_le_bytes());
        t.extend(1u32.to_le_bytes());
        t.extend(v.to_le_bytes());
    }
    t.extend(0u32.to_le_bytes());
    let huge = s.root.join("huge.tif");
    std::fs::write(&huge, t).unwrap();
    run(
        base(&cams, huge.to_str().unwrap()),
        "huge.tif",
        "2147483648",
    );

    // An output folder that holds what import does not write.
    let other = s.root.join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("embeddings.safetensors"), b"x").unwrap();
    let a: Vec<String> = base(&cams, &ortho);
    let mut a: Vec<&str> = a.iter().map(String::as_str).collect();
    a.splice(0..0, ["import", "metashape"]);
    let o_str = other.display().to_string();
    a.extend(["--out", &o_str]);
    let o = reefscout(&a);
    let e = text(&o).1;
    assert!(!o.status.success());
    assert!(
        e.contains("holds embeddings.safetensors, which import does not write"),
        "{e}"
    );
    assert!(other.join("embeddings.safetensors").exists());
}

/// A hand-made site (north-up, the format before headings) with 64 × 48 images, and
/// CoralNet points inside and outside the model's crop, mapped to species by code.
#[test]
fn coralnet_points_become_the_sites_clicks_files() {
    let dir = tempdir();
    let site = dir.path().join("site");
    std::fs::create_dir_all(site.join("images")).unwrap();
    for k in 0..3 {
        jpeg(&site.join("images").join(format!("IMG_{k}.JPG")), 64, 48);
    }
    std::fs::write(
        site.join("site.toml"),
        "name = \"s\"\n[grid]\norigin = [0.0, 0.0]\ncell_size = 1.0\ncols = 3\nrows = 1\n[images]\ncameras = \"cameras.csv\"\ndir = \"images\"\n",
    )
    .unwrap();
    std::fs::write(
        site.join("cameras.csv"),
        "image,x,y,footprint_m\nIMG_0.JPG,0.5,0.5,3\nIMG_1.JPG,1.5,0.5,3\nIMG_2.JPG,2.5,0.5,3\n",
    )
    .unwrap();
    // The crop of 64 × 48 is x in [8, 56): Column 3 and 60 fall outside.
    let ann = dir.path().join("annotations.csv");
    std::fs::write(
        &ann,
        "Name,Date,Row,Column,Label code\n\
         IMG_0.JPG,2020,10,20,Porit\nIMG_0.JPG,2020,30,40,Porit\nIMG_0.JPG,2020,12,3,Porit\n\
         IMG_1.JPG,2020,10,10,Porit\nIMG_1.JPG,2020,40,50,Sea Star code\nIMG_1.JPG,2020,40,60,CCA\n\
         IMG_2,2020,20,30,Porit\nIMG_2,2020,21,31,Porit\nIMG_2,2020,22,32,Porit\n\
         OTHER.JPG,2020,1,1,Porit\n",
    )
    .unwrap();
    let codes = dir.path().join("codes.csv");
    std::fs::write(&codes, "code,species\nPorit,Porites (massive)\n").unwrap();
    let o = reefscout(&[
        "import",
        "coralnet",
        "--annotations",
        ann.to_str().unwrap(),
        "--site",
        site.to_str().unwrap(),
        "--label-map",
        codes.to_str().unwrap(),
    ]);
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}\n{se}");
    assert!(
        so.contains("dropped 2 points outside the model's crop"),
        "{so}"
    );
    assert!(
        so.contains("dropped 1 points on 1 images that are not cameras of the site: OTHER.JPG"),
        "{so}"
    );
    assert!(so.contains("not ground truth"), "{so}");
    let clicks = site.join("clicks");
    let read = |p: PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
    };
    let p0 = read(clicks.join("porites-massive/IMG_0.JPG.json"));
    assert_eq!(
        p0,
        serde_json::json!({"image": "IMG_0.JPG", "pixels": [[20.0, 10.0], [40.0, 30.0]]})
    );
    assert!(clicks.join("porites-massive/IMG_1.JPG.json").exists());
    assert!(clicks.join("sea-star-code/IMG_1.JPG.json").exists());
    assert!(
        !clicks.join("cca").exists(),
        "CCA's one point lies outside the crop"
    );
    // The default: the image with the most points in the crop.
    let d = read(clicks.join("porites-massive.json"));
    assert_eq!(d["image"], "IMG_2.JPG");
    assert_eq!(d["pixels"].as_array().unwrap().len(), 3);
    // The clicks reader of --exemplars takes every file.
    let images = ["IMG_0.JPG", "IMG_1.JPG", "IMG_2.JPG"];
    for f in [
        clicks.join("porites-massive.json"),
        clicks.join("porites-massive/IMG_0.JPG.json"),
        clicks.join("porites-massive/IMG_1.JPG.json"),
        clicks.join("sea-star-code/IMG_1.JPG.json"),
    ] {
        let text = std::fs::read_to_string(&f).unwrap();
        let c = reefscout::experiment::clicks::parse_clicks(
            &f,
            &text,
            &images,
            Path::new("cameras.csv"),
            518,
            14,
            |_| Ok((64, 48)),
        )
        .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(!c.patches.is_empty());
    }
    // Annotations with nothing inside a crop are refused, and nothing is written.
    let none = dir.path().join("none.csv");
    std::fs::write(&none, "Name,Row,Column,Label\nIMG_0.JPG,1,1,X\n").unwrap();
    let before = std::fs::read_dir(&clicks).unwrap().count();
    let o = reefscout(&[
        "import",
        "coralnet",
        "--annotations",
        none.to_str().unwrap(),
        "--site",
        site.to_str().unwrap(),
    ]);
    let e = text(&o).1;
    assert!(!o.status.success());
    assert!(
        e.contains("none.csv: no point lies inside the model's crop"),
        "{e}"
    );
    assert_eq!(std::fs::read_dir(&clicks).unwrap().count(), before);
}

/// A TagLab project of two dated maps: the pick, the labelled part as the grid, the label
/// dictionary's order as the values, the display names kept.
#[test]
fn a_taglab_project_gives_the_ground_truth_of_its_map() {
    let Some(s) = Survey::new() else {
        return;
    };
    let project = s.root.join("project.json");
    std::fs::write(
        &project,
        r#"{"labels": {"Sea Star": {"id": "Sea Star", "name": "Sea Star", "fill": [0, 0, 255]},
                      "Pocillopora": {"id": "Pocillopora", "name": "Pocillopora", "fill": [255, 0, 0]}},
            "images": [
              {"id": "2019", "name": "north", "acquisition_date": "2019-05-01", "width": 300, "height": 240, "annotations": []},
              {"id": "2021", "name": "north", "acquisition_date": "2021-05-01", "width": 300, "height": 240,
               "annotations": {"regions": [
                 {"id": 1, "class name": "Pocillopora", "contour": [[40, 40], [200, 40], [200, 180], [40, 180]], "inner contours": []},
                 {"id": 2, "class name": "Sea Star", "contour": [[100, 100], [150, 100], [150, 150], [100, 150]], "inner contours": []}],
                 "points": []}}]}"#,
    )
    .unwrap();
    let out = s.root.join("taglab-site");
    let (p, o) = (project.display().to_string(), out.display().to_string());
    let o1 = s.import(&["--altitude-m", "2", "--taglab", &p, "--out", &o]);
    let e = text(&o1).1;
    assert!(!o1.status.success());
    assert!(
        e.contains("the project has 2 maps; pick one with --taglab-map: \"2019\" (north, 2019-05-01), \"2021\""),
        "{e}"
    );
    let o2 = s.import(&[
        "--altitude-m",
        "2",
        "--taglab",
        &p,
        "--taglab-map",
        "2021",
        "--species",
        "porites",
        "--out",
        &o,
    ]);
    let e = text(&o2).1;
    assert!(e.contains("--species=porites: is not a class of"), "{e}");
    assert!(e.contains("(its classes: pocillopora, sea-star)"), "{e}");
    assert!(!out.exists());
    let ok = s.import(&[
        "--altitude-m",
        "2",
        "--taglab",
        &p,
        "--taglab-map",
        "2021",
        "--out",
        &o,
    ]);
    let (so, se) = text(&ok);
    assert!(ok.status.success(), "{so}\n{se}");
    // Pixel centres (TagLab's integer coordinates) 40..200 × 40..180: 8 × 7 m from
    // (500002, 8199998), in cells of 0.4 m.
    let m = manifest(&out);
    assert_eq!(m["grid"]["cols"].as_integer(), Some(20));
    assert_eq!(m["grid"]["rows"].as_integer(), Some(18));
    let off = m["georef"]["offset"].as_array().unwrap();
    assert!((off[0].as_float().unwrap() - 500_002.0).abs() < 1e-6);
    assert!((off[1].as_float().unwrap() - (8_199_998.0 - 18.0 * 0.4)).abs() < 1e-5);
    let gt = &m["ground_truth"];
    assert_eq!(gt["species"]["pocillopora"].as_integer(), Some(1));
    assert_eq!(gt["species"]["sea-star"].as_integer(), Some(2));
    assert_eq!(gt["display"]["sea-star"].as_str(), Some("Sea Star"));
    assert!(so.contains("ground point outside the grid: 4:"), "{so}");
    assert_eq!(read_cameras(&out).len(), 9);
    let labels = image::open(out.join("labels.png")).unwrap().to_luma8();
    assert_eq!(labels.dimensions(), (160, 144));
    for (px, py) in labels.enumerate_pixels().map(|(x, y, _)| (x, y)) {
        let (c, r) = (40 + px, 40 + py);
        let want = if (100..150).contains(&c) && (100..150).contains(&r) {
            2
        } else if r < 180 {
            1
        } else {
            0
        };
        assert_eq!(labels.get_pixel(px, py).0[0], want, "({px}, {py})");
    }
}
