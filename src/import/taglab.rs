//! TagLab project files (`.json`), read into labels and per-map regions and rasterized to a
//! class-index raster, because hand-segmented TagLab projects are how reef ecologists hold
//! the ground truth of an orthomosaic.
//!
//! TagLab writes no version field, so the layouts are told apart by structure (from
//! TagLab's `Project.py`, `Image.py`, `Annotation.py` and `Blob.py`):
//! - **single-map** (TagLab before mid-2020): top-level `"Map File"`, `"Map Scale"` and
//!   `"Segmentation Data"` (a list of regions), and no label dictionary: each region carries
//!   its `"class color"`. The one map's id is the file stem of `"Map File"`;
//! - **maps with region lists** (2020 to 2022): top-level `"labels"` (key → `{id, name,
//!   fill: [r, g, b], …}`) and `"images"`, a list of maps (`id`, `name`,
//!   `acquisition_date`, `width`, `height`, …) whose `"annotations"` is a list of regions;
//! - **maps with regions and points** (December 2022 on): as above, with `"annotations"`
//!   an object `{"regions": [...], "points": [...]}` (the points are ignored here).
//!
//! A region (`Blob`) has a `"class name"`, an outer `"contour"` and `"inner contours"`
//! (holes), in map pixels with pixel centres at integer coordinates (x right, y down). A
//! contour is a list of `[x, y]` pairs (before October 2021) or, since, a string of
//! integers: the differences of successive points times ten, the first from (0, 0); a flat
//! list of such integers is read the same way.
//!
//! Rasterization: a pixel gets a region's class when its centre lies inside the region's
//! rings by the even-odd rule (outer contour and holes together, so a hole's inside is
//! outside), a crossing counted for an edge when the centre's y is in its half-open span
//! [min y, max y). Regions later in the file paint over earlier ones; class `"Empty"`
//! (TagLab's unassigned) and pixels under no region are 0. TagLab's own masks (OpenCV's
//! `fillPoly` on vertices rounded to whole pixels, edges included) can differ from this
//! along a region's border by up to a pixel; this rule is the one `gdal_rasterize` follows.

use crate::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The largest project file read (1 GiB).
pub const MAX_PROJECT_BYTES: u64 = 1 << 30;
/// TagLab's class for a region without a class.
pub const EMPTY_CLASS: &str = "Empty";

/// Which of the supported layouts a file has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    SingleMap,
    MapsWithRegionLists,
    MapsWithRegionsAndPoints,
}

/// A class of the label dictionary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Label {
    /// The dictionary key, which regions name in `"class name"`.
    pub key: String,
    /// The display name.
    pub name: String,
    pub fill: [u8; 3],
}

/// A segmented region: an outer ring and its holes, in map pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub id: i64,
    pub class: String,
    pub outer: Vec<[f64; 2]>,
    pub holes: Vec<Vec<[f64; 2]>>,
}

/// One dated map (orthomosaic) of a project.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    pub id: String,
    pub name: String,
    pub date: String,
    /// The map's size in pixels, where the file gives it.
    pub size: Option<(u32, u32)>,
    pub regions: Vec<Region>,
}

/// A whole project.
#[derive(Debug, Clone, PartialEq)]
pub struct Project {
    pub layout: Layout,
    /// Sorted by key.
    pub labels: Vec<Label>,
    pub maps: Vec<Map>,
}

#[derive(Deserialize)]
struct RawProject {
    #[serde(rename = "Map File")]
    map_file: Option<String>,
    #[serde(rename = "Segmentation Data")]
    segmentation: Option<Vec<RawBlob>>,
    labels: Option<BTreeMap<String, RawLabel>>,
    images: Option<Vec<RawImage>>,
}

#[derive(Deserialize)]
struct RawLabel {
    name: Option<String>,
    fill: Option<Vec<i64>>,
}

#[derive(Deserialize)]
struct RawImage {
    id: Option<String>,
    name: Option<String>,
    acquisition_date: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    annotations: Option<RawAnnotations>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawAnnotations {
    List(Vec<RawBlob>),
    Object { regions: Option<Vec<RawBlob>> },
}

#[derive(Deserialize)]
struct RawBlob {
    id: Option<serde_json::Value>,
    #[serde(rename = "class name")]
    class_name: String,
    #[serde(rename = "class color")]
    class_color: Option<Vec<i64>>,
    contour: RawContour,
    #[serde(rename = "inner contours", default)]
    inner: Vec<RawContour>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawContour {
    Text(String),
    Pairs(Vec<[f64; 2]>),
    Flat(Vec<f64>),
}

/// Reads a TagLab project (refusing a non-regular file or one over [`MAX_PROJECT_BYTES`]).
pub fn read_project(path: &Path) -> Result<Project> {
    crate::util::inputs::check_regular_file(path, "TagLab project", MAX_PROJECT_BYTES)?;
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))?;
    parse_project(path, &text)
}

