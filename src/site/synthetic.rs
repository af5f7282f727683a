//! The embedded default: a seeded synthetic reef that needs no downloads.
//!
//! Two sites follow the paper's account of St. John, USVI:
//! - `sparse` (like Yawzi Point): a fringing hard-bottom zone along the south side, with a
//!   sand and seagrass plain to the north broken by bare rock; each species clusters in its
//!   own part of the hard bottom, and the look of the seafloor drifts strongly across the
//!   site.
//! - `uniform` (like Tektite): a spur-and-groove mosaic in which every habitat, and so every
//!   species, recurs in patches over the whole site; the look drifts little.
//!
//! Two more test the paper's stated limits (they are not in the demo's default):
//! - `patchy`: four hard-bottom reef patches, each about 2.5 camera footprints across, in a
//!   plain of sand and seagrass; the gaps between patches are at least 3 footprints wide and
//!   hold neither target nor context, and every species lives on more than one patch (the
//!   greedy planner "cannot cross large featureless gaps").
//! - `drift`: each species' habitat changes from west to east, and the east's habitats do
//!   not occur in the west, so the context of any one image covers only part of a species'
//!   range (the case for updating the context buffer).
//!
//! The seafloor is a raster at patch resolution. Each raster cell has a habitat drawn from
//! smooth habitat fields, a coverage by each species' colonies (clustered discs whose
//! density follows the species' preferred habitats), and a base embedding:
//! `a·mean + b·habitat + g·style(x) + t·texture`, where `style(x)` is a smooth field of
//! directions (light, depth, algal film) and `texture` is per cell. A colony replaces the
//! habitat part in proportion to its coverage. Each image patch is the base embedding of the
//! raster cell under it plus per-image view noise, so overlapping images agree. Cosines land
//! in DINOv2-like ranges: near 0 for unrelated patches, 0.2–0.6 within a habitat or a
//! neighbourhood, and 0.4–0.7 between colonies of one species.

use super::{candidate_images, Covering, Grid, ImageMeta, Site};
use crate::store::PatchStore;
use crate::util::seeds::stream;
use crate::{Error, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Which embedded site.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SiteKind {
    Sparse,
    Uniform,
    /// Reef patches across wide featureless gaps.
    Patchy,
    /// Habitat associations that change from west to east.
    Drift,
}

impl SiteKind {
    pub fn name(self) -> &'static str {
        match self {
            SiteKind::Sparse => "sparse",
            SiteKind::Uniform => "uniform",
            SiteKind::Patchy => "patchy",
            SiteKind::Drift => "drift",
        }
    }
    /// The kind named `name` (as [`Self::name`] spells it).
    pub fn from_name(name: &str) -> Option<SiteKind> {
        <Self as crate::util::choice::Choice>::from_choice_name(name)
    }
    /// Every embedded site.
    pub const ALL: [SiteKind; 4] = [
        SiteKind::Sparse,
        SiteKind::Uniform,
        SiteKind::Patchy,
        SiteKind::Drift,
    ];
    /// The two sites shaped like the paper's (the demo's default).
    pub const PAPER: [SiteKind; 2] = [SiteKind::Sparse, SiteKind::Uniform];
}

crate::util::choice::named_choice!(SiteKind, {
    SiteKind::Sparse => "",
    SiteKind::Uniform => "",
    SiteKind::Patchy => "Reef patches across wide featureless gaps",
    SiteKind::Drift => "Habitat associations that change from west to east",
});

/// The three target species, in the order of every per-species array.
pub const SPECIES: [&str; 3] = ["gorgonia", "orbicella", "antillogorgia"];

/// Habitats of the model; the first three are soft bottom, the rest hard substrate.
/// Rock is hard but favoured by no target (except at `drift`, where Orbicella takes to it
/// in the east), so hard substrate is not the targets' habitat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Habitat {
    Sand = 0,
    Seagrass = 1,
    Rubble = 2,
    Pavement = 3,
    Reef = 4,
    Sponge = 5,
    /// Bare bedrock and boulders: hard substrate that no target species favours.
    Rock = 6,
}
const HABITATS: usize = 7;
/// How many habitats the model has (the length of [`Habitat::ALL`]).
pub const HABITAT_COUNT: usize = HABITATS;

