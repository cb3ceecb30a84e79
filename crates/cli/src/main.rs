//! `funnel`: thin command-line glue over the funnel libraries.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use funnel_core::seed;
use funnel_envs::World;
use funnel_eval::{EvalConfig, evaluate, plot};
use funnel_experts::demos::{self, DemoSet};
use indicatif::{ProgressBar, ProgressStyle};
use tracing::info;

mod sweep;

#[derive(Parser)]
#[command(name = "funnel", version = funnel_core::code_version(), about = "Robust imitation learning from a few demonstrations")]
struct Cli {
    /// Directory holding envs/*.toml (default: $FUNNEL_CONFIGS, else the checkout's configs/).
    #[arg(long, global = true)]
    configs: Option<PathBuf>,
    /// Threads for torch, env stepping and evaluation (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the envs defined in the configs directory.
    Envs,
    /// Run an expert from S_0 and write its successful episodes to a demo file.
    Demos {
        /// Env id (a file stem of configs/envs/).
        #[arg(long)]
        env: String,
        /// Number of successful episodes to keep.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Run seed (drives the start states).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Expert name; `expert` = the env's default expert.
        #[arg(long, default_value = "expert")]
        expert: String,
        /// Std of Gaussian noise added to the expert's actions (varied demos from a single
        /// start state, e.g. 0.1 for Fetch).
        #[arg(long, default_value_t = 0.0)]
        action_noise: f64,
        /// End every episode at its first success (Fetch judges success at the last step, so
        /// its demos otherwise hold the block at the goal until the horizon).
        #[arg(long)]
        stop_at_success: bool,
        /// Output file (safetensors).
        #[arg(long)]
        out: PathBuf,
    },
    /// Check a demo file against an env and summarise it.
    InspectDemos {
        /// The demo file.
        file: PathBuf,
        /// Env id it must belong to (default: the one it names).
        #[arg(long)]
        env: Option<String>,
        /// Also print the episode length range and mean, and per-dimension action statistics.
        #[arg(long)]
        stats: bool,
    },
    /// One line per evaluation report (report.json files written by `funnel eval`).
    Summarize {
        /// The report.json files.
        #[arg(required = true)]
        reports: Vec<PathBuf>,
    },
    /// Table-1-style summary of training runs (result.json files written by `funnel train`):
    /// mean and 95% CI over seeds, relative to BC on the same seed, the paper's number beside;
    /// on Fetch also "reached %", the S_R trials that reached the goal at any step.
    Table {
        /// The result.json files.
        #[arg(required = true)]
        results: Vec<PathBuf>,
        /// Print a GitHub markdown table (as in the README) instead of aligned text.
        #[arg(long)]
        markdown: bool,
        /// One column per seed (each run's robustness, and reached where runs have it)
        /// instead of the mean over seeds.
        #[arg(long)]
        per_seed: bool,
    },
    /// Talk to a sweep coordinator: submit, status, watch, cancel.
    Sweep {
        #[command(subcommand)]
        command: sweep::SweepCommand,
    },
    /// The Table-1-style summary of a results store (SQL view `summary`), the paper's
    /// numbers beside ours.
    Report {
        /// The SQLite results store.
        #[arg(long, default_value = "runs/funnel.db")]
        db: PathBuf,
        /// Only this sweep (its name or id).
        #[arg(long)]
        sweep: Option<String>,
        /// GitHub markdown tables (as the README shows them).
        #[arg(long)]
        markdown: bool,
    },
    /// Train a method from an experiment config, save the policy, evaluate it and the expert.
    Train {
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
        /// Reuse the policy.safetensors a previous run of the same config and seed left in
        /// --out (e.g. one stopped during evaluation): training is skipped, evaluation runs.
        #[arg(long)]
        resume: bool,
    },
    /// What BMIL's backwards model makes of a run's demos: per state dimension, the demos'
    /// spread of s - s' beside the model's predicted std, and the spread of its traces.
    Traces {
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
        trace_noise: Option<funnel_rollout_gen::TraceNoise>,
    },
    /// Evaluate an actor: in-distribution success over S_0 and robustness over S_R.
    Eval {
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
    },
}

fn main() -> std::process::ExitCode {
    funnel_core::exit(run().map_err(|e| e.chain().map(|c| c.to_string()).collect::<Vec<_>>()))
}

