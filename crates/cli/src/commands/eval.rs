//! `funnel eval`: an actor's in-distribution success over S_0 and robustness over S_R, with
//! the heat map (mazes) or the start scatter (Fetch).

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use funnel_core::seed;
use funnel_eval::{EvalConfig, evaluate, plot};
use funnel_worker::progress::bar;
use tracing::info;

use super::Context;

/// Evaluate an actor (an expert, or a trained policy's checkpoint): in-distribution success
/// over S_0 and robustness over S_R.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Env id (a file stem of configs/envs/); with --policy, the checkpoint's env by default.
    #[arg(long, required_unless_present = "policy")]
    env: Option<String>,
    /// The actor: `expert` (the env's default expert), an expert's name, or an RL policy trained
    /// on the env (its directory or policy.safetensors).
    #[arg(long, default_value = "expert", conflicts_with = "policy")]
    actor: String,
    /// The expert draws its actions from its own Gaussian (RL and DAPG policies), with a stream
    /// of the seed, instead of acting with its mean.
    #[arg(long, conflicts_with = "policy")]
    sample: bool,
    /// A trained policy instead of an expert: the policy.safetensors of any method's run
    /// (`funnel train` or a sweep worker). Its env, config and shape are checked against the
    /// env as it is configured now.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Run seed; start states come from derive(seed, "eval"). With --policy, the
    /// checkpoint's run seed by default (the starts its job was evaluated on).
    #[arg(long)]
    seed: Option<u64>,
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
    /// The multi-goal evaluation instead (mazes; goal-conditioned actors: a gcbc policy, the
    /// planner): the goal moved to every free cell but the start cell in turn, `--trials`
    /// trials from S_0 each (default 20); a policy is reported beside the env's expert on the
    /// same starts and goals. Writes goals.json and the heat maps goals.png (goals-expert.png).
    #[arg(long, conflicts_with = "in_dist_trials")]
    goals: bool,
    /// With --goals: success within this distance of the goal point (the reference's goals).
    #[arg(long, default_value_t = 0.6, requires = "goals")]
    goal_radius: f64,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let (world, mut actor, run_seed) = match &self.policy {
            None => {
                let env = self
                    .env
                    .as_deref()
                    .context("--env is required without --policy")?;
                let world = ctx.load(env)?;
                let seed = self.seed.unwrap_or(0);
                let acting = if self.sample {
                    funnel_experts::Acting::Sample(funnel_core::seed::derive(seed, "eval-sample"))
                } else {
                    funnel_experts::Acting::Mean
                };
                let actor = funnel_experts::make_expert_acting(&world, &self.actor, acting)?;
                (world, actor, seed)
            }
            Some(path) => {
                let (world, saved) = open_policy(ctx, path, self.env.as_deref())?;
                let seed = self.seed.unwrap_or(saved.shape.seed);
                let actor: Box<dyn funnel_envs::Actor> = saved.policy;
                (world, actor, seed)
            }
        };
        let env = world.spec().id.clone();
        let env = env.as_str();
        let out = self.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!("runs/eval/{env}-{}-seed{run_seed}", actor.name()))
        });
        if self.goals {
            let expert = match self.policy {
                Some(_) => Some(funnel_experts::make_expert(&world, "expert")?),
                None => None,
            };
            return goals(
                &world,
                actor,
                expert,
                run_seed,
                self.trials,
                self.goal_radius,
                &out,
            );
        }
        let (trials, in_dist, out) = (self.trials, self.in_dist_trials, out.as_path());
        let defaults = world.eval_trials();
        let trials = trials.unwrap_or(defaults.per_group);
        let in_dist = in_dist.unwrap_or(defaults.in_distribution);
        anyhow::ensure!(
            trials > 0 && in_dist > 0,
            "--trials and --in-dist-trials must be at least 1"
        );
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

