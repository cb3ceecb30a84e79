//! Locomotion robots (`kind = "locomotion"`): Hopper, Walker2d, HalfCheetah and Ant on the
//! MJCF files of the gymnasium 1.4.0 wheel (unpacked by setup), with gymnasium v5's
//! observation, reward, termination and frame skip. Every rule is a field of the env's TOML,
//! so a robot, or a variant of one, is one config file.
//!
//! One step, as gymnasium's `MujocoEnv.do_simulation` followed by the v5 env's `step`:
//! ```text
//! ctrl = clip(action, -1, 1)              (every actuator's ctrlrange is [-1, 1])
//! x0 = forward position; `frame_skip` x mj_step; x1 = forward position
//! reward = forward_reward_weight * (x1 - x0) / dt + healthy_reward * healthy
//!          - ctrl_cost_weight * |ctrl|^2
//! terminated = terminate_when_unhealthy && !healthy; truncated at `horizon`
//! obs = qpos[skip_qpos..] ++ clip(qvel, +-clip_qvel)
//! ```
//! The forward position is `qpos[0]` or the x of a body's frame (`forward_body`, Ant's
//! torso). `mj_rnePostConstraint` is not called: it only fills the contact forces, which no
//! observation or reward here reads (Ant without contact forces and contact cost, as RIME's
//! MuJoCo 2.0 runs effectively had).
//!
//! Starts: S_0 is gymnasium's reset, `qpos0 + U(+-reset.noise)` and `U(+-noise)` or
//! `noise * N(0, 1)` velocities; S_R the same with `robust.noise`. An episode is a success
//! when it is still healthy at its end (it did not fall).
//!
//! Dynamics variation: `gravity_scale` scales `opt.gravity`; `mass_scale` scales every
//! `body_mass` and `body_inertia`, then `mj_setConst` recomputes what depends on them.

use std::path::Path;
use std::sync::Arc;

use funnel_core::seed::Rng;
use mujoco_rs::prelude::{MjData, MjModel, MjtJoint, MjtObjBase as MjtObj};
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::Deserialize;

use crate::build::{BuildContext, invalid, parse_toml};
use crate::types::clip_action;
use crate::{Env, EnvError, EnvSpec, EvalTrials, StartGroup, StartState, Step, SuccessRule, World};

/// `configs/envs/<id>.toml` of kind `locomotion`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocomotionConfig {
    pub kind: String,
    #[serde(default)]
    pub description: String,
    /// The MJCF file, relative to `.deps/assets` (setup unpacks the gymnasium wheel there).
    pub model: String,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// Steps before the episode is truncated (gymnasium's TimeLimit: 1000).
    pub horizon: usize,
    /// Scales `opt.gravity` (1 = the MJCF's).
    #[serde(default = "one")]
    pub gravity_scale: f64,
    /// Scales every body's mass and inertia (1 = the MJCF's).
    #[serde(default = "one")]
    pub mass_scale: f64,
    pub observation: ObservationConfig,
    pub reward: RewardConfig,
    #[serde(default)]
    pub healthy: HealthyConfig,
    pub reset: NoiseConfig,
    pub robust: NoiseConfig,
    #[serde(default)]
    pub eval: Option<LocomotionEvalConfig>,
}

fn one() -> f64 {
    1.0
}

/// What the observation holds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationConfig {
    /// Leading qpos components left out (the position on the floor: 1, or 2 for Ant).
    pub skip_qpos: usize,
    /// Velocities clipped to +-this (Hopper, Walker2d: 10); none when absent.
    #[serde(default)]
    pub clip_qvel: Option<f64>,
}

/// The reward's terms.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    pub forward_reward_weight: f64,
    pub ctrl_cost_weight: f64,
    /// Paid for every step that ends healthy.
    #[serde(default)]
    pub healthy_reward: f64,
    /// The body whose frame's x measures forward motion; `qpos[0]` when absent.
    #[serde(default)]
    pub forward_body: Option<String>,
}

/// When the robot is healthy. Every bound is strict; absent bounds always hold.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthyConfig {
    /// End the episode when unhealthy (terminated).
    #[serde(default)]
    pub terminate_when_unhealthy: bool,
    /// The qpos index of the height and its open interval.
    #[serde(default)]
    pub z: Option<IndexRange>,
    /// The qpos index of the torso angle and its open interval.
    #[serde(default)]
    pub angle: Option<IndexRange>,
    /// `(qpos ++ qvel)[from..]` must lie in this open interval (Hopper: from 2, +-100).
    #[serde(default)]
    pub state: Option<StateRange>,
    /// Every qpos and qvel component finite (Ant).
    #[serde(default)]
    pub finite: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexRange {
    pub qpos: usize,
    pub range: [f64; 2],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateRange {
    pub from: usize,
    pub range: [f64; 2],
}

/// How far a start is put from `qpos0` and rest.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// qpos0 + U(-noise, noise) per component; velocities by `velocity`.
    pub noise: f64,
    pub velocity: VelocityNoise,
}

