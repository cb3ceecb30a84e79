//! What a sweep will cost before it is submitted: its jobs, and core-hours estimated from the
//! runs of a results store (`funnel sweep plan <file> --costs <store>`).
//!
//! A job's estimate is its planned policy epochs times the measured training seconds per
//! epoch of the same method on the same env, plus its planned evaluation trials (S_0 and
//! S_R, for the policy) times the measured evaluation seconds per trial. Every job runs on one
//! core (`worker run --threads 1`), so the sum is core-hours. An adversarial job's "epochs"
//! are its PPO updates (BC epochs for `bc-pooled`) and its "trials" the episodes of its grid
//! of dynamics, measured alike from the store's grid runs.

use std::collections::BTreeMap;
use std::path::Path;

use funnel_config::ExperimentConfig;
use funnel_config::adversarial::{AdversarialConfig, AdversarialMethod};
use funnel_config::method::JobMethod;
use funnel_config::sweep::SweepPlan;

use crate::report::{ReportError, open_read_only};

/// Measured cost of one method on one env: means over a store's runs.
#[derive(Debug, Clone, Copy, PartialEq, sqlx::FromRow)]
pub struct Cost {
    pub runs: i64,
    pub train_seconds_per_epoch: f64,
    pub eval_seconds_per_trial: f64,
}

/// (method, env) -> its measured cost, from every run of the store at `db`.
pub async fn measured_costs(db: &Path) -> Result<BTreeMap<(String, String), Cost>, ReportError> {
    #[derive(sqlx::FromRow)]
    struct Row {
        method: String,
        env: String,
        #[sqlx(flatten)]
        cost: Cost,
    }
    let pool = open_read_only(db).await?;
    let store_err = |source| ReportError::Store {
        path: db.to_path_buf(),
        source,
    };
    let mut sql = String::from(
        "SELECT j.method, j.env, COUNT(*) AS runs,
                AVG(r.train_seconds / MAX(r.epochs, 1)) AS train_seconds_per_epoch,
                AVG(r.eval_seconds / MAX(r.in_dist_trials + r.robust_trials, 1))
                    AS eval_seconds_per_trial
         FROM runs r JOIN jobs j ON j.id = r.job_id
         GROUP BY j.method, j.env",
    );
    if crate::report::has_grid_runs(&pool)
        .await
        .map_err(store_err)?
    {
        sql.push_str(
            " UNION ALL
             SELECT j.method, j.env, COUNT(*) AS runs,
                    AVG(g.train_seconds / MAX(g.updates, 1)) AS train_seconds_per_epoch,
                    AVG(g.eval_seconds / MAX((SELECT SUM(c.episodes) FROM grid_cells c
                                              WHERE c.run_id = g.id), 1))
                        AS eval_seconds_per_trial
             FROM grid_runs g JOIN jobs j ON j.id = g.job_id
             GROUP BY j.method, j.env",
        );
    }
    let rows: Vec<Row> = sqlx::query_as(&sql)
        .fetch_all(&pool)
        .await
        .map_err(store_err)?;
    pool.close().await;
    Ok(rows
        .into_iter()
        .map(|r| ((r.method, r.env), r.cost))
        .collect())
}

/// One line of the plan: the jobs of a method on an env (or an adversarial method on a
/// study).
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    pub method: String,
    pub env: String,
    pub jobs: usize,
    /// Policy epochs and evaluation trials per job (from the resolved config); PPO updates and
    /// grid episodes for an adversarial job.
    pub epochs: usize,
    pub trials: usize,
    /// Estimated core-hours of all its jobs, when the store measured this method on this env.
    pub core_hours: Option<f64>,
}

/// The lines of `plan` with their estimates from `costs`. `groups` gives the number of S_R
/// groups of an env (maze cells; 1 on Fetch), for the trial counts.
pub fn estimate(
    plan: &SweepPlan,
    costs: &BTreeMap<(String, String), Cost>,
    groups: &dyn Fn(&str) -> usize,
) -> Result<Vec<Line>, funnel_config::ConfigError> {
    let mut lines: Vec<Line> = Vec::new();
    for job in &plan.jobs {
        let (method, env) = (job.method.to_string(), job.env.clone());
        let (epochs, trials, base) = match &job.method {
            JobMethod::Experiment(row) => {
                let cfg = ExperimentConfig::parse(&job.config_toml, Path::new(&plan.source))?;
                let trials =
                    cfg.eval.in_distribution_trials + cfg.eval.trials_per_group * groups(&env);
                (cfg.policy.epochs, trials, row.method().to_string())
            }
            JobMethod::Adversarial(m) => {
                let cfg = AdversarialConfig::parse(&job.config_toml, Path::new(&plan.source))?;
                let updates = if *m == AdversarialMethod::BcPooled {
                    cfg.bc.clone().unwrap_or_default().epochs
                } else {
                    (cfg.steps_per_env as usize).div_ceil(cfg.ppo.batch_size().max(1))
                };
                let episodes = funnel_adversarial::grid::cells(&cfg.eval).len() * cfg.eval.episodes;
                (updates, episodes, method.clone())
            }
        };
        // a variant without runs of its own costs what its method does
        let seconds = costs
            .get(&(method.clone(), env.clone()))
            .or_else(|| costs.get(&(base, env.clone())))
            .map(|c| {
                c.train_seconds_per_epoch * epochs as f64 + c.eval_seconds_per_trial * trials as f64
            });
        match lines
            .iter_mut()
            .find(|l| l.method == method && l.env == env)
        {
            Some(l) => {
                l.jobs += 1;
                l.core_hours = l.core_hours.zip(seconds).map(|(h, s)| h + s / 3600.0);
            }
            None => lines.push(Line {
                method,
                env,
                jobs: 1,
                epochs,
                trials,
                core_hours: seconds.map(|s| s / 3600.0),
            }),
        }
    }
    Ok(lines)
}

/// The plan as a table, with the total and what it means on `cores` cores.
pub fn render(plan: &SweepPlan, lines: &[Line], cores: usize) -> String {
    let rows: Vec<Vec<String>> = lines
        .iter()
        .map(|l| {
            vec![
                l.env.clone(),
                l.method.clone(),
                l.jobs.to_string(),
                l.epochs.to_string(),
                l.trials.to_string(),
                l.core_hours
                    .map_or("no measurement".into(), |h| format!("{h:.2}")),
            ]
        })
        .collect();
    let mut s = format!(
        "sweep '{}': {} jobs (budget {})\n",
        plan.name,
        plan.jobs.len(),
        plan.budget
    );
    s.push_str(&funnel_eval::table::grid(
        &[
            "env / study",
            "method",
            "jobs",
            "epochs",
            "trials",
            "core-hours",
        ],
        &rows,
        2,
        false,
    ));
    let known = lines
        .iter()
        .filter_map(|l| l.core_hours)
        .fold(0.0, |a, h| a + h);
    let missing = lines.iter().filter(|l| l.core_hours.is_none()).count();
    s.push_str(&format!(
        "estimated {known:.2} core-hours, about {:.1} h on {cores} cores",
        known / cores.max(1) as f64
    ));
    if missing > 0 {
        s.push_str(&format!(
            " ({missing} method-env pairs unmeasured, not counted)"
        ));
    }
    s.push('\n');
    s
}
