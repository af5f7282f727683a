//! Why EC collapses under the Running buffer (issue 10; `docs/studies.md`). It replays the
//! simulator's trials on one synthetic site exactly as `sim::run_species` does (the same
//! clicks, initial sample, start cells, random streams and `PairCache`), so its curves
//! equal `evaluate`'s, and records what the survey cannot see: for every push, whether its
//! image holds the target in ground truth; what the buffer holds over a trial (source
//! images, the initial sample, the habitats of its patches); and how flat the EC counts of
//! the 8 neighbours are at each step. Ground truth is read here only, never in `survey`.
//!
//! `cargo run --release --example ec_collapse -- [--site sparse] [--trials 100] [--seed 0]
//!  [--tau 5] [--species NAME] [--policies ec:fixed,ec:running,…]`

use reefscout::score::backend::{make_engine, BackendChoice};
use reefscout::sim::clicks::simulate_clicks;
use reefscout::sim::pairs::PairCache;
use reefscout::sim::{
    hard_substrate_blocks, initial_sample, species_key, start_cell, summarise, SimConfig,
};
use reefscout::site::synthetic::{generate, GroundPlan, Habitat, SiteKind, SyntheticSpec};
use reefscout::site::Site;
use reefscout::survey::context::{ContextParams, SampleId};
use reefscout::survey::planner::SPLIT;
use reefscout::survey::policy::{parse_policies, Policy};
use reefscout::survey::Survey;

/// Steps at which the buffer is described (t = 0, 10, 25, 40, 100 % of a 900-step budget).
const SNAPSHOT_PCT: [usize; 5] = [0, 10, 25, 40, 100];

struct Args {
    site: SiteKind,
    seed: u64,
    trials: usize,
    tau: u32,
    species: Option<String>,
    policies: Vec<String>,
}

