//! A site directory built from a real survey's files (Metashape's cameras, the orthomosaic,
//! a DEM or an altitude, a label map or a TagLab project), so that `site check`,
//! `simulate`, `evaluate`, `label` and `online` run on a real reef: `reefscout import
//! metashape`.
//!
//! Every input is read and checked, and every output computed, before anything is written;
//! the site is then written as one staged folder swapped into place whole
//! ([`StagedFolder`]). What it holds:
//! - **the grid**: over the orthomosaic's extent, or, with ground truth, over the bounding
//!   box of its labelled pixels, from that extent's north-west corner, with as many cells of
//!   `cell_m` as cover it (the last row and column may reach past it). The default cell is a
//!   third of the median footprint side ([`FOOTPRINT_CELLS`]), since an image's 3 × 3
//!   sub-blocks score the 8 cells around its own; another ratio warns. The site frame has
//!   its origin at the grid's south-west corner: site metres (x east, y north) plus
//!   `[georef] offset` are the orthomosaic's CRS coordinates;
//! - **`cameras.csv`** (`image,x,y,footprint_m,heading_deg`): each placed image's ground
//!   point, footprint side and heading, from [`footprint`]. Cameras that are not aligned,
//!   disabled, stereo slaves without a pose, or whose ground point falls outside the grid
//!   are left out and named in the summary;
//! - **`ortho_thumb.png`**: the orthomosaic over the grid, north-up, its longer side
//!   [`RenderSpec::DEFAULT_THUMB_PX`], resampled from a box-mean overview read tile by tile;
//! - **`labels.png`** (with ground truth): 8-bit, north-up, over the grid's extent at the
//!   label map's resolution (or the cell's, if coarser; or coarser still to stay within
//!   [`MAX_IMAGE_SIDE`] a side), each pixel the source pixel under its centre and 0 outside
//!   the source. The classes take the values 1..=N in the source's order — `LEGEND.csv`'s
//!   rows, or TagLab's label dictionary by key — leaving out background classes (named one
//!   of [`BACKGROUND_NAMES`], and TagLab's `Empty`), which are 0 like unlabelled pixels;
//! - **`site.toml`**: a comment naming the command that made it, `name`, `[grid]`,
//!   `[images]` (`dir` is the absolute path of the images), `[georef]` (`crs` as
//!   `EPSG:<code>`, or WKT for a user-defined frame) and, with ground truth,
//!   `[ground_truth]` with its species, habitats, hard substrate and display names. Species
//!   are the classes named by `species` (by name or slug), or by default every class but
//!   the background and the substrate classes; every other class is a habitat.

use crate::embed::list_images;
use crate::import::coralnet::read_legend;
use crate::import::crs::Crs;
use crate::import::exif::jpeg_intrinsics;
use crate::import::footprint::{footprint, Footprint, Seafloor};
use crate::import::geotiff::{GeoTiff, RasterCrs, RasterInfo};
use crate::import::metashape::{self, Intrinsics, SkipReason, WorldFrame};
use crate::import::names::{slug, slugs};
use crate::import::reference::{self, Angles};
use crate::import::taglab::{self, EMPTY_CLASS};
use crate::site::heading::written_heading;
use crate::site::manifest::{check_name, MAX_GRID_SIDE, MAX_RASTER_FILE_BYTES, SITE_TOML};
use crate::site::render::RenderSpec;
use crate::site::Grid;
use crate::util::atomic::write_atomic;
use crate::util::folder::StagedFolder;
use crate::util::inputs::{check_regular_file, decoder_limits, MAX_IMAGE_SIDE};
use crate::util::laps::Laps;
use crate::{Error, Result};
use glam::{DMat3, DVec3};
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Cells per footprint side by default: an image's 3 × 3 sub-blocks score the cells around
/// its own.
pub const FOOTPRINT_CELLS: f64 = 3.0;
/// How far the median footprint may be from [`FOOTPRINT_CELLS`] cells before a warning
/// (a share of it).
pub const RATIO_TOLERANCE: f64 = 0.05;
/// Class names (as slugs) that mean "no class": such a class paints 0.
pub const BACKGROUND_NAMES: [&str; 5] = ["background", "empty", "unlabelled", "unlabeled", "none"];
/// What an import writes into its folder; an existing `--out` holding anything else is
/// refused, since the folder is replaced whole.
pub const OUTPUT_FILES: [&str; 4] = [SITE_TOML, CAMERAS_CSV, LABELS_PNG, THUMB_PNG];
/// The largest overview read for the thumbnail (its sums take 12 bytes per sample).
const MAX_THUMB_OVERVIEW: u32 = 2048;
/// Rows per band when a TagLab map is rasterized.
const BAND_ROWS: u32 = 256;

const CAMERAS_CSV: &str = "cameras.csv";
const LABELS_PNG: &str = "labels.png";
const THUMB_PNG: &str = "ortho_thumb.png";
/// The header of the `cameras.csv` an import writes.
pub const CAMERAS_HEADER: &str = "image,x,y,footprint_m,heading_deg";

/// Where the seafloor lies below the cameras.
#[derive(Debug, Clone, PartialEq)]
pub enum Floor {
    /// A DEM GeoTIFF in the orthomosaic's CRS.
    Dem(PathBuf),
    /// The cameras' height above the seafloor, in metres.
    Altitude(f64),
}

/// Where the ground truth comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Truth {
    /// A colour-coded or palette label map and its `class,r,g,b` legend.
    Legend { map: PathBuf, legend: PathBuf },
    /// A TagLab project, and which of its maps.
    TagLab {
        project: PathBuf,
        map: Option<String>,
    },
}

/// What `reefscout import metashape` was asked for.
#[derive(Debug, Clone)]
pub struct MetashapeImport {
    /// A camera XML or an Export Reference CSV (told apart by content).
    pub cameras: PathBuf,
    /// The angles of a reference CSV.
    pub angles: Option<Angles>,
    pub images: PathBuf,
    pub ortho: PathBuf,
    pub floor: Floor,
    pub truth: Option<Truth>,
    /// Species among the classes (names or slugs); `None`: the default.
    pub species: Option<Vec<String>>,
    /// Hard-bottom classes (names or slugs).
    pub substrate: Vec<String>,
    pub cell_m: Option<f64>,
    pub out: PathBuf,
    /// The command line, for `site.toml`'s header.
    pub made_by: String,
}

/// A class of the ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassSummary {
    pub display: String,
    pub slug: String,
    /// Its label value (0: background).
    pub value: u8,
    pub role: Role,
    /// Its pixels in `labels.png`.
    pub pixels: u64,
}

