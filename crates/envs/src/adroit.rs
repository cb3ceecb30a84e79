//! Adroit Relocate: the 24-DoF Shadow hand on a 6-DoF arm (30 position actuators) moves a
//! ball to a target in the air. The gymnasium-robotics MJCF (loaded from where setup unpacked
//! it) with that env's actuator changes, and the BMIL paper's fixed ball and target.
//!
//! As in gymnasium-robotics' `AdroitHandRelocateEnv`:
//! ```text
//! model:  wrist actuators (A_WRJ1..A_WRJ0) gain 10, bias -10 x qpos;
//!         finger actuators (A_FFJ3..A_THJ0) gain 1, bias -1 x qpos
//! step:   ctrl = mean(ctrlrange) + clip(a, -1, 1) * half-width(ctrlrange); frame_skip mj_steps
//! obs:    qpos[..nq-6] (the hand's 30), palm - ball, palm - target, ball - target
//! ```
//! with palm = site `S_grasp`, ball = body `Object` (its frame), target = site `target`.
//! The reference's changes: the ball's body at `object_xy` (the Python env draws it), the
//! target at `target`, success = ||ball - target|| < `success_distance`, first hit.
//! S_0 is the model's initial state; S_R adds U(-noise, noise) to every qpos (ball included),
//! qvel untouched.

use std::path::Path;
use std::sync::Arc;

use funnel_core::seed::Rng;
use mujoco_rs::prelude::{MjData, MjModel, MjSpec, MjtObjBase as MjtObj, SpecElement};
use rand::Rng as _;
use serde::Deserialize;

use crate::build::{BuildContext, id_of, invalid, parse_toml};
use crate::types::clip_action;
use crate::{
    EnvError, EnvSpec, EvalTrials, Landmark, StartGroup, StartState, Step, SuccessRule, World,
};

/// Names in the gymnasium-robotics Adroit relocate assets.
const PALM_SITE: &str = "S_grasp";
const TARGET_SITE: &str = "target";
const OBJECT_BODY: &str = "Object";
/// The ball's slide joints: the S_R scatter plots their displacement.
const OBJECT_SLIDES: [&str; 2] = ["OBJTx", "OBJTy"];
/// qpos components after the hand's (the ball's six joints): not observed.
const OBJECT_QPOS: usize = 6;
/// Actuator ranges whose gain and bias gymnasium-robotics sets: (first, last, gain).
const GAINS: [(&str, &str, f64); 2] = [("A_WRJ1", "A_WRJ0", 10.0), ("A_FFJ3", "A_THJ0", 1.0)];

/// `configs/envs/<id>.toml` of kind `adroit-relocate`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdroitConfig {
    pub kind: String,
    pub description: String,
    /// The MJCF file, relative to `.deps/assets` (setup unpacks gymnasium-robotics there).
    pub model: String,
    pub horizon: usize,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// Where the ball's body is put (x, y; z as in the MJCF).
    pub object_xy: [f64; 2],
    /// Where the target site is put.
    pub target: [f64; 3],
    /// Success when ||ball - target|| < this (first hit).
    pub success_distance: f64,
    pub robust: AdroitRobust,
    pub eval: AdroitEval,
}

/// S_R: noise on the initial joint positions.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdroitRobust {
    /// U(-noise, noise) added to every qpos component.
    pub qpos_noise: f64,
}

/// The evaluation protocol's trial counts (evaluation.md: 1,000 over S_R and from S_0).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdroitEval {
    pub trials: usize,
    pub in_distribution_trials: usize,
}

struct Shared {
    spec: EnvSpec,
    cfg: AdroitConfig,
    model: Arc<MjModel>,
    palm: usize,
    target: usize,
    object: usize,
    /// qpos addresses of the ball's x and y slides.
    slides: [usize; 2],
    /// Per actuator: the middle and half-width of its ctrlrange.
    act_mid: Vec<f64>,
    act_half: Vec<f64>,
    start: StartState,
    groups: Vec<StartGroup>,
}

/// The Relocate task: shared model, the fixed ball, target and start.
pub struct AdroitWorld {
    shared: Arc<Shared>,
}

/// The kind's builder (see [`crate::registry::KINDS`]).
pub fn build(ctx: &BuildContext) -> Result<Arc<dyn World>, EnvError> {
    let cfg: AdroitConfig = parse_toml(ctx.path, ctx.text)?;
    let assets = funnel_core::paths::deps_dir().join("assets");
    AdroitWorld::new(ctx, cfg, &assets).map(|w| Arc::new(w) as Arc<dyn World>)
}

