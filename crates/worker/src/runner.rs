//! `worker run`: lease a job, run it in a child process, heartbeat while it runs, report.
//!
//! ```text
//! loop:
//!   LeaseJob (retry with backoff while the coordinator is unreachable)
//!   none queued -> exit if drained and --until-drained, else wait and ask again
//!   job -> write its config; no checkpoint in its dir (`job_dir`)? copy the one of the job's
//!          newest earlier attempt there; start `worker exec --reuse-own-checkpoint` (a child:
//!          a crash or a kill takes only it; a checkpoint this code saved for this job is
//!          evaluated instead of trained again)
//!          every lease_seconds/3: Heartbeat (beside the wait, its deadline one interval);
//!          keep_going = false -> kill the child, drop the job
//!          child done -> ReportResult (its result.json) | child failed -> ReportFailure
//!   SIGTERM -> kill the child, ReportFailure(give_back), exit
//! ```
//!
//! The child watches its stdin: when this process dies (even by SIGKILL) the pipe closes and
//! the child exits, so no orphan keeps training. The lease then expires at the coordinator and
//! the job is queued again. Every call has a deadline (a heartbeat one interval, the others
//! `CALL_TIMEOUT`): on a link that has gone silent calls fail and are retried rather than
//! hang, and a result waits in the report's retries until the link is back (then it is
//! stored, or refused if the lease expired meanwhile).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;

use funnel_proto::{Client, v1};
use tokio::io::AsyncBufReadExt;
use tokio::process::{Child, Command};
use tokio::sync::Mutex;
use tokio_util::sync::CancellationToken;
use tonic::{Code, Status};

use funnel_config::adversarial::DynamicsParameter;
use funnel_config::method::JobKind;

use crate::adversarial::AdversarialResult;
use crate::job::{CHECKPOINT_FILES, JobResult, STATE_FILE};

/// How a worker runs.
#[derive(Debug, Clone)]
pub struct RunnerOptions {
    pub worker_id: String,
    /// Threads each job may use (torch and env stepping).
    pub threads: usize,
    /// Each job writes its checkpoint, logs and result.json under here.
    pub work_dir: PathBuf,
    /// Env configs for the jobs (passed to the child).
    pub configs_dir: PathBuf,
    /// Only jobs of these methods (empty: any).
    pub methods: Vec<String>,
    /// Exit once the coordinator has nothing queued or running (of `methods`).
    pub until_drained: bool,
    /// Wait between lease requests when nothing is queued.
    pub poll: Duration,
    /// The executable to run jobs with (`<exe> exec ...`); normally this binary.
    pub exe: PathBuf,
    /// Jobs save their training state at epoch boundaries this far apart.
    pub save_state_every: Duration,
}

