//! `reefscout import metashape` (a site directory from Metashape's cameras, the
//! orthomosaic, a DEM or an altitude, and a label map or a TagLab project) and `reefscout
//! import coralnet` (a site's clicks files from CoralNet's point annotations).

use super::args::choice;
use crate::import::exemplars::{import_coralnet, CoralnetImport};
use crate::import::reference::Angles;
use crate::import::site::{import_metashape, Floor, MetashapeImport, Role, Truth};
use clap::ArgGroup;
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct ImportArgs {
    #[command(subcommand)]
    pub command: ImportCommand,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum ImportCommand {
    /// Build a site directory from Metashape's cameras, the orthomosaic and, where given, a
    /// label map or a TagLab project.
    Metashape(Box<MetashapeArgs>),
    /// Write a site's clicks files from CoralNet's point annotations (exemplars, not ground
    /// truth).
    Coralnet(CoralnetArgs),
}

#[derive(Debug, Clone, clap::Args)]
#[command(group(ArgGroup::new("seafloor").required(true).args(["dem", "altitude_m"])))]
pub struct MetashapeArgs {
    /// Metashape's camera XML (File → Export → Cameras) or its Export Reference CSV.
    #[arg(long, value_name = "CAMERAS.xml|REFERENCE.csv")]
    pub cameras: PathBuf,
    /// The angles of an Export Reference CSV, as the export chose.
    #[arg(long, value_parser = choice::<Angles>())]
    pub angles: Option<Angles>,
    /// The folder of the survey's images.
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// The orthomosaic GeoTIFF, in a projected or local metric CRS: the site's frame.
    #[arg(long, value_name = "ORTHO.tif")]
    pub ortho: PathBuf,
    /// A DEM GeoTIFF in the orthomosaic's CRS: the seafloor's height under each camera.
    #[arg(long, value_name = "DEM.tif")]
    pub dem: Option<PathBuf>,
    /// Without a DEM: the cameras' height above the seafloor, in metres.
    #[arg(long, value_name = "A")]
    pub altitude_m: Option<f64>,
    /// A colour-coded or palette label map, pixel-aligned with the orthomosaic.
    #[arg(
        long,
        value_name = "MAP.png",
        requires = "legend",
        conflicts_with = "taglab"
    )]
    pub labels: Option<PathBuf>,
    /// The label map's legend, `class,r,g,b`.
    #[arg(long, value_name = "LEGEND.csv", requires = "labels")]
    pub legend: Option<PathBuf>,
    /// A TagLab project: its label dictionary and one map's regions.
    #[arg(long, value_name = "PROJECT.json")]
    pub taglab: Option<PathBuf>,
    /// Which map of the TagLab project.
    #[arg(long, value_name = "ID", requires = "taglab")]
    pub taglab_map: Option<String>,
    /// The target species among the classes (without it: every class but a background and
    /// the substrate).
    #[arg(long, value_delimiter = ',', value_name = "a,b,c")]
    pub species: Option<Vec<String>>,
    /// The hard-bottom classes, for the Segmentation baseline.
    #[arg(long, value_delimiter = ',', value_name = "d,e")]
    pub substrate: Vec<String>,
    /// Cell side in metres (without it: a third of the median footprint).
    #[arg(long, value_name = "M")]
    pub cell_m: Option<f64>,
    /// The site directory to write (replaced whole).
    #[arg(long, value_name = "SITE")]
    pub out: PathBuf,
}

#[derive(Debug, Clone, clap::Args)]
pub struct CoralnetArgs {
    /// CoralNet's annotation export (Name, Row, Column, Label or Label code).
    #[arg(long, value_name = "ANNOTATIONS.csv")]
    pub annotations: PathBuf,
    /// The site directory whose clicks/ folder gets the files.
    #[arg(long, value_name = "SITE")]
    pub site: PathBuf,
    /// CoralNet's label codes to species names, `code,species`.
    #[arg(long, value_name = "CODES.csv")]
    pub label_map: Option<PathBuf>,
}

pub fn run(args: &ImportArgs) -> anyhow::Result<()> {
    match &args.command {
        ImportCommand::Metashape(a) => metashape(a),
        ImportCommand::Coralnet(a) => coralnet(a),
    }
}

