//! The survey's inputs (Eq. 9–11 and the simulated clicks): FIFO semantics of the context
//! buffer of samples, the one sample rule, clicks drawn from ground truth on a small
//! synthetic site, and what a run's observer sees of the survey.

use crate::common::rng;
use rand::Rng;
use reefscout::sim::clicks::{richest_images, simulate_clicks, ClickParams};
use reefscout::site::synthetic::{generate, SiteKind, SyntheticSpec};
use reefscout::site::Site;
use reefscout::survey::context::{first_non_target, random_order, ContextBuffer, ContextParams};
use std::collections::HashSet;
use std::sync::OnceLock;

/// A sample bank over a tiny store whose patch q of image i is `[i, q, 1]`.
fn bank_rows(image: usize, q: usize) -> [f32; 3] {
    [image as f32, q as f32, 1.0]
}

#[test]
fn context_buffer_is_a_bounded_fifo_of_samples() {
    let p = ContextParams::new(2, 6, 5).unwrap();
    let mut buf = ContextBuffer::new(&p, 0);
    assert_eq!((buf.len(), buf.capacity()), (1, 3));
    assert_eq!(buf.live(), vec![0]);
    assert_eq!(buf.push(1), None);
    assert_eq!(buf.push(2), None);
    assert_eq!(buf.live(), vec![0, 1, 2]);
    // Full: the oldest sample goes, whole, and order is kept.
    assert_eq!(buf.push(3), Some(0));
    assert_eq!(buf.live(), vec![1, 2, 3]);
    assert_eq!(buf.push(1), Some(1));
    assert_eq!(buf.live(), vec![2, 3, 1]);
}

#[test]
fn context_buffer_at_paper_sizes() {
    // K = 25 per push, M = 200: 8 samples; after 10 pushes it holds pushes 3..=10.
    let p = ContextParams::default();
    assert_eq!((p.k(), p.capacity(), p.tau()), (25, 200, 5));
    let mut buf = ContextBuffer::new(&p, 0);
    for push in 1..=10 {
        buf.push(push);
        assert_eq!(buf.len(), (push as usize + 1).min(8));
    }
    assert_eq!(buf.live(), (3..=10).collect::<Vec<u32>>());
}

#[test]
fn sample_bank_draws_the_first_k_non_target_patches_in_the_image_order() {
    use reefscout::survey::context::{sample_order, SampleBank};
    use reefscout::util::seeds::Key;
    let key = Key::new(7, "site", "species");
    let mut bank = SampleBank::new(key, 3, 3);
    let p = 16;
    let rows: Vec<Vec<[f32; 3]>> = (0..4)
        .map(|i| (0..p).map(|q| bank_rows(i, q)).collect())
        .collect();
    let mut class = vec![0u8; p];
    for q in [1, 4, 9] {
        class[q] = 1;
    }
    let a = bank.draw(2, &class, |q| &rows[2][q]).unwrap();
    let order = sample_order(&key, 2, p);
    let want: Vec<u32> = order
        .iter()
        .copied()
        .filter(|&q| class[q as usize] != 1)
        .take(3)
        .collect();
    assert_eq!(bank.patches(a), (2, want.as_slice()));
    let set = bank.set(a);
    for (j, &q) in want.iter().enumerate() {
        assert_eq!(set.row(j), &rows[2][q as usize]);
    }
    // The same image under the same decisions gives the same sample; other decisions or
    // another image give another.
    assert_eq!(bank.draw(2, &class, |q| &rows[2][q]).unwrap(), a);
    let b = bank.draw(3, &class, |q| &rows[3][q]).unwrap();
    assert_ne!(a, b);
    let mut other = class.clone();
    other[want[0] as usize] = 1;
    let c = bank.draw(2, &other, |q| &rows[2][q]).unwrap();
    assert_ne!(c, a);
    assert!(!bank.patches(c).1.contains(&want[0]));
    assert_eq!(bank.len(), 3);
    // The order is seeded per image: the same key gives it again, another key another.
    assert_eq!(sample_order(&key, 2, p), order);
    assert_ne!(sample_order(&Key::new(8, "site", "species"), 2, p), order);
}

#[test]
fn context_params_validate() {
    let d = ContextParams::default();
    assert!(ContextParams::new(d.k(), d.capacity(), d.tau()).is_ok());
    assert!(ContextParams::new(0, d.capacity(), d.tau()).is_err());
    let err = ContextParams::new(25, 24, 5).unwrap_err().to_string();
    assert!(err.contains("capacity"), "{err}");
    assert!(ContextParams::new(25, 25, 0).is_ok());
}

