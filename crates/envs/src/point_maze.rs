//! The Point agent in a maze (`kind = "point-maze"`).
//!
//! Kinematic dynamics as in the reference maze package: per step the heading turns by
//! `turn_step * a1` (wrapped to [-pi, pi]), the position moves `forward_step * a0` along the
//! new heading, velocities are clipped to `velocity_limit`, and MuJoCo takes one physics step
//! (after which the heading is wrapped again, so observed headings stay in [-pi, pi]).
//! Walls are handled by hand, as the reference's collision detector does it
//! ([`WallLines`]): a move that crosses a wall line (a wall's side grown by `agent.radius`)
//! is reflected at the crossing, keeping `agent.restitution` (0.8) of the reflected
//! remainder, so the agent slides along walls; only if that reflected move crosses a wall
//! line too does the position return to where it was.
//!
//! Observation (7): `[x, y, heading, vx, vy, vheading, 0.001 * t]`.

use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use funnel_core::seed::Rng;
use mujoco_rs::prelude::{MjData, MjModel};
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::Deserialize;

use crate::build::{BuildContext, invalid, parse_toml};
use crate::maze::{Goal, GoalConfig, Maze, MazeTask, WallLines};
use crate::types::clip_action;
use crate::{Env, EnvError, EnvSpec, StartGroup, StartState, Step, SuccessRule, World};

/// The config file of a point maze (`configs/envs/point-*.toml`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointMazeConfig {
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
    pub agent: PointAgentConfig,
    #[serde(default)]
    pub start: StartNoiseConfig,
    /// How the maze's default expert (the BFS planner) plans.
    #[serde(default)]
    pub planner: PlannerConfig,
}

/// The planner expert's settings (`[planner]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    pub ties: TieRule,
    pub aim: AimRule,
}

fn unbounded() -> f64 {
    f64::INFINITY
}

impl PlannerConfig {
    /// An error naming the field when the aim's clearance is not a distance below half a
    /// cell (with more, no line of sight fits between two walls a cell apart).
    pub fn check(&self, path: &Path, scale: f64) -> Result<(), EnvError> {
        let AimRule::Visible { clearance, within } = self.aim else {
            return Ok(());
        };
        if !(clearance.is_finite() && clearance > 0.0 && clearance < scale / 2.0) {
            return Err(invalid(
                path,
                "planner.aim.clearance",
                format!(
                    "must be a distance in (0, {}) (half a cell), got {clearance}",
                    scale / 2.0
                ),
            ));
        }
        if within.is_nan() || within <= 0.0 {
            return Err(invalid(
                path,
                "planner.aim.within",
                format!("must be a positive distance, got {within}"),
            ));
        }
        Ok(())
    }
}

/// Where on its path the planner has the agent head.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum AimRule {
    /// Pure pursuit: the point of the path 0.75 cells ahead (the point mazes' expert).
    #[default]
    Pursuit,
    /// The farthest point of the path the agent sees with `clearance` to spare on both
    /// sides of its line of sight (walls grown by `clearance`, or by the agent's own
    /// clearance when it is closer to a wall than that), no farther from it than `within`:
    /// the agent cuts the corners it can, as a taut string would (the ant mazes' walker).
    Visible {
        clearance: f64,
        #[serde(default = "unbounded")]
        within: f64,
    },
}

/// Which of several equally short next cells the planner takes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TieRule {
    /// The first in the order up, down, left, right (one route for every start).
    #[default]
    First,
    /// The one on the side of the cell the agent is on (the largest component of its offset
    /// from the cell's centre along the move): S_0's position noise then sends the demos
    /// down either route about equally, and the choice stays a function of the state.
    Side,
    /// A fair coin per episode: the first or the last of them, the same all episode long
    /// (demos down both routes from the same states: a multimodal expert). The planner draws
    /// the coins when it samples (`[demos] sample = true`, from the demo seed); acting by its
    /// mean (an oracle's labels, `funnel eval --actor expert`) it takes the first.
    Random,
}

fn default_horizon() -> usize {
    400
}

/// Point agent dynamics; the defaults are those of envs.md.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointAgentConfig {
    /// Collision radius against walls.
    pub radius: f64,
    /// Distance moved per step at `a0 = 1`.
    pub forward_step: f64,
    /// Heading change per step at `a1 = 1` (radians).
    pub turn_step: f64,
    /// MuJoCo timestep (one physics step per env step).
    pub timestep: f64,
    /// |qvel| is clipped to this before each physics step.
    pub velocity_limit: f64,
    /// A move that crosses a wall line is reflected at the crossing, keeping this fraction
    /// of the reflected remainder (the reference's `restitution_coef`).
    pub restitution: f64,
}

