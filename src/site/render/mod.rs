//! The synthetic reef as imagery: draws a synthetic site's ground plan (its habitat layout
//! and colony discs, shared with [`super::synthetic::generate`]) into a site directory that
//! [`super::manifest::SiteDir`] loads, so the real pipeline (embed → simulate) runs on
//! pixels instead of generated embeddings.
//!
//! The orthomosaic is rendered at the camera's resolution (`image_px` over a footprint of
//! `footprint_cells` cells), with a margin of half a footprint so edge images are complete.
//! Every pixel is a pure function of its position and the seed: habitats from the plan's
//! habitat logits perturbed by smooth noise, each with its own texture, then the colonies
//! drawn over them with their own shapes, then a slow drift of light and tint across the
//! site. Each camera sits on a cell centre with a few centimetres of jitter (snapped to the
//! pixel grid and written truthfully to `cameras.csv`); its image is cut from the
//! orthomosaic and given an exposure, white balance, depth cast, vignette and sensor noise
//! of its own. Same spec, same bytes.
//!
//! With [`Headings::Varied`] each camera also gets a heading, and its image is the
//! orthomosaic sampled (bilinearly) on the square of the same footprint turned by it: the
//! image's top edge points along the heading, a bearing clockwise from the site's +y
//! (north). The canvas margin then grows to the square's half diagonal; the smooth fields
//! stay on the same lattice points, so the reef is the one the north-up render draws.
//! [`render_site_with`] hands what it drew ([`Surface`]) to a caller that writes more files
//! into the site (the survey exports of [`crate::import`]) before `site.toml`.

mod camera;
mod colonies;
mod files;
mod noise;
mod textures;

use super::synthetic::{Colony, GroundPlan, Habitat, SiteKind, SyntheticSpec, HABITAT_COUNT};
use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use camera::{cameras_csv, place_cameras, write_images, Shot};
use colonies::{colony_at, Hit, COLONY_REACH, SHADOW};
use files::{site_toml, write_rasters};
use noise::{lerp, mix64, scale, to_u8};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use textures::{habitat_at, habitat_colour, Lattice};

/// Label values of [`SPECIES`](crate::site::synthetic::SPECIES) in `labels.png`.
pub const SPECIES_LABELS: [u8; 3] = [1, 2, 3];

/// The label value of a habitat in `labels.png`: 10 + its index.
pub fn habitat_label(h: Habitat) -> u8 {
    10 + h as u8
}

/// Which way the cameras' images face.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Headings {
    /// Every image's top edge points north (`cameras.csv` has no heading column).
    #[default]
    NorthUp,
    /// Each image has its own heading, uniform in [0, 360), from its own seeded stream.
    Varied,
}

impl Headings {
    pub const ALL: [Headings; 2] = [Headings::NorthUp, Headings::Varied];
    pub fn name(self) -> &'static str {
        match self {
            Headings::NorthUp => "north-up",
            Headings::Varied => "varied",
        }
    }
}

crate::util::choice::named_choice!(Headings, {
    Headings::NorthUp => "every image's top edge points north",
    Headings::Varied => "each image turned by its own heading, written to cameras.csv",
});

/// What to render. Defaults give the paper's geometry at DINOv2's input size.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSpec {
    pub kind: SiteKind,
    /// Seeds the layout and colonies (as in the synthetic site) and every texture.
    pub seed: u64,
    /// Cells per side (default [`SyntheticSpec::DEFAULT_GRID`]).
    pub grid: usize,
    /// Side of the site in metres (default [`SyntheticSpec::DEFAULT_SITE_M`]).
    pub site_m: f64,
    /// Side of each square image in pixels (default [`RenderSpec::DEFAULT_IMAGE_PX`]).
    pub image_px: usize,
    /// Image footprint in cells per side (default [`SyntheticSpec::DEFAULT_FOOTPRINT_CELLS`]).
    pub footprint_cells: usize,
    /// Largest camera position jitter in metres along each axis (default
    /// [`RenderSpec::DEFAULT_JITTER_CM`] cm).
    pub jitter_m: f64,
    /// JPEG quality of the images (default [`RenderSpec::DEFAULT_JPEG_QUALITY`]).
    pub jpeg_quality: u8,
    /// Longest side of `ortho_thumb.png` (default [`RenderSpec::DEFAULT_THUMB_PX`]).
    pub thumb_px: usize,
    /// Which way the images face (default north-up).
    pub headings: Headings,
}

