//! The rendered reef written as a real survey's files, because the importers need a survey
//! whose truth is known: `reefscout synth --export metashape` renders a site and, in the
//! same run, writes beside it what Metashape, TagLab and CoralNet would have made of it, so
//! that `reefscout import` can be checked to rebuild the site.
//!
//! `SITE/metashape/` (built under a hidden name and swapped in whole, before `site.toml`):
//! - `cameras.xml`: Metashape's camera export (document version 2.0.0): one frame sensor
//!   whose calibration (`f`, `cx = cy = 0`) makes each image's footprint the site's; one
//!   component and a chunk transform, both similarities with a rotation, a scale ≠ 1 and a
//!   translation; the cameras (labels are the image file stems) in a camera group, each a
//!   rigid camera → component transform; the chunk's `<reference>` the UTM CRS as WKT. The
//!   world frame is ECEF: a camera's centre is its site position plus the offset, in UTM, at
//!   [`ExportSpec::altitude_m`] above the DEM, through WGS 84 to ECEF; its rotation looks
//!   straight down (OpenCV's frame: x right, y down, z forward), turned so that the image's
//!   top edge (−y) lies along its heading on the grid;
//! - `ortho.tif`: the orthomosaic (`ortho.png`), RGB, in tiles of [`ExportSpec::tile_px`],
//!   LZW, georeferenced by ModelTiepoint + ModelPixelScale in the UTM CRS
//!   (ProjectedCSTypeGeoKey); BigTIFF past 2 GiB of pixels;
//! - `dem.tif`: a Float32 DEM over the same extent at about [`DEM_STEP_PX`] orthomosaic
//!   pixels a pixel (its side in pixels prime to the mosaic's, so no camera sits on a DEM
//!   pixel's edge), a plane ([`ExportSpec::floor`]), tiled and LZW like the mosaic, with
//!   `GDAL_NODATA` = [`DEM_NODATA`] on its north-west pixel (where no camera looks down);
//! - `taglab.json`: a TagLab project in the layout of December 2022 on (see
//!   [`crate::import::taglab`]): the label dictionary (display names, fill colours) and one
//!   map, the orthomosaic, whose regions are the label raster's 4-connected components,
//!   each an outer contour and its holes along pixel edges (delta-coded), so that
//!   rasterizing them gives back `labels.png` exactly;
//! - `labels_colour.png` and `legend.csv` (`class,r,g,b`): the label raster as colours;
//! - `coralnet.csv` (`Name,Row,Column,Label`): CoralNet point annotations, by short label
//!   codes, in the images that show a species and in every eighth image: 30 uniform points,
//!   and 3 more on each species the image shows (as an annotator adds points on rare
//!   targets); `coralnet_codes.csv` (`code,species`) maps the codes to the site's names.
//!
//! Site metres are the CRS's grid metres (UTM's scale factor, 0.99994 off Lizard Island, is
//! not applied to the footprints).
//!
//! Class display names are the site's names capitalised ("Gorgonia", "Sand"), so that
//! [`crate::import::names::slug`] gives the site's names back.

use crate::import::crs::{self, Crs};
use crate::site::render::{
    habitat_label, render_site_with, RenderSpec, Rendered, Surface, SPECIES_LABELS,
};
use crate::site::synthetic::{Habitat, SPECIES};
use crate::util::atomic::write_atomic;
use crate::util::folder::StagedFolder;
use crate::{Error, Result};
use glam::{DMat3, DVec3};
use rand::Rng;
use rayon::prelude::*;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use tiff::encoder::compression::{CompressionAlgorithm, Lzw};
use tiff::encoder::{TiffEncoder, TiffKind, TiffKindBig, TiffKindStandard};
use tiff::tags::{
    CompressionMethod, PhotometricInterpretation, PlanarConfiguration, SampleFormat, Tag,
};

/// The folder, inside the site, that holds the export.
pub const FOLDER: &str = "metashape";
/// Orthomosaic pixels per DEM pixel, along each axis, about.
pub const DEM_STEP_PX: usize = 8;
/// The DEM's nodata value (`GDAL_NODATA`).
pub const DEM_NODATA: f32 = -9999.0;
/// CoralNet points drawn uniformly in each annotated image.
pub const CORALNET_POINTS: usize = 30;
/// CoralNet points added on each species an annotated image shows.
pub const CORALNET_SPECIES_POINTS: usize = 3;
/// Every this many images is annotated for CoralNet whether or not it shows a species.
pub const CORALNET_EVERY: usize = 8;
/// Raw pixel bytes from which the GeoTIFFs are BigTIFF (2 GiB: LZW can grow noisy data).
pub const BIG_TIFF_FROM: u64 = 2 << 30;
/// The numbered stream of the CoralNet points (one stream per image).
const CORALNET_STREAM: u64 = 0xC0_4A1E;

/// Which survey files `synth --export` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Export {
    /// Metashape's camera XML with GeoTIFF mosaic and DEM, TagLab and CoralNet files.
    Metashape,
}

impl Export {
    pub const ALL: [Export; 1] = [Export::Metashape];
    pub fn name(self) -> &'static str {
        match self {
            Export::Metashape => "metashape",
        }
    }
}

crate::util::choice::named_choice!(Export, {
    Export::Metashape => "SITE/metashape/: camera XML, GeoTIFF mosaic and DEM, TagLab project, colour labels, CoralNet points",
});

/// Where the exported survey lies and how it was flown.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSpec {
    /// The CRS of the mosaic, the DEM and the cameras' reference: a WGS 84 UTM zone (EPSG
    /// 326zz or 327zz).
    pub epsg: u32,
    /// The CRS coordinates (easting, northing) of the site's origin, its grid's south-west
    /// corner: site metres plus the offset are UTM metres.
    pub offset: [f64; 2],
    /// Camera height above the DEM, in metres.
    pub altitude_m: f64,
    /// The seafloor plane: its ellipsoidal height at the site's origin and its rise per
    /// metre east and per metre north.
    pub floor: [f64; 3],
    /// Tile side of the GeoTIFFs in pixels (a multiple of 16).
    pub tile_px: u32,
}