impl Habitat {
    pub fn is_hard(self) -> bool {
        matches!(
            self,
            Habitat::Pavement | Habitat::Reef | Habitat::Sponge | Habitat::Rock
        )
    }
    /// Every habitat, in index order.
    pub const ALL: [Habitat; HABITATS] = [
        Habitat::Sand,
        Habitat::Seagrass,
        Habitat::Rubble,
        Habitat::Pavement,
        Habitat::Reef,
        Habitat::Sponge,
        Habitat::Rock,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Habitat::Sand => "sand",
            Habitat::Seagrass => "seagrass",
            Habitat::Rubble => "rubble",
            Habitat::Pavement => "pavement",
            Habitat::Reef => "reef",
            Habitat::Sponge => "sponge",
            Habitat::Rock => "rock",
        }
    }
    fn from_index(i: usize) -> Habitat {
        Self::ALL[i]
    }
}

/// How a synthetic site is built. Defaults give the paper's geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSpec {
    pub kind: SiteKind,
    /// Seeds layout, colonies and noise (default 0).
    pub seed: u64,
    /// Cells per side of the square grid (default [`SyntheticSpec::DEFAULT_GRID`]).
    pub grid: usize,
    /// Side of the site in metres (default [`SyntheticSpec::DEFAULT_SITE_M`]).
    pub site_m: f64,
    /// Patches per side of each image (default [`SyntheticSpec::DEFAULT_PATCH_SIDE`]).
    pub patch_side: usize,
    /// Embedding dimension (default [`VIT_B_DIM`]).
    pub dim: usize,
    /// Image footprint in cells per side (default [`SyntheticSpec::DEFAULT_FOOTPRINT_CELLS`]).
    pub footprint_cells: usize,
}

/// The embedding dimension of ViT-B/14 (DINOv2-base): [`SyntheticSpec::new`]'s default.
pub const VIT_B_DIM: usize = 768;
/// The embedding dimension of ViT-S/14 (DINOv2-small): the default of `demo --dim` and of
/// an experiment file's synthetic `[[site]]` (half ViT-B's memory).
pub const VIT_S_DIM: usize = 384;

impl SyntheticSpec {
    /// The paper's sites: 30 cells per side over 20 m.
    pub const DEFAULT_GRID: usize = 30;
    pub const DEFAULT_SITE_M: f64 = 20.0;
    /// DINOv2 at 518 px with 14 px patches.
    pub const DEFAULT_PATCH_SIDE: usize = 37;
    /// One camera footprint.
    pub const DEFAULT_FOOTPRINT_CELLS: usize = 3;

    pub fn new(kind: SiteKind) -> Self {
        Self {
            kind,
            seed: 0,
            grid: Self::DEFAULT_GRID,
            site_m: Self::DEFAULT_SITE_M,
            patch_side: Self::DEFAULT_PATCH_SIDE,
            dim: VIT_B_DIM,
            footprint_cells: Self::DEFAULT_FOOTPRINT_CELLS,
        }
    }
}

// Weights of the embedding's parts; their squares are norm² shares (about 0.5 in all).
/// Shared by every patch (cosine floor of unrelated patches, about 0.02).
const MEAN_W: f32 = 0.05;
/// A habitat's identity over the whole site.
const HABITAT_W: f32 = 0.1;
/// A habitat's local variant, which drifts over the style length scale.
const LOCAL_W: f32 = 0.5;
/// A colony's identity.
const SPECIES_W: f32 = 0.6;
/// The local look shared by every habitat (light, depth, algal film).
const STYLE_W: f32 = 0.25;
/// How much of the local style a colony keeps.
const COLONY_STYLE: f32 = 0.5;
/// Exponent of the coverage sharpening `f^γ / (f^γ + (1 − f)^γ)`.
const COVER_GAMMA: i32 = 3;

fn sharpen(f: f32) -> f32 {
    let (a, b) = (f.powi(COVER_GAMMA), (1.0 - f).powi(COVER_GAMMA));
    if a + b > 0.0 {
        a / (a + b)
    } else {
        0.0
    }
}
/// Per raster cell texture, isotropic.
const TEXTURE_W: f32 = 0.2;
/// Per image patch view noise, isotropic.
const VIEW_W: f32 = 0.15;
/// Seed of the appearance model, shared by both sites so a habitat looks alike in both.
const APPEARANCE_SEED: u64 = 0xDEE9_5EA5;
/// Pixels per metre of the camera (518 px over a 2 m footprint).
const PX_PER_M: f64 = 259.0;

/// A smooth field as a sum of Gaussian bumps `(x, y, sigma, amplitude)`.
#[derive(Debug, Clone, Default)]
struct Field(Vec<(f64, f64, f64, f64)>);

