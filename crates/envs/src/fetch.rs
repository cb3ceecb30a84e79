//! The Fetch Push and PickAndPlace tasks: the gymnasium-robotics MJCF and meshes (loaded from
//! where setup unpacked them), a mocap-driven end effector and the BMIL paper's fixed object
//! and goal placement.
//!
//! One step, as in gymnasium-robotics:
//! ```text
//! a = clip(action, -1, 1)
//! finger actuators: ctrl = a3 (position actuators: qpos + a3); a3 = 0 if the gripper is blocked
//! mocap = xpos(gripper_link) + action_scale * a[0..3]; mocap quat = xquat(gripper_link) + q
//! `substeps` physics steps; blocked gripper: fingers set to 0, then mj_forward
//! ```
//! The observation (25) is read from the data as the steps leave it (for an unblocked gripper
//! the kinematics are those MuJoCo computed in the last substep, exactly like the reference).
//!
//! World setup: the initial joint values, the weld reset to the identity, the mocap moved to
//! `grip + setup_gripper_offset` and `setup_steps` x `substeps` physics steps; the gripper
//! position after that is the origin of the object, goal and S_R offsets.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use funnel_core::seed::Rng;
use mujoco_rs::prelude::{MjData, MjModel, MjSpec, MjtBias, MjtEq, MjtObjBase as MjtObj, MjtTrn};
use rand::Rng as _;
use serde::Deserialize;

use crate::build::{BuildContext, id_of, invalid, parse_toml};
use crate::types::clip_action;
use crate::{
    EnvError, EnvSpec, EvalTrials, Landmark, StartGroup, StartState, Step, SuccessRule, World,
};

/// Names in the gymnasium-robotics Fetch assets.
const GRIP_SITE: &str = "robot0:grip";
const OBJECT_SITE: &str = "object0";
const OBJECT_JOINT: &str = "object0:joint";
const GRIPPER_BODY: &str = "robot0:gripper_link";
const MOCAP_BODY: &str = "robot0:mocap";
const FINGER_JOINTS: [&str; 2] = [
    "robot0:l_gripper_finger_joint",
    "robot0:r_gripper_finger_joint",
];

/// The 25 observation components, in order.
pub const OBS_LABELS: [&str; 25] = [
    "grip_x",
    "grip_y",
    "grip_z",
    "object_x",
    "object_y",
    "object_z",
    "rel_x",
    "rel_y",
    "rel_z",
    "finger_r",
    "finger_l",
    "object_rot_x",
    "object_rot_y",
    "object_rot_z",
    "object_velp_x",
    "object_velp_y",
    "object_velp_z",
    "object_velr_x",
    "object_velr_y",
    "object_velr_z",
    "grip_velp_x",
    "grip_velp_y",
    "grip_velp_z",
    "finger_vel_r",
    "finger_vel_l",
];

/// `configs/envs/<id>.toml` of kind `fetch`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FetchConfig {
    pub kind: String,
    pub description: String,
    /// The MJCF file, relative to `.deps/assets` (setup unpacks gymnasium-robotics there).
    pub model: String,
    pub horizon: usize,
    /// Physics steps per env step (timestep from the MJCF).
    pub substeps: usize,
    /// Fingers held at 0 after every step, finger actions ignored (Push).
    pub block_gripper: bool,
    /// Metres of end-effector motion per unit action.
    pub action_scale: f64,
    /// Success when ||object - goal|| < this at the last step.
    pub distance_threshold: f64,
    /// Joint values set before setup (joint name -> its qpos values).
    pub initial_qpos: BTreeMap<String, Vec<f64>>,
    /// The setup's mocap target relative to the grip site.
    pub setup_gripper_offset: [f64; 3],
    /// The fixed end-effector orientation added to the body quaternion (w, x, y, z).
    pub gripper_quat: [f64; 4],
    /// Env steps of `substeps` physics steps during setup.
    pub setup_steps: usize,
    /// Object xy = initial gripper xy + this.
    pub object_offset: [f64; 2],
    /// Goal xy = initial gripper xy + this.
    pub goal_offset: [f64; 2],
    /// Goal z = the object's resting height + this (0.2 puts the PickAndPlace goal in the air).
    pub goal_height: f64,
    pub robust: RobustConfig,
    pub eval: FetchEvalConfig,
}

/// The evaluation protocol's trial counts (evaluation.md: 10,000 over S_R, 1,000 from S_0).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FetchEvalConfig {
    pub trials: usize,
    pub in_distribution_trials: usize,
}