impl Default for PointAgentConfig {
    fn default() -> Self {
        Self {
            radius: 0.4,
            forward_step: 0.2,
            turn_step: 0.25,
            timestep: 0.02,
            velocity_limit: 10.0,
            restitution: 0.8,
        }
    }
}

/// Start noise of S_0 and S_R; the defaults are those of envs.md.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartNoiseConfig {
    /// Half-width of the uniform noise added to every qpos component.
    pub qpos_noise: f64,
    /// Std of the Gaussian noise added to every qvel component.
    pub qvel_noise: f64,
    /// S_R cells are shrunk by this much on every side that touches a wall.
    pub cell_margin: f64,
}

impl Default for StartNoiseConfig {
    fn default() -> Self {
        Self {
            qpos_noise: 0.1,
            qvel_noise: 0.1,
            cell_margin: 1.0,
        }
    }
}

impl StartNoiseConfig {
    /// Every noise and the margin finite and >= 0, and the margin leaving something of a cell
    /// `scale` wide; the error names the `start.*` field of the config at `path`.
    pub fn check(&self, path: &Path, scale: f64) -> Result<(), EnvError> {
        for (field, v) in [
            ("start.qpos_noise", self.qpos_noise),
            ("start.qvel_noise", self.qvel_noise),
            ("start.cell_margin", self.cell_margin),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    path,
                    field,
                    format!("must be a non-negative number, got {v}"),
                ));
            }
        }
        if 2.0 * self.cell_margin >= scale {
            return Err(invalid(
                path,
                "start.cell_margin",
                format!(
                    "a margin of {} leaves nothing of a {scale}-wide cell",
                    self.cell_margin
                ),
            ));
        }
        Ok(())
    }
}

/// One S_R reporting group per free cell (`r<row>c<col>`), in the order of `cells`.
pub fn cell_groups(cells: &[(usize, usize)]) -> Vec<StartGroup> {
    cells
        .iter()
        .map(|&(r, c)| StartGroup {
            label: format!("r{r}c{c}"),
            cell: Some((r, c)),
        })
        .collect()
}

/// The lowest and highest x and y of the maze's free cells.
pub fn free_xy_bounds(maze: &Maze) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for (r, c) in maze.free_cells() {
        let b = maze.cell_rect(r, c);
        lo = [lo[0].min(b.x0), lo[1].min(b.y0)];
        hi = [hi[0].max(b.x1), hi[1].max(b.y1)];
    }
    (lo, hi)
}

const OBS_LABELS: [&str; 7] = ["x", "y", "heading", "vx", "vy", "vheading", "time"];
/// Scale of the time feature in the observation.
pub const TIME_FEATURE_SCALE: f32 = 0.001;

struct Shared {
    spec: EnvSpec,
    task: MazeTask,
    agent: PointAgentConfig,
    walls: WallLines,
    model: Arc<MjModel>,
}

/// A point maze world: compiled model, layout, goal and start distributions.
pub struct PointMazeWorld {
    shared: Arc<Shared>,
    noise: StartNoiseConfig,
    planner: PlannerConfig,
    groups: Vec<StartGroup>,
    cells: Vec<(usize, usize)>,
}

/// Builds a point maze world from its config text (registry entry for `point-maze`).
pub fn build(ctx: &BuildContext) -> Result<Arc<dyn World>, EnvError> {
    let cfg: PointMazeConfig = parse_toml(ctx.path, ctx.text)?;
    Ok(Arc::new(PointMazeWorld::new(
        ctx.id,
        ctx.path,
        &cfg,
        ctx.config_hash.clone(),
    )?))
}

impl PointMazeWorld {
    pub fn new(
        id: &str,
        path: &Path,
        cfg: &PointMazeConfig,
        config_hash: String,
    ) -> Result<Self, EnvError> {
        let maze = Maze::parse(&cfg.layout, cfg.scale).map_err(|m| invalid(path, "layout", m.0))?;
        let goal = cfg.goal.build().map_err(|(f, m)| invalid(path, &f, m))?;
        if cfg.horizon == 0 {
            return Err(invalid(path, "horizon", "must be at least 1"));
        }
        let a = &cfg.agent;
        for (field, v) in [
            ("agent.radius", a.radius),
            ("agent.forward_step", a.forward_step),
            ("agent.turn_step", a.turn_step),
            ("agent.timestep", a.timestep),
            ("agent.velocity_limit", a.velocity_limit),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    path,
                    field,
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&a.restitution) {
            return Err(invalid(
                path,
                "agent.restitution",
                format!("must be in [0, 1], got {}", a.restitution),
            ));
        }
        let n = &cfg.start;
        n.check(path, cfg.scale)?;
        cfg.planner.check(path, cfg.scale)?;
        let task = MazeTask {
            maze,
            goal,
            agent_radius: a.radius,
            cell_margin: n.cell_margin,
        };
        if task.goal_target().is_none() {
            return Err(invalid(
                path,
                "goal",
                "the goal region overlaps no free cell",
            ));
        }
        let xml = mjcf(id, &task, a);
        let model = MjModel::from_xml_string(&xml).map_err(|e| EnvError::Mujoco {
            id: id.to_string(),
            message: e.to_string(),
        })?;
        let spec = EnvSpec {
            id: id.to_string(),
            obs_dim: OBS_LABELS.len(),
            act_dim: 2,
            horizon: cfg.horizon,
            success_rule: SuccessRule::FirstHit,
            obs_labels: OBS_LABELS.iter().map(|s| s.to_string()).collect(),
            config_hash,
        };
        let cells = task.maze.free_cells();
        let groups = cell_groups(&cells);
        Ok(Self {
            shared: Arc::new(Shared {
                spec,
                walls: WallLines::new(&task.maze, a.radius),
                task,
                agent: a.clone(),
                model: Arc::new(model),
            }),
            noise: cfg.start.clone(),
            planner: cfg.planner,
            groups,
            cells,
        })
    }

