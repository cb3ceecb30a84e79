//! `worker run`: lease jobs from a coordinator, run them, report their counts.
//! (`worker exec` is the child process that runs one job.)

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use funnel_policy::ExperimentConfig;
use funnel_proto::Token;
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
        /// The coordinator, e.g. http://127.0.0.1:50051 (https:// needs --tls-ca).
        #[arg(long)]
        coordinator: String,
        /// Threads per job for torch and env stepping.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Token file (else $FUNNEL_TOKEN).
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// PEM of the CA that signed the coordinator's certificate (for https://).
        #[arg(long)]
        tls_ca: Option<PathBuf>,
        /// Where jobs write checkpoints, heat maps, logs and result.json.
        #[arg(long, default_value = "runs/worker")]
        work_dir: PathBuf,
        /// Worker id (default: <host>-<pid>).
        #[arg(long)]
        id: Option<String>,
        /// Only take jobs of these methods, e.g. `--methods bc,bmil` (default: any method).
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
    },
    /// Run one job (used by `worker run`; it writes result.json into --out).
    #[command(hide = true)]
    Exec {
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
        #[arg(long)]
        reuse_own_checkpoint: bool,
    },
}

fn main() -> std::process::ExitCode {
    // before any thread starts, so every thread inherits it
    let denormals = funnel_core::numerics::init();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    tracing::debug!(?denormals, "floating-point mode");
    funnel_core::exit(run().map_err(|e| e.chain().map(|c| c.to_string()).collect::<Vec<_>>()))
}

fn run() -> Result<()> {
    match Cli::parse().command {
        Command::Exec {
            config,
            seed,
            out,
            threads,
            configs,
            reuse_own_checkpoint,
        } => {
            exit_with_parent();
            funnel_worker::limit_threads(threads).map_err(anyhow::Error::msg)?;
            let cfg = ExperimentConfig::load(&config)?;
            let configs = configs.unwrap_or_else(funnel_core::paths::configs_dir);
            let spec = JobSpec {
                config: &cfg,
                seed,
                configs_dir: &configs,
                out_dir: &out,
                resume: if reuse_own_checkpoint {
                    Resume::IfIdentical
                } else {
                    Resume::Never
                },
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
            coordinator,
            threads,
            token_file,
            tls_ca,
            work_dir,
            id,
            methods,
            until_drained,
            poll_seconds,
            configs,
        } => {
            let known = funnel_policy::method_names();
            if let Some(m) = methods.iter().find(|m| !known.contains(&m.as_str())) {
                anyhow::bail!(
                    "--methods: unknown method '{m}'; known: {}",
                    known.join(", ")
                );
            }
            anyhow::ensure!(
                poll_seconds.is_finite() && poll_seconds > 0.0,
                "--poll-seconds must be positive"
            );
            let token = Token::load(token_file.as_deref())?;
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
            };
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .context("starting the async runtime")?;
            rt.block_on(async move {
                // the channel needs the runtime
                let client = funnel_proto::connect(&coordinator, &token, tls_ca.as_deref())?;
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
                    s.trigger();
                });
                runner::run(client, opts, stop).await?;
                anyhow::Ok(())
            })?;
            Ok(())
        }
    }
}
