//! `reefscout simulate`: the survey core replayed over a real site directory. The site's
//! embedding store (made by `reefscout embed`) supplies each camera's patches, the label
//! raster supplies the ground truth, and the outputs match the demo's: `curves.csv`,
//! `summary.json`, and per species a reward plot, a per-cell heatmap and the scatter.

use crate::cli::demo::{run_json, SurveyArgs, TABLE_TIMES};
use crate::embed::preprocess::{load_image, pixel_to_patch};
use crate::report::{self, write_atomic};
use crate::score::backend::{make_engine, BackendChoice};
use crate::sim::{hard_substrate_blocks, run_species, PolicySpec, SimConfig};
use crate::site::manifest::SiteDir;
use crate::site::Site;
use crate::store::file::StoreFile;
use crate::survey::clicks::Clicks;
use crate::survey::context::ContextMode;
use crate::survey::policy::Signal;
use crate::{Error, Result};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    /// Site directory (site.toml, cameras.csv, labels, images, embedding store).
    #[arg(long)]
    pub site: PathBuf,
    /// Target species, as named in site.toml's [ground_truth.species].
    #[arg(long)]
    pub species: String,
    /// Greedy policies, comma-separated: target, ec, target+ec, segmentation,
    /// segmentation+target, each optionally `:fixed` or `:running` (default: both where the
    /// signal uses the context buffer). The lawnmower always runs: it sets the time budget.
    #[arg(long, value_delimiter = ',')]
    pub policies: Vec<String>,
    /// Greedy trials per policy (the paper: 100).
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    /// Scoring backend: wgpu on a hardware GPU, the CPU engine otherwise (auto).
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The operator's clicks: `{"image": "name.jpg", "pixels": [[x, y], …]}` in the original
    /// image's pixel coordinates (column, row; the pixel's centre is used), or
    /// `{"image": …, "patches": [i, …]}`. Without it, clicks are simulated from ground truth.
    #[arg(long)]
    pub exemplars: Option<PathBuf>,
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub survey: SurveyArgs,
    /// Thresholds σ_target,σ_context (the paper's, for DINOv2: 0.3,0.1). Other models need
    /// their own: the descriptor model's unrelated patches reach cosine 0.1 easily.
    #[arg(long, value_delimiter = ',', default_values_t = [0.3f32, 0.1])]
    pub sigma: Vec<f32>,
}

/// Parses `--policies`; empty means every configuration.
pub fn parse_policies(items: &[String]) -> Result<Vec<PolicySpec>> {
    if items.is_empty() {
        return Ok(PolicySpec::all());
    }
    let mut out: Vec<PolicySpec> = Vec::new();
    for item in items.iter().map(|s| s.trim()).filter(|s| !s.is_empty()) {
        let (name, mode) = match item.split_once(':') {
            Some((n, m)) => (n, Some(m)),
            None => (item, None),
        };
        if name == "lawnmower" {
            continue;
        }
        let signal = Signal::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| {
                let known: Vec<&str> = Signal::ALL.iter().map(|s| s.name()).collect();
                Error::config(
                    "--policies",
                    item,
                    format!("unknown policy; known: lawnmower, {}", known.join(", ")),
                )
            })?;
        let modes: Vec<Option<ContextMode>> = match (signal.uses_context(), mode) {
            (false, None) => vec![None],
            (false, Some(_)) => {
                return Err(Error::config(
                    "--policies",
                    item,
                    format!("{name} does not use a context buffer"),
                ))
            }
            (true, None) => vec![Some(ContextMode::Fixed), Some(ContextMode::Running)],
            (true, Some("fixed")) => vec![Some(ContextMode::Fixed)],
            (true, Some("running")) => vec![Some(ContextMode::Running)],
            (true, Some(_)) => {
                return Err(Error::config(
                    "--policies",
                    item,
                    "the buffer mode must be `fixed` or `running`",
                ))
            }
        };
        for context in modes {
            let spec = PolicySpec { signal, context };
            if !out.contains(&spec) {
                out.push(spec);
            }
        }
    }
    Ok(out)
}

/// The `--exemplars` file.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClicksFile {
    image: String,
    #[serde(default)]
    pixels: Option<Vec<[f64; 2]>>,
    #[serde(default)]
    patches: Option<Vec<usize>>,
}

/// Reads a clicks file and maps it onto the site: the image by name, pixel clicks through the
/// store's resize and centre crop onto patch indices (duplicates merged, order kept).
pub fn read_clicks(path: &Path, site: &SiteDir, size: u32, patch: u32) -> Result<Clicks> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))?;
    let file: ClicksFile = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("not a clicks file: {e}")))?;
    let image = site
        .cameras
        .iter()
        .position(|c| c.image == file.image)
        .ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "field image: {} is not a camera of {}",
                    file.image,
                    site.cameras_path.display()
                ),
            )
        })?;
    let patches = match (file.pixels, file.patches) {
        (Some(_), Some(_)) | (None, None) => {
            return Err(Error::format(
                path,
                "give exactly one of the fields pixels and patches",
            ))
        }
        (None, Some(p)) => p,
        (Some(pixels), None) => {
            let img_path = site.image_dir.join(&file.image);
            let (w, h) = {
                let img = load_image(&img_path)?;
                (img.width(), img.height())
            };
            let mut out = Vec::new();
            for (k, [x, y]) in pixels.into_iter().enumerate() {
                let q = pixel_to_patch(w, h, size, patch, x.floor() + 0.5, y.floor() + 0.5)
                    .ok_or_else(|| {
                        Error::format(
                            path,
                            format!(
                                "field pixels[{k}] = [{x}, {y}] falls outside the {size}×{size} \
                                 centre crop of {} ({w}×{h})",
                                file.image
                            ),
                        )
                    })?;
                if !out.contains(&q) {
                    out.push(q);
                }
            }
            out
        }
    };
    let grid_patches = ((size / patch) * (size / patch)) as usize;
    if patches.is_empty() {
        return Err(Error::format(path, "field patches: no patch is selected"));
    }
    if let Some(q) = patches.iter().find(|&&q| q >= grid_patches) {
        return Err(Error::format(
            path,
            format!("field patches: {q} is not a patch of a {grid_patches}-patch image"),
        ));
    }
    Ok(Clicks { image, patches })
}