/// Up to `k` distinct non-target patches, uniformly without replacement: the sample rule
/// (the first K non-target patches in a random order) with a fresh order.
fn sample_non_target(class: &[u8], target: u8, k: usize, r: &mut impl Rng) -> Vec<usize> {
    let order = random_order(class.len(), r);
    first_non_target(class, target, &order, k)
        .into_iter()
        .map(|p| p as usize)
        .collect()
}

#[test]
fn sample_non_target_takes_distinct_non_target_patches() {
    for seed in 0..50u64 {
        let mut r = rng(seed);
        let n = r.random_range(1..400);
        let class: Vec<u8> = (0..n).map(|_| r.random_range(0..3u8)).collect();
        let target = r.random_range(0..3u8);
        let k = r.random_range(0..60);
        let picks = sample_non_target(&class, target, k, &mut r);
        let eligible = class.iter().filter(|&&c| c != target).count();
        assert_eq!(picks.len(), k.min(eligible), "seed {seed}");
        assert!(
            picks.iter().all(|&p| p < n && class[p] != target),
            "seed {seed}"
        );
        let distinct: HashSet<usize> = picks.iter().copied().collect();
        assert_eq!(distinct.len(), picks.len(), "seed {seed}: repeated index");
    }
}

#[test]
fn sample_non_target_takes_all_when_fewer_than_k() {
    let class = [1u8, 0, 1, 2, 1, 0, 1];
    let mut picks = sample_non_target(&class, 1, 25, &mut rng(3));
    picks.sort_unstable();
    assert_eq!(picks, vec![1, 3, 5]);
    assert!(sample_non_target(&[1u8; 9], 1, 5, &mut rng(3)).is_empty());
    assert!(sample_non_target(&class, 1, 0, &mut rng(3)).is_empty());
}

#[test]
fn sample_non_target_is_seeded_and_uniform_enough() {
    let class: Vec<u8> = (0..100).map(|i| (i % 4 == 0) as u8).collect();
    let a = sample_non_target(&class, 1, 10, &mut rng(42));
    let b = sample_non_target(&class, 1, 10, &mut rng(42));
    assert_eq!(a, b, "same seed, same sample");
    let c = sample_non_target(&class, 1, 10, &mut rng(43));
    assert_ne!(a, c, "another seed, another sample");
    // Over many seeds every eligible patch is drawn (75 eligible, 10 per draw, 200 draws:
    // a given patch is missed with probability (65/75)^200 ≈ 4e-13).
    let mut seen = HashSet::new();
    for seed in 0..200 {
        seen.extend(sample_non_target(&class, 1, 10, &mut rng(seed)));
    }
    assert_eq!(seen.len(), 75);
}

/// An 8×8 sparse site over 8 m (1 m cells, 9×9 patches of 0.33 m): small enough to build in
/// milliseconds, fine enough that every species has patches with coverage ≥ 0.5 (at the
/// default 20 m the 0.83 m patches never reach it for antillogorgia's small colonies).
fn small_site() -> &'static Site {
    static SITE: OnceLock<Site> = OnceLock::new();
    SITE.get_or_init(|| {
        generate(&SyntheticSpec {
            grid: 8,
            patch_side: 9,
            dim: 16,
            site_m: 8.0,
            ..SyntheticSpec::new(SiteKind::Sparse)
        })
        .expect("generate a small synthetic site")
    })
}

#[test]
fn small_synthetic_site_is_consistent() {
    let site = small_site();
    site.validate().unwrap();
    assert_eq!(site.grid.cells(), 64);
    assert_eq!(site.store.patches(), 81);
    assert_eq!(site.store.dim(), 16);
    assert_eq!(site.species, ["gorgonia", "orbicella", "antillogorgia"]);
}

#[test]
fn richest_images_ranks_by_ground_truth_area() {
    let site = small_site();
    for s in 0..site.species.len() {
        let ranked = richest_images(site, s);
        assert_eq!(ranked.len(), site.store.images());
        let area = |i: usize| -> f32 { (0..81).map(|q| site.cover(i, q, s)).sum() };
        for w in ranked.windows(2) {
            assert!(area(w[0]) >= area(w[1]), "species {s}: {w:?} out of order");
        }
    }
}