fn run() -> Result<()> {
    // before any thread starts, so every thread inherits it
    let denormals = funnel_core::numerics::init();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    tracing::debug!(?denormals, "floating-point mode");
    let cli = Cli::parse();
    let configs = cli
        .configs
        .clone()
        .unwrap_or_else(funnel_core::paths::configs_dir);
    if let Some(n) = cli.threads {
        funnel_worker::limit_threads(n).map_err(anyhow::Error::msg)?;
    }
    match cli.command {
        Command::Envs => list_envs(&configs),
        Command::Sweep { command } => sweep::run(command),
        Command::Report {
            db,
            sweep,
            markdown,
        } => sweep::report(
            &db,
            sweep.as_deref(),
            &configs.join("paper").join("bmil-table1.toml"),
            markdown,
        ),
        Command::Demos {
            env,
            episodes,
            seed,
            expert,
            action_noise,
            stop_at_success,
            out,
        } => run_demos(
            &configs,
            &env,
            episodes,
            seed,
            &expert,
            demos::CollectOptions {
                action_noise,
                stop_at_success,
            },
            &out,
        ),
        Command::InspectDemos { file, env, stats } => {
            inspect_demos(&configs, &file, env.as_deref(), stats)
        }
        Command::Summarize { reports } => summarize(&reports),
        Command::Table {
            results,
            markdown,
            per_seed,
        } => table(&configs, &results, markdown, per_seed),
        Command::Train {
            config,
            seed,
            out,
            budget,
            trials,
            in_dist_trials,
            resume,
        } => {
            let opts = TrainOpts {
                seed,
                out,
                budget,
                trials,
                in_dist_trials,
                resume,
            };
            run_train(&configs, &config, opts)
        }
        Command::Traces {
            config,
            seed,
            fits,
            length,
            action_noise,
            trace_noise,
        } => run_traces(
            &configs,
            &config,
            seed,
            fits,
            length,
            action_noise,
            trace_noise,
        ),
        Command::Eval {
            env,
            actor,
            seed,
            trials,
            in_dist_trials,
            out,
        } => {
            let out =
                out.unwrap_or_else(|| PathBuf::from(format!("runs/eval/{env}-{actor}-seed{seed}")));
            run_eval(&configs, &env, &actor, seed, trials, in_dist_trials, &out)
        }
    }
}