impl Field {
    fn at(&self, x: f64, y: f64) -> f64 {
        self.0
            .iter()
            .map(|&(cx, cy, s, a)| {
                a * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp()
            })
            .sum()
    }
}

/// Per species: radius range of a colony (m), clusters, colonies per cluster, cluster spread
/// (m), and preference weight per habitat.
struct SpeciesModel {
    radius: (f64, f64),
    clusters: usize,
    per_cluster: f64,
    spread: f64,
    prefers: [f64; HABITATS],
}

fn species_models() -> [SpeciesModel; 3] {
    [
        // Gorgonia ventalina, sea fan: hard pavement and sponge gardens.
        SpeciesModel {
            radius: (0.10, 0.25),
            clusters: 14,
            per_cluster: 4.0,
            spread: 0.6,
            prefers: [0.0, 0.0, 0.05, 1.0, 0.15, 0.7, 0.0],
        },
        // Orbicella annularis, boulder star coral: reef framework.
        SpeciesModel {
            radius: (0.15, 0.35),
            clusters: 12,
            per_cluster: 3.0,
            spread: 0.5,
            prefers: [0.0, 0.0, 0.0, 0.15, 1.0, 0.2, 0.0],
        },
        // Antillogorgia, sea plumes: rubble and the edge of the pavement.
        SpeciesModel {
            radius: (0.07, 0.18),
            clusters: 16,
            per_cluster: 5.0,
            spread: 0.7,
            prefers: [0.0, 0.05, 1.0, 0.5, 0.0, 0.3, 0.0],
        },
    ]
}

/// Habitat fields and the style length scale of a site.
struct Layout {
    habitat: [Field; HABITATS],
    style_scale_m: f64,
    style_centres: usize,
}

fn layout(kind: SiteKind, rng: &mut ChaCha8Rng, site_m: f64) -> Layout {
    let s = site_m / 20.0;
    match kind {
        SiteKind::Sparse => {
            let f = |v: &[(f64, f64, f64, f64)]| {
                Field(
                    v.iter()
                        .map(|&(x, y, r, a)| (x * s, y * s, r * s, a))
                        .collect(),
                )
            };
            Layout {
                habitat: [
                    f(&[(10.0, 1.0, 6.0, 1.0), (17.0, 7.0, 3.0, 0.8)]),
                    f(&[(4.0, 4.0, 3.5, 1.0), (14.0, 3.0, 3.0, 0.8)]),
                    f(&[
                        (3.0, 10.5, 2.5, 0.9),
                        (10.0, 10.0, 2.5, 0.9),
                        (17.0, 11.0, 2.0, 0.8),
                    ]),
                    f(&[(4.0, 16.0, 3.0, 1.0), (9.0, 19.0, 2.5, 0.9)]),
                    f(&[(15.5, 16.0, 2.5, 1.0), (19.0, 19.5, 2.0, 0.9)]),
                    f(&[(2.0, 19.0, 2.0, 0.9), (8.0, 14.0, 1.8, 0.8)]),
                    f(&[
                        (15.0, 3.5, 2.5, 1.0),
                        (6.0, 7.5, 2.0, 0.9),
                        (11.0, 6.0, 2.0, 0.9),
                    ]),
                ],
                style_scale_m: 2.5 * s,
                style_centres: 24,
            }
        }
        SiteKind::Uniform => {
            let mut bumps = |n: usize, r: (f64, f64)| {
                Field(
                    (0..n)
                        .map(|_| {
                            (
                                rng.random_range(0.0..site_m),
                                rng.random_range(0.0..site_m),
                                rng.random_range(r.0..r.1) * s,
                                rng.random_range(0.7..1.0),
                            )
                        })
                        .collect(),
                )
            };
            Layout {
                habitat: [
                    bumps(10, (1.2, 2.0)),
                    bumps(3, (1.0, 1.6)),
                    bumps(8, (1.0, 1.6)),
                    bumps(9, (1.2, 2.0)),
                    bumps(9, (1.2, 2.0)),
                    bumps(7, (1.0, 1.5)),
                    bumps(4, (1.0, 1.6)),
                ],
                style_scale_m: 3.5 * s,
                style_centres: 18,
            }
        }
        SiteKind::Patchy => patchy_layout(site_m),
        SiteKind::Drift => drift_layout(rng, site_m),
    }
}

/// A field that is `level` everywhere (one bump far wider than the site).
fn level(level: f64, site_m: f64) -> (f64, f64, f64, f64) {
    (site_m / 2.0, site_m / 2.0, 1e4 * site_m, level)
}