/// What a class is to the site.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Species,
    Habitat,
    Background,
}

/// What an import did.
#[derive(Debug, Clone)]
pub struct ImportSummary {
    pub out: PathBuf,
    /// Images in `cameras.csv`.
    pub placed: usize,
    /// Cameras left out, by reason, with their labels.
    pub skipped: Vec<(String, Vec<String>)>,
    pub grid: Grid,
    /// Whether the cell is the default (a third of the median footprint).
    pub default_cell: bool,
    pub median_footprint_m: f64,
    /// `EPSG:<code>` or WKT.
    pub crs: String,
    pub offset: (f64, f64),
    /// `labels.png`'s size, with ground truth.
    pub labels_px: Option<(usize, usize)>,
    pub classes: Vec<ClassSummary>,
    pub warnings: Vec<String>,
    /// Where the time went: each phase's name and wall seconds, in order.
    pub phases: Vec<(&'static str, f64)>,
}

/// Builds the site and writes it to `cfg.out`; `notice` hears about recovered outputs.
pub fn import_metashape(
    cfg: &MetashapeImport,
    notice: &mut dyn FnMut(String),
) -> Result<ImportSummary> {
    let mut laps = Laps::start();
    let mut plan = plan(cfg, &mut laps)?;
    write_site(cfg, &plan, notice)?;
    laps.lap("write");
    plan.summary.phases = laps.into_phases();
    Ok(plan.summary)
}

/// Everything the site holds, computed and checked, nothing written.
struct Plan {
    toml: String,
    cameras_csv: String,
    labels: Option<(usize, usize, Vec<u8>)>,
    thumb: (u32, u32, Vec<u8>),
    summary: ImportSummary,
}

/// A camera posed in the orthomosaic's CRS.
struct Pose {
    label: String,
    centre: DVec3,
    rotation: DMat3,
    intrinsics: Option<Intrinsics>,
}

/// The placed cameras, those left out by reason, and a note on their frame.
type Poses = (Vec<Pose>, BTreeMap<SkipReason, Vec<String>>, Option<String>);

/// The extent the grid covers, in CRS coordinates.
#[derive(Debug, Clone, Copy)]
struct Extent {
    west: f64,
    north: f64,
    width: f64,
    height: f64,
}

fn plan(cfg: &MetashapeImport, laps: &mut Laps) -> Result<Plan> {
    check_settings(cfg)?;
    let mut inputs: Vec<&Path> = vec![&cfg.cameras, &cfg.images, &cfg.ortho];
    if let Floor::Dem(d) = &cfg.floor {
        inputs.push(d);
    }
    match &cfg.truth {
        Some(Truth::Legend { map, legend }) => inputs.extend([map.as_path(), legend.as_path()]),
        Some(Truth::TagLab { project, .. }) => inputs.push(project),
        None => {}
    }
    crate::util::paths::check_folder_output("--out", &cfg.out, &inputs)?;
    check_out_holds_only_an_import(&cfg.out)?;
    let images_meta =
        std::fs::metadata(&cfg.images).map_err(|e| Error::io("read", &cfg.images, e))?;
    if !images_meta.is_dir() {
        return Err(Error::config(
            "--images",
            cfg.images.display(),
            "is not a folder",
        ));
    }

    let mut warnings = Vec::new();
    let mut ortho = GeoTiff::open_mosaic(&cfg.ortho)?;
    let info = ortho.info().clone();
    let crs = info
        .crs()
        .map_err(|e| Error::format(&cfg.ortho, e.to_string()))?;
    let g = info.geotransform;
    if g[2] != 0.0 || g[4] != 0.0 || g[1] <= 0.0 || g[5] >= 0.0 {
        return Err(Error::format(
            &cfg.ortho,
            format!(
                "geotransform {g:?} is not north-up; warp it first: gdalwarp -r bilinear {} north-up.tif",
                cfg.ortho.display()
            ),
        ));
    }

    let (poses, mut skipped, frame_note) = read_poses(cfg, crs, &info)?;
    warnings.extend(frame_note);
    let index = ImageIndex::new(&cfg.images)?;
    let files = match_images(cfg, &index, &poses)?;

    let mut dem = match &cfg.floor {
        Floor::Dem(p) => {
            let d = GeoTiff::open(p)?;
            check_same_crs(p, &d.info().crs, &cfg.ortho, &info.crs)?;
            Some(d)
        }
        Floor::Altitude(_) => None,
    };
    let mut prints: Vec<Footprint> = Vec::with_capacity(poses.len());
    for (pose, file) in poses.iter().zip(&files) {
        let k = match &pose.intrinsics {
            Some(k) => k.clone(),
            None => jpeg_intrinsics(&cfg.images.join(file))?,
        };
        let f = match (&mut dem, &cfg.floor) {
            (Some(d), _) => {
                let mut h = |x: f64, y: f64| d.height_at(x, y);
                footprint(
                    &pose.label,
                    pose.centre,
                    &pose.rotation,
                    &k,
                    Seafloor::Dem(&mut h),
                )
            }
            (None, Floor::Altitude(a)) => footprint(
                &pose.label,
                pose.centre,
                &pose.rotation,
                &k,
                Seafloor::Altitude(*a),
            ),
            (None, Floor::Dem(_)) => unreachable!("a DEM is opened above"),
        }
        .map_err(in_file(&cfg.cameras))?;
        prints.push(f);
    }
    laps.lap("cameras and footprints");
    let mut sides: Vec<f64> = prints.iter().map(|f| f.side_m).collect();
    sides.sort_by(f64::total_cmp);
    let median = if sides.len() % 2 == 1 {
        sides[sides.len() / 2]
    } else {
        (sides[sides.len() / 2 - 1] + sides[sides.len() / 2]) / 2.0
    };

    let truth = match &cfg.truth {
        None => None,
        Some(t) => Some(read_truth(cfg, t, &info)?),
    };
    if let Some(t) = &truth {
        warnings.extend(t.warnings.iter().cloned());
    }
    let extent = match &truth {
        None => Extent {
            west: g[0],
            north: g[3],
            width: info.width as f64 * g[1],
            height: info.height as f64 * -g[5],
        },
        Some(t) => t.labelled_extent()?,
    };

    let cell_m = cfg.cell_m.unwrap_or(median / FOOTPRINT_CELLS);
    if !(cell_m.is_finite() && cell_m > 0.0) {
        return Err(Error::format(
            &cfg.cameras,
            format!("the median footprint is {median} m, which makes no cell"),
        ));
    }
    let ratio = median / cell_m;
    if cfg.cell_m.is_some() && (ratio / FOOTPRINT_CELLS - 1.0).abs() > RATIO_TOLERANCE {
        warnings.push(format!(
            "--cell-m {}: the median footprint ({median:.3} m) is {ratio:.2} cells, not {FOOTPRINT_CELLS}; an image's 3 × 3 sub-blocks then do not match the 8 neighbouring cells",
            crate::error::compact_number(cell_m.to_string())
        ));
    }
    // Within a millionth of a cell of a whole number of cells, the extent is that number.
    let count = |m: f64| (m / cell_m - 1e-6).ceil().max(1.0);
    let (cols, rows) = (count(extent.width), count(extent.height));
    if cols > MAX_GRID_SIDE as f64 || rows > MAX_GRID_SIDE as f64 {
        return Err(Error::config(
            "--cell-m",
            cell_m,
            format!(
                "makes a grid of {cols} × {rows} cells over {:.1} × {:.1} m; a side may have at most {MAX_GRID_SIDE}",
                extent.width, extent.height
            ),
        ));
    }
    let grid = Grid {
        rows: rows as usize,
        cols: cols as usize,
        cell_m,
    };
    let (span_x, span_y) = (grid.cols as f64 * cell_m, grid.rows as f64 * cell_m);
    let offset = (extent.west, extent.north - span_y);

    let mut csv = format!("{CAMERAS_HEADER}\n");
    let mut placed = 0usize;
    let mut outside = Vec::new();
    for ((pose, file), f) in poses.iter().zip(&files).zip(&prints) {
        let (x, y) = (f.ground.x - offset.0, f.ground.y - offset.1);
        if !((0.0..=span_x).contains(&x) && (0.0..=span_y).contains(&y)) {
            outside.push(pose.label.clone());
            continue;
        }
        placed += 1;
        let _ = writeln!(
            csv,
            "{file},{},{},{},{}",
            num(x),
            num(y),
            num(f.side_m),
            num(written_heading(f.heading_deg))
        );
    }
    if placed == 0 {
        return Err(Error::format(
            &cfg.cameras,
            format!(
                "none of its {} placed cameras has its ground point inside the grid ({:.1} × {:.1} m from ({:.3}, {:.3}) in {})",
                poses.len(),
                span_x,
                span_y,
                offset.0,
                offset.1,
                cfg.ortho.display()
            ),
        ));
    }
    let mut skipped_out: Vec<(String, Vec<String>)> = std::mem::take(&mut skipped)
        .into_iter()
        .map(|(r, v)| (r.describe().to_string(), v))
        .collect();
    if !outside.is_empty() {
        skipped_out.push(("ground point outside the grid".into(), outside));
    }

    let crs_text = crs_text(&info);
    let (labels, classes) = match &truth {
        None => (None, Vec::new()),
        Some(t) => {
            let (w, h, px) = t.resample(&grid, offset, &mut warnings)?;
            let mut counts = [0u64; 256];
            px.iter().for_each(|&v| counts[v as usize] += 1);
            let roles = roles(cfg, t)?;
            let classes: Vec<ClassSummary> = t
                .classes
                .iter()
                .zip(roles)
                .map(|(c, role)| ClassSummary {
                    display: c.display.clone(),
                    slug: c.slug.clone(),
                    value: c.value,
                    role,
                    pixels: if c.value == 0 {
                        0
                    } else {
                        counts[c.value as usize]
                    },
                })
                .collect();
            for c in classes
                .iter()
                .filter(|c| c.role == Role::Species && c.pixels == 0)
            {
                warnings.push(format!(
                    "species {} has no pixel inside the grid of {}",
                    c.slug,
                    t.file.display()
                ));
            }
            (Some((w, h, px)), classes)
        }
    };
    let substrate = substrate_values(cfg, truth.as_ref())?;
    laps.lap("ground truth");
    let thumb = thumbnail(&mut ortho, &info, offset, span_x, span_y)?;
    laps.lap("thumbnail");
    let name = site_name(&cfg.out);
    let toml = site_toml(
        cfg,
        &name,
        &grid,
        &crs_text,
        offset,
        truth.is_some().then_some((&classes[..], &substrate[..])),
    );
    let labels_px = labels.as_ref().map(|(w, h, _)| (*w, *h));
    Ok(Plan {
        toml,
        cameras_csv: csv,
        labels,
        thumb,
        summary: ImportSummary {
            out: cfg.out.clone(),
            placed,
            skipped: skipped_out,
            grid,
            default_cell: cfg.cell_m.is_none(),
            median_footprint_m: median,
            crs: crs_text,
            offset,
            labels_px,
            classes,
            warnings,
            phases: Vec::new(),
        },
    })
}

fn check_settings(cfg: &MetashapeImport) -> Result<()> {
    if let Floor::Altitude(a) = cfg.floor {
        if !(a.is_finite() && a > 0.0) {
            return Err(Error::config(
                "--altitude-m",
                a,
                "must be a finite number > 0",
            ));
        }
    }
    if let Some(c) = cfg.cell_m {
        if !(c.is_finite() && c > 0.0) {
            return Err(Error::config("--cell-m", c, "must be a finite number > 0"));
        }
    }
    if cfg.truth.is_none() && (cfg.species.is_some() || !cfg.substrate.is_empty()) {
        let flag = if cfg.species.is_some() {
            "--species"
        } else {
            "--substrate"
        };
        return Err(Error::config(
            flag,
            cfg.species.as_deref().unwrap_or(&cfg.substrate).join(","),
            "names ground-truth classes; give --labels with --legend, or --taglab",
        ));
    }
    if cfg.species.as_ref().is_some_and(Vec::is_empty) {
        return Err(Error::config("--species", "", "names no species"));
    }
    Ok(())
}

/// Refuses an existing `--out` that holds anything an import does not write.
fn check_out_holds_only_an_import(out: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    let mut foreign: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !OUTPUT_FILES.contains(&n.as_str()))
        .collect();
    foreign.sort();
    match foreign.first() {
        None => Ok(()),
        Some(first) => Err(Error::config(
            "--out",
            out.display(),
            format!(
                "holds {first}, which import does not write; import replaces the folder whole, so name a new folder or one an import wrote"
            ),
        )),
    }
}