impl ExportSpec {
    /// WGS 84 / UTM zone 55S, the northern Great Barrier Reef.
    pub const DEFAULT_EPSG: u32 = 32755;
    /// Off Lizard Island, in zone 55S.
    pub const DEFAULT_OFFSET: [f64; 2] = [333_600.0, 8_376_400.0];
    pub const DEFAULT_ALTITUDE_M: f64 = 2.0;
    /// 12 m deep at the origin, 2 cm per metre deeper to the east, 1 cm shallower north.
    pub const DEFAULT_FLOOR: [f64; 3] = [-12.0, -0.02, 0.01];
    pub const DEFAULT_TILE_PX: u32 = 256;

    /// Refuses settings the export cannot honour, before any work.
    pub fn validate(&self, render: &RenderSpec) -> Result<()> {
        let Crs::Utm { .. } = Crs::from_epsg(self.epsg)? else {
            return Err(Error::config(
                "epsg",
                self.epsg,
                "must be a WGS 84 UTM zone (326zz or 327zz)",
            ));
        };
        let [e, n] = self.offset;
        let far = [e + render.site_m, n + render.site_m];
        let eastings =
            (100_000.0..=900_000.0f64).contains(&e) && (100_000.0..=900_000.0).contains(&far[0]);
        let northings =
            (0.0..=10_000_000.0f64).contains(&n) && (0.0..=10_000_000.0).contains(&far[1]);
        if !(eastings && northings) {
            return Err(Error::config(
                "offset",
                format!("[{e}, {n}]"),
                "must put the site within its UTM zone (easting 100 000 to 900 000 m, northing 0 to 10 000 000 m)",
            ));
        }
        if !(self.altitude_m.is_finite() && self.altitude_m > 0.0) {
            return Err(Error::config(
                "altitude_m",
                self.altitude_m,
                "must be a finite number > 0",
            ));
        }
        if self.floor.iter().any(|v| !v.is_finite()) {
            return Err(Error::config(
                "floor",
                format!("{:?}", self.floor),
                "must be finite numbers",
            ));
        }
        if self.tile_px == 0 || !self.tile_px.is_multiple_of(16) || self.tile_px > 4096 {
            return Err(Error::config(
                "tile_px",
                self.tile_px,
                "must be a multiple of 16 up to 4096",
            ));
        }
        Ok(())
    }

    /// The CRS (checked by [`Self::validate`]).
    fn crs(&self) -> Result<(Crs, u8, bool)> {
        match Crs::from_epsg(self.epsg)? {
            c @ Crs::Utm { zone, north } => Ok((c, zone, north)),
            _ => Err(Error::config("epsg", self.epsg, "must be a UTM zone")),
        }
    }
}

