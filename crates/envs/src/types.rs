//! The interfaces between worlds, episodes and agents.

use std::sync::Arc;

use funnel_core::seed::Rng;

use crate::maze::MazeTask;

/// When an episode counts as a success.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SuccessRule {
    /// Success as soon as the goal is reached at any step `t <= horizon` (including the start
    /// state); the episode ends there.
    FirstHit,
    /// Success only if the goal holds at the last step of the horizon.
    FinalStep,
}

/// Static facts about an env.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// The env id (the stem of its config file), e.g. `point-umaze`.
    pub id: String,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension; every action component lives in [-1, 1].
    pub act_dim: usize,
    /// Maximum number of steps of an episode.
    pub horizon: usize,
    /// How success is judged.
    pub success_rule: SuccessRule,
    /// One short name per observation component, in order.
    pub obs_labels: Vec<String>,
    /// Content hash of the config file the env was built from.
    pub config_hash: String,
}

/// The physical state an episode starts from (MuJoCo `qpos`/`qvel`).
#[derive(Debug, Clone, PartialEq)]
pub struct StartState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

impl StartState {
    /// Resets `data` (`mj_resetData`), puts it into this state and runs `mj_forward`.
    ///
    /// # Panics
    /// If the lengths differ from the model's `nq`/`nv` (a start from another world).
    pub fn load_into(
        &self,
        data: &mut mujoco_rs::prelude::MjData<std::sync::Arc<mujoco_rs::prelude::MjModel>>,
    ) {
        data.reset();
        data.qpos_mut().copy_from_slice(&self.qpos);
        data.qvel_mut().copy_from_slice(&self.qvel);
        data.forward();
    }
}

/// One action component as envs apply it: clipped to [-1, 1], non-finite values as 0.
pub(crate) fn clip_action(a: f32) -> f64 {
    if a.is_finite() {
        f64::from(a.clamp(-1.0, 1.0))
    } else {
        0.0
    }
}

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// The env's own reward for the step (locomotion: gymnasium v5's; point mazes: 1 on
    /// reaching the goal, else 0; Fetch: gymnasium-robotics' sparse 0 at the goal, else -1).
    /// Tasks that shape it differently wrap the env (`funnel-rl`).
    pub reward: f64,
    /// Whether the state after the step is in the goal.
    pub success: bool,
    /// Whether the episode ended inside the task (a first-hit goal, a fall): the value of the
    /// state after it is 0. Not set when only the horizon ran out.
    pub terminated: bool,
    /// Whether the episode is over: `terminated`, or the horizon reached (truncated).
    pub done: bool,
}

impl Step {
    /// The horizon ran out without the task ending (the value of `obs` is not 0).
    pub fn truncated(&self) -> bool {
        self.done && !self.terminated
    }
}

/// A group of S_R starts that is reported on its own (a maze cell, or all Fetch starts).
#[derive(Debug, Clone, PartialEq)]
pub struct StartGroup {
    /// Human label, e.g. `r3c5`.
    pub label: String,
    /// Grid cell `(row, col)` for maze worlds.
    pub cell: Option<(usize, usize)>,
}

/// How many trials an evaluation runs by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalTrials {
    /// Per S_R group.
    pub per_group: usize,
    /// From S_0.
    pub in_distribution: usize,
}

/// A labelled point of a world, for plots.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    pub label: String,
    pub xy: [f64; 2],
}

/// The goal of a goal-reaching task as the observation shows it: the components that reach it
/// (by index into the observation, with their labels) and the values they reach it at.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskGoal {
    pub indices: Vec<usize>,
    pub labels: Vec<String>,
    pub value: Vec<f32>,
}

/// Shared, immutable part of an environment: compiled model, start distributions, goal.
pub trait World: Send + Sync {
    fn spec(&self) -> &EnvSpec;

    /// A fresh episode instance (own simulation data, shared model).
    fn make_env(&self) -> Box<dyn Env>;

    /// One draw from the training start distribution S_0.
    fn sample_train_start(&self, rng: &mut Rng) -> StartState;

    /// The groups S_R is split into for reporting (cells for mazes).
    fn robust_groups(&self) -> &[StartGroup];

    /// One draw from the part of S_R that belongs to `group`.
    ///
    /// # Panics
    /// If `group >= self.robust_groups().len()`.
    fn sample_robust_start(&self, group: usize, rng: &mut Rng) -> StartState;

