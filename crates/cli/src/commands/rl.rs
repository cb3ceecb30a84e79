//! `funnel rl train`: one reinforcement-learning run from `configs/rl/<name>.toml`, with a
//! progress bar, resumable; `funnel rl eval`: a trained policy's deterministic episodes;
//! `funnel rl pick`: a finished run's best snapshot as an expert.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use funnel_config::rl::RlConfig;
use funnel_rl::run::{self, RunOptions};

use super::Context;

/// Reinforcement learning: train a policy on an env's reward, or evaluate one.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: RlCommand,
}

#[derive(Debug, clap::Subcommand)]
enum RlCommand {
    /// Train from an RL config into a directory (run again to resume or to see the result).
    Train(TrainArgs),
    /// Run a trained policy's mean action for some episodes and print their returns.
    Eval(EvalArgs),
    /// Write a finished run's best policy (of its snapshots and its final one, by episodes
    /// of their own) into a directory, evaluated as `train` evaluates.
    Pick(PickArgs),
}

#[derive(Debug, clap::Args)]
struct PickArgs {
    /// A finished `funnel rl train` run directory (with snapshots/).
    #[arg(long)]
    run: PathBuf,
    /// Where the picked policy goes (an expert directory, e.g. experts/<env>).
    #[arg(long)]
    out: PathBuf,
    /// Selection episodes per candidate (their starts are not the recorded evaluation's).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
}

#[derive(Debug, clap::Args)]
struct TrainArgs {
    /// RL config (configs/rl/<name>.toml).
    #[arg(long)]
    config: PathBuf,
    /// Run seed: drives initialisation, actions, minibatches, starts and the final episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (default: runs/rl/<config name>-seed<seed>, or
    /// runs/rl/<config name>-<env>-seed<seed> with --env).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Env of the run instead of the config's `env`: one of its dynamics variants, e.g.
    /// `hopper-mass1.5` (configs/envs/hopper-mass1.5.toml) for configs/rl/hopper-ppo.toml.
    #[arg(long)]
    env: Option<String>,
    /// Env steps of the run instead of the config's `total_steps` (a short run).
    #[arg(long)]
    steps: Option<u64>,
    /// Write the resume state every this many updates.
    #[arg(long, default_value_t = 10)]
    checkpoint_every: usize,
    /// Start from this PPO policy (a run's policy.safetensors, the same shapes) instead of
    /// fresh networks: fine-tuning, e.g. the ant arena's walker on a maze's walking task.
    #[arg(long)]
    init: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// A policy.safetensors written by `funnel rl train`.
    #[arg(long)]
    policy: PathBuf,
    /// Episodes from S_0.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the episodes' starts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        match self.command {
            RlCommand::Train(a) => a.run(ctx),
            RlCommand::Eval(a) => a.run(ctx),
            RlCommand::Pick(a) => a.run(ctx),
        }
    }
}

