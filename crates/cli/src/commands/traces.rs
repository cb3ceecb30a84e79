//! `funnel traces`: what BMIL's backwards model makes of a run's demos, per state dimension,
//! and how far its traces' action labels are from the expert's.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Result;
use funnel_envs::World;
use funnel_experts::demos::DemoSet;
use funnel_worker::progress::{Bars, bar};

use super::Context;

/// What BMIL's backwards model makes of a run's demos: per state dimension, the demos'
/// spread of s - s' beside the model's predicted std, and the spread of its traces.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A BMIL experiment config (configs/experiments/bmil/<env>.toml).
    #[arg(long)]
    config: PathBuf,
    /// Run seed: the same demos, model initialisation and trace noise as `funnel train`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fit the model this many times first, as BMIL does once per epoch (warm start).
    #[arg(long, default_value_t = 1)]
    fits: usize,
    /// Trace length (default: the end of the config's rollout-length schedule).
    #[arg(long)]
    length: Option<usize>,
    /// Override the config's `[demos] action_noise` (as a sweep's `overrides` would).
    #[arg(long)]
    action_noise: Option<f64>,
    /// Override the config's `[bmil] trace_noise`: `std` (exp(logvar / 2)) or `reference`
    /// (exp(logvar), the variance as the std, as the reference implementation draws).
    #[arg(long)]
    trace_noise: Option<funnel_config::TraceNoise>,
}

impl Args {
    pub fn run(self, ctx: &Context) -> Result<()> {
        let Args {
            config,
            seed,
            fits,
            length,
            action_noise,
            trace_noise,
        } = self;
        let config = config.as_path();

        let mut cfg = funnel_policy::ExperimentConfig::load(config)?;
        if let Some(noise) = action_noise {
            cfg.demos.action_noise = noise;
        }
        if let (Some(noise), Some(b)) = (trace_noise, cfg.bmil.as_mut()) {
            b.trace_noise = noise;
        }
        let Some(bmil) = cfg
            .bmil
            .as_ref()
            .filter(|_| cfg.method == funnel_config::Method::Bmil)
        else {
            anyhow::bail!(
                "{}: `funnel traces` needs a bmil config (method = \"bmil\"), this one is {}",
                config.display(),
                cfg.method
            );
        };
        anyhow::ensure!(fits > 0, "--fits must be at least 1");
        let length = length.unwrap_or(bmil.rollout_length.end);
        anyhow::ensure!(length > 0, "--length must be at least 1");
        let world = ctx.load(&cfg.env)?;
        let bars = Bars::new();
        let demos = funnel_worker::job::demos_for(&cfg, &world, seed, &bars)?;
        let (obs_low, obs_high) = world.obs_bounds();
        let input = funnel_policy::TrainInput {
            demos: &demos,
            obs_low,
            obs_high,
            seed,
            checkpoint: None,
            goal: None,
        };
        let pb = bar(fits as u64, "model fits");
        let report = funnel_policy::inspect::backward_model_report(
            &input,
            bmil,
            fits,
            length,
            &mut |i, log| {
                tracing::debug!(
                    fit = i,
                    passes = log.passes,
                    holdout_mse = log.holdout_mse,
                    "model fit"
                );
                pb.set_message(format!("holdout mse {:.5}", log.holdout_mse));
                pb.inc(1);
            },
        )?;
        pb.finish_and_clear();
        let last = report.fits.last();
        println!(
            "backwards model of {} on {} (seed {seed}): {} demo transitions, {fits} fits (last: {} passes, holdout mse {:.5}), {} trace steps of length {length}",
            cfg.method,
            cfg.env,
            demos.len(),
            last.map_or(0, |l| l.passes),
            last.map_or(f64::NAN, |l| l.holdout_mse),
            report.traces,
        );
        println!(
            "{:<12} {:>12} {:>12} {:>8} {:>12} {:>12} {:>12} {:>12}",
            "dim",
            "demo s-s'",
            "model std",
            "ratio",
            "model err",
            "trace s-s'",
            "demo state",
            "trace state"
        );
        let labels = &world.spec().obs_labels;
        for (j, d) in report.dims.iter().enumerate() {
            let label = labels.get(j).cloned().unwrap_or_else(|| format!("s{j}"));
            // a dimension the demos move by a constant (time) has no ratio
            let ratio = if d.demo_delta_std > 1e-6 {
                format!("{:.1}", d.model_delta_std / d.demo_delta_std)
            } else {
                "-".into()
            };
            println!(
                "{label:<12} {:>12.4} {:>12.4} {ratio:>8} {:>12.4} {:>12.4} {:>12.4} {:>12.4}",
                d.demo_delta_std,
                d.model_delta_std,
                d.model_delta_err,
                d.trace_delta_std,
                d.demo_obs_std,
                d.trace_obs_std
            );
        }
        println!(
            "(std over the demos / over every trace step; model std: B_S's predicted std of s - s', mean over the demo transitions; ratio = model std / demo s-s'; model err: mean |B_S's mean - (s - s')| over the demo transitions)"
        );
        print_label_agreement(&world, &demos, &report)
    }
}