    /// The agent's dynamics parameters.
    pub fn agent(&self) -> &PointAgentConfig {
        &self.shared.agent
    }

    /// The planner expert's settings.
    pub fn planner(&self) -> PlannerConfig {
        self.planner
    }

    /// The MuJoCo model shared by all episodes (for benchmarks and inspection).
    pub fn model(&self) -> Arc<MjModel> {
        self.shared.model.clone()
    }

    /// The MJCF the model was compiled from (for benchmarks that load it elsewhere).
    pub fn mjcf(&self) -> String {
        let s = &self.shared;
        mjcf(&s.spec.id, &s.task, &s.agent)
    }

    fn noisy_start(&self, xy: [f64; 2], rng: &mut Rng) -> StartState {
        let q = self.noise.qpos_noise;
        let u = |rng: &mut Rng| {
            if q > 0.0 {
                rng.random_range(-q..=q)
            } else {
                0.0
            }
        };
        let qpos = vec![xy[0] + u(rng), xy[1] + u(rng), u(rng)];
        let qvel = (0..3)
            .map(|_| self.noise.qvel_noise * rng.sample::<f64, _>(StandardNormal))
            .collect();
        StartState { qpos, qvel }
    }
}

impl World for PointMazeWorld {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn with_goal_at(&self, cell: (usize, usize), radius: f64) -> Option<Arc<dyn World>> {
        let s = &self.shared;
        let maze = &s.task.maze;
        if !(radius.is_finite() && radius > 0.0 && self.cells.contains(&cell)) {
            return None;
        }
        let task = MazeTask {
            goal: Goal::Point {
                xy: maze.cell_center(cell.0, cell.1),
                radius,
            },
            ..s.task.clone()
        };
        // the same model, walls and starts: only the success test (and a planner's target) move
        Some(Arc::new(PointMazeWorld {
            shared: Arc::new(Shared {
                spec: s.spec.clone(),
                task,
                agent: s.agent.clone(),
                walls: s.walls.clone(),
                model: s.model.clone(),
            }),
            noise: self.noise.clone(),
            planner: self.planner,
            groups: self.groups.clone(),
            cells: self.cells.clone(),
        }))
    }

    fn make_env(&self) -> Box<dyn Env> {
        Box::new(PointMazeEnv {
            data: MjData::new(self.shared.model.clone()),
            shared: self.shared.clone(),
            t: 0,
        })
    }

    fn sample_train_start(&self, rng: &mut Rng) -> StartState {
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
        let xy = [rng.random_range(b.x0..=b.x1), rng.random_range(b.y0..=b.y1)];
        let mut s = self.noisy_start([0.0, 0.0], rng);
        // xy comes from the cell box; the heading keeps its S_0 noise.
        s.qpos[0] = xy[0];
        s.qpos[1] = xy[1];
        s
    }

