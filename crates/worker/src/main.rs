//! `worker run`: lease jobs from a coordinator, run them, report their counts.
//! (`worker exec` is the child process that runs one job.)

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use funnel_config::adversarial::AdversarialConfig;
use funnel_config::method::JobKind;
use funnel_policy::ExperimentConfig;
use funnel_worker::adversarial::AdversarialSpec;
use funnel_worker::cli::{ConnectArgs, start};
use funnel_worker::exec::{LineProgress, exit_with_parent};
use funnel_worker::job::{self, JobSpec, Resume};
use funnel_worker::runner::{self, RunnerOptions, Stop};

#[derive(Parser)]
#[command(name = "worker", version = funnel_core::code_version(), about = "A funnel sweep worker")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Lease jobs from the coordinator until stopped (SIGTERM gives the current job back).
    Run {
        #[command(flatten)]
        conn: ConnectArgs,
        /// Threads per job for torch and env stepping.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Where jobs write checkpoints, heat maps, logs and result.json.
        #[arg(long, default_value = "runs/worker")]
        work_dir: PathBuf,
        /// Worker id (default: <host>-<pid>).
        #[arg(long)]
        id: Option<String>,
        /// Only take jobs of these rows (methods or variants) or adversarial methods, e.g.
        /// `--methods bc,bmil,bmil-ref` or `--methods rime,gail-mixture` (default: any).
        #[arg(long, value_delimiter = ',')]
        methods: Vec<String>,
        /// Exit when the coordinator has nothing queued or running (of --methods).
        #[arg(long)]
        until_drained: bool,
        /// Seconds between lease requests when nothing is queued.
        #[arg(long, default_value_t = 5.0)]
        poll_seconds: f64,
        /// Env configs (default: the checkout's configs/, or $FUNNEL_CONFIGS).
        #[arg(long)]
        configs: Option<PathBuf>,
        /// Jobs save their training state at epoch boundaries at least this many seconds
        /// apart (0: every epoch). A job that comes back (lease lost, SIGTERM, crash)
        /// continues from it when the work dir is shared with the worker that ran it before.
        /// (Adversarial jobs save theirs at PPO update boundaries, and at least every 10.)
        #[arg(long, default_value_t = 600.0)]
        save_state_seconds: f64,
    },
    /// Run one job (used by `worker run`; it writes result.json into --out).
    #[command(hide = true)]
    Exec {
        /// `experiment` (--config an experiment config) or `adversarial` (an adversarial
        /// config of the study --study).
        #[arg(long, default_value = "experiment")]
        kind: String,
        /// The adversarial job's study (default: the config's file stem).
        #[arg(long)]
        study: Option<String>,
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[arg(long)]
        configs: Option<PathBuf>,
        /// Evaluate a checkpoint in --out that this same code saved for this same job (an
        /// attempt stopped after training) instead of training; anything else is trained over.
        /// Likewise a training state it saved: training continues from it.
        #[arg(long)]
        reuse_own_checkpoint: bool,
        /// Save the training state at epoch boundaries at least this many seconds apart.
        #[arg(long)]
        save_state_seconds: Option<f64>,
    },
}

/// An adversarial job saves its training state at least every this many PPO updates (a
/// Hopper update of RIME's takes about a second on one core), and at the first update
/// `--save-state-seconds` after its last save.
const ADVERSARIAL_CHECKPOINT_UPDATES: usize = 10;

fn main() -> std::process::ExitCode {
    funnel_core::exit(run().map_err(|e| e.chain().map(|c| c.to_string()).collect::<Vec<_>>()))
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    // the threads of `exec` are set with its job's; `run` only leases and waits
    start(None)?;
    match cli.command {
        Command::Exec {
            kind,
            study,
            config,
            seed,
            out,
            threads,
            configs,
            reuse_own_checkpoint,
            save_state_seconds,
        } => {
            exit_with_parent();
            funnel_worker::limit_threads(threads)?;
            let configs = configs.unwrap_or_else(funnel_core::paths::configs_dir);
            let resume = if reuse_own_checkpoint {
                Resume::IfIdentical
            } else {
                Resume::Never
            };
            if kind.parse::<JobKind>().context("--kind")? == JobKind::Adversarial {
                let cfg = AdversarialConfig::load(&config)?;
                let study = study.unwrap_or_else(|| {
                    config
                        .file_stem()
                        .map_or_else(|| "study".into(), |s| s.to_string_lossy().into_owned())
                });
                let spec = AdversarialSpec {
                    config: &cfg,
                    study: &study,
                    seed,
                    configs_dir: &configs,
                    experts_dir: funnel_core::paths::experts_dir(),
                    out_dir: &out,
                    resume,
                    checkpoint_every: ADVERSARIAL_CHECKPOINT_UPDATES,
                    save_state_every: save_state_seconds
                        .map(|s| seconds(s, "--save-state-seconds"))
                        .transpose()?,
                };
                let r = funnel_worker::adversarial::run(&spec, &LineProgress::default())?;
                tracing::info!(grid_mean = r.grid.mean, grid_min = r.grid.min, "job done");
                return Ok(());
            }
            let cfg = ExperimentConfig::load(&config)?;
            let spec = JobSpec {
                config: &cfg,
                seed,
                configs_dir: &configs,
                out_dir: &out,
                resume,
                save_state_every: save_state_seconds
                    .map(|s| seconds(s, "--save-state-seconds"))
                    .transpose()?,
            };
            let r = job::run(&spec, &LineProgress::default())?;
            tracing::info!(
                robustness = r.policy.robustness.rate,
                in_dist = r.policy.in_distribution.rate,
                "job done"
            );
            Ok(())
        }
        Command::Run {
            conn,
            threads,
            work_dir,
            id,
            methods,
            until_drained,
            poll_seconds,
            configs,
            save_state_seconds,
        } => {
            funnel_config::method::parse_job_methods(&methods).context("--methods")?;
            anyhow::ensure!(
                poll_seconds.is_finite() && poll_seconds > 0.0,
                "--poll-seconds must be positive"
            );
            let opts = RunnerOptions {
                worker_id: id
                    .unwrap_or_else(|| format!("{}-{}", runner::host(), std::process::id())),
                threads: threads.max(1),
                work_dir,
                configs_dir: configs.unwrap_or_else(funnel_core::paths::configs_dir),
                methods,
                until_drained,
                poll: Duration::from_secs_f64(poll_seconds),
                exe: std::env::current_exe().context("locating this executable")?,
                save_state_every: seconds(save_state_seconds, "--save-state-seconds")?,
            };
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .context("starting the async runtime")?;
            rt.block_on(async move {
                // the channel needs the runtime
                let client = conn.client()?;
                let stop = Stop::default();
                let s = stop.clone();
                tokio::spawn(async move {
                    let mut term =
                        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                            Ok(t) => t,
                            Err(e) => {
                                tracing::error!(error = %e, "cannot watch SIGTERM");
                                return;
                            }
                        };
                    tokio::select! {
                        _ = term.recv() => tracing::info!("SIGTERM: giving back the current job"),
                        _ = tokio::signal::ctrl_c() => tracing::info!("interrupted: giving back the current job"),
                    }
                    s.cancel();
                });
                runner::run(client, opts, stop).await?;
                anyhow::Ok(())
            })?;
            Ok(())
        }
    }
}

/// `value` seconds as a duration; `flag` names it in the error.
fn seconds(value: f64, flag: &str) -> Result<Duration> {
    anyhow::ensure!(
        value >= 0.0 && value.is_finite(),
        "{flag} must be a number of seconds >= 0, got {value}"
    );
    Ok(Duration::from_secs_f64(value))
}