/// The S_R gripper sampler.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustConfig {
    /// Gripper start = initial gripper xy + U(-range, range) per axis.
    pub range: [f64; 2],
    /// Added to the initial gripper z.
    pub lift: f64,
    /// Env steps of `substeps` physics steps with the mocap at the new start.
    pub settle_steps: usize,
}

/// Model indices the env needs, resolved once.
#[derive(Debug, Clone)]
struct Ids {
    grip_site: usize,
    object_site: usize,
    object_qpos: usize,
    gripper_body: usize,
    mocap: usize,
    /// qpos/qvel addresses of the robot's joints (names starting with `robot`), in id order.
    robot_qpos: Vec<usize>,
    robot_qvel: Vec<usize>,
    finger_qpos: [usize; 2],
    /// Per actuator: the qpos address it is relative to (position actuators), or None.
    actuator_base: Vec<Option<usize>>,
}

struct Shared {
    spec: EnvSpec,
    cfg: FetchConfig,
    model: Arc<MjModel>,
    ids: Ids,
    nv: usize,
    /// The state right after setup (the object where `initial_qpos` put it).
    setup: StartState,
    /// The setup state with the object at its fixed place: S_0.
    start: StartState,
    initial_gripper: [f64; 3],
    object_xy: [f64; 2],
    goal: [f64; 3],
    groups: Vec<StartGroup>,
}

/// A Fetch task: shared model, the fixed start, object and goal.
pub struct FetchWorld {
    shared: Arc<Shared>,
}

/// The kind's builder (see [`crate::registry::KINDS`]).
pub fn build(ctx: &BuildContext) -> Result<Arc<dyn World>, EnvError> {
    let cfg: FetchConfig = parse_toml(ctx.path, ctx.text)?;
    let assets = funnel_core::paths::deps_dir().join("assets");
    FetchWorld::new(ctx, cfg, &assets).map(|w| Arc::new(w) as Arc<dyn World>)
}

