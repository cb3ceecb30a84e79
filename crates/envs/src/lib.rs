//! Environments of funnel: the [`Env`] and [`World`] traits, the [`Actor`] interface that
//! agents implement, and the concrete worlds (MuJoCo physics through `mujoco-rs`).
//!
//! * A [`World`] is everything that is shared and immutable: the compiled MuJoCo model, the
//!   maze layout, the start distributions S_0 and S_R and the success test. It is `Sync` and
//!   cheap to share between threads (`Arc<dyn World>`).
//! * An [`Env`] is one running episode: its own `MjData`, its step counter. Make one per
//!   thread or per parallel episode with [`World::make_env`].
//! * Worlds are described by TOML files in `configs/envs/<id>.toml`; [`load_world`] reads one
//!   and dispatches on its `kind`. A new maze is a new file; a new kind of env is a new module
//!   plus one line in [`registry`].
//!
//! Invariants: envs never train and do no I/O beyond reading their config and assets. An env
//! is fully determined by its config and the start state it is reset to; all randomness comes
//! from the caller's [`funnel_core::seed::Rng`].

pub mod adroit;
pub mod ant_arena;
pub mod ant_maze;
pub mod build;
pub mod fetch;
pub mod locomotion;
pub mod maze;
pub mod planner;
pub mod point_maze;
pub mod registry;
pub mod rollout;

mod error;
mod types;

pub use error::EnvError;
pub use registry::{available_envs, load_shipped, load_world, load_world_with};
pub use rollout::{EpisodeActions, EpisodeResult, RolloutError, RolloutOptions, run_episodes};
pub use types::{
    ActError, Actor, Batch, Env, EnvSpec, EpisodeRows, EvalTrials, Landmark, StartGroup,
    StartState, Step, SuccessRule, TaskGoal, World,
};