fn args() -> Args {
    let mut a = Args {
        site: SiteKind::Sparse,
        seed: 0,
        trials: 100,
        tau: 5,
        species: None,
        policies: [
            "ec:fixed",
            "ec:running",
            "target+ec:fixed",
            "target+ec:running",
        ]
        .map(String::from)
        .to_vec(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().unwrap_or_else(|| panic!("{flag} needs a value"));
        match flag.as_str() {
            "--site" => a.site = <SiteKind as clap::ValueEnum>::from_str(&value, false).unwrap(),
            "--seed" => a.seed = value.parse().unwrap(),
            "--trials" => a.trials = value.parse().unwrap(),
            "--tau" => a.tau = value.parse().unwrap(),
            "--species" => a.species = Some(value),
            "--policies" => a.policies = value.split(',').map(String::from).collect(),
            _ => panic!("unknown flag {flag}"),
        }
    }
    a
}

/// Ground-truth target patches of an image (coverage ≥ 0.5) and its summed coverage.
fn truth(site: &Site, image: usize, species: usize) -> (usize, f32) {
    let p = site.store.patches();
    let cover: Vec<f32> = (0..p).map(|q| site.cover(image, q, species)).collect();
    (
        cover.iter().filter(|&&c| c >= 0.5).count(),
        cover.iter().sum(),
    )
}

/// The dominant habitat under patch `q` of `image` (synthetic sites: one image per cell).
fn habitat(site: &Site, plan: &GroundPlan, image: usize, q: usize) -> usize {
    let side = (site.store.patches() as f64).sqrt() as usize;
    let im = &site.images[image];
    let patch_m = im.footprint.0 / side as f64;
    let x = im.centre.0 - im.footprint.0 / 2.0 + ((q % side) as f64 + 0.5) * patch_m;
    let y = im.centre.1 - im.footprint.1 / 2.0 + ((q / side) as f64 + 0.5) * patch_m;
    let mix = plan.habitat_mixture(x, y);
    (0..mix.len())
        .max_by(|&a, &b| mix[a].total_cmp(&mix[b]))
        .unwrap_or(0)
}

#[derive(Default)]
struct Tally {
    pushes: usize,
    /// Pushes whose image has ≥ 1 ground-truth target patch, > 0 coverage only, none.
    push_true: usize,
    push_marginal: usize,
    push_false: usize,
    /// Pushes from an image this trial had already sampled.
    push_repeat: usize,
    /// Steps, and the sums behind the flatness figures over the in-grid neighbours.
    steps: usize,
    range_sum: f64,
    entropy_sum: f64,
    ec_mean_sum: f64,
    /// Steps whose move was a unique best, a tie, or random (every unvisited value 0).
    unique: usize,
    tie: usize,
    random: usize,
    /// Step of the initial sample's eviction, per trial where it happened.
    evicted_at: Vec<usize>,
    /// Per snapshot: trials, distinct source images, buffer length, source images holding
    /// target, patch-habitat counts.
    snap: Vec<Snap>,
}

#[derive(Default, Clone)]
struct Snap {
    trials: usize,
    len: usize,
    distinct: usize,
    initial_live: usize,
    true_sources: usize,
    habitats: [usize; 7],
    patches: usize,
}

fn main() -> reefscout::Result<()> {
    let a = args();
    let site = generate(&SyntheticSpec {
        seed: a.seed,
        dim: 384,
        ..SyntheticSpec::new(a.site)
    })?;
    let plan = GroundPlan::new(&SyntheticSpec {
        seed: a.seed,
        dim: 384,
        ..SyntheticSpec::new(a.site)
    });
    let (engine, _) = make_engine(BackendChoice::CpuF32)?;
    let mut cfg = SimConfig::new(site.store.dim());
    cfg.seed = a.seed;
    cfg.trials = a.trials;
    let c = cfg.survey.context;
    cfg.survey.context = ContextParams::new(c.k(), c.capacity(), a.tau)?;
    let policies: Vec<Policy> = parse_policies(&a.policies)?
        .into_iter()
        .filter(|p| p.uses_classes())
        .collect();
    let hard = hard_substrate_blocks(&site, &cfg)?;
    let grid = site.grid;
    let cells = grid.cells();
    let snap_steps: Vec<usize> = SNAPSHOT_PCT.iter().map(|p| p * (cells - 1) / 100).collect();
    println!(
        "site {} seed {} trials {} tau {}",
        site.name, a.seed, a.trials, a.tau
    );
    for species in 0..site.species.len() {
        let name = &site.species[species];
        if a.species.as_ref().is_some_and(|s| s != name) {
            continue;
        }
        let key = species_key(a.seed, &site, species);
        let clicks = simulate_clicks(&site, species, &cfg.clicks, &mut key.rng("clicks", 0))?;
        let mut cache = PairCache::new(
            &site,
            engine.as_ref(),
            &clicks,
            cfg.thresholds,
            cfg.epsilon,
            key,
            cfg.survey.context.k(),
            &hard,
        )?;
        let initial: SampleId = initial_sample(&mut cache, &clicks)?;
        let all: Vec<(SampleId, u32)> = (0..site.store.images() as u32)
            .map(|i| (initial, i))
            .collect();
        cache.ensure_pairs(&all)?;
        let total = site.gt_total(species);
        let (ti, _) = truth(&site, clicks.image, species);
        println!(
            "\n## {name}: clicked image {} ({ti} GT target patches)",
            clicks.image
        );
        let starts: Vec<_> = (0..a.trials).map(|k| start_cell(&grid, &key, k)).collect();
        for policy in &policies {
            let mut tally = Tally {
                snap: vec![Snap::default(); snap_steps.len()],
                ..Tally::default()
            };
            let mut runs: Vec<Vec<f64>> = Vec::new();
            for (k, &start) in starts.iter().enumerate() {
                let mut survey = Survey::new(
                    grid,
                    start,
                    policy,
                    cfg.survey,
                    initial,
                    key.rng(&policy.id.stream_name(), k as u64),
                )?;
                let mut cum = vec![0.0];
                let mut sampled = std::collections::HashSet::new();
                let mut evicted = None;
                for t in 0..cells {
                    let here = survey.position();
                    let gain = if survey.is_visited(here) {
                        0.0
                    } else {
                        site.gt(grid.index(here), species)
                    };
                    cum.push(cum.last().unwrap() + gain);
                    if let Some(s) = snap_steps.iter().position(|&x| x == t) {
                        let live = survey.live();
                        let sn = &mut tally.snap[s];
                        sn.trials += 1;
                        sn.len += live.len();
                        sn.initial_live += live.contains(&initial) as usize;
                        let mut images: Vec<usize> = Vec::new();
                        for &id in &live {
                            let (img, picks) = cache.samples().patches(id);
                            if !images.contains(&img) {
                                images.push(img);
                                sn.true_sources += (truth(&site, img, species).0 > 0) as usize;
                            }
                            for &q in picks {
                                sn.habitats[habitat(&site, &plan, img, q as usize)] += 1;
                                sn.patches += 1;
                            }
                        }
                        sn.distinct += images.len();
                    }
                    if t + 1 == cells {
                        break;
                    }
                    let image = site.candidate[grid.index(here)];
                    let step = survey.observe(&mut cache, image)?;
                    if evicted.is_none() && !survey.live().contains(&initial) {
                        evicted = Some(t);
                    }
                    if step.pushed {
                        tally.pushes += 1;
                        let (tp, cover) = truth(&site, image, species);
                        match (tp > 0, cover > 0.0) {
                            (true, _) => tally.push_true += 1,
                            (false, true) => tally.push_marginal += 1,
                            _ => tally.push_false += 1,
                        }
                        tally.push_repeat += !sampled.insert(image) as usize;
                    }
                    // Flatness of the EC counts over the in-grid neighbours.
                    let ec: Vec<f64> = grid
                        .neighbours(here)
                        .map(|(_, r, s)| step.blocks[r * SPLIT + s][1] as f64)
                        .collect();
                    if !ec.is_empty() {
                        let (lo, hi) = ec
                            .iter()
                            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                                (l.min(v), h.max(v))
                            });
                        let sum: f64 = ec.iter().sum();
                        let entropy = if sum > 0.0 && ec.len() > 1 {
                            -ec.iter()
                                .filter(|&&v| v > 0.0)
                                .map(|&v| (v / sum) * (v / sum).ln())
                                .sum::<f64>()
                                / (ec.len() as f64).ln()
                        } else {
                            0.0
                        };
                        tally.steps += 1;
                        tally.range_sum += hi - lo;
                        tally.entropy_sum += entropy;
                        tally.ec_mean_sum += sum / ec.len() as f64;
                    }
                    // How the planner's move was decided (greedy: by the policy's values).
                    let signal = policy.id.signal.expect("signal policies only");
                    let vals: Vec<f64> = grid
                        .neighbours(here)
                        .filter(|(n, _, _)| !survey.is_visited(*n))
                        .map(|(_, r, s)| {
                            let [t, c] = step.blocks[r * SPLIT + s];
                            signal.value(t, c, 0, cfg.survey.weights)
                        })
                        .collect();
                    let best = vals.iter().copied().fold(0.0, f64::max);
                    match vals.iter().filter(|&&v| v == best && v > 0.0).count() {
                        0 => tally.random += 1,
                        1 => tally.unique += 1,
                        _ => tally.tie += 1,
                    }
                }
                if let Some(e) = evicted {
                    tally.evicted_at.push(e);
                }
                runs.push(cum);
            }
            let refs: Vec<&[f64]> = runs.iter().map(|r| r.as_slice()).collect();
            let (mean, _) = summarise(&refs, total);
            let n = a.trials as f64;
            let pct = |x: usize| 100.0 * x as f64 / tally.pushes.max(1) as f64;
            let steps = tally.steps.max(1) as f64;
            tally.evicted_at.sort_unstable();
            println!(
                "\n### {} — t=25/40/50/100: {:.1} / {:.1} / {:.1} / {:.1}",
                policy.id, mean[25], mean[40], mean[50], mean[100]
            );
            println!(
                "pushes per trial {:.1}: true target {:.0}%, marginal (cover > 0, no patch ≥ 0.5) {:.0}%, false {:.0}%; repeats of an image already sampled {:.0}%",
                tally.pushes as f64 / n,
                pct(tally.push_true),
                pct(tally.push_marginal),
                pct(tally.push_false),
                pct(tally.push_repeat)
            );
            println!(
                "initial sample evicted in {} of {} trials, median step {}",
                tally.evicted_at.len(),
                a.trials,
                tally
                    .evicted_at
                    .get(tally.evicted_at.len() / 2)
                    .map_or("-".to_string(), |s| s.to_string())
            );
            println!(
                "neighbour EC counts per step: mean {:.1}, max−min {:.1}, normalised entropy {:.3}; moves: unique best {:.0}%, tie {:.0}%, random {:.0}%",
                tally.ec_mean_sum / steps,
                tally.range_sum / steps,
                tally.entropy_sum / steps,
                100.0 * tally.unique as f64 / steps,
                100.0 * tally.tie as f64 / steps,
                100.0 * tally.random as f64 / steps
            );
            println!("buffer at t% | samples | distinct images | initial live | sources with target | patch habitats");
            for (s, sn) in tally.snap.iter().enumerate() {
                let tn = sn.trials.max(1) as f64;
                let hab: Vec<String> = Habitat::ALL
                    .iter()
                    .enumerate()
                    .filter(|(h, _)| sn.habitats[*h] > 0)
                    .map(|(h, hb)| {
                        format!(
                            "{} {:.0}%",
                            hb.name(),
                            100.0 * sn.habitats[h] as f64 / sn.patches.max(1) as f64
                        )
                    })
                    .collect();
                println!(
                    "{:>3} | {:.2} | {:.2} | {:.0}% | {:.2} | {}",
                    SNAPSHOT_PCT[s],
                    sn.len as f64 / tn,
                    sn.distinct as f64 / tn,
                    100.0 * sn.initial_live as f64 / tn,
                    sn.true_sources as f64 / tn,
                    hab.join(", ")
                );
            }
        }
    }
    Ok(())
}
