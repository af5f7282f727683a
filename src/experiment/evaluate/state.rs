//! What an output folder holds between runs: the recorded experiment (so a folder made from
//! another experiment is refused), and one folder per completed unit, `units/<id>/`, whose
//! `unit.json` holds everything the report needs. A unit folder is filled under a temporary
//! name and renamed into place, so its presence marks a complete unit whatever moment a run
//! was killed at, and a rerun redoes only the units that are missing.
//!
//! It also guards the folder: before any work the folder is checked against the
//! experiment's inputs and locked (shards share the folder's lock, each holding its own
//! shard's; a whole run, the report and `--slurm` hold it alone). A unit folder being
//! filled names its writer (`units/.tmp-whole-…` or `.tmp-shard-I-of-N-…`), and a run
//! removes the half-written ones whose writer cannot be alive: all of them when it holds
//! the folder alone; a shard, those of a whole run (excluded by its shared lock) and of its
//! own shard (excluded by its shard lock), never a live sibling's.

use super::shard::Shard;
use crate::experiment::spec::ExperimentSpec;
use crate::report::record::{Unit, UnitRecord};
use crate::util::atomic::write_atomic;
use crate::util::lock::{LockMode, OutputLock};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The recorded copy of the experiment file.
pub const EXPERIMENT_TOML: &str = "experiment.toml";
/// The experiment's identity: its file's absolute path and the hash of its canonical form.
pub const EXPERIMENT_JSON: &str = "experiment.json";
/// The folder of unit folders.
pub const UNITS: &str = "units";
/// A complete unit's record inside its folder.
pub const UNIT_JSON: &str = "unit.json";

#[derive(Debug, Serialize, Deserialize)]
struct Recorded {
    name: String,
    /// The experiment file, absolute (its folder resolves the file's relative paths).
    path: PathBuf,
    /// sha256 of the canonical experiment.
    sha256: String,
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    format!("{:x}", sha2::Sha256::digest(bytes))
}

/// The folder's lock file.
pub const LOCK: &str = ".lock";
/// The report's current file set, a symlink to its hidden folder (see
/// [`crate::util::folder::publish_set`]).
pub const REPORT_SET: &str = "report";

/// Every file the experiment reads: the experiment file, each site directory and each
/// clicks file.
pub fn inputs(spec: &ExperimentSpec) -> Vec<&Path> {
    let mut v = vec![spec.path.as_path()];
    for site in &spec.sites {
        if let crate::experiment::spec::SiteSource::Dir { dir } = &site.source {
            v.push(dir);
        }
        v.extend(site.clicks.values().flatten().map(PathBuf::as_path));
    }
    v
}

/// Whether `evaluate` writes at `rel` inside its folder (the recorded copy of the
/// experiment excepted: it is only written when missing, with the same text).
fn written(rel: &Path) -> bool {
    let name = rel.to_string_lossy();
    [
        UNITS,
        EXPERIMENT_JSON,
        "results.csv",
        "summary.json",
        "report.md",
        "evaluate.sbatch",
        "report.sbatch",
        LOCK,
    ]
    .contains(&name.as_ref())
        || name.starts_with(&format!(".{REPORT_SET}"))
        || (rel.components().count() == 1 && name.ends_with(".png"))
}

/// Refuses `--out` before any work: not a folder, the experiment's input, over an input,
/// or not writable (see [`crate::util::paths::check_folder_writes`]).
pub fn check_out(out: &Path, spec: &ExperimentSpec) -> Result<()> {
    crate::util::paths::check_folder_writes("--out", out, &inputs(spec), &written)
}