fn run_traces(
    configs: &Path,
    config: &Path,
    seed: u64,
    fits: usize,
    length: Option<usize>,
    action_noise: Option<f64>,
    trace_noise: Option<funnel_rollout_gen::TraceNoise>,
) -> Result<()> {
    let mut cfg = funnel_policy::ExperimentConfig::load(config)?;
    if let Some(noise) = action_noise {
        cfg.demos.action_noise = noise;
    }
    if let (Some(noise), Some(b)) = (trace_noise, cfg.bmil.as_mut()) {
        b.trace_noise = noise;
    }
    let Some(bmil) = cfg.bmil.as_ref().filter(|_| cfg.method == "bmil") else {
        anyhow::bail!(
            "{}: `funnel traces` needs a bmil config (method = \"bmil\"), this one is {}",
            config.display(),
            cfg.method
        );
    };
    anyhow::ensure!(fits > 0, "--fits must be at least 1");
    let length = length.unwrap_or(bmil.rollout_length.end);
    anyhow::ensure!(length > 0, "--length must be at least 1");
    let world = load(configs, &cfg.env)?;
    let bars = Bars::new();
    let demos = funnel_worker::job::demos_for(&cfg, &world, seed, &bars)?;
    let (obs_low, obs_high) = world.obs_bounds();
    let input = funnel_policy::TrainInput {
        demos: &demos,
        obs_low,
        obs_high,
        seed,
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

fn load(configs: &Path, env: &str) -> Result<Arc<dyn World>> {
    funnel_envs::load_world(env, configs).with_context(|| format!("loading env '{env}'"))
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let template = format!(
        "{{spinner}} {what} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} ({{per_sec}}, ETA {{eta}})"
    );
    if let Ok(style) = ProgressStyle::with_template(&template) {
        pb.set_style(style);
    }
    pb
}

fn list_envs(configs: &Path) -> Result<()> {
    let ids = funnel_envs::available_envs(configs);
    if ids.is_empty() {
        anyhow::bail!("no env configs in {}", configs.join("envs").display());
    }
    for id in ids {
        match funnel_envs::load_world(&id, configs) {
            Ok(w) => {
                let s = w.spec();
                println!(
                    "{id:<22} obs {:>2}  act {}  horizon {:>4}  {:?}  S_R groups {}",
                    s.obs_dim,
                    s.act_dim,
                    s.horizon,
                    s.success_rule,
                    w.robust_groups().len()
                );
            }
            Err(e) => println!("{id:<22} INVALID: {e}"),
        }
    }
    Ok(())
}

fn run_demos(
    configs: &Path,
    env: &str,
    episodes: usize,
    seed: u64,
    expert: &str,
    opts: demos::CollectOptions,
    out: &Path,
) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let world = load(configs, env)?;
    let mut actor = funnel_experts::make_expert(&world, expert)?;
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

fn inspect_demos(configs: &Path, file: &Path, env: Option<&str>, stats: bool) -> Result<()> {
    let set = DemoSet::load(file)?;
    let id = env.unwrap_or(&set.meta.env).to_string();
    let world = load(configs, &id)?;
    set.check_env(world.spec(), file)?;
    let m = &set.meta;
    println!(
        "{}: env {} (config {}), expert {}, seed {}, code {}",
        file.display(),
        m.env,
        m.config_hash,
        m.expert,
        m.seed,
        m.code_version
    );
    println!(
        "  {} episodes, {} transitions, obs_dim {}, act_dim {}: valid for env '{id}'",
        m.episodes,
        set.len(),
        m.obs_dim,
        m.act_dim
    );
    if let Some(s) = stats.then(|| set.stats()).flatten() {
        let (min, max) = (s.lengths.iter().min(), s.lengths.iter().max());
        if let (Some(min), Some(max)) = (min, max) {
            let mean = s.lengths.iter().sum::<usize>() as f64 / s.lengths.len() as f64;
            println!("  episode length: min {min}, mean {mean:.1}, max {max}");
        }
        println!(
            "  {:<6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}",
            "action", "mean", "std", "min", "max", "mean |a|", "at bound %"
        );
        for (j, a) in s.actions.iter().enumerate() {
            println!(
                "  a{j:<5} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>10.1}",
                a.mean,
                a.std,
                a.min,
                a.max,
                a.mean_abs,
                100.0 * a.at_bound
            );
        }
    }
    Ok(())
}

/// Progress bars for the phases of a job. Without a terminal (a run under `nohup`, a log
/// file) the bar is hidden, so a line with the rate and ETA is logged instead at each tenth of
/// a phase that comes at least `LOG_EVERY` after the last line.
struct Bars {
    bar: std::sync::Mutex<Option<ProgressBar>>,
    log: std::sync::Mutex<Option<PhaseLog>>,
    terminal: bool,
}

/// The least time between two progress lines logged without a terminal.
const LOG_EVERY: std::time::Duration = std::time::Duration::from_secs(10);

/// Where a phase is, for the lines logged without a terminal.
struct PhaseLog {
    name: String,
    total: u64,
    done: u64,
    next: u64,
    started: std::time::Instant,
    last_line: std::time::Instant,
    every: std::time::Duration,
}

impl PhaseLog {
    fn new(name: &str, total: u64, every: std::time::Duration) -> Self {
        let now = std::time::Instant::now();
        Self {
            name: name.to_string(),
            total,
            done: 0,
            next: total.div_ceil(10).max(1),
            started: now,
            last_line: now,
            every,
        }
    }

    /// Counts `n` more done; a line to log when another tenth of the phase is done and the
    /// last line is at least `every` old (short phases stay quiet).
    fn advance(&mut self, n: u64) -> Option<String> {
        self.done += n;
        if self.done < self.next || self.total == 0 {
            return None;
        }
        while self.next <= self.done {
            self.next += self.total.div_ceil(10).max(1);
        }
        if self.done < self.total {
            // the end of the phase is always a line
            self.next = self.next.min(self.total);
        }
        if self.last_line.elapsed() < self.every {
            return None;
        }
        self.last_line = std::time::Instant::now();
        let secs = self.started.elapsed().as_secs_f64();
        let rate = self.done as f64 / secs.max(1e-9);
        let left = self.total.saturating_sub(self.done) as f64 / rate.max(1e-9);
        Some(format!(
            "{}: {}/{} ({:.0}%) in {secs:.0} s, {rate:.1}/s, ETA {left:.0} s",
            self.name,
            self.done,
            self.total,
            100.0 * self.done as f64 / self.total as f64
        ))
    }
}

impl Bars {
    fn new() -> Self {
        use std::io::IsTerminal;
        Self {
            bar: std::sync::Mutex::new(None),
            log: std::sync::Mutex::new(None),
            terminal: std::io::stderr().is_terminal(),
        }
    }

    fn with<F: FnOnce(&ProgressBar)>(&self, f: F) {
        if let Ok(guard) = self.bar.lock()
            && let Some(pb) = guard.as_ref()
        {
            f(pb);
        }
    }
}

impl funnel_worker::job::Progress for Bars {
    fn phase(&self, name: &str, total: u64) {
        if let Ok(mut guard) = self.bar.lock() {
            *guard = Some(bar(total, name));
        }
        if !self.terminal
            && let Ok(mut guard) = self.log.lock()
        {
            *guard = Some(PhaseLog::new(name, total, LOG_EVERY));
        }
    }
    fn advance(&self, n: u64) {
        self.with(|pb| pb.inc(n));
        if !self.terminal
            && let Ok(mut guard) = self.log.lock()
            && let Some(line) = guard.as_mut().and_then(|p| p.advance(n))
        {
            info!("{line}");
        }
    }
    fn epoch(&self, e: &funnel_policy::EpochLog) {
        let model = e.model.as_ref().map_or(String::new(), |m| {
            format!(" | model {} passes, holdout {:.4}", m.passes, m.holdout_mse)
        });
        let traces = e.trace_length.map_or(String::new(), |l| {
            format!(" | L={l}, {} samples", e.model_samples.unwrap_or(0))
        });
        let msg = format!(
            "epoch {}/{} policy loss {:.5}{model}{traces}",
            e.epoch + 1,
            e.epochs,
            e.policy_loss
        );
        self.with(|pb| pb.set_message(msg.clone()));
        if (e.epoch + 1).is_multiple_of(e.epochs.div_ceil(20)) || e.epoch + 1 == e.epochs {
            info!("{msg}");
        }
    }
    fn done(&self) {
        if let Ok(mut guard) = self.bar.lock()
            && let Some(pb) = guard.take()
        {
            pb.finish_and_clear();
        }
        if let Ok(mut guard) = self.log.lock() {
            *guard = None;
        }
    }
}

/// The options of `funnel train` besides its config.
struct TrainOpts {
    seed: u64,
    out: Option<PathBuf>,
    budget: f64,
    trials: Option<usize>,
    in_dist_trials: Option<usize>,
    resume: bool,
}

fn run_train(configs: &Path, config: &Path, opts: TrainOpts) -> Result<()> {
    let TrainOpts {
        seed,
        out,
        budget,
        trials,
        in_dist_trials,
        resume,
    } = opts;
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
    let out =
        out.unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}-seed{seed}", cfg.method, cfg.env)));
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
    };
    let r = funnel_worker::job::run(&spec, &bars)?;
    println!(
        "{} on {} (seed {seed}): {} demo episodes, {} policy steps, {} model steps, {:.1} s",
        r.method, r.env, r.demos.episodes, r.train.policy_steps, r.train.model_steps, r.seconds
    );
    println!(
        "  {:<8} {:>26} {:>26}",
        "", "in-distribution [95% CI]", "robustness [95% CI]"
    );
    let row = |name: &str, in_dist: &funnel_eval::Counts, robust: &funnel_eval::Counts| {
        println!(
            "  {:<8} {:>26} {:>26}",
            name,
            in_dist.display(),
            robust.display()
        )
    };
    for (name, rep) in [(r.method.as_str(), &r.policy), ("expert", &r.expert)] {
        row(name, &rep.in_distribution, &rep.robustness);
    }
    if let (Some(p), Some(e)) = (&r.policy.reached, &r.expert.reached) {
        println!(
            "  goal reached at any step (the success above is judged at step {}):",
            r.policy.horizon
        );
        for (name, x) in [(r.method.as_str(), p), ("expert", e)] {
            row(name, &x.in_distribution, &x.robustness);
        }
    }
    println!(
        "  wrote {}/{{result.json, train_log.json, policy.safetensors}}",
        out.display()
    );
    Ok(())
}

