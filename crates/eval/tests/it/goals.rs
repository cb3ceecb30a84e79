//! The multi-goal evaluation: goals move to every free cell, the planner follows them, starts
//! and goals are paired across actors, actors that cannot be told a goal are refused.

use std::sync::Arc;

use funnel_envs::{ActError, Actor, Batch, World};
use funnel_eval::robustness::EvalError;
use funnel_eval::{GoalEvalConfig, evaluate_goals};
use funnel_experts::make_expert;

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

fn cfg(trials: usize) -> GoalEvalConfig {
    GoalEvalConfig {
        seed: 11,
        trials_per_goal: trials,
        radius: 0.6,
    }
}

/// A world with its goal moved succeeds at the new point only, and says so in `task_goal`.
#[test]
fn a_moved_goal_is_the_centre_of_its_cell() {
    let w = world("point-umaze");
    let task = w.maze_task().expect("maze");
    let (r, c) = task.maze.start_cell();
    let there = w.with_goal_at((r, c + 1), 0.6).expect("a free cell");
    let centre = task.maze.cell_center(r, c + 1);
    let goal = there.task_goal().expect("goal");
    assert_eq!(goal.indices, vec![0, 1]);
    assert_eq!(goal.value, vec![centre[0] as f32, centre[1] as f32]);
    let moved = there.maze_task().expect("maze").goal.clone();
    assert!(moved.contains([centre[0] + 0.5, centre[1]]));
    assert!(!moved.contains([centre[0] + 0.7, centre[1]]));
    assert!(
        w.with_goal_at((0, 0), 0.6).is_none(),
        "a wall cell is no goal"
    );
    assert!(
        w.with_goal_at((r, c + 1), 0.0).is_none(),
        "a goal needs a radius"
    );
    // the env's own goal is untouched
    assert_eq!(w.task_goal(), world("point-umaze").task_goal());
}

/// The planner, told each goal, reaches nearly all of them; the same seed gives the same
/// report; the actor is given its own goal back afterwards.
#[test]
fn the_planner_reaches_every_goal_cell_it_is_told() {
    let w = world("point-umaze");
    let mut planner = make_expert(&w, "expert").expect("planner");
    let report = evaluate_goals(w.as_ref(), planner.as_mut(), &cfg(3), &|_| {}).expect("eval");
    let free = w.maze_task().expect("maze").maze.free_cells().len();
    assert_eq!(
        report.goals.len(),
        free - 1,
        "every free cell but the start"
    );
    assert_eq!(report.success.trials, 3 * (free as u64 - 1));
    assert!(
        report.success.rate >= 0.95,
        "{}",
        funnel_eval::goals_table(&[&report])
    );
    let again = evaluate_goals(w.as_ref(), planner.as_mut(), &cfg(3), &|_| {}).expect("again");
    assert_eq!(again.goals, report.goals);
    assert_eq!(again.env_steps, report.env_steps);
    // back on the env's own goal, it solves the env's task as before
    let own = funnel_eval::evaluate(
        w.as_ref(),
        planner.as_mut(),
        &funnel_eval::EvalConfig {
            trials_per_group: 1,
            in_distribution_trials: 5,
            ..funnel_eval::EvalConfig::new(3)
        },
        &|_| {},
    )
    .expect("own task");
    assert_eq!(own.in_distribution.successes, 5);
}

/// An actor that acts for one task only, and an env without goal cells, are refused by name.
#[test]
fn what_cannot_be_told_a_goal_is_refused() {
    struct Still;
    impl Actor for Still {
        fn name(&self) -> &str {
            "still"
        }
        fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
            Ok(Batch::zeros(obs.rows, 2))
        }
    }
    let e = evaluate_goals(world("point-umaze").as_ref(), &mut Still, &cfg(1), &|_| {})
        .expect_err("no goal-conditioned actor");
    assert!(matches!(e, EvalError::NotGoalConditioned { .. }), "{e}");
    assert!(e.to_string().contains("still"), "{e}");
    let e = evaluate_goals(world("hopper").as_ref(), &mut Still, &cfg(1), &|_| {})
        .expect_err("no maze");
    assert!(e.to_string().contains("hopper"), "{e}");
}
