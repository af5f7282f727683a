//! Units of an experiment: one site × species × initial image × sweep point each, with a
//! stable, readable id derived from its content (not its position in the file), so a unit's
//! folder means the same thing however the file is reordered or sharded.

use super::spec::{ExperimentSpec, SiteSource};
use crate::site::manifest::SiteDir;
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
}

impl Unit {
    /// The unit's folder name: every field, readable, e.g.
    /// `sparse-gorgonia-i0-st0.3-sc0.1-tau5-k25-m200`.
    pub fn id(&self) -> String {
        format!(
            "{}-{}-i{}-st{}-sc{}-tau{}-k{}-m{}",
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
    }
}

/// The species of a site as it defines them, in its order.
pub fn site_species(source: &SiteSource) -> Result<Vec<String>> {
    match source {
        SiteSource::Synthetic { .. } => Ok(crate::site::synthetic::SPECIES
            .iter()
            .map(|s| s.to_string())
            .collect()),
        SiteSource::Dir { dir } => Ok(SiteDir::load(dir)?.species),
    }
}

/// Every unit of the experiment, sorted by id. Unknown species are refused with the line
/// that names them.
pub fn enumerate(spec: &ExperimentSpec) -> Result<Vec<Unit>> {
    let mut units = Vec::new();
    for site in &spec.sites {
        let known = site_species(&site.source)?;
        let species: Vec<String> = match &site.species {
            None => known.clone(),
            Some(list) => {
                for (i, s) in list.iter().enumerate() {
                    if !known.contains(s) {
                        return Err(spec.site_error(
                            site,
                            "site.species",
                            site.species_lines.get(i).copied(),
                            format!(
                                "{s:?} is not a species of site {:?}; it has {}",
                                site.name,
                                known.join(", ")
                            ),
                        ));
                    }
                }
                list.clone()
            }
        };
        for s in site.clicks.keys() {
            if !known.contains(s) {
                return Err(spec.site_error(
                    site,
                    &format!("site.clicks.{s}"),
                    None,
                    format!("{s:?} is not a species of site {:?}", site.name),
                ));
            }
        }
        for sp in &species {
            let inits = site
                .clicks
                .get(sp)
                .map_or(spec.initial_images, |files| files.len());
            for init in 0..inits {
                for &sigma_target in &spec.sweep.sigma_target {
                    for &sigma_context in &spec.sweep.sigma_context {
                        for &tau in &spec.sweep.tau {
                            for &k in &spec.sweep.k {
                                for &capacity in &spec.sweep.capacity {
                                    units.push(Unit {
                                        site: site.name.clone(),
                                        species: sp.clone(),
                                        init,
                                        sigma_target,
                                        sigma_context,
                                        tau,
                                        k,
                                        capacity,
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    units.sort_by_key(|u| u.id());
    units.dedup_by_key(|u| u.id());
    Ok(units)
}
