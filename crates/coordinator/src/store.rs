//! The SQLite results store: sweeps, jobs and their leases, runs and per-cell counts
//! (schema in `migrations/`, documented in the README).
//!
//! Every state change is one transaction behind one writer lock, so a crash at any point
//! leaves either the old or the new state, and a restarted coordinator resumes from the file.
//! Times are passed in (unix milliseconds) so that expiry can be tested without sleeping.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use funnel_proto::v1;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
use tokio::sync::Mutex;

use crate::sweep::SweepPlan;
use funnel_config::method::JobKind;

/// A job as `Store::submit` compares it with a resubmitted plan.
#[derive(sqlx::FromRow)]
struct StoredJob {
    method: String,
    env: String,
    seed: i64,
    budget: f64,
    config_hash: String,
    max_attempts: i64,
    lease_seconds: i64,
}

/// The queued job `Store::lease` hands out.
#[derive(sqlx::FromRow)]
struct QueuedJob {
    id: i64,
    sweep_id: i64,
    kind: String,
    method: String,
    env: String,
    seed: i64,
    config_toml: String,
    config_hash: String,
    attempts: i64,
    max_attempts: i64,
    lease_seconds: i64,
}

/// A job line of `Store::status`.
#[derive(sqlx::FromRow)]
struct JobStatusRow {
    id: i64,
    method: String,
    env: String,
    seed: i64,
    state: String,
    attempts: i64,
    worker_id: String,
    progress: String,
    last_error: String,
}

/// What the store refuses or fails at.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("results store {path}: {source}")]
    Open { path: PathBuf, source: sqlx::Error },
    #[error("results store {path}: migrating the schema: {source}")]
    Migrate {
        path: PathBuf,
        source: sqlx::migrate::MigrateError,
    },
    #[error("results store: {0}")]
    Db(#[from] sqlx::Error),
    #[error(
        "a sweep named '{0}' already exists in this store with other jobs (a changed sweep file or experiment config); give the new one another `name`, or use another store (`just sweep <file> <db>`)"
    )]
    NameTaken(String),
    /// The lease is unknown, expired, taken over or its job is over.
    #[error("lease {lease}: {why}")]
    Lease { lease: String, why: String },
    #[error("invalid report: {0}")]
    InvalidReport(String),
    #[error("no sweep with id {0}")]
    NoSweep(i64),
}

/// The outcome of a submit.
#[derive(Debug, Clone, PartialEq)]
pub struct Submitted {
    pub sweep_id: i64,
    pub jobs: u32,
    pub created: bool,
}

/// The outcome of a lease request.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaseOutcome {
    pub job: Option<v1::Job>,
    /// Nothing queued and nothing leased.
    pub drained: bool,
}

pub struct Store {
    pool: SqlitePool,
    /// One writer at a time (SQLite allows one anyway; this avoids busy retries).
    write: Mutex<()>,
}

fn new_lease_id() -> String {
    let a: u128 = rand::random();
    format!("{a:032x}")
}

