//! The Table-1-style report: per env and method, mean and 95% CI over seeds, relative to BC
//! (paired by seed), the expert, and the paper's number beside ours. From a results store's
//! `summary` view, from `result.json` files, or from a study folder (`results/<study>/`, its
//! `store.db` or its `runs/*/result.json`); [`update_results_doc`] rewrites the generated
//! tables of `docs/results.md`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use funnel_config::adversarial::AdversarialMethod;
use funnel_config::{Method, Row};
use funnel_eval::table::{self, GridRunRow, PaperNumbers, RunRow};
use funnel_worker::job::JobResult;
use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot create the directory {path}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a training result (result.json)")]
    NotAResult {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error(
        "{first} and {second} are both {method} on {env} with seed {seed}: a seed is counted once"
    )]
    SameRun {
        first: PathBuf,
        second: PathBuf,
        method: String,
        env: String,
        seed: u64,
    },
    #[error("cannot query the results store {path}")]
    Store {
        path: PathBuf,
        #[source]
        source: sqlx::Error,
    },
    #[error("{dir} is not a study: it has neither store.db nor runs/*/result.json")]
    NotAStudy { dir: PathBuf },
    #[error("{doc}: the study block opened at line {line} has no `{END}` line")]
    Unclosed { doc: PathBuf, line: usize },
    #[error(
        "{what} ran on {} code versions ({}): a table is made by one; run it again with one build, or pass --allow-mixed-versions to print it anyway",
        versions.len(),
        versions.join(", ")
    )]
    MixedVersions { what: String, versions: Vec<String> },
    #[error("cannot load env '{env}' (for its maze)")]
    Env {
        env: String,
        #[source]
        source: Box<funnel_envs::EnvError>,
    },
    #[error("cannot draw a heat map")]
    Plot(#[source] Box<funnel_eval::plot::PlotError>),
}

/// The published numbers printed beside ours: BMIL's Tables 1-2 (robustness per env) and
/// the RIME slides' table (grid mean and min per study).
#[derive(Debug, Clone, Default)]
pub struct Papers {
    pub bmil: PaperNumbers,
    pub rime: PaperNumbers,
}

impl Papers {
    /// `configs/paper/bmil-table1.toml` and `configs/paper/rime-table.toml` of `configs`.
    pub fn load(configs: &Path) -> Result<Self, table::PaperNumbersError> {
        let dir = configs.join("paper");
        Ok(Self {
            bmil: table::load_paper_numbers(&dir.join("bmil-table1.toml"))?,
            rime: table::load_paper_numbers(&dir.join("rime-table.toml"))?,
        })
    }
}

/// Refuses a table of runs of several code versions unless `allow` says otherwise.
pub(crate) fn one_version(what: &str, versions: &[&str], allow: bool) -> Result<(), ReportError> {
    if versions.len() > 1 && !allow {
        return Err(ReportError::MixedVersions {
            what: what.to_string(),
            versions: versions.iter().map(|v| v.to_string()).collect(),
        });
    }
    Ok(())
}

/// Opens a results store read-only: a report never writes to the store it reads (a
/// committed store stays byte for byte what its sweep left), and a live store's coordinator
/// may keep writing while it is read.
pub async fn open_read_only(path: &Path) -> Result<SqlitePool, ReportError> {
    let err = |source| ReportError::Store {
        path: path.to_path_buf(),
        source,
    };
    if !path.is_file() {
        return Err(err(sqlx::Error::Io(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "no such file",
        ))));
    }
    // A store with a write-ahead log beside it is live (or was not closed cleanly): its
    // latest rows may be in the log, so it is read through it. Without one (a committed
    // store, or one whose coordinator stopped) nothing else writes it, and it is read as
    // immutable, which writes nothing beside it either.
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    let live = Path::new(&wal).exists();
    let opts = SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .immutable(!live);
    SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(opts)
        .await
        .map_err(err)
}

/// `result.json` files, read and parsed.
fn load_results(paths: &[PathBuf]) -> Result<Vec<JobResult>, ReportError> {
    paths
        .iter()
        .map(|path| {
            let text = std::fs::read_to_string(path).map_err(|source| ReportError::Read {
                path: path.clone(),
                source,
            })?;
            serde_json::from_str(&text).map_err(|source| ReportError::NotAResult {
                path: path.clone(),
                source,
            })
        })
        .collect()
}