/// Sand's level at `patchy` and `drift`: high enough that a habitat with no field of its own
/// keeps a share of about 4·10⁻⁶ (e^(−β·2.5)), so a gap holds no stray reef ground.
const PLAIN_LEVEL: f64 = 2.5;

/// `patchy`: four reef patches at the corners of a square, 13 m apart (site of 20 m), each a
/// core bump and a ring of four bumps 1.4 m out (σ 1 m, amplitude 3.5), about 4.8 m across;
/// sand everywhere at [`PLAIN_LEVEL`] and seagrass meadows in the gaps. Patch habitats:
/// NW reef and pavement, NE pavement and rubble, SW reef and rubble, SE all four (sponge at
/// its core), so each species has two or three patches.
fn patchy_layout(site_m: f64) -> Layout {
    let s = site_m / 20.0;
    let (sand, grass, rubble, pave, reef, sponge) = (0, 1, 2, 3, 4, 5);
    let mut habitat: [Field; HABITATS] = Default::default();
    habitat[sand].0.push(level(PLAIN_LEVEL, site_m));
    for (x, y) in [
        (10.0, 3.5),
        (10.0, 16.5),
        (3.5, 10.0),
        (16.5, 10.0),
        (10.0, 10.0),
    ] {
        habitat[grass].0.push((x * s, y * s, 1.5 * s, 2.8));
    }
    // (centre, core habitat, ring habitats east, south, west, north)
    let patches: [((f64, f64), usize, [usize; 4]); 4] = [
        ((3.5, 3.5), reef, [pave, reef, pave, reef]),
        ((16.5, 3.5), pave, [rubble, pave, rubble, pave]),
        ((3.5, 16.5), reef, [rubble, reef, rubble, rubble]),
        ((16.5, 16.5), sponge, [pave, reef, rubble, pave]),
    ];
    for ((cx, cy), core, ring) in patches {
        habitat[core].0.push((cx * s, cy * s, s, 3.5));
        for (k, h) in ring.into_iter().enumerate() {
            let a = k as f64 * std::f64::consts::FRAC_PI_2;
            let (x, y) = (cx + 1.4 * a.cos(), cy + 1.4 * a.sin());
            habitat[h].0.push((x * s, y * s, s, 3.5));
        }
    }
    Layout {
        habitat,
        style_scale_m: 2.5 * s,
        style_centres: 24,
    }
}

/// `drift`: sand everywhere at [`PLAIN_LEVEL`]; pavement, reef and rubble bumps in the west
/// (x under 42% of the side), sponge, rock and seagrass bumps in the east (x over 58%), each
/// σ 1.2–2 m (site of 20 m) and amplitude 2.8–3.6, seeded.
fn drift_layout(rng: &mut ChaCha8Rng, site_m: f64) -> Layout {
    let s = site_m / 20.0;
    let mut habitat: [Field; HABITATS] = Default::default();
    habitat[0].0.push(level(PLAIN_LEVEL, site_m));
    let west = 0.0..0.42 * site_m;
    let east = 0.58 * site_m..site_m;
    for (h, n, xs) in [
        (3, 5, west.clone()),
        (4, 5, west.clone()),
        (2, 4, west),
        (5, 5, east.clone()),
        (6, 5, east.clone()),
        (1, 4, east),
    ] {
        for _ in 0..n {
            let x = rng.random_range(xs.clone());
            let y = rng.random_range(0.0..site_m);
            let r = rng.random_range(1.2..2.0) * s;
            let a = rng.random_range(2.8..3.6);
            habitat[h].0.push((x, y, r, a));
        }
    }
    Layout {
        habitat,
        style_scale_m: 3.0 * s,
        style_centres: 20,
    }
}

/// Softmax sharpness of the habitat composition.
const COMPOSITION_BETA: f64 = 5.0;

fn composition(layout: &Layout, x: f64, y: f64) -> [f64; HABITATS] {
    let mut c = [0.0; HABITATS];
    for (h, f) in layout.habitat.iter().enumerate() {
        c[h] = COMPOSITION_BETA * f.at(x, y);
    }
    let m = c.iter().copied().fold(f64::MIN, f64::max);
    let mut z = 0.0;
    for v in &mut c {
        *v = (*v - m).exp();
        z += *v;
    }
    c.map(|v| v / z)
}

/// Adds `w·u` where `u` has i.i.d. uniform components of variance `1/dim` (norm ≈ 1).
fn add_noise(out: &mut [f32], w: f32, rng: &mut ChaCha8Rng) {
    let scale = w * (3.0 / out.len() as f32).sqrt();
    for v in out {
        *v += scale * rng.random_range(-1.0f32..1.0);
    }
}