/// Why a worker stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    #[error("the coordinator refused our token: {0}")]
    Unauthenticated(String),
    #[error("the coordinator refused our lease request: {0}")]
    Refused(String),
    #[error(
        "the coordinator handed us job {job} of method '{method}' though we asked for {asked:?} only (a coordinator older than --methods?); the job was given back"
    )]
    IgnoredMethods {
        job: i64,
        method: String,
        asked: Vec<String>,
    },
    #[error("cannot prepare job directory {path}")]
    WorkDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the job process {exe}")]
    Spawn {
        exe: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// An earlier attempt's checkpoint could not be copied into the job's directory.
#[derive(Debug, thiserror::Error)]
#[error("cannot copy {from} to {to}")]
pub struct AdoptError {
    pub from: PathBuf,
    pub to: PathBuf,
    #[source]
    source: std::io::Error,
}

/// Cancelled to stop: the current job is given back and the worker returns.
pub type Stop = CancellationToken;

/// Sleeps `d` unless `stop` is cancelled first; true when stopped.
async fn sleep_or_stop(stop: &Stop, d: Duration) -> bool {
    tokio::select! {
        () = tokio::time::sleep(d) => stop.is_cancelled(),
        () = stop.cancelled() => true,
    }
}

fn transient(s: &Status) -> bool {
    matches!(
        s.code(),
        Code::Unavailable
            | Code::Unknown
            | Code::DeadlineExceeded
            | Code::Internal
            | Code::Cancelled
            | Code::ResourceExhausted
    )
}

/// Calls `f` until it succeeds, fails for good, or `stop` is set (then the last error).
/// Waits 0.5 s, 1 s, 2 s, ... up to 10 s between tries while the coordinator is unreachable.
async fn with_retry<T, F, Fut>(what: &str, stop: Option<&Stop>, mut f: F) -> Result<T, Status>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, Status>>,
{
    let mut wait = Duration::from_millis(500);
    loop {
        match f().await {
            Ok(v) => return Ok(v),
            Err(s) if transient(&s) => {
                tracing::warn!(call = what, error = %s.message(), retry_in = ?wait, "coordinator unreachable");
                let stopped = match stop {
                    Some(stop) => sleep_or_stop(stop, wait).await,
                    None => {
                        tokio::time::sleep(wait).await;
                        false
                    }
                };
                if stopped {
                    return Err(s);
                }
                wait = (wait * 2).min(Duration::from_secs(10));
            }
            Err(s) => return Err(s),
        }
    }
}

/// How long one lease or report call may take before it counts as lost (then retried): a
/// link that has gone silent fails the call rather than holding the worker for the channel's
/// 60 s.
const CALL_TIMEOUT: Duration = Duration::from_secs(15);

fn call<T>(message: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    r.set_timeout(CALL_TIMEOUT);
    r
}

fn fatal(s: Status) -> Option<RunnerError> {
    (s.code() == Code::Unauthenticated).then(|| RunnerError::Unauthenticated(s.message().into()))
}

/// The lease loop. Returns when drained (with `until_drained`) or stopped.
pub async fn run(client: Client, opts: RunnerOptions, stop: Stop) -> Result<(), RunnerError> {
    let code_version = funnel_core::code_version().to_string();
    tracing::info!(worker = %opts.worker_id, threads = opts.threads, methods = ?opts.methods, "worker started");
    while !stop.is_cancelled() {
        let req = v1::LeaseJobRequest {
            worker_id: opts.worker_id.clone(),
            code_version: code_version.clone(),
            methods: opts.methods.clone(),
            // this worker runs both kinds; `--methods` narrows them
            kinds: JobKind::ALL.map(|k| k.to_string()).to_vec(),
        };
        let out = match with_retry("LeaseJob", Some(&stop), || {
            let mut c = client.clone();
            let r = req.clone();
            async move { c.lease_job(call(r)).await.map(tonic::Response::into_inner) }
        })
        .await
        {
            Ok(out) => out,
            Err(s) => {
                if let Some(e) = fatal(s.clone()) {
                    return Err(e);
                }
                // e.g. a method name this worker knows and the coordinator does not: asking
                // again cannot help
                if s.code() == Code::InvalidArgument {
                    return Err(RunnerError::Refused(s.message().into()));
                }
                if stop.is_cancelled() {
                    break;
                }
                tracing::error!(error = %s, "LeaseJob failed");
                sleep_or_stop(&stop, opts.poll).await;
                continue;
            }
        };
        match out.job {
            Some(job) if !opts.methods.is_empty() && !opts.methods.contains(&job.method) => {
                let e = RunnerError::IgnoredMethods {
                    job: job.job_id,
                    method: job.method.clone(),
                    asked: opts.methods.clone(),
                };
                report_failure(&client, &opts, &job, e.to_string(), true).await?;
                return Err(e);
            }
            Some(job) => run_job(&client, &opts, &stop, job).await?,
            None if out.drained && opts.until_drained => {
                tracing::info!("nothing queued or running: worker exits");
                break;
            }
            None => {
                sleep_or_stop(&stop, opts.poll).await;
            }
        }
    }
    tracing::info!(worker = %opts.worker_id, "worker stopped");
    Ok(())
}

enum Ending {
    Exited(std::process::ExitStatus),
    LeaseLost(String),
    Stopped,
}

/// One leased job: its directory prepared, the child started and watched (heartbeats
/// carry its progress), then its result or failure reported.
async fn run_job(
    client: &Client,
    opts: &RunnerOptions,
    stop: &Stop,
    job: v1::Job,
) -> Result<(), RunnerError> {
    let dir = job_dir(&opts.work_dir, &job, job.attempt);
    let (config, log_path, log) = prepare_dir(opts, &job, &dir)?;
    tracing::info!(job = job.job_id, attempt = job.attempt, method = %job.method, env = %job.env, seed = job.seed, dir = %dir.display(), "running job");
    let mut child = spawn_exec(opts, &job, &config, &dir, log)?;
    // Held until the job is over: `wait()` would close the child's stdin, which the child
    // reads as "the parent is gone".
    let _stdin = child.stdin.take();
    let ending = supervise(client, opts, stop, &job, &mut child).await?;
    match ending {
        Ending::Exited(status) if status.success() => report_result(client, opts, &job, &dir).await,
        Ending::Exited(status) => {
            let error = format!(
                "job process {status}; last log lines:\n{}",
                tail(&log_path, 12)
            );
            report_failure(client, opts, &job, error, false).await
        }
        Ending::LeaseLost(why) => {
            tracing::warn!(job = job.job_id, reason = %why, "lease lost: stopping the job");
            let _ = child.kill().await;
            Ok(())
        }
        Ending::Stopped => {
            let _ = child.kill().await;
            tracing::info!(job = job.job_id, "stopping: giving the job back");
            report_failure(client, opts, &job, "worker stopped".into(), true).await
        }
    }
}

/// The job's directory with its config, an earlier attempt's checkpoint when it has none,
/// and its log opened for appending: `(config path, log path, log file)`.
fn prepare_dir(
    opts: &RunnerOptions,
    job: &v1::Job,
    dir: &Path,
) -> Result<(PathBuf, PathBuf, std::fs::File), RunnerError> {
    let prep = |source: std::io::Error| RunnerError::WorkDir {
        path: dir.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(dir).map_err(prep)?;
    // only a speed-up: when it fails, the job trains
    match adopt_checkpoint(&opts.work_dir, job, dir) {
        Ok(Some(from)) => {
            tracing::info!(job = job.job_id, from = %from.display(), "checkpoint or training state of an earlier attempt copied");
        }
        Ok(None) => {}
        Err(e) => {
            tracing::warn!(job = job.job_id, error = %funnel_core::error_chain(&e), "cannot copy an earlier attempt's checkpoint: the job trains");
        }
    }
    let config = dir.join("config.toml");
    std::fs::write(&config, &job.config_toml).map_err(prep)?;
    // appended: a job given back keeps its attempt number, and so its directory and log
    let log_path = dir.join("job.log");
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(prep)?;
    writeln!(
        log,
        "---- job {} attempt {} lease {} on worker {}",
        job.job_id, job.attempt, job.lease_id, opts.worker_id
    )
    .map_err(prep)?;
    Ok((config, log_path, log))
}

/// `worker exec` for the job, its stderr into the job's log.
fn spawn_exec(
    opts: &RunnerOptions,
    job: &v1::Job,
    config: &Path,
    dir: &Path,
    log: std::fs::File,
) -> Result<Child, RunnerError> {
    Command::new(&opts.exe)
        .arg("exec")
        .arg("--kind")
        .arg(job_kind(job).as_str())
        .arg("--study")
        .arg(&job.env)
        .arg("--config")
        .arg(config)
        .arg("--seed")
        .arg(job.seed.to_string())
        .arg("--out")
        .arg(dir)
        .arg("--threads")
        .arg(opts.threads.to_string())
        .arg("--configs")
        .arg(&opts.configs_dir)
        // a checkpoint this code saved for this job (an attempt stopped after training) is
        // evaluated instead of trained again; anything else is trained over
        .arg("--reuse-own-checkpoint")
        .arg("--save-state-seconds")
        .arg(opts.save_state_every.as_secs_f64().to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(log))
        .kill_on_drop(true)
        .spawn()
        .map_err(|source| RunnerError::Spawn {
            exe: opts.exe.clone(),
            source,
        })
}

/// Waits for the child, heartbeating a third of the lease apart (at least every 10 s, so
/// status shows fresh progress) with the latest progress line it printed. A heartbeat runs
/// beside the wait, with its own deadline of one interval: on a link that has gone silent the
/// child's end is still seen at once (its result then waits in `report_result`), and the next
/// heartbeat is not held up behind a hung one.
async fn supervise(
    client: &Client,
    opts: &RunnerOptions,
    stop: &Stop,
    job: &v1::Job,
    child: &mut Child,
) -> Result<Ending, RunnerError> {
    let progress = Arc::new(Mutex::new(String::from("starting")));
    if let Some(out) = child.stdout.take() {
        let progress = progress.clone();
        tokio::spawn(async move {
            let mut lines = tokio::io::BufReader::new(out).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                *progress.lock().await = line;
            }
        });
    }
    let interval =
        Duration::from_millis((u64::from(job.lease_seconds) * 1000 / 3).clamp(200, 10_000));
    let mut beat: Option<std::pin::Pin<Box<Beat>>> = None;
    let mut next_beat = tokio::time::Instant::now() + interval;
    loop {
        tokio::select! {
            status = child.wait() => {
                return Ok(match status {
                    Ok(s) => Ending::Exited(s),
                    Err(e) => Ending::LeaseLost(format!("lost the job process: {e}")),
                });
            }
            () = stop.cancelled() => return Ok(Ending::Stopped),
            () = tokio::time::sleep_until(next_beat), if beat.is_none() => {
                next_beat += interval;
                let mut req = tonic::Request::new(v1::HeartbeatRequest {
                    lease_id: job.lease_id.clone(),
                    worker_id: opts.worker_id.clone(),
                    progress: progress.lock().await.clone(),
                });
                req.set_timeout(interval);
                let mut c = client.clone();
                beat = Some(Box::pin(async move { c.heartbeat(req).await.map(tonic::Response::into_inner) }));
            }
            r = async {
                match beat.as_mut() {
                    Some(b) => b.await,
                    None => std::future::pending().await,
                }
            } => {
                beat = None;
                if next_beat < tokio::time::Instant::now() {
                    next_beat = tokio::time::Instant::now();
                }
                match r {
                    Ok(r) if !r.keep_going => return Ok(Ending::LeaseLost(r.reason)),
                    Ok(_) => {}
                    Err(s) if fatal(s.clone()).is_some() => {
                        let _ = child.kill().await;
                        return Err(RunnerError::Unauthenticated(s.message().into()));
                    }
                    // Unreachable coordinator: the job goes on; we try again next interval.
                    Err(s) => tracing::warn!(job = job.job_id, error = %s.message(), "heartbeat failed"),
                }
            }
        }
    }
}

/// The job's kind; a coordinator that predates adversarial jobs sends none (an experiment).
pub fn job_kind(job: &v1::Job) -> JobKind {
    match job.kind.as_str() {
        "adversarial" => JobKind::Adversarial,
        _ => JobKind::Experiment,
    }
}

/// The files of a job of `kind` that let an attempt skip training (a finished run; the log
/// first: it is copied last), and its training state.
fn resume_files(kind: JobKind) -> (&'static [&'static str], &'static str) {
    const ADVERSARIAL: [&str; 2] = [
        funnel_adversarial::run::POLICY_FILE,
        funnel_adversarial::run::LOG_FILE,
    ];
    match kind {
        JobKind::Experiment => (&CHECKPOINT_FILES, STATE_FILE),
        JobKind::Adversarial => (&ADVERSARIAL, funnel_adversarial::run::STATE_FILE),
    }
}

