//! The shortest-path planner of a maze grid: BFS from the goal cell gives every free cell its
//! grid distance to the goal; from the agent's cell, decreasing distance gives the cell path,
//! and the polyline through its cells' centres, ending at a point inside the goal, is the
//! path the agent follows. The agent aims at the point of that polyline `lookahead` ahead of
//! it (where a circle of that radius around the agent last crosses the polyline: pure
//! pursuit), or at the nearest point of the polyline when it is farther away than that. With a
//! lookahead above half a cell the aim moves continuously as the agent passes from cell to
//! cell. With `[planner] aim = { kind = "visible", clearance = c }` it aims instead at the
//! farthest point of the polyline it can see with `c` to spare (walls grown by `c`): it cuts
//! the corners it can, as a taut string would, and the line it walks is close to the
//! shortest one through the maze rather than the cells' centre lines.
//!
//! The point mazes' expert steers the point agent towards the aim; the ant mazes' expert has
//! a walker walk to it (`funnel-experts`); [`GridPlanner::remaining`] is the path length
//! still to go, the progress measure of the ant mazes' walking task.

use std::collections::VecDeque;

use crate::TaskGoal;
use crate::maze::{Goal, Maze, MazeTask};
use crate::point_maze::{AimRule, PlannerConfig, TieRule};

/// A maze the planner cannot plan in: the goal in a wall or outside every free cell, or a
/// free cell that cannot reach it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot plan in env '{env}': {message}")]
pub struct PlanError {
    pub env: String,
    pub message: String,
}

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
    aim: AimRule,
}

impl GridPlanner {
    /// Plans towards the goal of `task`. Fails if the goal is not inside a free cell.
    pub fn new(task: &MazeTask, env: &str) -> Result<Self, PlanError> {
        let maze = task.maze.clone();
        let plan_err = |message: String| PlanError {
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
            aim: AimRule::Pursuit,
        })
    }

    /// The same planner with the tie and aim rules of `cfg` (`[planner]`).
    pub fn configured(self, cfg: &PlannerConfig) -> Self {
        Self {
            ties: cfg.ties,
            aim: cfg.aim,
            ..self
        }
    }

    /// The same planner breaking ties between equally short next cells by `ties`.
    pub fn with_ties(mut self, ties: TieRule) -> Self {
        self.ties = ties;
        self
    }

    /// How it breaks ties between equally short next cells.
    pub fn ties(&self) -> TieRule {
        self.ties
    }

    /// Plans in `task`'s maze of env `env` towards `goal`, a point given as observation
    /// components 0 and 1 (`x`, `y`), keeping its tie and aim rules; `false` (and the plan unchanged)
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
                *self = Self {
                    ties: self.ties,
                    aim: self.aim,
                    ..planner
                };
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

    /// The length of path still to go from `xy`: straight to the aim ([`Self::aim`]), then
    /// along [`Self::polyline`] from there to the goal target. A function of the position
    /// alone, so as a potential its differences sum to the path gained whatever the route;
    /// as continuous as the aim, which moves continuously as the agent passes from cell to
    /// cell.
    pub fn remaining(&self, xy: [f64; 2]) -> f64 {
        let line = self.polyline(xy);
        match self.aim_on(&line, xy) {
            (aim, Some(k)) => {
                let rest: f64 = line[k + 1..].windows(2).map(|s| dist(s[0], s[1])).sum();
                dist(xy, aim) + dist(aim, line[k + 1]) + rest
            }
            (aim, None) => dist(xy, aim),
        }
    }

    /// The point the agent at `xy` should head for now on [`Self::polyline`] (by the aim rule).
    pub fn aim(&self, xy: [f64; 2]) -> [f64; 2] {
        self.aim_taking(xy, false)
    }

    /// [`Self::aim`] along [`Self::polyline_taking`].
    pub fn aim_taking(&self, xy: [f64; 2], last: bool) -> [f64; 2] {
        self.aim_on(&self.polyline_taking(xy, last), xy).0
    }

    /// The aim on `line` for an agent at `xy`, and the index of the segment it lies on
    /// (`None`: the end of the line).
    fn aim_on(&self, line: &[[f64; 2]], xy: [f64; 2]) -> ([f64; 2], Option<usize>) {
        let Some(&last) = line.last() else {
            return (self.target, None);
        };
        if let AimRule::Visible { clearance, within } = self.aim
            && let Some(aim) = self.farthest_visible(line, xy, clearance, within)
        {
            return aim;
        }
        if dist(xy, last) <= self.lookahead || line.len() == 1 {
            return (last, None);
        }
        // the last crossing of the lookahead circle along the polyline
        let mut best = None;
        for (k, seg) in line.windows(2).enumerate() {
            if let Some(p) = last_circle_crossing(seg[0], seg[1], xy, self.lookahead) {
                best = Some((p, Some(k)));
            }
        }
        best.unwrap_or_else(|| {
            // farther than the lookahead from the path: head for its nearest point
            line.windows(2)
                .enumerate()
                .map(|(k, seg)| (closest_on_segment(seg[0], seg[1], xy), Some(k)))
                .min_by(|a, b| dist(xy, a.0).total_cmp(&dist(xy, b.0)))
                .unwrap_or((last, None))
        })
    }
}

impl GridPlanner {
    /// The farthest point of `line` (by the order along it) before the first one the agent
    /// at `xy` cannot see with `clearance` to spare or that is farther than `within`, and
    /// its segment (`None`: the line's end);
    /// points are tried every `scale / 16` along the line. The clearance shrinks to the
    /// agent's own when it is closer to a wall. `None` when not even the line's start is in
    /// sight (the pure-pursuit aim is used then).
    fn farthest_visible(
        &self,
        line: &[[f64; 2]],
        xy: [f64; 2],
        clearance: f64,
        within: f64,
    ) -> Option<([f64; 2], Option<usize>)> {
        let margin = clearance.min(self.maze.clearance(xy) * (1.0 - 1e-9));
        if margin <= 0.0 {
            return None;
        }
        let seen = |p: [f64; 2]| dist(xy, p) <= within && self.maze.segment_clear(xy, p, margin);
        let step = self.maze.scale() / 16.0;
        let mut best = None;
        for (k, seg) in line.windows(2).enumerate() {
            let n = (dist(seg[0], seg[1]) / step).ceil().max(1.0) as usize;
            let first = usize::from(k > 0);
            for i in first..=n {
                let t = i as f64 / n as f64;
                let p = [
                    seg[0][0] + t * (seg[1][0] - seg[0][0]),
                    seg[0][1] + t * (seg[1][1] - seg[0][1]),
                ];
                if !seen(p) {
                    return best;
                }
                best = Some(if k + 2 == line.len() && i == n {
                    (p, None)
                } else {
                    (p, Some(k))
                });
            }
        }
        // a line of one point: its end, if in sight
        match (best, line) {
            (None, [only]) if seen(*only) => Some((*only, None)),
            _ => best,
        }
    }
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

/// The distance between two points.
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
