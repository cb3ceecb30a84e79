//! A trained RL policy as an [`Actor`] and its checkpoint: the actor's variables as
//! safetensors (PPO: the whole actor-critic), with the observation normaliser (frozen; SAC
//! has none), the env, the resolved config and the seed in the metadata.

use std::collections::BTreeMap;
use std::path::Path;

use funnel_config::rl::RlConfig;
use funnel_core::seed::Rng;
use funnel_envs::{ActError, Actor, Batch, EnvSpec, EpisodeRows};
use rand::Rng as _;
use rand_distr::StandardNormal;

use crate::RlError;
use crate::agent::ActorCritic;
use crate::normalize::ObsNormalizer;
use crate::sac::SacActor;
use crate::task::{GOAL_LABELS, GoalTracker, Shaping};

/// How a policy acts.
#[derive(Debug)]
pub enum ActMode {
    /// The Gaussian's mean (evaluation, deterministic demos); SAC: tanh of it.
    Mean,
    /// A draw from the policy with its learned std (varied demos).
    Sample(Box<Rng>),
}

/// The network of a trained policy.
#[derive(Debug)]
pub enum PolicyNet {
    /// PPO's diagonal Gaussian (state-independent std), actions unbounded.
    Gaussian(ActorCritic),
    /// SAC's tanh-squashed Gaussian.
    Squashed(SacActor),
}

impl PolicyNet {
    pub fn obs_dim(&self) -> usize {
        match self {
            PolicyNet::Gaussian(ac) => ac.obs_dim,
            PolicyNet::Squashed(a) => a.obs_dim,
        }
    }

    pub fn act_dim(&self) -> usize {
        match self {
            PolicyNet::Gaussian(ac) => ac.act_dim,
            PolicyNet::Squashed(a) => a.act_dim,
        }
    }
}

/// Metadata key of a goal-conditioned policy (trained with a `[task]` with `goal_input`):
/// the observation components of the agent's position, `[x, y]`.
pub const GOAL_XY: &str = "goal_xy";

/// A trained policy: normalise, then the mean (or a draw) of its distribution.
pub struct RlPolicy {
    pub net: PolicyNet,
    pub obs_norm: ObsNormalizer,
    pub mode: ActMode,
    pub meta: BTreeMap<String, String>,
    /// A goal-conditioned policy's waypoints, followed per episode: its input is the env's
    /// observation with the point aimed at and the position appended.
    pub goal: Option<GoalTracker>,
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
        let (od, ad) = (self.net.obs_dim(), self.net.act_dim());
        let goal = if self.goal.is_some() {
            GOAL_LABELS.len()
        } else {
            0
        };
        if (od, ad) != (spec.obs_dim + goal, spec.act_dim) {
            return Err(mismatch(format!(
                "widths {od}/{ad} differ from the env's {}/{}{}",
                spec.obs_dim + goal,
                spec.act_dim,
                if goal > 0 {
                    " (its observation with the goal and position)"
                } else {
                    ""
                }
            )));
        }
        Ok(())
    }
}

impl Actor for RlPolicy {
    fn name(&self) -> &str {
        match self.net {
            PolicyNet::Gaussian(_) => "ppo",
            PolicyNet::Squashed(_) => "sac",
        }
    }

    fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        if let Some(goal) = &mut self.goal {
            goal.episodes(rows);
        }
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        let (od, ad) = (self.net.obs_dim(), self.net.act_dim());
        let with_goal;
        let obs = match &mut self.goal {
            Some(goal) => {
                with_goal = goal.input(obs)?;
                &with_goal
            }
            None => obs,
        };
        if obs.cols != od {
            return Err(
                format!("observations of width {}, the policy takes {od}", obs.cols).into(),
            );
        }
        let mut x = obs.data.clone();
        self.obs_norm.apply(&mut x);
        let actions = match (&self.net, &mut self.mode) {
            (PolicyNet::Gaussian(ac), ActMode::Mean) => ac.means(&x, obs.rows),
            (PolicyNet::Gaussian(ac), ActMode::Sample(rng)) => {
                let mut actions = ac.means(&x, obs.rows);
                let std: Vec<f32> = ac.log_std_values().iter().map(|l| l.exp()).collect();
                for row in actions.chunks_exact_mut(ad) {
                    for (a, s) in row.iter_mut().zip(&std) {
                        let z: f32 = rng.sample(StandardNormal);
                        *a += s * z;
                    }
                }
                actions
            }
            (PolicyNet::Squashed(a), ActMode::Mean) => a.means(&x, obs.rows),
            (PolicyNet::Squashed(a), ActMode::Sample(rng)) => a.draws(&x, obs.rows, rng),
        };
        Ok(Batch {
            rows: obs.rows,
            cols: ad,
            data: actions,
        })
    }
}

