//! A policy trained by funnel's RL (`funnel rl train`) as an expert: its mean action, on the
//! env it was trained on (the same id and config hash).

use std::path::{Path, PathBuf};

use funnel_envs::{ActError, Actor, Batch, EpisodeRows, World};
use funnel_rl::policy::{ActMode, RlPolicy};

use crate::ExpertError;

/// An RL policy acting by its mean.
pub struct RlExpert {
    policy: RlPolicy,
    name: String,
}

impl RlExpert {
    /// The built-in name of the RL expert committed for an env: `experts/<env>/` (under
    /// `$FUNNEL_EXPERTS`), so that one config field (`demos.expert = "rl"`) names each env's
    /// own trained policy.
    pub const NAME: &'static str = "rl";

    /// Where the committed RL expert of `env` lives.
    pub fn default_dir(env: &str) -> PathBuf {
        funnel_core::paths::experts_dir().join(env)
    }

    /// Whether an RL expert is committed for `env` (its policy file exists).
    pub fn available(env: &str) -> bool {
        Self::default_dir(env)
            .join(funnel_rl::run::POLICY_FILE)
            .is_file()
    }

    /// Whether `name` names a policy file rather than a built-in expert (it holds a path
    /// separator or ends in `.safetensors`).
    pub fn is_path(name: &str) -> bool {
        name.contains('/')
            || name.contains(std::path::MAIN_SEPARATOR)
            || name.ends_with(".safetensors")
    }

    /// Opens the policy at `path` (a run directory or its `policy.safetensors`) for `world`;
    /// with `sample_seed` it draws from its Gaussian with that seed instead of taking the mean.
    pub fn load(
        world: &dyn World,
        path: &Path,
        sample_seed: Option<u64>,
    ) -> Result<Self, ExpertError> {
        let file: PathBuf = if path.is_dir() {
            path.join(funnel_rl::run::POLICY_FILE)
        } else {
            path.to_path_buf()
        };
        let err = |source| ExpertError::Policy {
            env: world.spec().id.clone(),
            path: file.clone(),
            source: Box::new(source),
        };
        let mut policy = funnel_rl::policy::load(&file).map_err(err)?;
        if let Some(seed) = sample_seed {
            policy = policy.with_mode(ActMode::Sample(Box::new(funnel_core::seed::rng(seed))));
        }
        policy.check_env(world.spec(), &file).map_err(err)?;
        let bytes = std::fs::read(&file).map_err(|source| {
            err(funnel_rl::RlError::Io {
                path: file.clone(),
                source,
            })
        })?;
        let algorithm = policy.meta.get("algorithm").cloned().unwrap_or_default();
        // the file's content in the name: evaluation caches and demo files tell policies apart
        let sampled = if sample_seed.is_some() {
            "-sampled"
        } else {
            ""
        };
        let name = format!(
            "{algorithm}{sampled}-{}",
            &funnel_core::hash::short_hash(&bytes)[..8]
        );
        Ok(Self { policy, name })
    }
}

impl Actor for RlExpert {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        self.policy.act(obs)
    }

    fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        self.policy.episodes(rows);
    }
}