impl TrainArgs {
    fn run(self, ctx: &Context) -> Result<()> {
        let mut config = RlConfig::load(&self.config)?;
        if let Some(steps) = self.steps {
            anyhow::ensure!(steps > 0, "--steps must be at least 1");
            config.total_steps = steps;
        }
        let env_stem = match self.env {
            Some(env) => {
                anyhow::ensure!(!env.is_empty(), "--env must name an env");
                config.env = env.clone();
                format!("-{env}")
            }
            None => String::new(),
        };
        anyhow::ensure!(
            self.checkpoint_every > 0,
            "--checkpoint-every must be at least 1"
        );
        let stem = self
            .config
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "rl".into());
        let out = self.out.unwrap_or_else(|| {
            PathBuf::from(format!("runs/rl/{stem}{env_stem}-seed{}", self.seed))
        });
        let worlds = std::iter::once(&config.env)
            .chain(&config.also)
            .map(|id| ctx.load(id))
            .collect::<Result<Vec<_>>>()?;
        let total = config.total_steps;
        let opts = RunOptions {
            config,
            seed: self.seed,
            out: out.clone(),
            checkpoint_every: self.checkpoint_every,
            init: self.init.clone(),
        };
        let mut progress = UpdateProgress::new(total);
        let mut on_update = |p: &run::Progress| {
            progress.update(p, &format!("episodes {}", p.log.episodes));
            std::ops::ControlFlow::Continue(())
        };
        let outcome = run::train_in(worlds, &opts, &mut on_update)
            .with_context(|| format!("training into {}", out.display()))?;
        progress.finish();
        let log = &outcome.log;
        print_outcome(
            &out,
            outcome.already_done,
            outcome.resumed_from,
            &log.config_hash,
            log.seed,
        );
        let points: Vec<(f64, f64)> = log
            .curve
            .iter()
            .filter_map(|l| l.return_mean.map(|r| (l.steps as f64, r)))
            .collect();
        if !points.is_empty() {
            // the mean over the episodes of the last 10 updates, weighted by their counts
            let smooth: Vec<(f64, f64)> = (0..log.curve.len())
                .filter_map(|i| {
                    let window = &log.curve[i.saturating_sub(9)..=i];
                    let n: usize = window.iter().map(|l| l.episodes).sum();
                    let sum: f64 = window
                        .iter()
                        .filter_map(|l| l.return_mean.map(|r| r * l.episodes as f64))
                        .sum();
                    (n > 0).then(|| (log.curve[i].steps as f64, sum / n as f64))
                })
                .collect();
            funnel_eval::plot::learning_curve(
                &format!("{} on {} (seed {})", log.algorithm, log.env, log.seed),
                "env steps",
                "mean episode return",
                &[
                    funnel_eval::plot::Curve {
                        label: "episodes of each update",
                        points: &points,
                    },
                    funnel_eval::plot::Curve {
                        label: "episodes of the last 10 updates",
                        points: &smooth,
                    },
                ],
                &out.join("curve.png"),
            )?;
        }
        if !outcome.already_done {
            // the command as typed, with the binary's name for its path (a resumed run: the
            // command that finished it, the same as the one that started it)
            let command: Vec<String> = std::iter::once("funnel".to_string())
                .chain(std::env::args().skip(1))
                .collect();
            funnel_core::fs::write_atomic(
                &out.join("command.txt"),
                (command.join(" ") + "\n").as_bytes(),
            )
            .with_context(|| format!("writing {}", out.join("command.txt").display()))?;
        }
        println!(
            "{} on {} (seed {}): {} env steps in {} updates, {:.0} s ({:.0} steps/s)",
            log.algorithm,
            log.env,
            log.seed,
            log.steps,
            log.updates,
            log.seconds,
            log.steps_per_second
        );
        print_eval(&log.eval);
        println!(
            "  wrote {}/{{policy.safetensors, curve.csv, curve.png, train_log.json, command.txt}}",
            out.display()
        );
        Ok(())
    }
}

/// A run of updates on the terminal: a bar of env steps with the update and the return of
/// the last episodes that ended, or, when the bar is hidden (a log file), a line every 10
/// updates; `detail` adds the run's own numbers.
pub(super) struct UpdateProgress {
    bar: indicatif::ProgressBar,
    last_return: Option<f64>,
}

impl UpdateProgress {
    pub(super) fn new(total_steps: u64) -> Self {
        Self {
            bar: funnel_worker::progress::bar(total_steps, "env steps"),
            last_return: None,
        }
    }