#[test]
fn simulated_clicks_come_from_a_rich_image_and_covered_patches() {
    let site = small_site();
    let params = ClickParams::default();
    assert_eq!(
        (params.clicks, params.min_cover, params.richest),
        (5, 0.5, 5)
    );
    for s in 0..site.species.len() {
        // The images among which the target image may be drawn: the `richest` richest that
        // have at least one clickable patch.
        let clickable = |i: usize| -> Vec<usize> {
            (0..81)
                .filter(|&q| site.cover(i, q, s) >= params.min_cover)
                .collect()
        };
        let allowed: Vec<usize> = richest_images(site, s)
            .into_iter()
            .filter(|&i| !clickable(i).is_empty())
            .take(params.richest)
            .collect();
        assert!(!allowed.is_empty(), "species {s} has no clickable patch");
        let mut images = HashSet::new();
        for seed in 0..40 {
            let clicks = simulate_clicks(site, s, &params, &mut rng(seed)).unwrap();
            assert!(
                allowed.contains(&clicks.image),
                "species {s}: image {}",
                clicks.image
            );
            images.insert(clicks.image);
            let pool = clickable(clicks.image);
            assert_eq!(clicks.patches.len(), params.clicks.min(pool.len()));
            let distinct: HashSet<usize> = clicks.patches.iter().copied().collect();
            assert_eq!(distinct.len(), clicks.patches.len(), "repeated click");
            for &p in &clicks.patches {
                assert!(
                    site.cover(clicks.image, p, s) >= params.min_cover,
                    "species {s} image {} patch {p}: coverage {}",
                    clicks.image,
                    site.cover(clicks.image, p, s)
                );
            }
            let again = simulate_clicks(site, s, &params, &mut rng(seed)).unwrap();
            assert_eq!(clicks, again, "same seed, same clicks");
        }
        if allowed.len() > 1 {
            assert!(images.len() > 1, "species {s}: always image {images:?}");
        }
    }
}

