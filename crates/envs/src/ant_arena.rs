//! The ant arena: the ant mazes' ant on an open floor, walking to target after target. Its
//! task trains the low-level walker of the ant mazes' expert (a planner's look-ahead point is
//! the target there), so its observation is what that walker may see anywhere in a maze:
//! proprioception without the torso's position, in the torso's heading frame, and the target
//! vector in that frame.
//!
//! Observation (29), from the ant's `qpos` and `qvel` (see [`walker_input`]): `z`; the torso's
//! quaternion with its heading (yaw) turned away (`qw`..`qz`); the 8 joint angles; the torso's
//! linear velocity in the heading frame (`vx`, `vy`, `vz`); its angular velocity (MuJoCo's,
//! in the torso's frame); the 8 joint velocities; the target's offset in the heading frame
//! (`target_x` forward, `target_y` to the left), cut to `targets.max_distance` long.
//!
//! Task: a target at a distance uniform in [`min_distance`, `max_distance`] in a uniform
//! direction from the torso; once the torso is within `reach` of it, the next one is drawn
//! the same way from where the torso is, its direction turned from the last one's by at most
//! `max_turn` degrees (a maze's path goes on ahead or turns a corner). Reward per step: the distance to the target gained,
//! per second, minus `ctrl_cost * |a|^2`. An episode ends at the horizon, or when the ant
//! lies on its back (its torso's up axis below the horizontal: terminated, no success).
//! Success: `success_targets` targets reached (the episode goes on).
//!
//! Path mode (`[path]`, `configs/envs/ant-arena-path.toml`): instead of targets, a random path
//! of straight segments joined by right-angle turns, grown as the ant goes; the target shown
//! is the point `lookahead` further along the path than its point nearest the torso (as a maze
//! expert's pure-pursuit aim), the reward the path length gained per second, success
//! `success_distance` of path covered.
//!
//! Randomness: S_0 is the ant mazes' (the initial pose plus U(-q, q) on every qpos component
//! and `qvel_noise * N(0, 1)` on every qvel one) at the origin; the targets are drawn from a
//! stream seeded by the start state itself, so an episode is a function of its start.

use std::path::Path;
use std::sync::Arc;

use funnel_core::seed::{self, Rng};
use mujoco_rs::prelude::{MjData, MjModel};
use rand::Rng as _;
use serde::Deserialize;

use crate::ant_maze::{AntConfig, NQ, NU, NV, compile, noisy_pose};
use crate::build::{BuildContext, invalid, parse_toml};
use crate::types::clip_action;
use crate::{Env, EnvError, EnvSpec, StartGroup, StartState, Step, SuccessRule, World};

/// The config file of an ant arena (`configs/envs/ant-arena.toml`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntArenaConfig {
    pub kind: String,
    #[serde(default)]
    pub description: String,
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    #[serde(default)]
    pub start: ArenaStartConfig,
    #[serde(default)]
    pub targets: TargetsConfig,
    /// A path to follow instead of targets to reach.
    #[serde(default)]
    pub path: Option<PathConfig>,
    #[serde(default)]
    pub ant: AntConfig,
}

/// A random path of straight segments joined by right-angle turns, as a maze's corridors
/// (`[path]`): the walker is shown the point `lookahead` further along it than the point of
/// the path nearest the torso (a maze expert's pure-pursuit aim), and the reward is the length
/// of path gained per second. The targets' `ctrl_cost` still applies.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathConfig {
    /// The shortest and longest segment.
    pub segment: [f64; 2],
    pub lookahead: f64,
    /// Path covered for success.
    pub success_distance: f64,
}

impl Default for PathConfig {
    fn default() -> Self {
        Self {
            segment: [8.0, 24.0],
            lookahead: 6.0,
            success_distance: 48.0,
        }
    }
}

fn default_horizon() -> usize {
    400
}

/// S_0's noise (`[start]`), as the ant mazes'.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArenaStartConfig {
    pub qpos_noise: f64,
    pub qvel_noise: f64,
}

impl Default for ArenaStartConfig {
    fn default() -> Self {
        Self {
            qpos_noise: 0.1,
            qvel_noise: 0.1,
        }
    }
}

/// The targets and the reward (`[targets]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetsConfig {
    pub min_distance: f64,
    /// Also the longest target vector the observation shows.
    pub max_distance: f64,
    /// A target this close to the torso is reached.
    pub reach: f64,
    /// Largest turn (degrees) from one target's direction to the next's; 180: any direction.
    pub max_turn: f64,
    /// Targets reached for success.
    pub success_targets: usize,
    /// Weight of `|a|^2` in the reward.
    pub ctrl_cost: f64,
}