/// Parses TagLab project text; `path` names the file in errors.
pub fn parse_project(path: &Path, text: &str) -> Result<Project> {
    let bad = |why: String| Error::format(path, why);
    let mut de = serde_json::Deserializer::from_str(text);
    let raw: RawProject = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let at = e.path().to_string();
        bad(format!("not a TagLab project: at {at}: {}", e.inner()))
    })?;
    if let (Some(map_file), Some(seg)) = (&raw.map_file, raw.segmentation) {
        let id = Path::new(map_file.as_str())
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| map_file.clone());
        let regions = regions(seg, "Segmentation Data").map_err(bad)?;
        // No dictionary: the classes and colours the regions carry.
        let mut labels: BTreeMap<String, [u8; 3]> = BTreeMap::new();
        for (i, r) in regions.iter().enumerate() {
            if let Some(c) = &r.1 {
                let fill = colour(c)
                    .map_err(|w| bad(format!("Segmentation Data[{i}]: class color {w}")))?;
                labels.entry(r.0.class.clone()).or_insert(fill);
            }
        }
        return Ok(Project {
            layout: Layout::SingleMap,
            labels: labels
                .into_iter()
                .map(|(key, fill)| Label {
                    name: key.clone(),
                    key,
                    fill,
                })
                .collect(),
            maps: vec![Map {
                id,
                name: map_file.clone(),
                date: String::new(),
                size: None,
                regions: regions.into_iter().map(|r| r.0).collect(),
            }],
        });
    }
    let Some(images) = raw.images else {
        return Err(bad(
            "unsupported TagLab layout: neither an \"images\" list (TagLab 2020 on) nor \"Map File\" with \"Segmentation Data\" (before)".into(),
        ));
    };
    let mut labels = Vec::new();
    for (key, l) in raw.labels.unwrap_or_default() {
        let fill = match &l.fill {
            Some(f) => colour(f).map_err(|w| bad(format!("labels.{key}: fill {w}")))?,
            None => return Err(bad(format!("labels.{key}: no fill colour"))),
        };
        labels.push(Label {
            name: l.name.unwrap_or_else(|| key.clone()),
            key,
            fill,
        });
    }
    let mut layout = Layout::MapsWithRegionLists;
    let mut maps = Vec::new();
    for (i, im) in images.into_iter().enumerate() {
        let where_ = format!("images[{i}]");
        let blobs = match im.annotations {
            None => Vec::new(),
            Some(RawAnnotations::List(b)) => b,
            Some(RawAnnotations::Object { regions }) => {
                layout = Layout::MapsWithRegionsAndPoints;
                regions.unwrap_or_default()
            }
        };
        let regions = regions(blobs, &format!("{where_}.annotations")).map_err(bad)?;
        let size = match (im.width, im.height) {
            (Some(w), Some(h)) if w > 0 && h > 0 => Some((w, h)),
            _ => None,
        };
        maps.push(Map {
            // TagLab names a map without an id "Map n", counting from 1.
            id: im.id.unwrap_or_else(|| format!("Map {}", i + 1)),
            name: im.name.unwrap_or_default(),
            date: im.acquisition_date.unwrap_or_default(),
            size,
            regions: regions.into_iter().map(|r| r.0).collect(),
        });
    }
    Ok(Project {
        layout,
        labels,
        maps,
    })
}