/// The runs of `results` (read from `paths`), one per (env, method, seed).
fn run_rows(paths: &[PathBuf], results: &[JobResult]) -> Result<Vec<RunRow>, ReportError> {
    let mut rows = Vec::new();
    let mut seen: BTreeMap<(String, String, u64), &Path> = BTreeMap::new();
    for (path, r) in paths.iter().zip(results) {
        let key = (r.env.clone(), r.row(), r.seed);
        if let Some(first) = seen.insert(key, path) {
            return Err(ReportError::SameRun {
                first: first.to_path_buf(),
                second: path.clone(),
                method: r.row(),
                env: r.env.clone(),
                seed: r.seed,
            });
        }
        rows.push(RunRow {
            env: r.env.clone(),
            method: r.row(),
            seed: r.seed,
            in_distribution: r.policy.in_distribution.rate,
            robustness: r.policy.robustness.rate,
            expert_robustness: r.expert.robustness.rate,
            reached: r.policy.reached.as_ref().map(|x| x.robustness.rate),
        });
    }
    Ok(rows)
}

/// The runs of `result.json` files, one per (env, method, seed).
pub fn runs_from_results(paths: &[PathBuf]) -> Result<Vec<RunRow>, ReportError> {
    run_rows(paths, &load_results(paths)?)
}

/// The table of result files (text, or GitHub markdown), with the code versions that made
/// them.
pub fn results_report(
    paths: &[PathBuf],
    paper: &PaperNumbers,
    markdown: bool,
    allow_mixed: bool,
) -> Result<String, ReportError> {
    let results = load_results(paths)?;
    let rows = run_rows(paths, &results)?;
    let versions = sorted_versions(results.iter().map(|r| r.code_version.as_str()));
    one_version(&format!("{} runs", rows.len()), &versions, allow_mixed)?;
    let head = format!("{} runs (code {})\n", rows.len(), versions.join(", "));
    let mut out = if markdown {
        format!("{head}\n{}", table::render_markdown(&rows, paper))
    } else {
        format!("{head}{}", table::render(&rows, paper))
    };
    let goal_rows = result_goal_runs(&results);
    if !goal_rows.is_empty() {
        out.push('\n');
        out.push_str(&render_goals(&goal_rows, markdown));
    }
    Ok(out)
}

/// The multi-goal evaluations of result files, as one "sweep" named `result files`.
fn result_goal_runs(results: &[JobResult]) -> Vec<StoreGoalRun> {
    results
        .iter()
        .filter_map(|r| {
            let g = r.goals.as_ref()?;
            Some(StoreGoalRun {
                sweep: "result files".into(),
                sweep_id: 0,
                env: r.env.clone(),
                method: r.row(),
                seed: i64::try_from(r.seed).unwrap_or(i64::MAX),
                goals: g.policy.success.rate,
                expert_goals: g.expert.success.rate,
            })
        })
        .collect()
}

/// The report of one store (of one sweep, by name or id, or of all).
pub async fn store_report(
    db: &Path,
    sweep: Option<&str>,
    papers: &Papers,
    markdown: bool,
    allow_mixed: bool,
) -> Result<String, ReportError> {
    let pool = open_read_only(db).await?;
    let store_err = |source| ReportError::Store {
        path: db.to_path_buf(),
        source,
    };
    let rows = store_runs(&pool, sweep).await.map_err(store_err)?;
    let grid_rows = store_grid_runs(&pool, sweep).await.map_err(store_err)?;
    let goal_rows = store_goal_runs(&pool, sweep).await.map_err(store_err)?;
    pool.close().await;
    let mut by_sweep: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    let versions = rows
        .iter()
        .map(|r| (r.sweep.as_str(), r.code_version.as_str()))
        .chain(
            grid_rows
                .iter()
                .map(|r| (r.sweep.as_str(), r.code_version.as_str())),
        );
    for (sweep, version) in versions {
        let v = by_sweep.entry(sweep).or_default();
        if !v.contains(&version) {
            v.push(version);
        }
    }
    for (name, mut versions) in by_sweep {
        versions.sort_unstable();
        one_version(&format!("sweep '{name}'"), &versions, allow_mixed)?;
    }
    let mut out = match (rows.is_empty(), grid_rows.is_empty()) {
        (_, true) => render(&rows, &papers.bmil, markdown),
        (true, false) => render_grid(&grid_rows, &papers.rime, markdown),
        (false, false) => format!(
            "{}\n{}",
            render(&rows, &papers.bmil, markdown),
            render_grid(&grid_rows, &papers.rime, markdown)
        ),
    };
    if !goal_rows.is_empty() {
        out.push('\n');
        out.push_str(&render_goals(&goal_rows, markdown));
    }
    Ok(out)
}

