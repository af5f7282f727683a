//! The `[planners]` table: the parameters of the planners that take them (lookahead's
//! horizon, flat threshold and kernel; gp-ucb's kernel, noise and β), each default from its
//! planner's own `Default`, checked by its planner's own `validate`.

use super::raw::{Ctx, PlannersToml};
use crate::survey::planner::gp_ucb::GpUcb;
use crate::survey::planner::lookahead::Lookahead;
use crate::survey::policy::Policy;
use crate::Result;
use std::sync::Arc;

/// The planners' parameters of an experiment.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Planners {
    pub lookahead: Lookahead,
    pub gp_ucb: GpUcb,
}

impl Planners {
    /// `policies` with each configurable planner given these parameters.
    pub fn apply(&self, policies: Vec<Policy>) -> Vec<Policy> {
        policies
            .into_iter()
            .map(|mut p| {
                match p.id.planner {
                    "lookahead" => p.planner = Arc::new(self.lookahead.clone()),
                    "gp-ucb" => p.planner = Arc::new(self.gp_ucb.clone()),
                    _ => {}
                }
                p
            })
            .collect()
    }

    /// The `results.csv` columns of the planner parameters, after the original columns.
    pub const COLUMNS: [&'static str; 6] = [
        "lookahead_horizon",
        "lookahead_flat",
        "lookahead_length_scale",
        "gp_ucb_length_scale",
        "gp_ucb_noise",
        "gp_ucb_beta",
    ];

    /// The values of [`Self::COLUMNS`] for a row of `planner`: its own, empty elsewhere.
    pub fn row(&self, planner: &str) -> [String; 6] {
        let (l, g) = (&self.lookahead, &self.gp_ucb);
        let mut row: [String; 6] = Default::default();
        match planner {
            "lookahead" => {
                row[0] = l.horizon.to_string();
                row[1] = l.flat.to_string();
                row[2] = l.length_scale.to_string();
            }
            "gp-ucb" => {
                row[3] = g.length_scale.to_string();
                row[4] = g.noise.to_string();
                row[5] = g.beta.to_string();
            }
            _ => {}
        }
        row
    }
}

pub(super) fn planners(cx: &Ctx<'_>, t: PlannersToml) -> Result<Planners> {
    let mut out = Planners::default();
    let span = t.span.clone();
    if let Some(l) = t.lookahead {
        let p = &mut out.lookahead;
        p.horizon = l.horizon.unwrap_or(p.horizon);
        p.flat = l.flat.unwrap_or(p.flat);
        p.length_scale = l.length_scale.unwrap_or(p.length_scale);
        p.validate()
            .map_err(|e| cx.err(&span, "planners.lookahead", e))?;
    }
    if let Some(g) = t.gp_ucb {
        let p = &mut out.gp_ucb;
        p.length_scale = g.length_scale.unwrap_or(p.length_scale);
        p.noise = g.noise.unwrap_or(p.noise);
        p.beta = g.beta.unwrap_or(p.beta);
        p.validate()
            .map_err(|e| cx.err(&span, "planners.gp-ucb", e))?;
    }
    Ok(out)
}
