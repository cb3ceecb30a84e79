//! Reinforcement learning of funnel: PPO and SAC on the native envs, the experts of the
//! imitation tasks that need a learned controller (locomotion, later the mazes' and Ant's).
//!
//! * [`ppo`]: one update at a time ([`ppo::Ppo::train_update`]), CleanRL's
//!   `ppo_continuous_action.py` read as a recipe.
//! * [`sac`]: twin Q, Polyak targets, tuned temperature, replay buffer
//!   ([`sac::Sac::train_update`]), CleanRL's `sac_continuous_action.py`.
//! * [`agent`]: the Gaussian actor-critic; [`policy`]: a trained policy as an
//!   [`funnel_envs::Actor`] and its checkpoint.
//! * [`task`]: a shaped task (waypoints, dense distance reward) over an env's dynamics.
//! * [`vec_env`]: many episodes stepped together (rayon), restarted when they end.
//! * [`normalize`]: running observation and return statistics.
//! * [`run`]: a run into a directory (resume, curve, evaluation), what `funnel rl train` does.
//!
//! Invariant: every random draw comes from the run seed through `funnel_core::seed`, never
//! from libtorch's generator; the same seed and config give the same numbers.

pub mod agent;
pub mod normalize;
pub mod pick;
pub mod policy;
pub mod ppo;
pub mod run;
pub mod sac;
pub mod task;
pub mod vec_env;

use std::path::PathBuf;

/// Why an RL run or a policy file failed.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    #[error("invalid RL run: {0}")]
    Config(String),
    #[error("cannot write {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot save {path}")]
    Save {
        path: PathBuf,
        #[source]
        source: funnel_models::checkpoint::CheckpointError,
    },
    #[error("cannot load {path}")]
    Load {
        path: PathBuf,
        #[source]
        source: funnel_models::checkpoint::CheckpointError,
    },
    #[error("{path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error(
        "{dir} holds another run ({found}, this one is {wanted}); choose another --out or remove it"
    )]
    OtherRun {
        dir: PathBuf,
        found: String,
        wanted: String,
    },
    #[error("stopped after update {update}; the same command resumes it from {dir}")]
    Stopped { update: usize, dir: PathBuf },
    #[error("evaluating the trained policy")]
    Eval(#[from] funnel_envs::RolloutError),
}