/// An error of a reader that names an element but not its file, named by `path`.
fn in_file(path: &Path) -> impl Fn(Error) -> Error + '_ {
    move |e| match e {
        Error::Input { what, why } => Error::format(path, format!("{what}: {why}")),
        e @ (Error::Format { .. } | Error::Io { .. }) => e,
        other => Error::format(path, other.to_string()),
    }
}

/// A number for `cameras.csv`: to the micrometre, without a negative zero.
fn num(v: f64) -> String {
    let r = (v * 1e6).round() / 1e6 + 0.0;
    format!("{r}")
}

/// The orthomosaic's CRS as `[georef] crs` writes it.
fn crs_text(info: &RasterInfo) -> String {
    match &info.crs {
        RasterCrs::Projected { epsg } | RasterCrs::Geographic { epsg } => format!("EPSG:{epsg}"),
        RasterCrs::UserDefined { citation, .. } => {
            let name = if citation.trim().is_empty() {
                "unnamed"
            } else {
                citation.trim()
            };
            format!("LOCAL_CS[\"{}\",UNIT[\"metre\",1]]", name.replace('"', "'"))
        }
    }
}

/// The site's name: its folder's, where that is a valid name.
fn site_name(out: &Path) -> String {
    let real = crate::util::paths::resolve(out);
    let n = real
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if check_name(Path::new(SITE_TOML), "name", &n).is_ok() {
        n
    } else {
        "site".into()
    }
}