fn random_unit(dim: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut v = vec![0.0; dim];
    add_noise(&mut v, 1.0, rng);
    let inv = crate::store::inverse_norm(&v);
    v.iter_mut().for_each(|x| *x *= inv);
    v
}

/// The appearance model: a mean direction, habitat and species prototypes (with designed
/// similarities between look-alikes), and per style centre a shared style direction and
/// one local variant per habitat. The underlying directions are orthonormal where `dim`
/// allows, so unrelated parts do not correlate by chance.
struct Appearance {
    mean: Vec<f32>,
    habitat: Vec<Vec<f32>>,
    species: Vec<Vec<f32>>,
    style: Vec<Vec<f32>>,
    /// `[habitat][centre]`.
    variant: Vec<Vec<Vec<f32>>>,
}

/// Orthonormalises `vs` in order by modified Gram–Schmidt, as far as `dim` allows; the
/// rest stay random unit vectors.
fn orthonormalise(vs: &mut [Vec<f32>]) {
    let dim = vs.first().map_or(0, |v| v.len());
    for i in 0..vs.len().min(dim) {
        let (done, rest) = vs.split_at_mut(i);
        let v = &mut rest[0];
        for u in done.iter() {
            let dot: f64 = v.iter().zip(u).map(|(a, b)| *a as f64 * *b as f64).sum();
            v.iter_mut()
                .zip(u)
                .for_each(|(a, b)| *a -= (dot * *b as f64) as f32);
        }
        let inv = crate::store::inverse_norm(v);
        v.iter_mut().for_each(|x| *x *= inv);
    }
}

fn appearance(dim: usize, style_centres: usize) -> Appearance {
    let mut rng = stream(APPEARANCE_SEED, 1, dim as u64);
    let fixed = 1 + HABITATS + 3;
    let total = fixed + style_centres * (1 + HABITATS);
    let mut pool: Vec<Vec<f32>> = (0..total).map(|_| random_unit(dim, &mut rng)).collect();
    orthonormalise(&mut pool);
    let base = &pool[1..fixed];
    let mix = |parts: &[(usize, f32)]| {
        let mut v = vec![0.0f32; dim];
        for &(i, w) in parts {
            v.iter_mut().zip(&base[i]).for_each(|(a, b)| *a += w * b);
        }
        let inv = crate::store::inverse_norm(&v);
        v.iter_mut().for_each(|x| *x *= inv);
        v
    };
    let habitat = vec![
        mix(&[(0, 1.0)]),
        mix(&[(1, 0.95), (0, 0.3)]),
        mix(&[(2, 0.85), (3, 0.4), (0, 0.3)]),
        mix(&[(3, 1.0)]),
        mix(&[(4, 0.9), (3, 0.4)]),
        mix(&[(5, 0.9), (4, 0.35)]),
        mix(&[(6, 0.9), (3, 0.3)]),
    ];
    let g = HABITATS;
    let species = vec![
        mix(&[(g, 0.95), (g + 2, 0.12)]),
        mix(&[(g + 1, 0.95), (4, 0.2)]),
        mix(&[(g + 2, 0.95), (g, 0.12)]),
    ];
    let style = pool[fixed..fixed + style_centres].to_vec();
    let variant = (0..HABITATS)
        .map(|h| {
            let start = fixed + style_centres * (1 + h);
            pool[start..start + style_centres].to_vec()
        })
        .collect();
    Appearance {
        mean: pool[0].clone(),
        habitat,
        species,
        style,
        variant,
    }
}

/// A colony disc of one species (metres, x east, y south from the site's north-west corner).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Colony {
    pub x: f64,
    pub y: f64,
    pub r: f64,
    /// Index into [`SPECIES`].
    pub species: usize,
}

/// What a synthetic site is laid out from, before any embedding: its habitat fields and
/// its colony discs. [`generate`] builds embeddings from it and the renderer
/// (`site::render`) draws imagery from it, so both follow one layout.
pub struct GroundPlan {
    layout: Layout,
    colonies: Vec<Colony>,
}

