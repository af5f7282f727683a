//! The `[sweep]` table: every list non-empty, each value in its range, defaults from the
//! library's own ([`Thresholds::PAPER`], `ContextParams::DEFAULT_*`).

use super::raw::{Ctx, SweepToml};
use crate::survey::context::ContextParams;
use crate::survey::scorer::Thresholds;
use crate::Result;

/// The sweep, every list non-empty.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sweep {
    pub sigma_target: Vec<f64>,
    pub sigma_context: Vec<f64>,
    pub tau: Vec<u32>,
    pub k: Vec<usize>,
    pub capacity: Vec<usize>,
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
    Ok(Sweep {
        sigma_target,
        sigma_context,
        tau,
        k,
        capacity,
    })
}