/// The cameras in the orthomosaic's CRS, those left out by reason, and a note on the frame
/// where the file names none.
fn read_poses(cfg: &MetashapeImport, crs: Crs, ortho: &RasterInfo) -> Result<Poses> {
    let path = &cfg.cameras;
    check_regular_file(path, "camera file", metashape::MAX_XML_BYTES)?;
    let mut head = [0u8; 512];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(|e| Error::io("read", path, e))?;
    let text = String::from_utf8_lossy(&head[..n]);
    let xml = text
        .trim_start_matches('\u{feff}')
        .trim_start()
        .starts_with('<');
    if xml {
        if let Some(a) = cfg.angles {
            return Err(Error::config(
                "--angles",
                a.name(),
                format!(
                    "applies to an Export Reference CSV, and {} is a camera XML",
                    path.display()
                ),
            ));
        }
        let set = metashape::read_cameras(path)?;
        let (frame, note) = match set.frame {
            WorldFrame::Unknown => infer_frame(path, &set.cameras),
            ref f => (f.clone(), None),
        };
        let mut poses = Vec::with_capacity(set.cameras.len());
        for cam in &set.cameras {
            let (centre, rotation) = cam.in_crs(&frame, crs).map_err(in_file(path))?;
            poses.push(Pose {
                label: cam.label.clone(),
                centre,
                rotation,
                intrinsics: Some(cam.intrinsics.clone()),
            });
        }
        if poses.is_empty() {
            return Err(Error::format(
                path,
                format!("places no camera ({} left out)", set.skipped_count()),
            ));
        }
        return Ok((poses, set.skipped, note));
    }
    let angles = cfg.angles.ok_or_else(|| {
        Error::format(
            path,
            "is an Export Reference CSV: give --angles ypr or --angles opk, as the export chose",
        )
    })?;
    let set = reference::read_reference(path, angles)?;
    if let Some(code) = set.crs_wkt.as_deref().and_then(metashape::outer_epsg) {
        if ortho.crs.epsg() != Some(code) {
            let theirs = ortho
                .crs
                .epsg()
                .map_or("a user-defined CRS".to_string(), |c| format!("EPSG:{c}"));
            return Err(Error::format(
                path,
                format!(
                    "CoordinateSystem is EPSG:{code}, the orthomosaic {} is in {theirs}; export the reference in the orthomosaic's CRS",
                    cfg.ortho.display()
                ),
            ));
        }
    }
    let poses: Vec<Pose> = set
        .cameras
        .into_iter()
        .map(|c| Pose {
            label: c.label,
            centre: c.position,
            rotation: c.rotation,
            intrinsics: None,
        })
        .collect();
    if poses.is_empty() {
        return Err(Error::format(path, "places no camera"));
    }
    Ok((poses, set.skipped, None))
}

/// The world frame of an export without a `<reference>`: ECEF where every camera lies
/// within 100 km of the Earth's surface (a geo-referenced component), else the chunk's own
/// metric frame.
fn infer_frame(path: &Path, cams: &[metashape::Camera]) -> (WorldFrame, Option<String>) {
    let near_earth = !cams.is_empty()
        && cams.iter().all(|c| {
            let r = c.centre.length();
            (6_256_000.0..6_478_000.0).contains(&r)
        });
    if near_earth {
        (
            WorldFrame::Ecef,
            Some(format!(
                "{}: no <reference> CRS; the cameras lie at the Earth's radius, so their frame is taken as geocentric (ECEF, WGS 84)",
                path.display()
            )),
        )
    } else {
        (
            WorldFrame::Local,
            Some(format!(
                "{}: no <reference> CRS; the cameras' frame is taken as the orthomosaic's local metric one",
                path.display()
            )),
        )
    }
}

fn check_same_crs(path: &Path, theirs: &RasterCrs, ortho: &Path, ours: &RasterCrs) -> Result<()> {
    let same = match (theirs.epsg(), ours.epsg()) {
        (Some(a), Some(b)) => a == b,
        (None, None) => true,
        _ => false,
    };
    if same {
        return Ok(());
    }
    let name = |c: &RasterCrs| {
        c.epsg()
            .map_or("a user-defined CRS".into(), |e| format!("EPSG:{e}"))
    };
    let warp = ours
        .epsg()
        .map(|e| {
            format!(
                "; warp it: gdalwarp -t_srs EPSG:{e} {} dem-warped.tif",
                path.display()
            )
        })
        .unwrap_or_default();
    Err(Error::format(
        path,
        format!(
            "is in {}, the orthomosaic {} in {}{warp}",
            name(theirs),
            ortho.display(),
            name(ours)
        ),
    ))
}

/// The images of `--images` (as `embed` lists them, so the store's names are
/// `cameras.csv`'s), by file name and by stem.
struct ImageIndex {
    dir: PathBuf,
    files: Vec<String>,
    by_name: HashMap<String, usize>,
    by_stem: HashMap<String, Vec<usize>>,
}

impl ImageIndex {
    fn new(dir: &Path) -> Result<ImageIndex> {
        let files: Vec<String> = list_images(dir)?.into_iter().map(|e| e.name).collect();
        let mut by_name = HashMap::new();
        let mut by_stem: HashMap<String, Vec<usize>> = HashMap::new();
        for (i, f) in files.iter().enumerate() {
            by_name.insert(f.clone(), i);
            if let Some((stem, _)) = f.rsplit_once('.') {
                by_stem.entry(stem.to_string()).or_default().push(i);
            }
        }
        Ok(ImageIndex {
            dir: dir.to_path_buf(),
            files,
            by_name,
            by_stem,
        })
    }