impl Default for ExportSpec {
    fn default() -> Self {
        Self {
            epsg: Self::DEFAULT_EPSG,
            offset: Self::DEFAULT_OFFSET,
            altitude_m: Self::DEFAULT_ALTITUDE_M,
            floor: Self::DEFAULT_FLOOR,
            tile_px: Self::DEFAULT_TILE_PX,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct Exported {
    pub dir: PathBuf,
    /// The files in `dir`, in the order written.
    pub files: Vec<&'static str>,
    pub cameras: usize,
    /// TagLab regions.
    pub regions: usize,
    /// CoralNet points, and the images they lie in.
    pub points: usize,
    pub annotated_images: usize,
    /// What the staged folder's recovery found of an earlier killed run.
    pub notices: Vec<String>,
}

/// Renders the site into `out` (as [`crate::site::render::render_site`]) and writes the
/// survey files into `out/metashape/` before the site is complete.
pub fn render_and_export(
    spec: &RenderSpec,
    export: &ExportSpec,
    out: &Path,
) -> Result<(Rendered, Exported)> {
    // The render's settings, then the export's, before any work.
    spec.canvas_bytes()?;
    export.validate(spec)?;
    let dest = out.join(FOLDER);
    let mut exported = None;
    let rendered = render_site_with(
        spec,
        out,
        Some(&mut |s: &Surface| {
            exported = Some(write_export(s, export, &dest)?);
            Ok(())
        }),
    )?;
    let exported = exported.ok_or_else(|| Error::input("export", "the render wrote none"))?;
    Ok((rendered, exported))
}

/// Writes the export of a rendered surface into `dest`, staged and swapped in whole.
pub fn write_export(s: &Surface, export: &ExportSpec, dest: &Path) -> Result<Exported> {
    let mut notices = Vec::new();
    let staged = StagedFolder::begin(dest, &mut |n| notices.push(n))?;
    let dir = staged.path().to_path_buf();
    let classes = classes();
    let place = Placement::new(s, export)?;
    let mut files = Vec::new();

    write_ortho(s, &place, &dir.join("ortho.tif"))?;
    files.push("ortho.tif");
    write_dem(&place, &dir.join("dem.tif"))?;
    files.push("dem.tif");
    write_atomic(&dir.join("cameras.xml"), cameras_xml(s, &place)?.as_bytes())?;
    files.push("cameras.xml");

    let rows: Vec<&[u8]> = (0..s.ortho_px()).map(|j| s.label_row(j)).collect();
    let blobs = trace_blobs(&rows, s.ortho_px());
    let regions = blobs.len();
    write_atomic(
        &dir.join("taglab.json"),
        &taglab_json(s, &classes, &blobs, &dir.join("taglab.json"))?,
    )?;
    drop(blobs);
    files.push("taglab.json");
    write_colour_map(
        &rows,
        s.ortho_px(),
        &classes,
        &dir.join("labels_colour.png"),
    )?;
    files.push("labels_colour.png");
    let mut legend = String::from("class,r,g,b\n");
    for c in &classes {
        let _ = writeln!(
            legend,
            "{},{},{},{}",
            c.name, c.fill[0], c.fill[1], c.fill[2]
        );
    }
    write_atomic(&dir.join("legend.csv"), legend.as_bytes())?;
    files.push("legend.csv");

    let (points, annotated_images) = write_coralnet(s, &classes, &dir.join("coralnet.csv"))?;
    files.push("coralnet.csv");
    let mut codes = String::from("code,species\n");
    for c in &classes {
        let _ = writeln!(codes, "{},{}", c.code, c.site_name);
    }
    write_atomic(&dir.join("coralnet_codes.csv"), codes.as_bytes())?;
    files.push("coralnet_codes.csv");

    staged.commit()?;
    Ok(Exported {
        dir: dest.to_path_buf(),
        files,
        cameras: s.cameras.len(),
        regions,
        points,
        annotated_images,
        notices,
    })
}

/// A class of the label raster, as the survey files name and colour it.
struct Class {
    value: u8,
    /// The site's name (`labels.png`'s value in `site.toml`).
    site_name: &'static str,
    /// Display name: the site's name capitalised.
    name: String,
    /// CoralNet's short code.
    code: String,
    fill: [u8; 3],
}

/// The species, then the habitats, each with a fixed colour.
fn classes() -> Vec<Class> {
    const SPECIES_FILL: [[u8; 3]; 3] = [[230, 40, 40], [250, 200, 20], [200, 40, 220]];
    let habitat_fill = |h: Habitat| match h {
        Habitat::Sand => [235, 215, 160],
        Habitat::Seagrass => [40, 150, 60],
        Habitat::Rubble => [160, 150, 140],
        Habitat::Pavement => [110, 110, 125],
        Habitat::Reef => [180, 90, 50],
        Habitat::Sponge => [250, 140, 0],
        Habitat::Rock => [70, 60, 55],
    };
    let class = |value: u8, site_name: &'static str, fill: [u8; 3]| {
        let mut name = site_name.to_string();
        name[..1].make_ascii_uppercase();
        let code: String = name.chars().take(4).collect();
        Class {
            value,
            site_name,
            name,
            code,
            fill,
        }
    };
    let mut out: Vec<Class> = SPECIES
        .iter()
        .zip(SPECIES_LABELS)
        .zip(SPECIES_FILL)
        .map(|((n, v), f)| class(v, n, f))
        .collect();
    out.extend(
        Habitat::ALL
            .iter()
            .map(|&h| class(habitat_label(h), h.name(), habitat_fill(h))),
    );
    out
}

/// The class of each label value.
fn class_index(classes: &[Class]) -> [Option<usize>; 256] {
    let mut index = [None; 256];
    for (k, c) in classes.iter().enumerate() {
        index[c.value as usize] = Some(k);
    }
    index
}

/// A similarity transform p ↦ s·R·p + t, with its numbers as the XML writes them.
struct Similarity {
    r: DMat3,
    t: DVec3,
    s: f64,
}

impl Similarity {
    /// Rotation and translation rounded to the digits [`Self::xml`] writes, so the file
    /// holds exactly the transform the cameras were placed through.
    fn new(r: DMat3, t: DVec3, s: f64) -> Similarity {
        let snap = |v: f64, digits: usize| -> f64 { format!("{v:.digits$}").parse().unwrap_or(v) };
        let rc = r.to_cols_array().map(|v| snap(v, 10));
        Similarity {
            r: DMat3::from_cols_array(&rc),
            t: DVec3::new(snap(t.x, 6), snap(t.y, 6), snap(t.z, 6)),
            s,
        }
    }
    fn inverse_apply(&self, p: DVec3) -> DVec3 {
        self.r.inverse() * (p - self.t) / self.s
    }
    fn xml(&self, indent: &str) -> String {
        let m = &self.r;
        let rot: Vec<String> = (0..3)
            .flat_map(|row| (0..3).map(move |col| format!("{:.10}", m.col(col)[row])))
            .collect();
        format!(
            "{indent}<transform>\n{indent}  <rotation locked=\"false\">{}</rotation>\n{indent}  <translation locked=\"false\">{:.6} {:.6} {:.6}</translation>\n{indent}  <scale locked=\"false\">{}</scale>\n{indent}</transform>\n",
            rot.join(" "),
            self.t.x,
            self.t.y,
            self.t.z,
            self.s
        )
    }
}

/// Where the site lies on the Earth: its CRS and offset, the DEM, and the chunk and
/// component frames the cameras are written in.
struct Placement {
    crs: Crs,
    zone: u8,
    north: bool,
    epsg: u32,
    offset: [f64; 2],
    site_m: f64,
    altitude_m: f64,
    ortho_px: usize,
    dem_px: usize,
    /// Heights row-major from the north-west, nodata included.
    dem: Vec<f32>,
    tile_px: u32,
    chunk: Similarity,
    component: Similarity,
}

impl Placement {
    fn new(s: &Surface, e: &ExportSpec) -> Result<Placement> {
        let (crs, zone, north) = e.crs()?;
        let site_m = s.spec.site_m;
        let ortho_px = s.ortho_px();
        // Prime to the mosaic's side, so that no camera (on the mosaic's pixel grid) sits
        // on the edge between two DEM pixels, where readers could round either way.
        let mut dem_px = ortho_px.div_ceil(DEM_STEP_PX).max(2);
        while gcd(dem_px, ortho_px) != 1 {
            dem_px += 1;
        }
        let step = site_m / dem_px as f64;
        let [z0, sx, sy] = e.floor;
        let mut dem: Vec<f32> = (0..dem_px * dem_px)
            .map(|i| {
                let x = (i % dem_px) as f64 * step + step / 2.0;
                let y = site_m - ((i / dem_px) as f64 * step + step / 2.0);
                (z0 + sx * x + sy * y) as f32
            })
            .collect();
        // Nodata on the north-west pixel, unless a camera looks down there.
        if !s
            .cameras
            .iter()
            .any(|c| dem_cell(site_m, dem_px, c.x, c.y) == 0)
        {
            dem[0] = DEM_NODATA;
        }
        // The chunk's frame: centred on the site's middle at the seafloor, turned and scaled
        // as an aligned chunk's internal frame is; the component a similarity within it.
        let mid = DVec3::new(
            e.offset[0] + site_m / 2.0,
            e.offset[1] + site_m / 2.0,
            z0 + (sx + sy) * site_m / 2.0,
        );
        let mid_ecef = crs.to_ecef(mid)?;
        let g = crs::ecef_to_geodetic(mid_ecef);
        let enu_to_ecef = crs::enu_rotation(g.x, g.y).transpose();
        Ok(Placement {
            crs,
            zone,
            north,
            epsg: e.epsg,
            offset: e.offset,
            site_m,
            altitude_m: e.altitude_m,
            ortho_px,
            dem_px,
            dem,
            tile_px: e.tile_px,
            chunk: Similarity::new(
                enu_to_ecef * DMat3::from_rotation_z(0.7) * DMat3::from_rotation_x(0.05),
                mid_ecef + DVec3::new(3.2, -1.7, 0.9),
                1.7,
            ),
            component: Similarity::new(
                DMat3::from_rotation_x(0.2) * DMat3::from_rotation_z(-1.1),
                DVec3::new(1.5, -3.25, 0.4),
                0.62,
            ),
        })
    }

    fn ortho_georef(&self) -> Georef {
        self.georef(self.site_m / self.ortho_px as f64)
    }

    fn dem_georef(&self) -> Georef {
        self.georef(self.site_m / self.dem_px as f64)
    }

    fn georef(&self, pixel_m: f64) -> Georef {
        Georef {
            epsg: self.epsg as u16,
            citation: self.crs_name(),
            west: self.offset[0],
            north: self.offset[1] + self.site_m,
            pixel_m,
        }
    }

    fn crs_name(&self) -> String {
        format!(
            "WGS 84 / UTM zone {}{}",
            self.zone,
            if self.north { "N" } else { "S" }
        )
    }

    /// The CRS as WKT 1, as Metashape writes a chunk's reference.
    fn wkt(&self) -> String {
        format!(
            "PROJCS[\"{}\",GEOGCS[\"WGS 84\",DATUM[\"World Geodetic System 1984\",SPHEROID[\"WGS 84\",6378137,298.257223563,AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],PRIMEM[\"Greenwich\",0,AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",0.01745329251994328,AUTHORITY[\"EPSG\",\"9102\"]],AUTHORITY[\"EPSG\",\"4326\"]],PROJECTION[\"Transverse_Mercator\",AUTHORITY[\"EPSG\",\"9807\"]],PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\",{}],PARAMETER[\"scale_factor\",0.9996],PARAMETER[\"false_easting\",500000],PARAMETER[\"false_northing\",{}],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],AUTHORITY[\"EPSG\",\"{}\"]]",
            self.crs_name(),
            6 * self.zone as i32 - 183,
            if self.north { 0 } else { 10_000_000 },
            self.epsg
        )
    }

    /// A camera's centre (UTM, ellipsoidal height) and camera → grid rotation: above the
    /// DEM by the altitude, looking straight down, its image's top along `heading_deg`.
    fn camera_pose(&self, x: f64, y: f64, heading_deg: f64) -> (DVec3, DMat3) {
        let floor = self.dem[dem_cell(self.site_m, self.dem_px, x, y)] as f64;
        let centre = DVec3::new(
            self.offset[0] + x,
            self.offset[1] + y,
            floor + self.altitude_m,
        );
        // North-up: x east, y south, z down; then turned clockwise by the heading.
        let north_up = DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z);
        (
            centre,
            DMat3::from_rotation_z(-heading_deg.to_radians()) * north_up,
        )
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// The pixel (row-major index) of a `dem_px`-square DEM over a site of `site_m` that holds
/// site point (x, y), as a reader finds the pixel that contains a point.
fn dem_cell(site_m: f64, dem_px: usize, x: f64, y: f64) -> usize {
    let step = site_m / dem_px as f64;
    let cell = |v: f64| ((v / step).floor().max(0.0) as usize).min(dem_px - 1);
    cell(site_m - y) * dem_px + cell(x)
}

/// A north-up georeferencing: the top-left corner and a square pixel, in a projected EPSG
/// CRS.
struct Georef {
    epsg: u16,
    citation: String,
    west: f64,
    north: f64,
    pixel_m: f64,
}

/// What a GeoTIFF's pixels are.
#[derive(Clone, Copy)]
enum Samples {
    Rgb8,
    Float32,
}

impl Samples {
    fn bytes(self) -> usize {
        match self {
            Samples::Rgb8 => 3,
            Samples::Float32 => 4,
        }
    }
    fn bands(self) -> u16 {
        match self {
            Samples::Rgb8 => 3,
            Samples::Float32 => 1,
        }
    }
}

/// A tiled, LZW-compressed GeoTIFF of `width` × `height` pixels, written as it is made:
/// `fill(x0, y0, tile)` fills the tile whose top-left pixel is (x0, y0) (pixels past the
/// raster's edge stay zero), one row of tiles at a time, compressed in parallel.
struct Tiles<'a> {
    width: usize,
    height: usize,
    samples: Samples,
    georef: &'a Georef,
    nodata: Option<&'a str>,
    tile: usize,
    fill: &'a (dyn Fn(usize, usize, &mut [u8]) + Sync),
}

impl Tiles<'_> {
    /// Writes the file (BigTIFF past [`BIG_TIFF_FROM`] bytes of pixels).
    fn write_file(&self, path: &Path) -> Result<()> {
        let file = std::fs::File::create(path).map_err(|e| Error::io("create", path, e))?;
        let mut w = std::io::BufWriter::new(file);
        let raw = (self.width * self.height * self.samples.bytes()) as u64;
        let done = if raw > BIG_TIFF_FROM {
            TiffEncoder::new_big(&mut w).and_then(|e| self.write::<TiffKindBig, _>(e))
        } else {
            TiffEncoder::new(&mut w).and_then(|e| self.write::<TiffKindStandard, _>(e))
        };
        done.map_err(|e| Error::format(path, format!("cannot write GeoTIFF: {e}")))?;
        let file = w
            .into_inner()
            .map_err(|e| Error::io("write", path, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io("sync", path, e))
    }

    fn write<K: TiffKind, W: Write + Seek>(
        &self,
        mut enc: TiffEncoder<W, K>,
    ) -> tiff::TiffResult<()> {
        let t = self.tile;
        let (across, down) = (self.width.div_ceil(t), self.height.div_ceil(t));
        let mut dir = enc.image_directory()?;
        let mut offsets = Vec::with_capacity(across * down);
        let mut counts: Vec<u32> = Vec::with_capacity(across * down);
        for ty in 0..down {
            let packed: Vec<std::io::Result<Vec<u8>>> = (0..across)
                .into_par_iter()
                .map(|tx| {
                    let mut raw = vec![0u8; t * t * self.samples.bytes()];
                    (self.fill)(tx * t, ty * t, &mut raw);
                    let mut out = Vec::with_capacity(raw.len() / 2);
                    Lzw.write_to(&mut out, &raw)?;
                    Ok(out)
                })
                .collect();
            for p in packed {
                let p = p?;
                offsets.push(K::convert_offset(dir.write_data(&p[..])?)?);
                counts.push(p.len() as u32);
            }
        }
        dir.write_tag(Tag::ImageWidth, self.width as u32)?;
        dir.write_tag(Tag::ImageLength, self.height as u32)?;
        match self.samples {
            Samples::Rgb8 => {
                dir.write_tag(Tag::BitsPerSample, &[8u16, 8, 8][..])?;
                dir.write_tag(
                    Tag::PhotometricInterpretation,
                    PhotometricInterpretation::RGB,
                )?;
                dir.write_tag(Tag::SampleFormat, &[SampleFormat::Uint; 3][..])?;
            }
            Samples::Float32 => {
                dir.write_tag(Tag::BitsPerSample, 32u16)?;
                dir.write_tag(
                    Tag::PhotometricInterpretation,
                    PhotometricInterpretation::BlackIsZero,
                )?;
                dir.write_tag(Tag::SampleFormat, &[SampleFormat::IEEEFP][..])?;
            }
        }
        dir.write_tag(Tag::Compression, CompressionMethod::LZW)?;
        dir.write_tag(Tag::SamplesPerPixel, self.samples.bands())?;
        dir.write_tag(Tag::PlanarConfiguration, PlanarConfiguration::Chunky)?;
        dir.write_tag(Tag::TileWidth, t as u32)?;
        dir.write_tag(Tag::TileLength, t as u32)?;
        dir.write_tag(Tag::TileOffsets, K::convert_slice(&offsets))?;
        dir.write_tag(Tag::TileByteCounts, &counts[..])?;
        let g = self.georef;
        dir.write_tag(Tag::ModelPixelScaleTag, &[g.pixel_m, g.pixel_m, 0.0][..])?;
        dir.write_tag(
            Tag::ModelTiepointTag,
            &[0.0, 0.0, 0.0, g.west, g.north, 0.0][..],
        )?;
        let citation = format!("{}|", g.citation);
        // GeoKey directory 1.1.0: projected model, pixels are areas, the citation, the
        // projected CRS's EPSG code and metres.
        let keys: [u16; 24] = [
            1,
            1,
            0,
            5,
            1024,
            0,
            1,
            1,
            1025,
            0,
            1,
            1,
            1026,
            34737,
            citation.len() as u16,
            0,
            3072,
            0,
            1,
            g.epsg,
            3076,
            0,
            1,
            9001,
        ];
        dir.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])?;
        dir.write_tag(Tag::GeoAsciiParamsTag, citation.as_str())?;
        if let Some(v) = self.nodata {
            dir.write_tag(Tag::GdalNodata, v)?;
        }
        dir.finish()
    }
}

fn write_ortho(s: &Surface, place: &Placement, path: &Path) -> Result<()> {
    let n = s.ortho_px();
    let t = place.tile_px as usize;
    Tiles {
        width: n,
        height: n,
        samples: Samples::Rgb8,
        georef: &place.ortho_georef(),
        nodata: None,
        tile: t,
        fill: &|x0, y0, tile| {
            let w = t.min(n - x0);
            for r in 0..t.min(n - y0) {
                let src = &s.ortho_row(y0 + r)[x0 * 3..(x0 + w) * 3];
                tile[r * t * 3..r * t * 3 + w * 3].copy_from_slice(src);
            }
        },
    }
    .write_file(path)
}

fn write_dem(place: &Placement, path: &Path) -> Result<()> {
    let n = place.dem_px;
    let t = place.tile_px as usize;
    Tiles {
        width: n,
        height: n,
        samples: Samples::Float32,
        georef: &place.dem_georef(),
        nodata: Some(&format!("{DEM_NODATA}")),
        tile: t,
        fill: &|x0, y0, tile| {
            for r in 0..t.min(n - y0) {
                for c in 0..t.min(n - x0) {
                    let v = place.dem[(y0 + r) * n + x0 + c];
                    let at = (r * t + c) * 4;
                    tile[at..at + 4].copy_from_slice(&v.to_ne_bytes());
                }
            }
        },
    }
    .write_file(path)
}

/// `<`, `>` and `&` escaped for XML text, and `"` too for an attribute.
fn xml_escape(s: &str, attribute: bool) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' if attribute => out.push_str("&quot;"),
            _ => out.push(c),
        }
    }
    out
}

