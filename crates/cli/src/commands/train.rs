//! `funnel train`: one job (demos, training, checkpoint, paired evaluation) from an experiment
//! config, with progress bars and the result printed.

use std::path::PathBuf;

use anyhow::Result;
use funnel_worker::progress::Bars;
use tracing::info;

use super::Context;

/// Train a method from an experiment config, save the policy, evaluate it and the expert.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment config (configs/experiments/<method>/<env>.toml).
    #[arg(long)]
    config: PathBuf,
    /// Run seed: drives demos, initialisation, batches, traces and evaluation starts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (default: runs/<method>-<env>-seed<seed>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Scale every epoch count by this factor (e.g. 0.05 for a smoke run).
    #[arg(long, default_value_t = 1.0)]
    budget: f64,
    /// Override trials per S_R group.
    #[arg(long)]
    trials: Option<usize>,
    /// Override trials from S_0.
    #[arg(long)]
    in_dist_trials: Option<usize>,
    /// Continue what a previous run of the same config and seed left in --out: its
    /// policy.safetensors (one stopped during evaluation: training is skipped, evaluation
    /// runs), else its train_state.safetensors (one stopped mid-training: training continues
    /// from the last saved epoch).
    #[arg(long)]
    resume: bool,
    /// Save the training state at epoch boundaries at least this many seconds apart, for
    /// `--resume` (0: every epoch).
    #[arg(long, default_value_t = 600.0)]
    save_state_seconds: f64,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let Args {
            config,
            seed,
            out,
            budget,
            trials,
            in_dist_trials,
            resume,
            save_state_seconds,
        } = self;
        anyhow::ensure!(
            save_state_seconds >= 0.0 && save_state_seconds.is_finite(),
            "--save-state-seconds must be a number of seconds >= 0, got {save_state_seconds}"
        );
        let (configs, config) = (ctx.configs.as_path(), config.as_path());
        anyhow::ensure!(
            budget > 0.0 && budget.is_finite(),
            "--budget must be a positive number, got {budget}"
        );
        let mut cfg = funnel_policy::ExperimentConfig::load(config)?.with_budget(budget);
        if let Some(t) = trials {
            anyhow::ensure!(t > 0, "--trials must be at least 1");
            cfg.eval.trials_per_group = t;
        }
        if let Some(t) = in_dist_trials {
            anyhow::ensure!(t > 0, "--in-dist-trials must be at least 1");
            cfg.eval.in_distribution_trials = t;
        }
        let out = out
            .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}-seed{seed}", cfg.row(), cfg.env)));
        info!(config = %config.display(), method = %cfg.method, env = %cfg.env, seed, budget, epochs = cfg.policy.epochs, policy_steps = cfg.policy_steps(), "training");
        let bars = Bars::new();
        let spec = funnel_worker::job::JobSpec {
            config: &cfg,
            seed,
            configs_dir: configs,
            out_dir: &out,
            resume: if resume {
                funnel_worker::job::Resume::Strict
            } else {
                funnel_worker::job::Resume::Never
            },
            save_state_every: Some(std::time::Duration::from_secs_f64(save_state_seconds)),
        };
        let r = funnel_worker::job::run(&spec, &bars)?;
        // the row: the method, or `<method>-<variant>`
        let method = funnel_config::Row::new(r.method, r.variant.as_deref())
            .map_or_else(|_| r.method.to_string(), |row| row.as_str().to_string());
        println!(
            "{method} on {} (seed {seed}): {} demo episodes, {} policy steps, {} model steps, {:.1} s",
            r.env, r.demos.episodes, r.train.policy_steps, r.train.model_steps, r.seconds
        );
        let width = method.len().max(8);
        println!(
            "  {:<width$} {:>26} {:>26}",
            "", "in-distribution [95% CI]", "robustness [95% CI]"
        );
        let row = |name: &str, in_dist: &funnel_eval::Counts, robust: &funnel_eval::Counts| {
            println!(
                "  {:<width$} {:>26} {:>26}",
                name,
                in_dist.display(),
                robust.display()
            )
        };
        for (name, rep) in [(method.as_str(), &r.policy), ("expert", &r.expert)] {
            row(name, &rep.in_distribution, &rep.robustness);
        }
        if let (Some(p), Some(e)) = (&r.policy.reached, &r.expert.reached) {
            println!(
                "  goal reached at any step (the success above is judged at step {}):",
                r.policy.horizon
            );
            for (name, x) in [(method.as_str(), p), ("expert", e)] {
                row(name, &x.in_distribution, &x.robustness);
            }
        }
        println!(
            "  wrote {}/{{result.json, train_log.json, policy.safetensors}}",
            out.display()
        );
        Ok(())
    }
}
