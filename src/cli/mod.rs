//! The command line: clap subcommands parsed and validated into typed configs before any
//! work starts. Each subcommand lives in its own module and returns `anyhow::Result`.

pub mod bench;
pub mod demo;
pub mod embed;
pub mod score;
pub mod store;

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
    /// Embed images with an ONNX DINOv2 model into a resumable patch-embedding store.
    Embed(embed::EmbedArgs),
    /// Inspect an embedding store.
    Store(store::StoreArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Score(args) => score::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Embed(args) => embed::run(&args),
        Command::Store(args) => store::run(&args),
    }
}
