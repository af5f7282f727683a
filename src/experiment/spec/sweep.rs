//! The `[sweep]` table: every list non-empty, each value in its range, defaults from the
//! library's own ([`Thresholds::PAPER`], [`ContextParams::default`]).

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
    let (sigma, context) = (Thresholds::PAPER, ContextParams::default());
    let (sigma_target, st_span) = cx.list_or(
        sw.sigma_target,
        "sweep.sigma_target",
        sigma_decimal(sigma.target),
    )?;
    let (sigma_context, sc_span) = cx.list_or(
        sw.sigma_context,
        "sweep.sigma_context",
        sigma_decimal(sigma.context),
    )?;
    let (tau, _) = cx.list_or(sw.tau, "sweep.tau", context.tau)?;
    let (k, k_span) = cx.list_or(sw.k, "sweep.k", context.k)?;
    let (capacity, cap_span) = cx.list_or(sw.capacity, "sweep.capacity", context.capacity)?;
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

/// The f64 of an f32 threshold's shortest decimal (0.3, not 0.30000001192092896), as the
/// file would write it: unit ids and `results.csv` print it.
pub fn sigma_decimal(x: f32) -> f64 {
    x.to_string().parse().expect("an f32 prints as a decimal")
}