fn table(configs: &Path, paths: &[PathBuf], markdown: bool, per_seed: bool) -> Result<()> {
    let mut rows = Vec::new();
    let mut seen: std::collections::BTreeMap<(String, String, u64), &Path> = Default::default();
    for path in paths {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let r: funnel_worker::job::JobResult = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a training result", path.display()))?;
        let key = (r.env.clone(), r.method.clone(), r.seed);
        if let Some(first) = seen.insert(key, path) {
            anyhow::bail!(
                "{} and {} are both {} on {} with seed {}: a seed is counted once, pass one of them",
                first.display(),
                path.display(),
                r.method,
                r.env,
                r.seed
            );
        }
        rows.push(funnel_eval::table::RunRow {
            env: r.env,
            method: r.method,
            seed: r.seed,
            in_distribution: r.policy.in_distribution.rate,
            robustness: r.policy.robustness.rate,
            expert_robustness: r.expert.robustness.rate,
            reached: r.policy.reached.map(|x| x.robustness.rate),
        });
    }
    if per_seed {
        print!("{}", funnel_eval::table::render_per_seed(&rows, markdown));
        return Ok(());
    }
    let paper = funnel_eval::table::load_paper_numbers(&configs.join("paper/bmil-table1.toml"))
        .map_err(anyhow::Error::msg)?;
    if markdown {
        print!("{}", funnel_eval::table::render_markdown(&rows, &paper));
    } else {
        print!("{}", funnel_eval::table::render(&rows, &paper));
    }
    Ok(())
}