impl FetchWorld {
    fn new(ctx: &BuildContext, cfg: FetchConfig, assets: &Path) -> Result<Self, EnvError> {
        let path = ctx.path;
        for (field, ok) in [
            ("horizon", cfg.horizon > 0),
            ("substeps", cfg.substeps > 0),
            ("action_scale", cfg.action_scale > 0.0),
            ("distance_threshold", cfg.distance_threshold > 0.0),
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
        if !cfg.robust.range.iter().all(|r| r.is_finite() && *r >= 0.0) {
            return Err(invalid(path, "robust.range", "must be finite and >= 0"));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for (field, values) in [
            ("action_scale", vec![cfg.action_scale]),
            ("distance_threshold", vec![cfg.distance_threshold]),
            ("setup_gripper_offset", cfg.setup_gripper_offset.to_vec()),
            ("gripper_quat", cfg.gripper_quat.to_vec()),
            ("object_offset", cfg.object_offset.to_vec()),
            ("goal_offset", cfg.goal_offset.to_vec()),
            ("goal_height", vec![cfg.goal_height]),
            ("robust.lift", vec![cfg.robust.lift]),
        ] {
            if !finite(&values) {
                return Err(invalid(path, field, "must be finite"));
            }
        }
        for (name, values) in &cfg.initial_qpos {
            if !finite(values) {
                return Err(invalid(
                    path,
                    &format!("initial_qpos.{name}"),
                    "must be finite",
                ));
            }
        }
        let xml = crate::build::asset(path, assets, &cfg.model)?;
        let mujoco_error = |e: &dyn std::fmt::Debug| EnvError::Mujoco {
            id: ctx.id.to_string(),
            message: format!("{}: {e:?}", xml.display()),
        };
        let mut mjcf = MjSpec::from_xml(&xml).map_err(|e| mujoco_error(&e))?;
        // the welds start at the identity (the mocap is the welded body's target pose)
        for eq in mjcf.equality_iter_mut() {
            if eq.type_() == MjtEq::mjEQ_WELD {
                eq.data_mut()[..10]
                    .copy_from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
            }
        }
        let model = mjcf.compile().map_err(|e| mujoco_error(&e))?;
        let ids = resolve_ids(&model, path)?;
        let mut qpos_at = Vec::new();
        for (name, values) in &cfg.initial_qpos {
            let j = id_of(&model, path, MjtObj::mjOBJ_JOINT, name)?;
            let width = joint_width(&model, j);
            if values.len() != width {
                return Err(invalid(
                    path,
                    &format!("initial_qpos.{name}"),
                    format!("joint has {width} qpos values, got {}", values.len()),
                ));
            }
            qpos_at.push((model.jnt_qposadr()[j] as usize, values.clone()));
        }
        let nv = model.ffi().nv as usize;
        let model = Arc::new(model);

        // setup: initial joints, mocap at the setup target, settle
        let mut data = MjData::new(model.clone());
        for (adr, values) in &qpos_at {
            data.qpos_mut()[*adr..*adr + values.len()].copy_from_slice(values);
        }
        data.forward();
        let grip = data.site_xpos()[ids.grip_site];
        let target: [f64; 3] = std::array::from_fn(|i| grip[i] + cfg.setup_gripper_offset[i]);
        data.mocap_pos_mut()[ids.mocap] = target;
        data.mocap_quat_mut()[ids.mocap] = cfg.gripper_quat;
        for _ in 0..cfg.setup_steps * cfg.substeps {
            data.step();
        }
        let initial_gripper = data.site_xpos()[ids.grip_site];
        let height = data.site_xpos()[ids.object_site][2];
        let object_xy = [
            initial_gripper[0] + cfg.object_offset[0],
            initial_gripper[1] + cfg.object_offset[1],
        ];
        let goal = [
            initial_gripper[0] + cfg.goal_offset[0],
            initial_gripper[1] + cfg.goal_offset[1],
            height + cfg.goal_height,
        ];
        let setup = StartState {
            qpos: data.qpos().to_vec(),
            qvel: data.qvel().to_vec(),
        };
        let mut start = setup.clone();
        start.qpos[ids.object_qpos] = object_xy[0];
        start.qpos[ids.object_qpos + 1] = object_xy[1];
        let spec = EnvSpec {
            id: ctx.id.to_string(),
            obs_dim: OBS_LABELS.len(),
            act_dim: 4,
            horizon: cfg.horizon,
            success_rule: SuccessRule::FinalStep,
            obs_labels: OBS_LABELS.iter().map(|s| s.to_string()).collect(),
            config_hash: ctx.config_hash.clone(),
        };
        Ok(Self {
            shared: Arc::new(Shared {
                spec,
                cfg,
                model,
                ids,
                nv,
                setup,
                start,
                initial_gripper,
                object_xy,
                goal,
                groups: vec![StartGroup {
                    label: "table".into(),
                    cell: None,
                }],
            }),
        })
    }

    /// The grip site after setup (the origin of every offset).
    pub fn initial_gripper(&self) -> [f64; 3] {
        self.shared.initial_gripper
    }

    /// Where the object starts (xy).
    pub fn object_xy(&self) -> [f64; 2] {
        self.shared.object_xy
    }

    /// The fixed goal.
    pub fn goal(&self) -> [f64; 3] {
        self.shared.goal
    }

    /// The success distance.
    pub fn distance_threshold(&self) -> f64 {
        self.shared.cfg.distance_threshold
    }

    /// Whether the fingers are blocked (Push).
    pub fn block_gripper(&self) -> bool {
        self.shared.cfg.block_gripper
    }

    /// The S_R start whose gripper target is the initial gripper + `(dx, dy)` (+ the lift):
    /// from the setup state, the mocap is moved there and the arm settles; then the object is
    /// put at its fixed place.
    pub fn robust_start_at(&self, offset: [f64; 2]) -> StartState {
        let s = &self.shared;
        let mut data = MjData::new(s.model.clone());
        s.setup.load_into(&mut data);
        let g = s.initial_gripper;
        data.mocap_pos_mut()[s.ids.mocap] =
            [g[0] + offset[0], g[1] + offset[1], g[2] + s.cfg.robust.lift];
        data.mocap_quat_mut()[s.ids.mocap] = s.cfg.gripper_quat;
        for _ in 0..s.cfg.robust.settle_steps * s.cfg.substeps {
            data.step();
        }
        if s.cfg.block_gripper {
            for &adr in &s.ids.finger_qpos {
                data.qpos_mut()[adr] = 0.0;
            }
            data.forward();
        }
        let mut qpos = data.qpos().to_vec();
        qpos[s.ids.object_qpos] = s.object_xy[0];
        qpos[s.ids.object_qpos + 1] = s.object_xy[1];
        StartState {
            qpos,
            qvel: data.qvel().to_vec(),
        }
    }

    /// The grip site position of a start state (forward kinematics).
    pub fn gripper_position(&self, start: &StartState) -> [f64; 3] {
        let mut data = MjData::new(self.shared.model.clone());
        start.load_into(&mut data);
        data.site_xpos()[self.shared.ids.grip_site]
    }
}

fn joint_width(model: &MjModel, joint: usize) -> usize {
    use mujoco_rs::prelude::MjtJoint;
    match model.jnt_type()[joint] {
        MjtJoint::mjJNT_FREE => 7,
        MjtJoint::mjJNT_BALL => 4,
        _ => 1,
    }
}

fn resolve_ids(model: &MjModel, path: &Path) -> Result<Ids, EnvError> {
    let joint = |name| id_of(model, path, MjtObj::mjOBJ_JOINT, name);
    let mocap_body = id_of(model, path, MjtObj::mjOBJ_BODY, MOCAP_BODY)?;
    let mocap = usize::try_from(model.body_mocapid()[mocap_body]).map_err(|_| {
        invalid(
            path,
            "model",
            format!("body '{MOCAP_BODY}' is not a mocap body"),
        )
    })?;
    let njnt = model.ffi().njnt as usize;
    let mut robot_qpos = Vec::new();
    let mut robot_qvel = Vec::new();
    for j in 0..njnt {
        let is_robot = model
            .id_to_name(MjtObj::mjOBJ_JOINT, j)
            .is_some_and(|n| n.starts_with("robot"));
        if is_robot {
            robot_qpos.push(model.jnt_qposadr()[j] as usize);
            robot_qvel.push(model.jnt_dofadr()[j] as usize);
        }
    }
    if robot_qpos.len() < 2 {
        return Err(invalid(
            path,
            "model",
            "the MJCF has fewer than two robot joints",
        ));
    }
    let nu = model.ffi().nu as usize;
    let mut actuator_base = Vec::with_capacity(nu);
    for i in 0..nu {
        if model.actuator_biastype()[i] == MjtBias::mjBIAS_NONE {
            actuator_base.push(None);
            continue;
        }
        // a position actuator's target is relative to the qpos of the joint it drives
        let joint = usize::try_from(model.actuator_trnid()[i][0])
            .ok()
            .filter(|&j| model.actuator_trntype()[i] == MjtTrn::mjTRN_JOINT && j < njnt)
            .ok_or_else(|| {
                invalid(
                    path,
                    "model",
                    format!("actuator {i} has a bias but does not drive a joint"),
                )
            })?;
        actuator_base.push(Some(model.jnt_qposadr()[joint] as usize));
    }
    Ok(Ids {
        grip_site: id_of(model, path, MjtObj::mjOBJ_SITE, GRIP_SITE)?,
        object_site: id_of(model, path, MjtObj::mjOBJ_SITE, OBJECT_SITE)?,
        object_qpos: model.jnt_qposadr()[joint(OBJECT_JOINT)?] as usize,
        gripper_body: id_of(model, path, MjtObj::mjOBJ_BODY, GRIPPER_BODY)?,
        mocap,
        robot_qpos,
        robot_qvel,
        finger_qpos: [
            model.jnt_qposadr()[joint(FINGER_JOINTS[0])?] as usize,
            model.jnt_qposadr()[joint(FINGER_JOINTS[1])?] as usize,
        ],
        actuator_base,
    })
}

impl World for FetchWorld {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn make_env(&self) -> Box<dyn crate::Env> {
        Box::new(FetchEnv {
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
        let r = self.shared.cfg.robust.range;
        let offset = [
            if r[0] > 0.0 {
                rng.random_range(-r[0]..r[0])
            } else {
                0.0
            },
            if r[1] > 0.0 {
                rng.random_range(-r[1]..r[1])
            } else {
                0.0
            },
        ];
        self.robust_start_at(offset)
    }

    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        (
            vec![f32::MIN; OBS_LABELS.len()],
            vec![f32::MAX; OBS_LABELS.len()],
        )
    }

    fn eval_trials(&self) -> EvalTrials {
        let e = &self.shared.cfg.eval;
        EvalTrials {
            per_group: e.trials,
            in_distribution: e.in_distribution_trials,
        }
    }

    fn start_point(&self, start: &StartState) -> Option<[f64; 2]> {
        let p = self.gripper_position(start);
        Some([p[0], p[1]])
    }

    fn start_point_caption(&self) -> &str {
        "gripper start xy"
    }

    /// The object's position and the goal's.
    fn task_goal(&self) -> Option<crate::TaskGoal> {
        Some(crate::TaskGoal {
            indices: vec![3, 4, 5],
            labels: OBS_LABELS[3..6].iter().map(|l| l.to_string()).collect(),
            value: self.shared.goal.iter().map(|&v| v as f32).collect(),
        })
    }

    fn landmarks(&self) -> Vec<Landmark> {
        let s = &self.shared;
        let g = s.initial_gripper;
        vec![
            Landmark {
                label: "start".into(),
                xy: [g[0], g[1]],
            },
            Landmark {
                label: "object".into(),
                xy: s.object_xy,
            },
            Landmark {
                label: "goal".into(),
                xy: [s.goal[0], s.goal[1]],
            },
        ]
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One Fetch episode.
pub struct FetchEnv {
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    t: usize,
}

/// Euler angles of a row-major rotation matrix (the convention of gymnasium-robotics'
/// `rotations.mat2euler`).
pub fn mat2euler(m: &[f64; 9]) -> [f64; 3] {
    let at = |r: usize, c: usize| m[3 * r + c];
    let cy = (at(2, 2) * at(2, 2) + at(1, 2) * at(1, 2)).sqrt();
    if cy > f64::EPSILON * 4.0 {
        [
            -at(1, 2).atan2(at(2, 2)),
            -(-at(0, 2)).atan2(cy),
            -at(0, 1).atan2(at(0, 0)),
        ]
    } else {
        [0.0, -(-at(0, 2)).atan2(cy), -(-at(1, 0)).atan2(at(1, 1))]
    }
}

impl FetchEnv {
    fn site_velocities(&self, site: usize) -> ([f64; 3], [f64; 3]) {
        let (jacp, jacr) = self.data.jac_site(true, true, site);
        let qvel = self.data.qvel();
        let nv = self.shared.nv;
        let mul = |jac: &[f64]| -> [f64; 3] {
            std::array::from_fn(|r| (0..nv).map(|c| jac[r * nv + c] * qvel[c]).sum())
        };
        (mul(&jacp), mul(&jacr))
    }

    fn object_position(&self) -> [f64; 3] {
        self.data.site_xpos()[self.shared.ids.object_site]
    }
}

impl crate::Env for FetchEnv {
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
        let a: [f64; 4] = std::array::from_fn(|i| action.get(i).copied().map_or(0.0, clip_action));
        let finger = if s.cfg.block_gripper { 0.0 } else { a[3] };
        for (i, base) in s.ids.actuator_base.iter().enumerate() {
            let ctrl = match base {
                Some(adr) => self.data.qpos()[*adr] + finger,
                None => finger,
            };
            self.data.ctrl_mut()[i] = ctrl;
        }
        let body_pos = self.data.xpos()[s.ids.gripper_body];
        let body_quat = self.data.xquat()[s.ids.gripper_body];
        self.data.mocap_pos_mut()[s.ids.mocap] =
            std::array::from_fn(|i| body_pos[i] + s.cfg.action_scale * a[i]);
        self.data.mocap_quat_mut()[s.ids.mocap] =
            std::array::from_fn(|i| body_quat[i] + s.cfg.gripper_quat[i]);
        for _ in 0..s.cfg.substeps {
            self.data.step();
        }
        if s.cfg.block_gripper {
            for &adr in &s.ids.finger_qpos {
                self.data.qpos_mut()[adr] = 0.0;
            }
            self.data.forward();
        }
        self.t += 1;
        let success = self.success();
        Step {
            obs: self.observe(),
            reward: if success { 0.0 } else { -1.0 },
            success,
            terminated: false,
            done: self.t >= s.spec.horizon,
        }
    }

    fn success(&self) -> bool {
        let o = self.object_position();
        let g = self.shared.goal;
        let d = (0..3).map(|i| (o[i] - g[i]).powi(2)).sum::<f64>().sqrt();
        d < self.shared.cfg.distance_threshold
    }

    fn observe(&self) -> Vec<f32> {
        let s = &self.shared;
        let dt = s.cfg.substeps as f64 * s.model.opt().timestep;
        let grip = self.data.site_xpos()[s.ids.grip_site];
        let object = self.object_position();
        let (grip_velp, _) = self.site_velocities(s.ids.grip_site);
        let (object_velp, object_velr) = self.site_velocities(s.ids.object_site);
        let rot = mat2euler(&self.data.site_xmat()[s.ids.object_site]);
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let n = s.ids.robot_qpos.len();
        let mut obs = Vec::with_capacity(OBS_LABELS.len());
        obs.extend(grip);
        obs.extend(object);
        obs.extend((0..3).map(|i| object[i] - grip[i]));
        obs.extend(s.ids.robot_qpos[n - 2..].iter().map(|&i| qpos[i]));
        obs.extend(rot);
        obs.extend((0..3).map(|i| (object_velp[i] - grip_velp[i]) * dt));
        obs.extend(object_velr.iter().map(|v| v * dt));
        obs.extend(grip_velp.iter().map(|v| v * dt));
        obs.extend(s.ids.robot_qvel[n - 2..].iter().map(|&i| qvel[i] * dt));
        obs.into_iter().map(|v| v as f32).collect()
    }

    fn t(&self) -> usize {
        self.t
    }
}