impl Project {
    /// The map with id `pick`; without a pick, the only map. Refuses, listing the maps, an
    /// unknown id or a missing pick among several.
    pub fn map(&self, path: &Path, pick: Option<&str>) -> Result<&Map> {
        let list = || {
            self.maps
                .iter()
                .map(|m| {
                    let mut s = format!("{:?}", m.id);
                    if !m.name.is_empty() || !m.date.is_empty() {
                        s.push_str(&format!(
                            " ({}{}{})",
                            m.name,
                            if m.name.is_empty() || m.date.is_empty() {
                                ""
                            } else {
                                ", "
                            },
                            m.date
                        ));
                    }
                    s
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        match pick {
            Some(id) => self.maps.iter().find(|m| m.id == id).ok_or_else(|| {
                Error::format(path, format!("no map {id:?}; the project has {}", list()))
            }),
            None => match self.maps.as_slice() {
                [only] => Ok(only),
                [] => Err(Error::format(path, "the project has no maps")),
                _ => Err(Error::format(
                    path,
                    format!(
                        "the project has {} maps; pick one with --taglab-map: {}",
                        self.maps.len(),
                        list()
                    ),
                )),
            },
        }
    }
}

type RegionAndColour = (Region, Option<Vec<i64>>);

fn regions(blobs: Vec<RawBlob>, where_: &str) -> std::result::Result<Vec<RegionAndColour>, String> {
    let mut out = Vec::with_capacity(blobs.len());
    for (i, b) in blobs.into_iter().enumerate() {
        let id = match &b.id {
            Some(serde_json::Value::Number(n)) => n.as_i64().unwrap_or(i as i64),
            Some(serde_json::Value::String(s)) => s.trim().parse().unwrap_or(i as i64),
            _ => i as i64,
        };
        let name = format!("{where_}[{i}] (region {id})");
        let outer = ring(&b.contour).map_err(|w| format!("{name}: contour {w}"))?;
        let mut holes = Vec::with_capacity(b.inner.len());
        for (k, c) in b.inner.iter().enumerate() {
            holes.push(ring(c).map_err(|w| format!("{name}: inner contour {k} {w}"))?);
        }
        out.push((
            Region {
                id,
                class: b.class_name,
                outer,
                holes,
            },
            b.class_color,
        ));
    }
    Ok(out)
}

/// A contour's points: pairs as given, or TagLab's delta code (differences × 10).
fn ring(c: &RawContour) -> std::result::Result<Vec<[f64; 2]>, String> {
    let pts: Vec<[f64; 2]> = match c {
        RawContour::Pairs(p) => p.clone(),
        RawContour::Flat(v) => undelta(v.iter().copied())?,
        RawContour::Text(s) => {
            let mut v = Vec::with_capacity(s.len() / 3);
            for tok in s.split_whitespace() {
                v.push(
                    tok.parse::<i64>()
                        .map_err(|_| format!("holds {tok:?}, want integers"))?
                        as f64,
                );
            }
            undelta(v.into_iter())?
        }
    };
    if pts.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return Err("holds a non-finite point".into());
    }
    if pts.len() < 3 {
        return Err(format!("has {} points, want at least 3", pts.len()));
    }
    Ok(pts)
}

fn undelta(v: impl Iterator<Item = f64>) -> std::result::Result<Vec<[f64; 2]>, String> {
    let v: Vec<f64> = v.collect();
    if !v.len().is_multiple_of(2) {
        return Err(format!("has {} numbers, want pairs", v.len()));
    }
    let (mut x, mut y) = (0.0f64, 0.0f64);
    Ok(v.chunks_exact(2)
        .map(|d| {
            x += d[0];
            y += d[1];
            [x / 10.0, y / 10.0]
        })
        .collect())
}

fn colour(c: &[i64]) -> std::result::Result<[u8; 3], String> {
    match c {
        [r, g, b, ..] if [r, g, b].iter().all(|v| (0..=255).contains(*v)) => {
            Ok([*r as u8, *g as u8, *b as u8])
        }
        _ => Err(format!("{c:?}: want [r, g, b] in 0..=255")),
    }
}

/// Rasterizes a map's regions into a class-index raster of `width` × `height` pixels,
/// `band_rows` rows at a time: `sink(first_row, band)` gets each band (row-major, `width`
/// per row), so memory is one band plus one region's crossings. A region of class
/// `classes[k]` paints `k + 1`; [`EMPTY_CLASS`] paints 0; another class is refused. The
/// map's contours are scaled from its own size (where the file gives it) to the raster's.
pub fn rasterize(
    path: &Path,
    map: &Map,
    classes: &[String],
    (width, height): (u32, u32),
    band_rows: u32,
    sink: &mut dyn FnMut(u32, &[u16]) -> Result<()>,
) -> Result<()> {
    if width == 0 || height == 0 || band_rows == 0 {
        return Err(Error::input(
            "raster size",
            format!("{width} × {height} in bands of {band_rows} rows: want positive numbers"),
        ));
    }
    if classes.len() >= u16::MAX as usize {
        return Err(Error::input(
            "classes",
            format!("{}: want fewer than 65535", classes.len()),
        ));
    }
    let (sx, sy) = match map.size {
        Some((w, h)) => (w as f64 / width as f64, h as f64 / height as f64),
        None => (1.0, 1.0),
    };
    let mut index = Vec::with_capacity(map.regions.len());
    for r in &map.regions {
        let k = if r.class == EMPTY_CLASS {
            0
        } else {
            match classes.iter().position(|c| *c == r.class) {
                Some(p) => p as u16 + 1,
                None => {
                    return Err(Error::format(
                        path,
                        format!(
                            "map {:?}: region {} has class {:?}, not among the classes [{}]",
                            map.id,
                            r.id,
                            r.class,
                            classes.join(", ")
                        ),
                    ))
                }
            }
        };
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in &r.outer {
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        index.push((k, y0, y1));
    }
    let band_len = band_rows.min(height) as usize * width as usize;
    let mut band = vec![0u16; band_len];
    let mut crossings: Vec<(u32, f64)> = Vec::new();
    let mut row0 = 0u32;
    while row0 < height {
        let rows = band_rows.min(height - row0);
        let band = &mut band[..rows as usize * width as usize];
        band.fill(0);
        // Source y of the band's first and last pixel centres.
        let centre_y = |r: u32| (r as f64 + 0.5) * sy - 0.5;
        let (ya, yb) = (centre_y(row0), centre_y(row0 + rows - 1));
        for (region, &(k, y0, y1)) in map.regions.iter().zip(&index) {
            if y1 < ya || y0 > yb {
                continue;
            }
            crossings.clear();
            for ring in std::iter::once(&region.outer).chain(&region.holes) {
                for (i, a) in ring.iter().enumerate() {
                    let b = ring[(i + 1) % ring.len()];
                    let (lo, hi) = if a[1] <= b[1] { (*a, b) } else { (b, *a) };
                    if lo[1] == hi[1] {
                        continue;
                    }
                    // Band rows whose centre y is in [lo.y, hi.y).
                    let first = ((lo[1] + 0.5) / sy - 0.5).ceil().max(row0 as f64);
                    let last = (row0 + rows) as f64;
                    let mut r = first;
                    while r < last {
                        let y = centre_y(r as u32);
                        if y >= hi[1] {
                            break;
                        }
                        if y >= lo[1] {
                            let x = lo[0] + (y - lo[1]) * (hi[0] - lo[0]) / (hi[1] - lo[1]);
                            crossings.push((r as u32, x));
                        }
                        r += 1.0;
                    }
                }
            }
            crossings.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            for pair in crossings.chunk_by(|a, b| a.0 == b.0) {
                let row = (pair[0].0 - row0) as usize * width as usize;
                for span in pair.chunks_exact(2) {
                    // Pixels whose centre x is in [x_a, x_b).
                    let c0 = ((span[0].1 + 0.5) / sx - 0.5).ceil().max(0.0);
                    let c1 = ((span[1].1 + 0.5) / sx - 0.5).ceil().min(width as f64);
                    if c1 > c0 {
                        band[row + c0 as usize..row + c1 as usize].fill(k);
                    }
                }
            }
        }
        sink(row0, band)?;
        row0 += rows;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("project.json")
    }

    #[test]
    fn the_three_layouts_are_told_apart() {
        let old = r#"{"Map File": "maps/reef-2019.png", "Map Scale": 1.0, "Segmentation Data": [
            {"id": 4, "class name": "Pocillopora", "class color": [255, 0, 0],
             "contour": [[0, 0], [4, 0], [4, 4]], "inner contours": []}]}"#;
        let pr = parse_project(p(), old).unwrap();
        assert_eq!(pr.layout, Layout::SingleMap);
        assert_eq!(pr.maps[0].id, "reef-2019");
        assert_eq!(
            pr.labels,
            vec![Label {
                key: "Pocillopora".into(),
                name: "Pocillopora".into(),
                fill: [255, 0, 0]
            }]
        );
        let lists = r#"{"labels": {"Pocillopora": {"id": "Pocillopora", "name": "Pocillopora", "fill": [255, 0, 0]}},
            "images": [{"id": "Map 1", "name": "a", "acquisition_date": "2020-01-02", "width": 10, "height": 8,
              "annotations": [{"id": 1, "class name": "Pocillopora", "contour": "10 10 40 0 0 40", "inner contours": []}]}]}"#;
        let pr = parse_project(p(), lists).unwrap();
        assert_eq!(pr.layout, Layout::MapsWithRegionLists);
        assert_eq!(
            pr.maps[0].regions[0].outer,
            vec![[1.0, 1.0], [5.0, 1.0], [5.0, 5.0]]
        );
        assert_eq!(pr.maps[0].size, Some((10, 8)));
        let objects = r#"{"labels": {}, "images": [{"id": "Map 1", "annotations": {"points": [{"x": 1}],
            "regions": [{"class name": "Pocillopora", "contour": [1, 1, 2, 0, 0, 2], "inner contours": []}]}}]}"#;
        let pr = parse_project(p(), objects).unwrap();
        assert_eq!(pr.layout, Layout::MapsWithRegionsAndPoints);
        assert_eq!(
            pr.maps[0].regions[0].outer,
            vec![[0.1, 0.1], [0.3, 0.1], [0.3, 0.3]]
        );
        let e = parse_project(p(), r#"{"labels": {}}"#)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("project.json: unsupported TagLab layout"),
            "{e}"
        );
        let e = parse_project(
            p(),
            r#"{"images": [{"annotations": [{"class name": "x", "contour": "1 2 x"}]}]}"#,
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            e,
            "project.json: images[0].annotations[0] (region 0): contour holds \"x\", want integers"
        );
        let e = parse_project(
            p(),
            r#"{"images": [{"annotations": [{"class name": "x", "contour": "1 2 3"}]}]}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.ends_with("contour has 3 numbers, want pairs"), "{e}");
        let e = parse_project(p(), r#"{"images": 3}"#)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("project.json: not a TagLab project: at images: invalid type"),
            "{e}"
        );
    }

    #[test]
    fn several_maps_need_a_pick() {
        let two = r#"{"images": [{"id": "Map 1", "name": "north", "acquisition_date": "2019-05-01"},
                                 {"id": "Map 2", "name": "north", "acquisition_date": "2021-05-01"}]}"#;
        let pr = parse_project(p(), two).unwrap();
        let e = pr.map(p(), None).unwrap_err().to_string();
        assert_eq!(
            e,
            "project.json: the project has 2 maps; pick one with --taglab-map: \"Map 1\" (north, 2019-05-01), \"Map 2\" (north, 2021-05-01)"
        );
        assert_eq!(pr.map(p(), Some("Map 2")).unwrap().date, "2021-05-01");
        assert!(pr
            .map(p(), Some("Map 3"))
            .unwrap_err()
            .to_string()
            .contains("no map \"Map 3\""));
    }

    fn raster(map: &Map, classes: &[&str], size: (u32, u32), band: u32) -> Vec<u16> {
        let classes: Vec<String> = classes.iter().map(|s| s.to_string()).collect();
        let mut out = vec![u16::MAX; (size.0 * size.1) as usize];
        rasterize(p(), map, &classes, size, band, &mut |r0, b| {
            out[(r0 * size.0) as usize..(r0 * size.0) as usize + b.len()].copy_from_slice(b);
            Ok(())
        })
        .unwrap();
        out
    }

    #[test]
    fn a_square_with_a_hole_any_band_height() {
        // Outer 1.5..7.5 (centres 2..7), hole 3.5..5.5 (centres 4, 5).
        let sq = |a: f64, b: f64| vec![[a, a], [b, a], [b, b], [a, b]];
        let map = Map {
            id: "m".into(),
            name: String::new(),
            date: String::new(),
            size: None,
            regions: vec![Region {
                id: 1,
                class: "A".into(),
                outer: sq(1.5, 7.5),
                holes: vec![sq(3.5, 5.5)],
            }],
        };
        let whole = raster(&map, &["A"], (10, 10), 10);
        for r in 0..10 {
            for c in 0..10 {
                let inside = (2..8).contains(&c) && (2..8).contains(&r);
                let hole = (4..6).contains(&c) && (4..6).contains(&r);
                assert_eq!(whole[r * 10 + c], u16::from(inside && !hole), "({c}, {r})");
            }
        }
        assert_eq!(raster(&map, &["A"], (10, 10), 3), whole);
        assert_eq!(raster(&map, &["A"], (10, 10), 1), whole);
        // Half the resolution: target centres at source 0.5, 2.5, 4.5, 6.5, 8.5.
        let half = raster(
            &Map {
                size: Some((10, 10)),
                ..map.clone()
            },
            &["A"],
            (5, 5),
            2,
        );
        assert_eq!(&half[5..10], &[0, 1, 1, 1, 0]);
        assert_eq!(&half[10..15], &[0, 1, 0, 1, 0]);
        let e = rasterize(p(), &map, &["B".into()], (4, 4), 4, &mut |_, _| Ok(())).unwrap_err();
        assert!(
            e.to_string()
                .contains("region 1 has class \"A\", not among the classes [B]"),
            "{e}"
        );
    }
}