#[test]
fn simulated_clicks_respect_richest_one_and_fail_without_coverage() {
    let site = small_site();
    let one = ClickParams {
        richest: 1,
        ..ClickParams::default()
    };
    for s in 0..site.species.len() {
        let first = simulate_clicks(site, s, &one, &mut rng(0)).unwrap().image;
        for seed in 1..10 {
            assert_eq!(
                simulate_clicks(site, s, &one, &mut rng(seed))
                    .unwrap()
                    .image,
                first
            );
        }
    }
    // Coverage is at most 1, so nothing is clickable above it.
    let none = ClickParams {
        min_cover: 1.01,
        ..ClickParams::default()
    };
    let err = simulate_clicks(site, 0, &none, &mut rng(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("sparse") && err.contains("gorgonia"), "{err}");
}

/// The small site with K = 10, M = 20, and its hard-substrate counts.
fn small_run_setup() -> (&'static Site, reefscout::sim::SimConfig, Vec<u32>) {
    let site = small_site();
    let mut cfg = reefscout::sim::SimConfig::new(site.store.dim());
    cfg.survey.context = ContextParams::new(10, 20, cfg.survey.context.tau()).unwrap();
    let hard = reefscout::sim::hard_substrate_blocks(site, &cfg).unwrap();
    (site, cfg, hard)
}

/// The per-cell maps are the exact (f64 reference) target and context counts of each cell's
/// candidate image's centre sub-block, against the clicked target and the Fixed buffer.
#[test]
fn cell_maps_match_the_reference_on_each_candidate_centre_block() {
    use reefscout::score::{reference, ExemplarSet, Job};
    use reefscout::sim::run_species;
    let (site, mut cfg, hard) = small_run_setup();
    cfg.trials = 2;
    let engine = reefscout::score::cpu::CpuEngine::default();
    for species in 0..site.species.len() {
        let run = run_species(site, species, &hard, &engine, &cfg, &|_| {}).unwrap();
        let store = &site.store;
        let rows = |img: usize, ps: &[usize]| -> Vec<Vec<f32>> {
            ps.iter().map(|&p| store.patch(img, p).to_vec()).collect()
        };
        let target_rows = rows(run.clicks.image, &run.clicks.patches);
        let sample: Vec<usize> = run.context_sample.iter().map(|&p| p as usize).collect();
        assert_eq!(
            sample.len(),
            cfg.survey.context.k(),
            "{species}: sample of K patches"
        );
        let context_rows = rows(run.clicks.image, &sample);
        let set = |r: &[Vec<f32>]| {
            ExemplarSet::from_rows("test", r.iter().map(|v| v.as_slice()), store.dim()).unwrap()
        };
        let (target, context) = (set(&target_rows), set(&context_rows));
        let cells = site.grid.cells();
        assert_eq!(run.maps.target.len(), cells);
        let mut nonzero = 0;
        for cell in 0..cells {
            let job = Job {
                image: site.candidate[cell],
                classes: vec![&target, &context],
            };
            let exact =
                reference::score(store, &[job], &cfg.thresholds.score_params(cfg.epsilon)).unwrap();
            let centre = &exact[0].block_counts[4 * 2..4 * 2 + 2];
            assert_eq!(
                [run.maps.target[cell], run.maps.context[cell]],
                [centre[0], centre[1]],
                "species {species} cell {cell}"
            );
            assert_eq!(run.maps.gt[cell], site.gt(cell, species));
            // Detection scores: mean thresholded cosine-max over the centre block.
            let job = Job {
                image: site.candidate[cell],
                classes: vec![&target, &context],
            };
            let side = (store.patches() as f64).sqrt() as usize;
            let block = reefscout::score::block_of_patch(side, 3);
            let scores = reference::class_scores(store, &job);
            let mut sums = [0.0f64; 2];
            let mut n = 0.0;
            for (_, s) in scores.iter().enumerate().filter(|(q, _)| block[*q] == 4) {
                for c in 0..2 {
                    let sigma = cfg.thresholds.as_vec()[c] as f64;
                    sums[c] += if s[c] >= sigma { s[c] } else { 0.0 };
                }
                n += 1.0;
            }
            let got = [run.maps.target_score[cell], run.maps.context_score[cell]];
            for c in 0..2 {
                assert!(
                    (got[c] - sums[c] / n).abs() < 1e-4,
                    "species {species} cell {cell} class {c}: {} vs {}",
                    got[c],
                    sums[c] / n
                );
            }
            nonzero += usize::from(centre[1] > 0);
        }
        assert!(nonzero > 0, "{species}: the context map is all zero");
        let clicked = run
            .maps
            .clicked_cell
            .expect("the clicked image is some cell's candidate");
        assert_eq!(site.candidate[clicked], run.clicks.image);
    }
}

/// Given clicks replace the simulated ones; clicks naming a missing patch are refused.
#[test]
fn given_clicks_are_used_and_checked() {
    use reefscout::sim::run_species;
    use reefscout::survey::clicks::Clicks;
    let (site, mut cfg, hard) = small_run_setup();
    cfg.trials = 1;
    let engine = reefscout::score::cpu::CpuEngine::default();
    let given = Clicks {
        image: 5,
        patches: vec![0, 40, 80],
    };
    cfg.given_clicks = Some(given.clone());
    let run = run_species(site, 0, &hard, &engine, &cfg, &|_| {}).unwrap();
    assert_eq!(run.clicks, given);
    cfg.given_clicks = Some(Clicks {
        image: 5,
        patches: vec![81],
    });
    let err = run_species(site, 0, &hard, &engine, &cfg, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("patch 81") && err.contains("81"), "{err}");
}

/// With σ_target = 0 every patch of positive cosine is target, so the clicked image has
/// (almost) no non-target patches: the run says so instead of silently running a blind EC.
#[test]
fn a_short_initial_context_sample_is_reported() {
    use reefscout::sim::run_species;
    let (site, mut cfg, hard) = small_run_setup();
    cfg.trials = 1;
    let engine = reefscout::score::cpu::CpuEngine::default();
    let run = run_species(site, 0, &hard, &engine, &cfg, &|_| {}).unwrap();
    assert_eq!(run.context_sample.len(), 10);
    assert!(run.short_sample_notice(10).is_none());
    cfg.thresholds =
        reefscout::survey::scorer::Thresholds::new(0.0, cfg.thresholds.context()).unwrap();
    let run = run_species(site, 0, &hard, &engine, &cfg, &|_| {}).unwrap();
    assert!(run.context_sample.len() < 10, "{:?}", run.context_sample);
    let notice = run.short_sample_notice(10).expect("a notice");
    assert!(
        notice.contains("non-target patches") && notice.contains("K = 10"),
        "{notice}"
    );
}

#[test]
fn a_buffer_keeping_the_initial_sample_evicts_the_oldest_after_it() {
    let p = ContextParams::new(2, 6, 5).unwrap();
    let mut buf = ContextBuffer::new(&p, 0).keeping_initial();
    assert_eq!((buf.push(1), buf.push(2)), (None, None));
    assert_eq!(buf.push(3), Some(1));
    assert_eq!(buf.push(4), Some(2));
    assert_eq!(buf.live(), vec![0, 3, 4]);
    // M = K: the initial sample fills the buffer and stays.
    let one = ContextParams::new(2, 2, 5).unwrap();
    let mut buf = ContextBuffer::new(&one, 7).keeping_initial();
    assert_eq!(buf.push(8), Some(8));
    assert_eq!(buf.live(), vec![7]);
}

/// A scorer whose every observation has Φ_target = 10 and yields the sample `100 + image`.
struct AlwaysTarget;

impl reefscout::survey::scorer::Scorer for AlwaysTarget {
    fn observe(
        &mut self,
        image: usize,
        _live: &[u32],
        sample_at: Option<u32>,
    ) -> reefscout::Result<std::sync::Arc<reefscout::survey::scorer::Observation>> {
        Ok(std::sync::Arc::new(
            reefscout::survey::scorer::Observation {
                blocks: [[0; 2]; 9],
                target: 10,
                context: 0,
                sample: sample_at.filter(|&t| t <= 10).map(|_| 100 + image as u32),
            },
        ))
    }
}

#[test]
fn study_buffer_variants_follow_their_rules_and_the_default_is_the_papers() {
    use rand::SeedableRng;
    use reefscout::survey::context::ContextMode;
    use reefscout::survey::policy::{parse_policies, parse_policy, PolicyId};
    use reefscout::survey::{Survey, SurveyParams};
    // Names: parsed, written and read back; a bare signal still means Fixed and Running.
    for (item, mode) in [
        ("ec:running-novel", ContextMode::RunningNovel),
        ("target+ec:running-keep", ContextMode::RunningKeep),
        (
            "lookahead:target+ec:running-novel",
            ContextMode::RunningNovel,
        ),
    ] {
        let p = parse_policy("--policy", item).unwrap();
        assert_eq!(p.id.context, Some(mode));
        assert_eq!(p.id.to_string(), item);
        assert_eq!(
            PolicyId::from_columns(&p.id.policy_name(), p.id.context_name()).unwrap(),
            p.id
        );
    }
    let both = parse_policies(&["ec".to_string()]).unwrap();
    let modes: Vec<_> = both.iter().skip(1).map(|p| p.id.context).collect();
    assert_eq!(
        modes,
        vec![Some(ContextMode::Fixed), Some(ContextMode::Running)]
    );
    let err = parse_policy("--policy", "ec:runing")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("running-novel") && err.contains("ec:runing"),
        "{err}"
    );

    // On a 1×1 grid every step re-observes the same image: Running pushes it every time,
    // running-novel once; running-keep keeps the initial sample however many pushes come.
    let grid = reefscout::site::Grid {
        rows: 1,
        cols: 1,
        cell_m: 1.0,
    };
    let params = SurveyParams {
        context: ContextParams::new(1, 3, 5).unwrap(),
        ..SurveyParams::default()
    };
    let here = reefscout::site::Cell { row: 0, col: 0 };
    let pushes = |item: &str| {
        let policy = parse_policy("--policy", item).unwrap();
        let rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut s = Survey::new(grid, here, &policy, params, 0, rng).unwrap();
        let n = (0..4)
            .filter(|_| s.observe(&mut AlwaysTarget, 3).unwrap().pushed)
            .count();
        (n, s.live())
    };
    assert_eq!(pushes("ec:running"), (4, vec![103, 103, 103]));
    assert_eq!(pushes("ec:running-novel"), (1, vec![0, 103]));
    assert_eq!(pushes("ec:running-keep"), (4, vec![0, 103, 103]));
    assert_eq!(pushes("ec:fixed"), (0, vec![0]));
}

