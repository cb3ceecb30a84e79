//! Ant mazes (the paper's Ant rows of Table 1): the point mazes' layouts, goals, horizon and
//! start rules, with the reference's ant walking among walls that are real MuJoCo contacts.
//!
//! The ant is gymnasium 1.4.0's `ant.xml` (unpacked by setup) with the reference's three edits
//! (its `ant_dt3_gear10.xml`): `timestep` 0.03, every motor's `gear` 10, and one `solref` /
//! `solimp` on every geom, the floor's and the walls' included. They are set on each geom of
//! the parsed spec (in MuJoCo 3.17 an edited default does not reliably reach parsed geoms).
//! Every wall cell of the layout becomes a box of the cell's size and `wall_height * scale`
//! high, colliding with the ant (the ant's own geoms collide only with such boxes and the
//! floor). One env step is `frame_skip` physics steps (0.15 s with the defaults).
//!
//! Observation (30): `qpos[0..15]` (torso x, y, z, its quaternion, the 8 joint angles),
//! `qvel[0..14]`, `0.001 t`. S_0: the start cell's centre plus U(-q, q) on every qpos
//! component and `qvel_noise * N(0, 1)` on every qvel one; S_R: the torso's xy uniform in a
//! free cell shrunk by `cell_margin` on its wall sides, the rest as S_0. Success: the torso's
//! xy in the goal, first hit. No fall ends an episode (the reference's ant has none).
//!
//! Walking task (`[walk]`, e.g. `configs/envs/ant-umaze-walk.toml`): the maze as the task
//! that trains the ant mazes' walker. The observation is the walker's input of the ant arena
//! (29: the ant in its heading frame, the target's offset), the target being the maze
//! planner's aim (what the `planner-walker` expert shows its walker); the reward is the path
//! still to go ([`GridPlanner::remaining`]) gained per second, minus `ctrl_cost * |a|^2`,
//! plus `goal_bonus` on the step that reaches the goal;
//! episodes start from a uniformly drawn S_R cell (`starts = "robust"`) or from S_0; the ant
//! on its back ends one (terminated), reaching the goal ends one with success.

use std::path::Path;
use std::sync::Arc;

use funnel_core::seed::Rng;
use mujoco_rs::prelude::{MjData, MjModel, MjSpec, MjtGeomBase, SpecItem};
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::Deserialize;

use crate::ant_arena::{WALKER_OBS, up_z, walker_input};
use crate::build::{BuildContext, invalid, parse_toml};
use crate::maze::{Goal, GoalConfig, Maze, MazeTask, Rect};
use crate::planner::GridPlanner;
use crate::point_maze::{
    PlannerConfig, StartNoiseConfig, TIME_FEATURE_SCALE, cell_groups, free_xy_bounds,
};
use crate::types::clip_action;
use crate::{Env, EnvError, EnvSpec, StartGroup, StartState, Step, SuccessRule, TaskGoal, World};

/// The config file of an ant maze (`configs/envs/ant-*.toml`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntMazeConfig {
    pub kind: String,
    /// Free text shown in listings.
    #[serde(default)]
    pub description: String,
    /// Metres per grid cell.
    pub scale: f64,
    /// The grid, one string per row, tokens `B`, `E`, `R` separated by spaces.
    pub layout: Vec<String>,
    pub goal: GoalConfig,
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    #[serde(default)]
    pub start: StartNoiseConfig,
    /// How the maze's planner (the look-ahead of the ant's expert) plans.
    #[serde(default)]
    pub planner: PlannerConfig,
    #[serde(default)]
    pub ant: AntConfig,
    /// The maze as the walker's training task instead of the Table 1 task.
    #[serde(default)]
    pub walk: Option<WalkConfig>,
}

fn default_horizon() -> usize {
    400
}

