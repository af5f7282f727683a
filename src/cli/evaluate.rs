//! `reefscout evaluate`: parses the command line and calls [`crate::experiment::evaluate`]:
//! run (a shard of) an experiment's units, list its plan, write its Slurm scripts, or merge
//! its report.

use crate::experiment::evaluate::{
    self as ev, shard::Shard, slurm, spec::ExperimentSpec, Progress,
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
    #[arg(long, value_enum)]
    pub backend: Option<BackendChoice>,
    /// Memory cap of the simulator's pair-score cache per unit, in MiB (default 4096);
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

fn backend_name(b: BackendChoice) -> &'static str {
    match b {
        BackendChoice::Auto => "auto",
        BackendChoice::Gpu => "gpu",
        BackendChoice::Cpu => "cpu",
        BackendChoice::CpuF32 => "cpu-f32",
    }
}

pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    if let Some(EvaluateCommand::Report { dir }) = &args.command {
        return report(dir);
    }
    let (Some(path), Some(out)) = (&args.experiment, &args.out) else {
        anyhow::bail!("give EXP.toml and --out DIR");
    };
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))?;
    let abs = std::path::absolute(path).map_err(|e| Error::io("resolve", path, e))?;
    let mut spec = ExperimentSpec::parse(&text, &abs)?;
    if let Some(mib) = args.cache_mib {
        spec.cache_bytes = crate::sim::cache_bytes("--cache-mib", mib)?;
    }
    if args.plan {
        let plan = ev::plan(&spec, out)?;
        if args.json {
            let done = plan.iter().filter(|p| p.done).count();
            let json = serde_json::json!({"units": plan.len(), "done": done, "plan": plan});
            println!(
                "{}",
                serde_json::to_string_pretty(&json).expect("JSON of plain values")
            );
        } else {
            for p in &plan {
                println!(
                    "{}  {} trials  {}",
                    p.id,
                    p.trials,
                    if p.done { "done" } else { "to do" }
                );
            }
            let done = plan.iter().filter(|p| p.done).count();
            println!(
                "{} units, {done} done, {} to do",
                plan.len(),
                plan.len() - done
            );
        }
        return Ok(());
    }
    if args.slurm {
        let units = ev::units::enumerate(&spec)?;
        ev::state::prepare_out(out, &spec, &text)?;
        let binary =
            std::env::current_exe().map_err(|e| Error::io("locate", "reefscout binary", e))?;
        let scripts = slurm::write_scripts(
            &binary,
            &abs,
            out,
            &spec.name,
            units.len(),
            &slurm::SlurmOptions {
                cpus_per_task: args.cpus_per_task,
                time: args.time.clone(),
                partition: args.partition.clone(),
                max_parallel: args.max_parallel,
                backend: args.backend.map(|b| backend_name(b).to_string()),
            },
        )?;
        for line in scripts.commands() {
            println!("{line}");
        }
        return Ok(());
    }
    let explicit = args.shard.as_deref().map(Shard::parse).transpose()?;
    let shard = match explicit {
        Some(s) => Some(s),
        None => Shard::from_env(|k| std::env::var(k).ok())?,
    };
    let choice = match args.backend {
        Some(b) => b,
        None => <BackendChoice as clap::ValueEnum>::from_str(&spec.backend, true)
            .map_err(|e| Error::config("backend", &spec.backend, e))?,
    };
    // Refuse a folder of another experiment before the engine says anything.
    ev::state::prepare_out(out, &spec, &text)?;
    let (engine, notice) = make_engine(choice)?;
    if let Some(n) = notice {
        eprintln!("{n}");
    }
    let whole = Shard::new(0, 1)?;
    let units = ev::units::enumerate(&spec)?;
    let share = shard.unwrap_or(whole).select(&units);
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let steps: u64 = share
        .iter()
        .filter(|u| !ev::state::is_complete(out, u))
        .map(|u| ev::unit_steps(&spec, u))
        .sum();
    let bar = if show {
        ProgressBar::new(steps)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:40} [{bar:30}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    let done = std::cell::Cell::new(0usize);
    let total = share.len();
    let outcome = ev::run(
        &spec,
        &text,
        out,
        shard.unwrap_or(whole),
        engine.as_ref(),
        &|p| match p {
            Progress::Loading(site) => bar.set_message(format!("loading site {site}")),
            Progress::Unit(id) => bar.set_message(format!("unit {}/{total} {id}", done.get() + 1)),
            Progress::Steps(n) => bar.inc(n),
            Progress::UnitDone => done.set(done.get() + 1),
        },
    )?;
    bar.finish_and_clear();
    println!(
        "{}: computed {} units, {} already complete, of {} in {}",
        spec.name,
        outcome.computed,
        outcome.skipped,
        outcome.share,
        shard.map_or("the whole experiment".to_string(), |s| format!(
            "shard {}/{}",
            s.index, s.count
        ))
    );
    if shard.is_none() {
        report(out)?;
    }
    Ok(())
}

fn report(dir: &std::path::Path) -> anyhow::Result<()> {
    let r = ev::merge::report(dir)?;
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
    Ok(())
}