    pub(super) fn update(&mut self, p: &run::Progress, detail: &str) {
        self.bar.set_length(p.total_steps);
        self.bar.set_position(p.log.steps);
        if p.log.return_mean.is_some() {
            self.last_return = p.log.return_mean;
        }
        let ret = self
            .last_return
            .map_or_else(|| "-".to_string(), |r| format!("{r:.1}"));
        self.bar.set_message(format!(
            "update {}/{} return {ret} {detail}",
            p.log.update, p.num_updates
        ));
        if self.bar.is_hidden()
            && (p.log.update.is_multiple_of(10) || p.log.update == p.num_updates)
        {
            tracing::info!(
                update = p.log.update,
                updates = p.num_updates,
                steps = p.log.steps,
                return_mean = ret,
                detail,
                seconds = format!("{:.2}", p.log.seconds),
                "training"
            );
        }
    }

    pub(super) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Says whether a run was found finished (nothing trained) or resumed.
pub(super) fn print_outcome(
    out: &Path,
    already_done: bool,
    resumed_from: usize,
    config_hash: &str,
    seed: u64,
) {
    if already_done {
        println!(
            "{} already holds this run (config {config_hash}, seed {seed}); nothing trained",
            out.display()
        );
    } else if resumed_from > 0 {
        println!("resumed after update {resumed_from}");
    }
}

fn print_eval(e: &run::EvalSummary) {
    println!(
        "  mean action, {} episodes from S_0: return {:.1} +- {:.1} (min {:.1}, max {:.1}), length {:.0}, ended healthy / at the goal {:.0}%",
        e.episodes,
        e.return_mean,
        e.return_std,
        e.return_min,
        e.return_max,
        e.length_mean,
        100.0 * e.success_rate
    );
}

impl EvalArgs {
    fn run(self, ctx: &Context) -> Result<()> {
        anyhow::ensure!(self.episodes > 0, "--episodes must be at least 1");
        let mut policy = load(&self.policy)?;
        let env = policy.meta.get("env").cloned().unwrap_or_default();
        let world = ctx.load(&env)?;
        policy.check_env(world.spec(), &self.policy)?;
        let e = run::evaluate(world.as_ref(), &mut policy, self.episodes, self.seed)?;
        println!(
            "{} on {env} ({}):",
            policy.meta.get("algorithm").map_or("rl", String::as_str),
            self.policy.display()
        );
        print_eval(&e);
        Ok(())
    }
}

impl PickArgs {
    fn run(self, ctx: &Context) -> Result<()> {
        let log = funnel_rl::pick::finished(&self.run)?;
        let world = ctx.load(&log.env)?;
        let n = funnel_rl::pick::candidates(&self.run, &log)?.len();
        let bar = funnel_worker::progress::bar(n as u64, "candidates");
        let picked = funnel_rl::pick::pick(
            world.as_ref(),
            &self.run,
            &self.out,
            self.episodes,
            &|done, _| bar.set_position(done as u64),
        )
        .with_context(|| format!("picking from {}", self.run.display()))?;
        bar.finish_and_clear();
        // the run's command, then this one
        let before = std::fs::read_to_string(self.run.join("command.txt")).unwrap_or_default();
        let command: Vec<String> = std::iter::once("funnel".to_string())
            .chain(std::env::args().skip(1))
            .collect();
        let path = self.out.join("command.txt");
        funnel_core::fs::write_atomic(&path, format!("{before}{}\n", command.join(" ")).as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        let p = picked.picked.as_ref().map_or(0, |p| p.steps);
        let best = picked
            .picked
            .as_ref()
            .and_then(|p| p.candidates.iter().find(|c| c.0 == p.steps))
            .map_or(f64::NAN, |c| c.1);
        println!(
            "{} on {} (seed {}): of {n} policies, the one at {p} env steps (of {}) scored best: {best:.1} over {} selection episodes",
            picked.algorithm, picked.env, picked.seed, picked.steps, self.episodes
        );
        print_eval(&picked.eval);
        println!(
            "  wrote {}/{{policy.safetensors, train_log.json, curve.csv, command.txt}}",
            self.out.display()
        );
        Ok(())
    }
}

fn load(path: &Path) -> Result<funnel_rl::policy::RlPolicy> {
    funnel_rl::policy::load(path).with_context(|| format!("opening {}", path.display()))
}