/// A heartbeat in flight.
type Beat = dyn std::future::Future<Output = Result<v1::HeartbeatResponse, Status>> + Send;

/// The directory of `attempt` of `job` in `work_dir`:
/// `job<id>-<method>-<env>-seed<seed>-<config hash, 8 digits>-attempt<n>`. Job ids count from
/// 1 in every results store, so the id alone would let a sweep of another store overwrite this
/// job's files in a shared work dir; with the rest of the name only the same job (same method,
/// env, seed and resolved config) shares a directory. Characters other than ASCII letters,
/// digits, `-`, `_` and `.` in the coordinator's strings become `_`.
pub fn job_dir(work_dir: &Path, job: &v1::Job, attempt: u32) -> PathBuf {
    let safe = |s: &str| -> String {
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    };
    let hash: String = job.config_hash.chars().take(8).collect();
    work_dir.join(format!(
        "job{}-{}-{}-seed{}-{}-attempt{attempt}",
        job.job_id,
        safe(&job.method),
        safe(&job.env),
        job.seed,
        safe(&hash)
    ))
}

/// When `dir` holds no checkpoint, copies the newest complete one (`CHECKPOINT_FILES`) of the
/// job's earlier attempts in `work_dir` into it (an attempt whose lease expired, or that
/// failed, after training), else, when `dir` holds no training state either, the newest
/// training state (`STATE_FILE`) of an earlier attempt (one stopped mid-training), and
/// returns where from. Whether either is reused is the job process's decision
/// (`Resume::IfIdentical`). On a cluster the attempts of a job run on different machines: a
/// shared work dir is what lets one continue another's. Errors name the file that could not
/// be copied.
pub fn adopt_checkpoint(
    work_dir: &Path,
    job: &v1::Job,
    dir: &Path,
) -> Result<Option<PathBuf>, AdoptError> {
    let (checkpoint, state_file) = resume_files(job_kind(job));
    if dir.join(checkpoint[0]).is_file() {
        return Ok(None);
    }
    let copy = |from: &Path, f: &str| {
        let (src, dst) = (from.join(f), dir.join(f));
        let err = |source| AdoptError {
            from: src.clone(),
            to: dst.clone(),
            source,
        };
        let bytes = std::fs::read(&src).map_err(err)?;
        funnel_core::fs::write_atomic(&dst, &bytes).map_err(err)
    };
    let mut state = None;
    for attempt in (1..job.attempt).rev() {
        let from = job_dir(work_dir, job, attempt);
        if checkpoint.iter().all(|f| from.join(f).is_file()) {
            // the log first: a checkpoint without its log is not reused
            for f in checkpoint.iter().rev() {
                copy(&from, f)?;
            }
            return Ok(Some(from));
        }
        if state.is_none() && from.join(state_file).is_file() {
            state = Some(from);
        }
    }
    match state {
        Some(from) if !dir.join(state_file).is_file() => {
            copy(&from, state_file)?;
            Ok(Some(from))
        }
        _ => Ok(None),
    }
}

fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The report of a finished job, from its `result.json`.
pub fn result_request(
    r: &JobResult,
    lease_id: &str,
    worker_id: &str,
    artifacts: &str,
    result_json: String,
) -> v1::ReportResultRequest {
    let counts = |e: &funnel_eval::EvalReport| v1::Counts {
        in_dist_successes: e.in_distribution.successes,
        in_dist_trials: e.in_distribution.trials,
        robust_successes: e.robustness.successes,
        robust_trials: e.robustness.trials,
        cells: e
            .groups
            .iter()
            .map(|g| v1::Cell {
                group: g.label.clone(),
                successes: g.counts.successes,
                trials: g.counts.trials,
            })
            .collect(),
    };
    v1::ReportResultRequest {
        lease_id: lease_id.into(),
        worker_id: worker_id.into(),
        policy: Some(counts(&r.policy)),
        expert: Some(counts(&r.expert)),
        losses: Some(v1::LossSummary {
            epochs: r.train.epochs as u32,
            policy_steps: r.train.policy_steps as u64,
            model_steps: r.train.model_steps as u64,
            final_policy_loss: r.train.final_policy_loss.unwrap_or(f64::NAN),
        }),
        timings: Some(v1::Timings {
            train_seconds: r.train.seconds,
            eval_seconds: r.policy.seconds + r.expert.seconds,
            total_seconds: r.seconds,
        }),
        code_version: r.code_version.clone(),
        env_config_hash: r.policy.config_hash.clone(),
        artifacts: artifacts.into(),
        result_json,
        grid: None,
    }
}