impl Store {
    /// Opens (creating if needed) the store at `path` in WAL mode and applies migrations.
    pub async fn open(path: &Path) -> Result<Self, StoreError> {
        let open_err = |source| StoreError::Open {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| open_err(sqlx::Error::Io(e)))?;
        }
        let opts = SqliteConnectOptions::from_str("sqlite://")
            .map_err(open_err)?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(opts)
            .await
            .map_err(open_err)?;
        sqlx::migrate!("./migrations")
            .run(&pool)
            .await
            .map_err(|source| StoreError::Migrate {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            pool,
            write: Mutex::new(()),
        })
    }

    /// The pool, for read-only queries (reports).
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Flushes the WAL into the main file and closes the connections.
    pub async fn close(&self) {
        let _ = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
            .execute(&self.pool)
            .await;
        self.pool.close().await;
    }

    /// Queues a planned sweep. The same name with the same jobs returns the existing sweep: the
    /// same hash, or a sweep file edited only where no job changes (comments, the description),
    /// whose first text stays the stored one. The same name with other jobs is refused.
    pub async fn submit(&self, plan: &SweepPlan, now: i64) -> Result<Submitted, StoreError> {
        let _w = self.write.lock().await;
        let mut tx = self.pool.begin().await?;
        let existing = sqlx::query("SELECT id, sweep_hash FROM sweeps WHERE name = ?")
            .bind(&plan.name)
            .fetch_optional(&mut *tx)
            .await?;
        if let Some(row) = existing {
            let id: i64 = row.get(0);
            let hash: String = row.get(1);
            if hash != plan.hash {
                if !Self::same_jobs(&mut tx, id, plan).await? {
                    return Err(StoreError::NameTaken(plan.name.clone()));
                }
                tracing::info!(
                    sweep = %plan.name,
                    "sweep file edited where no job changed: resumed, its first text kept"
                );
            }
            let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE sweep_id = ?")
                .bind(id)
                .fetch_one(&mut *tx)
                .await?;
            return Ok(Submitted {
                sweep_id: id,
                jobs: n as u32,
                created: false,
            });
        }
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO sweeps (name, source, sweep_toml, sweep_hash, created_ms)
             VALUES (?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&plan.name)
        .bind(&plan.source)
        .bind(&plan.sweep_toml)
        .bind(&plan.hash)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        for j in &plan.jobs {
            sqlx::query(
                "INSERT INTO jobs (sweep_id, kind, method, env, seed, budget, config_toml,
                                   config_hash, max_attempts, lease_seconds, created_ms, updated_ms)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(j.method.kind().as_str())
            .bind(j.method.as_str())
            .bind(&j.env)
            .bind(j.seed as i64)
            .bind(plan.budget)
            .bind(&j.config_toml)
            .bind(&j.config_hash)
            .bind(plan.max_attempts as i64)
            .bind(plan.lease_seconds as i64)
            .bind(now)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(Submitted {
            sweep_id: id,
            jobs: plan.jobs.len() as u32,
            created: true,
        })
    }

    /// Whether sweep `id`'s jobs are `plan`'s, in order: method, env, seed, budget, resolved
    /// config and attempt policy.
    async fn same_jobs(
        conn: &mut sqlx::SqliteConnection,
        id: i64,
        plan: &SweepPlan,
    ) -> Result<bool, StoreError> {
        let rows: Vec<StoredJob> = sqlx::query_as(
            "SELECT method, env, seed, budget, config_hash, max_attempts, lease_seconds
             FROM jobs WHERE sweep_id = ? ORDER BY id",
        )
        .bind(id)
        .fetch_all(&mut *conn)
        .await?;
        Ok(rows.len() == plan.jobs.len()
            && rows.iter().zip(&plan.jobs).all(|(row, j)| {
                row.method == j.method.as_str()
                    && row.env == j.env
                    && row.seed == j.seed as i64
                    && row.budget == plan.budget
                    && row.config_hash == j.config_hash
                    && row.max_attempts == i64::from(plan.max_attempts)
                    && row.lease_seconds == i64::from(plan.lease_seconds)
            }))
    }

    /// Leases that ran out: back to the queue, or failed when their attempts are used up.
    async fn expire(conn: &mut sqlx::SqliteConnection, now: i64) -> Result<(), StoreError> {
        let rows: Vec<(i64, String, String, i64, i64)> = sqlx::query_as(
            "SELECT id, lease_id, worker_id, attempts, max_attempts FROM jobs
             WHERE state = 'leased' AND lease_deadline_ms < ?",
        )
        .bind(now)
        .fetch_all(&mut *conn)
        .await?;
        for (job, lease, worker, attempts, max) in rows {
            let error = format!("lease expired: worker '{worker}' stopped heartbeating");
            sqlx::query(
                "UPDATE leases SET ended_ms = ?, outcome = 'expired', error = ? WHERE lease_id = ?",
            )
            .bind(now)
            .bind(&error)
            .bind(&lease)
            .execute(&mut *conn)
            .await?;
            let state = if attempts >= max { "failed" } else { "queued" };
            sqlx::query(
                "UPDATE jobs SET state = ?, lease_id = NULL, worker_id = NULL,
                        lease_deadline_ms = NULL, progress = '', last_error = ?, updated_ms = ?
                 WHERE id = ?",
            )
            .bind(state)
            .bind(&error)
            .bind(now)
            .bind(job)
            .execute(&mut *conn)
            .await?;
            tracing::warn!(job, %worker, state, "lease expired");
        }
        Ok(())
    }

    /// Hands a queued job of the oldest live sweep to `worker`, of the `kinds` of job it runs
    /// (empty: experiments only), its lowest seed first: a sweep cut short holds whole seeds,
    /// every method and env of each (a table over fewer seeds, still paired), not whole rows.
    /// With `methods` not empty, only those methods (and `drained` then speaks of those
    /// methods and kinds only).
    pub async fn lease(
        &self,
        worker: &str,
        code_version: &str,
        methods: &[String],
        kinds: &[JobKind],
        now: i64,
    ) -> Result<LeaseOutcome, StoreError> {
        let _w = self.write.lock().await;
        let mut tx = self.pool.begin().await?;
        Self::expire(&mut tx, now).await?;
        let kinds: Vec<String> = if kinds.is_empty() {
            vec![JobKind::Experiment.to_string()]
        } else {
            kinds.iter().map(ToString::to_string).collect()
        };
        let mut only = format!(" AND j.kind IN ({})", vec!["?"; kinds.len()].join(", "));
        if !methods.is_empty() {
            only.push_str(&format!(
                " AND j.method IN ({})",
                vec!["?"; methods.len()].join(", ")
            ));
        }
        let binds: Vec<&String> = kinds.iter().chain(methods).collect();
        let sql = format!(
            "SELECT j.id, j.sweep_id, j.kind, j.method, j.env, j.seed, j.config_toml,
                    j.config_hash, j.attempts, j.max_attempts, j.lease_seconds
             FROM jobs j JOIN sweeps s ON s.id = j.sweep_id
             WHERE j.state = 'queued' AND s.cancelled = 0{only}
             ORDER BY j.sweep_id, j.seed, j.id LIMIT 1"
        );
        let row: Option<QueuedJob> = binds
            .iter()
            .fold(sqlx::query_as(&sql), |q, m| q.bind(*m))
            .fetch_optional(&mut *tx)
            .await?;
        let Some(row) = row else {
            let sql = format!(
                "SELECT COUNT(*) FROM jobs j JOIN sweeps s ON s.id = j.sweep_id
                 WHERE j.state IN ('queued', 'leased') AND s.cancelled = 0{only}"
            );
            let busy: i64 = binds
                .iter()
                .fold(sqlx::query_scalar(&sql), |q, m| q.bind(*m))
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            return Ok(LeaseOutcome {
                job: None,
                drained: busy == 0,
            });
        };
        let job_id = row.id;
        let attempt = row.attempts + 1;
        let lease_seconds = row.lease_seconds;
        let deadline = now + lease_seconds * 1000;
        let lease_id = new_lease_id();
        sqlx::query(
            "UPDATE jobs SET state = 'leased', attempts = ?, lease_id = ?, worker_id = ?,
                    lease_deadline_ms = ?, progress = 'leased', updated_ms = ?
             WHERE id = ?",
        )
        .bind(attempt)
        .bind(&lease_id)
        .bind(worker)
        .bind(deadline)
        .bind(now)
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO leases (lease_id, job_id, attempt, worker_id, code_version, started_ms)
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(&lease_id)
        .bind(job_id)
        .bind(attempt)
        .bind(worker)
        .bind(code_version)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        let job = v1::Job {
            job_id,
            sweep_id: row.sweep_id,
            method: row.method,
            env: row.env,
            seed: row.seed as u64,
            config_toml: row.config_toml,
            config_hash: row.config_hash,
            attempt: attempt as u32,
            max_attempts: row.max_attempts as u32,
            lease_id,
            lease_deadline_ms: deadline,
            lease_seconds: lease_seconds as u32,
            kind: row.kind,
        };
        tracing::info!(job = job.job_id, worker, attempt, method = %job.method, env = %job.env, seed = job.seed, "leased");
        Ok(LeaseOutcome {
            job: Some(job),
            drained: false,
        })
    }

    /// Why `lease` is not a current lease of `worker` (None when it is), after expiry.
    async fn lease_problem(
        conn: &mut sqlx::SqliteConnection,
        lease: &str,
        worker: &str,
    ) -> Result<Option<String>, StoreError> {
        let row = sqlx::query("SELECT state, worker_id FROM jobs WHERE lease_id = ?")
            .bind(lease)
            .fetch_optional(&mut *conn)
            .await?;
        Ok(match row {
            Some(r) => {
                let state: String = r.get(0);
                let owner: Option<String> = r.get(1);
                if state == "cancelled" {
                    Some("its sweep was cancelled".into())
                } else if state != "leased" {
                    Some(format!("its job is {state}"))
                } else if owner.as_deref() != Some(worker) {
                    Some(format!(
                        "it belongs to worker '{}'",
                        owner.unwrap_or_default()
                    ))
                } else {
                    None
                }
            }
            None => {
                let outcome: Option<Option<String>> =
                    sqlx::query_scalar("SELECT outcome FROM leases WHERE lease_id = ?")
                        .bind(lease)
                        .fetch_optional(&mut *conn)
                        .await?;
                Some(match outcome {
                    Some(Some(o)) => format!("it is over ({o})"),
                    Some(None) => "it is no longer current".into(),
                    None => "no such lease".into(),
                })
            }
        })
    }

    /// Opens the write transaction of a call on `lease`: expires overdue leases, then checks
    /// that `lease` is `worker`'s current one. A refusal commits the expiry and is returned.
    /// The caller holds the writer lock.
    async fn begin_on_lease(
        &self,
        lease: &str,
        worker: &str,
        now: i64,
    ) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, StoreError> {
        let mut tx = self.pool.begin().await?;
        Self::expire(&mut tx, now).await?;
        if let Some(why) = Self::lease_problem(&mut tx, lease, worker).await? {
            tx.commit().await?;
            return Err(StoreError::Lease {
                lease: lease.into(),
                why,
            });
        }
        Ok(tx)
    }

    /// Extends a lease. `Err(Lease)` tells the worker to stop.
    pub async fn heartbeat(
        &self,
        lease: &str,
        worker: &str,
        progress: &str,
        now: i64,
    ) -> Result<i64, StoreError> {
        let _w = self.write.lock().await;
        let mut tx = self.begin_on_lease(lease, worker, now).await?;
        let deadline: i64 = sqlx::query_scalar(
            "UPDATE jobs SET lease_deadline_ms = ? + lease_seconds * 1000, progress = ?,
                    updated_ms = ?
             WHERE lease_id = ? RETURNING lease_deadline_ms",
        )
        .bind(now)
        .bind(progress.chars().take(200).collect::<String>())
        .bind(now)
        .bind(lease)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(deadline)
    }

    /// Stores a finished job once: an experiment's counts in `runs` and `cells`, an
    /// adversarial job's grid in `grid_runs` and `grid_cells`. Returns `(run_id, duplicate)`.
    pub async fn report_result(
        &self,
        r: &v1::ReportResultRequest,
        now: i64,
    ) -> Result<(i64, bool), StoreError> {
        let report = validate_report(r)?;
        let _w = self.write.lock().await;
        // the same lease again: already stored (the writer lock keeps this check current)
        let dup: Option<i64> = sqlx::query_scalar(
            "SELECT id FROM runs WHERE lease_id = ? UNION ALL SELECT id FROM grid_runs WHERE lease_id = ?",
        )
        .bind(&r.lease_id)
        .bind(&r.lease_id)
        .fetch_optional(&self.pool)
        .await?;
        if let Some(id) = dup {
            return Ok((id, true));
        }
        let mut tx = self.begin_on_lease(&r.lease_id, &r.worker_id, now).await?;
        let (job, kind): (i64, String) =
            sqlx::query_as("SELECT id, kind FROM jobs WHERE lease_id = ?")
                .bind(&r.lease_id)
                .fetch_one(&mut *tx)
                .await?;
        let run_id = match (kind.as_str(), report) {
            ("experiment", Report::Counts { policy, expert }) => {
                Self::insert_counts(&mut tx, job, r, policy, expert, now).await?
            }
            ("adversarial", Report::Grid(grid)) => {
                Self::insert_grid(&mut tx, job, r, grid, now).await?
            }
            (kind, report) => {
                return Err(StoreError::InvalidReport(format!(
                    "job {job} is an {kind} job; the report holds {}",
                    match report {
                        Report::Counts { .. } => "an experiment's counts",
                        Report::Grid(_) => "an adversarial job's grid",
                    }
                )));
            }
        };
        sqlx::query("UPDATE leases SET ended_ms = ?, outcome = 'done' WHERE lease_id = ?")
            .bind(now)
            .bind(&r.lease_id)
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "UPDATE jobs SET state = 'done', lease_id = NULL, lease_deadline_ms = NULL,
                    progress = 'done', updated_ms = ? WHERE id = ?",
        )
        .bind(now)
        .bind(job)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        tracing::info!(job, run_id, kind, worker = %r.worker_id, "result stored");
        Ok((run_id, false))
    }

    /// An experiment's run and its per-group counts.
    async fn insert_counts(
        tx: &mut sqlx::SqliteConnection,
        job: i64,
        r: &v1::ReportResultRequest,
        policy: &v1::Counts,
        expert: &v1::Counts,
        now: i64,
    ) -> Result<i64, StoreError> {
        let losses = r.losses.unwrap_or_default();
        let t = r.timings.unwrap_or_default();
        let run_id: i64 = sqlx::query_scalar(
            "INSERT INTO runs (job_id, lease_id, worker_id, code_version, env_config_hash,
                in_dist_successes, in_dist_trials, robust_successes, robust_trials,
                expert_in_dist_successes, expert_in_dist_trials,
                expert_robust_successes, expert_robust_trials,
                epochs, policy_steps, model_steps, final_policy_loss,
                train_seconds, eval_seconds, total_seconds, artifacts, result_json, reported_ms)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
             RETURNING id",
        )
        .bind(job)
        .bind(&r.lease_id)
        .bind(&r.worker_id)
        .bind(&r.code_version)
        .bind(&r.env_config_hash)
        .bind(policy.in_dist_successes as i64)
        .bind(policy.in_dist_trials as i64)
        .bind(policy.robust_successes as i64)
        .bind(policy.robust_trials as i64)
        .bind(expert.in_dist_successes as i64)
        .bind(expert.in_dist_trials as i64)
        .bind(expert.robust_successes as i64)
        .bind(expert.robust_trials as i64)
        .bind(losses.epochs as i64)
        .bind(losses.policy_steps as i64)
        .bind(losses.model_steps as i64)
        .bind(Some(losses.final_policy_loss).filter(|v| v.is_finite()))
        .bind(t.train_seconds)
        .bind(t.eval_seconds)
        .bind(t.total_seconds)
        .bind(&r.artifacts)
        .bind(&r.result_json)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        for (actor, counts) in [("policy", policy), ("expert", expert)] {
            for c in &counts.cells {
                sqlx::query(
                    "INSERT INTO cells (run_id, actor, grp, successes, trials) VALUES (?, ?, ?, ?, ?)",
                )
                .bind(run_id)
                .bind(actor)
                .bind(&c.group)
                .bind(c.successes as i64)
                .bind(c.trials as i64)
                .execute(&mut *tx)
                .await?;
            }
        }
        Ok(run_id)
    }

    /// An adversarial job's grid run and its cells.
    async fn insert_grid(
        tx: &mut sqlx::SqliteConnection,
        job: i64,
        r: &v1::ReportResultRequest,
        grid: &v1::DynamicsGrid,
        now: i64,
    ) -> Result<i64, StoreError> {
        let t = r.timings.unwrap_or_default();
        let run_id: i64 = sqlx::query_scalar(
            "INSERT INTO grid_runs (job_id, lease_id, worker_id, code_version, env_config_hash,
                eval_env, parameters, grid_mean, grid_min, env_steps, updates,
                train_seconds, eval_seconds, total_seconds, artifacts, result_json, reported_ms)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(job)
        .bind(&r.lease_id)
        .bind(&r.worker_id)
        .bind(&r.code_version)
        .bind(&r.env_config_hash)
        .bind(&grid.env)
        .bind(grid.parameters.join(","))
        .bind(grid.mean)
        .bind(grid.min)
        .bind(grid.env_steps as i64)
        .bind(i64::from(grid.updates))
        .bind(t.train_seconds)
        .bind(t.eval_seconds)
        .bind(t.total_seconds)
        .bind(&r.artifacts)
        .bind(&r.result_json)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        let scale = |s: f64| (s > 0.0).then_some(s);
        for (i, c) in grid.cells.iter().enumerate() {
            sqlx::query(
                "INSERT INTO grid_cells (run_id, cell, gravity_scale, mass_scale, episodes,
                    return_mean, return_std, return_min, return_max, length_mean)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(i as i64)
            .bind(scale(c.gravity_scale))
            .bind(scale(c.mass_scale))
            .bind(i64::from(c.episodes))
            .bind(c.return_mean)
            .bind(c.return_std)
            .bind(c.return_min)
            .bind(c.return_max)
            .bind(c.length_mean)
            .execute(&mut *tx)
            .await?;
        }
        Ok(run_id)
    }

    /// A failed or given-back job. Returns the job's new state.
    pub async fn report_failure(
        &self,
        r: &v1::ReportFailureRequest,
        now: i64,
    ) -> Result<String, StoreError> {
        let _w = self.write.lock().await;
        let mut tx = self.begin_on_lease(&r.lease_id, &r.worker_id, now).await?;
        let row = sqlx::query("SELECT id, attempts, max_attempts FROM jobs WHERE lease_id = ?")
            .bind(&r.lease_id)
            .fetch_one(&mut *tx)
            .await?;
        let (job, attempts, max): (i64, i64, i64) = (row.get(0), row.get(1), row.get(2));
        let error: String = r.error.chars().take(4000).collect();
        let (state, attempts, outcome) = if r.give_back {
            ("queued", attempts - 1, "given_back")
        } else if attempts >= max {
            ("failed", attempts, "failed")
        } else {
            ("queued", attempts, "failed")
        };
        sqlx::query("UPDATE leases SET ended_ms = ?, outcome = ?, error = ? WHERE lease_id = ?")
            .bind(now)
            .bind(outcome)
            .bind(&error)
            .bind(&r.lease_id)
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "UPDATE jobs SET state = ?, attempts = ?, lease_id = NULL, worker_id = NULL,
                    lease_deadline_ms = NULL, progress = '',
                    last_error = CASE WHEN ? THEN last_error ELSE ? END, updated_ms = ?
             WHERE id = ?",
        )
        .bind(state)
        .bind(attempts)
        .bind(r.give_back)
        .bind(&error)
        .bind(now)
        .bind(job)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        tracing::info!(job, worker = %r.worker_id, state, outcome, "failure reported");
        Ok(state.to_string())
    }

    /// Cancels a sweep: queued and running jobs become `cancelled`. Returns (queued, running).
    pub async fn cancel(&self, sweep: i64, now: i64) -> Result<(u32, u32), StoreError> {
        let _w = self.write.lock().await;
        let mut tx = self.pool.begin().await?;
        let n = sqlx::query("UPDATE sweeps SET cancelled = 1 WHERE id = ?")
            .bind(sweep)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if n == 0 {
            return Err(StoreError::NoSweep(sweep));
        }
        sqlx::query(
            "UPDATE leases SET ended_ms = ?, outcome = 'cancelled'
             WHERE outcome IS NULL AND job_id IN
                   (SELECT id FROM jobs WHERE sweep_id = ? AND state = 'leased')",
        )
        .bind(now)
        .bind(sweep)
        .execute(&mut *tx)
        .await?;
        let mut cancelled = [0u32; 2];
        for (n, state) in cancelled.iter_mut().zip(["queued", "leased"]) {
            *n = sqlx::query(
                "UPDATE jobs SET state = 'cancelled', updated_ms = ? WHERE sweep_id = ? AND state = ?",
            )
            .bind(now)
            .bind(sweep)
            .bind(state)
            .execute(&mut *tx)
            .await?
            .rows_affected() as u32;
        }
        tx.commit().await?;
        Ok((cancelled[0], cancelled[1]))
    }

    /// Per-sweep counts (all sweeps when `sweep` is None), with the jobs if asked.
    pub async fn status(
        &self,
        sweep: Option<i64>,
        include_jobs: bool,
        now: i64,
    ) -> Result<Vec<v1::SweepSummary>, StoreError> {
        {
            let _w = self.write.lock().await;
            let mut tx = self.pool.begin().await?;
            Self::expire(&mut tx, now).await?;
            tx.commit().await?;
        }
        let rows = sqlx::query(
            "SELECT s.id, s.name, s.cancelled,
                    SUM(j.state = 'queued'), SUM(j.state = 'leased'), SUM(j.state = 'done'),
                    SUM(j.state = 'failed'), SUM(j.state = 'cancelled'), COUNT(j.id)
             FROM sweeps s LEFT JOIN jobs j ON j.sweep_id = s.id
             WHERE ? IS NULL OR s.id = ?
             GROUP BY s.id ORDER BY s.id",
        )
        .bind(sweep)
        .bind(sweep)
        .fetch_all(&self.pool)
        .await?;
        if let (Some(id), true) = (sweep, rows.is_empty()) {
            return Err(StoreError::NoSweep(id));
        }
        let n =
            |r: &sqlx::sqlite::SqliteRow, i: usize| r.get::<Option<i64>, _>(i).unwrap_or(0) as u32;
        let mut out = Vec::with_capacity(rows.len());
        for r in rows {
            let id: i64 = r.get(0);
            let jobs = if include_jobs {
                sqlx::query_as::<_, JobStatusRow>(
                    "SELECT id, method, env, seed, state, attempts,
                            COALESCE(worker_id, '') AS worker_id, progress,
                            COALESCE(last_error, '') AS last_error
                     FROM jobs WHERE sweep_id = ? ORDER BY id",
                )
                .bind(id)
                .fetch_all(&self.pool)
                .await?
                .into_iter()
                .map(|j| v1::JobStatus {
                    job_id: j.id,
                    method: j.method,
                    env: j.env,
                    seed: j.seed as u64,
                    state: j.state,
                    attempts: j.attempts as u32,
                    worker_id: j.worker_id,
                    progress: j.progress,
                    last_error: j.last_error,
                })
                .collect()
            } else {
                Vec::new()
            };
            out.push(v1::SweepSummary {
                sweep_id: id,
                name: r.get(1),
                cancelled: r.get::<i64, _>(2) != 0,
                queued: n(&r, 3),
                leased: n(&r, 4),
                done: n(&r, 5),
                failed: n(&r, 6),
                cancelled_jobs: n(&r, 7),
                total: n(&r, 8),
                jobs,
            });
        }
        Ok(out)
    }
}