/// Metashape's camera export of the rendered cameras.
fn cameras_xml(s: &Surface, place: &Placement) -> Result<String> {
    let px = s.spec.image_px;
    let footprint_m = px as f64 / s.px_per_m();
    // The footprint side is px · altitude / f.
    let f = px as f64 * place.altitude_m / footprint_m;
    const PIXEL_MM: f64 = 0.00345;
    let mut x = String::new();
    let _ = writeln!(x, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    let _ = writeln!(x, "<document version=\"2.0.0\">");
    let _ = writeln!(x, "  <chunk label=\"Chunk 1\" enabled=\"true\">");
    let _ = writeln!(x, "    <sensors next_id=\"1\">");
    let _ = writeln!(
        x,
        "      <sensor id=\"0\" label=\"reefscout synthetic ({px} px)\" type=\"frame\">"
    );
    let _ = writeln!(x, "        <resolution width=\"{px}\" height=\"{px}\"/>");
    let _ = writeln!(
        x,
        "        <property name=\"pixel_width\" value=\"{PIXEL_MM}\"/>"
    );
    let _ = writeln!(
        x,
        "        <property name=\"pixel_height\" value=\"{PIXEL_MM}\"/>"
    );
    let _ = writeln!(
        x,
        "        <property name=\"focal_length\" value=\"{:.6}\"/>",
        f * PIXEL_MM
    );
    let _ = writeln!(x, "        <property name=\"layer_index\" value=\"0\"/>");
    let _ = writeln!(x, "        <calibration type=\"frame\" class=\"adjusted\">");
    let _ = writeln!(x, "          <resolution width=\"{px}\" height=\"{px}\"/>");
    let _ = writeln!(x, "          <f>{f}</f>");
    let _ = writeln!(x, "          <cx>0</cx>");
    let _ = writeln!(x, "          <cy>0</cy>");
    let _ = writeln!(x, "        </calibration>");
    let _ = writeln!(x, "      </sensor>");
    let _ = writeln!(x, "    </sensors>");
    let _ = writeln!(x, "    <components next_id=\"1\" active_id=\"0\">");
    let _ = writeln!(x, "      <component id=\"0\" label=\"Component 1\">");
    x.push_str(&place.component.xml("        "));
    let _ = writeln!(x, "      </component>");
    let _ = writeln!(x, "    </components>");
    let _ = writeln!(
        x,
        "    <cameras next_id=\"{}\" next_group_id=\"1\">",
        s.cameras.len()
    );
    let _ = writeln!(x, "      <group id=\"0\" label=\"Dive 1\" type=\"folder\">");
    let (chunk, comp) = (&place.chunk, &place.component);
    let to_chunk_r = (chunk.r * comp.r).inverse();
    for (id, c) in s.cameras.iter().enumerate() {
        let (centre, grid_r) = place.camera_pose(c.x, c.y, c.heading_deg);
        let ecef = place.crs.to_ecef(centre)?;
        let world_r = place.crs.grid_frame_at(ecef)?.transpose() * grid_r;
        // Camera → component: rigid, the chunk's and component's scales carry the metres.
        let r = to_chunk_r * world_r;
        let t = comp.inverse_apply(chunk.inverse_apply(ecef));
        let mut m = Vec::with_capacity(16);
        for row in 0..3 {
            for col in 0..3 {
                m.push(format!("{:.10}", r.col(col)[row]));
            }
            m.push(format!("{:.10}", t[row]));
        }
        let label = Path::new(&c.image)
            .file_stem()
            .map(|l| l.to_string_lossy().into_owned())
            .unwrap_or_else(|| c.image.clone());
        let _ = writeln!(
            x,
            "        <camera id=\"{id}\" sensor_id=\"0\" component_id=\"0\" label=\"{}\">",
            xml_escape(&label, true)
        );
        let _ = writeln!(
            x,
            "          <transform>{} 0 0 0 1</transform>",
            m.join(" ")
        );
        let _ = writeln!(x, "          <orientation>1</orientation>");
        let _ = writeln!(x, "        </camera>");
    }
    let _ = writeln!(x, "      </group>");
    let _ = writeln!(x, "    </cameras>");
    let _ = writeln!(
        x,
        "    <reference>{}</reference>",
        xml_escape(&place.wkt(), false)
    );
    x.push_str(&place.chunk.xml("    "));
    let _ = writeln!(x, "  </chunk>");
    let _ = writeln!(x, "</document>");
    Ok(x)
}

/// One 4-connected component of a label raster: its value and rings along pixel edges, in
/// pixel-corner coordinates (x right, y down; pixel (c, r) spans [c, c + 1] × [r, r + 1]),
/// corners only. The outer ring runs clockwise as the image shows it, holes the other way.
struct Blob {
    value: u8,
    outer: Vec<[i32; 2]>,
    holes: Vec<Vec<[i32; 2]>>,
}

/// Row runs of equal values, joined into 4-connected components by union-find, so that a
/// pixel's component is found without a raster of component ids.
struct Runs {
    /// Per row, the index of its first run (and one past the last row's last run).
    first: Vec<usize>,
    /// One past each run's last column.
    end: Vec<u32>,
    parent: Vec<u32>,
}

impl Runs {
    fn new(rows: &[&[u8]], w: usize) -> Runs {
        let mut runs = Runs {
            first: Vec::with_capacity(rows.len() + 1),
            end: Vec::new(),
            parent: Vec::new(),
        };
        let mut starts: Vec<u32> = Vec::new();
        for (y, row) in rows.iter().enumerate() {
            let here = runs.end.len();
            runs.first.push(here);
            let mut x = 0;
            while x < w {
                let v = row[x];
                let x0 = x;
                while x < w && row[x] == v {
                    x += 1;
                }
                starts.push(x0 as u32);
                runs.end.push(x as u32);
                runs.parent.push(runs.parent.len() as u32);
            }
            if y == 0 {
                continue;
            }
            // Join with the runs above of the same value that share a column.
            let (mut a, mut b) = (runs.first[y - 1], here);
            let (a_end, b_end) = (here, runs.end.len());
            let above = rows[y - 1];
            while a < a_end && b < b_end {
                let overlap = starts[a] < runs.end[b] && starts[b] < runs.end[a];
                if overlap && above[starts[a] as usize] == row[starts[b] as usize] {
                    runs.union(a, b);
                }
                if runs.end[a] < runs.end[b] {
                    a += 1;
                } else {
                    b += 1;
                }
            }
        }
        runs.first.push(runs.end.len());
        runs
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] as usize != i {
            let up = self.parent[self.parent[i] as usize];
            self.parent[i] = up;
            i = up as usize;
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.parent[hi] = lo as u32;
        }
    }

    /// The component of pixel (x, y).
    fn component(&mut self, x: usize, y: usize) -> usize {
        let (lo, hi) = (self.first[y], self.first[y + 1]);
        let i = lo + self.end[lo..hi].partition_point(|&e| e as usize <= x);
        self.find(i)
    }
}

