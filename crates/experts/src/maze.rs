//! The Point-maze expert: BFS on the grid + a waypoint controller.
//!
//! 1. Once, at construction: BFS (4-neighbour) from the goal cell gives every free cell its
//!    grid distance to the goal.
//! 2. Each step, from the agent's cell, follow decreasing distance to get the cell path; its
//!    waypoints are the centres of the cells after the current one, the last replaced by a
//!    point inside the goal. The agent aims at the FARTHEST waypoint it can reach in a
//!    straight line with `clearance` to every wall (cutting corners where it is safe); if
//!    none is in sight it first returns to the centre of its own cell.
//! 3. Controller: turn towards the aim (the env turns before it moves), move forward only
//!    when the heading error after the turn is small, slowing down on arrival.

use std::collections::VecDeque;
use std::f64::consts::PI;

use funnel_envs::maze::{Maze, MazeTask};
use funnel_envs::point_maze::{PointAgentConfig, PointMazeWorld};
use funnel_envs::{ActError, Actor, Batch, World};
use rayon::prelude::*;

use crate::ExpertError;

/// Extra distance kept from walls beyond the agent's collision radius when cutting corners.
const CLEARANCE_MARGIN: f64 = 0.35;
/// Largest heading error (radians, after this step's turn) at which the agent moves forward.
const MAX_MOVING_HEADING_ERROR: f64 = 0.6;
/// Spacing of the collision checks along a line of sight.
const SIGHT_STEP: f64 = 0.1;
/// How many waypoints ahead the line-of-sight test looks.
const LOOKAHEAD: usize = 8;

/// Shortest-path planner on a maze grid.
#[derive(Debug, Clone)]
pub struct GridPlanner {
    maze: Maze,
    /// Grid distance to the goal cell; `None` for walls and unreachable cells.
    dist: Vec<Option<u32>>,
    target: [f64; 2],
    clearance: f64,
}

impl GridPlanner {
    /// Plans towards the goal of `task`. Fails if the goal is not inside a free cell.
    pub fn new(task: &MazeTask, env: &str) -> Result<Self, ExpertError> {
        let maze = task.maze.clone();
        let plan_err = |message: String| ExpertError::Plan {
            env: env.to_string(),
            message,
        };
        let target = task
            .goal_target()
            .ok_or_else(|| plan_err("the goal overlaps no free cell".into()))?;
        let (gr, gc) = maze.locate(target);
        if maze.is_wall(gr, gc) {
            return Err(plan_err(format!(
                "the goal target {target:?} lies in a wall"
            )));
        }
        let (rows, cols) = (maze.rows(), maze.cols());
        let mut dist = vec![None; rows * cols];
        let mut queue = VecDeque::new();
        dist[gr as usize * cols + gc as usize] = Some(0);
        queue.push_back((gr, gc));
        while let Some((r, c)) = queue.pop_front() {
            let d = dist[r as usize * cols + c as usize].unwrap_or(0);
            for (nr, nc) in [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)] {
                if maze.is_wall(nr, nc) {
                    continue;
                }
                let slot = &mut dist[nr as usize * cols + nc as usize];
                if slot.is_none() {
                    *slot = Some(d + 1);
                    queue.push_back((nr, nc));
                }
            }
        }
        if let Some((r, c)) = maze
            .free_cells()
            .into_iter()
            .find(|&(r, c)| dist[r * cols + c].is_none())
        {
            return Err(plan_err(format!(
                "free cell r{r}c{c} cannot reach the goal"
            )));
        }
        Ok(Self {
            maze,
            dist,
            target,
            clearance: task.agent_radius + CLEARANCE_MARGIN,
        })
    }

    /// Grid distance (in cells) from `(row, col)` to the goal cell.
    pub fn distance(&self, row: usize, col: usize) -> Option<u32> {
        self.dist
            .get(row * self.maze.cols() + col)
            .copied()
            .flatten()
    }

    /// The cells from `(row, col)` (inclusive) to the goal cell along a shortest path.
    pub fn path(&self, row: usize, col: usize) -> Vec<(usize, usize)> {
        let mut path = vec![(row, col)];
        let Some(mut d) = self.distance(row, col) else {
            return path;
        };
        let (mut r, mut c) = (row as i64, col as i64);
        while d > 0 {
            let next = [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)]
                .into_iter()
                .find(|&(nr, nc)| {
                    !self.maze.is_wall(nr, nc)
                        && self.distance(nr as usize, nc as usize) == Some(d - 1)
                });
            let Some((nr, nc)) = next else { break };
            (r, c, d) = (nr, nc, d - 1);
            path.push((r as usize, c as usize));
        }
        path
    }

    /// The point the agent at `xy` should head for now.
    pub fn aim(&self, xy: [f64; 2]) -> [f64; 2] {
        let (r, c) = self.maze.locate(xy);
        if self.maze.is_wall(r, c) {
            return self.target;
        }
        let (r, c) = (r as usize, c as usize);
        let path = self.path(r, c);
        let mut waypoints: Vec<[f64; 2]> = path
            .iter()
            .skip(1)
            .map(|&(r, c)| self.maze.cell_center(r, c))
            .collect();
        match waypoints.last_mut() {
            Some(last) => *last = self.target,
            None => waypoints.push(self.target),
        }
        waypoints.truncate(LOOKAHEAD);
        waypoints
            .iter()
            .rev()
            .find(|wp| self.in_sight(xy, **wp))
            .copied()
            .unwrap_or_else(|| self.maze.cell_center(r, c))
    }

    /// Whether the straight segment `a -> b` keeps `clearance` from every wall.
    fn in_sight(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (len / SIGHT_STEP).ceil().max(1.0) as usize;
        (0..=n).all(|i| {
            let t = i as f64 / n as f64;
            let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            !self.maze.collides(p, self.clearance)
        })
    }
}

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
            planner: GridPlanner::new(task, &env)?,
            agent: point.agent().clone(),
        })
    }

    pub fn planner(&self) -> &GridPlanner {
        &self.planner
    }

    /// The action for one observation.
    pub fn action(&self, obs: &[f32]) -> [f32; 2] {
        let xy = [f64::from(obs[0]), f64::from(obs[1])];
        let heading = f64::from(obs[2]);
        let aim = self.planner.aim(xy);
        let (dx, dy) = (aim[0] - xy[0], aim[1] - xy[1]);
        let dist = (dx * dx + dy * dy).sqrt();
        let error = wrap(dy.atan2(dx) - heading);
        let turn = (error / self.agent.turn_step).clamp(-1.0, 1.0);
        let after = wrap(error - turn * self.agent.turn_step);
        let forward = if after.abs() <= MAX_MOVING_HEADING_ERROR {
            (dist / self.agent.forward_step).min(1.0) * after.cos()
        } else {
            0.0
        };
        [forward as f32, turn as f32]
    }
}

impl Actor for PointMazeExpert {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols < 3 {
            return Err(format!(
                "point-maze expert needs observations [x, y, heading, ...], got {} columns",
                obs.cols
            )
            .into());
        }
        let rows: Vec<[f32; 2]> = (0..obs.rows)
            .into_par_iter()
            .map(|i| self.action(obs.row(i)))
            .collect();
        Ok(Batch::from_rows(2, &rows))
    }
}