    /// The file a camera label names: its file name (a label may be a full path), else,
    /// for a label without an extension, the file of that stem. `Err` lists an ambiguous
    /// match.
    fn find(&self, label: &str) -> std::result::Result<Option<usize>, Vec<&str>> {
        let base = label.rsplit(['/', '\\']).next().unwrap_or(label);
        if let Some(&i) = self.by_name.get(base) {
            return Ok(Some(i));
        }
        match self.by_stem.get(base).map(Vec::as_slice) {
            None | Some([]) => Ok(None),
            Some([one]) => Ok(Some(*one)),
            Some(many) => Err(many.iter().map(|&i| self.files[i].as_str()).collect()),
        }
    }
}

/// Each pose's image file (relative to `--images`); refuses missing, ambiguous and shared
/// files and names that `cameras.csv` cannot hold.
fn match_images(cfg: &MetashapeImport, index: &ImageIndex, poses: &[Pose]) -> Result<Vec<String>> {
    let mut out = Vec::with_capacity(poses.len());
    let mut missing = Vec::new();
    let mut owner: HashMap<usize, &str> = HashMap::new();
    for p in poses {
        match index.find(&p.label) {
            Ok(Some(i)) => {
                if let Some(prev) = owner.insert(i, &p.label) {
                    return Err(Error::format(
                        &cfg.cameras,
                        format!(
                            "cameras {prev:?} and {:?} both name the image {}",
                            p.label, index.files[i]
                        ),
                    ));
                }
                let f = &index.files[i];
                if f.contains(',') || f.chars().any(char::is_control) {
                    return Err(Error::format(
                        index.dir.join(f),
                        "an image name holds a comma or a control character, which cameras.csv cannot hold; rename it",
                    ));
                }
                out.push(f.clone());
            }
            Ok(None) => missing.push(p.label.as_str()),
            Err(many) => {
                return Err(Error::format(
                    &cfg.cameras,
                    format!(
                        "camera {:?} matches {} files of {}: {}; the match is ambiguous",
                        p.label,
                        many.len(),
                        cfg.images.display(),
                        many.join(", ")
                    ),
                ))
            }
        }
    }
    if !missing.is_empty() {
        let more = if missing.len() > 5 { ", …" } else { "" };
        return Err(Error::format(
            &cfg.images,
            format!(
                "{} of {} cameras of {} have no image here: {}{more}",
                missing.len(),
                poses.len(),
                cfg.cameras.display(),
                missing[..missing.len().min(5)].join(", ")
            ),
        ));
    }
    Ok(out)
}

/// A class of the ground truth's source.
#[derive(Debug, Clone)]
struct Class {
    display: String,
    slug: String,
    /// Label value; 0 for a background class.
    value: u8,
}

/// The ground truth as read: a value raster aligned with the orthomosaic.
struct SourceTruth {
    file: PathBuf,
    classes: Vec<Class>,
    width: usize,
    height: usize,
    values: Vec<u8>,
    /// The raster's geotransform (north-up).
    gt: [f64; 6],
    warnings: Vec<String>,
}

impl SourceTruth {
    /// The bounding box of the pixels that carry a class.
    fn labelled_extent(&self) -> Result<Extent> {
        let (mut c0, mut c1, mut r0, mut r1) = (usize::MAX, 0, usize::MAX, 0);
        for (r, row) in self.values.chunks_exact(self.width).enumerate() {
            let Some(first) = row.iter().position(|&v| v != 0) else {
                continue;
            };
            let last = row.iter().rposition(|&v| v != 0).expect("one is nonzero");
            c0 = c0.min(first);
            c1 = c1.max(last + 1);
            r0 = r0.min(r);
            r1 = r + 1;
        }
        if c0 == usize::MAX {
            return Err(Error::format(&self.file, "no pixel carries a class"));
        }
        let g = &self.gt;
        Ok(Extent {
            west: g[0] + c0 as f64 * g[1],
            north: g[3] + r0 as f64 * g[5],
            width: (c1 - c0) as f64 * g[1],
            height: (r1 - r0) as f64 * -g[5],
        })
    }

    /// The label raster over the grid: at the source's resolution (or the cell's, if
    /// coarser), each pixel the source pixel under its centre, 0 outside the source.
    fn resample(
        &self,
        grid: &Grid,
        offset: (f64, f64),
        warnings: &mut Vec<String>,
    ) -> Result<(usize, usize, Vec<u8>)> {
        let g = &self.gt;
        let (span_x, span_y) = (
            grid.cols as f64 * grid.cell_m,
            grid.rows as f64 * grid.cell_m,
        );
        let px = g[1].min(grid.cell_m);
        let py = (-g[5]).min(grid.cell_m);
        let mut w = ((span_x / px).round() as usize).max(grid.cols);
        let mut h = ((span_y / py).round() as usize).max(grid.rows);
        let side = MAX_IMAGE_SIDE as usize;
        if w > side || h > side {
            let f = w.max(h) as f64 / side as f64;
            let (w0, h0) = (w, h);
            w = ((w as f64 / f).floor() as usize).clamp(grid.cols, side);
            h = ((h as f64 / f).floor() as usize).clamp(grid.rows, side);
            warnings.push(format!(
                "{}: the label raster over the grid would be {w0} × {h0} px; written at {w} × {h}, the most a site reads",
                self.file.display()
            ));
        }
        let north = offset.1 + span_y;
        let cols: Vec<Option<usize>> = (0..w)
            .map(|i| {
                let x = offset.0 + (i as f64 + 0.5) * span_x / w as f64;
                let c = ((x - g[0]) / g[1]).floor();
                (c >= 0.0 && c < self.width as f64).then_some(c as usize)
            })
            .collect();
        let mut out = vec![0u8; w * h];
        for (j, line) in out.chunks_exact_mut(w).enumerate() {
            let y = north - (j as f64 + 0.5) * span_y / h as f64;
            let r = ((y - g[3]) / g[5]).floor();
            if !(r >= 0.0 && r < self.height as f64) {
                continue;
            }
            let src = &self.values[r as usize * self.width..(r as usize + 1) * self.width];
            for (o, c) in line.iter_mut().zip(&cols) {
                if let Some(c) = c {
                    *o = src[*c];
                }
            }
        }
        Ok((w, h, out))
    }
}