/// The walking task of an ant maze (`[walk]`, see the module doc).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkConfig {
    /// The longest target offset the walker sees (the ant arena's `targets.max_distance`,
    /// which the walker's input must share).
    pub max_distance: f64,
    /// Weight of `|a|^2` in the reward.
    pub ctrl_cost: f64,
    /// Reward of the step that reaches the goal (on top of its path gained): without it, an
    /// ant near a point goal gains as little by entering its radius as by hovering outside.
    pub goal_bonus: f64,
    /// Where episodes start.
    pub starts: WalkStarts,
}

impl Default for WalkConfig {
    fn default() -> Self {
        Self {
            max_distance: 6.0,
            ctrl_cost: 0.001,
            goal_bonus: 0.0,
            starts: WalkStarts::Robust,
        }
    }
}

/// The starts of the walking task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WalkStarts {
    /// A uniformly drawn S_R cell, then S_R's start in it: every stretch of the maze.
    Robust,
    /// S_0, the demos' starts.
    Train,
}

/// The ant and its walls (`[ant]`); the defaults are the reference's.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AntConfig {
    /// The MJCF file, relative to `.deps/assets`.
    pub model: String,
    /// MuJoCo timestep.
    pub timestep: f64,
    /// Every motor's gear.
    pub gear: f64,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// `solref` of every geom.
    pub solref: [f64; 2],
    /// The first three `solimp` values of every geom (the rest keep MuJoCo's defaults).
    pub solimp: [f64; 3],
    /// Wall height in cells (the reference's `maze_height`).
    pub wall_height: f64,
    /// How far the ant's legs reach from its torso's centre (1.21 at its initial pose): an S_R
    /// start's xy is drawn again until no wall (corners included) lies within it.
    pub reach: f64,
}

impl Default for AntConfig {
    fn default() -> Self {
        Self {
            model: "gymnasium/envs/mujoco/assets/ant.xml".into(),
            timestep: 0.03,
            gear: 10.0,
            frame_skip: 5,
            solref: [0.02, 1.0],
            solimp: [0.8, 0.8, 0.01],
            wall_height: 0.5,
            reach: 1.25,
        }
    }
}

