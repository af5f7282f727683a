//! `reefscout site check DIR [--json]`: loads a site directory, validates everything a
//! survey replay will need (manifest, cameras, labels, image files and, where one exists,
//! the embedding store's image list), and summarises the grid, coverage holes and ground
//! truth for people or, with `--json`, for scripts.

use crate::site::manifest::SiteDir;
use crate::Result;
use serde::ser::{Serialize, SerializeMap, Serializer};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, clap::Args)]
pub struct SiteArgs {
    #[command(subcommand)]
    pub command: SiteCommand,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum SiteCommand {
    /// Validate a site directory and summarise its grid, images, holes and ground truth.
    Check(CheckArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct CheckArgs {
    /// The site directory (holding site.toml).
    pub dir: PathBuf,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &SiteArgs) -> anyhow::Result<()> {
    match &args.command {
        SiteCommand::Check(a) => check(a),
    }
}

/// Whether the configured store exists and, if so, how many images it holds.
enum StoreState {
    Absent,
    Present { images: usize },
}

/// Everything `site check` reports.
pub struct CheckSummary {
    pub site: SiteDir,
    pub holes: Vec<usize>,
    pub gt_total: Vec<u64>,
    pub warnings: Vec<String>,
    store: StoreState,
}

/// Loads and validates a site directory as `site check` does.
pub fn check_site(dir: &Path) -> Result<CheckSummary> {
    let site = SiteDir::load(dir)?;
    site.check_images()?;
    let store = if site.store_path.is_file() {
        let names = store_image_names(&site.store_path)?;
        site.store_order(&names, &site.store_path)?;
        StoreState::Present {
            images: names.len(),
        }
    } else {
        StoreState::Absent
    };
    Ok(CheckSummary {
        holes: site.hole_cells(),
        gt_total: site.gt_total(),
        warnings: site.warnings(),
        site,
        store,
    })
}

fn check(args: &CheckArgs) -> anyhow::Result<()> {
    let summary = check_site(&args.dir)?;
    if args.json {
        println!("{}", serde_json::to_string(&JsonSummary(&summary))?);
    } else {
        print!("{}", human(&summary));
    }
    Ok(())
}

fn human(s: &CheckSummary) -> String {
    let site = &s.site;
    let g = &site.grid;
    let mut out = format!("site {} ({})\n", site.name, site.dir.display());
    out += &format!(
        "grid: {} rows × {} cols of {} m, south-west corner ({}, {}), {} m × {} m\n",
        g.rows,
        g.cols,
        g.cell_m,
        site.origin.0,
        site.origin.1,
        g.cols as f64 * g.cell_m,
        g.rows as f64 * g.cell_m
    );
    out += &format!(
        "labels: {} ({} × {} px)\n",
        site.labels.path.display(),
        site.labels.width,
        site.labels.height
    );
    let (lo, hi) = site
        .cameras
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), c| {
            (lo.min(c.footprint_m), hi.max(c.footprint_m))
        });
    out += &format!(
        "images: {} in {}, footprint {lo}..{hi} m, all present\n",
        site.cameras.len(),
        site.image_dir.display()
    );
    let covering = crate::site::Covering::new(&site.grid, &site.images);
    let turned = site.cameras.iter().filter(|c| c.heading_deg != 0.0).count();
    out += &format!(
        "overlap: {:.1} images cover a covered cell's centre on average; {turned} of {} images turned from north-up\n",
        covering.mean_overlap(),
        site.cameras.len()
    );
    if let Some(g) = &site.georef {
        out += &format!(
            "georef: {} + offset ({}, {})\n",
            g.crs, g.offset.0, g.offset.1
        );
    }
    let holes: Vec<String> = s
        .holes
        .iter()
        .take(10)
        .map(|&c| format!("({}, {})", c / g.cols, c % g.cols))
        .collect();
    let more = if s.holes.len() > 10 { ", …" } else { "" };
    out += &format!(
        "holes: {} cells farther than half a footprint from their candidate image{}{}{more}\n",
        s.holes.len(),
        if holes.is_empty() { "" } else { ": " },
        holes.join(", ")
    );
    out += "ground truth (label pixels):\n";
    for ((name, v), total) in site
        .species
        .iter()
        .zip(&site.species_labels)
        .zip(&s.gt_total)
    {
        out += &format!("  {name} (label {v}): {total}\n");
    }
    match &site.hard_labels {
        Some(h) => {
            let v: Vec<String> = h.iter().map(|v| v.to_string()).collect();
            out += &format!("hard substrate labels: {}\n", v.join(", "));
        }
        None => out += "hard substrate labels: none given, so no patch is hard substrate\n",
    }
    match s.store {
        StoreState::Absent => {
            out += &format!(
                "embedding store: {} not found (make it with `reefscout embed`)\n",
                site.store_path.display()
            )
        }
        StoreState::Present { images } => {
            out += &format!(
                "embedding store: {} ({images} images), holds every camera image\n",
                site.store_path.display()
            )
        }
    }
    for w in &s.warnings {
        out += &format!("warning: {w}\n");
    }
    out
}

/// The `--json` summary: the keys in its order, then extras.
struct JsonSummary<'a>(&'a CheckSummary);

/// Species to pixel totals, in species order.
struct Totals<'a>(&'a [String], &'a [u64]);

impl Serialize for Totals<'_> {
    fn serialize<S: Serializer>(&self, ser: S) -> std::result::Result<S::Ok, S::Error> {
        let mut m = ser.serialize_map(Some(self.0.len()))?;
        for (name, total) in self.0.iter().zip(self.1) {
            m.serialize_entry(name, total)?;
        }
        m.end()
    }
}

impl Serialize for JsonSummary<'_> {
    fn serialize<S: Serializer>(&self, ser: S) -> std::result::Result<S::Ok, S::Error> {
        let s = self.0;
        let site = &s.site;
        let cols = site.grid.cols;
        let candidate: Vec<&[usize]> = site.candidate.chunks(cols).collect();
        let hole_cells: Vec<[usize; 2]> = s.holes.iter().map(|&c| [c / cols, c % cols]).collect();
        let mut m = ser.serialize_map(None)?;
        m.serialize_entry("rows", &site.grid.rows)?;
        m.serialize_entry("cols", &cols)?;
        m.serialize_entry("images", &site.cameras.len())?;
        m.serialize_entry("holes", &s.holes.len())?;
        m.serialize_entry("gt_total", &Totals(&site.species, &s.gt_total))?;
        m.serialize_entry("candidate", &candidate)?;
        m.serialize_entry("name", &site.name)?;
        m.serialize_entry("hole_cells", &hole_cells)?;
        m.serialize_entry("hard_labels", &site.hard_labels)?;
        let store = match s.store {
            StoreState::Absent => None,
            StoreState::Present { images } => Some(images),
        };
        m.serialize_entry("store_images", &store)?;
        m.serialize_entry("warnings", &s.warnings)?;
        m.end()
    }
}

/// The image names of an embedding store, read through the memory-mapped store file.
fn store_image_names(path: &Path) -> Result<Vec<String>> {
    Ok(crate::store::file::StoreFile::open(path)?
        .meta()
        .job
        .images
        .clone())
}
