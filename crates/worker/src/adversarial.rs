//! One adversarial job: an adversarial method across its study's dynamics (RIME, GAIL, ...,
//! `bc-pooled`) trained into the job's directory (resumable), then its policy over the
//! config's grid of dynamics, written to `grid.{json,csv,png}` and `result.json`.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use funnel_adversarial::grid::{self, Grid};
use funnel_adversarial::run::{self, RunOptions};
use funnel_config::adversarial::{AdversarialConfig, AdversarialMethod};
use funnel_core::seed;
use funnel_eval::plot::{self, PlotError};
use funnel_rl::run::EvalSummary;
use serde::{Deserialize, Serialize};

use crate::job::{JobError, Progress, Resume};

/// What an adversarial job needs.
pub struct AdversarialSpec<'a> {
    pub config: &'a AdversarialConfig,
    /// The study's name (the config's file stem; the store's `jobs.env`).
    pub study: &'a str,
    pub seed: u64,
    pub configs_dir: &'a Path,
    /// Where `<env>` experts are found when the config names none.
    pub experts_dir: PathBuf,
    pub out_dir: &'a Path,
    /// What to do with a training state or a finished run already in `out_dir`: `Never`
    /// trains from the start; `Strict` continues it (another run's is an error);
    /// `IfIdentical` continues it when this very code left it for this config and seed, and
    /// trains over anything else.
    pub resume: Resume,
    /// Save the training state every this many updates,
    pub checkpoint_every: usize,
    /// and also at the first update this long after the last save (`None`: by count only).
    pub save_state_every: Option<std::time::Duration>,
}

/// Training summary in a result (the curve is in `train_log.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdversarialTrain {
    pub envs: Vec<String>,
    pub steps: u64,
    pub updates: usize,
    pub seconds: f64,
    /// Updates at which training continued from a saved state.
    pub resumed_at_updates: Vec<usize>,
    /// The policy's mean action on each sampled env, in `envs` order.
    pub eval: Vec<EvalSummary>,
    /// True when the run had finished before this call (only the grid was evaluated).
    pub already_done: bool,
}

/// Everything an adversarial job produces, as written to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdversarialResult {
    pub method: AdversarialMethod,
    pub study: String,
    pub seed: u64,
    pub config_hash: String,
    pub config_toml: String,
    pub code_version: String,
    /// The nominal env's config hash (the grid scales that env).
    pub env_config_hash: String,
    pub train: AdversarialTrain,
    pub grid: Grid,
    pub grid_seconds: f64,
    pub seconds: f64,
}

/// Why what a directory holds is not this job's to continue, or `None` when it is.
fn not_ours(
    code_version: Option<&str>,
    config_hash: Option<&str>,
    seed: Option<u64>,
    spec: &AdversarialSpec,
) -> Option<String> {
    let this = funnel_core::code_version();
    let hash = spec.config.hash();
    if code_version != Some(this) {
        return Some(format!(
            "left by code {}, this is {this}",
            code_version.unwrap_or("(unknown)")
        ));
    }
    if config_hash != Some(hash.as_str()) || seed != Some(spec.seed) {
        return Some(format!(
            "of config {} seed {}, this job is config {hash} seed {}",
            config_hash.unwrap_or("(none)"),
            seed.map_or("(none)".into(), |s| s.to_string()),
            spec.seed
        ));
    }
    None
}

/// Removes the run files in `dir` that this job may not continue (per `spec.resume`).
fn clear_foreign(spec: &AdversarialSpec) -> Result<(), JobError> {
    let dir = spec.out_dir;
    let (log, state) = (dir.join(run::LOG_FILE), dir.join(run::STATE_FILE));
    let why = match spec.resume {
        // `run::train` refuses another run's files itself
        Resume::Strict => return Ok(()),
        Resume::Never => (log.is_file() || state.is_file()).then(|| "--no-resume".to_string()),
        Resume::IfIdentical => {
            if log.is_file() {
                let saved: Option<run::TrainLog> = std::fs::read_to_string(&log)
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok());
                match saved {
                    Some(l) => not_ours(
                        Some(&l.code_version),
                        Some(&l.config_hash),
                        Some(l.seed),
                        spec,
                    ),
                    None => Some(format!("{} is unreadable", log.display())),
                }
            } else if state.is_file() {
                match funnel_models::checkpoint::metadata(&state) {
                    Ok(m) => not_ours(
                        m.get("code_version").map(String::as_str),
                        m.get("config_hash").map(String::as_str),
                        m.get("seed").and_then(|s| s.parse().ok()),
                        spec,
                    ),
                    Err(e) => Some(funnel_core::error_chain(&e)),
                }
            } else {
                None
            }
        }
    };
    if let Some(why) = why {
        tracing::warn!(dir = %dir.display(), reason = %why, "not continuing the run there: training from the start");
        for f in [run::LOG_FILE, run::STATE_FILE, run::POLICY_FILE] {
            let path = dir.join(f);
            match std::fs::remove_file(&path) {
                Err(source) if source.kind() != std::io::ErrorKind::NotFound => {
                    return Err(JobError::Write { path, source });
                }
                _ => {}
            }
        }
    }
    Ok(())
}