impl AntConfig {
    /// Every size positive and at least one physics step per env step; the error names the
    /// `ant.*` field of the config at `path`.
    pub fn check(&self, path: &Path) -> Result<(), EnvError> {
        for (field, v) in [
            ("ant.timestep", self.timestep),
            ("ant.gear", self.gear),
            ("ant.wall_height", self.wall_height),
            ("ant.reach", self.reach),
            ("ant.solref[0]", self.solref[0]),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    path,
                    field,
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        if self.frame_skip == 0 {
            return Err(invalid(path, "ant.frame_skip", "must be at least 1"));
        }
        Ok(())
    }

    /// Whether `other` is the same ant in the same physics (model, timestep, gear, frame
    /// skip, contact parameters): a walker trained on one walks the other.
    pub fn same_ant(&self, other: &AntConfig) -> bool {
        self.model == other.model
            && self.timestep == other.timestep
            && self.gear == other.gear
            && self.frame_skip == other.frame_skip
            && self.solref == other.solref
            && self.solimp == other.solimp
    }

    /// Seconds per env step.
    pub fn step_seconds(&self) -> f64 {
        self.timestep * self.frame_skip as f64
    }
}

/// The ant's generalised coordinates: a free joint and 8 hinges.
pub(crate) const NQ: usize = 15;
pub(crate) const NV: usize = 14;
pub(crate) const NU: usize = 8;
/// Draws of an S_R start's xy before its cell's centre is taken.
const MAX_DRAWS: usize = 1000;

/// Builds an ant maze world from its config text (registry entry for `ant-maze`).
pub fn build(ctx: &BuildContext) -> Result<Arc<dyn World>, EnvError> {
    let cfg: AntMazeConfig = parse_toml(ctx.path, ctx.text)?;
    let assets = funnel_core::paths::deps_dir().join("assets");
    AntMazeWorld::new(ctx, &cfg, &assets).map(|w| Arc::new(w) as Arc<dyn World>)
}

struct Shared {
    spec: EnvSpec,
    task: MazeTask,
    model: Arc<MjModel>,
    frame_skip: usize,
    walk: Option<Walk>,
}

/// The walking task: its settings and the planner whose aim is the target.
struct Walk {
    cfg: WalkConfig,
    planner: GridPlanner,
    step_seconds: f64,
}

/// An ant maze world: compiled model (ant + walls), layout, goal and start distributions.
pub struct AntMazeWorld {
    shared: Arc<Shared>,
    ant: AntConfig,
    noise: StartNoiseConfig,
    planner: PlannerConfig,
    groups: Vec<StartGroup>,
    cells: Vec<(usize, usize)>,
    /// The model's initial qpos (torso 0.75 above the floor, upright, joints at 0).
    qpos0: Vec<f64>,
    /// Ids of the wall geoms, then of the ant's.
    walls: Vec<usize>,
    ant_geoms: Vec<usize>,
}

impl AntMazeWorld {
    fn new(ctx: &BuildContext, cfg: &AntMazeConfig, assets: &Path) -> Result<Self, EnvError> {
        let path = ctx.path;
        let maze = Maze::parse(&cfg.layout, cfg.scale).map_err(|m| invalid(path, "layout", m.0))?;
        let goal = cfg.goal.build().map_err(|(f, m)| invalid(path, &f, m))?;
        if cfg.horizon == 0 {
            return Err(invalid(path, "horizon", "must be at least 1"));
        }
        let a = &cfg.ant;
        a.check(path)?;
        let n = &cfg.start;
        n.check(path, cfg.scale)?;
        cfg.planner.check(path, cfg.scale)?;
        let task = MazeTask {
            maze,
            goal,
            agent_radius: a.reach,
            cell_margin: n.cell_margin,
        };
        if task.goal_target().is_none() {
            return Err(invalid(
                path,
                "goal",
                "the goal region overlaps no free cell",
            ));
        }
        for (r, c) in task.maze.free_cells() {
            if task.maze.collides(task.maze.cell_center(r, c), a.reach) {
                return Err(invalid(
                    path,
                    "ant.reach",
                    format!("the ant reaches a wall from the centre of cell r{r}c{c}"),
                ));
            }
        }
        let walk = match &cfg.walk {
            None => None,
            Some(w) => {
                if !(w.max_distance.is_finite() && w.max_distance > 0.0) {
                    return Err(invalid(
                        path,
                        "walk.max_distance",
                        format!("must be a positive distance, got {}", w.max_distance),
                    ));
                }
                for (field, v) in [
                    ("walk.ctrl_cost", w.ctrl_cost),
                    ("walk.goal_bonus", w.goal_bonus),
                ] {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(invalid(
                            path,
                            field,
                            format!("must be a non-negative number, got {v}"),
                        ));
                    }
                }
                let planner = GridPlanner::new(&task, ctx.id)
                    .map_err(|e| invalid(path, "layout", e.message))?
                    .configured(&cfg.planner);
                Some(Walk {
                    cfg: w.clone(),
                    planner,
                    step_seconds: a.step_seconds(),
                })
            }
        };
        let height = a.wall_height * task.maze.scale() / 2.0;
        let (model, walls) = compile(ctx, a, &task.maze.wall_rects(), height, assets)?;
        let ngeom = model.ffi().ngeom as usize;
        let ant_geoms = (0..ngeom)
            .filter(|g| model.geom_bodyid()[*g] != 0)
            .collect();
        let qpos0 = MjData::new(Arc::new(model.clone())).qpos().to_vec();
        let labels = match walk {
            Some(_) => crate::ant_arena::obs_labels(&model),
            None => obs_labels(&model),
        };
        let spec = EnvSpec {
            id: ctx.id.to_string(),
            obs_dim: labels.len(),
            act_dim: NU,
            horizon: cfg.horizon,
            success_rule: SuccessRule::FirstHit,
            obs_labels: labels,
            config_hash: ctx.config_hash.clone(),
        };
        let cells = task.maze.free_cells();
        let groups = cell_groups(&cells);
        Ok(Self {
            shared: Arc::new(Shared {
                spec,
                task,
                model: Arc::new(model),
                frame_skip: a.frame_skip,
                walk,
            }),
            ant: a.clone(),
            noise: n.clone(),
            planner: cfg.planner,
            groups,
            cells,
            qpos0,
            walls,
            ant_geoms,
        })
    }

