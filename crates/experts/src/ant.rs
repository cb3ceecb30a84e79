//! The ant mazes' expert: the point mazes' BFS planner gives the point to head for (on the
//! shortest path: its look-ahead, or the farthest point in sight), and a walker trained by
//! `funnel rl train` in the ant arena (`configs/rl/ant-arena-path-ppo.toml`) or on the ant
//! mazes' walking tasks (`[walk]`, `configs/rl/ant-mazes-walk-ppo.toml`), read from
//! `experts/ant-locomotion/`, walks the ant towards it. Both act from the observation alone
//! (the torso's xy for the planner; the ant's joints and velocities for the walker, in its
//! heading frame), so the expert can label any state of a maze.

use std::path::{Path, PathBuf};

use funnel_envs::ant_arena::{AntArenaWorld, WALKER_OBS, walker_input};
use funnel_envs::ant_maze::AntMazeWorld;
use funnel_envs::maze::MazeTask;
use funnel_envs::{ActError, Actor, Batch, EpisodeRows, TaskGoal, World};
use funnel_rl::policy::RlPolicy;

use crate::ExpertError;
use crate::maze::GridPlanner;

/// The walker's directory under `experts/`.
pub const WALKER_DIR: &str = "ant-locomotion";

/// Observation components of an ant maze: qpos (15), qvel (14), time.
const QPOS: usize = 15;
const QVEL: usize = 14;

/// Where the walker is read from: `experts/ant-locomotion/policy.safetensors`.
pub fn default_walker() -> PathBuf {
    funnel_core::paths::experts_dir()
        .join(WALKER_DIR)
        .join(funnel_rl::run::POLICY_FILE)
}

/// The planner's look-ahead walked to by the arena's walker.
pub struct AntMazeExpert {
    planner: GridPlanner,
    walker: RlPolicy,
    max_distance: f64,
    task: MazeTask,
    env: String,
    name: String,
}

impl AntMazeExpert {
    pub const NAME: &'static str = "planner-walker";

    /// Whether `world` is an ant maze (its Table 1 task: a walking task's observation is
    /// already the walker's input).
    pub fn supports(world: &dyn World) -> bool {
        world
            .as_any()
            .downcast_ref::<AntMazeWorld>()
            .is_some_and(|m| m.walk().is_none())
    }

    /// The expert of the ant maze `world` with the walker at `path`; an error when the walker
    /// is missing, was trained on another arena config, or on another ant than the maze's.
    pub fn load(world: &dyn World, path: &Path) -> Result<Self, ExpertError> {
        let env = world.spec().id.clone();
        let plan_err = |message: String| ExpertError::Plan {
            env: env.clone(),
            message,
        };
        let maze = world
            .as_any()
            .downcast_ref::<AntMazeWorld>()
            .ok_or_else(|| plan_err("not an ant maze".into()))?;
        if maze.walk().is_some() {
            return Err(plan_err(
                "a walking task ([walk]): its observation is the walker's own input, so it has no planner-walker expert; a walker trained on it acts there itself (`funnel rl eval`)".into(),
            ));
        }
        let task = maze
            .maze_task()
            .ok_or_else(|| plan_err("no maze".into()))?
            .clone();
        let walker_err = |source: funnel_rl::RlError| ExpertError::Policy {
            env: env.clone(),
            path: path.to_path_buf(),
            source: Box::new(source),
        };
        if !path.is_file() {
            return Err(walker_err(funnel_rl::RlError::Config(format!(
                "the ant's walker is not at {} (the committed one is experts/{WALKER_DIR}; experts/{WALKER_DIR}/command.txt trains it again: docs/rl.md, the ant mazes' walker)",
                path.display()
            ))));
        }
        let walker = funnel_rl::policy::load(path).map_err(walker_err)?;
        let arena_id = walker.meta.get("env").cloned().unwrap_or_default();
        let arena_world = funnel_envs::load_shipped(&arena_id).map_err(|e| {
            walker_err(funnel_rl::RlError::Config(format!(
                "the walker's env '{arena_id}': {e}"
            )))
        })?;
        walker
            .check_env(arena_world.spec(), path)
            .map_err(walker_err)?;
        // the walker's training env: the ant arena, or an ant maze's walking task
        let (ant, max_distance) = if let Some(arena) =
            arena_world.as_any().downcast_ref::<AntArenaWorld>()
        {
            (arena.ant(), arena.targets().max_distance)
        } else if let Some((walk_maze, walk)) = arena_world
            .as_any()
            .downcast_ref::<AntMazeWorld>()
            .and_then(|m| m.walk().map(|w| (m, w)))
        {
            (walk_maze.ant(), walk.max_distance)
        } else {
            return Err(walker_err(funnel_rl::RlError::Config(format!(
                "the walker was trained on '{arena_id}', which is neither an ant arena nor an ant maze's walking task"
            ))));
        };
        if !ant.same_ant(maze.ant()) {
            return Err(walker_err(funnel_rl::RlError::Config(format!(
                "the walker's ant ('{arena_id}': {ant:?}) is not this maze's ({:?})",
                maze.ant()
            ))));
        }
        let bytes = std::fs::read(path).map_err(|source| {
            walker_err(funnel_rl::RlError::Io {
                path: path.to_path_buf(),
                source,
            })
        })?;
        // the walker's content in the name: evaluation caches and demo files tell them apart
        let name = format!(
            "{}-{}",
            Self::NAME,
            &funnel_core::hash::short_hash(&bytes)[..8]
        );
        Ok(Self {
            planner: GridPlanner::new(&task, &env)?.configured(&maze.planner()),
            walker,
            max_distance,
            task,
            env,
            name,
        })
    }

    pub fn planner(&self) -> &GridPlanner {
        &self.planner
    }

    /// The walker's inputs for ant-maze observations.
    fn inputs(&self, obs: &Batch) -> Batch {
        let mut data = Vec::with_capacity(obs.rows * WALKER_OBS);
        let (mut qpos, mut qvel) = (vec![0.0; QPOS], vec![0.0; QVEL]);
        for r in 0..obs.rows {
            let row = obs.row(r);
            for (d, s) in qpos.iter_mut().zip(&row[..QPOS]) {
                *d = f64::from(*s);
            }
            for (d, s) in qvel.iter_mut().zip(&row[QPOS..QPOS + QVEL]) {
                *d = f64::from(*s);
            }
            let aim = self.planner.aim([qpos[0], qpos[1]]);
            walker_input(&qpos, &qvel, aim, self.max_distance, &mut data);
        }
        Batch {
            rows: obs.rows,
            cols: WALKER_OBS,
            data,
        }
    }
}

impl Actor for AntMazeExpert {
    fn name(&self) -> &str {
        &self.name
    }

    /// Plans towards a goal given as the torso's `x`, `y` (observation components 0 and 1).
    fn retarget(&mut self, goal: &TaskGoal) -> bool {
        self.planner.retarget(&self.task, &self.env, goal)
    }

    fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        self.walker.episodes(rows);
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols < QPOS + QVEL {
            return Err(format!(
                "the ant-maze expert needs the ant's qpos and qvel ({} columns), got {}",
                QPOS + QVEL,
                obs.cols
            )
            .into());
        }
        self.walker.act(&self.inputs(obs))
    }
}
