//! The command line: clap subcommands parsed and validated into typed configs before any
//! work starts. Each subcommand lives in its own module and returns `anyhow::Result`.

pub mod bench;
pub mod demo;
pub mod score;
pub mod site;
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
    /// summary.json and one reward plot per site and species.
    Demo(demo::DemoArgs),
    /// Score patch embeddings against class exemplars (safetensors in, safetensors out).
    Score(score::ScoreArgs),
    /// Time the fused scoring on each backend at named shapes.
    Bench(bench::BenchArgs),
    /// Work with site directories (site.toml, cameras.csv, labels, images).
    Site(site::SiteArgs),
    /// Render a synthetic site as a site directory of imagery.
    Synth(synth::SynthArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Score(args) => score::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Site(args) => site::run(&args),
        Command::Synth(args) => synth::run(&args),
    }
}