/// What a valid report holds: an experiment's counts or an adversarial job's grid.
#[derive(Clone, Copy)]
enum Report<'a> {
    Counts {
        policy: &'a v1::Counts,
        expert: &'a v1::Counts,
    },
    Grid(&'a v1::DynamicsGrid),
}

/// Checks a report before anything is written.
fn validate_report(r: &v1::ReportResultRequest) -> Result<Report<'_>, StoreError> {
    let bad = |m: String| Err(StoreError::InvalidReport(m));
    if r.lease_id.is_empty() || r.worker_id.is_empty() {
        return bad("lease_id and worker_id are required".into());
    }
    match (r.policy.as_ref(), r.expert.as_ref(), r.grid.as_ref()) {
        (Some(policy), Some(expert), None) => {
            validate_counts(policy, expert)?;
            Ok(Report::Counts { policy, expert })
        }
        (None, None, Some(grid)) => {
            validate_grid(grid)?;
            Ok(Report::Grid(grid))
        }
        _ => bad(
            "a report holds policy and expert counts (an experiment job) or a grid (an adversarial job)"
                .into(),
        ),
    }
}

/// An adversarial job's grid: a known parameter or two, every cell scaled along exactly
/// those, finite returns, and a mean and min that are the cells'.
fn validate_grid(g: &v1::DynamicsGrid) -> Result<(), StoreError> {
    let bad = |m: String| Err(StoreError::InvalidReport(format!("grid: {m}")));
    if g.env.is_empty() {
        return bad("env is required".into());
    }
    let known = ["gravity", "mass"];
    let ok = matches!(g.parameters.len(), 1 | 2)
        && g.parameters.iter().all(|p| known.contains(&p.as_str()))
        && (g.parameters.len() == 1 || g.parameters[0] != g.parameters[1]);
    if !ok {
        return bad(format!(
            "parameters {:?}: one or two of 'gravity', 'mass'",
            g.parameters
        ));
    }
    if g.cells.is_empty() || g.cells.len() > 100_000 {
        return bad(format!("{} cells", g.cells.len()));
    }
    let has = |p: &str| g.parameters.iter().any(|q| q == p);
    for (i, c) in g.cells.iter().enumerate() {
        let scaled = |s: f64, p: &str| {
            if has(p) {
                s.is_finite() && s > 0.0
            } else {
                s == 0.0
            }
        };
        let finite = [
            c.return_mean,
            c.return_std,
            c.return_min,
            c.return_max,
            c.length_mean,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !scaled(c.gravity_scale, "gravity") || !scaled(c.mass_scale, "mass") {
            return bad(format!(
                "cell {i}: scales (gravity {}, mass {}) do not match parameters {:?}",
                c.gravity_scale, c.mass_scale, g.parameters
            ));
        }
        if c.episodes == 0 || !finite || c.return_min > c.return_max {
            return bad(format!(
                "cell {i}: needs episodes and finite returns with min <= max"
            ));
        }
    }
    let means: Vec<f64> = g.cells.iter().map(|c| c.return_mean).collect();
    let mean = means.iter().sum::<f64>() / means.len() as f64;
    let min = means.iter().copied().fold(f64::INFINITY, f64::min);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (1.0 + b.abs());
    if !(close(g.mean, mean) && close(g.min, min)) {
        return bad(format!(
            "mean {} and min {} are not the cells' ({mean}, {min})",
            g.mean, g.min
        ));
    }
    Ok(())
}

/// An experiment's policy and expert counts.
fn validate_counts(policy: &v1::Counts, expert: &v1::Counts) -> Result<(), StoreError> {
    let bad = |m: String| Err(StoreError::InvalidReport(m));
    for (name, c) in [("policy", policy), ("expert", expert)] {
        if c.in_dist_trials == 0 || c.robust_trials == 0 {
            return bad(format!("{name}: trial counts must be positive"));
        }
        if c.in_dist_successes > c.in_dist_trials || c.robust_successes > c.robust_trials {
            return bad(format!("{name}: more successes than trials"));
        }
        if c.cells.len() > 100_000 {
            return bad(format!("{name}: {} cells", c.cells.len()));
        }
        let mut groups = std::collections::BTreeSet::new();
        let (mut s, mut t) = (0u64, 0u64);
        for cell in &c.cells {
            if cell.successes > cell.trials || !groups.insert(cell.group.as_str()) {
                return bad(format!(
                    "{name}: cell '{}' is repeated or has more successes than trials",
                    cell.group
                ));
            }
            s = s.saturating_add(cell.successes);
            t = t.saturating_add(cell.trials);
        }
        if !c.cells.is_empty() && (s, t) != (c.robust_successes, c.robust_trials) {
            return bad(format!(
                "{name}: cells sum to {s}/{t}, robustness says {}/{}",
                c.robust_successes, c.robust_trials
            ));
        }
    }
    Ok(())
}