/// The report of a study folder: its `store.db`, else its `runs/*/result.json`.
pub async fn study_report(
    dir: &Path,
    papers: &Papers,
    markdown: bool,
    allow_mixed: bool,
) -> Result<String, ReportError> {
    let db = dir.join("store.db");
    if db.is_file() {
        return store_report(&db, None, papers, markdown, allow_mixed).await;
    }
    let mut results: Vec<PathBuf> = std::fs::read_dir(dir.join("runs"))
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path().join("result.json"))
        .filter(|p| p.is_file())
        .collect();
    if results.is_empty() {
        return Err(ReportError::NotAStudy {
            dir: dir.to_path_buf(),
        });
    }
    results.sort();
    results_report(&results, &papers.bmil, markdown, allow_mixed)
}

/// The markdown files under `root` that hold generated blocks: `docs/*.md` and
/// `results/*/README.md`.
pub fn generated_docs(root: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let mut docs = Vec::new();
    let listed = |dir: PathBuf| -> Result<Vec<PathBuf>, ReportError> {
        let entries = std::fs::read_dir(&dir).map_err(|source| ReportError::Read {
            path: dir.clone(),
            source,
        })?;
        let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        paths.sort();
        Ok(paths)
    };
    let candidates = listed(root.join("docs"))?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .chain(
            listed(root.join("results"))?
                .into_iter()
                .map(|d| d.join("README.md")),
        );
    for path in candidates.filter(|p| p.is_file()) {
        let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Read {
            path: path.clone(),
            source,
        })?;
        if !doc_studies(&text).is_empty() {
            docs.push(path);
        }
    }
    Ok(docs)
}

/// Opens a generated block of `docs/results.md`: `<!-- study: results/<study> -->`.
pub const BEGIN: &str = "<!-- study: ";
/// Closes it.
pub const END: &str = "<!-- end study -->";

/// What a block's marker says: its study folder, and whether its table may mix code
/// versions (`<!-- study: results/<study> mixed-versions -->`, for a study kept from before
/// the rule).
pub fn study_marker(marker: &str) -> (&str, bool) {
    match marker.trim().split_once(char::is_whitespace) {
        Some((study, flags)) => (
            study,
            flags.split_whitespace().any(|f| f == "mixed-versions"),
        ),
        None => (marker.trim(), false),
    }
}

/// The markers of the generated blocks of `doc` (see [`study_marker`]).
pub fn doc_studies(doc: &str) -> Vec<String> {
    doc.lines()
        .filter_map(|l| l.trim().strip_prefix(BEGIN)?.strip_suffix("-->"))
        .map(|s| s.trim().to_string())
        .collect()
}

/// `doc` with every generated block's body replaced by `tables[study]`. `path` names the
/// document in errors.
pub fn update_results_doc(
    path: &Path,
    doc: &str,
    tables: &BTreeMap<String, String>,
) -> Result<String, ReportError> {
    let mut out = String::with_capacity(doc.len());
    let mut open: Option<(usize, String)> = None;
    for (i, line) in doc.lines().enumerate() {
        match &open {
            None => {
                out.push_str(line);
                out.push('\n');
                let study = line
                    .trim()
                    .strip_prefix(BEGIN)
                    .and_then(|s| s.strip_suffix("-->"));
                if let Some(study) = study {
                    open = Some((i + 1, study.trim().to_string()));
                }
            }
            Some((_, study)) if line.trim() == END => {
                if let Some(t) = tables.get(study) {
                    out.push_str(t.trim_end());
                    out.push('\n');
                }
                out.push_str(line);
                out.push('\n');
                open = None;
            }
            Some(_) => {}
        }
    }
    match open {
        Some((line, _)) => Err(ReportError::Unclosed {
            doc: path.to_path_buf(),
            line,
        }),
        None => Ok(out),
    }
}

