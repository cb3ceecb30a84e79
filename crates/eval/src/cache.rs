//! Evaluation work shared by the runs of one (env, seed), cached on disk:
//!
//! * start states ([`starts_cached`]): every run of a seed evaluates on the same starts (the
//!   paired comparison); drawing a Fetch S_R start settles the arm for 200 MuJoCo steps, a
//!   sixth of its episode's cost. Stored as raw f64 (bit-exact).
//! * expert reports ([`evaluate_cached`]): a deterministic expert on the same starts gives the
//!   same report. On Fetch (11,000 episodes) that is half of a run's evaluation time.
//!
//! The keys cover what the entry depends on: env id and config hash, actor name, eval seed,
//! trial counts, the code version and the running executable's size and modification time (so
//! a rebuilt binary never reuses an entry, whatever `git describe` says; the MJCF assets and
//! MuJoCo are pinned by setup's manifest). A file that cannot be read or parsed is recomputed.
//! A cached report keeps the `seconds` of the evaluation that produced it.

use std::path::{Path, PathBuf};

use funnel_envs::{Actor, StartState, World};
use serde::{Deserialize, Serialize};

use crate::report::{EvalReport, TrialPoint};
use crate::robustness::{EvalConfig, EvalError, all_starts, evaluate_on};

#[derive(Serialize, Deserialize)]
struct Entry {
    report: EvalReport,
    /// `[x, y, success]` per S_R trial (the report's points are not part of its JSON).
    points: Vec<(f64, f64, bool)>,
}

/// The cache file of one evaluation (`actor` = `starts` for its start states).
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

/// Magic first bytes of a start-state file (then count, nq, nv as u64 and the f64 values, all
/// little-endian).
const STARTS_MAGIC: &[u8; 16] = b"funnel-starts-v1";

/// The starts of `cfg` ([`all_starts`]), read from `dir` when an earlier run drew them.
/// Returns the starts and whether they came from the cache.
pub fn starts_cached(
    world: &dyn World,
    cfg: &EvalConfig,
    dir: &Path,
) -> Result<(Vec<StartState>, bool), EvalError> {
    let path = cache_path(dir, world, "starts", cfg).with_extension("bin");
    if let Some(starts) = std::fs::read(&path).ok().and_then(|b| decode_starts(&b)) {
        return Ok((starts, true));
    }
    let starts = all_starts(world, cfg);
    funnel_core::fs::write_atomic(&path, &encode_starts(&starts)).map_err(|e| {
        EvalError::Cache {
            path: path.clone(),
            message: e.to_string(),
        }
    })?;
    Ok((starts, false))
}

fn encode_starts(starts: &[StartState]) -> Vec<u8> {
    let (nq, nv) = starts
        .first()
        .map_or((0, 0), |s| (s.qpos.len(), s.qvel.len()));
    let mut out = Vec::with_capacity(40 + starts.len() * (nq + nv) * 8);
    out.extend_from_slice(STARTS_MAGIC);
    for n in [starts.len(), nq, nv] {
        out.extend_from_slice(&(n as u64).to_le_bytes());
    }
    for s in starts {
        for x in s.qpos.iter().chain(&s.qvel) {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    out
}

/// `None` unless `bytes` is exactly a start file as [`encode_starts`] writes it.
fn decode_starts(bytes: &[u8]) -> Option<Vec<StartState>> {
    let rest = bytes.strip_prefix(STARTS_MAGIC.as_slice())?;
    let word = |i: usize| -> Option<usize> {
        let b: [u8; 8] = rest.get(i * 8..i * 8 + 8)?.try_into().ok()?;
        usize::try_from(u64::from_le_bytes(b)).ok()
    };
    let (count, nq, nv) = (word(0)?, word(1)?, word(2)?);
    if nq + nv == 0 {
        return None;
    }
    let values = rest.get(24..)?;
    if values.len() != count.checked_mul(nq.checked_add(nv)?)?.checked_mul(8)? {
        return None;
    }
    let floats: Vec<f64> = values
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect();
    Some(
        floats
            .chunks_exact(nq + nv)
            .take(count)
            .map(|s| StartState {
                qpos: s[..nq].to_vec(),
                qvel: s[nq..].to_vec(),
            })
            .collect(),
    )
}

/// [`evaluate_on`] for a deterministic actor (an expert), reusing a report cached in `dir`.
/// `starts` are the starts of `cfg` as [`starts_cached`] (or [`all_starts`]) gives them: the
/// entry's key is `cfg`, not the start states. Returns the report and whether it came from the
/// cache.
pub fn evaluate_cached(
    world: &dyn World,
    actor: &mut dyn Actor,
    cfg: &EvalConfig,
    starts: &[StartState],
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
    let report = evaluate_on(world, actor, cfg, starts, progress)?;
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
