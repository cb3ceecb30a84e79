//! Robustness evaluation exactly as evaluation.md describes.
//!
//! Start states depend only on the eval seed, the group and the trial index:
//! S_0 trial `i` draws from `derive_indexed(seed, "s0", i)`, S_R group `g` trial `i` from
//! `derive_indexed(derive_indexed(seed, "sr", g), "trial", i)`. Two actors evaluated with the
//! same seed therefore face the SAME starts (paired comparison), whatever they do.

use std::time::Instant;

use funnel_core::seed;
use funnel_envs::rollout::{RolloutError, RolloutOptions, run_episodes};
use funnel_envs::{Actor, StartState, World};

use crate::report::{Counts, EvalReport, GroupCounts, Reached, TrialPoint};

/// How much to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalConfig {
    /// The seed of the start states (use `derive(run_seed, "eval")` for a run).
    pub seed: u64,
    /// Trials per S_R group (per maze cell); 100 for mazes.
    pub trials_per_group: usize,
    /// Trials from S_0; 100 for mazes.
    pub in_distribution_trials: usize,
    /// Episodes simulated at once.
    pub chunk: usize,
}

impl EvalConfig {
    /// The maze defaults of evaluation.md: 100 trials per cell and 100 from S_0.
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            trials_per_group: 100,
            in_distribution_trials: 100,
            chunk: 4096,
        }
    }
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("evaluation needs at least one trial (got {what} = 0)")]
    NoTrials { what: &'static str },
    #[error("evaluation needs {expected} start states for its trial counts, got {found}")]
    StartCount { expected: usize, found: usize },
    #[error(transparent)]
    Rollout(#[from] RolloutError),
    #[error(
        "env '{env}' has no goals to move: the multi-goal evaluation is for mazes (their free cells)"
    )]
    NoGoals { env: String },
    #[error(
        "actor '{actor}' cannot be told a goal: the multi-goal evaluation is for goal-conditioned policies (gcbc) and the planner"
    )]
    NotGoalConditioned { actor: String },
    #[error("cannot write the evaluation cache {path}: {message}")]
    Cache {
        path: std::path::PathBuf,
        message: String,
    },
}

/// The S_0 starts of an evaluation.
pub fn train_starts(world: &dyn World, cfg: &EvalConfig) -> Vec<StartState> {
    (0..cfg.in_distribution_trials)
        .map(|i| {
            world.sample_train_start(&mut seed::rng(seed::derive_indexed(
                cfg.seed, "s0", i as u64,
            )))
        })
        .collect()
}

/// The S_R starts of group `group`.
pub fn robust_starts(world: &dyn World, cfg: &EvalConfig, group: usize) -> Vec<StartState> {
    let group_seed = seed::derive_indexed(cfg.seed, "sr", group as u64);
    (0..cfg.trials_per_group)
        .map(|i| {
            world.sample_robust_start(
                group,
                &mut seed::rng(seed::derive_indexed(group_seed, "trial", i as u64)),
            )
        })
        .collect()
}

/// Every start of an evaluation, in the order [`evaluate_on`] expects: the S_0 trials, then
/// each S_R group's.
pub fn all_starts(world: &dyn World, cfg: &EvalConfig) -> Vec<StartState> {
    let mut starts = train_starts(world, cfg);
    for g in 0..world.robust_groups().len() {
        starts.extend(robust_starts(world, cfg, g));
    }
    starts
}

