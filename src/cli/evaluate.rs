//! `reefscout evaluate`: parses the command line and calls [`crate::experiment::evaluate`]:
//! run (a shard of) an experiment's units, list its plan, write its Slurm scripts, or merge
//! its report.

use super::args::choice;
use crate::experiment::evaluate::{
    self as ev,
    session::{self, Experiment},
    shard::Shard,
    slurm, Progress,
};
use crate::score::backend::{make_engine, BackendChoice};
use crate::Error;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvaluateArgs {
    #[command(subcommand)]
    pub command: Option<EvaluateCommand>,
    /// The experiment file (TOML).
    #[arg(required = true)]
    pub experiment: Option<PathBuf>,
    /// Output folder: the recorded experiment, `units/<id>/`, and the report.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Run only shard I of N (0-based), and write no report. Without it, a Slurm array
    /// task's SLURM_ARRAY_TASK_ID and _COUNT (or _MIN and _MAX) are used when set.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Scoring backend; overrides the file's `backend`.
    #[arg(long, value_parser = choice::<BackendChoice>())]
    pub backend: Option<BackendChoice>,
    /// Memory cap of the simulator's pair-score cache per unit, in MiB (default 4096, or
    /// half this machine's memory if less);
    /// past it, scores are evicted and computed again when needed (same results).
    #[arg(long, value_name = "N")]
    pub cache_mib: Option<usize>,
    /// List the units, their count, the work in each and what is already done.
    #[arg(long)]
    pub plan: bool,
    /// With --plan: print JSON.
    #[arg(long, requires = "plan")]
    pub json: bool,
    /// Write DIR/evaluate.sbatch (a job array, one task per unit) and DIR/report.sbatch,
    /// and print the two sbatch commands.
    #[arg(long, conflicts_with = "plan")]
    pub slurm: bool,
    #[arg(long, requires = "slurm")]
    pub cpus_per_task: Option<usize>,
    /// Slurm time limit per task, HH:MM:SS.
    #[arg(long, requires = "slurm")]
    pub time: Option<String>,
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// At most K array tasks at once.
    #[arg(long, requires = "slurm")]
    pub max_parallel: Option<usize>,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum EvaluateCommand {
    /// Merge the complete units of DIR into results.csv, summary.json, figures, report.md.
    Report {
        /// An evaluate output folder.
        dir: PathBuf,
    },
}

pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    if let Some(EvaluateCommand::Report { dir }) = &args.command {
        return report(dir);
    }
    let (Some(path), Some(out)) = (&args.experiment, &args.out) else {
        anyhow::bail!("give EXP.toml and --out DIR");
    };
    let mut exp = Experiment::read(path)?;
    let warnings = exp.preflight()?;
    let warn = || warnings.iter().for_each(|w| eprintln!("{w}"));
    if let Some(mib) = args.cache_mib {
        exp.spec.cache_bytes = crate::sim::budget::cache_bytes("--cache-mib", mib)?;
    }
    if args.plan {
        warn();
        return print_plan(&ev::plan(&exp.spec, out)?, args.json);
    }
    let mut notice = |n: String| eprintln!("{n}");
    if args.slurm {
        let binary =
            std::env::current_exe().map_err(|e| Error::io("locate", "reefscout binary", e))?;
        let opts = slurm::SlurmOptions {
            cpus_per_task: args.cpus_per_task,
            time: args.time.clone(),
            partition: args.partition.clone(),
            max_parallel: args.max_parallel,
            backend: args.backend.map(|b| b.name().to_string()),
        };
        let scripts = exp.write_slurm(&binary, out, &opts, &mut notice)?;
        warn();
        for line in scripts.commands() {
            println!("{line}");
        }
        return Ok(());
    }
    let shard = session::resolve_shard(args.shard.as_deref())?;
    let choice = exp.backend(args.backend)?;
    // Refuse a folder of another experiment, or over an input, or locked, before the engine
    // says anything. A whole run keeps the lock through its report.
    let _locks = exp.open_out(out, shard, &mut notice)?;
    warn();
    let (engine, engine_notice) = make_engine(choice)?;
    if let Some(n) = engine_notice {
        eprintln!("{n}");
    }
    let share = shard.unwrap_or(Shard::new(0, 1)?);
    let bar = progress_bar(exp.pending_steps(out, share)?);
    let done = std::cell::Cell::new(0usize);
    let total = share.select(&ev::units::enumerate(&exp.spec)?).len();
    let outcome = ev::run(
        &exp.spec,
        &exp.text,
        out,
        shard,
        engine.as_ref(),
        &|p| match p {
            Progress::Loading(site) => bar.set_message(format!("loading site {site}")),
            Progress::Warning(w) => bar.suspend(|| eprintln!("{w}")),
            Progress::Unit(id) => bar.set_message(format!("unit {}/{total} {id}", done.get() + 1)),
            Progress::Steps(n) => bar.inc(n),
            Progress::UnitDone => done.set(done.get() + 1),
        },
    )?;
    bar.finish_and_clear();
    println!(
        "{}: computed {} units, {} already complete, of {} in {}",
        exp.spec.name,
        outcome.computed,
        outcome.skipped,
        outcome.share,
        shard.map_or("the whole experiment".to_string(), |s| format!(
            "shard {}/{}",
            s.index, s.count
        ))
    );
    if shard.is_none() {
        print_report(ev::merge::report(out)?, out);
    }
    Ok(())
}

/// A bar over `steps` trial steps on a terminal; hidden otherwise.
fn progress_bar(steps: u64) -> ProgressBar {
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:40} [{bar:30}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar
}

fn print_plan(plan: &[ev::PlanEntry], json: bool) -> anyhow::Result<()> {
    let done = plan.iter().filter(|p| p.done).count();
    if json {
        let json = serde_json::json!({"units": plan.len(), "done": done, "plan": plan});
        println!(
            "{}",
            serde_json::to_string_pretty(&json).expect("JSON of plain values")
        );
        return Ok(());
    }
    for p in plan {
        println!(
            "{}  {} trials  {}",
            p.id,
            p.trials,
            if p.done { "done" } else { "to do" }
        );
    }
    println!(
        "{} units, {done} done, {} to do",
        plan.len(),
        plan.len() - done
    );
    Ok(())
}

fn report(dir: &std::path::Path) -> anyhow::Result<()> {
    let r = ev::report(dir, &mut |n| eprintln!("{n}"))?;
    print_report(r, dir);
    Ok(())
}

fn print_report(r: ev::merge::ReportOutcome, dir: &std::path::Path) {
    if r.missing.is_empty() {
        println!("report: {} units merged into {}", r.complete, dir.display());
    } else {
        println!(
            "report: {} units merged into {}; {} missing: {}",
            r.complete,
            dir.display(),
            r.missing.len(),
            r.missing.join(", ")
        );
    }
}
