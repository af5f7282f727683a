//! The command line: clap subcommands parsed and validated into typed configs before any
//! work starts. Each subcommand lives in its own module and returns `anyhow::Result`; the
//! flags several share live in [`args`], and no command module imports another. Every
//! default comes from the library module that owns the idea.

pub mod args;
pub mod bench;
pub mod demo;
pub mod embed;
pub mod evaluate;
pub mod import;
#[cfg(feature = "label")]
pub mod label;
pub mod online;
pub mod score;
pub mod simulate;
pub mod site;
pub mod store;
pub mod synth;

use clap::{Parser, Subcommand};

/// reefscout: one-shot coral search with environment context.
#[derive(Debug, Parser)]
#[command(name = "reefscout", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run both synthetic sites, all three species and every policy; write curves.csv,
    /// summary.json and per site and species a reward plot, a heatmap and a scatter.
    Demo(demo::DemoArgs),
    /// Render a synthetic site as a site directory of imagery.
    Synth(synth::SynthArgs),
    /// Embed images with an ONNX DINOv2 model into a resumable patch-embedding store.
    Embed(embed::EmbedArgs),
    /// Inspect an embedding store.
    Store(store::StoreArgs),
    /// Work with site directories (site.toml, cameras.csv, labels, images).
    Site(site::SiteArgs),
    /// Build a site directory from a real survey's files, or clicks files from annotations.
    Import(import::ImportArgs),
    /// Replay every policy over a site directory and its embedding store.
    Simulate(simulate::SimulateArgs),
    /// The vehicle side: drive one survey from JSON lines on stdin.
    Online(online::OnlineArgs),
    /// Score patch embeddings against class exemplars (safetensors in, safetensors out).
    Score(score::ScoreArgs),
    /// Time the fused scoring on each backend at named shapes.
    Bench(bench::BenchArgs),
    /// Run an experiment file's units (sharded, resumable, on Slurm) and report them.
    Evaluate(evaluate::EvaluateArgs),
    /// Serve the operator's label page: click target patches, see detections, save clicks.
    #[cfg(feature = "label")]
    Label(label::LabelArgs),
    /// Not in this build: refuses in one line, whatever follows.
    #[cfg(not(feature = "label"))]
    #[command(hide = true, disable_help_flag = true)]
    Label {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Synth(args) => synth::run(&args),
        Command::Embed(args) => embed::run(&args),
        Command::Store(args) => store::run(&args),
        Command::Site(args) => site::run(&args),
        Command::Import(args) => import::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Online(args) => online::run(&args),
        Command::Score(args) => score::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        #[cfg(feature = "label")]
        Command::Label(args) => label::run(&args),
        #[cfg(not(feature = "label"))]
        Command::Label { .. } => {
            anyhow::bail!("label: this reefscout was built without the label feature")
        }
    }
}