/// The locks a run holds on `out` (created if missing): a shard shares the folder's lock
/// and holds its own shard's alone; `None` (a whole run, the report, `--slurm`) holds the
/// folder's alone. A second holder is refused naming the lock file. Then the unit folders
/// killed runs left half-written are removed, those a live writer may be filling excepted
/// (see [`leftover_writer_gone`]).
pub fn lock_out(
    out: &Path,
    shard: Option<Shard>,
    notice: &mut dyn FnMut(String),
) -> Result<Vec<OutputLock>> {
    std::fs::create_dir_all(out).map_err(|e| Error::io("create directory", out, e))?;
    let mode = if shard.is_some() {
        LockMode::Shared
    } else {
        LockMode::Exclusive
    };
    let mut locks = vec![OutputLock::acquire_file(out.join(LOCK), out, mode, notice)?];
    if let Some(s) = shard {
        let name = format!(".shard-{}-of-{}.lock", s.index, s.count);
        let what = out.join(format!("shard {}/{}", s.index, s.count));
        locks.push(OutputLock::acquire_file(
            out.join(name),
            &what,
            LockMode::Exclusive,
            notice,
        )?);
    }
    remove_leftovers(out, shard, notice)?;
    Ok(locks)
}

/// `.tmp-whole-` or `.tmp-shard-I-of-N-`: how the temporary unit folders of a whole run or
/// of one shard begin.
fn temp_prefix(shard: Option<Shard>) -> String {
    match shard {
        None => ".tmp-whole-".to_string(),
        Some(s) => format!(".tmp-shard-{}-of-{}-", s.index, s.count),
    }
}

/// Whether the temporary unit folder `name` was left by a writer that cannot be running
/// while `holder` holds its locks from [`lock_out`]. Holding the folder's lock alone
/// (`None`), no one else writes: every `.tmp-*` is a leftover. A shard holds the folder's
/// lock shared, which excludes a whole run, and its own shard's lock alone, which excludes
/// another run of that shard; a sibling shard's folder (another index or count) may be
/// filled right now, here or on another node, so it is kept for its own shard's rerun or
/// the report to remove.
pub fn leftover_writer_gone(name: &str, holder: Option<Shard>) -> bool {
    match holder {
        None => name.starts_with(".tmp-"),
        Some(_) => name.starts_with(&temp_prefix(None)) || name.starts_with(&temp_prefix(holder)),
    }
}

/// Removes the half-written unit folders in `units/` whose writer is gone (see
/// [`leftover_writer_gone`]), with a notice.
fn remove_leftovers(
    out: &Path,
    holder: Option<Shard>,
    notice: &mut dyn FnMut(String),
) -> Result<()> {
    let units = out.join(UNITS);
    let Ok(entries) = std::fs::read_dir(&units) else {
        return Ok(());
    };
    let mut n = 0;
    for e in entries.flatten() {
        if leftover_writer_gone(&e.file_name().to_string_lossy(), holder) {
            match std::fs::remove_dir_all(e.path()) {
                Ok(()) => n += 1,
                // Renamed into place or removed by its writer since it was listed.
                Err(err) if err.kind() == std::io::ErrorKind::NotFound => {}
                Err(err) => return Err(Error::io("remove", e.path(), err)),
            }
        }
    }
    if n > 0 {
        notice(format!(
            "{}: removed {n} unfinished unit folder{} of a killed run",
            units.display(),
            if n == 1 { "" } else { "s" }
        ));
    }
    Ok(())
}

/// Creates `out` (and `out/units`) and records the experiment there, or checks that `out`
/// was made from the same experiment: a folder of another one is refused.
pub fn prepare_out(out: &Path, spec: &ExperimentSpec, text: &str) -> Result<()> {
    let units = out.join(UNITS);
    std::fs::create_dir_all(&units).map_err(|e| Error::io("create directory", &units, e))?;
    let rec_path = out.join(EXPERIMENT_JSON);
    let sha = sha256_hex(spec.canonical_json().as_bytes());
    if rec_path.exists() {
        let rec = read_recorded(out)?;
        if rec.sha256 != sha {
            return Err(Error::format(
                &rec_path,
                format!(
                    "{} holds the results of another experiment ({:?}, from {}); use a new --out \
                     or remove it",
                    out.display(),
                    rec.name,
                    rec.path.display()
                ),
            ));
        }
        return Ok(());
    }
    write_atomic(&out.join(EXPERIMENT_TOML), text.as_bytes())?;
    let rec = Recorded {
        name: spec.name.clone(),
        path: spec.path.clone(),
        sha256: sha,
    };
    write_atomic(
        &rec_path,
        serde_json::to_string_pretty(&rec)
            .expect("JSON of plain values")
            .as_bytes(),
    )
}

