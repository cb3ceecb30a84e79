//! The Point-maze expert: BFS on the grid + a pure-pursuit waypoint controller. Steps 1 and 2
//! are the maze's planner, [`GridPlanner`] (`funnel_envs::planner`).
//!
//! 1. Once, at construction: BFS (4-neighbour) from the goal cell gives every free cell its
//!    grid distance to the goal.
//! 2. Each step, from the agent's cell, follow decreasing distance to get the cell path. The
//!    path is the polyline through the centres of its cells, ending at a point inside the
//!    goal. The agent aims at the point of that polyline `lookahead` ahead of it (where a
//!    circle of that radius around the agent last crosses the polyline: pure pursuit), or at
//!    the nearest point of the polyline when it is farther away than that. With a lookahead
//!    above half a cell the aim moves continuously as the agent passes from cell to cell, so
//!    the expert's actions are a smooth function of its observation: learnable from few demos.
//! 3. Controller: turn towards the aim in proportion to the heading error (the env turns
//!    before it moves), and move forward at a speed that falls smoothly with the remaining
//!    error (`cos^2`, zero beyond 90 degrees) and on arrival.

use std::f64::consts::PI;

use funnel_envs::maze::MazeTask;
use funnel_envs::point_maze::{PointAgentConfig, PointMazeWorld, TieRule};
use funnel_envs::{ActError, Actor, Batch, TaskGoal, World};
use rayon::prelude::*;

use crate::ExpertError;

/// The maze's shortest-path planner (it lives with the mazes, in `funnel-envs`).
pub use funnel_envs::planner::GridPlanner;

fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a < -PI {
        a += 2.0 * PI;
    }
    a
}

/// The planner expert for point mazes: reads `[x, y, heading, ...]` from each observation.
#[derive(Debug, Clone)]
pub struct PointMazeExpert {
    planner: GridPlanner,
    agent: PointAgentConfig,
    /// The maze it plans in and the env's id (for retargeting).
    task: MazeTask,
    env: String,
    /// Sampling under [`TieRule::Random`]: the coins' seed and the episode of each next row.
    coins: Option<Coins>,
}

#[derive(Debug, Clone)]
struct Coins {
    seed: u64,
    rows: Vec<usize>,
}

impl Coins {
    /// The coin of episode `e`: take the last of equally short next cells.
    fn last(&self, e: usize) -> bool {
        funnel_core::seed::derive_indexed(self.seed, "tie", e as u64) & 1 == 1
    }
}

impl PointMazeExpert {
    pub const NAME: &'static str = "planner";

    /// Whether `world` is a point maze.
    pub fn supports(world: &dyn World) -> bool {
        world.as_any().is::<PointMazeWorld>()
    }

    pub fn new(world: &dyn World) -> Result<Self, ExpertError> {
        let env = world.spec().id.clone();
        let point = world
            .as_any()
            .downcast_ref::<PointMazeWorld>()
            .ok_or_else(|| ExpertError::Plan {
                env: env.clone(),
                message: "not a point maze".into(),
            })?;
        let task = point.maze_task().ok_or_else(|| ExpertError::Plan {
            env: env.clone(),
            message: "no maze".into(),
        })?;
        Ok(Self {
            planner: GridPlanner::new(task, &env)?.configured(&point.planner()),
            agent: point.agent().clone(),
            task: task.clone(),
            env,
            coins: None,
        })
    }

    /// The planner drawing a coin per episode from `seed` (`[demos] sample = true`); an error
    /// unless the maze breaks ties at random, the only choice of the planner that is not a
    /// function of the state.
    pub fn sampling(mut self, seed: u64) -> Result<Self, ExpertError> {
        if self.planner.ties() != TieRule::Random {
            return Err(ExpertError::NoDistribution {
                env: self.env.clone(),
                name: format!(
                    "{} (its [planner] ties = \"{}\"; only \"random\" samples)",
                    Self::NAME,
                    format!("{:?}", self.planner.ties()).to_lowercase()
                ),
            });
        }
        self.coins = Some(Coins {
            seed,
            rows: Vec::new(),
        });
        Ok(self)
    }

    pub fn planner(&self) -> &GridPlanner {
        &self.planner
    }

    /// The action for one observation.
    pub fn action(&self, obs: &[f32]) -> [f32; 2] {
        self.action_taking(obs, false)
    }

    /// [`Self::action`] along the path of [`GridPlanner::aim_taking`].
    fn action_taking(&self, obs: &[f32], last: bool) -> [f32; 2] {
        let xy = [f64::from(obs[0]), f64::from(obs[1])];
        let heading = f64::from(obs[2]);
        let aim = self.planner.aim_taking(xy, last);
        let (dx, dy) = (aim[0] - xy[0], aim[1] - xy[1]);
        let dist = (dx * dx + dy * dy).sqrt();
        let error = wrap(dy.atan2(dx) - heading);
        let turn = (error / self.agent.turn_step).clamp(-1.0, 1.0);
        let after = wrap(error - turn * self.agent.turn_step);
        let forward = (dist / self.agent.forward_step).min(1.0) * after.cos().max(0.0).powi(2);
        [forward as f32, turn as f32]
    }
}

impl Actor for PointMazeExpert {
    fn name(&self) -> &str {
        Self::NAME
    }

    /// Plans towards a goal given as the agent's `x`, `y` (observation components 0 and 1).
    fn retarget(&mut self, goal: &TaskGoal) -> bool {
        self.planner.retarget(&self.task, &self.env, goal)
    }

    fn episodes(&mut self, rows: &funnel_envs::EpisodeRows<'_>) {
        if let Some(c) = &mut self.coins {
            c.rows.clear();
            c.rows.extend_from_slice(rows.episode);
        }
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols < 3 {
            return Err(format!(
                "point-maze expert needs observations [x, y, heading, ...], got {} columns",
                obs.cols
            )
            .into());
        }
        // sampling: each row's episode coin (rows of no known episode take the first)
        let coins: Vec<bool> = match &mut self.coins {
            Some(c) if c.rows.len() == obs.rows => {
                let out = c.rows.iter().map(|&e| c.last(e)).collect();
                c.rows.clear();
                out
            }
            _ => vec![false; obs.rows],
        };
        let rows: Vec<[f32; 2]> = (0..obs.rows)
            .into_par_iter()
            .map(|i| self.action_taking(obs.row(i), coins[i]))
            .collect();
        Ok(Batch::from_rows(2, &rows))
    }
}