    /// Per-dimension lower and upper bounds of observations (learned models clamp their
    /// predicted states to them). Unbounded components use +-f32::MAX.
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>);

    /// The evaluation protocol's trial counts for this world (evaluation.md): 100 per maze cell
    /// and 100 from S_0 by default.
    fn eval_trials(&self) -> EvalTrials {
        EvalTrials {
            per_group: 100,
            in_distribution: 100,
        }
    }

    /// Where a start is drawn in start scatter plots (Fetch: the gripper's xy); `None` (the
    /// default) when the world has no such plot.
    fn start_point(&self, _start: &StartState) -> Option<[f64; 2]> {
        None
    }

    /// What [`World::start_point`] measures, for the scatter's caption.
    fn start_point_caption(&self) -> &str {
        "start xy"
    }

    /// Labelled points drawn on start scatter plots (e.g. the object and the goal).
    fn landmarks(&self) -> Vec<Landmark> {
        Vec::new()
    }

    /// The maze layout and goal, for maze worlds (planners and heat maps use it).
    fn maze_task(&self) -> Option<&MazeTask> {
        None
    }

    /// This world with its goal moved to a point `radius` around the centre of the free cell
    /// `cell` (the multi-goal evaluation's goals); `None` for a world without such goals, or
    /// a cell that is not free.
    fn with_goal_at(&self, cell: (usize, usize), radius: f64) -> Option<Arc<dyn World>> {
        let _ = (cell, radius);
        None
    }

    /// The task's goal in observation components (goal-conditioned methods act with it);
    /// `None` for a world without one goal that the observation can show reached.
    fn task_goal(&self) -> Option<TaskGoal> {
        None
    }

    /// The concrete world, for components specific to one kind (e.g. a kind's expert).
    fn as_any(&self) -> &dyn std::any::Any;
}

/// One running episode.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;

    /// Puts the simulation into `start` at step 0 and returns the observation.
    ///
    /// # Panics
    /// If `start` does not have the world's `qpos`/`qvel` lengths (a start from another world).
    fn reset(&mut self, start: &StartState) -> Vec<f32>;

    /// Applies `action` (clipped to [-1, 1]; non-finite components count as 0).
    fn step(&mut self, action: &[f32]) -> Step;

    /// Whether the current state is in the goal.
    fn success(&self) -> bool;

    /// The current observation.
    fn observe(&self) -> Vec<f32>;

    /// Steps taken since the last reset.
    fn t(&self) -> usize;
}

/// A row-major matrix of `f32`: a batch of observations or actions.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

impl Batch {
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// Builds a batch from rows of equal length.
    ///
    /// # Panics
    /// If the rows differ in length from `cols`.
    pub fn from_rows<R: AsRef<[f32]>>(cols: usize, rows: &[R]) -> Self {
        let mut data = Vec::with_capacity(rows.len() * cols);
        for r in rows {
            let r = r.as_ref();
            assert_eq!(
                r.len(),
                cols,
                "Batch::from_rows: row of length {} != {cols}",
                r.len()
            );
            data.extend_from_slice(r);
        }
        Self {
            rows: rows.len(),
            cols,
            data,
        }
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    pub fn row_mut(&mut self, i: usize) -> &mut [f32] {
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }
}

/// Error an [`Actor`] may return (a network failure, a shape mismatch).
pub type ActError = Box<dyn std::error::Error + Send + Sync>;

/// Which episode each row of the next [`Actor::act`] belongs to: `episode[r]` identifies the
/// episode of row `r` among those of one [`crate::run_episodes`] call (its index in the
/// starts), `first[r]` says that the row is the episode's first step (so an id seen before
/// is a new episode when `first` says so).
#[derive(Debug, Clone, Copy)]
pub struct EpisodeRows<'a> {
    pub episode: &'a [usize],
    pub first: &'a [bool],
}

/// Anything that maps a batch of observations to a batch of actions: experts, learned
/// policies. Evaluation steps many envs and calls `act` ONCE per step for all of them.
pub trait Actor: Send {
    /// A short name for reports (`expert`, `bc`, `bmil`, ...).
    fn name(&self) -> &str;

    /// Actions for each observation row; the result has one row per input row.
    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError>;

    /// Called by [`crate::run_episodes`] before every `act` with the episode of each row, for
    /// actors with memory within an episode (a recurrent policy, a goal-conditioned expert
    /// that tracks its waypoints). An `act` that follows no such call gets independent states
    /// (a batch of recorded states to label). Actors that wrap another pass it on; the
    /// default ignores it (the action is a function of the state).
    fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        let _ = rows;
    }

    /// Acts towards `goal` from now on (a goal-conditioned policy, a planner); returns whether
    /// it does. Actors made for one task keep it and say `false` (the default). Actors that
    /// wrap another pass it on.
    fn retarget(&mut self, goal: &TaskGoal) -> bool {
        let _ = goal;
        false
    }
}
