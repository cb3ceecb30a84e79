//! One module per subcommand of `funnel`, each an `Args` struct (its flags) with a `run`.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context as _, Result};
use funnel_envs::World;

pub mod adversarial;
pub mod demos;
pub mod envs;
pub mod eval;
pub mod inspect_demos;
pub mod report;
pub mod rl;
pub mod sweep;
pub mod traces;
pub mod train;

/// What every command gets besides its own flags.
#[derive(Debug, Clone)]
pub struct Context {
    /// The configs directory (envs/, experiments/, paper/).
    pub configs: PathBuf,
}

impl Context {
    /// The world of env `id`, from the configs directory.
    pub fn load(&self, id: &str) -> Result<Arc<dyn World>> {
        funnel_envs::load_world(id, &self.configs).with_context(|| format!("loading env '{id}'"))
    }
}

/// The subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// List the envs defined in the configs directory.
    Envs(envs::Args),
    /// Run an expert from S_0 and write its successful episodes to a demo file.
    Demos(demos::Args),
    /// Check a demo file against an env and summarise it.
    InspectDemos(inspect_demos::Args),
    /// Evaluate an actor: in-distribution success over S_0 and robustness over S_R.
    Eval(eval::Args),
    /// Train a method from an experiment config, save the policy, evaluate it and the expert.
    Train(train::Args),
    /// What BMIL's backwards model makes of a run's demos.
    Traces(traces::Args),
    /// Talk to a sweep coordinator: submit, status, watch, cancel.
    Sweep(sweep::Args),
    /// Summary tables from a results store, a study, or result.json / report.json files.
    Report(report::Args),
    /// Reinforcement learning on an env's reward: `funnel rl train`, `funnel rl eval`.
    Rl(rl::Args),
    /// Adversarial imitation across dynamics (RIME and its baselines): `funnel adversarial train`.
    Adversarial(adversarial::Args),
}

impl Command {
    pub fn run(self, ctx: &Context) -> Result<()> {
        match self {
            Command::Envs(a) => a.run(ctx),
            Command::Demos(a) => a.run(ctx),
            Command::InspectDemos(a) => a.run(ctx),
            Command::Eval(a) => a.run(ctx),
            Command::Train(a) => a.run(ctx),
            Command::Traces(a) => a.run(ctx),
            Command::Sweep(a) => a.run(ctx),
            Command::Report(a) => a.run(ctx),
            Command::Rl(a) => a.run(ctx),
            Command::Adversarial(a) => a.run(ctx),
        }
    }
}