/// The report of a finished adversarial job, from its `result.json`.
pub fn grid_request(
    r: &AdversarialResult,
    lease_id: &str,
    worker_id: &str,
    artifacts: &str,
    result_json: String,
) -> v1::ReportResultRequest {
    let g = &r.grid;
    let cells = g
        .cells
        .iter()
        .map(|c| {
            let scale = |p: DynamicsParameter| {
                c.scales
                    .iter()
                    .find(|(q, _)| *q == p)
                    .map_or(0.0, |(_, s)| *s)
            };
            v1::GridCell {
                gravity_scale: scale(DynamicsParameter::Gravity),
                mass_scale: scale(DynamicsParameter::Mass),
                episodes: c.eval.episodes as u32,
                return_mean: c.eval.return_mean,
                return_std: c.eval.return_std,
                return_min: c.eval.return_min,
                return_max: c.eval.return_max,
                length_mean: c.eval.length_mean,
            }
        })
        .collect();
    v1::ReportResultRequest {
        lease_id: lease_id.into(),
        worker_id: worker_id.into(),
        policy: None,
        expert: None,
        losses: None,
        timings: Some(v1::Timings {
            train_seconds: r.train.seconds,
            eval_seconds: r.grid_seconds,
            total_seconds: r.seconds,
        }),
        code_version: r.code_version.clone(),
        env_config_hash: r.env_config_hash.clone(),
        artifacts: artifacts.into(),
        result_json,
        grid: Some(v1::DynamicsGrid {
            env: g.env.clone(),
            parameters: g
                .parameters
                .iter()
                .map(|p| p.as_str().to_string())
                .collect(),
            cells,
            mean: g.mean,
            min: g.min,
            env_steps: r.train.steps,
            updates: r.train.updates as u32,
        }),
    }
}

