//! Experts (the demonstrators), demo collection and the demo file format.
//!
//! * [`maze`]: BFS shortest path on the maze grid + a waypoint controller for the Point
//!   agent. It answers "what would you do here?" for any observation, so it also serves as
//!   the query expert for interactive methods later.
//! * [`fetch`]: scripted Push and PickAndPlace controllers for the Fetch tasks.
//! * [`rl`]: a policy trained by `funnel rl train` (the point mazes' SAC demonstrators, the
//!   locomotion experts) as an expert.
//! * [`ant`]: the ant mazes' expert: the planner's look-ahead point, walked to by a policy
//!   trained in the ant arena.
//! * [`mjrl`]: the pretrained DAPG policy of Adroit Relocate, read at run time from a path.
//! * [`demos`]: running an expert from S_0, keeping only successful episodes, and the
//!   safetensors demo file (with metadata) that every method trains from.
//!
//! Invariant: experts act from observations only; nothing here learns from demos.

pub mod ant;
pub mod demos;
pub mod fetch;
pub mod maze;
pub mod mjrl;
pub mod rl;

use std::sync::Arc;

use funnel_envs::{Actor, World};

/// Why an expert could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ExpertError {
    #[error("env '{env}' has no expert named '{name}'; available: {available}")]
    Unknown {
        env: String,
        name: String,
        available: String,
    },
    #[error("cannot plan in env '{env}': {message}")]
    Plan { env: String, message: String },
    #[error("the DAPG expert of env '{env}' at {path}: {message}")]
    Dapg {
        env: String,
        path: std::path::PathBuf,
        message: String,
    },
    #[error(
        "expert '{name}' of env '{env}' acts as a function of the state: it has no action distribution to sample (use demos.action_noise)"
    )]
    NoDistribution { env: String, name: String },
    #[error("cannot use the RL policy {path} as the expert of env '{env}'")]
    Policy {
        env: String,
        path: std::path::PathBuf,
        #[source]
        source: Box<funnel_rl::RlError>,
    },
}

impl From<funnel_envs::planner::PlanError> for ExpertError {
    fn from(e: funnel_envs::planner::PlanError) -> Self {
        ExpertError::Plan {
            env: e.env,
            message: e.message,
        }
    }
}

/// Names of the experts available for `world`.
pub fn expert_names(world: &dyn World) -> Vec<&'static str> {
    let mut names = Vec::new();
    if maze::PointMazeExpert::supports(world) {
        names.push(maze::PointMazeExpert::NAME);
    }
    if fetch::FetchPushExpert::supports(world) {
        names.push(fetch::FetchPushExpert::NAME);
    }
    if fetch::FetchPickPlaceExpert::supports(world) {
        names.push(fetch::FetchPickPlaceExpert::NAME);
    }
    if mjrl::DapgExpert::supports(world) {
        names.push(mjrl::DapgExpert::NAME);
    }
    if ant::AntMazeExpert::supports(world) {
        names.push(ant::AntMazeExpert::NAME);
    }
    if rl::RlExpert::available(&world.spec().id) {
        names.push(rl::RlExpert::NAME);
    }
    names
}

/// How an expert acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Acting {
    /// Its action for the state (an RL or DAPG policy's mean).
    #[default]
    Mean,
    /// Draws from its own action distribution with this seed (RL and DAPG policies; the
    /// paper's Relocate demos).
    Sample(u64),
}

/// Builds the expert `name` for `world`: `"expert"` picks the env's default expert, a
/// built-in expert's name that one (`"rl"`: the policy committed under `experts/<env>/`), and
/// a path (see [`rl::RlExpert::is_path`]) a policy trained by `funnel rl train` on this env.
pub fn make_expert(world: &Arc<dyn World>, name: &str) -> Result<Box<dyn Actor>, ExpertError> {
    make_expert_acting(world, name, Acting::Mean)
}

/// [`make_expert`], acting as `acting` says: a name ending in `.pickle` is a DAPG policy file;
/// sampling is refused for experts that act as a function of the state.
pub fn make_expert_acting(
    world: &Arc<dyn World>,
    name: &str,
    acting: Acting,
) -> Result<Box<dyn Actor>, ExpertError> {
    let sample_seed = match acting {
        Acting::Mean => None,
        Acting::Sample(seed) => Some(seed),
    };
    if mjrl::is_path(name) {
        return Ok(Box::new(mjrl::DapgExpert::load(
            world.as_ref(),
            std::path::Path::new(name),
            sample_seed,
        )?));
    }
    if rl::RlExpert::is_path(name) {
        return Ok(Box::new(rl::RlExpert::load(
            world.as_ref(),
            std::path::Path::new(name),
            sample_seed,
        )?));
    }
    let names = expert_names(world.as_ref());
    let chosen = if name == "expert" {
        names.first().copied()
    } else {
        names.iter().copied().find(|n| *n == name)
    };
    if let (Some(name), Some(_)) = (chosen, sample_seed)
        && name != mjrl::DapgExpert::NAME
        && name != maze::PointMazeExpert::NAME
        && name != rl::RlExpert::NAME
    {
        return Err(ExpertError::NoDistribution {
            env: world.spec().id.clone(),
            name: name.to_string(),
        });
    }
    match chosen {
        Some(mjrl::DapgExpert::NAME) => Ok(Box::new(mjrl::DapgExpert::load(
            world.as_ref(),
            &mjrl::default_path(),
            sample_seed,
        )?)),
        Some(ant::AntMazeExpert::NAME) => Ok(Box::new(ant::AntMazeExpert::load(
            world.as_ref(),
            &ant::default_walker(),
        )?)),
        Some(maze::PointMazeExpert::NAME) => {
            let planner = maze::PointMazeExpert::new(world.as_ref())?;
            Ok(Box::new(match sample_seed {
                Some(seed) => planner.sampling(seed)?,
                None => planner,
            }))
        }
        Some(rl::RlExpert::NAME) => Ok(Box::new(rl::RlExpert::load(
            world.as_ref(),
            &rl::RlExpert::default_dir(&world.spec().id),
            sample_seed,
        )?)),
        Some(fetch::FetchPushExpert::NAME) => {
            Ok(Box::new(fetch::FetchPushExpert::new(world.as_ref())?))
        }
        Some(fetch::FetchPickPlaceExpert::NAME) => {
            Ok(Box::new(fetch::FetchPickPlaceExpert::new(world.as_ref())?))
        }
        _ => Err(ExpertError::Unknown {
            env: world.spec().id.clone(),
            name: name.to_string(),
            available: if names.is_empty() {
                "none".into()
            } else {
                names.join(", ")
            },
        }),
    }
}