/// Runs one adversarial job: trains (or continues, or finds finished) the run in
/// `spec.out_dir`, evaluates its policy over the config's grid with the episode starts of
/// `derive(seed, "grid")` (the same for every method of a seed), and writes
/// `grid.{json,csv,png}` and `result.json` there.
pub fn run(spec: &AdversarialSpec, progress: &dyn Progress) -> Result<AdversarialResult, JobError> {
    let started = Instant::now();
    let cfg = spec.config;
    std::fs::create_dir_all(spec.out_dir).map_err(|source| JobError::Write {
        path: spec.out_dir.to_path_buf(),
        source,
    })?;
    clear_foreign(spec)?;
    let worlds = cfg
        .envs
        .iter()
        .map(|e| funnel_envs::load_world(e, spec.configs_dir))
        .collect::<Result<Vec<_>, _>>()?;
    let nominal = funnel_envs::load_world(&cfg.eval.env, spec.configs_dir)?;
    let opts = RunOptions {
        config: cfg.clone(),
        seed: spec.seed,
        out: spec.out_dir.to_path_buf(),
        checkpoint_every: spec.checkpoint_every.max(1),
        checkpoint_seconds: spec.save_state_every,
        experts_dir: spec.experts_dir.clone(),
    };
    let mut phase = false;
    let mut on_update = |p: &funnel_rl::run::Progress| {
        if !phase {
            progress.phase("train", p.num_updates as u64);
            phase = true;
        }
        progress.advance(1);
        ControlFlow::Continue(())
    };
    let outcome = run::train(worlds, &opts, &mut on_update)?;
    if phase {
        progress.done();
    }
    let log = outcome.log;
    let cells = grid::cells(&cfg.eval).len();
    progress.phase("grid", cells as u64);
    let t_grid = Instant::now();
    let grid = grid::evaluate(
        &spec.out_dir.join(run::POLICY_FILE),
        &cfg.eval,
        spec.configs_dir,
        seed::derive(spec.seed, "grid"),
        &|_, _| progress.advance(1),
    )?;
    progress.done();
    let grid_seconds = t_grid.elapsed().as_secs_f64();
    write_grid(
        spec.out_dir,
        cfg.method.as_str(),
        &cfg.envs,
        spec.seed,
        &grid,
    )?;
    let result = AdversarialResult {
        method: cfg.method,
        study: spec.study.to_string(),
        seed: spec.seed,
        config_hash: cfg.hash(),
        config_toml: cfg.to_toml(),
        code_version: funnel_core::code_version().to_string(),
        env_config_hash: nominal.spec().config_hash.clone(),
        train: AdversarialTrain {
            envs: log.envs,
            steps: log.steps,
            updates: log.updates,
            seconds: log.seconds,
            resumed_at_updates: log.resumed_at_updates,
            eval: log.eval,
            already_done: outcome.already_done,
        },
        grid,
        grid_seconds,
        seconds: started.elapsed().as_secs_f64(),
    };
    let path = spec.out_dir.join("result.json");
    let text = serde_json::to_string_pretty(&result).map_err(|source| JobError::Json {
        path: path.clone(),
        source,
    })?;
    funnel_core::fs::write_atomic(&path, (text + "\n").as_bytes())
        .map_err(|source| JobError::Write { path, source })?;
    Ok(result)
}

/// `grid.json`, `grid.csv` and `grid.png` of the grid of `method`'s policy (trained on
/// `trained_on` with `seed`) into `dir`.
pub fn write_grid(
    dir: &Path,
    method: &str,
    trained_on: &[String],
    seed: u64,
    grid: &Grid,
) -> Result<(), JobError> {
    let title = format!(
        "{method} on {} (trained on {}; seed {seed})",
        grid.env,
        trained_on.join(", ")
    );
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        funnel_core::fs::write_atomic(&path, bytes)
            .map_err(|source| JobError::Write { path, source })
    };
    let json = serde_json::to_string_pretty(grid).map_err(|source| JobError::Json {
        path: dir.join("grid.json"),
        source,
    })?;
    write("grid.json", json.as_bytes())?;
    write("grid.csv", grid.to_csv().as_bytes())?;
    plot_grid(&title, grid, &dir.join("grid.png")).map_err(|source| JobError::Plot {
        dir: dir.to_path_buf(),
        source,
    })
}

/// The grid's picture: return against the scale (a 1-D grid) or a heat map (a 2-D grid).
pub fn plot_grid(title: &str, grid: &Grid, path: &Path) -> Result<(), PlotError> {
    match grid.parameters.as_slice() {
        [p] => {
            let points: Vec<(f64, f64)> = grid
                .cells
                .iter()
                .map(|c| (c.scales[0].1, c.eval.return_mean))
                .collect();
            plot::scale_curves(
                title,
                &format!("{} scale", p.as_str()),
                "mean episode return",
                &[plot::Curve {
                    label: "mean action, per grid value",
                    points: &points,
                }],
                path,
            )
        }
        [p, q] => {
            // cells run over q fastest: the first scale of p with every scale of q, ...
            let mut xs: Vec<f64> = grid.cells.iter().map(|c| c.scales[0].1).collect();
            xs.dedup();
            let ys: Vec<f64> = grid.cells[..grid.cells.len() / xs.len().max(1)]
                .iter()
                .map(|c| c.scales[1].1)
                .collect();
            // values[j * xs + i] = the cell of xs[i], ys[j]
            let mut values = vec![f64::NAN; xs.len() * ys.len()];
            for (k, c) in grid.cells.iter().enumerate() {
                let (i, j) = (k / ys.len(), k % ys.len());
                values[j * xs.len() + i] = c.eval.return_mean;
            }
            plot::value_heatmap(
                title,
                &format!("{} scale", p.as_str()),
                &format!("{} scale", q.as_str()),
                &xs,
                &ys,
                &values,
                path,
            )
        }
        _ => Ok(()),
    }
}