/// The velocity part of a start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VelocityNoise {
    /// U(-noise, noise) (Hopper, Walker2d).
    Uniform,
    /// noise * N(0, 1) (HalfCheetah, Ant).
    Normal,
}

/// Trial counts of an evaluation (defaults: 100 from S_0 and 100 from S_R).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocomotionEvalConfig {
    pub trials: usize,
    pub in_distribution_trials: usize,
}

struct Shared {
    spec: EnvSpec,
    cfg: LocomotionConfig,
    model: Arc<MjModel>,
    qpos0: Vec<f64>,
    nv: usize,
    /// `dt` of one env step: timestep x frame_skip.
    dt: f64,
    forward_body: Option<usize>,
    groups: Vec<StartGroup>,
}

/// A locomotion robot: the compiled (and possibly rescaled) model, its rules.
pub struct LocomotionWorld {
    shared: Arc<Shared>,
}

/// The kind's builder (see [`crate::registry::KINDS`]).
pub fn build(ctx: &BuildContext) -> Result<Arc<dyn World>, EnvError> {
    let cfg: LocomotionConfig = parse_toml(ctx.path, ctx.text)?;
    let assets = funnel_core::paths::deps_dir().join("assets");
    LocomotionWorld::new(ctx, cfg, &assets).map(|w| Arc::new(w) as Arc<dyn World>)
}

fn check_range(path: &Path, field: &str, r: [f64; 2]) -> Result<(), EnvError> {
    if r[0].is_nan() || r[1].is_nan() || r[0] >= r[1] {
        return Err(invalid(
            path,
            field,
            format!("must be [low, high] with low < high, got {r:?}"),
        ));
    }
    Ok(())
}

