//! `just bench-train`: what training costs per method, against the machine's matmul rate.
//!
//! For each method it trains the shipped config of one env (demos from the env's expert, as
//! `funnel train` does) at a small budget on one thread, and splits the training log's time
//! into its parts: policy steps, the dynamics model's fit (gradient steps and holdout passes),
//! trace generation, VINS's value and dynamics phases. Each part's arithmetic is counted from
//! the networks' shapes (a linear layer of `i x o` on `r` rows is `2 r i o` FLOPs forwards and
//! twice that backwards; activations, losses and the optimizer are not counted), so its
//! achieved GFLOP/s can be set against a 1024^3 sgemm measured in the same run, just before
//! each method. Last, every method's training time is set against its FLOPs at BC's achieved
//! rate: 1.0 means it computes as efficiently as BC's policy steps do.
//!
//! Usage: `bench_train [--env point-umaze] [--budget 0.02] [--seed 0] [--methods bc,bmil,...]
//! [--markdown]` (from the repository root, so that `configs/` is found).

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use clap::Parser;
use funnel_config::{ExperimentConfig, Method, ModelTrainConfig};
use funnel_policy::{TrainInput, TrainLog, trainer};
use funnel_worker::job::{Quiet, demos_for};

#[derive(Parser)]
struct Args {
    /// The env whose shipped configs (configs/experiments/<method>/<env>.toml) are trained.
    #[arg(long, default_value = "point-umaze")]
    env: String,
    /// Scale every epoch count by this factor.
    #[arg(long, default_value_t = 0.02)]
    budget: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Comma-separated methods.
    #[arg(long, default_value = "bc,bmil,bmil-fwd,vins")]
    methods: String,
    /// Print GitHub markdown tables (for docs/performance.md).
    #[arg(long)]
    markdown: bool,
}

/// Multiply-adds of one row through a probabilistic net (trunk, then mean and log-variance
/// heads of `output` each).
fn prob_macs(input: i64, hidden: &[i64], output: i64) -> f64 {
    match hidden.split_last() {
        None => 2.0 * (input * output) as f64,
        Some((&last, inner)) => {
            funnel_models::speed::mlp_macs(input, inner, last) + 2.0 * (last * output) as f64
        }
    }
}

/// One part of a training run: its seconds, steps and FLOPs.
struct Part {
    name: &'static str,
    steps: usize,
    seconds: f64,
    flops: f64,
}

/// The dynamics model's fits of a model-based log: gradient steps (6 x macs per training row
/// per pass) and holdout passes (2 x macs per holdout row per pass).
fn fit_part(log: &TrainLog, transitions: usize, model: &ModelTrainConfig, macs: f64) -> Part {
    let mut part = Part {
        name: "model fit",
        steps: 0,
        seconds: 0.0,
        flops: 0.0,
    };
    let copies = transitions * model.repeat.max(1);
    for fit in log.epochs.iter().filter_map(|e| e.model.as_ref()) {
        let train_rows = copies - fit.holdout_rows;
        part.steps += fit.grad_steps;
        part.seconds += fit.seconds;
        part.flops +=
            fit.passes as f64 * macs * (6.0 * train_rows as f64 + 2.0 * fit.holdout_rows as f64);
    }
    part
}

fn parts(
    cfg: &ExperimentConfig,
    log: &TrainLog,
    obs: i64,
    act: i64,
    transitions: usize,
) -> Vec<Part> {
    let p = &cfg.policy;
    let out = match p.head {
        funnel_config::PolicyHead::Deterministic => act,
        funnel_config::PolicyHead::Gaussian => 2 * act,
        funnel_config::PolicyHead::Gmm => p.gmm.modes as i64 * (2 * act + 1),
    };
    let policy_macs = funnel_models::speed::mlp_macs(obs, &p.hidden, out);
    let model_seconds: f64 = log
        .epochs
        .iter()
        .map(|e| e.model.as_ref().map_or(0.0, |m| m.seconds) + e.trace_seconds.unwrap_or(0.0))
        .sum();
    let epoch_seconds: f64 = log.epochs.iter().map(|e| e.seconds).sum();
    let samples: usize = log.epochs.iter().filter_map(|e| e.model_samples).sum();
    let trace_seconds: f64 = log.epochs.iter().filter_map(|e| e.trace_seconds).sum();
    let mut parts = vec![Part {
        name: "policy",
        steps: log.policy_steps,
        seconds: epoch_seconds - model_seconds,
        flops: 6.0 * (log.policy_steps * p.batch_size) as f64 * policy_macs,
    }];
    let traces = |macs: f64| Part {
        name: "traces",
        steps: samples,
        seconds: trace_seconds,
        flops: 2.0 * samples as f64 * macs,
    };
    match cfg.method {
        // DAgger and DART train interactively: the bench times the methods that learn from demos
        Method::Bc | Method::Gcbc | Method::Dagger | Method::Dart => {}
        Method::Bmil => {
            let b = cfg.bmil.as_ref().expect("validated: [bmil]");
            let h = &b.model.hidden;
            let macs = prob_macs(obs, h, act) + prob_macs(obs + act, h, obs);
            parts.push(fit_part(log, transitions, &b.model, macs));
            parts.push(traces(macs));
        }
        Method::BmilFwd => {
            let f = cfg.bmil_fwd.as_ref().expect("validated: [bmil-fwd]");
            let macs = prob_macs(obs + act, &f.model.hidden, obs);
            parts.push(fit_part(log, transitions, &f.model, macs));
            // every forwards step also asks the policy for its action
            parts.push(traces(macs + policy_macs));
        }
        Method::Vins => {
            let v = cfg.vins.as_ref().expect("validated: [vins]");
            for phase in &log.phases {
                let (name, flops) = match phase.phase.as_str() {
                    "value" => {
                        let macs = funnel_models::speed::mlp_macs(obs, &v.value_hidden, 1);
                        // each batch row: n_perturb + n_interpolations trained copies, and
                        // one target forward
                        let copies = (v.n_perturb + v.n_interpolations) as f64;
                        let rows = (phase.passes * transitions * v.repeat.max(1)) as f64;
                        ("value", rows * macs * (6.0 * copies + 2.0))
                    }
                    "dynamics" => {
                        let macs = funnel_models::speed::mlp_macs(obs + act, &v.model_hidden, obs);
                        let rows = (phase.passes * transitions * v.repeat.max(1)) as f64;
                        ("dynamics", rows * macs * 6.0)
                    }
                    _ => continue,
                };
                parts.push(Part {
                    name,
                    steps: phase.grad_steps,
                    seconds: phase.seconds,
                    flops,
                });
            }
        }
    }
    parts
}