impl Default for TargetsConfig {
    fn default() -> Self {
        Self {
            min_distance: 2.0,
            max_distance: 6.0,
            reach: 1.0,
            max_turn: 180.0,
            success_targets: 3,
            ctrl_cost: 0.001,
        }
    }
}

/// Observation components of the walker's input.
pub const WALKER_OBS: usize = 29;

/// The walker's input (see the module doc) from the ant's `qpos` (15), `qvel` (14) and a
/// target's world xy, appended to `out`.
pub fn walker_input(
    qpos: &[f64],
    qvel: &[f64],
    target: [f64; 2],
    max_distance: f64,
    out: &mut Vec<f32>,
) {
    let q = normalized([qpos[3], qpos[4], qpos[5], qpos[6]]);
    let yaw = heading(q);
    let (s, c) = (yaw / 2.0).sin_cos();
    // conj(yaw rotation) * q: the tilt and roll, heading turned away
    let level = [
        c * q[0] + s * q[3],
        c * q[1] + s * q[2],
        c * q[2] - s * q[1],
        c * q[3] - s * q[0],
    ];
    let to_heading = |x: f64, y: f64| {
        let (s, c) = yaw.sin_cos();
        [c * x + s * y, -s * x + c * y]
    };
    let v = to_heading(qvel[0], qvel[1]);
    let mut d = to_heading(target[0] - qpos[0], target[1] - qpos[1]);
    let len = d[0].hypot(d[1]);
    if len > max_distance {
        d = [d[0] * max_distance / len, d[1] * max_distance / len];
    }
    out.push(qpos[2] as f32);
    out.extend(level.map(|v| v as f32));
    out.extend(qpos[7..NQ].iter().map(|&v| v as f32));
    out.extend([v[0], v[1], qvel[2]].map(|v| v as f32));
    out.extend(qvel[3..NV].iter().map(|&v| v as f32));
    out.extend(d.map(|v| v as f32));
}