async fn report_result(
    client: &Client,
    opts: &RunnerOptions,
    job: &v1::Job,
    dir: &Path,
) -> Result<(), RunnerError> {
    let path = dir.join("result.json");
    let artifacts = format!("{}:{}", host(), dir.display());
    let parsed = std::fs::read_to_string(&path)
        .map_err(|e| e.to_string())
        .and_then(|text| match job_kind(job) {
            JobKind::Experiment => serde_json::from_str::<JobResult>(&text)
                .map(|r| {
                    let summary = format!("robustness {:.3}", r.policy.robustness.rate);
                    let req = result_request(&r, &job.lease_id, &opts.worker_id, &artifacts, text);
                    (req, summary)
                })
                .map_err(|e| e.to_string()),
            JobKind::Adversarial => serde_json::from_str::<AdversarialResult>(&text)
                .map(|r| {
                    let summary = format!("grid mean {:.1} min {:.1}", r.grid.mean, r.grid.min);
                    let req = grid_request(&r, &job.lease_id, &opts.worker_id, &artifacts, text);
                    (req, summary)
                })
                .map_err(|e| e.to_string()),
        });
    let (req, summary) = match parsed {
        Ok(v) => v,
        Err(e) => {
            let error = format!("the job finished but {} is unreadable: {e}", path.display());
            return report_failure(client, opts, job, error, false).await;
        }
    };
    match with_retry("ReportResult", None, || {
        let mut c = client.clone();
        let r = req.clone();
        async move {
            c.report_result(call(r))
                .await
                .map(tonic::Response::into_inner)
        }
    })
    .await
    {
        Ok(r) => {
            tracing::info!(
                job = job.job_id,
                run = r.run_id,
                duplicate = r.duplicate,
                result = %summary,
                "reported"
            );
            Ok(())
        }
        Err(s) => match fatal(s.clone()) {
            Some(e) => Err(e),
            None => {
                tracing::warn!(job = job.job_id, error = %s.message(), "result refused");
                Ok(())
            }
        },
    }
}

async fn report_failure(
    client: &Client,
    opts: &RunnerOptions,
    job: &v1::Job,
    error: String,
    give_back: bool,
) -> Result<(), RunnerError> {
    let req = v1::ReportFailureRequest {
        lease_id: job.lease_id.clone(),
        worker_id: opts.worker_id.clone(),
        error,
        give_back,
    };
    // A stopping worker tries for a few seconds only; its lease expires anyway.
    let call = with_retry("ReportFailure", None, || {
        let mut c = client.clone();
        let r = req.clone();
        async move {
            c.report_failure(call(r))
                .await
                .map(tonic::Response::into_inner)
        }
    });
    let outcome = if give_back {
        match tokio::time::timeout(Duration::from_secs(10), call).await {
            Ok(r) => r,
            Err(_) => Err(Status::unavailable("gave up giving the job back")),
        }
    } else {
        call.await
    };
    match outcome {
        Ok(r) => {
            tracing::info!(job = job.job_id, state = %r.job_state, give_back, "failure reported");
            Ok(())
        }
        Err(s) => match fatal(s.clone()) {
            Some(e) => Err(e),
            None => {
                tracing::warn!(job = job.job_id, error = %s.message(), "failure report not taken");
                Ok(())
            }
        },
    }
}

/// This machine's name (for worker ids and artifact locations).
pub fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "localhost".into())
}
