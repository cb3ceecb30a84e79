//! A shaped task: an env's dynamics and starts with another reward and end, what an RL config's
//! `[task]` section asks for. The reference trained its point-maze demonstrators this way
//! (`WayPointMixIn` and `DistRewardMixIn` of its maze package): the agent aims at the next
//! waypoint, which advances when it comes within `radius`; the reward of a step is minus the
//! length of the path still to go (to the aimed-at point, then along the remaining waypoints
//! to the goal) divided by `distance_scale`, `waypoint_reward` more on the step that passes a
//! waypoint (the reference gives 100), and `goal_reward` on reaching the goal, which ends the
//! episode.
//!
//! With `goal_input` (the reference's goal-conditioned SAC) the learner sees the point aimed
//! at and its own position after the env's observation (`desired_goal`, `achieved_goal`), so
//! the reward is a function of what it sees. [`GoalTracker`] rebuilds that input while a
//! trained policy acts on the env itself, following each episode's waypoints as the task did.
//!
//! The agent's position is read from the observation components labelled `x` and `y`. The
//! env's own success and end are ignored (the horizon stays); the episode's success is
//! reaching the final goal.

use std::sync::Arc;

use funnel_config::rl::TaskConfig;
use funnel_core::seed::Rng;
use funnel_envs::{Batch, Env, EnvSpec, EpisodeRows, StartGroup, StartState, Step, World};

use crate::RlError;

/// Observation components a goal-conditioned learner sees after the env's.
pub const GOAL_LABELS: [&str; 4] = ["goal_x", "goal_y", "achieved_x", "achieved_y"];

/// The task's geometry: where the agent is, what it aims at, how far it still has to go.
#[derive(Debug, Clone)]
pub struct Shaping {
    cfg: TaskConfig,
    x: usize,
    y: usize,
    /// `rest[i]`: the path length from point `i` (a waypoint, or the goal at the end) through
    /// the later ones to the goal.
    rest: Vec<f64>,
}

impl Shaping {
    /// The task on an env with observation `labels`; an error if it has no `x` and `y`.
    pub fn new(cfg: &TaskConfig, env: &str, labels: &[String]) -> Result<Self, RlError> {
        let find = |name: &str| {
            labels.iter().position(|l| l == name).ok_or_else(|| {
                RlError::Config(format!(
                    "[task] needs the agent's position, but env '{env}' has no observation component '{name}' (it has {labels:?})"
                ))
            })
        };
        let (x, y) = (find("x")?, find("y")?);
        Ok(Self::at(cfg, x, y))
    }

    /// The task with the agent's position at observation components `x` and `y`.
    pub fn at(cfg: &TaskConfig, x: usize, y: usize) -> Self {
        let points: Vec<[f64; 2]> = cfg.waypoints.iter().chain([&cfg.goal]).copied().collect();
        let mut rest = vec![0.0; points.len()];
        for i in (0..points.len().saturating_sub(1)).rev() {
            rest[i] = rest[i + 1] + dist(points[i], points[i + 1]);
        }
        Self {
            cfg: cfg.clone(),
            x,
            y,
            rest,
        }
    }

    /// The observation components holding the agent's position.
    pub fn position(&self) -> [usize; 2] {
        [self.x, self.y]
    }

    /// The point aimed at when `next` waypoints were passed (all of them: the goal).
    pub fn target(&self, next: usize) -> [f64; 2] {
        self.cfg
            .waypoints
            .get(next)
            .copied()
            .unwrap_or(self.cfg.goal)
    }

    fn xy(&self, obs: &[f32]) -> [f64; 2] {
        [f64::from(obs[self.x]), f64::from(obs[self.y])]
    }

    /// The waypoint index after the agent reached `obs` aiming at `next`: one further when
    /// within `radius` of a waypoint (the goal is not passed, it ends the episode).
    pub fn advance(&self, next: usize, obs: &[f32]) -> usize {
        if next < self.cfg.waypoints.len()
            && dist(self.xy(obs), self.target(next)) <= self.cfg.radius
        {
            next + 1
        } else {
            next
        }
    }

