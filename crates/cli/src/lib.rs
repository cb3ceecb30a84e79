//! The `funnel` command line as a library: [`commands`] holds one module per subcommand (its
//! flags and its `run`), [`report`] the summary tables the `report` command prints and the
//! docs are generated from, [`heatmaps`] its per-cell pictures of a store. The binary is [`main`].

pub mod commands;
pub mod heatmaps;
pub mod plan;
pub mod report;

use std::path::PathBuf;

use clap::Parser;

/// `funnel`: robust imitation learning from a few demonstrations.
#[derive(Debug, Parser)]
#[command(name = "funnel", version = funnel_core::code_version(), about = "Robust imitation learning from a few demonstrations")]
pub struct Cli {
    /// Directory holding envs/, experiments/ and paper/ (default: $FUNNEL_CONFIGS, else the
    /// checkout's configs/).
    #[arg(long, global = true)]
    configs: Option<PathBuf>,
    /// Threads for torch, env stepping and evaluation (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: commands::Command,
}

/// Parses the arguments, starts up (floating-point mode, logging, threads) and runs the
/// command; an error is printed with its causes.
pub fn main() -> std::process::ExitCode {
    funnel_core::exit(run().map_err(|e| e.chain().map(|c| c.to_string()).collect::<Vec<_>>()))
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    funnel_worker::cli::start(cli.threads)?;
    let ctx = commands::Context {
        configs: cli.configs.unwrap_or_else(funnel_core::paths::configs_dir),
    };
    cli.command.run(&ctx)
}
