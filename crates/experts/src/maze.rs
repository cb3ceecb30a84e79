//! The Point-maze expert: BFS on the grid + a pure-pursuit waypoint controller.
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

use std::collections::VecDeque;
use std::f64::consts::PI;

use funnel_envs::maze::{Goal, Maze, MazeTask};
use funnel_envs::point_maze::{PointAgentConfig, PointMazeWorld, TieRule};
use funnel_envs::{ActError, Actor, Batch, TaskGoal, World};
use rayon::prelude::*;

use crate::ExpertError;

/// Pure-pursuit lookahead in cells: above 0.5 for a continuous aim, small enough that cut
/// corners stay far from walls (the aim never leaves the cells' centre lines).
const LOOKAHEAD_CELLS: f64 = 0.75;

/// Shortest-path planner on a maze grid.
#[derive(Debug, Clone)]
pub struct GridPlanner {
    maze: Maze,
    /// Grid distance to the goal cell; `None` for walls and unreachable cells.
    dist: Vec<Option<u32>>,
    target: [f64; 2],
    lookahead: f64,
    ties: TieRule,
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
        let lookahead = LOOKAHEAD_CELLS * maze.scale();
        Ok(Self {
            maze,
            dist,
            target,
            lookahead,
            ties: TieRule::First,
        })
    }

    /// The same planner breaking ties between equally short next cells by `ties`.
    pub fn with_ties(mut self, ties: TieRule) -> Self {
        self.ties = ties;
        self
    }

    /// Plans in `task`'s maze of env `env` towards `goal`, a point given as observation
    /// components 0 and 1 (`x`, `y`), keeping its tie rule; `false` (and the plan unchanged)
    /// for another kind of goal or a point it cannot reach.
    pub fn retarget(&mut self, task: &MazeTask, env: &str, goal: &TaskGoal) -> bool {
        let [x, y] = goal.value[..] else {
            return false;
        };
        if goal.indices != [0, 1] {
            return false;
        }
        let task = MazeTask {
            goal: Goal::Point {
                xy: [f64::from(x), f64::from(y)],
                radius: f64::EPSILON,
            },
            ..task.clone()
        };
        match GridPlanner::new(&task, env) {
            Ok(planner) => {
                *self = planner.with_ties(self.ties);
                true
            }
            Err(_) => false,
        }
    }

    /// Grid distance (in cells) from `(row, col)` to the goal cell.
    pub fn distance(&self, row: usize, col: usize) -> Option<u32> {
        self.dist
            .get(row * self.maze.cols() + col)
            .copied()
            .flatten()
    }

    /// The cells from `(row, col)` (inclusive) to the goal cell along a shortest path, for an
    /// agent at `xy` (which [`TieRule::Side`] reads).
    pub fn path(&self, row: usize, col: usize, xy: [f64; 2]) -> Vec<(usize, usize)> {
        self.path_taking(row, col, xy, false)
    }

    /// [`Self::path`]; under [`TieRule::Random`] taking the last of equally short next cells
    /// when `last` (the episode's coin), the first otherwise.
    pub fn path_taking(
        &self,
        row: usize,
        col: usize,
        xy: [f64; 2],
        last: bool,
    ) -> Vec<(usize, usize)> {
        let last = last && self.ties == TieRule::Random;
        let mut path = vec![(row, col)];
        let Some(mut d) = self.distance(row, col) else {
            return path;
        };
        let (mut r, mut c) = (row as i64, col as i64);
        while d > 0 {
            let mut next = None;
            let mut best = f64::NEG_INFINITY;
            for (nr, nc) in [(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)] {
                if self.maze.is_wall(nr, nc)
                    || self.distance(nr as usize, nc as usize) != Some(d - 1)
                {
                    continue;
                }
                let score = match self.ties {
                    TieRule::First | TieRule::Random => 0.0,
                    TieRule::Side => {
                        // the agent's offset from this cell's centre along the move
                        let centre = self.maze.cell_center(r as usize, c as usize);
                        (nc - c) as f64 * (xy[0] - centre[0])
                            + (nr - r) as f64 * (xy[1] - centre[1])
                    }
                };
                if next.is_none() || score > best || (last && score == best) {
                    (next, best) = (Some((nr, nc)), score);
                }
            }
            let Some((nr, nc)) = next else { break };
            (r, c, d) = (nr, nc, d - 1);
            path.push((r as usize, c as usize));
        }
        path
    }

    /// The polyline the agent at `xy` follows: its cell's centre, the centres of the next
    /// cells on a shortest path, and the goal target.
    pub fn polyline(&self, xy: [f64; 2]) -> Vec<[f64; 2]> {
        self.polyline_taking(xy, false)
    }

    /// [`Self::polyline`] along [`Self::path_taking`].
    pub fn polyline_taking(&self, xy: [f64; 2], last: bool) -> Vec<[f64; 2]> {
        let (r, c) = self.maze.locate(xy);
        if self.maze.is_wall(r, c) {
            return vec![self.target];
        }
        let mut line: Vec<[f64; 2]> = self
            .path_taking(r as usize, c as usize, xy, last)
            .iter()
            .map(|&(r, c)| self.maze.cell_center(r, c))
            .collect();
        line.push(self.target);
        line
    }

    /// The point the agent at `xy` should head for now (pure pursuit on [`Self::polyline`]).
    pub fn aim(&self, xy: [f64; 2]) -> [f64; 2] {
        self.aim_taking(xy, false)
    }

    /// [`Self::aim`] along [`Self::polyline_taking`].
    pub fn aim_taking(&self, xy: [f64; 2], last: bool) -> [f64; 2] {
        let line = self.polyline_taking(xy, last);
        let Some(&last) = line.last() else {
            return self.target;
        };
        if dist(xy, last) <= self.lookahead || line.len() == 1 {
            return last;
        }
        // the last crossing of the lookahead circle along the polyline
        let mut best = None;
        for seg in line.windows(2) {
            if let Some(p) = last_circle_crossing(seg[0], seg[1], xy, self.lookahead) {
                best = Some(p);
            }
        }
        best.unwrap_or_else(|| {
            // farther than the lookahead from the path: head for its nearest point
            line.windows(2)
                .map(|seg| closest_on_segment(seg[0], seg[1], xy))
                .min_by(|a, b| dist(xy, *a).total_cmp(&dist(xy, *b)))
                .unwrap_or(last)
        })
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn closest_on_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> [f64; 2] {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    if len2 == 0.0 {
        return a;
    }
    let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0);
    [a[0] + t * d[0], a[1] + t * d[1]]
}

/// The point of segment `a -> b` farthest along it at distance `r` from `p`, if any.
fn last_circle_crossing(a: [f64; 2], b: [f64; 2], p: [f64; 2], r: f64) -> Option<[f64; 2]> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let f = [a[0] - p[0], a[1] - p[1]];
    let qa = d[0] * d[0] + d[1] * d[1];
    if qa == 0.0 {
        return None;
    }
    let qb = 2.0 * (f[0] * d[0] + f[1] * d[1]);
    let qc = f[0] * f[0] + f[1] * f[1] - r * r;
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return None;
    }
    let t = (-qb + disc.sqrt()) / (2.0 * qa);
    (0.0..=1.0)
        .contains(&t)
        .then(|| [a[0] + t * d[0], a[1] + t * d[1]])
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
            planner: GridPlanner::new(task, &env)?.with_ties(point.planner().ties),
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
        if self.planner.ties != TieRule::Random {
            return Err(ExpertError::NoDistribution {
                env: self.env.clone(),
                name: format!(
                    "{} (its [planner] ties = \"{}\"; only \"random\" samples)",
                    Self::NAME,
                    format!("{:?}", self.planner.ties).to_lowercase()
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