    /// Whether `obs` is at the goal with every waypoint passed.
    pub fn at_goal(&self, next: usize, obs: &[f32]) -> bool {
        next == self.cfg.waypoints.len() && dist(self.xy(obs), self.cfg.goal) <= self.cfg.radius
    }

    /// The reward of arriving at `obs` aiming at `next` (already advanced from `before`).
    pub fn reward(&self, before: usize, next: usize, obs: &[f32]) -> f64 {
        if self.at_goal(next, obs) {
            return self.cfg.goal_reward;
        }
        let passed = next.saturating_sub(before) as f64;
        passed * self.cfg.waypoint_reward
            - (dist(self.xy(obs), self.target(next)) + self.rest[next]) / self.cfg.distance_scale
    }

    /// `obs` followed by the point aimed at and the agent's position.
    pub fn with_goal(&self, next: usize, obs: &[f32], out: &mut Vec<f32>) {
        let t = self.target(next);
        let xy = self.xy(obs);
        out.extend_from_slice(obs);
        out.extend([t[0], t[1], xy[0], xy[1]].map(|v| v as f32));
    }

    pub fn goal_input(&self) -> bool {
        self.cfg.goal_input
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// `inner` with the reward and end of a [`TaskConfig`] (and, with `goal_input`, the goal in
/// the observation).
pub struct ShapedWorld {
    inner: Arc<dyn World>,
    task: Arc<Shaping>,
    spec: EnvSpec,
}

impl ShapedWorld {
    /// Wraps `inner`; an error if its observation has no `x` and `y` components.
    pub fn new(inner: Arc<dyn World>, cfg: &TaskConfig) -> Result<Self, RlError> {
        let task = Shaping::new(cfg, &inner.spec().id, &inner.spec().obs_labels)?;
        let mut spec = inner.spec().clone();
        if task.goal_input() {
            spec.obs_dim += GOAL_LABELS.len();
            spec.obs_labels
                .extend(GOAL_LABELS.iter().map(|l| l.to_string()));
        }
        Ok(Self {
            task: Arc::new(task),
            inner,
            spec,
        })
    }
}

impl World for ShapedWorld {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn make_env(&self) -> Box<dyn Env> {
        Box::new(ShapedEnv {
            inner: self.inner.make_env(),
            task: self.task.clone(),
            spec: self.spec.clone(),
            next: 0,
            reached: false,
        })
    }

    fn sample_train_start(&self, rng: &mut Rng) -> StartState {
        self.inner.sample_train_start(rng)
    }

    fn robust_groups(&self) -> &[StartGroup] {
        self.inner.robust_groups()
    }

    fn sample_robust_start(&self, group: usize, rng: &mut Rng) -> StartState {
        self.inner.sample_robust_start(group, rng)
    }

    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let (mut lo, mut hi) = self.inner.obs_bounds();
        if self.task.goal_input() {
            // the goal and the position span the position's range
            for _ in 0..2 {
                lo.extend([lo[self.task.x], lo[self.task.y]]);
                hi.extend([hi[self.task.x], hi[self.task.y]]);
            }
        }
        (lo, hi)
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

struct ShapedEnv {
    inner: Box<dyn Env>,
    task: Arc<Shaping>,
    spec: EnvSpec,
    /// Waypoints passed (`waypoints.len()`: aiming at the goal).
    next: usize,
    reached: bool,
}

impl ShapedEnv {
    fn seen(&self, obs: Vec<f32>) -> Vec<f32> {
        if !self.task.goal_input() {
            return obs;
        }
        let mut out = Vec::with_capacity(self.spec.obs_dim);
        self.task.with_goal(self.next, &obs, &mut out);
        out
    }
}

impl Env for ShapedEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, start: &StartState) -> Vec<f32> {
        self.reached = false;
        let obs = self.inner.reset(start);
        self.next = self.task.advance(0, &obs);
        self.seen(obs)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let s = self.inner.step(action);
        // as the reference: the aimed-at point advances on the new observation, then the
        // reward is judged against the advanced one
        let before = self.next;
        self.next = self.task.advance(before, &s.obs);
        let reward = self.task.reward(before, self.next, &s.obs);
        self.reached = self.task.at_goal(self.next, &s.obs);
        let horizon = self.inner.spec().horizon;
        Step {
            obs: self.seen(s.obs),
            reward,
            success: self.reached,
            terminated: self.reached,
            done: self.reached || self.inner.t() >= horizon,
        }
    }

    fn success(&self) -> bool {
        self.reached
    }

    fn observe(&self) -> Vec<f32> {
        self.seen(self.inner.observe())
    }

    fn t(&self) -> usize {
        self.inner.t()
    }
}

/// Rebuilds a goal-conditioned learner's input on the env itself: per episode of a
/// `run_episodes` call, the waypoints passed so far, advanced on every observation as the
/// task advanced them in training.
#[derive(Debug, Clone)]
pub struct GoalTracker {
    task: Shaping,
    /// Waypoints passed, per episode id.
    next: Vec<usize>,
    /// The episodes of the next rows.
    rows: Vec<usize>,
}

impl GoalTracker {
    pub fn new(task: Shaping) -> Self {
        Self {
            task,
            next: Vec::new(),
            rows: Vec::new(),
        }
    }