/// Every 4-connected component of the `w`-wide raster `rows`, in the raster order of its
/// first pixel, with its outer ring and its holes.
///
/// Each ring is traced along pixel edges keeping the component on the right; at a corner
/// where the component's pixels touch only diagonally the trace turns so as to keep them
/// apart (the component 4-connected, its surroundings 8-connected). Every ring has an edge
/// above one of its component's pixels, so a scan of those edges in raster order finds
/// every ring once, and a component's first is its outer one.
fn trace_blobs(rows: &[&[u8]], w: usize) -> Vec<Blob> {
    let h = rows.len();
    let mut runs = Runs::new(rows, w);
    let mut traced = vec![0u64; (w * h).div_ceil(64)];
    let mut blobs: Vec<Blob> = Vec::new();
    let mut of_component: HashMap<usize, usize> = HashMap::new();
    for y in 0..h {
        for x in 0..w {
            let v = rows[y][x];
            let i = y * w + x;
            if (y > 0 && rows[y - 1][x] == v) || traced[i / 64] >> (i % 64) & 1 == 1 {
                continue;
            }
            let ring = trace_ring(rows, w, x, y, &mut traced);
            let c = runs.component(x, y);
            match of_component.get(&c) {
                Some(&b) => blobs[b].holes.push(ring),
                None => {
                    of_component.insert(c, blobs.len());
                    blobs.push(Blob {
                        value: v,
                        outer: ring,
                        holes: Vec::new(),
                    });
                }
            }
        }
    }
    blobs
}