impl GroundPlan {
    /// The plan of `spec`'s site; depends on its kind, seed and side only.
    pub fn new(spec: &SyntheticSpec) -> GroundPlan {
        let mut rng = stream(spec.seed, 0, spec.kind as u64);
        let layout = layout(spec.kind, &mut rng, spec.site_m);
        let colonies = colonies(&layout, spec, &mut rng);
        GroundPlan { layout, colonies }
    }
    /// Per habitat, the score whose softmax is the habitat mixture at (x, y): a habitat's
    /// log-share up to a constant shared by all habitats.
    pub(crate) fn habitat_logits(&self, x: f64, y: f64) -> [f64; HABITATS] {
        let mut c = [0.0; HABITATS];
        for (h, f) in self.layout.habitat.iter().enumerate() {
            c[h] = COMPOSITION_BETA * f.at(x, y);
        }
        c
    }
    /// Length scale (m) over which the site's look drifts.
    pub(crate) fn style_scale_m(&self) -> f64 {
        self.layout.style_scale_m
    }
    pub fn colonies(&self) -> &[Colony] {
        &self.colonies
    }
    /// The habitat mixture at (x, y) (metres, x east, y south from the north-west corner):
    /// each habitat's share, in [`Habitat::ALL`] order, summing to 1.
    pub fn habitat_mixture(&self, x: f64, y: f64) -> [f64; HABITATS] {
        composition(&self.layout, x, y)
    }
}

/// A species' habitat preferences at a site: the species model's, except at `drift`, where
/// each species has a western habitat and an eastern one that the west lacks.
fn site_prefers(kind: SiteKind, species: usize, model: &SpeciesModel) -> [f64; HABITATS] {
    if kind != SiteKind::Drift {
        return model.prefers;
    }
    match species {
        // Gorgonia: pavement in the west, sponge gardens in the east.
        0 => [0.0, 0.0, 0.05, 1.0, 0.15, 1.0, 0.0],
        // Orbicella: reef framework in the west, boulders (rock) in the east.
        1 => [0.0, 0.0, 0.0, 0.15, 1.0, 0.0, 1.0],
        // Antillogorgia: rubble and pavement in the west, seagrass beds in the east.
        _ => [0.0, 0.9, 1.0, 0.5, 0.0, 0.0, 0.0],
    }
}

fn colonies(layout: &Layout, spec: &SyntheticSpec, rng: &mut ChaCha8Rng) -> Vec<Colony> {
    let m = spec.site_m;
    let mut out = Vec::new();
    for (s, model) in species_models().iter().enumerate() {
        let prefers = site_prefers(spec.kind, s, model);
        let density = |x: f64, y: f64| -> f64 {
            let c = composition(layout, x, y);
            c.iter().zip(&prefers).map(|(c, p)| p * c * c).sum()
        };
        let mut placed = 0;
        let mut tries = 0;
        while placed < model.clusters && tries < 100_000 {
            tries += 1;
            let (x, y) = (rng.random_range(0.0..m), rng.random_range(0.0..m));
            if rng.random::<f64>() >= density(x, y) {
                continue;
            }
            placed += 1;
            // Poisson-ish cluster size via geometric draws around the mean.
            let n = 1
                + (0..(2.0 * model.per_cluster) as usize)
                    .filter(|_| rng.random::<f64>() < 0.5)
                    .count();
            for _ in 0..n {
                let (dx, dy) = (
                    rng.random_range(-1.0..1.0) * model.spread,
                    rng.random_range(-1.0..1.0) * model.spread,
                );
                let (cx, cy) = (x + dx, y + dy);
                if !(0.0..m).contains(&cx) || !(0.0..m).contains(&cy) {
                    continue;
                }
                if rng.random::<f64>() < density(cx, cy).sqrt() {
                    let r = rng.random_range(model.radius.0..model.radius.1);
                    out.push(Colony {
                        x: cx,
                        y: cy,
                        r,
                        species: s,
                    });
                }
            }
        }
    }
    out
}

/// The seafloor raster: a margin of one footprint around the site, at patch resolution.
struct Raster {
    origin: f64,
    res: f64,
    side: usize,
    habitat: Vec<Habitat>,
    /// `[cells, species]` coverage in 0..=1.
    cover: Vec<f32>,
    /// `[cells, dim]` base embeddings.
    base: Vec<f32>,
}

impl Raster {
    fn index(&self, x: f64, y: f64) -> usize {
        let ix = (((x - self.origin) / self.res).floor().max(0.0) as usize).min(self.side - 1);
        let iy = (((y - self.origin) / self.res).floor().max(0.0) as usize).min(self.side - 1);
        iy * self.side + ix
    }
    fn centre(&self, i: usize) -> (f64, f64) {
        (
            self.origin + ((i % self.side) as f64 + 0.5) * self.res,
            self.origin + ((i / self.side) as f64 + 0.5) * self.res,
        )
    }
}