impl AdroitWorld {
    fn new(ctx: &BuildContext, cfg: AdroitConfig, assets: &Path) -> Result<Self, EnvError> {
        let path = ctx.path;
        for (field, ok) in [
            ("horizon", cfg.horizon > 0),
            ("frame_skip", cfg.frame_skip > 0),
            (
                "success_distance",
                cfg.success_distance.is_finite() && cfg.success_distance > 0.0,
            ),
            ("eval.trials", cfg.eval.trials > 0),
            (
                "eval.in_distribution_trials",
                cfg.eval.in_distribution_trials > 0,
            ),
        ] {
            if !ok {
                return Err(invalid(path, field, "must be positive"));
            }
        }
        if !(cfg.robust.qpos_noise.is_finite() && cfg.robust.qpos_noise >= 0.0) {
            return Err(invalid(
                path,
                "robust.qpos_noise",
                "must be finite and >= 0",
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&cfg.object_xy) {
            return Err(invalid(path, "object_xy", "must be finite"));
        }
        if !finite(&cfg.target) {
            return Err(invalid(path, "target", "must be finite"));
        }
        let xml = crate::build::asset(path, assets, &cfg.model)?;
        let mujoco_error = |e: &dyn std::fmt::Display| EnvError::Mujoco {
            id: ctx.id.to_string(),
            message: format!("{}: {e}", xml.display()),
        };
        let mut mjcf = MjSpec::from_xml(&xml).map_err(|e| mujoco_error(&e))?;
        // gymnasium-robotics' actuator changes, over each range of actuators in order
        for (first, last, gain) in GAINS {
            let mut inside = false;
            let mut changed = 0;
            for actuator in mjcf.actuator_iter_mut() {
                inside |= actuator.name() == first;
                if inside {
                    actuator.gainprm_mut()[..3].copy_from_slice(&[gain, 0.0, 0.0]);
                    actuator.biasprm_mut()[..3].copy_from_slice(&[0.0, -gain, 0.0]);
                    changed += 1;
                    if actuator.name() == last {
                        break;
                    }
                }
            }
            if changed == 0 {
                return Err(invalid(
                    path,
                    "model",
                    format!("the MJCF has no actuator named '{first}'"),
                ));
            }
        }
        let mut model = mjcf.compile().map_err(|e| mujoco_error(&e))?;
        let nq = model.ffi().nq as usize;
        if nq <= OBJECT_QPOS {
            return Err(invalid(
                path,
                "model",
                format!("{nq} qpos components: no hand before the ball's {OBJECT_QPOS}"),
            ));
        }
        let palm = id_of(&model, path, MjtObj::mjOBJ_SITE, PALM_SITE)?;
        let target = id_of(&model, path, MjtObj::mjOBJ_SITE, TARGET_SITE)?;
        let object = id_of(&model, path, MjtObj::mjOBJ_BODY, OBJECT_BODY)?;
        let mut slides = [0; 2];
        for (s, name) in slides.iter_mut().zip(OBJECT_SLIDES) {
            let j = id_of(&model, path, MjtObj::mjOBJ_JOINT, name)?;
            *s = model.jnt_qposadr()[j] as usize;
        }
        let z = model.body_pos()[object][2];
        model.body_pos_mut()[object] = [cfg.object_xy[0], cfg.object_xy[1], z];
        model.site_pos_mut()[target] = cfg.target;
        let (act_mid, act_half): (Vec<f64>, Vec<f64>) = model
            .actuator_ctrlrange()
            .iter()
            .map(|r| (0.5 * (r[0] + r[1]), 0.5 * (r[1] - r[0])))
            .unzip();
        let labels = obs_labels(&model, nq - OBJECT_QPOS);
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let start = StartState {
            qpos: data.qpos().to_vec(),
            qvel: data.qvel().to_vec(),
        };
        let spec = EnvSpec {
            id: ctx.id.to_string(),
            obs_dim: labels.len(),
            act_dim: act_mid.len(),
            horizon: cfg.horizon,
            success_rule: SuccessRule::FirstHit,
            obs_labels: labels,
            config_hash: ctx.config_hash.clone(),
        };
        Ok(Self {
            shared: Arc::new(Shared {
                spec,
                cfg,
                model,
                palm,
                target,
                object,
                slides,
                act_mid,
                act_half,
                start,
                groups: vec![StartGroup {
                    label: "hand".into(),
                    cell: None,
                }],
            }),
        })
    }

    /// The ball's position and the target's, in the world, at `start`.
    pub fn object_and_target(&self, start: &StartState) -> ([f64; 3], [f64; 3]) {
        let s = &self.shared;
        let mut data = MjData::new(s.model.clone());
        start.load_into(&mut data);
        (data.xpos()[s.object], data.site_xpos()[s.target])
    }
}

/// The hand's joint names, then the three difference vectors.
fn obs_labels(model: &MjModel, hand_qpos: usize) -> Vec<String> {
    let mut labels = vec![String::new(); hand_qpos];
    for j in 0..model.ffi().njnt as usize {
        let adr = model.jnt_qposadr()[j] as usize;
        if adr < hand_qpos {
            labels[adr] = model
                .id_to_name(MjtObj::mjOBJ_JOINT, j)
                .map_or_else(|| format!("qpos{adr}"), str::to_string);
        }
    }
    for (i, l) in labels.iter_mut().enumerate() {
        if l.is_empty() {
            *l = format!("qpos{i}");
        }
    }
    for what in ["palm_object", "palm_target", "object_target"] {
        labels.extend(["x", "y", "z"].map(|c| format!("{what}_{c}")));
    }
    labels
}

impl World for AdroitWorld {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn make_env(&self) -> Box<dyn crate::Env> {
        Box::new(AdroitEnv {
            shared: self.shared.clone(),
            data: MjData::new(self.shared.model.clone()),
            t: 0,
        })
    }

    fn sample_train_start(&self, _rng: &mut Rng) -> StartState {
        self.shared.start.clone()
    }

    fn robust_groups(&self) -> &[StartGroup] {
        &self.shared.groups
    }

    fn sample_robust_start(&self, group: usize, rng: &mut Rng) -> StartState {
        assert!(
            group < self.shared.groups.len(),
            "S_R group {group} out of range"
        );
        let noise = self.shared.cfg.robust.qpos_noise;
        let mut start = self.shared.start.clone();
        if noise > 0.0 {
            for q in &mut start.qpos {
                *q += rng.random_range(-noise..noise);
            }
        }
        start
    }

    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.shared.spec.obs_dim;
        (vec![f32::MIN; n], vec![f32::MAX; n])
    }

    fn eval_trials(&self) -> EvalTrials {
        let e = &self.shared.cfg.eval;
        EvalTrials {
            per_group: e.trials,
            in_distribution: e.in_distribution_trials,
        }
    }

    /// The ball's displacement in x and y (its slide joints) from where S_0 puts it.
    fn start_point(&self, start: &StartState) -> Option<[f64; 2]> {
        let s = &self.shared;
        Some([
            start.qpos[s.slides[0]] - s.start.qpos[s.slides[0]],
            start.qpos[s.slides[1]] - s.start.qpos[s.slides[1]],
        ])
    }

    fn start_point_caption(&self) -> &str {
        "ball displacement xy"
    }

    fn landmarks(&self) -> Vec<Landmark> {
        vec![Landmark {
            label: "ball at S_0".into(),
            xy: [0.0, 0.0],
        }]
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One Relocate episode.
pub struct AdroitEnv {
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    t: usize,
}

impl AdroitEnv {
    fn distance(&self) -> f64 {
        let s = &self.shared;
        let o = self.data.xpos()[s.object];
        let g = self.data.site_xpos()[s.target];
        (0..3).map(|i| (o[i] - g[i]).powi(2)).sum::<f64>().sqrt()
    }
}

impl crate::Env for AdroitEnv {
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
        for (i, ctrl) in self.data.ctrl_mut().iter_mut().enumerate() {
            let a = action.get(i).copied().map_or(0.0, clip_action);
            *ctrl = s.act_mid[i] + a * s.act_half[i];
        }
        for _ in 0..s.cfg.frame_skip {
            self.data.step();
        }
        self.t += 1;
        let success = self.success();
        Step {
            obs: self.observe(),
            // the sparse reward of gymnasium-robotics (funnel's methods do not use it)
            reward: if success { 10.0 } else { -0.1 },
            success,
            terminated: success,
            done: success || self.t >= s.spec.horizon,
        }
    }

    fn success(&self) -> bool {
        self.distance() < self.shared.cfg.success_distance
    }

    fn observe(&self) -> Vec<f32> {
        let s = &self.shared;
        let qpos = self.data.qpos();
        let palm = self.data.site_xpos()[s.palm];
        let object = self.data.xpos()[s.object];
        let target = self.data.site_xpos()[s.target];
        let hand = qpos.len() - OBJECT_QPOS;
        let mut obs = Vec::with_capacity(s.spec.obs_dim);
        obs.extend(qpos[..hand].iter().map(|&v| v as f32));
        for (a, b) in [(palm, object), (palm, target), (object, target)] {
            obs.extend((0..3).map(|i| (a[i] - b[i]) as f32));
        }
        obs
    }

    fn t(&self) -> usize {
        self.t
    }
}
