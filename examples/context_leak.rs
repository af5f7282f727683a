//! Issue 12's check of the patchy site's premise that "in a gap neither the target nor its
//! context is visible": per species, how much soft bottom the Fixed buffer took from the
//! clicked image, and on how many off-reef cells EC (and Target) then fire under that
//! buffer.
//!
//! `cargo run --release --example context_leak -- patchy [SEED]` (any synthetic site; the
//! clicks are drawn as `evaluate` draws them at that seed, default 0).

use reefscout::score::backend::{make_engine, BackendChoice};
use reefscout::score::block_of_patch;
use reefscout::sim::{hard_substrate_blocks, run_species, SimConfig};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
use reefscout::survey::context::ContextMode;
use reefscout::survey::planner::{planner_kind, CENTRE_BLOCK, SPLIT};
use reefscout::survey::policy::{Policy, Signal};

/// An image is off-reef below this share of hard-substrate patches.
const OFF_REEF: f64 = 0.05;

fn main() -> reefscout::Result<()> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "patchy".into());
    let seed: u64 = std::env::args()
        .nth(2)
        .map_or(0, |s| s.parse().expect("a seed"));
    let kind = SiteKind::from_name(&name).expect("a site kind");
    let site = generate(&SyntheticSpec {
        dim: 384,
        ..SyntheticSpec::new(kind)
    })?;
    let (engine, _) = make_engine(BackendChoice::CpuF32)?;
    let mut cfg = SimConfig::new(site.store.dim());
    cfg.trials = 1;
    cfg.seed = seed;
    let greedy = planner_kind("greedy").expect("greedy");
    cfg.policies = vec![Policy::new(
        greedy,
        Some(Signal::TargetEc),
        Some(ContextMode::Fixed),
    )];
    let hard = hard_substrate_blocks(&site, &cfg)?;
    let patches = site.store.patches();
    let hard_share = |image: usize| {
        let hard = (0..patches)
            .filter(|&q| site.hard_substrate[image * patches + q])
            .count();
        hard as f64 / patches as f64
    };
    let side = reefscout::store::grid_side("store", patches)?;
    let centre = block_of_patch(side, SPLIT)
        .iter()
        .filter(|&&b| b as usize == CENTRE_BLOCK)
        .count();
    let off_reef: Vec<usize> = (0..site.grid.cells())
        .filter(|&c| hard_share(site.candidate[c]) < OFF_REEF)
        .collect();
    println!(
        "{} (seed {seed}): {} of {} cells off-reef (image under {:.0}% hard substrate)",
        site.name,
        off_reef.len(),
        site.grid.cells(),
        100.0 * OFF_REEF
    );
    println!(
        "species | clicked image hard | Fixed buffer hard | off-reef cells where EC fires \
         (≥ half the centre block is context) | … where Target fires"
    );
    for species in 0..site.species.len() {
        let run = run_species(&site, species, &hard, engine.as_ref(), &cfg, &|_| {})?;
        let image = run.clicks.image;
        let sample_hard = run
            .context_sample
            .iter()
            .filter(|&&q| site.hard_substrate[image * patches + q as usize])
            .count();
        let fires = |counts: &[u32]| {
            off_reef
                .iter()
                .filter(|&&c| 2 * counts[c] as usize >= centre)
                .count()
        };
        let (ec, target) = (fires(&run.maps.context), fires(&run.maps.target));
        let share = |n: usize| 100.0 * n as f64 / off_reef.len().max(1) as f64;
        println!(
            "{} | {:.1}% | {} of {} | {} ({:.1}%) | {} ({:.1}%)",
            site.species[species],
            100.0 * hard_share(image),
            sample_hard,
            run.context_sample.len(),
            ec,
            share(ec),
            target,
            share(target)
        );
    }
    Ok(())
}
