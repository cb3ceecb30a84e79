//! The multi-goal evaluation of goal-conditioned actors (GC-BC, the planner): the goal moved
//! to the centre of every free cell of a maze but the start cell, the actor told each goal
//! ([`Actor::retarget`]), and trials from S_0 towards it; success = within `radius` of the
//! goal point (first hit), with the env's horizon.
//!
//! Goal `k` (in the maze's row-major order of free cells) trial `i` starts from
//! `derive_indexed(derive_indexed(seed, "goal", k), "trial", i)`: two actors evaluated with
//! the same seed face the same starts and goals (the planner's report is the bound the
//! policy's is paired with).

use std::fmt::Write as _;
use std::time::Instant;

use funnel_core::seed;
use funnel_envs::rollout::{RolloutOptions, run_episodes};
use funnel_envs::{Actor, World};
use serde::{Deserialize, Serialize};

use crate::report::{Counts, GroupCounts};
use crate::robustness::EvalError;

/// How much to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalEvalConfig {
    /// The seed of the start states (use `derive(run_seed, "eval-goals")` for a run).
    pub seed: u64,
    /// Trials per goal cell.
    pub trials_per_goal: usize,
    /// Success within this distance of the goal point (the reference's goals: 0.6).
    pub radius: f64,
}

/// What a multi-goal evaluation found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalReport {
    pub env: String,
    pub config_hash: String,
    pub actor: String,
    pub eval_seed: u64,
    pub code_version: String,
    pub horizon: usize,
    pub radius: f64,
    pub trials_per_goal: usize,
    /// Every goal's trials pooled (equal trials per goal: the mean of the goals' rates).
    pub success: Counts,
    /// Per goal cell (`label` r<row>c<col>).
    pub goals: Vec<GroupCounts>,
    pub episodes: u64,
    pub env_steps: u64,
    pub seconds: f64,
}

/// The goal cells of `world`'s multi-goal evaluation, in the order goal `k` is seeded: every
/// free cell of its maze but the start cell (row-major). An error when `world` is not a maze
/// or has no cell besides the start.
pub fn goal_cells(world: &dyn World) -> Result<Vec<(usize, usize)>, EvalError> {
    let no_goals = || EvalError::NoGoals {
        env: world.spec().id.clone(),
    };
    let maze = &world.maze_task().ok_or_else(no_goals)?.maze;
    let cells: Vec<(usize, usize)> = maze
        .free_cells()
        .into_iter()
        .filter(|&c| c != maze.start_cell())
        .collect();
    if cells.is_empty() {
        return Err(no_goals());
    }
    Ok(cells)
}

/// Evaluates `actor` towards every goal cell of `world` (see the module docs); afterwards the
/// actor is told `world`'s own goal again.
pub fn evaluate_goals(
    world: &dyn World,
    actor: &mut dyn Actor,
    cfg: &GoalEvalConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<GoalReport, EvalError> {
    if cfg.trials_per_goal == 0 {
        return Err(EvalError::NoTrials {
            what: "trials_per_goal",
        });
    }
    let started = Instant::now();
    let spec = world.spec();
    let no_goals = || EvalError::NoGoals {
        env: spec.id.clone(),
    };
    let cells = goal_cells(world)?;
    let (mut goals, mut episodes, mut env_steps) = (Vec::new(), 0u64, 0u64);
    for (k, &cell) in cells.iter().enumerate() {
        let there = world.with_goal_at(cell, cfg.radius).ok_or_else(no_goals)?;
        let goal = there.task_goal().ok_or_else(no_goals)?;
        if !actor.retarget(&goal) {
            return Err(EvalError::NotGoalConditioned {
                actor: actor.name().to_string(),
            });
        }
        let goal_seed = seed::derive_indexed(cfg.seed, "goal", k as u64);
        let starts: Vec<_> = (0..cfg.trials_per_goal)
            .map(|i| {
                there.sample_train_start(&mut seed::rng(seed::derive_indexed(
                    goal_seed, "trial", i as u64,
                )))
            })
            .collect();
        let results = run_episodes(
            there.as_ref(),
            actor,
            &starts,
            RolloutOptions::default(),
            progress,
        )?;
        episodes += results.len() as u64;
        env_steps += results.iter().map(|r| r.steps as u64).sum::<u64>();
        goals.push(GroupCounts {
            label: format!("r{}c{}", cell.0, cell.1),
            cell: Some(cell),
            counts: Counts::new(
                results.iter().filter(|r| r.success).count() as u64,
                results.len() as u64,
            ),
        });
    }
    if let Some(own) = world.task_goal() {
        actor.retarget(&own);
    }
    let successes = goals.iter().map(|g| g.counts.successes).sum();
    let trials = goals.iter().map(|g| g.counts.trials).sum();
    Ok(GoalReport {
        env: spec.id.clone(),
        config_hash: spec.config_hash.clone(),
        actor: actor.name().to_string(),
        eval_seed: cfg.seed,
        code_version: funnel_core::code_version().to_string(),
        horizon: spec.horizon,
        radius: cfg.radius,
        trials_per_goal: cfg.trials_per_goal,
        success: Counts::new(successes, trials),
        goals,
        episodes,
        env_steps,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Reports of several actors on the same goals and starts, side by side: the pooled success,
/// then every goal cell's.
pub fn goals_table(reports: &[&GoalReport]) -> String {
    let mut s = String::new();
    let Some(first) = reports.first() else {
        return s;
    };
    let _ = writeln!(
        s,
        "env {}  {} goal cells x {} trials from S_0, success within {} of the goal (eval seed {})",
        first.env,
        first.goals.len(),
        first.trials_per_goal,
        first.radius,
        first.eval_seed
    );
    let _ = write!(s, "  {:<10}", "goal");
    for r in reports {
        let _ = write!(s, " {:>26}", r.actor);
    }
    let _ = writeln!(s);
    let _ = write!(s, "  {:<10}", "all");
    for r in reports {
        let _ = write!(s, " {:>26}", r.success.display());
    }
    let _ = writeln!(s);
    for (k, g) in first.goals.iter().enumerate() {
        let _ = write!(s, "  {:<10}", g.label);
        for r in reports {
            let c = r.goals.get(k).map(|g| &g.counts);
            let _ = write!(
                s,
                " {:>26}",
                c.map_or_else(String::new, |c| format!("{}/{}", c.successes, c.trials))
            );
        }
        let _ = writeln!(s);
    }
    s
}