/// `funnel eval --goals`: `actor` (and `expert`, on the same starts and goals) towards every
/// goal cell of `world`.
fn goals(
    world: &std::sync::Arc<dyn funnel_envs::World>,
    actor: Box<dyn funnel_envs::Actor>,
    expert: Option<Box<dyn funnel_envs::Actor>>,
    run_seed: u64,
    trials: Option<usize>,
    radius: f64,
    out: &std::path::Path,
) -> Result<()> {
    anyhow::ensure!(
        radius.is_finite() && radius > 0.0,
        "--goal-radius must be a positive distance, got {radius}"
    );
    let cfg = funnel_eval::GoalEvalConfig {
        seed: seed::derive(run_seed, "eval-goals"),
        trials_per_goal: trials.unwrap_or(20),
        radius,
    };
    anyhow::ensure!(cfg.trials_per_goal > 0, "--trials must be at least 1");
    let mut actors = vec![actor];
    actors.extend(expert);
    let episodes = funnel_eval::goal_cells(world.as_ref())?.len() * cfg.trials_per_goal;
    let mut reports = Vec::new();
    for a in &mut actors {
        info!(env = %world.spec().id, actor = a.name(), eval_seed = cfg.seed, "evaluating towards every goal cell");
        let pb = bar(episodes as u64, "episodes");
        let report =
            funnel_eval::evaluate_goals(world.as_ref(), a.as_mut(), &cfg, &|n| pb.inc(n as u64))?;
        pb.finish_and_clear();
        reports.push(report);
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("goals.json");
    let json = serde_json::to_string_pretty(&reports)?;
    funnel_core::fs::write_atomic(&path, (json + "\n").as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    print!(
        "{}",
        funnel_eval::goals_table(&reports.iter().collect::<Vec<_>>())
    );
    println!("  wrote {}", path.display());
    if let Some(task) = world.maze_task() {
        for (report, suffix) in reports.iter().zip(["", "-expert"]) {
            let png = out.join(format!("goals{suffix}.png"));
            plot::goal_heatmap(task, report, &png)?;
            println!("  wrote {}", png.display());
        }
    }
    Ok(())
}

/// The policy saved at `path`, checked against the env it names (or `env`, which must be the
/// same) as that env is configured now.
fn open_policy(
    ctx: &Context,
    path: &std::path::Path,
    env: Option<&str>,
) -> Result<(
    std::sync::Arc<dyn funnel_envs::World>,
    funnel_policy::SavedPolicy,
)> {
    anyhow::ensure!(path.is_file(), "--policy {}: no such file", path.display());
    let saved = funnel_policy::load_saved(path)
        .with_context(|| format!("loading the policy {}", path.display()))?;
    let trained_on = saved.config.env.as_str();
    if let Some(env) = env {
        anyhow::ensure!(
            env == trained_on,
            "--policy {} was trained on {trained_on}, not on --env {env}",
            path.display()
        );
    }
    let world = ctx.load(trained_on)?;
    let spec = world.spec();
    let saved_hash = saved
        .meta
        .get("env_config_hash")
        .map_or("(none)", String::as_str);
    anyhow::ensure!(
        saved_hash == spec.config_hash,
        "--policy {} was trained on {trained_on} as configured then (env config hash {saved_hash}); {} now hashes to {}: the env changed since, evaluate with the configs it was trained with (--configs)",
        path.display(),
        funnel_config::envs::config_path(trained_on, &ctx.configs).display(),
        spec.config_hash
    );
    let (obs, act) = (saved.env_obs_dim(), saved.shape.act_dim);
    anyhow::ensure!(
        (obs, act) == (spec.obs_dim, spec.act_dim),
        "--policy {} maps {obs} observations to {act} actions; {trained_on} has {} and {}",
        path.display(),
        spec.obs_dim,
        spec.act_dim
    );
    info!(policy = %path.display(), method = %saved.config.method, env = trained_on, seed = saved.shape.seed, trained_by = saved.meta.get("code_version").map_or("unknown", String::as_str), "evaluating a saved policy");
    Ok((world, saved))
}