impl RenderSpec {
    /// DINOv2's input size.
    pub const DEFAULT_IMAGE_PX: usize = 518;
    /// Largest camera jitter along each axis, in centimetres (as `synth --jitter-cm` takes it).
    pub const DEFAULT_JITTER_CM: f64 = 3.0;
    pub const DEFAULT_JPEG_QUALITY: u8 = 90;
    pub const DEFAULT_THUMB_PX: usize = 1024;

    /// The synthetic site's layout defaults (seed, grid, size, footprint), rendered at
    /// DINOv2's input size.
    pub fn new(kind: SiteKind) -> Self {
        let layout = SyntheticSpec::new(kind);
        Self {
            kind,
            seed: layout.seed,
            grid: layout.grid,
            site_m: layout.site_m,
            image_px: Self::DEFAULT_IMAGE_PX,
            footprint_cells: layout.footprint_cells,
            jitter_m: Self::DEFAULT_JITTER_CM / 100.0,
            jpeg_quality: Self::DEFAULT_JPEG_QUALITY,
            thumb_px: Self::DEFAULT_THUMB_PX,
            headings: Headings::default(),
        }
    }

    /// Bytes of the orthomosaic canvas and its label raster (RGB plus one label byte per
    /// pixel), the render's largest buffers, computed in f64 so that no setting overflows;
    /// the settings are checked first.
    pub fn canvas_bytes(&self) -> Result<u128> {
        self.validate()?;
        let (n, margin, _) = self.extent_px();
        let side = n + 2.0 * margin;
        Ok((side * side * 4.0).min(u128::MAX as f64) as u128)
    }

    /// The grid's extent `n`, the canvas margin and the north-up margin, in pixels, as
    /// [`Geometry`] lays them out; in f64, so that the estimate of settings too large to
    /// render cannot overflow. A turned image reaches its half diagonal from its centre,
    /// and one pixel more for the bilinear sampling.
    fn extent_px(&self) -> (f64, f64, f64) {
        let cell_m = self.site_m / self.grid as f64;
        let nominal_ppm = self.image_px as f64 / (cell_m * self.footprint_cells as f64);
        let n = (self.site_m * nominal_ppm).round().max(self.grid as f64);
        let ppm = n / self.site_m;
        let reach = |half: f64| half + (self.jitter_m * ppm).ceil() + 2.0;
        let north_up = reach((self.image_px / 2) as f64);
        let margin = match self.headings {
            Headings::NorthUp => north_up,
            Headings::Varied => {
                reach((self.image_px as f64 * std::f64::consts::FRAC_1_SQRT_2).ceil() + 1.0)
            }
        };
        (n, margin, north_up)
    }