/// Names the classes of a source (in order), giving values 1..=N to all but backgrounds.
fn classes(file: &Path, names: &[String]) -> Result<Vec<Class>> {
    let slugged = slugs(names).map_err(in_file(file))?;
    let mut out = Vec::with_capacity(names.len());
    let mut next = 1usize;
    for (display, slug) in names.iter().zip(slugged) {
        let value = if BACKGROUND_NAMES.contains(&slug.as_str()) {
            0
        } else {
            if next > 255 {
                return Err(Error::format(
                    file,
                    format!(
                        "has over 255 classes; an 8-bit label raster holds 255 (class {display:?})"
                    ),
                ));
            }
            next += 1;
            (next - 1) as u8
        };
        out.push(Class {
            display: display.clone(),
            slug,
            value,
        });
    }
    Ok(out)
}

/// Whether a `w` × `h` label raster lines up with the orthomosaic: the same size or an
/// integer factor of it, the same on both axes.
fn check_aligned(file: &Path, (w, h): (u32, u32), ortho: &RasterInfo, what: &str) -> Result<()> {
    let (ow, oh) = (ortho.width, ortho.height);
    let coarser = ow % w == 0 && oh % h == 0 && ow / w == oh / h;
    let finer = w % ow == 0 && h % oh == 0 && w / ow == h / oh;
    if coarser || finer {
        return Ok(());
    }
    Err(Error::format(
        file,
        format!(
            "{what} is {w} × {h} px and the orthomosaic {ow} × {oh}: it lies outside the orthomosaic or off its pixels (want the same size, or an integer factor of it)"
        ),
    ))
}

/// The source raster's geotransform: the orthomosaic's extent in `w` × `h` pixels.
fn scaled_gt(ortho: &RasterInfo, w: usize, h: usize) -> [f64; 6] {
    let g = ortho.geotransform;
    [
        g[0],
        g[1] * ortho.width as f64 / w as f64,
        0.0,
        g[3],
        0.0,
        g[5] * ortho.height as f64 / h as f64,
    ]
}

fn read_truth(cfg: &MetashapeImport, truth: &Truth, ortho: &RasterInfo) -> Result<SourceTruth> {
    match truth {
        Truth::Legend { map, legend } => read_legend_map(map, legend, ortho),
        Truth::TagLab { project, map } => read_taglab(cfg, project, map.as_deref(), ortho),
    }
}

fn read_legend_map(map: &Path, legend_path: &Path, ortho: &RasterInfo) -> Result<SourceTruth> {
    let legend = read_legend(legend_path)?;
    let names: Vec<String> = legend.iter().map(|e| e.class.clone()).collect();
    let classes = classes(legend_path, &names)?;
    check_regular_file(map, "label map", MAX_RASTER_FILE_BYTES)?;
    let mut reader = image::ImageReader::open(map)
        .map_err(|e| Error::io("open", map, e))?
        .with_guessed_format()
        .map_err(|e| Error::io("read", map, e))?;
    reader.limits(decoder_limits());
    let img = reader
        .decode()
        .map_err(|e| Error::format(map, format!("cannot decode the label map: {e}")))?;
    let (w, h) = (img.width(), img.height());
    check_aligned(map, (w, h), ortho, "the label map")?;
    let mut lut: HashMap<[u8; 3], usize> = HashMap::new();
    for (i, e) in legend.iter().enumerate() {
        lut.insert(e.rgb, i);
    }
    let mut per_class = vec![0u64; legend.len()];
    let mut stray: HashMap<[u8; 3], u64> = HashMap::new();
    let mut values = vec![0u8; w as usize * h as usize];
    let mut put = |i: usize, rgba: [u8; 4]| {
        if rgba[3] == 0 {
            return;
        }
        let rgb = [rgba[0], rgba[1], rgba[2]];
        match lut.get(&rgb) {
            Some(&k) => {
                per_class[k] += 1;
                values[i] = classes[k].value;
            }
            None => *stray.entry(rgb).or_default() += 1,
        }
    };
    match &img {
        image::DynamicImage::ImageRgb8(b) => {
            for (i, p) in b.pixels().enumerate() {
                put(i, [p[0], p[1], p[2], 255]);
            }
        }
        image::DynamicImage::ImageRgba8(b) => {
            for (i, p) in b.pixels().enumerate() {
                put(i, p.0);
            }
        }
        other => {
            for (i, p) in other.to_rgba8().pixels().enumerate() {
                put(i, p.0);
            }
        }
    }
    drop(img);
    if let Some(k) = per_class.iter().position(|&n| n == 0) {
        return Err(Error::format(
            legend_path,
            format!(
                "line {}: the colour {:?} of class {:?} is absent from {}",
                k + 2,
                legend[k].rgb,
                legend[k].class,
                map.display()
            ),
        ));
    }
    let mut warnings = Vec::new();
    if !stray.is_empty() {
        let mut s: Vec<([u8; 3], u64)> = stray.into_iter().collect();
        s.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let total: u64 = s.iter().map(|c| c.1).sum();
        let mut listed: Vec<String> = s
            .iter()
            .take(5)
            .map(|(c, n)| format!("{c:?} ({n} px)"))
            .collect();
        if s.len() > 5 {
            listed.push(format!("… {} colours in all", s.len()));
        }
        warnings.push(format!(
            "{}: {total} pixels carry colours absent from {}, left unlabelled: {}",
            map.display(),
            legend_path.display(),
            listed.join(", ")
        ));
    }
    Ok(SourceTruth {
        file: map.to_path_buf(),
        classes,
        width: w as usize,
        height: h as usize,
        gt: scaled_gt(ortho, w as usize, h as usize),
        values,
        warnings,
    })
}

