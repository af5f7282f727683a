//! The `patchy` and `drift` sites: their layout claims, checked on the ground plan (habitat
//! mixtures and colony discs) and on the generated site, and that `synth` renders them.

use reefscout::site::synthetic::{
    generate, GroundPlan, Habitat, SiteKind, SyntheticSpec, HABITAT_COUNT,
};
use std::collections::BTreeSet;

/// The share of every habitat but sand and seagrass (reef patch ground) at a point.
fn reef_share(mix: &[f64; HABITAT_COUNT]) -> f64 {
    1.0 - mix[Habitat::Sand as usize] - mix[Habitat::Seagrass as usize]
}

/// Per cell, the mean of `f` over a 4×4 grid of points in the cell.
fn per_cell(
    spec: &SyntheticSpec,
    plan: &GroundPlan,
    f: impl Fn(&[f64; HABITAT_COUNT]) -> f64,
) -> Vec<f64> {
    let n = spec.grid;
    let cell = spec.site_m / n as f64;
    (0..n * n)
        .map(|i| {
            let (r, c) = (i / n, i % n);
            let mut s = 0.0;
            for a in 0..4 {
                for b in 0..4 {
                    let x = (c as f64 + (b as f64 + 0.5) / 4.0) * cell;
                    let y = (r as f64 + (a as f64 + 0.5) / 4.0) * cell;
                    s += f(&plan.habitat_mixture(x, y));
                }
            }
            s / 16.0
        })
        .collect()
}