    fn validate(&self) -> Result<()> {
        if self.grid < 2 {
            return Err(Error::config("grid", self.grid, "must be ≥ 2"));
        }
        if !(self.site_m.is_finite() && self.site_m > 0.0) {
            return Err(Error::config(
                "site_m",
                self.site_m,
                "must be a finite number > 0",
            ));
        }
        let cell_m = self.site_m / self.grid as f64;
        if !(0.01..=100.0).contains(&cell_m) {
            return Err(Error::config(
                "site_m",
                self.site_m,
                format!(
                    "makes cells of {} m over a grid of {}; a cell must be 1 cm to 100 m",
                    crate::error::compact_number(cell_m.to_string()),
                    self.grid
                ),
            ));
        }
        if !(16..=4096).contains(&self.image_px) {
            return Err(Error::config(
                "image_px",
                self.image_px,
                "must be in 16..=4096",
            ));
        }
        if self.footprint_cells < 1 {
            return Err(Error::config(
                "footprint_cells",
                self.footprint_cells,
                "must be ≥ 1",
            ));
        }
        let half_cell = self.site_m / self.grid as f64 / 2.0;
        if !(self.jitter_m.is_finite() && (0.0..half_cell).contains(&self.jitter_m)) {
            return Err(Error::config(
                "jitter_m",
                self.jitter_m,
                format!("must be ≥ 0 and under half a cell ({half_cell:.4} m)"),
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(Error::config(
                "jpeg_quality",
                self.jpeg_quality,
                "must be in 1..=100",
            ));
        }
        if self.thumb_px < 16 {
            return Err(Error::config("thumb_px", self.thumb_px, "must be ≥ 16"));
        }
        Ok(())
    }
}

/// What a render produced.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub dir: PathBuf,
    /// Side of the orthomosaic and label raster in pixels (the grid extent).
    pub ortho_px: usize,
    pub px_per_m: f64,
    pub images: usize,
    pub colonies: usize,
    /// Seconds spent in each phase, in order.
    pub timings: Vec<(&'static str, f64)>,
}

/// The pixel geometry of a render: the grid extent is `n` px at `ppm` px/m, inside a canvas
/// with a margin of `margin` px on every side (`north_up_margin` where the images are not
/// turned, which anchors the lattice of smooth fields).
pub(super) struct Geometry {
    pub(super) n: usize,
    pub(super) ppm: f64,
    pub(super) margin: usize,
    pub(super) north_up_margin: usize,
    pub(super) side: usize,
}

impl Geometry {
    /// Both extents are whole numbers of pixels, so the casts are exact for any canvas
    /// that fits in memory.
    fn new(spec: &RenderSpec) -> Geometry {
        let (n, margin, north_up) = spec.extent_px();
        let (n, margin) = (n as usize, margin as usize);
        Geometry {
            n,
            ppm: n as f64 / spec.site_m,
            margin,
            north_up_margin: north_up as usize,
            side: n + 2 * margin,
        }
    }
    /// Metres (crate frame) of a canvas pixel's centre along one axis.
    pub(super) fn metres(&self, i: usize) -> f64 {
        (i as f64 - self.margin as f64 + 0.5) / self.ppm
    }
}

/// Renders the site directory into `out` (created if missing; files are overwritten).
pub fn render_site(spec: &RenderSpec, out: &Path) -> Result<Rendered> {
    render_site_with(spec, out, None)
}

/// A camera of a render: a row of its `cameras.csv`.
pub use crate::site::manifest::Camera;

/// What a render drew, for writers of more files into the site: the orthomosaic and
/// label raster over the grid extent, and the cameras with their images' geometry.
pub struct Surface<'a> {
    pub spec: &'a RenderSpec,
    /// In `cameras.csv`'s order.
    pub cameras: Vec<Camera>,
    geo: &'a Geometry,
    rgb: &'a [u8],
    labels: &'a [u8],
    shots: &'a [Shot],
}

impl Surface<'_> {
    /// Side of the orthomosaic and label raster in pixels.
    pub fn ortho_px(&self) -> usize {
        self.geo.n
    }
    pub fn px_per_m(&self) -> f64 {
        self.geo.ppm
    }
    /// Row `j` (from the north) of the orthomosaic: RGB, [`Self::ortho_px`] pixels.
    pub fn ortho_row(&self, j: usize) -> &[u8] {
        let g = self.geo;
        let start = ((g.margin + j) * g.side + g.margin) * 3;
        &self.rgb[start..start + g.n * 3]
    }
    /// Row `j` (from the north) of the label raster (`labels.png`).
    pub fn label_row(&self, j: usize) -> &[u8] {
        let g = self.geo;
        let start = (g.margin + j) * g.side + g.margin;
        &self.labels[start..start + g.n]
    }
    /// The label under the centre of pixel (`u`, `v`) of camera `index`'s image: the label
    /// raster's pixel that holds the point of the ground that pixel shows (the label
    /// raster extends past the grid, so every image pixel has one).
    pub fn label_under(&self, index: usize, u: usize, v: usize) -> u8 {
        let (cx, cy) = self.shots[index].canvas_point(self.spec.image_px, u, v);
        let g = self.geo;
        let clamp = |p: f64| (p.floor().max(0.0) as usize).min(g.side - 1);
        self.labels[clamp(cy) * g.side + clamp(cx)]
    }
}

/// What [`render_site_with`] calls with the surface it drew.
pub type SurfaceWriter<'w> = dyn FnMut(&Surface) -> Result<()> + 'w;