/// Evaluates `actor`: in-distribution success over S_0 and robustness over S_R.
/// `progress(n)` is told whenever `n` more episodes have finished.
pub fn evaluate(
    world: &dyn World,
    actor: &mut dyn Actor,
    cfg: &EvalConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<EvalReport, EvalError> {
    check(cfg)?;
    let starts = all_starts(world, cfg);
    evaluate_on(world, actor, cfg, &starts, progress)
}

fn check(cfg: &EvalConfig) -> Result<(), EvalError> {
    if cfg.trials_per_group == 0 {
        return Err(EvalError::NoTrials {
            what: "trials_per_group",
        });
    }
    if cfg.in_distribution_trials == 0 {
        return Err(EvalError::NoTrials {
            what: "in_distribution_trials",
        });
    }
    Ok(())
}

/// [`evaluate`] on the starts [`all_starts`] drew for `cfg` (e.g. read back from
/// [`crate::cache::starts_cached`]): the same report.
pub fn evaluate_on(
    world: &dyn World,
    actor: &mut dyn Actor,
    cfg: &EvalConfig,
    starts: &[StartState],
    progress: &(dyn Fn(usize) + Sync),
) -> Result<EvalReport, EvalError> {
    check(cfg)?;
    let started = Instant::now();
    let groups = world.robust_groups();
    let expected = cfg.in_distribution_trials + cfg.trials_per_group * groups.len();
    if starts.len() != expected {
        return Err(EvalError::StartCount {
            expected,
            found: starts.len(),
        });
    }
    // the env's own success rule: no stopping at a first success on Fetch
    let opts = RolloutOptions {
        chunk: cfg.chunk,
        ..Default::default()
    };
    let results = run_episodes(world, actor, starts, opts, progress)?;
    let successes = |rs: &[funnel_envs::EpisodeResult]| counts(rs, |r| r.success);
    let n0 = cfg.in_distribution_trials;
    let in_distribution = successes(&results[..n0]);
    let per_group: Vec<GroupCounts> = groups
        .iter()
        .enumerate()
        .map(|(g, info)| {
            let rs = &results[n0 + g * cfg.trials_per_group..n0 + (g + 1) * cfg.trials_per_group];
            GroupCounts {
                label: info.label.clone(),
                cell: info.cell,
                counts: successes(rs),
            }
        })
        .collect();
    let pooled_s: u64 = per_group.iter().map(|g| g.counts.successes).sum();
    let pooled_n: u64 = per_group.iter().map(|g| g.counts.trials).sum();
    let mut robustness = Counts::new(pooled_s, pooled_n);
    // The definition: the unweighted mean over groups (equal to the pooled rate here).
    robustness.rate =
        per_group.iter().map(|g| g.counts.rate).sum::<f64>() / per_group.len().max(1) as f64;
    let points = match starts.get(n0).and_then(|s| world.start_point(s)) {
        Some(_) => starts[n0..]
            .iter()
            .zip(&results[n0..])
            .filter_map(|(s, r)| {
                world.start_point(s).map(|xy| TrialPoint {
                    xy,
                    success: r.success,
                })
            })
            .collect(),
        None => Vec::new(),
    };
    let spec = world.spec();
    let reached = (spec.success_rule == funnel_envs::SuccessRule::FinalStep).then(|| {
        let reached = |rs: &[funnel_envs::EpisodeResult]| counts(rs, |r| r.reached);
        Reached {
            in_distribution: reached(&results[..n0]),
            robustness: reached(&results[n0..]),
        }
    });
    Ok(EvalReport {
        env: spec.id.clone(),
        config_hash: spec.config_hash.clone(),
        actor: actor.name().to_string(),
        eval_seed: cfg.seed,
        code_version: funnel_core::code_version().to_string(),
        horizon: spec.horizon,
        in_distribution,
        robustness,
        groups: per_group,
        reached,
        episodes: results.len() as u64,
        env_steps: results.iter().map(|r| r.steps as u64).sum(),
        seconds: started.elapsed().as_secs_f64(),
        points,
    })
}

/// The episodes of `results` for which `hit` holds, out of all of them.
fn counts(
    results: &[funnel_envs::EpisodeResult],
    hit: impl Fn(&funnel_envs::EpisodeResult) -> bool,
) -> Counts {
    Counts::new(
        results.iter().filter(|r| hit(r)).count() as u64,
        results.len() as u64,
    )
}