fn read_taglab(
    cfg: &MetashapeImport,
    path: &Path,
    pick: Option<&str>,
    ortho: &RasterInfo,
) -> Result<SourceTruth> {
    let project = taglab::read_project(path)?;
    let map = project.map(path, pick)?;
    let (mw, mh) = map.size.unwrap_or((ortho.width, ortho.height));
    check_aligned(path, (mw, mh), ortho, &format!("map {:?}", map.id))?;
    for r in &map.regions {
        let far = r.outer.iter().find(|p| {
            !(p[0] >= -0.5 - 1e-6
                && p[1] >= -0.5 - 1e-6
                && p[0] <= mw as f64 - 0.5 + 1e-6
                && p[1] <= mh as f64 - 0.5 + 1e-6)
        });
        if let Some(p) = far {
            return Err(Error::format(
                path,
                format!(
                    "map {:?}: region {} lies outside the orthomosaic {} ({mw} × {mh} px) at ({}, {})",
                    map.id,
                    r.id,
                    cfg.ortho.display(),
                    p[0],
                    p[1]
                ),
            ));
        }
    }
    let labels: Vec<&taglab::Label> = project
        .labels
        .iter()
        .filter(|l| l.key != EMPTY_CLASS)
        .collect();
    let names: Vec<String> = labels
        .iter()
        .map(|l| {
            if l.name.trim().is_empty() {
                l.key.clone()
            } else {
                l.name.clone()
            }
        })
        .collect();
    let classes = classes(path, &names)?;
    let keys: Vec<String> = labels.iter().map(|l| l.key.clone()).collect();
    // Rasterized at the map's resolution, or coarser to stay within a site's raster side.
    let k = (mw.max(mh) as f64 / MAX_IMAGE_SIDE as f64).ceil().max(1.0);
    let (w, h) = (
        ((mw as f64 / k).round() as u32).max(1),
        ((mh as f64 / k).round() as u32).max(1),
    );
    let mut lut = vec![0u8; keys.len() + 1];
    for (i, c) in classes.iter().enumerate() {
        lut[i + 1] = c.value;
    }
    let mut values = vec![0u8; w as usize * h as usize];
    taglab::rasterize(path, map, &keys, (w, h), BAND_ROWS, &mut |row0, band| {
        let at = row0 as usize * w as usize;
        for (o, &v) in values[at..at + band.len()].iter_mut().zip(band) {
            *o = lut[v as usize];
        }
        Ok(())
    })?;
    let mut warnings = Vec::new();
    if k > 1.0 {
        warnings.push(format!(
            "{}: map {:?} is {mw} × {mh} px; rasterized at {w} × {h}, the most a site reads",
            path.display(),
            map.id
        ));
    }
    Ok(SourceTruth {
        file: path.to_path_buf(),
        classes,
        width: w as usize,
        height: h as usize,
        gt: scaled_gt(ortho, w as usize, h as usize),
        values,
        warnings,
    })
}

/// The class a `--species` or `--substrate` name means: by slug, which also matches the
/// display name.
fn find_class<'a>(flag: &str, name: &str, t: &'a SourceTruth) -> Result<&'a Class> {
    let want = slug(name).map_err(|e| Error::config(flag, name, e.to_string()))?;
    t.classes
        .iter()
        .find(|c| c.slug == want && c.value != 0)
        .ok_or_else(|| {
            let list: Vec<&str> = t
                .classes
                .iter()
                .filter(|c| c.value != 0)
                .map(|c| c.slug.as_str())
                .collect();
            Error::config(
                flag,
                name,
                format!(
                    "is not a class of {} (its classes: {})",
                    t.file.display(),
                    list.join(", ")
                ),
            )
        })
}

/// Each class's role, in the source's order.
fn roles(cfg: &MetashapeImport, t: &SourceTruth) -> Result<Vec<Role>> {
    let mut hard = Vec::new();
    for s in &cfg.substrate {
        hard.push(find_class("--substrate", s, t)?.slug.clone());
    }
    let species: Vec<String> = match &cfg.species {
        Some(list) => list
            .iter()
            .map(|s| find_class("--species", s, t).map(|c| c.slug.clone()))
            .collect::<Result<_>>()?,
        None => t
            .classes
            .iter()
            .filter(|c| c.value != 0 && !hard.contains(&c.slug))
            .map(|c| c.slug.clone())
            .collect(),
    };
    if species.is_empty() {
        return Err(Error::format(
            &t.file,
            "leaves no species: every class is background or substrate; name them with --species",
        ));
    }
    Ok(t.classes
        .iter()
        .map(|c| {
            if c.value == 0 {
                Role::Background
            } else if species.contains(&c.slug) {
                Role::Species
            } else {
                Role::Habitat
            }
        })
        .collect())
}

/// The hard-substrate label values.
fn substrate_values(cfg: &MetashapeImport, t: Option<&SourceTruth>) -> Result<Vec<u8>> {
    let Some(t) = t else {
        return Ok(Vec::new());
    };
    let mut v: Vec<u8> = cfg
        .substrate
        .iter()
        .map(|s| find_class("--substrate", s, t).map(|c| c.value))
        .collect::<Result<_>>()?;
    v.sort_unstable();
    v.dedup();
    Ok(v)
}

/// `ortho_thumb.png`'s pixels: the orthomosaic over the grid, north-up, RGB.
fn thumbnail(
    ortho: &mut GeoTiff,
    info: &RasterInfo,
    offset: (f64, f64),
    span_x: f64,
    span_y: f64,
) -> Result<(u32, u32, Vec<u8>)> {
    let target = RenderSpec::DEFAULT_THUMB_PX as f64;
    let g = info.geotransform;
    let (ortho_w, ortho_h) = (info.width as f64 * g[1], info.height as f64 * -g[5]);
    // Overview pixels of about the thumbnail's size over the grid.
    let need = target * ortho_w.max(ortho_h) / span_x.max(span_y);
    let side = (need.ceil() as u32).clamp(1, MAX_THUMB_OVERVIEW);
    let ov = ortho.overview(side)?;
    // The grid's extent in orthomosaic pixels sets the thumbnail's size.
    let grid_px = (span_x / g[1]).max(span_y / -g[5]);
    let long = target.min(grid_px.ceil()).max(1.0);
    let (tw, th) = if span_x >= span_y {
        (long, (long * span_y / span_x).round().max(1.0))
    } else {
        ((long * span_x / span_y).round().max(1.0), long)
    };
    let (tw, th) = (tw as u32, th as u32);
    let bands = ov.bands as usize;
    let rgb_bands: [usize; 3] = if bands >= 3 { [0, 1, 2] } else { [0, 0, 0] };
    let max = ov
        .values
        .chunks_exact(bands)
        .flat_map(|p| rgb_bands.map(|b| p[b]))
        .filter(|v| v.is_finite())
        .fold(0f32, f32::max);
    let scale = if max > 255.0 { 255.0 / max } else { 1.0 };
    let north = offset.1 + span_y;
    let mut out = vec![0u8; tw as usize * th as usize * 3];
    for j in 0..th as usize {
        let y = north - (j as f64 + 0.5) * span_y / th as f64;
        let r = ((g[3] - y) / -g[5] / info.height as f64 * ov.height as f64).floor();
        if !(r >= 0.0 && r < ov.height as f64) {
            continue;
        }
        for i in 0..tw as usize {
            let x = offset.0 + (i as f64 + 0.5) * span_x / tw as f64;
            let c = ((x - g[0]) / g[1] / info.width as f64 * ov.width as f64).floor();
            if !(c >= 0.0 && c < ov.width as f64) {
                continue;
            }
            let at = (r as usize * ov.width as usize + c as usize) * bands;
            let o = (j * tw as usize + i) * 3;
            for (k, &b) in rgb_bands.iter().enumerate() {
                let v = ov.values[at + b];
                out[o + k] = if v.is_finite() {
                    (v * scale).round().clamp(0.0, 255.0) as u8
                } else {
                    0
                };
            }
        }
    }
    Ok((tw, th, out))
}