/// Mean |a - expert(s)| per action dimension over `rows` rows of `obs` / `act`.
fn expert_gap(
    expert: &mut dyn funnel_envs::Actor,
    obs: &[f32],
    act: &[f32],
    obs_dim: usize,
    act_dim: usize,
) -> Result<Vec<f64>> {
    let rows = act.len() / act_dim.max(1);
    let batch = funnel_envs::Batch {
        rows,
        cols: obs_dim,
        data: obs.to_vec(),
    };
    let want = expert
        .act(&batch)
        .map_err(|e| anyhow::anyhow!("the expert could not act on the trace states: {e}"))?;
    let mut gap = vec![0.0; act_dim];
    for (i, (a, e)) in act.iter().zip(&want.data).enumerate() {
        gap[i % act_dim] += f64::from((a - e).abs()) / rows.max(1) as f64;
    }
    Ok(gap)
}

/// How far the traces' action labels are from what the env's expert does at the trace
/// states, per trace step (step 1 holds the first actions), beside the same for the demos.
fn print_label_agreement(
    world: &Arc<dyn World>,
    demos: &DemoSet,
    report: &funnel_policy::inspect::TraceReport,
) -> Result<()> {
    let mut expert = match funnel_experts::make_expert(world, "expert") {
        Ok(e) => e,
        Err(e) => {
            println!("(no expert to compare the trace labels with: {e})");
            return Ok(());
        }
    };
    let (od, ad) = (demos.meta.obs_dim, demos.meta.act_dim);
    let head: Vec<String> = (0..ad).map(|j| format!("a{j}")).collect();
    println!();
    println!(
        "{:<12} {}",
        "|a - expert|",
        head.iter().map(|h| format!("{h:>12}")).collect::<String>()
    );
    let line = |name: &str, gap: &[f64]| {
        println!(
            "{name:<12} {}",
            gap.iter().map(|g| format!("{g:>12.4}")).collect::<String>()
        );
    };
    line(
        "demos",
        &expert_gap(expert.as_mut(), &demos.obs, &demos.act, od, ad)?,
    );
    let per_step = report.traces / report.length.max(1);
    for t in 0..report.length {
        let (o, a) = (t * per_step, (t + 1) * per_step);
        let gap = expert_gap(
            expert.as_mut(),
            &report.trace_obs[o * od..a * od],
            &report.trace_act[o * ad..a * ad],
            od,
            ad,
        )?;
        line(&format!("trace step {}", t + 1), &gap);
    }
    println!(
        "(mean |action label - the expert's action at the same state|: over the demo transitions, and over the traces' samples at each step back from the demo states)"
    );
    Ok(())
}