fn raster(spec: &SyntheticSpec, layout: &Layout, cols: &[Colony], app: &Appearance) -> Raster {
    let footprint_m = spec.site_m / spec.grid as f64 * spec.footprint_cells as f64;
    let res = footprint_m / spec.patch_side as f64;
    let margin = footprint_m / 2.0 + res;
    let side = ((spec.site_m + 2.0 * margin) / res).ceil() as usize;
    let origin = -margin;
    let n = side * side;
    let dim = spec.dim;
    let blob = 4usize; // raster cells per habitat blob side (~20 cm)
    let blobs = side.div_ceil(blob);
    // Gumbel draws per blob and habitat: argmax(log p + G) samples from the composition.
    let mut grng = stream(spec.seed, 2, 0);
    let gumbel: Vec<f64> = (0..blobs * blobs * HABITATS)
        .map(|_| -(-(grng.random::<f64>().max(1e-12)).ln()).ln())
        .collect();
    let style_centres: Vec<(f64, f64)> = {
        let mut r = stream(spec.seed, 3, 0);
        (0..app.style.len())
            .map(|_| {
                (
                    r.random_range(-margin..spec.site_m + margin),
                    r.random_range(-margin..spec.site_m + margin),
                )
            })
            .collect()
    };
    let ls2 = 2.0 * layout.style_scale_m.powi(2);
    let mut habitat = vec![Habitat::Sand; n];
    let mut cover = vec![0.0f32; n * 3];
    let mut base = vec![0.0f32; n * dim];
    let r0 = Raster {
        origin,
        res,
        side,
        habitat: Vec::new(),
        cover: Vec::new(),
        base: Vec::new(),
    };
    base.par_chunks_mut(dim)
        .zip(habitat.par_iter_mut())
        .zip(cover.par_chunks_mut(3))
        .enumerate()
        .for_each(|(i, ((e, hab), cov))| {
            let (x, y) = r0.centre(i);
            let comp = composition(layout, x, y);
            let b = ((i / side) / blob) * blobs + (i % side) / blob;
            let h = (0..HABITATS)
                .max_by(|&p, &q| {
                    let sp = comp[p].max(1e-300).ln() + gumbel[b * HABITATS + p];
                    let sq = comp[q].max(1e-300).ln() + gumbel[b * HABITATS + q];
                    sp.total_cmp(&sq)
                })
                .unwrap_or(0);
            *hab = Habitat::from_index(h);
            // Colony coverage by 4×4 supersampling.
            for c in cols {
                if (c.x - x).abs() > c.r + res || (c.y - y).abs() > c.r + res {
                    continue;
                }
                let mut inside = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = x + (sx as f64 - 1.5) / 4.0 * res;
                        let py = y + (sy as f64 - 1.5) / 4.0 * res;
                        if (px - c.x).powi(2) + (py - c.y).powi(2) <= c.r * c.r {
                            inside += 1;
                        }
                    }
                }
                cov[c.species] = (cov[c.species] + inside as f32 / 16.0).min(1.0);
            }
            // A patch token is dominated by its majority content: the colony's weight is a
            // sharpened coverage, so a half-covered patch is half colony, a 20% one hardly.
            let covered: f32 = cov.iter().sum::<f32>().min(1.0);
            let total = sharpen(covered);
            let scale = if covered > 0.0 {
                total / cov.iter().sum::<f32>()
            } else {
                0.0
            };
            // The local look: a normalised RBF mixture of the habitat's local directions.
            let weights: Vec<f32> = style_centres
                .iter()
                .map(|&(cx, cy)| (-((x - cx).powi(2) + (y - cy).powi(2)) / ls2).exp() as f32)
                .collect();
            let wn = weights.iter().map(|w| w * w).sum::<f32>().sqrt().max(1e-12);
            let soft = 1.0 - total;
            for (k, v) in e.iter_mut().enumerate() {
                *v = MEAN_W * app.mean[k] + soft * HABITAT_W * app.habitat[h][k];
            }
            // A colony hides the habitat's variant and keeps part of the shared style.
            let style_keep = soft + total * COLONY_STYLE;
            for (j, &w) in weights.iter().enumerate() {
                let w = w / wn;
                if w < 1e-4 {
                    continue;
                }
                let (sd, vd) = (&app.style[j], &app.variant[h][j]);
                let (ws, wv) = (style_keep * w * STYLE_W, soft * w * LOCAL_W);
                for ((v, a), b) in e.iter_mut().zip(sd).zip(vd) {
                    *v += ws * a + wv * b;
                }
            }
            for (sp, c) in cov.iter().enumerate() {
                let w = c * scale * SPECIES_W;
                if w > 0.0 {
                    e.iter_mut()
                        .zip(&app.species[sp])
                        .for_each(|(v, d)| *v += w * d);
                }
            }
            let mut trng = stream(spec.seed, 4, i as u64);
            add_noise(e, TEXTURE_W, &mut trng);
        });
    Raster {
        origin,
        res,
        side,
        habitat,
        cover,
        base,
    }
}

