//! The config files of funnel, as plain data: what a run, a sweep and an env id are.
//!
//! * [`Method`]: the learning methods, one enum matched everywhere instead of strings.
//! * [`experiment`]: `configs/experiments/<method>/<env>.toml` ([`ExperimentConfig`]), with the
//!   method sections ([`BmilConfig`], [`ForwardConfig`], [`VinsConfig`]) and the trace
//!   settings they hold.
//! * [`sweep`]: sweep files expanded into jobs with resolved configs ([`sweep::plan`]).
//! * [`envs`]: env ids (the file stems of `configs/envs/`).
//! * [`rl`]: `configs/rl/<name>.toml` ([`rl::RlConfig`]): one reinforcement-learning run.
//! * [`adversarial`]: the adversarial methods of imitation across dynamics (RIME and its
//!   baselines), [`adversarial::AdversarialConfig`].
//! * [`identity`]: a config's identity, the hash of its canonical form (defaults left out).
//!
//! Invariant: serde and file reading only. This crate links neither libtorch nor MuJoCo, so
//! the coordinator plans sweeps without them; the crates that act on a config (models,
//! traces, trainers) depend on it, never the other way round.

pub mod adversarial;
pub mod dagger;
pub mod dart;
pub mod envs;
pub mod error;
pub mod experiment;
pub mod identity;
pub mod method;
pub mod model;
pub mod rl;
pub mod schedule;
pub mod sweep;
pub mod trace;
pub mod vins;

pub use dagger::{BetaSchedule, DaggerConfig};
pub use dart::DartConfig;
pub use error::{ConfigError, FieldError};
pub use experiment::{
    BmilConfig, DemoConfig, DemoLabels, EvalSection, ExperimentConfig, ForwardConfig, GmmConfig,
    LearnerConfig, PolicyConfig, PolicyHead, RecurrentCell, RecurrentConfig,
};
pub use method::{Method, Row};
pub use model::{LogvarBound, ModelTrainConfig};
pub use schedule::LengthSchedule;
pub use trace::{ActionStrategy, PerturbSteps, TraceNoise};
pub use vins::VinsConfig;