fn normalized(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 {
        q.map(|v| v / n)
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// The yaw of a unit quaternion (w, x, y, z).
fn heading(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The z component of the torso's up axis (1 upright, below 0 on its back).
pub(crate) fn up_z(qpos: &[f64]) -> f64 {
    let [_, x, y, _] = normalized([qpos[3], qpos[4], qpos[5], qpos[6]]);
    1.0 - 2.0 * (x * x + y * y)
}

/// Builds an ant arena from its config text (registry entry for `ant-arena`).
pub fn build(ctx: &BuildContext) -> Result<Arc<dyn World>, EnvError> {
    let cfg: AntArenaConfig = parse_toml(ctx.path, ctx.text)?;
    let assets = funnel_core::paths::deps_dir().join("assets");
    AntArenaWorld::new(ctx, &cfg, &assets).map(|w| Arc::new(w) as Arc<dyn World>)
}

struct Shared {
    spec: EnvSpec,
    model: Arc<MjModel>,
    targets: TargetsConfig,
    path: Option<PathConfig>,
    frame_skip: usize,
    step_seconds: f64,
}

/// The ant on an open floor, with its targets.
pub struct AntArenaWorld {
    shared: Arc<Shared>,
    ant: AntConfig,
    noise: ArenaStartConfig,
    groups: Vec<StartGroup>,
    qpos0: Vec<f64>,
}

impl AntArenaWorld {
    fn new(ctx: &BuildContext, cfg: &AntArenaConfig, assets: &Path) -> Result<Self, EnvError> {
        let path = ctx.path;
        if cfg.horizon == 0 {
            return Err(invalid(path, "horizon", "must be at least 1"));
        }
        cfg.ant.check(path)?;
        for (field, v) in [
            ("start.qpos_noise", cfg.start.qpos_noise),
            ("start.qvel_noise", cfg.start.qvel_noise),
            ("targets.ctrl_cost", cfg.targets.ctrl_cost),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    path,
                    field,
                    format!("must be a non-negative number, got {v}"),
                ));
            }
        }
        let t = &cfg.targets;
        for (field, v) in [
            ("targets.min_distance", t.min_distance),
            ("targets.reach", t.reach),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    path,
                    field,
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        if !(t.max_distance.is_finite() && t.max_distance >= t.min_distance) {
            return Err(invalid(
                path,
                "targets.max_distance",
                format!(
                    "must be at least min_distance ({}), got {}",
                    t.min_distance, t.max_distance
                ),
            ));
        }
        if !(t.max_turn.is_finite() && (0.0..=180.0).contains(&t.max_turn)) {
            return Err(invalid(
                path,
                "targets.max_turn",
                format!("must be 0 to 180 degrees, got {}", t.max_turn),
            ));
        }
        if t.reach >= t.min_distance {
            return Err(invalid(
                path,
                "targets.reach",
                format!(
                    "must be below min_distance ({}): a new target would be reached at once",
                    t.min_distance
                ),
            ));
        }
        if let Some(p) = &cfg.path {
            let [lo, hi] = p.segment;
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
                return Err(invalid(
                    path,
                    "path.segment",
                    format!(
                        "must be [shortest, longest] with 0 < shortest <= longest, got {:?}",
                        p.segment
                    ),
                ));
            }
            for (field, v) in [
                ("path.lookahead", p.lookahead),
                ("path.success_distance", p.success_distance),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(invalid(
                        path,
                        field,
                        format!("must be a positive number, got {v}"),
                    ));
                }
            }
        }
        let (model, _) = compile(ctx, &cfg.ant, &[], 0.0, assets)?;
        let qpos0 = MjData::new(Arc::new(model.clone())).qpos().to_vec();
        let labels = obs_labels(&model);
        debug_assert_eq!(labels.len(), WALKER_OBS);
        let spec = EnvSpec {
            id: ctx.id.to_string(),
            obs_dim: labels.len(),
            act_dim: NU,
            horizon: cfg.horizon,
            success_rule: SuccessRule::FirstHit,
            obs_labels: labels,
            config_hash: ctx.config_hash.clone(),
        };
        Ok(Self {
            shared: Arc::new(Shared {
                spec,
                model: Arc::new(model),
                targets: cfg.targets.clone(),
                path: cfg.path.clone(),
                frame_skip: cfg.ant.frame_skip,
                step_seconds: cfg.ant.step_seconds(),
            }),
            ant: cfg.ant.clone(),
            noise: cfg.start.clone(),
            groups: vec![StartGroup {
                label: "arena".into(),
                cell: None,
            }],
            qpos0,
        })
    }

    /// The MuJoCo model shared by all episodes.
    pub fn model(&self) -> Arc<MjModel> {
        self.shared.model.clone()
    }

    /// The ant as configured.
    pub fn ant(&self) -> &AntConfig {
        &self.ant
    }

    /// The targets' settings (the longest target vector the walker sees).
    pub fn targets(&self) -> &TargetsConfig {
        &self.shared.targets
    }
}

/// The walker's labels: see the module doc (also those of an ant maze's walking task).
pub(crate) fn obs_labels(model: &MjModel) -> Vec<String> {
    let all = crate::ant_maze::obs_labels(model);
    // the ant maze's labels without x, y and time, then the target's
    let mut labels: Vec<String> = all[2..all.len() - 1].to_vec();
    labels.extend(["target_x".to_string(), "target_y".to_string()]);
    labels
}

impl World for AntArenaWorld {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn make_env(&self) -> Box<dyn Env> {
        Box::new(AntArenaEnv::new(self.shared.clone()))
    }

    fn sample_train_start(&self, rng: &mut Rng) -> StartState {
        noisy_pose(
            &self.qpos0,
            self.noise.qpos_noise,
            self.noise.qvel_noise,
            rng,
        )
    }

    fn robust_groups(&self) -> &[StartGroup] {
        &self.groups
    }

    /// The arena has one start distribution: S_0.
    fn sample_robust_start(&self, _group: usize, rng: &mut Rng) -> StartState {
        self.sample_train_start(rng)
    }

    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.shared.spec.obs_dim;
        (vec![f32::MIN; n], vec![f32::MAX; n])
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One arena episode.
struct AntArenaEnv {
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    t: usize,
    target: [f64; 2],
    /// The direction the target was drawn in (radians).
    direction: f64,
    reached: usize,
    /// The path (in path mode): its corners from the start on, grown as the ant goes.
    corners: Vec<[f64; 2]>,
    /// The path length at each corner.
    lengths: Vec<f64>,
    /// The segment the torso was last nearest, and the path length there.
    segment: usize,
    progress: f64,
    /// The targets' (or the path's) stream, seeded by the start state.
    rng: Rng,
}

impl AntArenaEnv {
    /// An episode to be reset.
    fn new(shared: Arc<Shared>) -> Self {
        Self {
            data: MjData::new(shared.model.clone()),
            shared,
            t: 0,
            target: [0.0; 2],
            direction: 0.0,
            reached: 0,
            corners: Vec::new(),
            lengths: Vec::new(),
            segment: 0,
            progress: 0.0,
            rng: seed::rng(0),
        }
    }