/// An observer watches exactly the run: the trials in run order from their start cells,
/// every step of every trial at the cells of `SpeciesRun::paths` with their rewards, each
/// observation after the buffer took its sample, and one `stepped` per step; and watching
/// changes nothing.
#[test]
fn an_observer_sees_exactly_the_run() {
    use reefscout::sim::observer::{RunObserver, RunStart, TrialInfo, TrialStep, Trials};
    use reefscout::sim::{run_species, run_species_observed};
    use reefscout::site::Cell;
    use reefscout::survey::Seen;

    #[derive(Default)]
    struct Log {
        site: Option<&'static Site>,
        trials: Vec<TrialInfo>,
        cells: Vec<Vec<Cell>>,
        gains: Vec<f64>,
        records: usize,
        pushes: u64,
        stepped: Vec<usize>,
        progress: u64,
    }
    impl RunObserver for Log {
        fn started(&mut self, run: &RunStart<'_>) {
            assert!(self.trials.is_empty(), "started twice");
            self.trials = run.trials.iter().map(|t| *t.info).collect();
            assert!(run.trials.iter().all(|t| t.path.is_empty()));
            self.cells = vec![Vec::new(); run.trials.len()];
            self.gains = vec![0.0; run.trials.len()];
        }
        fn visited(&mut self, at: &TrialStep<'_>, gain: f64) {
            let cells = &mut self.cells[at.index];
            assert_eq!(at.step, cells.len(), "trial {}: steps in order", at.index);
            assert_eq!(at.state.survey.position(), at.cell);
            assert_eq!(at.state.path.last(), Some(&at.cell));
            let cum = at.state.cum;
            assert_eq!(
                cum[cum.len() - 1],
                cum[cum.len() - 2] + gain,
                "the step's reward"
            );
            cells.push(at.cell);
            self.gains[at.index] += gain;
        }
        fn recorded(&mut self, at: &TrialStep<'_>, image: usize, seen: &Seen) {
            let site = self.site.unwrap();
            assert_eq!(image, site.candidate[site.grid.index(at.cell)]);
            assert_eq!(
                self.cells[at.index].len(),
                at.step + 1,
                "recorded after visited"
            );
            assert!(at.state.survey.is_visited(at.cell));
            assert_eq!(at.state.survey.position(), at.cell, "not yet moved");
            if seen.pushed {
                let newest = *at.state.survey.live().last().unwrap();
                assert_eq!(at.samples.patches(newest).0, image, "the buffer took it");
            }
            self.records += 1;
            self.pushes += seen.pushed as u64;
        }
        fn stepped(&mut self, step: usize, trials: Trials<'_>) {
            assert_eq!(step, self.stepped.len());
            assert!(trials.iter().all(|t| t.path.len() == step + 1));
            self.stepped.push(step);
        }
        fn progress(&mut self, steps: u64) {
            self.progress += steps;
        }
    }

    let (site, mut cfg, hard) = small_run_setup();
    cfg.trials = 3;
    let engine = reefscout::score::cpu::CpuEngine::default();
    let cells = site.grid.cells();
    let plain = run_species(site, 0, &hard, &engine, &cfg, &|_| {}).unwrap();
    let mut log = Log {
        site: Some(site),
        ..Log::default()
    };
    let run = run_species_observed(site, 0, &hard, &engine, &cfg, &mut log).unwrap();
    assert_eq!(run.curves, plain.curves, "watching changed the curves");
    assert_eq!(run.paths, plain.paths);
    assert_eq!(run.stats, plain.stats);

    assert_eq!(log.trials.len(), run.paths.len());
    for (i, (info, path)) in log.trials.iter().zip(&run.paths).enumerate() {
        assert_eq!(
            (info.policy, info.trial),
            (path.policy, path.trial),
            "trial {i}"
        );
        assert_eq!(info.policy, cfg.policies[info.policy_index].id, "trial {i}");
        assert_eq!(info.start, path.cells[0], "trial {i}");
        assert_eq!(log.cells[i], path.cells, "trial {i}: the cells seen");
        assert_eq!(log.cells[i].len(), cells, "trial {i}");
        let first: HashSet<Cell> = path.cells.iter().copied().collect();
        let reward: f64 = first.iter().map(|&c| site.gt(site.grid.index(c), 0)).sum();
        assert!(
            (log.gains[i] - reward).abs() < 1e-9,
            "trial {i}: first visits rewarded"
        );
    }
    assert_eq!(log.records, run.paths.len() * (cells - 1));
    assert!(log.pushes > 0, "no push watched");
    assert_eq!(log.pushes, run.stats.pushes);
    assert_eq!(log.stepped, (0..cells).collect::<Vec<_>>());
    assert_eq!(log.progress, cells as u64);
}