/// A word as a shell reads it back.
fn shell_word(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./,:=+@%-".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The command line that `args` stands for, every flag given.
fn made_by(a: &MetashapeArgs) -> String {
    let mut words = vec!["reefscout".to_string(), "import".into(), "metashape".into()];
    let mut flag = |name: &str, value: String| {
        words.push(name.to_string());
        words.push(shell_word(&value));
    };
    let path = |p: &PathBuf| p.display().to_string();
    flag("--cameras", path(&a.cameras));
    if let Some(x) = a.angles {
        flag("--angles", x.name().to_string());
    }
    flag("--images", path(&a.images));
    flag("--ortho", path(&a.ortho));
    if let Some(d) = &a.dem {
        flag("--dem", path(d));
    }
    if let Some(x) = a.altitude_m {
        flag("--altitude-m", x.to_string());
    }
    if let Some(l) = &a.labels {
        flag("--labels", path(l));
    }
    if let Some(l) = &a.legend {
        flag("--legend", path(l));
    }
    if let Some(t) = &a.taglab {
        flag("--taglab", path(t));
    }
    if let Some(m) = &a.taglab_map {
        flag("--taglab-map", m.clone());
    }
    if let Some(s) = &a.species {
        flag("--species", s.join(","));
    }
    if !a.substrate.is_empty() {
        flag("--substrate", a.substrate.join(","));
    }
    if let Some(c) = a.cell_m {
        flag("--cell-m", c.to_string());
    }
    flag("--out", path(&a.out));
    words.join(" ")
}

fn metashape(a: &MetashapeArgs) -> anyhow::Result<()> {
    let floor = match (&a.dem, a.altitude_m) {
        (Some(d), _) => Floor::Dem(d.clone()),
        (None, Some(m)) => Floor::Altitude(m),
        (None, None) => unreachable!("clap requires --dem or --altitude-m"),
    };
    let truth = match (&a.labels, &a.legend, &a.taglab) {
        (Some(map), Some(legend), _) => Some(Truth::Legend {
            map: map.clone(),
            legend: legend.clone(),
        }),
        (_, _, Some(project)) => Some(Truth::TagLab {
            project: project.clone(),
            map: a.taglab_map.clone(),
        }),
        _ => None,
    };
    let cfg = MetashapeImport {
        cameras: a.cameras.clone(),
        angles: a.angles,
        images: a.images.clone(),
        ortho: a.ortho.clone(),
        floor,
        truth,
        species: a.species.clone(),
        substrate: a.substrate.clone(),
        cell_m: a.cell_m,
        out: a.out.clone(),
        made_by: made_by(a),
    };
    let s = import_metashape(&cfg, &mut |n| eprintln!("{n}"))?;
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    let g = &s.grid;
    println!(
        "imported {} images into {}: {} cols × {} rows of {} m{} (median footprint {:.3} m), {} offset ({}, {})",
        s.placed,
        s.out.display(),
        g.cols,
        g.rows,
        g.cell_m,
        if s.default_cell { ", a third of the median footprint" } else { "" },
        s.median_footprint_m,
        s.crs,
        s.offset.0,
        s.offset.1
    );
    let total: usize = s.skipped.iter().map(|(_, v)| v.len()).sum();
    if total > 0 {
        println!("left out {total} cameras:");
        for (why, labels) in &s.skipped {
            let shown: Vec<&str> = labels.iter().take(20).map(String::as_str).collect();
            let more = if labels.len() > 20 {
                format!(", and {} more", labels.len() - 20)
            } else {
                String::new()
            };
            println!("  {why}: {}: {}{more}", labels.len(), shown.join(", "));
        }
    }
    if let Some((w, h)) = s.labels_px {
        println!("ground truth: labels.png {w} × {h} px");
        for c in &s.classes {
            let role = match c.role {
                Role::Species => "species",
                Role::Habitat => "habitat",
                Role::Background => "background (0)",
            };
            println!(
                "  {} ({:?}) = {}: {role}, {} px",
                c.slug, c.display, c.value, c.pixels
            );
        }
    } else {
        println!("no ground truth: the site serves the vehicle and the label page, not rewards");
    }
    let phases: Vec<String> = s
        .phases
        .iter()
        .map(|(what, secs)| format!("{what} {secs:.1} s"))
        .collect();
    println!("time: {}", phases.join(", "));
    Ok(())
}

fn coralnet(a: &CoralnetArgs) -> anyhow::Result<()> {
    let cfg = CoralnetImport {
        annotations: a.annotations.clone(),
        site: a.site.clone(),
        label_map: a.label_map.clone(),
    };
    let s = import_coralnet(&cfg, &mut |n| eprintln!("{n}"))?;
    println!("wrote clicks files into {}:", s.clicks_dir.display());
    for sp in &s.species {
        println!(
            "  {}: {} points on {} images; {}.json is {} ({} points){}",
            sp.species,
            sp.points,
            sp.images,
            sp.species,
            sp.default_image,
            sp.default_points,
            if sp.replaced_default {
                ", replacing the one there"
            } else {
                ""
            }
        );
    }
    if s.outside_crop > 0 {
        println!("dropped {} points outside the model's crop", s.outside_crop);
    }
    if !s.unknown_images.is_empty() {
        let n: usize = s.unknown_images.iter().map(|u| u.1).sum();
        let names: Vec<&str> = s
            .unknown_images
            .iter()
            .take(10)
            .map(|u| u.0.as_str())
            .collect();
        let more = if s.unknown_images.len() > 10 {
            ", …"
        } else {
            ""
        };
        println!(
            "dropped {n} points on {} images that are not cameras of the site: {}{more}",
            s.unknown_images.len(),
            names.join(", ")
        );
    }
    println!(
        "CoralNet points are not masks: these are exemplars for --exemplars, not ground truth"
    );
    Ok(())
}