fn read_recorded(out: &Path) -> Result<Recorded> {
    let path = out.join(EXPERIMENT_JSON);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io("read", &path, e))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::format(&path, format!("not an evaluate record: {e}")))
}

/// The experiment recorded in `out`, parsed from its copy as if it sat at its original path.
pub fn recorded_experiment(out: &Path) -> Result<ExperimentSpec> {
    let rec = read_recorded(out)?;
    let copy = out.join(EXPERIMENT_TOML);
    let text = std::fs::read_to_string(&copy).map_err(|e| Error::io("read", &copy, e))?;
    ExperimentSpec::parse(&text, &rec.path).map_err(|e| {
        Error::format(
            &copy,
            format!("the recorded experiment no longer loads: {e}"),
        )
    })
}

/// A unit's folder.
pub fn unit_dir(out: &Path, unit: &Unit) -> PathBuf {
    out.join(UNITS).join(unit.id())
}

/// Whether a unit is complete in `out`.
pub fn is_complete(out: &Path, unit: &Unit) -> bool {
    unit_dir(out, unit).join(UNIT_JSON).is_file()
}

static TEMP: AtomicU64 = AtomicU64::new(0);

/// Writes a unit's folder atomically: filled under a hidden temporary name that names its
/// writer (`shard`, `None` for a whole run; see [`leftover_writer_gone`]), then renamed
/// into place. If another worker finished the same unit first, its folder is kept.
pub fn write_unit(
    out: &Path,
    shard: Option<Shard>,
    record: &UnitRecord,
    curves_csv: &str,
) -> Result<()> {
    let units = out.join(UNITS);
    let dest = units.join(&record.id);
    let tmp = units.join(format!(
        "{}{}-{}-{}",
        temp_prefix(shard),
        record.id,
        std::process::id(),
        TEMP.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io("create directory", &tmp, e))?;
    let json = serde_json::to_string(record).expect("JSON of plain values");
    let filled = write_atomic(&tmp.join("curves.csv"), curves_csv.as_bytes())
        .and_then(|_| write_atomic(&tmp.join(UNIT_JSON), json.as_bytes()));
    if let Err(e) = filled {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    match std::fs::rename(&tmp, &dest) {
        Ok(()) => {
            crate::util::atomic::sync_dir(&units);
            Ok(())
        }
        Err(_) if dest.join(UNIT_JSON).is_file() => {
            let _ = std::fs::remove_dir_all(&tmp);
            Ok(())
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(Error::io("rename unit folder onto", &dest, e))
        }
    }
}

/// Reads a complete unit's record.
pub fn read_unit(out: &Path, unit: &Unit) -> Result<UnitRecord> {
    let path = unit_dir(out, unit).join(UNIT_JSON);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io("read", &path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(&path, format!("not a unit record: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shard_counts_only_its_own_and_whole_runs_leftovers_as_dead() {
        let s = |i, n| Some(Shard::new(i, n).unwrap());
        let id = "sparse-gorgonia-i0-st0.3-sc0.1-tau5-k4-m8-17-0";
        let tmp = |tag: &str| format!(".tmp-{tag}-{id}");
        for (name, whole, shard_1_of_4) in [
            (tmp("whole"), true, true),
            (tmp("shard-1-of-4"), true, true),
            (tmp("shard-0-of-4"), true, false),
            (tmp("shard-1-of-40"), true, false),
            (tmp("shard-11-of-4"), true, false),
            (format!(".tmp-{id}"), true, false),
            (id.to_string(), false, false),
        ] {
            assert_eq!(leftover_writer_gone(&name, None), whole, "{name}");
            assert_eq!(leftover_writer_gone(&name, s(1, 4)), shard_1_of_4, "{name}");
        }
    }
}
