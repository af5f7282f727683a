//! Why EC collapses under the Running buffer (`docs/studies.md`). It watches
//! `sim::run_species` on one synthetic site through a [`RunObserver`], so its curves are
//! `evaluate`'s, and records what the survey cannot see: for every push, whether its image
//! holds the target in ground truth; what the buffer holds over a trial (source images, the
//! initial sample, the habitats of its patches); and how flat the EC counts of the 8
//! neighbours are at each step. Ground truth is read here only, never in `survey`.
//!
//! `cargo run --release --example ec_collapse -- [--site sparse] [--trials 100] [--seed 0]
//!  [--tau 5] [--species NAME] [--policies ec:fixed,ec:running,…]`

use reefscout::score::backend::{make_engine, BackendChoice};
use reefscout::sim::observer::{RunObserver, RunStart, TrialStep};
use reefscout::sim::{hard_substrate_blocks, run_species_observed, SimConfig};
use reefscout::site::synthetic::{generate, GroundPlan, Habitat, SiteKind, SyntheticSpec};
use reefscout::site::Site;
use reefscout::survey::context::{ContextParams, SampleId};
use reefscout::survey::planner::SPLIT;
use reefscout::survey::policy::{parse_policies, Policy, SignalWeights};
use reefscout::survey::Seen;
use std::collections::HashSet;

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
            "--site" => a.site = SiteKind::from_name(&value).unwrap(),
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

/// One trial's record, kept apart so sums over trials add in trial order.
#[derive(Default)]
struct TrialLog {
    sampled: HashSet<usize>,
    evicted: Option<usize>,
    /// Per step with in-grid neighbours: EC max−min, normalised entropy, mean.
    flat: Vec<(f64, f64, f64)>,
}

/// Watches one species' run: integer counts per policy as they come, flatness per trial.
struct Watch<'a> {
    site: &'a Site,
    plan: &'a GroundPlan,
    species: usize,
    weights: SignalWeights,
    snap_steps: &'a [usize],
    initial: Option<SampleId>,
    /// Per policy, and per trial in run order.
    tally: Vec<Tally>,
    logs: Vec<TrialLog>,
    policy_of: Vec<usize>,
}

impl RunObserver for Watch<'_> {
    fn started(&mut self, run: &RunStart<'_>) {
        self.initial = Some(run.initial);
        self.policy_of = run.trials.iter().map(|t| t.info.policy_index).collect();
        self.logs = run.trials.iter().map(|_| TrialLog::default()).collect();
    }

    fn visited(&mut self, at: &TrialStep<'_>, _gain: f64) {
        let Some(s) = self.snap_steps.iter().position(|&x| x == at.step) else {
            return;
        };
        let live = at.state.survey.live();
        let sn = &mut self.tally[at.state.info.policy_index].snap[s];
        sn.trials += 1;
        sn.len += live.len();
        sn.initial_live += self.initial.is_some_and(|i| live.contains(&i)) as usize;
        let mut images: Vec<usize> = Vec::new();
        for &id in &live {
            let (img, picks) = at.samples.patches(id);
            if !images.contains(&img) {
                images.push(img);
                sn.true_sources += (truth(self.site, img, self.species).0 > 0) as usize;
            }
            for &q in picks {
                sn.habitats[habitat(self.site, self.plan, img, q as usize)] += 1;
                sn.patches += 1;
            }
        }
        sn.distinct += images.len();
    }

    fn recorded(&mut self, at: &TrialStep<'_>, image: usize, seen: &Seen) {
        let survey = at.state.survey;
        let grid = survey.grid();
        let here = at.cell;
        let log = &mut self.logs[at.index];
        let tally = &mut self.tally[at.state.info.policy_index];
        if log.evicted.is_none() && !self.initial.is_some_and(|i| survey.live().contains(&i)) {
            log.evicted = Some(at.step);
        }
        if seen.pushed {
            tally.pushes += 1;
            let (tp, cover) = truth(self.site, image, self.species);
            match (tp > 0, cover > 0.0) {
                (true, _) => tally.push_true += 1,
                (false, true) => tally.push_marginal += 1,
                _ => tally.push_false += 1,
            }
            tally.push_repeat += !log.sampled.insert(image) as usize;
        }
        // Flatness of the EC counts over the in-grid neighbours.
        let ec: Vec<f64> = grid
            .neighbours(here)
            .map(|(_, r, s)| seen.blocks[r * SPLIT + s][1] as f64)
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
            log.flat.push((hi - lo, entropy, sum / ec.len() as f64));
        }
        // How the planner's move was decided (greedy: by the policy's values).
        let signal = at.state.info.policy.signal.expect("signal policies only");
        let vals: Vec<f64> = grid
            .neighbours(here)
            .filter(|(n, _, _)| !survey.is_visited(*n))
            .map(|(_, r, s)| {
                let [t, c] = seen.blocks[r * SPLIT + s];
                signal.value(t, c, 0, self.weights)
            })
            .collect();
        let best = vals.iter().copied().fold(0.0, f64::max);
        match vals.iter().filter(|&&v| v == best && v > 0.0).count() {
            0 => tally.random += 1,
            1 => tally.unique += 1,
            _ => tally.tie += 1,
        }
    }
}

impl Watch<'_> {
    /// Folds the per-trial records into each policy's tally, in trial order.
    fn finish(mut self) -> Vec<Tally> {
        for (log, &pi) in self.logs.iter().zip(&self.policy_of) {
            let tally = &mut self.tally[pi];
            for &(range, entropy, mean) in &log.flat {
                tally.range_sum += range;
                tally.entropy_sum += entropy;
                tally.ec_mean_sum += mean;
            }
            if let Some(e) = log.evicted {
                tally.evicted_at.push(e);
            }
        }
        self.tally
    }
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
    cfg.policies = policies.clone();
    let cells = site.grid.cells();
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
        let mut watch = Watch {
            site: &site,
            plan: &plan,
            species,
            weights: cfg.survey.weights,
            snap_steps: &snap_steps,
            initial: None,
            tally: (0..policies.len())
                .map(|_| Tally {
                    snap: vec![Snap::default(); snap_steps.len()],
                    ..Tally::default()
                })
                .collect(),
            logs: Vec::new(),
            policy_of: Vec::new(),
        };
        let run = run_species_observed(&site, species, &hard, engine.as_ref(), &cfg, &mut watch)?;
        let (ti, _) = truth(&site, run.clicks.image, species);
        println!(
            "\n## {name}: clicked image {} ({ti} GT target patches)",
            run.clicks.image
        );
        for ((policy, mut tally), curve) in policies.iter().zip(watch.finish()).zip(&run.curves) {
            let mean = &curve.mean_pct;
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