struct Measured {
    method: Method,
    sgemm: f64,
    parts: Vec<Part>,
    seconds: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    // the floating-point mode, logging, one thread for torch and rayon: as a job runs
    funnel_worker::cli::start(Some(1))?;
    let names: Vec<&str> = args.methods.split(',').map(str::trim).collect();
    let methods = funnel_config::method::parse_all(&names)?;
    let configs = Path::new("configs");
    let world: Arc<dyn funnel_envs::World> = funnel_envs::load_world(&args.env, configs)?;
    let (obs_low, obs_high) = world.obs_bounds();
    let mut measured = Vec::new();
    for &method in &methods {
        let path = configs
            .join("experiments")
            .join(method.as_str())
            .join(format!("{}.toml", args.env));
        let cfg = ExperimentConfig::load(&path)?.with_budget(args.budget);
        let demos = demos_for(&cfg, &world, args.seed, &Quiet)?;
        let input = TrainInput {
            demos: &demos,
            obs_low: obs_low.clone(),
            obs_high: obs_high.clone(),
            seed: args.seed,
            checkpoint: None,
            goal: None,
        };
        let sgemm = funnel_models::speed::sgemm_gflops();
        eprintln!(
            "{method}: training {} (sgemm {sgemm:.1} GFLOP/s)",
            path.display()
        );
        let trained = trainer(&cfg).fit(&input, &mut |_| {})?;
        let log = trained.log;
        let (obs, act) = (demos.meta.obs_dim as i64, demos.meta.act_dim as i64);
        measured.push(Measured {
            method,
            sgemm,
            parts: parts(&cfg, &log, obs, act, demos.len()),
            seconds: log.seconds,
        });
    }

    let bc_rate = measured
        .iter()
        .find(|m| m.method == Method::Bc)
        .and_then(|m| m.parts.first())
        .map(|p| p.flops / p.seconds);
    let mut rows = Vec::new();
    for m in &measured {
        for p in &m.parts {
            let rate = p.flops / p.seconds / 1e9;
            rows.push(vec![
                m.method.to_string(),
                p.name.to_string(),
                p.steps.to_string(),
                format!("{:.1}", p.seconds),
                format!("{:.0}", 1e6 * p.seconds / p.steps.max(1) as f64),
                format!("{rate:.1}"),
                format!("{:.0}%", 100.0 * rate / m.sgemm),
            ]);
        }
    }
    println!(
        "Training parts at --budget {} on {} (seed {}), one thread:\n",
        args.budget, args.env, args.seed
    );
    println!(
        "{}\n",
        funnel_eval::table::grid(
            &[
                "method", "part", "steps", "s", "µs/step", "GFLOP/s", "of sgemm"
            ],
            &rows,
            2,
            args.markdown,
        )
    );
    let bc_seconds = measured
        .iter()
        .find(|m| m.method == Method::Bc)
        .map(|m| m.seconds);
    let rows: Vec<Vec<String>> = measured
        .iter()
        .map(|m| {
            let flops: f64 = m.parts.iter().map(|p| p.flops).sum();
            vec![
                m.method.to_string(),
                format!("{:.1}", m.seconds),
                bc_seconds.map_or("-".into(), |b| format!("{:.2}x", m.seconds / b)),
                format!("{:.1}", flops / 1e9),
                bc_rate.map_or("-".into(), |r| format!("{:.2}x", m.seconds / (flops / r))),
                format!("{:.1}", m.sgemm),
            ]
        })
        .collect();
    println!(
        "{}",
        funnel_eval::table::grid(
            &[
                "method",
                "train s",
                "vs BC",
                "GFLOP",
                "time / (FLOPs at BC's rate)",
                "sgemm GFLOP/s",
            ],
            &rows,
            1,
            args.markdown,
        )
    );
    Ok(())
}
