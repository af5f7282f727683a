//! Units of an experiment: one site × species × initial image × sweep point each, with a
//! stable, readable id derived from its content (not its position in the file), so a unit's
//! folder means the same thing however the file is reordered or sharded.

use crate::experiment::spec::ExperimentSpec;
use crate::report::record::Unit;
use crate::Result;

/// Every unit of the experiment, sorted by id. Unknown species are refused with the line
/// that names them.
pub fn enumerate(spec: &ExperimentSpec) -> Result<Vec<Unit>> {
    let mut units = Vec::new();
    for site in &spec.sites {
        let known = site.source.species()?;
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
                for &sigma_target in &spec.sigma_targets(site) {
                    for &sigma_context in &spec.sigma_contexts(site) {
                        for &tau in &spec.sweep.tau {
                            for &k in &spec.sweep.k {
                                for &capacity in &spec.sweep.capacity {
                                    for &candidates in &spec.sweep.candidates {
                                        units.push(Unit {
                                            site: site.name.clone(),
                                            species: sp.clone(),
                                            init,
                                            sigma_target,
                                            sigma_context,
                                            tau,
                                            k,
                                            capacity,
                                            candidates,
                                        });
                                    }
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