/// The ring through the top edge of pixel (x, y), its component on the right; marks the
/// top edges it runs along in `traced`.
fn trace_ring(rows: &[&[u8]], w: usize, x: usize, y: usize, traced: &mut [u64]) -> Vec<[i32; 2]> {
    let h = rows.len() as i64;
    let v = rows[y][x];
    let inside = |p: (i64, i64)| {
        p.0 >= 0 && p.1 >= 0 && p.0 < w as i64 && p.1 < h && rows[p.1 as usize][p.0 as usize] == v
    };
    // Directions east, south, west, north (y down): a right turn is +1.
    const STEP: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];
    // The pixels right and left of the edge leaving corner (X, Y) in each direction.
    let right = |(cx, cy): (i64, i64), d: usize| match d {
        0 => (cx, cy),
        1 => (cx - 1, cy),
        2 => (cx - 1, cy - 1),
        _ => (cx, cy - 1),
    };
    let left = |(cx, cy): (i64, i64), d: usize| match d {
        0 => (cx, cy - 1),
        1 => (cx, cy),
        2 => (cx - 1, cy),
        _ => (cx - 1, cy - 1),
    };
    let start = (x as i64, y as i64);
    let (mut at, mut d) = (start, 0usize);
    let mut ring = Vec::new();
    loop {
        if d == 0 {
            let i = at.1 as usize * w + at.0 as usize;
            traced[i / 64] |= 1 << (i % 64);
        }
        at = (at.0 + STEP[d].0, at.1 + STEP[d].1);
        let next = if !inside(right(at, d)) {
            (d + 1) % 4
        } else if inside(left(at, d)) {
            (d + 3) % 4
        } else {
            d
        };
        if next != d {
            ring.push([at.0 as i32, at.1 as i32]);
        }
        d = next;
        if at == start && d == 0 {
            return ring;
        }
    }
}