/// A loaded site, ready for the simulator, with its orthomosaic thumbnail where it has one.
pub struct LoadedSite {
    pub dir: SiteDir,
    pub site: Site,
    pub store: StoreFile,
    pub thumbnail: Option<image::RgbImage>,
}

/// Loads a site directory and its embedding store, in camera order.
pub fn load_site(dir: &Path) -> Result<LoadedSite> {
    let site_dir = SiteDir::load(dir)?;
    let store = StoreFile::open(&site_dir.store_path)?;
    let order = site_dir.store_order(&store.meta().job.images, &site_dir.store_path)?;
    let patches = store.patch_store(&order)?;
    let site = site_dir.into_site(patches)?;
    let thumbnail = site_dir
        .thumbnail
        .as_ref()
        .map(|p| {
            image::open(p)
                .map(|i| i.to_rgb8())
                .map_err(|e| Error::format(p, format!("[images] thumbnail: not an image: {e}")))
        })
        .transpose()?;
    Ok(LoadedSite {
        dir: site_dir,
        site,
        store,
        thumbnail,
    })
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut cfg = SimConfig::new(1);
    cfg.seed = args.seed;
    cfg.trials = args.trials;
    args.survey.apply(&mut cfg);
    cfg.policies = parse_policies(&args.policies)?;
    cfg.params.sigma = args.sigma.clone();
    cfg.validate()?;
    if let Some(s) = args.sigma.iter().find(|s| !(0.0..=1.0).contains(*s)) {
        return Err(Error::config("--sigma", s, "thresholds lie in [0, 1]").into());
    }
    let loaded = load_site(&args.site)?;
    let (site, meta) = (&loaded.site, loaded.store.meta());
    let species = loaded.dir.species_index(&args.species)?;
    cfg.params.epsilon = crate::score::ScoreParams::epsilon_for_dim(site.store.dim());
    if let Some(path) = &args.exemplars {
        cfg.given_clicks = Some(read_clicks(
            path,
            &loaded.dir,
            meta.job.size as u32,
            meta.job.patch_size as u32,
        )?);
    }
    let (engine, notice) = make_engine(args.backend)?;
    if let Some(notice) = notice {
        eprintln!("{notice}");
    }
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = if show {
        ProgressBar::new(site.grid.cells() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{msg:24} [{bar:40}] {percent:>3}% {elapsed_precise}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("{}: {}", site.name, args.species));
    let hard = hard_substrate_blocks(site, &cfg)?;
    let run = run_species(site, species, &hard, engine.as_ref(), &cfg, &|n| bar.inc(n))?;
    bar.finish_and_clear();
    if let Some(notice) = run.short_sample_notice(cfg.context.k) {
        eprintln!("{notice}");
    }

    let out = &args.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io("create directory", out, e))?;
    write_atomic(
        &out.join("curves.csv"),
        report::csv::curves_csv(&run.curves).as_bytes(),
    )?;
    let fit = report::write_run_figures(out, &run, loaded.thumbnail.as_ref())?;
    let wall_s = start.elapsed().as_secs_f64();
    let summary = serde_json::json!({
        "reefscout": env!("CARGO_PKG_VERSION"),
        "engine": engine.describe(),
        "wall_s": wall_s,
        "seed": cfg.seed,
        "trials": cfg.trials,
        "site": {
            "dir": args.site.display().to_string(),
            "name": site.name,
            "rows": site.grid.rows,
            "cols": site.grid.cols,
            "images": site.store.images(),
        },
        "store": {
            "path": loaded.dir.store_path.display().to_string(),
            "model": meta.job.model,
            "model_sha256": meta.job.model_sha256,
            "size": meta.job.size,
            "patches_per_image": meta.patches(),
            "dim": meta.dim,
        },
        "exemplars": args.exemplars.as_ref().map(|p| p.display().to_string()),
        "sigma": cfg.params.sigma,
        "epsilon": cfg.params.epsilon,
        "context": {"k": cfg.context.k, "capacity": cfg.context.capacity, "tau": cfg.context.tau},
        "weights": cfg.weights,
        "stuck": cfg.stuck,
        "runs": [run_json(&run, fit)],
    });
    let json = serde_json::to_string_pretty(&summary).expect("JSON of plain values");
    write_atomic(&out.join("summary.json"), json.as_bytes())
        .with_context(|| "writing the simulation's outputs")?;
    println!("{}", report::table::reward_table(&run.curves, &TABLE_TIMES));
    println!(
        "engine: {}; trials: {}; wall time: {wall_s:.1} s; outputs in {}",
        engine.describe(),
        cfg.trials,
        out.display()
    );
    Ok(())
}