impl LocomotionWorld {
    fn new(ctx: &BuildContext, cfg: LocomotionConfig, assets: &Path) -> Result<Self, EnvError> {
        let path = ctx.path;
        if cfg.frame_skip == 0 {
            return Err(invalid(path, "frame_skip", "must be at least 1"));
        }
        if cfg.horizon == 0 {
            return Err(invalid(path, "horizon", "must be at least 1"));
        }
        for (field, v) in [
            ("gravity_scale", cfg.gravity_scale),
            ("mass_scale", cfg.mass_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(path, field, format!("must be positive, got {v}")));
            }
        }
        for (field, v) in [
            (
                "reward.forward_reward_weight",
                cfg.reward.forward_reward_weight,
            ),
            ("reward.ctrl_cost_weight", cfg.reward.ctrl_cost_weight),
            ("reward.healthy_reward", cfg.reward.healthy_reward),
            ("reset.noise", cfg.reset.noise),
            ("robust.noise", cfg.robust.noise),
        ] {
            if !v.is_finite() {
                return Err(invalid(path, field, format!("must be finite, got {v}")));
            }
        }
        for (field, v) in [
            ("reset.noise", cfg.reset.noise),
            ("robust.noise", cfg.robust.noise),
        ] {
            if v < 0.0 {
                return Err(invalid(path, field, format!("must be >= 0, got {v}")));
            }
        }
        if let Some(c) = cfg.observation.clip_qvel
            && (c.is_nan() || c <= 0.0)
        {
            return Err(invalid(
                path,
                "observation.clip_qvel",
                format!("must be positive, got {c}"),
            ));
        }
        if let Some(e) = &cfg.eval
            && (e.trials == 0 || e.in_distribution_trials == 0)
        {
            return Err(invalid(path, "eval", "trial counts must be positive"));
        }
        let xml = crate::build::asset(path, assets, &cfg.model)?;
        let mut model = MjModel::from_xml(&xml).map_err(|e| EnvError::Mujoco {
            id: ctx.id.to_string(),
            message: format!("{}: {e}", xml.display()),
        })?;
        let nq = model.ffi().nq as usize;
        let nv = model.ffi().nv as usize;
        let nu = model.ffi().nu as usize;
        for (i, r) in model.actuator_ctrlrange().iter().enumerate() {
            if *r != [-1.0, 1.0] {
                return Err(invalid(
                    path,
                    "model",
                    format!("actuator {i} has ctrlrange {r:?}; actions are in [-1, 1]"),
                ));
            }
        }
        let h = &cfg.healthy;
        for (field, ix) in [("healthy.z", &h.z), ("healthy.angle", &h.angle)] {
            if let Some(ix) = ix {
                if ix.qpos >= nq {
                    return Err(invalid(
                        path,
                        &format!("{field}.qpos"),
                        format!("{} is not a qpos index (nq = {nq})", ix.qpos),
                    ));
                }
                check_range(path, &format!("{field}.range"), ix.range)?;
            }
        }
        if let Some(s) = &h.state {
            if s.from >= nq + nv {
                return Err(invalid(
                    path,
                    "healthy.state.from",
                    format!("{} is past the state's {} components", s.from, nq + nv),
                ));
            }
            check_range(path, "healthy.state.range", s.range)?;
        }
        if cfg.observation.skip_qpos > nq {
            return Err(invalid(
                path,
                "observation.skip_qpos",
                format!("the model has only {nq} qpos components"),
            ));
        }
        let forward_body = match &cfg.reward.forward_body {
            None => None,
            Some(name) => Some(model.name_to_id(MjtObj::mjOBJ_BODY, name).ok_or_else(|| {
                invalid(
                    path,
                    "reward.forward_body",
                    format!("the MJCF has no body named '{name}'"),
                )
            })?),
        };
        rescale(&mut model, cfg.gravity_scale, cfg.mass_scale);
        let labels = obs_labels(&model, cfg.observation.skip_qpos);
        let dt = model.opt().timestep * cfg.frame_skip as f64;
        let model = Arc::new(model);
        let qpos0 = MjData::new(model.clone()).qpos().to_vec();
        let spec = EnvSpec {
            id: ctx.id.to_string(),
            obs_dim: labels.len(),
            act_dim: nu,
            horizon: cfg.horizon,
            success_rule: SuccessRule::FinalStep,
            obs_labels: labels,
            config_hash: ctx.config_hash.clone(),
        };
        Ok(Self {
            shared: Arc::new(Shared {
                spec,
                cfg,
                model,
                qpos0,
                nv,
                dt,
                forward_body,
                groups: vec![StartGroup {
                    label: "perturbed".into(),
                    cell: None,
                }],
            }),
        })
    }

    /// The duration of one env step (seconds).
    pub fn dt(&self) -> f64 {
        self.shared.dt
    }

    /// The compiled model (after the dynamics scaling).
    pub fn model(&self) -> &Arc<MjModel> {
        &self.shared.model
    }

    fn start_with(&self, noise: &NoiseConfig, rng: &mut Rng) -> StartState {
        let s = &self.shared;
        let n = noise.noise;
        let uniform = |rng: &mut Rng| {
            if n > 0.0 {
                rng.random_range(-n..n)
            } else {
                0.0
            }
        };
        let qpos = s.qpos0.iter().map(|q| q + uniform(rng)).collect();
        let qvel = (0..s.nv)
            .map(|_| match noise.velocity {
                VelocityNoise::Uniform => uniform(rng),
                VelocityNoise::Normal => n * rng.sample::<f64, _>(StandardNormal),
            })
            .collect();
        StartState { qpos, qvel }
    }
}

/// Scales gravity, and every body's mass and inertia, then recomputes the model's constants.
fn rescale(model: &mut MjModel, gravity_scale: f64, mass_scale: f64) {
    if gravity_scale != 1.0 {
        for g in model.opt_mut().gravity.iter_mut() {
            *g *= gravity_scale;
        }
    }
    if mass_scale != 1.0 {
        for m in model.body_mass_mut() {
            *m *= mass_scale;
        }
        for inertia in model.body_inertia_mut() {
            for i in inertia.iter_mut() {
                *i *= mass_scale;
            }
        }
        let mut data = MjData::new(&mut *model);
        data.set_const();
    }
}

/// `qpos[skip..]` by joint name (free joints: `_x.._qz`), then `v_` + each dof's name.
fn obs_labels(model: &MjModel, skip: usize) -> Vec<String> {
    let njnt = model.ffi().njnt as usize;
    let mut qpos = Vec::new();
    let mut qvel = Vec::new();
    for j in 0..njnt {
        let name = model
            .id_to_name(MjtObj::mjOBJ_JOINT, j)
            .map_or_else(|| format!("joint{j}"), str::to_string);
        match model.jnt_type()[j] {
            MjtJoint::mjJNT_FREE => {
                for c in ["x", "y", "z", "qw", "qx", "qy", "qz"] {
                    qpos.push(format!("{name}_{c}"));
                }
                for c in ["vx", "vy", "vz", "wx", "wy", "wz"] {
                    qvel.push(format!("{name}_{c}"));
                }
            }
            MjtJoint::mjJNT_BALL => {
                for c in ["qw", "qx", "qy", "qz"] {
                    qpos.push(format!("{name}_{c}"));
                }
                for c in ["wx", "wy", "wz"] {
                    qvel.push(format!("{name}_{c}"));
                }
            }
            _ => {
                qpos.push(name.clone());
                qvel.push(format!("v_{name}"));
            }
        }
    }
    qpos.into_iter().skip(skip).chain(qvel).collect()
}