/// Twice the signed area of a ring and the sums of its first moments × 6 (the shoelace
/// formula), in corner coordinates.
fn moments(ring: &[[i32; 2]]) -> (f64, f64, f64) {
    let (mut a, mut mx, mut my) = (0.0, 0.0, 0.0);
    for (i, p) in ring.iter().enumerate() {
        let q = ring[(i + 1) % ring.len()];
        let (x0, y0, x1, y1) = (p[0] as f64, p[1] as f64, q[0] as f64, q[1] as f64);
        let cross = x0 * y1 - x1 * y0;
        a += cross;
        mx += (x0 + x1) * cross;
        my += (y0 + y1) * cross;
    }
    (a, mx, my)
}

/// TagLab's contour code: the points in TagLab's pixel coordinates (pixel centres at
/// integers, so a corner is at −0.5) times ten, each as its difference from the last.
fn delta_code(ring: &[[i32; 2]]) -> String {
    let mut out = String::with_capacity(ring.len() * 8);
    let (mut px, mut py) = (0i64, 0i64);
    for p in ring {
        let (x, y) = (10 * p[0] as i64 - 5, 10 * p[1] as i64 - 5);
        if !out.is_empty() {
            out.push(' ');
        }
        let _ = write!(out, "{} {}", x - px, y - py);
        (px, py) = (x, y);
    }
    out
}

/// The TagLab project: the dictionary and one map, the orthomosaic, with a region per
/// component.
fn taglab_json(s: &Surface, classes: &[Class], blobs: &[Blob], path: &Path) -> Result<Vec<u8>> {
    use serde_json::{json, Map, Value};
    let index = class_index(classes);
    let n = s.ortho_px();
    let mut labels = Map::new();
    for c in classes {
        labels.insert(
            c.name.clone(),
            json!({"id": c.name, "name": c.name, "fill": c.fill, "border": [200, 200, 200], "visible": true}),
        );
    }
    let mut regions = Vec::with_capacity(blobs.len());
    for (k, b) in blobs.iter().enumerate() {
        let class = index[b.value as usize]
            .ok_or_else(|| Error::format(path, format!("label value {} has no class", b.value)))?;
        let (mut area2, mut mx, mut my) = moments(&b.outer);
        let mut perimeter = 0.0;
        for ring in std::iter::once(&b.outer).chain(&b.holes) {
            for (i, p) in ring.iter().enumerate() {
                let q = ring[(i + 1) % ring.len()];
                perimeter += ((p[0] - q[0]).abs() + (p[1] - q[1]).abs()) as f64;
            }
        }
        for hole in &b.holes {
            // Holes run the other way, so their moments subtract themselves.
            let (a, x, y) = moments(hole);
            area2 += a;
            mx += x;
            my += y;
        }
        let area = area2.abs() / 2.0;
        let (cx, cy) = (mx / (3.0 * area2) - 0.5, my / (3.0 * area2) - 0.5);
        let (x0, x1) = b
            .outer
            .iter()
            .fold((i32::MAX, i32::MIN), |(a, z), p| (a.min(p[0]), z.max(p[0])));
        let (y0, y1) = b
            .outer
            .iter()
            .fold((i32::MAX, i32::MIN), |(a, z), p| (a.min(p[1]), z.max(p[1])));
        let id = k + 1;
        regions.push(json!({
            "id": id,
            "class name": classes[class].name,
            "instance name": format!("{}{id}", classes[class].site_name),
            "blob name": format!("c-{id}"),
            "note": "",
            "data": {},
            "genet": Value::Null,
            "bbox": [y0, x0, x1 - x0, y1 - y0],
            "centroid": [cx, cy],
            "area": area,
            "perimeter": perimeter,
            "contour": delta_code(&b.outer),
            "inner contours": b.holes.iter().map(|h| delta_code(h)).collect::<Vec<_>>(),
        }));
    }
    let project = json!({
        "filename": "taglab.json",
        "dictionary_name": "reefscout synthetic reef",
        "dictionary_description": "The species and habitats of a rendered reefscout site.",
        "working_area": [],
        "labels": labels,
        "images": [{
            "rect": [0.0, 0.0, 0.0, 0.0],
            "map_px_to_mm_factor": format!("{}", 1000.0 / s.px_per_m()),
            "width": n,
            "height": n,
            "annotations": {"regions": regions, "points": []},
            "layers": [],
            "channels": [{"filename": "ortho.tif", "type": "RGB"}],
            "id": format!("{} {}", s.spec.kind.name(), s.spec.seed),
            "name": s.spec.kind.name(),
            "workspace": [],
            "export_dataset_area": [],
            "acquisition_date": "2024-03-01",
            "georef_filename": "ortho.tif",
            "metadata": {},
            "grid": Value::Null,
        }],
        "correspondences": {},
        "metadata": {},
    });
    serde_json::to_vec(&project).map_err(|e| Error::format(path, e.to_string()))
}

