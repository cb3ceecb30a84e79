//! Adversarial imitation across dynamics: RIME (Chae et al., ICML 2022) and its baselines.
//! One PPO policy acts in every sampled env (the same robot under scaled gravity or mass) and
//! is rewarded by discriminators that tell its steps from the experts' demos; the methods
//! differ in which discriminators they train and how their rewards combine.
//!
//! * [`discriminator`]: the penalised discriminator network (one or more heads on a trunk).
//! * [`scheme`]: what a method is ([`scheme::Scheme`]); one file per method:
//!   [`gail_single`], [`gail_mixture`], [`omme`], [`rime`], [`rime_wsd`].
//! * [`train`]: the learner (PPO + discriminators, one update at a time).
//! * [`run`]: a run into a directory (demos, resume, the trained policy, its evaluation).
//! * [`bc_pooled`]: the non-adversarial baseline, BC on the pooled demos.
//! * [`grid`]: the trained policy over a grid of scaled gravity and / or mass.
//!
//! Adding a method = one file with a [`scheme::Scheme`], one variant of
//! `funnel_config::adversarial::AdversarialMethod` and one arm in [`scheme::scheme`].

pub mod bc_pooled;
pub mod discriminator;
pub mod gail_mixture;
pub mod gail_single;
pub mod grid;
pub mod omme;
pub mod rime;
pub mod rime_wsd;
pub mod run;
pub mod scheme;
pub mod train;

use std::path::PathBuf;

/// Why an adversarial run failed.
#[derive(Debug, thiserror::Error)]
pub enum AdversarialError {
    #[error("invalid adversarial run: {0}")]
    Config(String),
    #[error("cannot load env '{env}'")]
    Env {
        env: String,
        #[source]
        source: Box<funnel_envs::EnvError>,
    },
    #[error("cannot make the demos of '{env}' with the expert {expert}")]
    Expert {
        env: String,
        expert: PathBuf,
        #[source]
        source: Box<funnel_experts::ExpertError>,
    },
    #[error("collecting the demos of '{env}'")]
    Demos {
        env: String,
        #[source]
        source: Box<funnel_experts::demos::DemoError>,
    },
    #[error("the saved run state: {0}")]
    State(String),
    #[error(transparent)]
    Rl(#[from] funnel_rl::RlError),
    #[error("cannot write {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}")]
    Checkpoint {
        path: PathBuf,
        #[source]
        source: funnel_models::checkpoint::CheckpointError,
    },
}
