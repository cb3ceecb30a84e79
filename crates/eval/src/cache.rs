//! Expert evaluations, cached on disk: a deterministic expert evaluated on the same starts gives
//! the same report, and every run of a (env, seed) pair evaluates the expert on the same starts
//! (the paired comparison). On Fetch (11,000 episodes) that is half of a run's evaluation time.
//!
//! The key covers what the report depends on: env id and config hash, actor name, eval seed,
//! trial counts, the code version and the running executable's size and modification time (so
//! a rebuilt binary never reuses a report, whatever `git describe` says; the MJCF assets and
//! MuJoCo are pinned by setup's manifest). A file that cannot be read or parsed is recomputed.
//! A cached report keeps the `seconds` of the evaluation that produced it.

use std::path::{Path, PathBuf};

use funnel_envs::{Actor, World};
use serde::{Deserialize, Serialize};

use crate::report::{EvalReport, TrialPoint};
use crate::robustness::{EvalConfig, EvalError, evaluate};

#[derive(Serialize, Deserialize)]
struct Entry {
    report: EvalReport,
    /// `[x, y, success]` per S_R trial (the report's points are not part of its JSON).
    points: Vec<(f64, f64, bool)>,
}

/// The cache file of one evaluation.
pub fn cache_path(dir: &Path, world: &dyn World, actor: &str, cfg: &EvalConfig) -> PathBuf {
    let spec = world.spec();
    let key = format!(
        "{}|{}|{actor}|{}|{}|{}|{}|{}",
        spec.id,
        spec.config_hash,
        cfg.seed,
        cfg.trials_per_group,
        cfg.in_distribution_trials,
        funnel_core::code_version(),
        executable_stamp()
    );
    dir.join(format!(
        "{}-{actor}-{}.json",
        spec.id,
        funnel_core::hash::short_hash(key.as_bytes())
    ))
}

/// Size and modification time of the running executable (`unknown` if unreadable).
fn executable_stamp() -> String {
    std::env::current_exe()
        .and_then(std::fs::metadata)
        .ok()
        .and_then(|m| {
            let t = m
                .modified()
                .ok()?
                .duration_since(std::time::UNIX_EPOCH)
                .ok()?;
            Some(format!("{}-{}", m.len(), t.as_nanos()))
        })
        .unwrap_or_else(|| "unknown".into())
}

/// [`evaluate`] for a deterministic actor (an expert), reusing a report cached in `dir`.
/// Returns the report and whether it came from the cache.
pub fn evaluate_cached(
    world: &dyn World,
    actor: &mut dyn Actor,
    cfg: &EvalConfig,
    dir: &Path,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(EvalReport, bool), EvalError> {
    let path = cache_path(dir, world, actor.name(), cfg);
    if let Some(entry) = std::fs::read(&path)
        .ok()
        .and_then(|b| serde_json::from_slice::<Entry>(&b).ok())
    {
        let mut report = entry.report;
        report.points = entry
            .points
            .into_iter()
            .map(|(x, y, success)| TrialPoint {
                xy: [x, y],
                success,
            })
            .collect();
        progress(report.episodes as usize);
        return Ok((report, true));
    }
    let report = evaluate(world, actor, cfg, progress)?;
    let entry = Entry {
        report: report.clone(),
        points: report
            .points
            .iter()
            .map(|p| (p.xy[0], p.xy[1], p.success))
            .collect(),
    };
    let bytes = serde_json::to_vec(&entry).map_err(|e| EvalError::Cache {
        path: path.clone(),
        message: e.to_string(),
    })?;
    funnel_core::fs::write_atomic(&path, &bytes).map_err(|e| EvalError::Cache {
        path: path.clone(),
        message: e.to_string(),
    })?;
    Ok((report, false))
}
