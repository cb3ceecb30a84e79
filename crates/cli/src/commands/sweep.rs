//! `funnel sweep submit|status|watch|cancel`: talk to a coordinator.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use funnel_proto::{Client, v1};
use funnel_worker::cli::ConnectArgs;
use indicatif::{ProgressBar, ProgressStyle};

/// Talk to a sweep coordinator: submit, status, watch, cancel.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: SweepCommand,
}

impl Args {
    pub fn run(self, ctx: &super::Context) -> Result<()> {
        match self.command {
            SweepCommand::Plan { file, costs, cores } => plan(ctx, &file, costs.as_deref(), cores),
            command => run(command),
        }
    }
}

/// `funnel sweep plan`: the jobs of a sweep file and their estimated cost, without a
/// coordinator.
fn plan(
    ctx: &super::Context,
    file: &std::path::Path,
    costs: Option<&std::path::Path>,
    cores: Option<usize>,
) -> Result<()> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let plan = funnel_config::sweep::plan(&text, &file.display().to_string(), &ctx.configs)?;
    let measured = match costs {
        Some(db) => runtime()?.block_on(crate::plan::measured_costs(db))?,
        None => Default::default(),
    };
    let mut groups = std::collections::BTreeMap::new();
    // an experiment's S_R groups (an adversarial job's `env` is its study: no groups)
    for j in plan.jobs.iter().filter(|j| j.method.row().is_some()) {
        if !groups.contains_key(&j.env) {
            groups.insert(j.env.clone(), ctx.load(&j.env)?.robust_groups().len());
        }
    }
    let lines = crate::plan::estimate(&plan, &measured, &|env| {
        groups.get(env).copied().unwrap_or(0)
    })?;
    let cores =
        cores.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    print!("{}", crate::plan::render(&plan, &lines, cores));
    if costs.is_none() {
        println!("(pass --costs <store> to estimate core-hours from its runs)");
    }
    Ok(())
}

#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// The jobs of a sweep file and their estimated core-hours (from a store's runs), without
    /// submitting anything.
    Plan {
        file: PathBuf,
        /// A results store whose runs give the cost per epoch and per trial of each method
        /// on each env.
        #[arg(long)]
        costs: Option<PathBuf>,
        /// Cores to spread the estimate over (default: this machine's).
        #[arg(long)]
        cores: Option<usize>,
    },
    /// Submit a sweep file (configs/sweeps/*.toml); resubmitting the same file resumes it.
    Submit {
        file: PathBuf,
        /// Print only the sweep id (for scripts).
        #[arg(long)]
        id_only: bool,
        #[command(flatten)]
        conn: ConnectArgs,
    },
    /// Job counts per sweep (and each job with --jobs).
    Status {
        #[arg(long)]
        sweep: Option<i64>,
        #[arg(long)]
        jobs: bool,
        #[command(flatten)]
        conn: ConnectArgs,
    },
    /// A progress bar until the sweep has nothing queued or running.
    Watch {
        #[arg(long)]
        sweep: i64,
        #[command(flatten)]
        conn: ConnectArgs,
    },
    /// Cancel a sweep: queued jobs are dropped, running ones stop at their next heartbeat.
    Cancel {
        #[arg(long)]
        sweep: i64,
        #[command(flatten)]
        conn: ConnectArgs,
    },
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}

fn rpc(what: &str, s: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{what}: {} ({:?})", s.message(), s.code())
}