/// 8-connected components of the marked cells of an `n × n` grid.
fn components(n: usize, marked: &[bool]) -> Vec<Vec<usize>> {
    let mut label = vec![usize::MAX; n * n];
    let mut out = Vec::new();
    for s in 0..n * n {
        if !marked[s] || label[s] != usize::MAX {
            continue;
        }
        let id = out.len();
        let mut comp = vec![];
        let mut stack = vec![s];
        label[s] = id;
        while let Some(i) = stack.pop() {
            comp.push(i);
            let (r, c) = ((i / n) as isize, (i % n) as isize);
            for dr in -1..=1 {
                for dc in -1..=1 {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= n as isize || cc >= n as isize {
                        continue;
                    }
                    let j = rr as usize * n + cc as usize;
                    if marked[j] && label[j] == usize::MAX {
                        label[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        out.push(comp);
    }
    out
}

fn chebyshev(n: usize, a: usize, b: usize) -> usize {
    (a / n).abs_diff(b / n).max((a % n).abs_diff(b % n))
}

#[test]
fn patchy_has_separate_reef_patches_across_wide_empty_gaps() {
    for seed in [0, 1] {
        let spec = SyntheticSpec {
            seed,
            ..SyntheticSpec::new(SiteKind::Patchy)
        };
        let n = spec.grid;
        let footprint = spec.footprint_cells;
        let plan = GroundPlan::new(&spec);
        let reef = per_cell(&spec, &plan, reef_share);
        let marked: Vec<bool> = reef.iter().map(|&r| r > 0.01).collect();
        let patches = components(n, &marked);
        assert_eq!(
            patches.len(),
            4,
            "seed {seed}: {} reef patches",
            patches.len()
        );
        for (k, p) in patches.iter().enumerate() {
            let rows: BTreeSet<usize> = p.iter().map(|i| i / n).collect();
            let cols: BTreeSet<usize> = p.iter().map(|i| i % n).collect();
            let across = rows.len().max(cols.len());
            println!("seed {seed}: patch {k} is {across} cells across");
            assert!(
                (2 * footprint..=4 * footprint).contains(&across),
                "seed {seed}: patch {k} is {across} cells across"
            );
        }
        // Gaps of at least 3 footprints of cells with (almost) no reef ground.
        for a in 0..4 {
            for b in a + 1..4 {
                let gap = patches[a]
                    .iter()
                    .flat_map(|&i| patches[b].iter().map(move |&j| chebyshev(n, i, j)))
                    .min()
                    .unwrap();
                println!("seed {seed}: patches {a} and {b} are {gap} cells apart");
                assert!(
                    gap > 3 * footprint,
                    "seed {seed}: patches {a} and {b} are {gap} cells apart"
                );
            }
        }
        // Every colony sits on a patch, and every species on more than one.
        let cell_m = spec.site_m / n as f64;
        let mut on: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); 3];
        for c in plan.colonies() {
            let i = ((c.y / cell_m) as usize).min(n - 1) * n + ((c.x / cell_m) as usize).min(n - 1);
            let k = patches
                .iter()
                .position(|p| p.iter().any(|&j| chebyshev(n, i, j) <= 1))
                .unwrap_or_else(|| {
                    panic!(
                        "seed {seed}: a colony at ({}, {}) is off every patch",
                        c.x, c.y
                    )
                });
            on[c.species].insert(k);
        }
        for (s, set) in on.iter().enumerate() {
            assert!(
                set.len() >= 2,
                "seed {seed}: species {s} lives on patches {set:?}"
            );
        }
    }
}

#[test]
fn patchy_gap_images_see_neither_target_nor_context() {
    // A small store (16 patches of 8 dims) is enough to check what each image covers.
    let spec = SyntheticSpec {
        patch_side: 16,
        dim: 8,
        ..SyntheticSpec::new(SiteKind::Patchy)
    };
    let site = generate(&spec).unwrap();
    let plan = GroundPlan::new(&spec);
    let reef = per_cell(&spec, &plan, reef_share);
    let n = spec.grid;
    let p = site.store.patches();
    let mut gap_images = 0;
    for cell in 0..n * n {
        // A camera two or more cells from any reef ground: its 3×3 footprint is all plain.
        let near_reef = (0..n * n).any(|j| reef[j] > 0.001 && chebyshev(n, cell, j) <= 2);
        if near_reef {
            continue;
        }
        gap_images += 1;
        let img = site.candidate[cell];
        let cover = &site.patch_cover[img * p * 3..(img + 1) * p * 3];
        assert!(
            cover.iter().all(|&c| c == 0),
            "cell {cell}: a gap image sees target"
        );
        let hard = &site.hard_substrate[img * p..(img + 1) * p];
        assert!(
            hard.iter().all(|h| !h),
            "cell {cell}: a gap image sees hard substrate"
        );
    }
    println!(
        "{gap_images} of {} images see only sand and seagrass",
        n * n
    );
    assert!(gap_images >= n * n / 3, "only {gap_images} gap images");
}

#[test]
fn drift_changes_each_species_habitat_from_west_to_east() {
    let west_only = [Habitat::Pavement, Habitat::Reef, Habitat::Rubble];
    let east_only = [Habitat::Sponge, Habitat::Rock, Habitat::Seagrass];
    for seed in [0, 3] {
        let spec = SyntheticSpec {
            seed,
            ..SyntheticSpec::new(SiteKind::Drift)
        };
        let m = spec.site_m;
        let plan = GroundPlan::new(&spec);
        let share = |hs: &[Habitat], x: f64, y: f64| {
            let mix = plan.habitat_mixture(x, y);
            hs.iter().map(|&h| mix[h as usize]).sum::<f64>()
        };
        // East habitats absent in the west third, and the other way round.
        let (mut ew, mut we, mut k) = (0.0f64, 0.0f64, 0);
        for a in 0..40 {
            for b in 0..40 {
                let (x, y) = (
                    (b as f64 + 0.5) / 40.0 * m / 3.0,
                    (a as f64 + 0.5) / 40.0 * m,
                );
                ew = ew.max(share(&east_only, x, y));
                we = we.max(share(&west_only, m - x, y));
                k += 1;
            }
        }
        assert!(
            k > 0 && ew < 0.01,
            "seed {seed}: east habitats reach {ew} in the west"
        );
        assert!(
            we < 0.01,
            "seed {seed}: west habitats reach {we} in the east"
        );
        for s in 0..3 {
            let dominant = |west: bool| {
                let mut total = [0.0; HABITAT_COUNT];
                let mut count = 0;
                for c in plan.colonies().iter().filter(|c| c.species == s) {
                    if (c.x < m / 3.0) != west || (c.x >= m / 3.0 && c.x <= 2.0 * m / 3.0) {
                        continue;
                    }
                    count += 1;
                    for (t, v) in total.iter_mut().zip(plan.habitat_mixture(c.x, c.y)) {
                        *t += v;
                    }
                }
                total[Habitat::Sand as usize] = 0.0;
                let h = (0..HABITAT_COUNT)
                    .max_by(|&a, &b| total[a].total_cmp(&total[b]))
                    .unwrap();
                (Habitat::ALL[h], count)
            };
            let (w, nw) = dominant(true);
            let (e, ne) = dominant(false);
            assert!(
                nw >= 3 && ne >= 3,
                "seed {seed} species {s}: {nw} west and {ne} east colonies"
            );
            assert!(
                west_only.contains(&w),
                "seed {seed} species {s}: west habitat {w:?}"
            );
            assert!(
                east_only.contains(&e),
                "seed {seed} species {s}: east habitat {e:?}"
            );
        }
    }
}

#[test]
fn new_sites_are_seeded() {
    for kind in [SiteKind::Patchy, SiteKind::Drift] {
        let at = |seed| {
            let plan = GroundPlan::new(&SyntheticSpec {
                seed,
                ..SyntheticSpec::new(kind)
            });
            plan.colonies()
                .iter()
                .map(|c| (c.x.to_bits(), c.y.to_bits(), c.r.to_bits(), c.species))
                .collect::<Vec<_>>()
        };
        assert_eq!(at(5), at(5), "{kind:?}: same seed, other colonies");
        assert_ne!(at(5), at(6), "{kind:?}: the seed changes nothing");
    }
}

#[test]
fn synth_renders_the_new_sites() {
    for kind in ["patchy", "drift"] {
        let dir = crate::common::tempdir();
        let out = dir.path().join(kind);
        let o = crate::common::reefscout(&[
            "synth",
            "--site",
            kind,
            "--out",
            out.to_str().unwrap(),
            "--grid",
            "6",
            "--site-m",
            "4",
            "--image-px",
            "32",
            "--thumb-px",
            "32",
        ]);
        assert!(
            o.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let toml = std::fs::read_to_string(out.join("site.toml")).unwrap();
        assert!(toml.contains(&format!("name = \"{kind}\"")), "{toml}");
        assert_eq!(std::fs::read_dir(out.join("images")).unwrap().count(), 36);
    }
}
