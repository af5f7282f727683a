//! The paper's findings, checked one by one on an evaluation's data, and `report.md`: the
//! page a researcher reads, with the tables at t = 25, 40, 50 and 100, the figures and each
//! finding marked holds or fails with its numbers.

use crate::experiment::spec::ExperimentSpec;
use crate::report::record::{CurveRecord, UnitRecord};
use crate::sim::curves::TABLE_TIMES;
use std::fmt::Write;

/// The time at which the paper states its headline comparison.
pub const T_FINDING: usize = 40;
/// Percentage points within which two policies count as performing "similarly", and the
/// largest spread over initial images that counts as insensitive.
pub const SIMILAR_PTS: f64 = 10.0;

/// One finding of the paper, checked.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Finding {
    pub claim: String,
    /// `None` where the data holds nothing to check it on.
    pub holds: Option<bool>,
    pub evidence: String,
}

/// The records at the base point: initial image 0 and the first sweep point (records come
/// sorted, so the smallest values).
fn base(records: &[UnitRecord]) -> Vec<&UnitRecord> {
    let Some(b) = records.iter().find(|r| r.unit.init == 0) else {
        return Vec::new();
    };
    records
        .iter()
        .filter(|r| {
            let (u, b) = (&r.unit, &b.unit);
            u.init == 0
                && u.sigma_target == b.sigma_target
                && u.sigma_context == b.sigma_context
                && u.tau == b.tau
                && u.k == b.k
                && u.capacity == b.capacity
        })
        .collect()
}

/// A curve's value at `t`: the policy with `context`, or its only variant.
fn value(r: &UnitRecord, policy: &str, context: Option<&str>, t: usize) -> Option<f64> {
    curve(r, policy, context)?.mean_pct.get(t).copied()
}

/// The curve of `policy` with `context`, or with another buffer where that one is absent.
fn curve<'a>(r: &'a UnitRecord, policy: &str, context: Option<&str>) -> Option<&'a CurveRecord> {
    let mut it = r.curves.iter().filter(|c| c.policy == policy);
    match context {
        Some(ctx) => r
            .curves
            .iter()
            .find(|c| c.policy == policy && c.context == ctx)
            .or_else(|| it.next()),
        None => it.next(),
    }
}

/// The method's buffer: Running, as the paper's method updates it online.
const METHOD: Option<&str> = Some("running");

fn pair_check(
    recs: &[&UnitRecord],
    claim: &str,
    a: (&str, Option<&str>),
    b: (&str, Option<&str>),
    test: impl Fn(f64, f64) -> bool,
) -> Finding {
    let mut lines = Vec::new();
    let mut all = true;
    for r in recs {
        let (Some(ca), Some(cb)) = (curve(r, a.0, a.1), curve(r, b.0, b.1)) else {
            continue;
        };
        // A buffer that is absent falls back to the other: never compare a curve to itself.
        if std::ptr::eq(ca, cb) {
            continue;
        }
        if let (Some(&x), Some(&y)) = (ca.mean_pct.get(T_FINDING), cb.mean_pct.get(T_FINDING)) {
            let ok = test(x, y);
            all &= ok;
            lines.push(format!(
                "{} {}: {:.1} vs {:.1}{}",
                r.unit.site,
                r.unit.species,
                x,
                y,
                if ok { "" } else { " ✗" }
            ));
        }
    }
    Finding {
        claim: claim.to_string(),
        holds: (!lines.is_empty()).then_some(all),
        evidence: lines.join("; "),
    }
}