/// One row of the `summary` view (what SQL users see; the report computes its own numbers
/// from the runs, [`store_runs`]).
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct SummaryRow {
    pub sweep: String,
    pub env: String,
    pub method: String,
    pub seeds: i64,
    pub robustness: f64,
    pub robustness_ci95: Option<f64>,
    pub in_dist: f64,
    pub in_dist_ci95: Option<f64>,
    pub expert_robustness: f64,
    /// Mean robustness over BC's on the seeds both ran.
    pub vs_bc: Option<f64>,
    /// The paired t statistic of the per-seed differences to BC, and whether |t| reaches
    /// t_{0.975, n-1}.
    pub vs_bc_t: Option<f64>,
    pub vs_bc_significant: Option<bool>,
    /// Mean S_R goal reached at any step and its half-width (envs judging success at the
    /// last step, when every seed has it).
    pub reached: Option<f64>,
    pub reached_ci95: Option<f64>,
    /// The code version of the runs, or `lowest..highest` when they differ.
    pub code_version: String,
}

/// The `summary` view's rows, of one sweep (by name or id) or of all.
pub async fn summary(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<SummaryRow>, sqlx::Error> {
    sqlx::query_as(
        "SELECT sweep, env, method, seeds, robustness, robustness_ci95, in_dist, in_dist_ci95,
                expert_robustness, vs_bc, vs_bc_t, vs_bc_significant, reached, reached_ci95,
                CASE WHEN code_version = code_version_max THEN code_version
                     ELSE code_version || '..' || code_version_max END AS code_version
         FROM summary WHERE ? IS NULL OR sweep = ? OR CAST(sweep_id AS TEXT) = ?
         ORDER BY sweep_id, env,
                  CASE method WHEN 'bc' THEN 0 WHEN 'vins' THEN 1 WHEN 'bmil' THEN 2
                              WHEN 'bmil-fwd' THEN 3 ELSE 4 END, method",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(pool)
    .await
}

/// One finished run of the store (the `run_results` view).
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StoreRun {
    pub sweep: String,
    pub sweep_id: i64,
    pub env: String,
    pub method: String,
    pub seed: i64,
    pub in_dist: f64,
    pub robustness: f64,
    pub expert_robustness: f64,
    pub reached: Option<f64>,
    pub code_version: String,
}

/// The finished runs of one sweep (by name or id) or of all, in sweep order.
pub async fn store_runs(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<StoreRun>, sqlx::Error> {
    sqlx::query_as(
        "SELECT sweep, sweep_id, env, method, seed, in_dist, robustness, expert_robustness,
                reached, code_version
         FROM run_results WHERE ? IS NULL OR sweep = ? OR CAST(sweep_id AS TEXT) = ?
         ORDER BY sweep_id, env, method, seed",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(pool)
    .await
}

/// A finished run's multi-goal evaluation (`[eval] goal_trials`): its success towards every
/// other free cell, and the env's default expert's on the same starts and goals.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StoreGoalRun {
    pub sweep: String,
    pub sweep_id: i64,
    pub env: String,
    pub method: String,
    pub seed: i64,
    pub goals: f64,
    pub expert_goals: f64,
}

/// The runs with a multi-goal evaluation, of one sweep (by name or id) or of all; read from
/// the runs' results themselves, so that a store of any age answers.
pub async fn store_goal_runs(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<StoreGoalRun>, sqlx::Error> {
    sqlx::query_as(
        "SELECT s.name AS sweep, j.sweep_id, j.env, j.method, j.seed,
                1.0 * json_extract(r.result_json, '$.goals.policy.success.rate') AS goals,
                1.0 * json_extract(r.result_json, '$.goals.expert.success.rate') AS expert_goals
         FROM runs r JOIN jobs j ON j.id = r.job_id JOIN sweeps s ON s.id = j.sweep_id
         WHERE json_valid(r.result_json)
           AND json_extract(r.result_json, '$.goals.policy.success.rate') IS NOT NULL
           AND json_extract(r.result_json, '$.goals.expert.success.rate') IS NOT NULL
           AND (? IS NULL OR s.name = ? OR CAST(j.sweep_id AS TEXT) = ?)
         ORDER BY j.sweep_id, j.env, j.method, j.seed",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(pool)
    .await
}

/// The multi-goal table, one per sweep: per env and method the success towards every other
/// free cell from S_0 (mean and t-interval over seeds), beside the env's default expert on
/// the same starts and goals.
pub fn render_goals(runs: &[StoreGoalRun], markdown: bool) -> String {
    let mut s = String::new();
    for (i, id) in distinct(runs.iter().map(|r| r.sweep_id))
        .into_iter()
        .enumerate()
    {
        let of_sweep: Vec<&StoreGoalRun> = runs.iter().filter(|r| r.sweep_id == id).collect();
        let mut keys = distinct(of_sweep.iter().map(|r| (r.env.as_str(), r.method.as_str())));
        keys.sort_by(|a, b| (a.0, method_rank(a.1), a.1).cmp(&(b.0, method_rank(b.1), b.1)));
        let pct = |v: Option<(f64, f64)>, n: usize| match v {
            Some((m, _)) if n < 2 => format!("{:.1}", 100.0 * m),
            Some((m, h)) => format!("{:.1} +- {:.1}", 100.0 * m, 100.0 * h),
            None => "-".into(),
        };
        let cells: Vec<Vec<String>> = keys
            .iter()
            .map(|&(env, method)| {
                let of: Vec<&&StoreGoalRun> = of_sweep
                    .iter()
                    .filter(|r| r.env == env && r.method == method)
                    .collect();
                let goals: Vec<f64> = of.iter().map(|r| r.goals).collect();
                let expert: Vec<f64> = of.iter().map(|r| r.expert_goals).collect();
                vec![
                    env.to_string(),
                    method.to_string(),
                    of.len().to_string(),
                    pct(funnel_eval::stats::mean_t95(&goals), of.len()),
                    pct(funnel_eval::stats::mean_t95(&expert), of.len()),
                ]
            })
            .collect();
        if i > 0 {
            s.push('\n');
        }
        let _ = writeln!(
            s,
            "sweep '{}': towards every other free cell (multi-goal)",
            of_sweep[0].sweep
        );
        if markdown {
            s.push('\n');
        }
        s.push_str(&table::grid(
            &["env", "method", "seeds", "goals %", "expert goals %"],
            &cells,
            2,
            markdown,
        ));
        if markdown {
            s.push('\n');
        }
    }
    let _ = writeln!(
        s,
        "(goals: S_0 trials towards the centre of every free cell but the start cell, success within `[eval] goal_radius`, first hit; mean +- t(0.975, n-1) s / sqrt(n) over seeds; expert: the env's default expert on the same starts and goals)"
    );
    s
}

/// The values of `items` in the order they first appear, each once.
fn distinct<T: PartialEq>(items: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut out = Vec::new();
    for x in items {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

/// The code versions of a table's runs, sorted, each once.
fn sorted_versions<'a>(versions: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let mut v: Vec<&str> = versions.into_iter().collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// One finished adversarial run of the store (the `grid_results` view).
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StoreGridRun {
    pub sweep: String,
    pub sweep_id: i64,
    pub study: String,
    pub method: String,
    pub seed: i64,
    pub grid_mean: f64,
    pub grid_min: f64,
    pub code_version: String,
}

/// Whether the store has the adversarial runs' tables (a store written before them has
/// none; reports read committed stores as they are, never migrating them).
pub async fn has_grid_runs(pool: &SqlitePool) -> Result<bool, sqlx::Error> {
    let n: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM sqlite_master WHERE type = 'view' AND name = 'grid_results'",
    )
    .fetch_one(pool)
    .await?;
    Ok(n > 0)
}

/// The finished adversarial runs of one sweep (by name or id) or of all, in sweep order
/// (none from a store that predates them).
pub async fn store_grid_runs(
    pool: &SqlitePool,
    sweep: Option<&str>,
) -> Result<Vec<StoreGridRun>, sqlx::Error> {
    if !has_grid_runs(pool).await? {
        return Ok(Vec::new());
    }
    sqlx::query_as(
        "SELECT sweep, sweep_id, study, method, seed, grid_mean, grid_min, code_version
         FROM grid_results WHERE ? IS NULL OR sweep = ? OR CAST(sweep_id AS TEXT) = ?
         ORDER BY sweep_id, study, method, seed",
    )
    .bind(sweep)
    .bind(sweep)
    .bind(sweep)
    .fetch_all(pool)
    .await
}

/// Where an adversarial method stands in a table: the slides' order (RIME, RIME+WSD, OMME,
/// GAIL-mixture, GAIL-single, BC).
fn grid_method_rank(method: &str) -> usize {
    match method.parse::<AdversarialMethod>() {
        Ok(AdversarialMethod::Rime) => 0,
        Ok(AdversarialMethod::RimeWsd) => 1,
        Ok(AdversarialMethod::Omme) => 2,
        Ok(AdversarialMethod::GailMixture) => 3,
        Ok(AdversarialMethod::GailSingle) => 4,
        Ok(AdversarialMethod::BcPooled) => 5,
        Err(_) => 6,
    }
}

/// The adversarial runs' report, one table per sweep: per study and method the grid mean and
/// min over seeds, beside the slides' numbers (`paper`: study -> method -> (mean, min)).
pub fn render_grid(runs: &[StoreGridRun], paper: &PaperNumbers, markdown: bool) -> String {
    if runs.is_empty() {
        return "no finished adversarial runs yet\n".into();
    }
    let mut s = String::new();
    for (i, id) in distinct(runs.iter().map(|r| r.sweep_id))
        .into_iter()
        .enumerate()
    {
        let mut of_sweep: Vec<&StoreGridRun> = runs.iter().filter(|r| r.sweep_id == id).collect();
        of_sweep.sort_by(|a, b| {
            (&a.study, grid_method_rank(&a.method), &a.method, a.seed).cmp(&(
                &b.study,
                grid_method_rank(&b.method),
                &b.method,
                b.seed,
            ))
        });
        let versions = sorted_versions(of_sweep.iter().map(|r| r.code_version.as_str()));
        let rows: Vec<GridRunRow> = of_sweep
            .iter()
            .map(|r| GridRunRow {
                study: r.study.clone(),
                method: r.method.clone(),
                seed: u64::try_from(r.seed).unwrap_or(0),
                grid_mean: r.grid_mean,
                grid_min: r.grid_min,
            })
            .collect();
        if i > 0 {
            s.push('\n');
        }
        let _ = writeln!(
            s,
            "sweep '{}' (code {}): return over the grid of dynamics",
            of_sweep[0].sweep,
            versions.join(", ")
        );
        if markdown {
            s.push('\n');
        }
        s.push_str(&table::render_grid_rows(
            &table::summarize_grid(&rows, paper),
            markdown,
        ));
        if markdown {
            s.push('\n');
        }
    }
    let _ = writeln!(s, "({})", table::GRID_FOOTNOTE);
    s
}

/// The order methods are listed in: BC first, then the baselines, then BMIL's rows.
/// Where a row stands in a table: BC, VINS, BMIL, BMIL-fwd, DAgger, DART, GC-BC, then anything else; a method's
/// variants share its rank and so follow it, by name.
fn method_rank(row: &str) -> usize {
    let rank = |method: Method| match method {
        Method::Bc => 0,
        Method::Vins => 1,
        Method::Bmil => 2,
        Method::BmilFwd => 3,
        Method::Dagger => 4,
        Method::Dart => 5,
        Method::Gcbc => 6,
    };
    match row.parse::<Row>() {
        Ok(r) => rank(r.method()),
        Err(_) => 7,
    }
}

/// The report, one table per sweep (text, or GitHub markdown as the README shows it), each
/// with the code versions of its runs; the statistics are [`table::summarize`]'s, as for
/// result files.
pub fn render(runs: &[StoreRun], paper: &PaperNumbers, markdown: bool) -> String {
    if runs.is_empty() {
        return "no finished runs yet\n".into();
    }
    let mut s = String::new();
    for (i, id) in distinct(runs.iter().map(|r| r.sweep_id))
        .into_iter()
        .enumerate()
    {
        let of_sweep: Vec<&StoreRun> = runs.iter().filter(|r| r.sweep_id == id).collect();
        let versions = sorted_versions(of_sweep.iter().map(|r| r.code_version.as_str()));
        let rows: Vec<RunRow> = of_sweep
            .iter()
            .map(|r| RunRow {
                env: r.env.clone(),
                method: r.method.clone(),
                seed: u64::try_from(r.seed).unwrap_or(0),
                in_distribution: r.in_dist,
                robustness: r.robustness,
                expert_robustness: r.expert_robustness,
                reached: r.reached,
            })
            .collect();
        let mut table_rows = table::summarize(&rows, paper);
        table_rows.sort_by(|a, b| {
            (&a.env, method_rank(&a.method), &a.method).cmp(&(
                &b.env,
                method_rank(&b.method),
                &b.method,
            ))
        });
        if i > 0 {
            s.push('\n');
        }
        let _ = writeln!(
            s,
            "sweep '{}' (code {})",
            of_sweep[0].sweep,
            versions.join(", ")
        );
        if markdown {
            s.push('\n');
            s.push_str(&table::render_rows_markdown(&table_rows));
            s.push('\n');
        } else {
            s.push_str(&table::render_rows(&table_rows));
        }
    }
    let _ = writeln!(
        s,
        "({}; paper: Park & Wong 2022, Tables 1-2, their envs and experts)",
        table::FOOTNOTE
    );
    s
}