/// A TOML basic string.
fn toml_str(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04X}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn site_toml(
    cfg: &MetashapeImport,
    name: &str,
    grid: &Grid,
    crs: &str,
    offset: (f64, f64),
    truth: Option<(&[ClassSummary], &[u8])>,
) -> String {
    let mut t = String::new();
    let made_by: String = cfg
        .made_by
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    let _ = writeln!(t, "# made by: {made_by}");
    let _ = writeln!(t, "name = {}\n", toml_str(name));
    let _ = writeln!(
        t,
        "[grid]\norigin = [0.0, 0.0]\ncell_size = {:?}\ncols = {}\nrows = {}\n",
        grid.cell_m, grid.cols, grid.rows
    );
    let images = crate::util::paths::resolve(&cfg.images);
    let _ = writeln!(
        t,
        "[images]\ncameras = \"{CAMERAS_CSV}\"\ndir = {}\nthumbnail = \"{THUMB_PNG}\"\n",
        toml_str(&images.to_string_lossy())
    );
    let _ = writeln!(
        t,
        "[georef]\ncrs = {}\noffset = [{:?}, {:?}]",
        toml_str(crs),
        offset.0,
        offset.1
    );
    let Some((classes, hard)) = truth else {
        return t;
    };
    let _ = writeln!(t, "\n[ground_truth]\nlabels = \"{LABELS_PNG}\"");
    let _ = writeln!(
        t,
        "# Label values 1..=N follow the source's class order; 0 is unlabelled or background."
    );
    let section = |t: &mut String, title: &str, role: Role| {
        let _ = writeln!(t, "\n[ground_truth.{title}]");
        for c in classes.iter().filter(|c| c.role == role) {
            let _ = writeln!(t, "{} = {}", c.slug, c.value);
        }
    };
    section(&mut t, "species", Role::Species);
    if classes.iter().any(|c| c.role == Role::Habitat) {
        section(&mut t, "habitats", Role::Habitat);
    }
    if !hard.is_empty() {
        let list: Vec<String> = hard.iter().map(u8::to_string).collect();
        let _ = writeln!(
            t,
            "\n[ground_truth.substrate]\nhard = [{}]",
            list.join(", ")
        );
    }
    let _ = writeln!(t, "\n[ground_truth.display]");
    for c in classes.iter().filter(|c| c.role != Role::Background) {
        let _ = writeln!(t, "{} = {}", c.slug, toml_str(&c.display));
    }
    t
}

fn png(path: &Path, pixels: &[u8], w: u32, h: u32, colour: image::ExtendedColorType) -> Result<()> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(pixels, w, h, colour)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, &bytes)
}

fn write_site(cfg: &MetashapeImport, plan: &Plan, notice: &mut dyn FnMut(String)) -> Result<()> {
    let staged = StagedFolder::begin(&cfg.out, notice)?;
    let dir = staged.path();
    let (tw, th, thumb) = &plan.thumb;
    png(
        &dir.join(THUMB_PNG),
        thumb,
        *tw,
        *th,
        image::ExtendedColorType::Rgb8,
    )?;
    if let Some((w, h, px)) = &plan.labels {
        png(
            &dir.join(LABELS_PNG),
            px,
            *w as u32,
            *h as u32,
            image::ExtendedColorType::L8,
        )?;
    }
    write_atomic(&dir.join(CAMERAS_CSV), plan.cameras_csv.as_bytes())?;
    write_atomic(&dir.join(SITE_TOML), plan.toml.as_bytes())?;
    staged.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_strings_escape_quotes_backslashes_and_controls() {
        assert_eq!(toml_str("a\"b\\c\nd"), "\"a\\\"b\\\\c\\u000Ad\"");
        let v: toml::Value =
            toml::from_str(&format!("k = {}", toml_str("Sea \"Star\"\t/x"))).unwrap();
        assert_eq!(v["k"].as_str(), Some("Sea \"Star\"\t/x"));
        assert_eq!(num(-0.0000001), "0");
        assert_eq!(num(1.23456789), "1.234568");
        assert_eq!(written_heading(-1e-9), 0.0);
        assert_eq!(written_heading(-90.0), 270.0);
    }

    #[test]
    fn classes_number_in_order_and_skip_backgrounds() {
        let c = classes(
            Path::new("LEGEND.csv"),
            &[
                "Sea Star".into(),
                "Background".into(),
                "Corallimorph/Urchin".into(),
            ],
        )
        .unwrap();
        let got: Vec<(&str, u8)> = c.iter().map(|c| (c.slug.as_str(), c.value)).collect();
        assert_eq!(
            got,
            [
                ("sea-star", 1),
                ("background", 0),
                ("corallimorph-urchin", 2)
            ]
        );
        let e = classes(Path::new("LEGEND.csv"), &["A b".into(), "a-B".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("LEGEND.csv: class names \"A b\" and \"a-B\""),
            "{e}"
        );
    }

    #[test]
    fn labels_match_by_file_name_then_stem() {
        let d = tempfile::tempdir().unwrap();
        for f in [
            "IMG_1.JPG",
            "IMG_1.png",
            "IMG_2.jpg",
            "IMG_3.tif",
            "notes.txt",
        ] {
            std::fs::write(d.path().join(f), b"x").unwrap();
        }
        let ix = ImageIndex::new(d.path()).unwrap();
        assert_eq!(
            ix.files,
            ["IMG_1.JPG", "IMG_1.png", "IMG_2.jpg", "IMG_3.tif"]
        );
        let name = |l: &str| {
            ix.find(l)
                .map(|o| o.map(|i| ix.files[i].clone()))
                .map_err(|v| v.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        };
        assert_eq!(name("IMG_2"), Ok(Some("IMG_2.jpg".into())));
        assert_eq!(name("D:\\survey\\IMG_3.tif"), Ok(Some("IMG_3.tif".into())));
        assert_eq!(name("/data/b/IMG_1.JPG"), Ok(Some("IMG_1.JPG".into())));
        assert_eq!(
            name("IMG_1"),
            Err(vec!["IMG_1.JPG".into(), "IMG_1.png".into()])
        );
        assert_eq!(name("notes"), Ok(None));
        assert_eq!(name("IMG_9"), Ok(None));
    }
}
