//! Slurm job scripts for an experiment: a job array with one task per shard, and the merge
//! as a job that depends on the whole array. The scripts name this binary, the experiment
//! file and the output folder by absolute path, so they can be submitted from anywhere.

use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// What the scripts ask of Slurm.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    pub cpus_per_task: Option<usize>,
    /// `HH:MM:SS`.
    pub time: Option<String>,
    pub partition: Option<String>,
    /// At most this many array tasks at once (`--array=0-N%K`).
    pub max_parallel: Option<usize>,
    /// `--backend` passed on to the tasks.
    pub backend: Option<String>,
}

/// The two scripts' paths and the commands that submit them.
#[derive(Debug, Clone)]
pub struct SlurmScripts {
    pub evaluate: PathBuf,
    pub report: PathBuf,
    pub tasks: usize,
}

impl SlurmScripts {
    /// The two `sbatch` commands, the second depending on the first's array.
    pub fn commands(&self) -> [String; 2] {
        [
            format!("jid=$(sbatch --parsable {})", quote(&self.evaluate)),
            format!("sbatch --dependency=afterok:$jid {}", quote(&self.report)),
        ]
    }
}

fn quote(p: &Path) -> String {
    let s = p.display().to_string();
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,".contains(c))
    {
        s
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Checks `HH:MM:SS`.
pub fn check_time(t: &str) -> Result<()> {
    let parts: Vec<&str> = t.split(':').collect();
    let ok = parts.len() == 3
        && parts
            .iter()
            .all(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_digit()))
        && parts[1].parse::<u32>().is_ok_and(|m| m < 60)
        && parts[2].parse::<u32>().is_ok_and(|s| s < 60);
    if ok {
        Ok(())
    } else {
        Err(Error::config("--time", t, "write HH:MM:SS"))
    }
}

/// Writes `out/evaluate.sbatch` (one array task per shard, `tasks` shards) and
/// `out/report.sbatch`.
pub fn write_scripts(
    binary: &Path,
    experiment: &Path,
    out: &Path,
    name: &str,
    tasks: usize,
    opts: &SlurmOptions,
) -> Result<SlurmScripts> {
    let abs = |p: &Path| std::path::absolute(p).map_err(|e| Error::io("resolve", p, e));
    let (binary, experiment, out) = (abs(binary)?, abs(experiment)?, abs(out)?);
    if let Some(t) = &opts.time {
        check_time(t)?;
    }
    let logs = out.join("slurm");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io("create directory", &logs, e))?;
    let job = format!("reefscout-{name}");
    let mut header = String::new();
    if let Some(c) = opts.cpus_per_task {
        header += &format!("#SBATCH --cpus-per-task={c}\n");
    }
    if let Some(t) = &opts.time {
        header += &format!("#SBATCH --time={t}\n");
    }
    if let Some(p) = &opts.partition {
        header += &format!("#SBATCH --partition={p}\n");
    }
    let throttle = opts.max_parallel.map_or(String::new(), |k| format!("%{k}"));
    let backend = opts
        .backend
        .as_ref()
        .map_or(String::new(), |b| format!(" --backend {b}"));
    let evaluate = format!(
        "#!/bin/bash\n\
         # Written by `reefscout evaluate --slurm`: one array task per shard of {name}.\n\
         #SBATCH --job-name={job}\n\
         #SBATCH --array=0-{last}{throttle}\n\
         {header}\
         #SBATCH --output={logs}/evaluate-%A_%a.out\n\
         set -euo pipefail\n\
         exec {bin} evaluate {exp} --out {out}{backend}\n",
        last = tasks.max(1) - 1,
        logs = quote(&logs),
        bin = quote(&binary),
        exp = quote(&experiment),
        out = quote(&out),
    );
    let report = format!(
        "#!/bin/bash\n\
         # Written by `reefscout evaluate --slurm`: the merge of {name}, after the array.\n\
         #SBATCH --job-name={job}-report\n\
         {header}\
         #SBATCH --output={logs}/report-%j.out\n\
         set -euo pipefail\n\
         exec {bin} evaluate report {out}\n",
        logs = quote(&logs),
        bin = quote(&binary),
        out = quote(&out),
    );
    let scripts = SlurmScripts {
        evaluate: out.join("evaluate.sbatch"),
        report: out.join("report.sbatch"),
        tasks,
    };
    write_atomic(&scripts.evaluate, evaluate.as_bytes())?;
    write_atomic(&scripts.report, report.as_bytes())?;
    Ok(scripts)
}