fn write_colour_map(rows: &[&[u8]], n: usize, classes: &[Class], path: &Path) -> Result<()> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::{ExtendedColorType, ImageEncoder};
    let index = class_index(classes);
    let mut rgb = vec![0u8; n * n * 3];
    for (row, out) in rows.iter().zip(rgb.chunks_exact_mut(n * 3)) {
        for (&v, px) in row.iter().zip(out.chunks_exact_mut(3)) {
            let k = index[v as usize]
                .ok_or_else(|| Error::format(path, format!("label value {v} has no class")))?;
            px.copy_from_slice(&classes[k].fill);
        }
    }
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&rgb, n as u32, n as u32, ExtendedColorType::Rgb8)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, &bytes)
}

/// CoralNet's annotations (see the module doc); returns the points and images written.
fn write_coralnet(s: &Surface, classes: &[Class], path: &Path) -> Result<(usize, usize)> {
    let index = class_index(classes);
    let px = s.spec.image_px;
    let per_image: Vec<Result<String>> = (0..s.cameras.len())
        .into_par_iter()
        .map(|i| {
            // The species pixels of the image, on a grid of every fourth pixel.
            let mut species: Vec<Vec<(usize, usize)>> = vec![Vec::new(); SPECIES_LABELS.len()];
            for v in (0..px).step_by(4) {
                for u in (0..px).step_by(4) {
                    let l = s.label_under(i, u, v);
                    if let Some(k) = SPECIES_LABELS.iter().position(|&sl| sl == l) {
                        species[k].push((u, v));
                    }
                }
            }
            let shows = species.iter().any(|p| !p.is_empty());
            if !shows && i % CORALNET_EVERY != 0 {
                return Ok(String::new());
            }
            let mut rng = crate::util::seeds::stream(s.spec.seed, CORALNET_STREAM, i as u64);
            let mut points: Vec<(usize, usize)> = (0..CORALNET_POINTS)
                .map(|_| (rng.random_range(0..px), rng.random_range(0..px)))
                .collect();
            for on in species.iter().filter(|p| !p.is_empty()) {
                for _ in 0..CORALNET_SPECIES_POINTS {
                    points.push(on[rng.random_range(0..on.len())]);
                }
            }
            let mut out = String::new();
            for (u, v) in points {
                let l = s.label_under(i, u, v);
                let k = index[l as usize]
                    .ok_or_else(|| Error::format(path, format!("label value {l} has no class")))?;
                let _ = writeln!(out, "{},{v},{u},{}", s.cameras[i].image, classes[k].code);
            }
            Ok(out)
        })
        .collect();
    let mut csv = String::from("Name,Row,Column,Label\n");
    let (mut points, mut images) = (0, 0);
    for part in per_image {
        let part = part?;
        if !part.is_empty() {
            images += 1;
            points += part.lines().count();
            csv.push_str(&part);
        }
    }
    write_atomic(path, csv.as_bytes())?;
    Ok((points, images))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rasterizes blobs by the even-odd rule at pixel centres.
    fn fill(blobs: &[Blob], w: usize, h: usize) -> Vec<u8> {
        let mut out = vec![0u8; w * h];
        for b in blobs {
            for y in 0..h {
                for x in 0..w {
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    let mut odd = false;
                    for ring in std::iter::once(&b.outer).chain(&b.holes) {
                        for (i, p) in ring.iter().enumerate() {
                            let q = ring[(i + 1) % ring.len()];
                            let (ya, yb) = (p[1] as f64, q[1] as f64);
                            if (ya > py) != (yb > py) {
                                let xc = p[0] as f64 + (py - ya) * (q[0] - p[0]) as f64 / (yb - ya);
                                if xc > px {
                                    odd = !odd;
                                }
                            }
                        }
                    }
                    if odd {
                        out[y * w + x] = b.value;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn blobs_rebuild_the_raster_with_holes_and_diagonal_touches() {
        // A ring with a hole holding an island, diagonal touches (a checkerboard corner)
        // and a one-pixel component at the border.
        let text = [
            "aaaaaaab", "abbbbbab", "abaaabab", "abacabab", "abaaabab", "abbbbbaa", "aaaaaaac",
            "cacacaca",
        ];
        let raster: Vec<Vec<u8>> = text.iter().map(|r| r.bytes().collect()).collect();
        let rows: Vec<&[u8]> = raster.iter().map(|r| r.as_slice()).collect();
        let blobs = trace_blobs(&rows, 8);
        let flat: Vec<u8> = raster.concat();
        assert_eq!(fill(&blobs, 8, 8), flat);
        // Regions are 4-connected: the bottom row's checkerboard gives one blob a pixel.
        let singles = blobs
            .iter()
            .filter(|b| b.value == b'c' && moments(&b.outer).0 == 2.0)
            .count();
        assert!(singles >= 4, "{singles}");
        // The outer 'a' region holds the 'b' ring as a hole; the 'b' ring holds the inner
        // 'a' square, which holds the 'c'.
        let outer_a = &blobs[0];
        assert_eq!(outer_a.value, b'a');
        assert_eq!(outer_a.holes.len(), 1);
        let lone = blobs
            .iter()
            .filter(|b| b.value == b'a' && moments(&b.outer).0 == 2.0);
        assert_eq!(
            lone.count(),
            1,
            "the corner pixel touches the rest only diagonally"
        );
        let (area, _, _) = moments(&outer_a.outer);
        assert!(area > 0.0, "outer rings run clockwise on screen");
        for h in &outer_a.holes {
            assert!(moments(h).0 < 0.0, "holes run the other way");
        }
    }

    #[test]
    fn delta_code_puts_corners_half_a_pixel_out() {
        // Pixel (0, 0) alone: corners at −0.5 and 0.5.
        assert_eq!(
            delta_code(&[[0, 0], [1, 0], [1, 1], [0, 1]]),
            "-5 -5 10 0 0 10 -10 0"
        );
    }

    #[test]
    fn the_export_settings_are_checked() {
        let r = RenderSpec::new(crate::site::synthetic::SiteKind::Sparse);
        assert!(ExportSpec::default().validate(&r).is_ok());
        let e = ExportSpec {
            epsg: 4326,
            ..ExportSpec::default()
        }
        .validate(&r)
        .unwrap_err()
        .to_string();
        assert!(e.contains("UTM zone"), "{e}");
        let e = ExportSpec {
            offset: [950_000.0, 0.0],
            ..ExportSpec::default()
        }
        .validate(&r)
        .unwrap_err()
        .to_string();
        assert!(e.contains("within its UTM zone"), "{e}");
    }
}