impl World for LocomotionWorld {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn make_env(&self) -> Box<dyn Env> {
        Box::new(LocomotionEnv {
            shared: self.shared.clone(),
            data: MjData::new(self.shared.model.clone()),
            t: 0,
        })
    }

    fn sample_train_start(&self, rng: &mut Rng) -> StartState {
        self.start_with(&self.shared.cfg.reset, rng)
    }

    fn robust_groups(&self) -> &[StartGroup] {
        &self.shared.groups
    }

    fn sample_robust_start(&self, group: usize, rng: &mut Rng) -> StartState {
        assert!(
            group < self.shared.groups.len(),
            "S_R group {group} out of range"
        );
        self.start_with(&self.shared.cfg.robust, rng)
    }

    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.shared.spec.obs_dim;
        (vec![f32::MIN; n], vec![f32::MAX; n])
    }

    fn eval_trials(&self) -> EvalTrials {
        match &self.shared.cfg.eval {
            Some(e) => EvalTrials {
                per_group: e.trials,
                in_distribution: e.in_distribution_trials,
            },
            None => EvalTrials {
                per_group: 100,
                in_distribution: 100,
            },
        }
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One locomotion episode.
pub struct LocomotionEnv {
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    t: usize,
}

impl LocomotionEnv {
    fn forward_position(&self) -> f64 {
        match self.shared.forward_body {
            Some(b) => self.data.xpos()[b][0],
            None => self.data.qpos()[0],
        }
    }

    /// gymnasium's `is_healthy` for this robot.
    pub fn healthy(&self) -> bool {
        let h = &self.shared.cfg.healthy;
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let inside = |v: f64, r: [f64; 2]| r[0] < v && v < r[1];
        if h.finite && !qpos.iter().chain(qvel).all(|v| v.is_finite()) {
            return false;
        }
        if let Some(z) = &h.z
            && !inside(qpos[z.qpos], z.range)
        {
            return false;
        }
        if let Some(a) = &h.angle
            && !inside(qpos[a.qpos], a.range)
        {
            return false;
        }
        if let Some(s) = &h.state
            && !qpos
                .iter()
                .chain(qvel)
                .skip(s.from)
                .all(|&v| inside(v, s.range))
        {
            return false;
        }
        true
    }
}

impl Env for LocomotionEnv {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn reset(&mut self, start: &StartState) -> Vec<f32> {
        start.load_into(&mut self.data);
        self.t = 0;
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let s = &self.shared;
        let mut ctrl_cost = 0.0;
        for (i, c) in self.data.ctrl_mut().iter_mut().enumerate() {
            *c = action.get(i).copied().map_or(0.0, clip_action);
            ctrl_cost += *c * *c;
        }
        let before = self.forward_position();
        for _ in 0..s.cfg.frame_skip {
            self.data.step();
        }
        let velocity = (self.forward_position() - before) / s.dt;
        self.t += 1;
        let healthy = self.healthy();
        let r = &s.cfg.reward;
        let reward = r.forward_reward_weight * velocity
            + if healthy { r.healthy_reward } else { 0.0 }
            - r.ctrl_cost_weight * ctrl_cost;
        let terminated = s.cfg.healthy.terminate_when_unhealthy && !healthy;
        Step {
            obs: self.observe(),
            reward,
            success: healthy,
            terminated,
            done: terminated || self.t >= s.spec.horizon,
        }
    }

    fn success(&self) -> bool {
        self.healthy()
    }

    fn observe(&self) -> Vec<f32> {
        let s = &self.shared;
        let qpos = &self.data.qpos()[s.cfg.observation.skip_qpos..];
        let clip = s.cfg.observation.clip_qvel.unwrap_or(f64::INFINITY);
        let qvel = self.data.qvel().iter().map(|v| v.clamp(-clip, clip));
        qpos.iter().copied().chain(qvel).map(|v| v as f32).collect()
    }

    fn t(&self) -> usize {
        self.t
    }
}
