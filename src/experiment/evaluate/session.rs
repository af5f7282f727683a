//! What every `evaluate` invocation does before its work, in one place: read the
//! experiment file, pick the shard and the backend, and open the output folder (checked
//! against the experiment and its inputs, locked, the experiment recorded), so the command
//! line only parses flags and prints.

use super::shard::Shard;
use super::slurm::{self, SlurmOptions, SlurmScripts};
use super::{state, unit_steps, units};
use crate::experiment::spec::{ExperimentSpec, SiteSource};
use crate::score::backend::BackendChoice;
use crate::site::manifest::read_manifest;
use crate::store::file::StoreFile;
use crate::util::lock::OutputLock;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// An experiment file, read and validated.
pub struct Experiment {
    pub spec: ExperimentSpec,
    /// The file's text, recorded in the output folder.
    pub text: String,
    /// The file's absolute path (paths inside it are relative to it).
    pub path: PathBuf,
}

impl Experiment {
    pub fn read(path: &Path) -> Result<Self> {
        let text = crate::util::inputs::read_text(path, "experiment file")?;
        let abs = std::path::absolute(path).map_err(|e| Error::io("resolve", path, e))?;
        let spec = ExperimentSpec::parse(&text, &abs)?;
        Ok(Self {
            spec,
            text,
            path: abs,
        })
    }

    /// Checks made before any work, once the file is read: refuses a site whose synthetic
    /// store or trials' state would not fit in memory, naming the file and its keys, and
    /// returns warnings (a `k` above a site's patches per image).
    pub fn preflight(&self) -> Result<Vec<String>> {
        use crate::sim::budget::{check_synthetic_store_fits, check_trials_fit, synthetic_grid};
        let (spec, file) = (&self.spec, self.path.display());
        let max_k = spec.sweep.k.iter().copied().max().unwrap_or(0);
        // Initial image 0 runs `policies`; 1.. run `initial_image_policies`.
        let inits: Vec<usize> = (0..spec.initial_images.min(2)).collect();
        let mut warnings = Vec::new();
        for site in &spec.sites {
            let (grid, patches) = match &site.source {
                SiteSource::Synthetic {
                    dim,
                    grid,
                    patch_side,
                    ..
                } => {
                    check_synthetic_store_fits(
                        &format!(
                            "{file}: site {} grid = {grid}, patch_side = {patch_side}, dim = {dim}",
                            site.name
                        ),
                        *grid,
                        *patch_side,
                        *dim,
                    )?;
                    (synthetic_grid(*grid), patch_side * patch_side)
                }
                SiteSource::Rendered { grid, image_px, .. } => {
                    let side = *image_px / crate::embed::preprocess::PATCH_SIZE as usize;
                    (synthetic_grid(*grid), side * side)
                }
                SiteSource::Dir { dir } => {
                    // The manifest and the store's header: the site is loaded when it runs.
                    let m = read_manifest(dir)?;
                    let patches = StoreFile::open(&m.store_path(dir))?.meta().patches();
                    (m.grid, patches)
                }
            };
            for &init in &inits {
                check_trials_fit(
                    &format!("{file}: trials = {} on site {}", spec.trials, site.name),
                    &grid,
                    &spec.policies_for(init),
                    spec.trials,
                )?;
            }
            let key = format!("{file}: k");
            warnings.extend(crate::survey::context::k_above_patches_notice(
                &key, max_k, patches,
            ));
        }
        Ok(warnings)
    }

    /// The backend: `flag` where given, else the file's `backend`.
    pub fn backend(&self, flag: Option<BackendChoice>) -> Result<BackendChoice> {
        match flag {
            Some(b) => Ok(b),
            None => Ok(self.spec.backend),
        }
    }

    /// Opens `out` for this experiment before any work: a folder of another experiment,
    /// over an input, or not writable is refused; it is locked (a shard shares the
    /// folder's lock and holds its own), and the experiment is recorded in it. The
    /// returned locks are held while the folder is written.
    pub fn open_out(
        &self,
        out: &Path,
        shard: Option<Shard>,
        notice: &mut dyn FnMut(String),
    ) -> Result<Vec<OutputLock>> {
        state::check_out(out, &self.spec)?;
        let locks = state::lock_out(out, shard, notice)?;
        state::prepare_out(out, &self.spec, &self.text)?;
        Ok(locks)
    }

    /// Trial steps of `shard`'s units not yet complete in `out`, for a progress bar.
    pub fn pending_steps(&self, out: &Path, shard: Shard) -> Result<u64> {
        let units = units::enumerate(&self.spec)?;
        Ok(shard
            .select(&units)
            .iter()
            .filter(|u| !state::is_complete(out, u))
            .map(|u| unit_steps(&self.spec, u))
            .sum())
    }

    /// `--slurm`: opens `out` and writes its job-array and report scripts, one array task
    /// per unit, that run `binary`.
    pub fn write_slurm(
        &self,
        binary: &Path,
        out: &Path,
        opts: &SlurmOptions,
        notice: &mut dyn FnMut(String),
    ) -> Result<SlurmScripts> {
        let units = units::enumerate(&self.spec)?;
        let _locks = self.open_out(out, None, notice)?;
        slurm::write_scripts(binary, &self.path, out, &self.spec.name, units.len(), opts)
    }
}

/// The shard to run: `--shard I/N` where given, else a Slurm array task's variables, else
/// none (the whole experiment).
pub fn resolve_shard(flag: Option<&str>) -> Result<Option<Shard>> {
    match flag {
        Some(s) => Shard::parse(s).map(Some),
        None => Shard::from_env(|k| std::env::var(k).ok()),
    }
}