    /// The MuJoCo model shared by all episodes.
    pub fn model(&self) -> Arc<MjModel> {
        self.shared.model.clone()
    }

    /// The ant and its walls as configured.
    pub fn ant(&self) -> &AntConfig {
        &self.ant
    }

    /// The planner's settings (the look-ahead of the ant's expert).
    pub fn planner(&self) -> PlannerConfig {
        self.planner
    }

    /// The walking task's settings, when the maze is the walker's task (`[walk]`).
    pub fn walk(&self) -> Option<&WalkConfig> {
        self.shared.walk.as_ref().map(|w| &w.cfg)
    }

    /// The ids of the wall geoms and of the ant's geoms (for contact checks).
    pub fn geoms(&self) -> (&[usize], &[usize]) {
        (&self.walls, &self.ant_geoms)
    }

    fn noisy_start(&self, xy: [f64; 2], rng: &mut Rng) -> StartState {
        let mut s = noisy_pose(
            &self.qpos0,
            self.noise.qpos_noise,
            self.noise.qvel_noise,
            rng,
        );
        s.qpos[0] += xy[0];
        s.qpos[1] += xy[1];
        s
    }
}

/// The ant's initial pose `qpos0` with S_0's noise (the reference's reset): U(-q, q) on every
/// qpos component, then `qvel_noise * N(0, 1)` on every velocity.
pub(crate) fn noisy_pose(qpos0: &[f64], q: f64, qvel_noise: f64, rng: &mut Rng) -> StartState {
    let mut qpos = qpos0.to_vec();
    for v in &mut qpos {
        if q > 0.0 {
            *v += rng.random_range(-q..=q);
        }
    }
    let qvel = (0..NV)
        .map(|_| qvel_noise * rng.sample::<f64, _>(StandardNormal))
        .collect();
    StartState { qpos, qvel }
}

/// The edited ant with walls (boxes over `walls`, `height` half-high), compiled; the wall
/// geoms' ids. The ant arena compiles it without walls. An error unless the model is an ant
/// (a free joint and 8 hinges, 8 motors).
pub(crate) fn compile(
    ctx: &BuildContext,
    a: &AntConfig,
    walls: &[Rect],
    height: f64,
    assets: &Path,
) -> Result<(MjModel, Vec<usize>), EnvError> {
    let xml = crate::build::asset(ctx.path, assets, &a.model)?;
    let mujoco_error = |e: &dyn std::fmt::Display| EnvError::Mujoco {
        id: ctx.id.to_string(),
        message: format!("{}: {e}", xml.display()),
    };
    let mut spec = MjSpec::from_xml(&xml).map_err(|e| mujoco_error(&e))?;
    spec.option_mut().timestep = a.timestep;
    for actuator in spec.actuator_iter_mut() {
        actuator.gear_mut()[0] = a.gear;
    }
    let mut names = Vec::new();
    for (i, rect) in walls.iter().enumerate() {
        let name = format!("wall_{i}");
        let [cx, cy] = rect.center();
        spec.world_body_mut()
            .add_geom()
            .with_name(&name)
            .with_type(MjtGeomBase::mjGEOM_BOX)
            .with_size([(rect.x1 - rect.x0) / 2.0, (rect.y1 - rect.y0) / 2.0, height])
            .with_pos([cx, cy, height])
            .with_contype(1)
            .with_conaffinity(1)
            .with_rgba([0.4, 0.4, 0.4, 1.0]);
        names.push(name);
    }
    for geom in spec.geom_iter_mut() {
        *geom.solref_mut() = a.solref;
        geom.solimp_mut()[..3].copy_from_slice(&a.solimp);
    }
    let model = spec.compile().map_err(|e| mujoco_error(&e))?;
    let dims = (
        model.ffi().nq as usize,
        model.ffi().nv as usize,
        model.ffi().nu as usize,
    );
    if dims != (NQ, NV, NU) {
        return Err(invalid(
            ctx.path,
            "ant.model",
            format!("an ant has nq, nv, nu = {NQ}, {NV}, {NU}; this model has {dims:?}"),
        ));
    }
    let walls = names
        .iter()
        .map(|n| {
            crate::build::id_of(
                &model,
                ctx.path,
                mujoco_rs::prelude::MjtObjBase::mjOBJ_GEOM,
                n,
            )
        })
        .collect::<Result<_, _>>()?;
    Ok((model, walls))
}

