//! A trained RL policy as an [`Actor`] and its checkpoint: the actor-critic's variables as
//! safetensors, with the observation normaliser (frozen), the env, the resolved config and
//! the seed in the metadata.

use std::collections::BTreeMap;
use std::path::Path;

use funnel_core::seed::Rng;
use funnel_envs::{ActError, Actor, Batch, EnvSpec};
use rand::Rng as _;
use rand_distr::StandardNormal;

use crate::RlError;
use crate::agent::ActorCritic;
use crate::normalize::ObsNormalizer;

/// How a policy acts.
#[derive(Debug)]
pub enum ActMode {
    /// The Gaussian's mean (evaluation, deterministic demos).
    Mean,
    /// A draw from the Gaussian with its learned std (varied demos).
    Sample(Box<Rng>),
}

/// A trained PPO policy: normalise, then the mean (or a draw) of its Gaussian.
pub struct RlPolicy {
    pub ac: ActorCritic,
    pub obs_norm: ObsNormalizer,
    pub mode: ActMode,
    pub meta: BTreeMap<String, String>,
}

impl RlPolicy {
    /// The same policy acting by `mode`.
    pub fn with_mode(mut self, mode: ActMode) -> Self {
        self.mode = mode;
        self
    }

    /// Checks that the policy was trained on this env (id, config hash, widths).
    pub fn check_env(&self, spec: &EnvSpec, path: &Path) -> Result<(), RlError> {
        let mismatch = |message: String| RlError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        let env = self.meta.get("env").map(String::as_str).unwrap_or("");
        if env != spec.id {
            return Err(mismatch(format!(
                "trained on env '{env}', not '{}'",
                spec.id
            )));
        }
        let hash = self
            .meta
            .get("env_config_hash")
            .map(String::as_str)
            .unwrap_or("");
        if hash != spec.config_hash {
            return Err(mismatch(format!(
                "trained on another config of '{}' (hash {hash}, now {})",
                spec.id, spec.config_hash
            )));
        }
        if (self.ac.obs_dim, self.ac.act_dim) != (spec.obs_dim, spec.act_dim) {
            return Err(mismatch(format!(
                "widths {}/{} differ from the env's {}/{}",
                self.ac.obs_dim, self.ac.act_dim, spec.obs_dim, spec.act_dim
            )));
        }
        Ok(())
    }
}

impl Actor for RlPolicy {
    fn name(&self) -> &str {
        "ppo"
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols != self.ac.obs_dim {
            return Err(format!(
                "observations of width {}, the policy takes {}",
                obs.cols, self.ac.obs_dim
            )
            .into());
        }
        let mut x = obs.data.clone();
        self.obs_norm.apply(&mut x);
        let mut actions = self.ac.means(&x, obs.rows);
        if let ActMode::Sample(rng) = &mut self.mode {
            let std: Vec<f32> = self.ac.log_std_values().iter().map(|l| l.exp()).collect();
            for row in actions.chunks_exact_mut(self.ac.act_dim) {
                for (a, s) in row.iter_mut().zip(&std) {
                    let z: f32 = rng.sample(StandardNormal);
                    *a += s * z;
                }
            }
        }
        Ok(Batch {
            rows: obs.rows,
            cols: self.ac.act_dim,
            data: actions,
        })
    }
}

/// Metadata keys every policy checkpoint has.
const REQUIRED: [&str; 5] = ["algorithm", "env", "obs_dim", "act_dim", "hidden"];

/// Writes the policy checkpoint: the networks and `meta` plus the normaliser and shapes.
pub fn save(
    ac: &ActorCritic,
    obs_norm: &ObsNormalizer,
    meta: &BTreeMap<String, String>,
    path: &Path,
) -> Result<(), RlError> {
    let mut meta = meta.clone();
    meta.insert("obs_dim".into(), ac.obs_dim.to_string());
    meta.insert("act_dim".into(), ac.act_dim.to_string());
    meta.insert(
        "hidden".into(),
        serde_json::to_string(&ac.hidden).unwrap_or_default(),
    );
    meta.insert(
        "obs_norm".into(),
        serde_json::to_string(obs_norm).unwrap_or_default(),
    );
    funnel_models::checkpoint::save(&ac.vs, path, &meta).map_err(|source| RlError::Save {
        path: path.to_path_buf(),
        source,
    })
}

/// Opens a policy checkpoint (acting by its mean).
pub fn load(path: &Path) -> Result<RlPolicy, RlError> {
    let meta = funnel_models::checkpoint::metadata(path).map_err(|source| RlError::Load {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |message: String| RlError::Checkpoint {
        path: path.to_path_buf(),
        message,
    };
    for key in REQUIRED {
        if !meta.contains_key(key) {
            return Err(bad(format!("no `{key}` in its metadata: not an RL policy")));
        }
    }
    let number = |key: &str| {
        meta[key]
            .parse::<usize>()
            .map_err(|_| bad(format!("`{key}` = '{}' is not a number", meta[key])))
    };
    let (obs_dim, act_dim) = (number("obs_dim")?, number("act_dim")?);
    let hidden: Vec<usize> = serde_json::from_str(&meta["hidden"])
        .map_err(|e| bad(format!("`hidden` = '{}': {e}", meta["hidden"])))?;
    let obs_norm: ObsNormalizer = match meta.get("obs_norm") {
        Some(text) => serde_json::from_str(text).map_err(|e| bad(format!("`obs_norm`: {e}")))?,
        None => ObsNormalizer::new(obs_dim, 10.0, false),
    };
    if obs_norm.stats.dim() != obs_dim {
        return Err(bad(format!(
            "the normaliser has {} components, the observation {obs_dim}",
            obs_norm.stats.dim()
        )));
    }
    let mut ac = ActorCritic::shaped(obs_dim, act_dim, &hidden);
    funnel_models::checkpoint::load(&mut ac.vs, path).map_err(|source| RlError::Load {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(RlPolicy {
        ac,
        obs_norm,
        mode: ActMode::Mean,
        meta,
    })
}
