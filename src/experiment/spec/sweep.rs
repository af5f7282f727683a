//! The `[sweep]` table: every list non-empty, each value in its range, defaults from the
//! library's own ([`Thresholds::PAPER`], `ContextParams::DEFAULT_*`).

use super::raw::{Ctx, SweepToml};
use crate::site::CandidateRule;
use crate::survey::context::ContextParams;
use crate::survey::scorer::Thresholds;
use crate::util::choice::Choice;
use crate::Result;

/// The sweep, every list non-empty.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sweep {
    pub sigma_target: Vec<f64>,
    pub sigma_context: Vec<f64>,
    pub tau: Vec<u32>,
    pub k: Vec<usize>,
    pub capacity: Vec<usize>,
    /// The candidate rules (default `nearest` alone, left out of the identity then).
    #[serde(skip_serializing_if = "is_nearest_only")]
    pub candidates: Vec<CandidateRule>,
}

fn is_nearest_only(rules: &[CandidateRule]) -> bool {
    rules == [CandidateRule::Nearest]
}

pub(super) fn sweep(cx: &Ctx<'_>, sw: SweepToml) -> Result<Sweep> {
    let [target, context] = Thresholds::PAPER.decimal_f64();
    let (sigma_target, st_span) = cx.list_or(sw.sigma_target, "sweep.sigma_target", target)?;
    let (sigma_context, sc_span) = cx.list_or(sw.sigma_context, "sweep.sigma_context", context)?;
    let (tau, _) = cx.list_or(sw.tau, "sweep.tau", ContextParams::DEFAULT_TAU)?;
    let (k, k_span) = cx.list_or(sw.k, "sweep.k", ContextParams::DEFAULT_K)?;
    let (capacity, cap_span) = cx.list_or(
        sw.capacity,
        "sweep.capacity",
        ContextParams::DEFAULT_CAPACITY,
    )?;
    for (values, span, key) in [
        (&sigma_target, &st_span, "sweep.sigma_target"),
        (&sigma_context, &sc_span, "sweep.sigma_context"),
    ] {
        if let Some(s) = values.iter().find(|s| !(0.0..=1.0).contains(*s)) {
            return Err(cx.err(span, key, format!("{s} lies outside [0, 1]")));
        }
    }
    if let Some(&z) = k.iter().find(|&&k| k == 0) {
        return Err(cx.err(&k_span, "sweep.k", format!("{z} must be ≥ 1")));
    }
    for &m in &capacity {
        if let Some(&kk) = k.iter().find(|&&kk| m == 0 || m % kk != 0) {
            return Err(cx.err(
                &cap_span,
                "sweep.capacity",
                format!(
                    "{m} is not a multiple of k = {kk}: the buffer holds whole samples of K patches"
                ),
            ));
        }
    }
    let (names, rule_span) = cx.list_or(
        sw.candidates,
        "sweep.candidates",
        CandidateRule::default().choice_name().to_string(),
    )?;
    let mut candidates = Vec::with_capacity(names.len());
    for name in &names {
        let rule = CandidateRule::from_choice_name(name).ok_or_else(|| {
            let known: Vec<&str> = CandidateRule::every()
                .iter()
                .map(|r| r.choice_name())
                .collect();
            cx.err(
                &rule_span,
                "sweep.candidates",
                format!(
                    "{name:?} is not a candidate rule; use {}",
                    known.join(" or ")
                ),
            )
        })?;
        if !candidates.contains(&rule) {
            candidates.push(rule);
        }
    }
    Ok(Sweep {
        sigma_target,
        sigma_context,
        tau,
        k,
        capacity,
        candidates,
    })
}