    /// The episodes of the next `input` rows (a first step starts at waypoint 0).
    pub fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        self.rows.clear();
        self.rows.extend_from_slice(rows.episode);
        for (&e, &first) in rows.episode.iter().zip(rows.first) {
            if e >= self.next.len() {
                self.next.resize(e + 1, 0);
            }
            if first {
                self.next[e] = 0;
            }
        }
    }

    /// Each row of `obs` with its episode's goal and position appended; an error outside
    /// `run_episodes` (rows of no known episode: which waypoint is next is not in a state).
    pub fn input(&mut self, obs: &Batch) -> Result<Batch, String> {
        if obs.rows != self.rows.len() {
            return Err(format!(
                "a goal-conditioned policy follows its waypoints through each episode: it acts on episodes run by run_episodes, not on {} separate states",
                obs.rows
            ));
        }
        let mut data = Vec::with_capacity(obs.rows * (obs.cols + GOAL_LABELS.len()));
        for (r, &e) in self.rows.iter().enumerate() {
            let row = obs.row(r);
            self.next[e] = self.task.advance(self.next[e], row);
            self.task.with_goal(self.next[e], row, &mut data);
        }
        self.rows.clear();
        Ok(Batch {
            rows: obs.rows,
            cols: obs.cols + GOAL_LABELS.len(),
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64, heading: f64) -> StartState {
        StartState {
            qpos: vec![x, y, heading],
            qvel: vec![0.0; 3],
        }
    }

    fn line_task(goal_input: bool) -> TaskConfig {
        TaskConfig {
            waypoints: vec![[0.5, 0.0]],
            goal: [1.0, 0.0],
            radius: 0.15,
            distance_scale: 2.0,
            goal_reward: 1000.0,
            waypoint_reward: 0.0,
            goal_input,
        }
    }

    #[test]
    fn the_reward_is_the_path_still_to_go_and_the_goal_ends_the_episode() {
        let maze = funnel_envs::load_shipped("point-umaze").expect("maze");
        let world = ShapedWorld::new(maze, &line_task(false)).expect("maze has x, y");
        assert_eq!(world.spec().obs_dim, 7);
        let mut env = world.make_env();
        env.reset(&at(0.0, 0.0, 0.0));
        // each step moves 0.2 along +x: 0.2, 0.4 (within 0.15 of the waypoint), 0.6, 0.8, 1.0
        let steps: Vec<Step> = (0..5).map(|_| env.step(&[1.0, 0.0])).collect();
        let r: Vec<f64> = steps.iter().map(|s| s.reward).collect();
        // 0.3 to the waypoint, then 0.5 from it to the goal
        assert!((r[0] + (0.3 + 0.5) / 2.0).abs() < 1e-4, "{r:?}");
        // passing the waypoint: aiming at the goal, 0.6 away (no jump in the path to go)
        assert!((r[1] + 0.6 / 2.0).abs() < 1e-4, "{r:?}");
        assert!((r[2] + 0.4 / 2.0).abs() < 1e-4, "{r:?}");
        assert!((r[3] + 0.2 / 2.0).abs() < 1e-4, "{r:?}");
        assert_eq!(r[4], 1000.0);
        assert!(steps[..4].iter().all(|s| !s.done && !s.success));
        assert!(steps[4].done && steps[4].terminated && steps[4].success);
        // a fresh episode aims at the waypoint again
        env.reset(&at(0.0, 0.0, 0.0));
        assert!((env.step(&[1.0, 0.0]).reward + 0.4).abs() < 1e-4);
    }

    #[test]
    fn passing_a_waypoint_earns_its_reward_once() {
        let maze = funnel_envs::load_shipped("point-umaze").expect("maze");
        let cfg = TaskConfig {
            waypoint_reward: 100.0,
            ..line_task(false)
        };
        let world = ShapedWorld::new(maze, &cfg).expect("maze has x, y");
        let mut env = world.make_env();
        env.reset(&at(0.0, 0.0, 0.0));
        let r: Vec<f64> = (0..4).map(|_| env.step(&[1.0, 0.0]).reward).collect();
        assert!((r[0] + (0.3 + 0.5) / 2.0).abs() < 1e-4, "{r:?}");
        // the step that comes within 0.15 of the waypoint, then the steps after it
        assert!((r[1] - (100.0 - 0.6 / 2.0)).abs() < 1e-4, "{r:?}");
        assert!((r[2] + 0.4 / 2.0).abs() < 1e-4, "{r:?}");
        assert!((r[3] + 0.2 / 2.0).abs() < 1e-4, "{r:?}");
    }

    #[test]
    fn the_goal_input_shows_the_point_aimed_at_and_the_tracker_rebuilds_it() {
        let maze = funnel_envs::load_shipped("point-umaze").expect("maze");
        let cfg = line_task(true);
        let world = ShapedWorld::new(maze.clone(), &cfg).expect("maze has x, y");
        assert_eq!(world.spec().obs_dim, 11);
        assert_eq!(world.spec().obs_labels[7..], GOAL_LABELS);
        assert_eq!(world.obs_bounds().0.len(), 11);
        let mut env = world.make_env();
        let mut plain = maze.make_env();
        let first = env.reset(&at(0.0, 0.0, 0.0));
        let first_plain = plain.reset(&at(0.0, 0.0, 0.0));
        assert_eq!(first[..7], first_plain[..]);
        assert_eq!(first[7..9], [0.5, 0.0]);
        let shaping = Shaping::new(&cfg, "point-umaze", &maze.spec().obs_labels).expect("x, y");
        let mut tracker = GoalTracker::new(shaping);
        let mut seen = vec![first];
        let mut rebuilt = Vec::new();
        let mut obs_plain = first_plain;
        for t in 0..4 {
            tracker.episodes(&EpisodeRows {
                episode: &[3],
                first: &[t == 0],
            });
            let input = tracker
                .input(&Batch::from_rows(7, &[obs_plain.clone()]))
                .expect("inside an episode");
            rebuilt.push(input.data);
            seen.push(env.step(&[1.0, 0.0]).obs);
            obs_plain = plain.step(&[1.0, 0.0]).obs;
        }
        for (a, b) in seen.iter().zip(&rebuilt) {
            assert_eq!(a, b);
        }
        // from the second step (at x = 0.4, within 0.15 of the waypoint) both aim at the goal
        assert_eq!(seen[1][7..9], [0.5, 0.0]);
        assert_eq!(seen[2][7..9], [1.0, 0.0]);
        // outside run_episodes there is no episode to follow
        assert!(tracker.input(&Batch::zeros(2, 7)).is_err());
    }

    #[test]
    fn an_env_without_a_position_is_refused() {
        let hopper = funnel_envs::load_shipped("hopper").expect("hopper");
        let cfg = TaskConfig {
            waypoints: vec![],
            goal: [1.0, 0.0],
            radius: 0.6,
            distance_scale: 1.0,
            goal_reward: 1000.0,
            waypoint_reward: 0.0,
            goal_input: true,
        };
        let Err(e) = ShapedWorld::new(hopper, &cfg) else {
            panic!("hopper has no x, y observation")
        };
        assert!(e.to_string().contains("'x'"), "{e}");
    }
}