/// Checks the paper's six findings.
pub fn check(records: &[UnitRecord]) -> Vec<Finding> {
    let recs = base(records);
    let mut out = vec![
        pair_check(
            &recs,
            &format!("Target+EC samples more target than the lawnmower at t={T_FINDING}"),
            ("target+ec", METHOD),
            ("lawnmower", None),
            |x, y| x > y,
        ),
        pair_check(
            &recs,
            &format!("Target+EC beats Target alone at t={T_FINDING}"),
            ("target+ec", METHOD),
            ("target", METHOD),
            |x, y| x > y,
        ),
        pair_check(
            &recs,
            &format!("EC alone performs similarly to Target alone (within {SIMILAR_PTS} points at t={T_FINDING})"),
            ("ec", METHOD),
            ("target", METHOD),
            |x, y| (x - y).abs() <= SIMILAR_PTS,
        ),
    ];
    // Segmentation worst among the greedy policies.
    let mut lines = Vec::new();
    let mut all = true;
    for r in &recs {
        let Some(seg) = value(r, "segmentation", None, T_FINDING) else {
            continue;
        };
        let others: Vec<f64> = r
            .curves
            .iter()
            .filter(|c| c.policy != "lawnmower" && c.policy != "segmentation")
            .filter_map(|c| c.mean_pct.get(T_FINDING).copied())
            .collect();
        if others.is_empty() {
            continue;
        }
        let min = others.iter().cloned().fold(f64::INFINITY, f64::min);
        let ok = seg < min;
        all &= ok;
        lines.push(format!(
            "{} {}: {seg:.1} vs lowest other {min:.1}{}",
            r.unit.site,
            r.unit.species,
            if ok { "" } else { " ✗" }
        ));
    }
    out.push(Finding {
        claim: format!("Segmentation alone is the worst greedy signal at t={T_FINDING}"),
        holds: (!lines.is_empty()).then_some(all),
        evidence: lines.join("; "),
    });
    out.push(pair_check(
        &recs,
        &format!("Running context is at least as good as Fixed (Target+EC, t={T_FINDING}, within {SIMILAR_PTS} points or better)"),
        ("target+ec", Some("running")),
        ("target+ec", Some("fixed")),
        |x, y| x >= y - SIMILAR_PTS,
    ));
    // Insensitivity to the initial image.
    let mut groups: std::collections::BTreeMap<(String, String), Vec<f64>> = Default::default();
    let b0 = recs.first().map(|r| r.unit.clone());
    for r in records {
        let u = &r.unit;
        let same_point = b0.as_ref().is_some_and(|b| {
            u.sigma_target == b.sigma_target
                && u.sigma_context == b.sigma_context
                && u.tau == b.tau
                && u.k == b.k
                && u.capacity == b.capacity
        });
        if same_point {
            if let Some(v) = value(r, "target+ec", METHOD, T_FINDING) {
                groups
                    .entry((u.site.clone(), u.species.clone()))
                    .or_default()
                    .push(v);
            }
        }
    }
    let mut lines = Vec::new();
    let mut all = true;
    for ((site, species), v) in groups.iter().filter(|(_, v)| v.len() > 1) {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let ok = hi - lo <= SIMILAR_PTS;
        all &= ok;
        lines.push(format!(
            "{site} {species}: {} images, {lo:.1}–{hi:.1} (spread {:.1}){}",
            v.len(),
            hi - lo,
            if ok { "" } else { " ✗" }
        ));
    }
    out.push(Finding {
        claim: format!("Target+EC is insensitive to the initial image (spread ≤ {SIMILAR_PTS} points at t={T_FINDING})"),
        holds: (!lines.is_empty()).then_some(all),
        evidence: if lines.is_empty() {
            "needs initial_images ≥ 2".into()
        } else {
            lines.join("; ")
        },
    });
    out
}

/// `report.md`.
pub fn report_md(
    spec: &ExperimentSpec,
    records: &[UnitRecord],
    missing: &[String],
    found: &[Finding],
    figures: &[String],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Evaluation: {}\n", spec.name);
    let _ = writeln!(
        md,
        "{} units complete, {} missing; {} trials per greedy policy; seed {}.\n",
        records.len(),
        missing.len(),
        spec.trials,
        spec.seed
    );
    if !missing.is_empty() {
        let _ = writeln!(md, "Missing units: {}\n", missing.join(", "));
    }
    let _ = writeln!(md, "## The paper's findings\n");
    let _ = writeln!(md, "| finding | result | numbers |\n| --- | --- | --- |");
    for f in found {
        let verdict = match f.holds {
            Some(true) => "holds",
            Some(false) => "fails",
            None => "not checked",
        };
        let _ = writeln!(md, "| {} | **{verdict}** | {} |", f.claim, f.evidence);
    }
    let _ = writeln!(
        md,
        "\nValues are the percent of the target sampled at t = {T_FINDING} (percent of the \
         lawnmower's length), mean over trials, at the first sweep point and initial image 0; \
         Target, EC and Target+EC use the Running buffer.\n"
    );
    let _ = writeln!(md, "## Tables\n");
    for r in records {
        let u = &r.unit;
        let _ = writeln!(
            md,
            "### {} {} — init {}, σ = ({}, {}), τ = {}, K = {}, M = {}\n",
            u.site, u.species, u.init, u.sigma_target, u.sigma_context, u.tau, u.k, u.capacity
        );
        let mut head = "| policy | context |".to_string();
        let mut rule = "| --- | --- |".to_string();
        for t in TABLE_TIMES {
            head += &format!(" t={t} |");
            rule += " ---: |";
        }
        let _ = writeln!(md, "{head}\n{rule}");
        for c in &r.curves {
            let mut row = format!("| {} | {} |", c.policy, c.context);
            for t in TABLE_TIMES {
                row += &format!(" {:.1} ± {:.1} |", c.mean_pct[t], c.std_pct[t]);
            }
            let _ = writeln!(md, "{row}");
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(md, "## Figures\n");
    for f in figures {
        let _ = writeln!(md, "![{f}]({f})\n");
    }
    md
}
