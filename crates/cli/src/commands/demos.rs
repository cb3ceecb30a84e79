//! `funnel demos`: run an expert from S_0 and write its successful episodes to a demo file.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use funnel_experts::demos;
use funnel_worker::progress::bar;
use tracing::info;

use super::Context;

/// Run an expert from S_0 and write its successful episodes to a demo file.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Env id (a file stem of configs/envs/).
    #[arg(long)]
    env: String,
    /// Number of successful episodes to keep.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Run seed (drives the start states).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Expert: `expert` (the env's default), an expert's name, an RL policy trained on the env
    /// (`funnel rl train`: its directory or policy.safetensors), or a DAPG policy file
    /// (`*.pickle`, Relocate).
    #[arg(long, default_value = "expert")]
    expert: String,
    /// Std of Gaussian noise added to the expert's actions (varied demos from a single
    /// start state, e.g. 0.1 for Fetch).
    #[arg(long, default_value_t = 0.0)]
    action_noise: f64,
    /// The expert draws its actions from its own Gaussian (RL and DAPG policies), with a stream
    /// of the seed (the paper's Relocate demos).
    #[arg(long)]
    sample: bool,
    /// End every episode at its first success (Fetch judges success at the last step, so
    /// its demos otherwise hold the block at the goal until the horizon).
    #[arg(long)]
    stop_at_success: bool,
    /// Output file (safetensors).
    #[arg(long)]
    out: PathBuf,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let Args {
            env,
            episodes,
            seed,
            expert,
            action_noise,
            sample,
            stop_at_success,
            out,
        } = self;
        let opts = demos::CollectOptions {
            action_noise,
            stop_at_success,
        };
        let (env, expert, out) = (env.as_str(), expert.as_str(), out.as_path());

        anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
        let world = ctx.load(env)?;
        let acting = if sample {
            funnel_experts::Acting::Sample(funnel_core::seed::derive(seed, "demo-sample"))
        } else {
            funnel_experts::Acting::Mean
        };
        let mut actor = funnel_experts::make_expert_acting(&world, expert, acting)?;
        info!(
            env,
            expert = actor.name(),
            episodes,
            seed,
            action_noise = opts.action_noise,
            stop_at_success = opts.stop_at_success,
            "collecting demos"
        );
        let pb = bar(episodes as u64, "demos");
        let set = demos::collect(world.as_ref(), actor.as_mut(), episodes, seed, opts, &|n| {
            pb.inc(n as u64)
        })?;
        pb.finish_and_clear();
        set.save(out)
            .with_context(|| format!("writing {}", out.display()))?;
        println!(
            "wrote {}: {} episodes, {} transitions (mean length {:.1}) of env {} by expert {} (seed {seed})",
            out.display(),
            set.meta.episodes,
            set.len(),
            set.len() as f64 / set.meta.episodes as f64,
            set.meta.env,
            set.meta.expert
        );
        Ok(())
    }
}