    fn xy(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[0], q[1]]
    }

    fn distance(&self) -> f64 {
        let [x, y] = self.xy();
        (self.target[0] - x).hypot(self.target[1] - y)
    }

    /// The next target: the first in any direction, later ones turned from the last's
    /// direction by at most `max_turn`.
    fn next_target(&mut self, first: bool) {
        let t = &self.shared.targets;
        let d = self.rng.random_range(t.min_distance..=t.max_distance);
        let pi = std::f64::consts::PI;
        let angle = if first {
            self.rng.random_range(-pi..pi)
        } else {
            let turn = t.max_turn.to_radians();
            self.direction + self.rng.random_range(-turn..=turn)
        };
        self.direction = angle;
        let [x, y] = self.xy();
        self.target = [x + d * angle.cos(), y + d * angle.sin()];
    }
}

/// Path mode: a path of straight segments with right-angle turns.
impl AntArenaEnv {
    /// Adds segments until the path reaches `length`.
    fn grow(&mut self, p: &PathConfig, length: f64) {
        while self.lengths.last().is_some_and(|&l| l < length) {
            let d = self.rng.random_range(p.segment[0]..=p.segment[1]);
            if self.lengths.len() > 1 {
                let turn = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                self.direction += turn * std::f64::consts::FRAC_PI_2;
            }
            let [x, y] = self.corners[self.corners.len() - 1];
            self.corners
                .push([x + d * self.direction.cos(), y + d * self.direction.sin()]);
            let l = self.lengths[self.lengths.len() - 1] + d;
            self.lengths.push(l);
        }
    }

    fn start_path(&mut self, p: &PathConfig) {
        self.direction = self
            .rng
            .random_range(-std::f64::consts::PI..std::f64::consts::PI);
        self.corners = vec![self.xy()];
        self.lengths = vec![0.0];
        self.segment = 0;
        self.progress = 0.0;
        self.grow(p, p.lookahead);
        self.aim_along(p);
    }

