//! Picking a run's best policy: every snapshot a finished run left (`snapshots/`, one per
//! checkpoint) and its final policy, each run for some episodes of its mean action from starts
//! of a selection stream of their own; the best is written as an expert directory, its
//! recorded evaluation made on the run's usual episodes (`run::evaluate` with the run seed),
//! which the selection never saw.
//!
//! For the runs whose return peaks and then falls (PPO on Hopper at half gravity climbs to
//! about 3,500 and ends near 2,000): the policy as it was at its best, chosen honestly.

use std::path::{Path, PathBuf};

use funnel_core::seed;
use funnel_envs::World;
use serde::{Deserialize, Serialize};

use crate::RlError;
use crate::run::{self, EvalSummary, TrainLog};

/// How an expert was picked from its run (`train_log.json`'s `picked`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Picked {
    /// Env steps of the chosen policy (the run's `steps` for its final one).
    pub steps: u64,
    /// Selection episodes per candidate and the seed of their starts.
    pub episodes: usize,
    pub selection_seed: u64,
    /// Every candidate: (env steps, mean selection return).
    pub candidates: Vec<(u64, f64)>,
    /// The code that picked (the training's is the log's `code_version`).
    pub code_version: String,
}

/// The candidates of a finished run in `dir`: its snapshots and its final policy, by env
/// steps.
pub fn candidates(dir: &Path, log: &TrainLog) -> Result<Vec<(u64, PathBuf)>, RlError> {
    let snapshots = dir.join(run::SNAPSHOT_DIR);
    let mut out = Vec::new();
    if snapshots.is_dir() {
        let entries = std::fs::read_dir(&snapshots).map_err(|source| RlError::Io {
            path: snapshots.clone(),
            source,
        })?;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let steps = name
                .strip_prefix("policy-")
                .and_then(|s| s.strip_suffix(".safetensors"))
                .and_then(|s| s.parse::<u64>().ok());
            if let Some(steps) = steps.filter(|&s| s < log.steps) {
                out.push((steps, e.path()));
            }
        }
    }
    out.push((log.steps, dir.join(run::POLICY_FILE)));
    out.sort();
    Ok(out)
}

/// Reads the finished run in `dir` (its `train_log.json`).
pub fn finished(dir: &Path) -> Result<TrainLog, RlError> {
    let path = dir.join(run::LOG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| RlError::Io {
        path: path.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| RlError::Checkpoint {
        path,
        message: format!("not a finished run's log: {e}"),
    })
}

/// Picks the best policy of the finished run in `run_dir` on `world` (its env) by the mean
/// return of `episodes` mean-action episodes from `derive(run seed, "pick")`'s starts (ties:
/// the later policy), and writes it into `out` as `funnel rl train` would have: the policy,
/// `train_log.json` (the run's, its `eval` made again for the chosen policy on the run's own
/// evaluation episodes, and `picked`), `curve.csv` / `curve.png`. `progress` is told each
/// candidate done (of all).
pub fn pick(
    world: &dyn World,
    run_dir: &Path,
    out: &Path,
    episodes: usize,
    progress: &dyn Fn(usize, usize),
) -> Result<TrainLog, RlError> {
    if episodes == 0 {
        return Err(RlError::Config(
            "picking needs at least one episode per candidate".into(),
        ));
    }
    let log = finished(run_dir)?;
    if log.env != world.spec().id {
        return Err(RlError::Config(format!(
            "{} is a run on '{}', not on '{}'",
            run_dir.display(),
            log.env,
            world.spec().id
        )));
    }
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same(run_dir, out) {
        return Err(RlError::Config(
            "the picked expert goes to another directory than its run".into(),
        ));
    }
    let all = candidates(run_dir, &log)?;
    let selection_seed = seed::derive(log.seed, "pick");
    let mut scored = Vec::with_capacity(all.len());
    for (i, (steps, path)) in all.iter().enumerate() {
        let mut policy = crate::policy::load(path)?;
        policy.check_env(world.spec(), path)?;
        let e = run::evaluate(world, &mut policy, episodes, selection_seed)?;
        scored.push((*steps, e.return_mean));
        progress(i + 1, all.len());
    }
    let best = scored
        .iter()
        .enumerate()
        .fold(0, |b, (i, s)| if s.1 >= scored[b].1 { i } else { b });
    let chosen = &all[best].1;
    std::fs::create_dir_all(out).map_err(|source| RlError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let copy = |from: &Path, name: &str| -> Result<(), RlError> {
        let to = out.join(name);
        let io = |source| RlError::Io {
            path: to.clone(),
            source,
        };
        let bytes = std::fs::read(from).map_err(io)?;
        funnel_core::fs::write_atomic(&to, &bytes).map_err(io)
    };
    copy(chosen, run::POLICY_FILE)?;
    for name in [run::CURVE_FILE, "curve.png"] {
        let from = run_dir.join(name);
        if from.is_file() {
            copy(&from, name)?;
        }
    }
    let mut policy = crate::policy::load(&out.join(run::POLICY_FILE))?;
    let eval: EvalSummary = run::evaluate(world, &mut policy, log.eval.episodes, log.seed)?;
    let picked = TrainLog {
        eval,
        picked: Some(Picked {
            steps: all[best].0,
            episodes,
            selection_seed,
            candidates: scored,
            code_version: funnel_core::code_version().to_string(),
        }),
        ..log
    };
    let path = out.join(run::LOG_FILE);
    let text = serde_json::to_string_pretty(&picked).unwrap_or_default();
    funnel_core::fs::write_atomic(&path, text.as_bytes())
        .map_err(|source| RlError::Io { path, source })?;
    Ok(picked)
}