fn run(cmd: SweepCommand) -> Result<()> {
    runtime()?.block_on(async move {
        match cmd {
            SweepCommand::Plan { .. } => unreachable_plan(),
            SweepCommand::Submit {
                file,
                id_only,
                conn,
            } => {
                let text = std::fs::read_to_string(&file)
                    .with_context(|| format!("reading {}", file.display()))?;
                let r = conn
                    .client()?
                    .submit_sweep(v1::SubmitSweepRequest {
                        sweep_toml: text,
                        source: file.display().to_string(),
                    })
                    .await
                    .map_err(|s| rpc("submit refused", s))?
                    .into_inner();
                if id_only {
                    println!("{}", r.sweep_id);
                } else {
                    println!(
                        "sweep {} '{}': {} jobs ({})",
                        r.sweep_id,
                        r.name,
                        r.jobs,
                        if r.created {
                            "queued"
                        } else {
                            "already submitted: resuming"
                        }
                    );
                }
                Ok(())
            }
            SweepCommand::Status { sweep, jobs, conn } => {
                let r = status(&conn.client()?, sweep.unwrap_or(0), jobs).await?;
                for s in &r {
                    print_summary(s);
                    for j in &s.jobs {
                        println!(
                            "  job {:>4} {:<9} {:<20} seed {:<3} {:<9} attempts {} {} {}{}",
                            j.job_id,
                            j.method,
                            j.env,
                            j.seed,
                            j.state,
                            j.attempts,
                            j.worker_id,
                            j.progress,
                            if j.last_error.is_empty() {
                                String::new()
                            } else {
                                format!("\n      last error: {}", j.last_error.replace('\n', "\n      "))
                            }
                        );
                    }
                }
                if r.is_empty() {
                    println!("no sweeps");
                }
                Ok(())
            }
            SweepCommand::Watch { sweep, conn } => watch(&conn.client()?, sweep).await,
            SweepCommand::Cancel { sweep, conn } => {
                let r = conn
                    .client()?
                    .cancel_sweep(v1::CancelSweepRequest { sweep_id: sweep })
                    .await
                    .map_err(|s| rpc("cancel refused", s))?
                    .into_inner();
                println!(
                    "sweep {sweep}: {} jobs cancelled ({} were running and stop at their next heartbeat)",
                    r.cancelled_jobs, r.running_jobs
                );
                Ok(())
            }
        }
    })
}

async fn status(client: &Client, sweep: i64, jobs: bool) -> Result<Vec<v1::SweepSummary>> {
    Ok(client
        .clone()
        .sweep_status(v1::SweepStatusRequest {
            sweep_id: sweep,
            include_jobs: jobs,
        })
        .await
        .map_err(|s| rpc("status", s))?
        .into_inner()
        .sweeps)
}

fn print_summary(s: &v1::SweepSummary) {
    println!(
        "sweep {} '{}'{}: {} jobs: {} done, {} running, {} queued, {} failed, {} cancelled",
        s.sweep_id,
        s.name,
        if s.cancelled { " (cancelled)" } else { "" },
        s.total,
        s.done,
        s.leased,
        s.queued,
        s.failed,
        s.cancelled_jobs
    );
}

async fn watch(client: &Client, sweep: i64) -> Result<()> {
    let mut pb: Option<ProgressBar> = None;
    let mut misses = 0;
    // Without a terminal the bar is hidden; print a line whenever the counts change instead.
    let plain = !std::io::stderr().is_terminal();
    let mut last = None;
    loop {
        let s = match status(client, sweep, true).await {
            Ok(mut v) if !v.is_empty() => {
                misses = 0;
                v.remove(0)
            }
            Ok(_) => bail!("no sweep {sweep}"),
            Err(e) => {
                misses += 1;
                if misses > 30 {
                    return Err(e.context("the coordinator stopped answering"));
                }
                tokio::time::sleep(Duration::from_secs(2)).await;
                continue;
            }
        };
        let bar = pb.get_or_insert_with(|| {
            let b = ProgressBar::new(u64::from(s.total));
            if let Ok(style) = ProgressStyle::with_template(
                "sweep [{elapsed_precise}] {wide_bar} {pos}/{len} jobs (ETA {eta})\n{msg}",
            ) {
                b.set_style(style);
            }
            b
        });
        bar.set_position(u64::from(s.done + s.failed + s.cancelled_jobs));
        let counts = (s.done, s.leased, s.queued, s.failed);
        if plain && last != Some(counts) {
            last = Some(counts);
            print_summary(&s);
        }
        let running: Vec<String> = s
            .jobs
            .iter()
            .filter(|j| j.state == "leased")
            .map(|j| {
                format!(
                    "  {} {} seed {} on {}: {}",
                    j.method, j.env, j.seed, j.worker_id, j.progress
                )
            })
            .collect();
        bar.set_message(running.join("\n"));
        if s.queued + s.leased == 0 {
            bar.finish_and_clear();
            print_summary(&s);
            for j in s.jobs.iter().filter(|j| j.state == "failed") {
                println!(
                    "  failed: {} {} seed {} after {} attempts: {}",
                    j.method, j.env, j.seed, j.attempts, j.last_error
                );
            }
            return Ok(());
        }
        tokio::time::sleep(Duration::from_secs(2)).await;
    }
}

/// `plan` is handled before the runtime starts.
fn unreachable_plan() -> Result<()> {
    bail!("`funnel sweep plan` needs no coordinator and runs before one is reached")
}