/// Renders the site directory into `out`, as [`render_site`], and, where `extra` is given,
/// calls it with what was drawn once the images are written and before `cameras.csv` and
/// `site.toml`, so that what it writes is in place when the site is complete.
pub fn render_site_with(
    spec: &RenderSpec,
    out: &Path,
    extra: Option<&mut SurfaceWriter>,
) -> Result<Rendered> {
    spec.validate()?;
    let mut synth = SyntheticSpec::new(spec.kind);
    synth.seed = spec.seed;
    synth.grid = spec.grid;
    synth.site_m = spec.site_m;
    synth.footprint_cells = spec.footprint_cells;
    let plan = GroundPlan::new(&synth);
    let geo = Geometry::new(spec);
    let image_dir = out.join("images");
    std::fs::create_dir_all(&image_dir)
        .map_err(|e| Error::io("create directory", &image_dir, e))?;

    let mut laps = crate::util::laps::Laps::start();
    let (rgb, labels) = paint(spec, &plan, &geo);
    laps.lap("paint");
    write_rasters(spec, &geo, &rgb, &labels, out)?;
    laps.lap("rasters");
    let cameras = place_cameras(spec, &geo);
    write_images(spec, &geo, &rgb, &cameras, &image_dir)?;
    laps.lap("images");
    if let Some(extra) = extra {
        extra(&Surface {
            spec,
            cameras: cameras
                .iter()
                .enumerate()
                .map(|(i, s)| s.camera(spec, &geo, i))
                .collect(),
            geo: &geo,
            rgb: &rgb,
            labels: &labels,
            shots: &cameras,
        })?;
        laps.lap("export");
    }
    drop(labels);
    // site.toml last: a directory that has one is complete.
    write_atomic(
        &out.join("cameras.csv"),
        cameras_csv(spec, &geo, &cameras).as_bytes(),
    )?;
    write_atomic(&out.join("site.toml"), site_toml(spec).as_bytes())?;
    Ok(Rendered {
        dir: out.to_path_buf(),
        ortho_px: geo.n,
        px_per_m: geo.ppm,
        images: cameras.len(),
        colonies: plan.colonies().len(),
        timings: laps.into_phases(),
    })
}

/// The canvas: RGB and labels, row-major from the north-west corner of the margin.
fn paint(spec: &RenderSpec, plan: &GroundPlan, geo: &Geometry) -> (Vec<u8>, Vec<u8>) {
    let seed = mix64(spec.seed ^ 0x005E_ED0F_0A11);
    let side = geo.side;
    // The look of the seafloor drifts across the site: strongly at sparse, little at uniform.
    // (At drift it is the habitats that change from west to east, not so much the light.)
    let drift = match spec.kind {
        SiteKind::Sparse => 0.22,
        SiteKind::Uniform => 0.07,
        SiteKind::Patchy => 0.1,
        SiteKind::Drift => 0.15,
    };
    let lattice = Lattice::new(plan, geo, seed, drift);
    let colonies = plan.colonies();
    let mut rgb = vec![0u8; side * side * 3];
    let mut labels = vec![0u8; side * side];
    rgb.par_chunks_mut(side * 3)
        .zip(labels.par_chunks_mut(side))
        .enumerate()
        .for_each(|(j, (row, label_row))| {
            let ym = geo.metres(j);
            let near: Vec<(usize, &Colony)> = colonies
                .iter()
                .enumerate()
                .filter(|(_, c)| (c.y - ym).abs() <= COLONY_REACH * c.r)
                .collect();
            let y = ym as f32;
            for i in 0..side {
                let xm = geo.metres(i);
                let x = xm as f32;
                let fields = lattice.at(xm, ym);
                let (h1, h2, w) = habitat_at(seed, &fields[..HABITAT_COUNT], x, y);
                let mut c = habitat_colour(Habitat::ALL[h1], seed, x, y);
                if w > 0.0 {
                    c = lerp(c, habitat_colour(Habitat::ALL[h2], seed, x, y), w);
                }
                let mut label = habitat_label(Habitat::ALL[h1]);
                for &(k, col) in &near {
                    if (col.x - xm).abs() > COLONY_REACH * col.r {
                        continue;
                    }
                    match colony_at(seed, k, col, x, y, c) {
                        Hit::Inside(colour) => {
                            c = colour;
                            label = SPECIES_LABELS[col.species];
                        }
                        Hit::Shadow => c = scale(c, SHADOW),
                        Hit::Miss => {}
                    }
                }
                for ch in 0..3 {
                    row[3 * i + ch] = to_u8(c[ch] * fields[HABITAT_COUNT + ch]);
                }
                label_row[i] = label;
            }
        });
    (rgb, labels)
}