    /// Follows the torso to its nearest point on this segment or the next two; the aim is
    /// `lookahead` further along the path.
    fn aim_along(&mut self, p: &PathConfig) {
        let xy = self.xy();
        let mut best = (f64::INFINITY, self.segment, self.progress);
        for i in self.segment..(self.segment + 3).min(self.corners.len() - 1) {
            let (a, b) = (self.corners[i], self.corners[i + 1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let u = (((xy[0] - a[0]) * dx + (xy[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
            let q = [a[0] + u * dx, a[1] + u * dy];
            let d = (xy[0] - q[0]).hypot(xy[1] - q[1]);
            if d < best.0 {
                best = (d, i, self.lengths[i] + u * len2.sqrt());
            }
        }
        (_, self.segment, self.progress) = best;
        let ahead = self.progress + p.lookahead;
        self.grow(p, ahead + p.lookahead);
        let i = self.lengths.partition_point(|&l| l <= ahead).max(1) - 1;
        let (a, b) = (self.corners[i], self.corners[i + 1]);
        let u = (ahead - self.lengths[i]) / (self.lengths[i + 1] - self.lengths[i]);
        self.target = [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])];
    }
}

impl Env for AntArenaEnv {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn reset(&mut self, start: &StartState) -> Vec<f32> {
        start.load_into(&mut self.data);
        let bytes: Vec<u8> = start
            .qpos
            .iter()
            .chain(&start.qvel)
            .flat_map(|v| v.to_le_bytes())
            .collect();
        self.rng = seed::rng(seed::from_bytes(&bytes));
        self.t = 0;
        self.reached = 0;
        match self.shared.path.clone() {
            Some(p) => self.start_path(&p),
            None => self.next_target(true),
        }
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let path = self.shared.path.clone();
        let before = match &path {
            Some(_) => -self.progress,
            None => self.distance(),
        };
        let mut ctrl = 0.0;
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = clip_action(a);
            ctrl += *c * *c;
        }
        for _ in 0..self.shared.frame_skip {
            self.data.step();
        }
        self.t += 1;
        // the distance still to go falls by the path gained (path mode) or by the approach
        let after = match &path {
            Some(p) => {
                self.aim_along(p);
                -self.progress
            }
            None => self.distance(),
        };
        let reward =
            (before - after) / self.shared.step_seconds - self.shared.targets.ctrl_cost * ctrl;
        if path.is_none() && after <= self.shared.targets.reach {
            self.reached += 1;
            self.next_target(false);
        }
        let fell = up_z(self.data.qpos()) < 0.0;
        Step {
            obs: self.observe(),
            reward,
            success: self.success(),
            terminated: fell,
            done: fell || self.t >= self.shared.spec.horizon,
        }
    }

    fn success(&self) -> bool {
        match &self.shared.path {
            Some(p) => self.progress >= p.success_distance,
            None => self.reached >= self.shared.targets.success_targets,
        }
    }

    fn observe(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(WALKER_OBS);
        walker_input(
            self.data.qpos(),
            self.data.qvel(),
            self.target,
            self.shared.targets.max_distance,
            &mut out,
        );
        out
    }

    fn t(&self) -> usize {
        self.t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An arena episode on the shipped path arena with the path replaced by `corners`.
    fn on_path(corners: Vec<[f64; 2]>) -> AntArenaEnv {
        let w = crate::load_shipped("ant-arena-path").expect("ant-arena-path");
        let arena = w
            .as_any()
            .downcast_ref::<AntArenaWorld>()
            .expect("an arena");
        let mut env = AntArenaEnv::new(arena.shared.clone());
        env.reset(&w.sample_train_start(&mut seed::rng(1)));
        let mut lengths = vec![0.0];
        for pair in corners.windows(2) {
            let l = lengths[lengths.len() - 1];
            lengths.push(l + (pair[1][0] - pair[0][0]).hypot(pair[1][1] - pair[0][1]));
        }
        env.corners = corners;
        env.lengths = lengths;
        env.segment = 0;
        env.progress = 0.0;
        env
    }

    fn put(env: &mut AntArenaEnv, xy: [f64; 2]) {
        env.data.qpos_mut()[0] = xy[0];
        env.data.qpos_mut()[1] = xy[1];
    }

    #[test]
    fn the_path_aim_is_the_lookahead_beyond_the_nearest_point() {
        let mut env = on_path(vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [30.0, 10.0]]);
        let p = env.shared.path.clone().expect("path mode");
        assert_eq!(p.lookahead, 6.0);
        put(&mut env, [3.0, 1.0]);
        env.aim_along(&p);
        assert!((env.progress - 3.0).abs() < 1e-12);
        assert!((env.target[0] - 9.0).abs() < 1e-12 && env.target[1].abs() < 1e-12);
        // past the corner, nearer the second segment: the aim goes round it
        put(&mut env, [9.5, 2.0]);
        env.aim_along(&p);
        assert_eq!(env.segment, 1);
        assert!((env.progress - 12.0).abs() < 1e-12);
        assert!((env.target[0] - 10.0).abs() < 1e-12 && (env.target[1] - 8.0).abs() < 1e-12);
        // the aim crosses the next corner
        put(&mut env, [10.0, 7.0]);
        env.aim_along(&p);
        assert!((env.progress - 17.0).abs() < 1e-12);
        assert!((env.target[0] - 13.0).abs() < 1e-12 && (env.target[1] - 10.0).abs() < 1e-12);
        // a new path grows ahead of the aim, in right-angle turns
        let mut fresh = on_path(vec![]);
        fresh.reset(&fresh_start());
        assert!(fresh.lengths[fresh.lengths.len() - 1] >= 2.0 * p.lookahead);
        fresh.grow(&p, 200.0);
        for w in fresh.corners.windows(3) {
            let (a, b) = (
                [w[1][0] - w[0][0], w[1][1] - w[0][1]],
                [w[2][0] - w[1][0], w[2][1] - w[1][1]],
            );
            let dot = a[0] * b[0] + a[1] * b[1];
            assert!(
                dot.abs() < 1e-6 * a[0].hypot(a[1]) * b[0].hypot(b[1]),
                "{w:?}"
            );
        }
        for pair in fresh.lengths.windows(2) {
            let d = pair[1] - pair[0];
            assert!((p.segment[0]..=p.segment[1]).contains(&d), "{d}");
        }
    }

    fn fresh_start() -> StartState {
        let w = crate::load_shipped("ant-arena-path").expect("ant-arena-path");
        w.sample_train_start(&mut seed::rng(2))
    }
}