/// `x`, `y`, `z`, the torso's quaternion and each hinge by joint name, then their velocities
/// (`vx` .. `wz`, `v_<joint>`), then `time`.
pub(crate) fn obs_labels(model: &MjModel) -> Vec<String> {
    let mut qpos: Vec<String> = ["x", "y", "z", "qw", "qx", "qy", "qz"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut qvel: Vec<String> = ["vx", "vy", "vz", "wx", "wy", "wz"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for j in 1..model.ffi().njnt as usize {
        let name = model
            .id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, j)
            .map_or_else(|| format!("joint{j}"), str::to_string);
        qvel.push(format!("v_{name}"));
        qpos.push(name);
    }
    qpos.extend(qvel);
    qpos.push("time".into());
    qpos
}

impl World for AntMazeWorld {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn make_env(&self) -> Box<dyn Env> {
        Box::new(AntMazeEnv {
            shared: self.shared.clone(),
            data: MjData::new(self.shared.model.clone()),
            t: 0,
        })
    }

    fn sample_train_start(&self, rng: &mut Rng) -> StartState {
        if let Some(Walk {
            cfg:
                WalkConfig {
                    starts: WalkStarts::Robust,
                    ..
                },
            ..
        }) = &self.shared.walk
        {
            let group = rng.random_range(0..self.groups.len());
            return self.sample_robust_start(group, rng);
        }
        let (r, c) = self.shared.task.maze.start_cell();
        let origin = self.shared.task.maze.cell_center(r, c);
        self.noisy_start(origin, rng)
    }

    fn robust_groups(&self) -> &[StartGroup] {
        &self.groups
    }

    fn sample_robust_start(&self, group: usize, rng: &mut Rng) -> StartState {
        let (r, c) = self.cells[group];
        let b = self
            .shared
            .task
            .maze
            .shrunk_cell(r, c, self.noise.cell_margin);
        let maze = &self.shared.task.maze;
        // (the cell's centre is clear of every wall: checked when the world was built)
        let mut xy = maze.cell_center(r, c);
        for _ in 0..MAX_DRAWS {
            let p = [rng.random_range(b.x0..=b.x1), rng.random_range(b.y0..=b.y1)];
            if !maze.collides(p, self.shared.task.agent_radius) {
                xy = p;
                break;
            }
        }
        let mut s = self.noisy_start([0.0, 0.0], rng);
        // xy comes from the cell box; the rest keeps its S_0 noise
        s.qpos[0] = xy[0];
        s.qpos[1] = xy[1];
        s
    }

    /// x and y within the free cells' bounding box; the rest unbounded (all of the walking
    /// task's).
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let (lo, hi) = free_xy_bounds(&self.shared.task.maze);
        let n = self.shared.spec.obs_dim;
        let (mut low, mut high) = (vec![f32::MIN; n], vec![f32::MAX; n]);
        if self.shared.walk.is_some() {
            return (low, high);
        }
        low[..2].copy_from_slice(&[lo[0] as f32, lo[1] as f32]);
        high[..2].copy_from_slice(&[hi[0] as f32, hi[1] as f32]);
        (low, high)
    }

    fn maze_task(&self) -> Option<&MazeTask> {
        Some(&self.shared.task)
    }

    /// The torso's x, y and the point of the goal it aims for (none for the walking task,
    /// whose observation has no position).
    fn task_goal(&self) -> Option<TaskGoal> {
        if self.shared.walk.is_some() {
            return None;
        }
        let xy = self.shared.task.goal_target()?;
        Some(TaskGoal {
            indices: vec![0, 1],
            labels: vec!["x".into(), "y".into()],
            value: vec![xy[0] as f32, xy[1] as f32],
        })
    }

    fn with_goal_at(&self, cell: (usize, usize), radius: f64) -> Option<Arc<dyn World>> {
        let s = &self.shared;
        if !(radius.is_finite() && radius > 0.0 && self.cells.contains(&cell)) || s.walk.is_some() {
            return None;
        }
        let task = MazeTask {
            goal: Goal::Point {
                xy: s.task.maze.cell_center(cell.0, cell.1),
                radius,
            },
            ..s.task.clone()
        };
        Some(Arc::new(AntMazeWorld {
            shared: Arc::new(Shared {
                spec: s.spec.clone(),
                task,
                model: s.model.clone(),
                frame_skip: s.frame_skip,
                walk: None,
            }),
            ant: self.ant.clone(),
            noise: self.noise.clone(),
            planner: self.planner,
            groups: self.groups.clone(),
            cells: self.cells.clone(),
            qpos0: self.qpos0.clone(),
            walls: self.walls.clone(),
            ant_geoms: self.ant_geoms.clone(),
        }))
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One ant maze episode.
struct AntMazeEnv {
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    t: usize,
}

impl AntMazeEnv {
    fn xy(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[0], q[1]]
    }
}

impl Env for AntMazeEnv {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn reset(&mut self, start: &StartState) -> Vec<f32> {
        start.load_into(&mut self.data);
        self.t = 0;
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let walk = self.shared.walk.as_ref();
        let before = walk.map(|w| w.planner.remaining(self.xy()));
        let mut ctrl = 0.0;
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = clip_action(a);
            ctrl += *c * *c;
        }
        for _ in 0..self.shared.frame_skip {
            self.data.step();
        }
        self.t += 1;
        let success = self.success();
        let (reward, fell) = match (walk, before) {
            (Some(w), Some(before)) => {
                let gained = before - w.planner.remaining(self.xy());
                let bonus = if success { w.cfg.goal_bonus } else { 0.0 };
                (
                    gained / w.step_seconds - w.cfg.ctrl_cost * ctrl + bonus,
                    up_z(self.data.qpos()) < 0.0,
                )
            }
            _ => (if success { 1.0 } else { 0.0 }, false),
        };
        Step {
            obs: self.observe(),
            reward,
            success,
            terminated: success || fell,
            done: success || fell || self.t >= self.shared.spec.horizon,
        }
    }

    fn success(&self) -> bool {
        self.shared.task.goal.contains(self.xy())
    }

    fn observe(&self) -> Vec<f32> {
        let q = self.data.qpos();
        let v = self.data.qvel();
        if let Some(w) = &self.shared.walk {
            let mut out = Vec::with_capacity(WALKER_OBS);
            let aim = w.planner.aim(self.xy());
            walker_input(q, v, aim, w.cfg.max_distance, &mut out);
            return out;
        }
        q[..NQ]
            .iter()
            .chain(&v[..NV])
            .map(|&x| x as f32)
            .chain([TIME_FEATURE_SCALE * self.t as f32])
            .collect()
    }

    fn t(&self) -> usize {
        self.t
    }
}