/// Metadata keys every policy checkpoint has.
const REQUIRED: [&str; 5] = ["algorithm", "env", "obs_dim", "act_dim", "hidden"];

/// Writes a PPO policy checkpoint: the networks and `meta` plus the normaliser and shapes.
pub fn save_gaussian(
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

/// Writes a SAC policy checkpoint: the actor and `meta` plus its shapes and log-std bounds.
pub fn save_squashed(
    actor: &SacActor,
    meta: &BTreeMap<String, String>,
    path: &Path,
) -> Result<(), RlError> {
    let mut meta = meta.clone();
    meta.insert("obs_dim".into(), actor.obs_dim.to_string());
    meta.insert("act_dim".into(), actor.act_dim.to_string());
    meta.insert(
        "hidden".into(),
        serde_json::to_string(&actor.hidden).unwrap_or_default(),
    );
    meta.insert("log_std_min".into(), actor.log_std_min.to_string());
    meta.insert("log_std_max".into(), actor.log_std_max.to_string());
    funnel_models::checkpoint::save(&actor.vs, path, &meta).map_err(|source| RlError::Save {
        path: path.to_path_buf(),
        source,
    })
}

/// The metadata of the checkpoint at `path`.
pub(crate) fn checkpoint_metadata(path: &Path) -> Result<BTreeMap<String, String>, RlError> {
    funnel_models::checkpoint::metadata(path).map_err(|source| RlError::Load {
        path: path.to_path_buf(),
        source,
    })
}

/// Opens a policy checkpoint (acting by its mean).
pub fn load(path: &Path) -> Result<RlPolicy, RlError> {
    let meta = checkpoint_metadata(path)?;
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
    let load_err = |source| RlError::Load {
        path: path.to_path_buf(),
        source,
    };
    let (net, obs_norm) = match meta["algorithm"].as_str() {
        "ppo" => {
            let obs_norm: ObsNormalizer = match meta.get("obs_norm") {
                Some(text) => {
                    serde_json::from_str(text).map_err(|e| bad(format!("`obs_norm`: {e}")))?
                }
                None => ObsNormalizer::new(obs_dim, 10.0, false),
            };
            if obs_norm.stats.dim() != obs_dim {
                return Err(bad(format!(
                    "the normaliser has {} components, the observation {obs_dim}",
                    obs_norm.stats.dim()
                )));
            }
            let mut ac = ActorCritic::shaped(obs_dim, act_dim, &hidden);
            funnel_models::checkpoint::load(&mut ac.vs, path).map_err(load_err)?;
            (PolicyNet::Gaussian(ac), obs_norm)
        }
        "sac" => {
            let bound = |key: &str| {
                let text = meta
                    .get(key)
                    .ok_or_else(|| bad(format!("no `{key}` in its metadata")))?;
                text.parse::<f64>()
                    .map_err(|_| bad(format!("`{key}` = '{text}' is not a number")))
            };
            let bounds = (bound("log_std_min")?, bound("log_std_max")?);
            let mut actor = SacActor::shaped(obs_dim, act_dim, &hidden, bounds);
            funnel_models::checkpoint::load(&mut actor.vs, path).map_err(load_err)?;
            (
                PolicyNet::Squashed(actor),
                ObsNormalizer::new(obs_dim, 10.0, false),
            )
        }
        other => return Err(bad(format!("`algorithm` = '{other}' is not ppo or sac"))),
    };
    let goal = match meta.get(GOAL_XY) {
        Some(text) => {
            let [x, y]: [usize; 2] = serde_json::from_str(text)
                .map_err(|e| bad(format!("`{GOAL_XY}` = '{text}': {e}")))?;
            let config = meta
                .get("config")
                .ok_or_else(|| bad(format!("`{GOAL_XY}` without the `config` of its task")))?;
            let cfg =
                RlConfig::parse(config, path).map_err(|e| bad(format!("its `config`: {e}")))?;
            let task = cfg
                .task
                .ok_or_else(|| bad(format!("`{GOAL_XY}` but its `config` has no [task]")))?;
            if obs_dim < GOAL_LABELS.len() || x.max(y) >= obs_dim - GOAL_LABELS.len() {
                return Err(bad(format!(
                    "`{GOAL_XY}` = {text} for an input of width {obs_dim}"
                )));
            }
            Some(GoalTracker::new(Shaping::at(&task, x, y)))
        }
        None => None,
    };
    Ok(RlPolicy {
        net,
        obs_norm,
        mode: ActMode::Mean,
        meta,
        goal,
    })
}
