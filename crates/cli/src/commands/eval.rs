//! `funnel eval`: an actor's in-distribution success over S_0 and robustness over S_R, with
//! the heat map (mazes) or the start scatter (Fetch).

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use funnel_core::seed;
use funnel_eval::{EvalConfig, evaluate, plot};
use funnel_worker::progress::bar;
use tracing::info;

use super::Context;

/// Evaluate an actor: in-distribution success over S_0 and robustness over S_R.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Env id (a file stem of configs/envs/).
    #[arg(long)]
    env: String,
    /// The actor: `expert` (the env's default expert) or an expert's name.
    #[arg(long, default_value = "expert")]
    actor: String,
    /// Run seed; start states come from derive(seed, "eval").
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Trials per S_R group (default: the env's, 100 per maze cell, 10,000 for Fetch).
    #[arg(long)]
    trials: Option<usize>,
    /// Trials from S_0 (default: the env's, 100 for mazes, 1,000 for Fetch).
    #[arg(long)]
    in_dist_trials: Option<usize>,
    /// Output directory for report.json and heatmap.png / scatter.png
    /// (default: runs/eval/<env>-<actor>-seed<seed>).
    #[arg(long)]
    out: Option<PathBuf>,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let out = self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!(
                "runs/eval/{}-{}-seed{}",
                self.env, self.actor, self.seed
            ))
        });
        let (env, actor_name, run_seed) = (self.env.as_str(), self.actor.as_str(), self.seed);
        let (trials, in_dist, out) = (self.trials, self.in_dist_trials, out.as_path());

        let world = ctx.load(env)?;
        let defaults = world.eval_trials();
        let trials = trials.unwrap_or(defaults.per_group);
        let in_dist = in_dist.unwrap_or(defaults.in_distribution);
        anyhow::ensure!(
            trials > 0 && in_dist > 0,
            "--trials and --in-dist-trials must be at least 1"
        );
        let mut actor = funnel_experts::make_expert(&world, actor_name)?;
        let cfg = EvalConfig {
            seed: seed::derive(run_seed, "eval"),
            trials_per_group: trials,
            in_distribution_trials: in_dist,
            ..EvalConfig::new(0)
        };
        let total = in_dist + trials * world.robust_groups().len();
        info!(
            env,
            actor = actor.name(),
            run_seed,
            eval_seed = cfg.seed,
            total,
            "evaluating"
        );
        let pb = bar(total as u64, "episodes");
        let report = evaluate(world.as_ref(), actor.as_mut(), &cfg, &|n| pb.inc(n as u64))?;
        pb.finish_and_clear();
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let json_path = out.join("report.json");
        let json = serde_json::to_string_pretty(&report)?;
        funnel_core::fs::write_atomic(&json_path, (json + "\n").as_bytes())
            .with_context(|| format!("writing {}", json_path.display()))?;
        print!("{}", report.table());
        println!("  wrote {}", json_path.display());
        if let Some(png) = plot::region_plot(world.as_ref(), &report, out, "")? {
            println!("  wrote {}", png.display());
        }
        Ok(())
    }
}