    /// x and y within the free cells' bounding box and heading in [-pi, pi]; velocities and
    /// time unbounded, as in the reference's observation space.
    ///
    /// The dynamics models clamp their predicted means to these bounds in training too, and a
    /// clamped mean passes no gradient. A tight bound on time ([0, 0.001 * horizon], a window
    /// of 0.4) caught B_S's initial time predictions and held them there: the time delta, a
    /// constant -0.001, was then never learnt (a mean error of 0.14 on the umaze demos).
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let (lo, hi) = free_xy_bounds(&self.shared.task.maze);
        let pi = std::f32::consts::PI;
        let (min, max) = (f32::MIN, f32::MAX);
        (
            vec![lo[0] as f32, lo[1] as f32, -pi, min, min, min, min],
            vec![hi[0] as f32, hi[1] as f32, pi, max, max, max, max],
        )
    }

    fn maze_task(&self) -> Option<&MazeTask> {
        Some(&self.shared.task)
    }

    /// The agent's x, y and the point of the goal it aims for.
    fn task_goal(&self) -> Option<crate::TaskGoal> {
        let xy = self.shared.task.goal_target()?;
        Some(crate::TaskGoal {
            indices: vec![0, 1],
            labels: vec![OBS_LABELS[0].to_string(), OBS_LABELS[1].to_string()],
            value: vec![xy[0] as f32, xy[1] as f32],
        })
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// One point-maze episode.
pub struct PointMazeEnv {
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    t: usize,
}

fn wrap_angle(a: f64) -> f64 {
    if a < -PI {
        a + 2.0 * PI
    } else if a > PI {
        a - 2.0 * PI
    } else {
        a
    }
}

impl PointMazeEnv {
    fn xy(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[0], q[1]]
    }
}

impl Env for PointMazeEnv {
    fn spec(&self) -> &EnvSpec {
        &self.shared.spec
    }

    fn reset(&mut self, start: &StartState) -> Vec<f32> {
        start.load_into(&mut self.data);
        self.t = 0;
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let a = &self.shared.agent;
        let a0 = action.first().copied().map_or(0.0, clip_action);
        let a1 = action.get(1).copied().map_or(0.0, clip_action);
        let old = self.xy();
        {
            let q = self.data.qpos_mut();
            let heading = wrap_angle(q[2] + a.turn_step * a1);
            q[2] = heading;
            q[0] += a.forward_step * a0 * heading.cos();
            q[1] += a.forward_step * a0 * heading.sin();
        }
        for v in self.data.qvel_mut().iter_mut() {
            *v = v.clamp(-a.velocity_limit, a.velocity_limit);
        }
        self.data.step();
        let to = self.shared.walls.resolve(old, self.xy(), a.restitution);
        let q = self.data.qpos_mut();
        q[0] = to[0];
        q[1] = to[1];
        // the physics step integrates the heading velocity too: keep it in [-pi, pi]
        q[2] = wrap_angle(q[2]);
        self.t += 1;
        let success = self.success();
        Step {
            obs: self.observe(),
            reward: f64::from(u8::from(success)),
            success,
            terminated: success,
            done: success || self.t >= self.shared.spec.horizon,
        }
    }

    fn success(&self) -> bool {
        self.shared.task.goal.contains(self.xy())
    }

    fn observe(&self) -> Vec<f32> {
        let q = self.data.qpos();
        let v = self.data.qvel();
        vec![
            q[0] as f32,
            q[1] as f32,
            q[2] as f32,
            v[0] as f32,
            v[1] as f32,
            v[2] as f32,
            TIME_FEATURE_SCALE * self.t as f32,
        ]
    }

    fn t(&self) -> usize {
        self.t
    }
}

/// The MJCF world: a floor, one box per wall cell (visual only: collisions are manual) and
/// the point agent on slide-x, slide-y and hinge-z joints, resting on the floor.
fn mjcf(id: &str, task: &MazeTask, agent: &PointAgentConfig) -> String {
    let maze = &task.maze;
    let b = maze.bounds();
    let c = b.center();
    let half = [(b.x1 - b.x0) / 2.0, (b.y1 - b.y0) / 2.0];
    let mut walls = String::new();
    let h = maze.scale() / 2.0;
    for (i, w) in maze.wall_rects().iter().enumerate() {
        let [x, y] = w.center();
        walls.push_str(&format!(
            "    <geom name=\"wall{i}\" type=\"box\" pos=\"{x} {y} {h}\" size=\"{h} {h} {h}\" \
             contype=\"0\" conaffinity=\"0\" rgba=\"0.4 0.4 0.4 1\"/>\n"
        ));
    }
    format!(
        r#"<mujoco model="{id}">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="{ts}" integrator="RK4"/>
  <default>
    <joint armature="0" damping="0" limited="false"/>
    <geom condim="3" density="100" friction="1 0.5 0.5" conaffinity="0"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" pos="{cx} {cy} 0" size="{hx} {hy} 1" conaffinity="1" rgba="0.8 0.9 0.8 1"/>
{walls}    <body name="agent" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="heading" type="hinge" axis="0 0 1"/>
      <geom name="body" type="sphere" pos="0 0 0.5" size="0.5" rgba="0.8 0.4 0.1 1"/>
      <geom name="nose" type="box" pos="0.6 0 0.5" size="0.5 0.1 0.1" contype="0" rgba="0.8 0.4 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
"#,
        ts = agent.timestep,
        cx = c[0],
        cy = c[1],
        hx = half[0] + 1.0,
        hy = half[1] + 1.0,
    )
}
