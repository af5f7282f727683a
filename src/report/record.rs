//! The plain records a run leaves: a unit's identity ([`Unit`]) and everything it
//! recorded ([`UnitRecord`]). `evaluate` writes and reads them; the report draws its
//! figures from them without knowing where they came from.

use crate::sim::curves::RewardCurve;
use crate::sim::SpeciesRun;
use crate::site::CandidateRule;
use crate::util::choice::Choice;
use crate::Result;
use serde::{Deserialize, Serialize};

/// One unit of work: every policy and trial of one configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    pub site: String,
    pub species: String,
    /// Index of the initial image (0-based).
    pub init: usize,
    pub sigma_target: f64,
    pub sigma_context: f64,
    pub tau: u32,
    pub k: usize,
    pub capacity: usize,
    /// Which covering image a visit observes; records written before the rule existed
    /// read as `nearest`.
    #[serde(default)]
    pub candidates: CandidateRule,
}

impl Unit {
    /// The unit's folder name: every field, readable, e.g.
    /// `sparse-gorgonia-i0-st0.3-sc0.1-tau5-k25-m200`, then `-c<rule>` where the candidate
    /// rule is not the default `nearest` (so `-crandom`).
    pub fn id(&self) -> String {
        let rule = match self.candidates {
            CandidateRule::Nearest => String::new(),
            other => format!("-c{}", other.choice_name()),
        };
        format!(
            "{}-{}-i{}-st{}-sc{}-tau{}-k{}-m{}{rule}",
            self.site,
            self.species,
            self.init,
            self.sigma_target,
            self.sigma_context,
            self.tau,
            self.k,
            self.capacity
        )
    }

    /// The order of `results.csv`: by every field, numbers compared as numbers.
    pub fn cmp_key(&self, other: &Unit) -> std::cmp::Ordering {
        (self.site.as_str(), self.species.as_str(), self.init)
            .cmp(&(other.site.as_str(), other.species.as_str(), other.init))
            .then(self.sigma_target.total_cmp(&other.sigma_target))
            .then(self.sigma_context.total_cmp(&other.sigma_context))
            .then((self.tau, self.k, self.capacity).cmp(&(other.tau, other.k, other.capacity)))
            .then(self.candidates.cmp(&other.candidates))
    }
}

/// One curve as a unit records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRecord {
    pub policy: String,
    pub context: String,
    pub mean_pct: Vec<f64>,
    pub std_pct: Vec<f64>,
    pub trials: usize,
}

/// Everything a complete unit recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitRecord {
    pub id: String,
    pub unit: Unit,
    /// The initial image (index in the site's camera order) and its clicked patches.
    pub clicks_image: usize,
    pub clicks_patches: Vec<usize>,
    pub context_sample: Vec<u32>,
    pub curves: Vec<CurveRecord>,
    /// The simulator's counters (`RunStats`).
    pub stats: serde_json::Map<String, serde_json::Value>,
    /// The per-cell maps of the Fixed buffer, for the heatmaps and the scatter.
    pub maps: crate::sim::CellMaps,
    pub wall_s: f64,
    pub engine: String,
    /// The site's source: synthetic parameters, or the store and model hashes.
    pub site_info: serde_json::Value,
}

impl UnitRecord {
    pub fn new(
        unit: &Unit,
        run: &SpeciesRun,
        wall_s: f64,
        engine: String,
        site_info: serde_json::Value,
    ) -> Self {
        let stats = match serde_json::to_value(&run.stats).expect("JSON of counters") {
            serde_json::Value::Object(m) => m,
            _ => Default::default(),
        };
        UnitRecord {
            id: unit.id(),
            unit: unit.clone(),
            clicks_image: run.clicks.image,
            clicks_patches: run.clicks.patches.clone(),
            context_sample: run.context_sample.clone(),
            curves: run
                .curves
                .iter()
                .map(|c| CurveRecord {
                    policy: c.policy.policy_name(),
                    context: c.policy.context_name().to_string(),
                    mean_pct: c.mean_pct.clone(),
                    std_pct: c.std_pct.clone(),
                    trials: c.trials,
                })
                .collect(),
            stats,
            maps: run.maps.clone(),
            wall_s,
            engine,
            site_info,
        }
    }

    /// The unit's curves as the simulator's type.
    pub fn reward_curves(&self) -> Result<Vec<RewardCurve>> {
        self.curves
            .iter()
            .map(|c| {
                Ok(RewardCurve {
                    site: self.unit.site.clone(),
                    species: self.unit.species.clone(),
                    policy: crate::survey::policy::PolicyId::from_columns(&c.policy, &c.context)?,
                    mean_pct: c.mean_pct.clone(),
                    std_pct: c.std_pct.clone(),
                    trials: c.trials,
                })
            })
            .collect()
    }

    /// The unit as a `SpeciesRun`, for the per-cell figures.
    pub fn species_run(&self) -> Result<SpeciesRun> {
        Ok(SpeciesRun {
            site: self.unit.site.clone(),
            species: self.unit.species.clone(),
            clicks: crate::survey::clicks::Clicks {
                image: self.clicks_image,
                patches: self.clicks_patches.clone(),
            },
            context_sample: self.context_sample.clone(),
            curves: self.reward_curves()?,
            stats: Default::default(),
            maps: self.maps.clone(),
            paths: Vec::new(),
        })
    }
}