/// Generates one synthetic site.
pub fn generate(spec: &SyntheticSpec) -> Result<Site> {
    if spec.grid < 2 || spec.patch_side < 1 || spec.dim < 1 || spec.footprint_cells < 1 {
        return Err(Error::config(
            "synthetic site",
            format!("{spec:?}"),
            "grid ≥ 2, patch_side ≥ 1, dim ≥ 1, footprint ≥ 1",
        ));
    }
    if !(spec.site_m.is_finite() && spec.site_m > 0.0) {
        return Err(Error::config("site_m", spec.site_m, "must be > 0"));
    }
    let plan = GroundPlan::new(spec);
    let (lay, cols) = (&plan.layout, &plan.colonies);
    let app = appearance(spec.dim, lay.style_centres);
    let ras = raster(spec, lay, cols, &app);

    let grid = Grid {
        rows: spec.grid,
        cols: spec.grid,
        cell_m: spec.site_m / spec.grid as f64,
    };
    let footprint = grid.cell_m * spec.footprint_cells as f64;
    let images: Vec<ImageMeta> = (0..grid.cells())
        .map(|i| ImageMeta::north_up(grid.centre(grid.cell(i)), footprint))
        .collect();
    let ps = spec.patch_side;
    let p = ps * ps;
    let dim = spec.dim;
    let patch_m = footprint / ps as f64;
    let raster_of = |im: &ImageMeta, patch: usize| {
        let (pr, pc) = (patch / ps, patch % ps);
        let x = im.centre.0 - footprint / 2.0 + (pc as f64 + 0.5) * patch_m;
        let y = im.centre.1 - footprint / 2.0 + (pr as f64 + 0.5) * patch_m;
        ras.index(x, y)
    };
    let mut data = vec![0.0f32; images.len() * p * dim];
    data.par_chunks_mut(p * dim)
        .enumerate()
        .for_each(|(i, img)| {
            let mut vrng = stream(spec.seed, 5, i as u64);
            for (patch, out) in img.chunks_exact_mut(dim).enumerate() {
                let r = raster_of(&images[i], patch);
                out.copy_from_slice(&ras.base[r * dim..(r + 1) * dim]);
                add_noise(out, VIEW_W, &mut vrng);
            }
        });
    let mut patch_cover = Vec::with_capacity(images.len() * p * 3);
    let mut hard_substrate = Vec::with_capacity(images.len() * p);
    for im in &images {
        for patch in 0..p {
            let r = raster_of(im, patch);
            let cov = &ras.cover[r * 3..r * 3 + 3];
            patch_cover.extend(cov.iter().map(|c| (c * 255.0).round() as u8));
            hard_substrate.push(ras.habitat[r].is_hard() || cov.iter().sum::<f32>() >= 0.5);
        }
    }
    // Ground truth: the colony area over each cell, from the raster, in camera pixels.
    let mut gt_area = vec![0.0f64; grid.cells() * 3];
    let px_per_cell = (ras.res * PX_PER_M).powi(2);
    for i in 0..ras.side * ras.side {
        let (x, y) = ras.centre(i);
        if !(0.0..spec.site_m).contains(&x) || !(0.0..spec.site_m).contains(&y) {
            continue;
        }
        let cell = grid.index(super::Cell {
            row: ((y / grid.cell_m) as usize).min(grid.rows - 1),
            col: ((x / grid.cell_m) as usize).min(grid.cols - 1),
        });
        for s in 0..3 {
            gt_area[cell * 3 + s] += ras.cover[i * 3 + s] as f64 * px_per_cell;
        }
    }
    let name = spec.kind.name().to_string();
    let store = PatchStore::new(&format!("site {name}"), data, images.len(), p, dim)?;
    let site = Site {
        candidate: candidate_images(&grid, &images),
        covering: Covering::new(&grid, &images),
        name,
        grid,
        images,
        store,
        species: SPECIES.iter().map(|s| s.to_string()).collect(),
        gt_area,
        patch_cover,
        hard_substrate,
    };
    site.validate()?;
    Ok(site)
}
