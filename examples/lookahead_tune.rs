//! Issue 12's tuning harness for `lookahead`: runs greedy and several lookahead parameter
//! sets with one signal and buffer on one synthetic reef, every species, in one simulator
//! run per species (so every variant shares the same starts, random streams and pair
//! cache), and prints each at t = 25, 40, 50 and 100.
//!
//! `cargo run --release --example lookahead_tune -- patchy 20 target+ec fixed \
//!     h=4 h=5,flat=0.2 …` — each later argument is one variant, `key=value` pairs over
//! the defaults (h, discount, ell, radius, kappa, flat, explore, window); `-` is
//! the defaults. A leading `--seed N` runs other trials than the evaluation's seed 0.

use reefscout::score::backend::{make_engine, BackendChoice};
use reefscout::sim::{hard_substrate_blocks, run_species, SimConfig};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
use reefscout::survey::context::ContextMode;
use reefscout::survey::planner::lookahead::Lookahead;
use reefscout::survey::planner::planner_kind;
use reefscout::survey::policy::{Policy, Signal};
use std::sync::Arc;

fn variant(spec: &str) -> Lookahead {
    let mut p = Lookahead::default();
    for kv in spec.split(',').filter(|s| !s.is_empty() && *s != "-") {
        let (k, v) = kv.split_once('=').expect("key=value");
        let f: f64 = v.parse().expect("a number");
        match k {
            "h" => p.horizon = f as usize,
            "discount" => p.discount = f,
            "ell" => p.length_scale = f,
            "radius" => p.radius = f as usize,
            "kappa" => p.prior_weight = f,
            "flat" => p.flat = f,
            "explore" => p.explore = f,
            "window" => p.window = f as usize,
            _ => panic!("unknown lookahead parameter {k}"),
        }
    }
    p.validate().expect("valid parameters");
    p
}

fn main() -> reefscout::Result<()> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let seed: u64 = if args.first().map(String::as_str) == Some("--seed") {
        let s = args.get(1).and_then(|v| v.parse().ok()).expect("--seed N");
        args.drain(..2);
        s
    } else {
        0
    };
    assert!(
        args.len() >= 5,
        "usage: SITE TRIALS SIGNAL BUFFER VARIANT..."
    );
    let kind = SiteKind::from_name(&args[0]).expect("a site kind");
    let trials: usize = args[1].parse().expect("trials");
    let signal = Signal::ALL
        .into_iter()
        .find(|s| s.name() == args[2])
        .expect("a signal");
    let mode = match args[3].as_str() {
        "fixed" => ContextMode::Fixed,
        "running" => ContextMode::Running,
        m => panic!("unknown buffer {m}"),
    };
    let variants: Vec<&String> = args[4..].iter().collect();
    let site = generate(&SyntheticSpec {
        dim: 384,
        ..SyntheticSpec::new(kind)
    })?;
    let (engine, _) = make_engine(BackendChoice::CpuF32)?;
    let mut cfg = SimConfig::new(site.store.dim());
    cfg.trials = trials;
    cfg.seed = seed;
    let greedy = planner_kind("greedy").expect("greedy");
    cfg.policies = vec![Policy::new(greedy, Some(signal), Some(mode))];
    for v in &variants {
        cfg.policies
            .push(Policy::new(Arc::new(variant(v)), Some(signal), Some(mode)));
    }
    let hard = hard_substrate_blocks(&site, &cfg)?;
    println!(
        "{} {} trials {} {} seed {seed}",
        site.name, trials, args[2], args[3]
    );
    for species in 0..site.species.len() {
        let run = run_species(&site, species, &hard, engine.as_ref(), &cfg, &|_| {})?;
        for (i, c) in run.curves.iter().enumerate() {
            let name = if i == 0 {
                "greedy"
            } else {
                variants[i - 1].as_str()
            };
            let at: Vec<String> = [25, 40, 50, 100]
                .iter()
                .map(|&t| format!("{:5.1}", c.mean_pct[t]))
                .collect();
            println!("{:14} {:28} {}", site.species[species], name, at.join(" "));
        }
    }
    Ok(())
}