fn summarize(paths: &[PathBuf]) -> Result<()> {
    let mut reports = Vec::new();
    for path in paths {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let r: funnel_eval::EvalReport = serde_json::from_str(&text)
            .with_context(|| format!("{} is not an evaluation report", path.display()))?;
        reports.push(r);
    }
    let row = |cells: [&str; 6]| {
        println!(
            "{:<22} {:<10} {:>6} {:>26} {:>26} {:>12}",
            cells[0], cells[1], cells[2], cells[3], cells[4], cells[5]
        )
    };
    row([
        "env",
        "actor",
        "seed",
        "in-distribution [95% CI]",
        "robustness [95% CI]",
        "successes",
    ]);
    for r in &reports {
        row([
            &r.env,
            &r.actor,
            &format!("{:x}", r.eval_seed >> 48),
            &r.in_distribution.display(),
            &r.robustness.display(),
            &format!("{}/{}", r.robustness.successes, r.robustness.trials),
        ]);
    }
    println!("(seed: leading hex digits of the eval seed; equal seeds mean paired start states)");
    Ok(())
}

fn run_eval(
    configs: &Path,
    env: &str,
    actor_name: &str,
    run_seed: u64,
    trials: Option<usize>,
    in_dist: Option<usize>,
    out: &Path,
) -> Result<()> {
    let world = load(configs, env)?;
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

#[cfg(test)]
mod tests {
    use super::PhaseLog;
    use std::time::Duration;

    #[test]
    fn phase_log_reports_every_tenth_once() {
        let mut p = PhaseLog::new("evaluation", 95, Duration::ZERO);
        let lines: Vec<String> = (0..95).filter_map(|_| p.advance(1)).collect();
        assert_eq!(lines.len(), 10, "{lines:?}");
        assert!(
            lines[0].starts_with("evaluation: 10/95 (11%)"),
            "{}",
            lines[0]
        );
        assert!(
            lines[9].starts_with("evaluation: 95/95 (100%)"),
            "{}",
            lines[9]
        );
        // a jump over several tenths gives one line, and the next comes a tenth later
        let mut p = PhaseLog::new("trials", 100, Duration::ZERO);
        assert!(
            p.advance(35)
                .is_some_and(|l| l.starts_with("trials: 35/100"))
        );
        assert!(p.advance(4).is_none());
        assert!(p.advance(1).is_some());
        assert!(
            PhaseLog::new("empty", 0, Duration::ZERO)
                .advance(1)
                .is_none()
        );
        // counting past the end neither hangs nor repeats the last line
        assert!(p.advance(60).is_some() && p.advance(5).is_none());
        // a phase shorter than the interval logs nothing
        let mut p = PhaseLog::new("demos", 10, Duration::from_secs(3600));
        assert!((0..10).all(|_| p.advance(1).is_none()));
    }
}
