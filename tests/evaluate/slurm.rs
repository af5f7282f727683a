//! `evaluate --slurm` against a real single-node Slurm (tools/slurm-up.sh): the array and
//! the dependent report job are submitted, waited for, and their `results.csv` compared
//! with an unsharded run. Where Slurm cannot start, the test fails with the reason under
//! CI=1, and says why it did not run otherwise.

use super::{evaluate_ok, whole, write_exp, TINY};
use crate::common::tempdir;
use std::process::Command;
use std::time::{Duration, Instant};

/// Starts Slurm with the repository's script; the reason on failure.
fn slurm_up() -> Result<(), String> {
    // Already up (CI starts it as root before the tests): nothing to do.
    if let Ok(o) = Command::new("sinfo").args(["-h", "-o", "%t"]).output() {
        let state = String::from_utf8_lossy(&o.stdout);
        if o.status.success() && ["idle", "mix", "alloc"].iter().any(|s| state.contains(s)) {
            return Ok(());
        }
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/slurm-up.sh");
    let o = Command::new("bash")
        .arg(script)
        .output()
        .map_err(|e| format!("cannot run {script}: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{script} failed: {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ))
    }
}

fn sh(cmd: &str) -> String {
    let o = Command::new("bash").arg("-c").arg(cmd).output().unwrap();
    assert!(
        o.status.success(),
        "`{cmd}` failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).trim().to_string()
}

/// The job's state per `scontrol`, e.g. COMPLETED (every task of an array).
fn states(job: &str) -> Vec<String> {
    let o = Command::new("scontrol")
        .args(["show", "job", job, "-o"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| {
            l.split_whitespace()
                .find_map(|f| f.strip_prefix("JobState="))
                .map(str::to_string)
        })
        .collect()
}

#[test]
fn slurm_array_and_dependent_report_match_an_unsharded_run() {
    if let Err(why) = slurm_up() {
        if std::env::var_os("CI").is_some() {
            panic!("Slurm could not start: {why}");
        }
        eprintln!("skipping the Slurm test (set CI=1 to make this a failure): {why}");
        return;
    }
    let (_, reference) = whole();
    let dir = tempdir();
    let exp = write_exp(dir.path(), TINY);
    let out = dir.path().join("out");
    let printed = evaluate_ok(
        &exp,
        &out,
        &[
            "--slurm",
            "--cpus-per-task",
            "1",
            "--time",
            "00:10:00",
            "--max-parallel",
            "4",
        ],
    );
    let lines: Vec<&str> = printed.lines().collect();
    assert_eq!(lines.len(), 2, "{printed}");
    assert!(
        lines[0].starts_with("jid=$(sbatch --parsable ") && lines[0].contains("evaluate.sbatch")
    );
    assert!(
        lines[1].starts_with("sbatch --dependency=afterok:$jid ")
            && lines[1].contains("report.sbatch")
    );
    let script = std::fs::read_to_string(out.join("evaluate.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-11%4"), "{script}");
    // Submit from another folder, as the printed lines do, with the printed lines.
    let elsewhere = tempdir();
    let job = sh(&format!(
        "cd {} && {} && echo $jid && {} >/dev/null",
        elsewhere.path().display(),
        lines[0],
        lines[1].replace("sbatch ", "sbatch --parsable ")
    ));
    let start = Instant::now();
    let report = out.join("summary.json");
    while !report.exists() {
        let st = states(&job);
        assert!(
            !st.iter()
                .any(|s| s == "FAILED" || s == "CANCELLED" || s == "TIMEOUT"),
            "array job {job}: {st:?}; logs in {}",
            out.join("slurm").display()
        );
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "Slurm jobs did not finish in 5 minutes: {st:?}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    assert!(
        states(&job).iter().all(|s| s == "COMPLETED"),
        "{:?}",
        states(&job)
    );
    let got = std::fs::read(out.join("results.csv")).unwrap();
    assert!(
        got == *reference,
        "results.csv from Slurm differs from the unsharded run"
    );
}
