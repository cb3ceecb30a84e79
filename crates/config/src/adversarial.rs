//! The adversarial methods of imitation across dynamics (RIME, Chae et al. 2022, and its
//! baselines): one policy trained by PPO in every sampled env at once, rewarded by
//! discriminators of the experts' demos. A study, `configs/studies/<study>.toml`, is what the
//! methods of one table share (the sampled dynamics, the budget, the demos, the grid); a run
//! is a study with a method ([`AdversarialConfig::parse_study`]):
//!
//! ```toml
//! envs = ["hopper-gravity0.5", "hopper-gravity1.5"]   # the sampled dynamics
//! steps_per_env = 10_000_000
//! [demos]
//! episodes = 50                                       # per sampled env, from experts/<env>
//! [ppo]                                               # funnel_config::rl::PpoConfig over RIME's
//! update_epochs = 4
//! [discriminator]                                     # every field optional (RIME's values)
//! [eval]
//! env = "hopper"                                      # the nominal env the grid scales
//! parameters = ["gravity"]                            # or ["mass"], or both (a 2-D grid)
//! ```

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::rl::PpoConfig;
use crate::{ConfigError, FieldError};

/// The adversarial methods. Each is a choice of discriminators and of how their rewards make
/// the reward of each sampled env.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdversarialMethod {
    /// One discriminator per env: env i's rollouts against expert i.
    GailSingle,
    /// One discriminator: every expert against every env's rollouts.
    GailMixture,
    /// N x N discriminators D_ij (env i against expert j); env i is rewarded by the j whose
    /// rewards are lowest on average over the rollout.
    Omme,
    /// N x N discriminators D_ij; env i's reward is the minimum over j, step by step.
    Rime,
    /// RIME with one network per env: a shared trunk and one head per expert.
    RimeWsd,
    /// Not adversarial: behaviour cloning on the pooled demos of every sampled env (the
    /// baseline of RIME's tables), a Gaussian policy of PPO's shape trained by MSE on its mean.
    BcPooled,
}

impl AdversarialMethod {
    pub const ALL: [AdversarialMethod; 6] = [
        AdversarialMethod::GailSingle,
        AdversarialMethod::GailMixture,
        AdversarialMethod::Omme,
        AdversarialMethod::Rime,
        AdversarialMethod::RimeWsd,
        AdversarialMethod::BcPooled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            AdversarialMethod::GailSingle => "gail-single",
            AdversarialMethod::GailMixture => "gail-mixture",
            AdversarialMethod::Omme => "omme",
            AdversarialMethod::Rime => "rime",
            AdversarialMethod::RimeWsd => "rime-wsd",
            AdversarialMethod::BcPooled => "bc-pooled",
        }
    }
}

impl fmt::Display for AdversarialMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not an adversarial method.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown adversarial method '{name}'; known: {known}")]
pub struct UnknownAdversarialMethod {
    pub name: String,
    pub known: String,
}

impl FromStr for AdversarialMethod {
    type Err = UnknownAdversarialMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownAdversarialMethod {
                name: s.to_string(),
                known: Self::ALL.map(Self::as_str).join(", "),
            })
    }
}

/// One adversarial run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdversarialConfig {
    pub method: AdversarialMethod,
    #[serde(default)]
    pub description: String,
    /// The sampled dynamics: env ids (`configs/envs/<id>.toml`) of one observation and
    /// action shape, each with an expert.
    pub envs: Vec<String>,
    /// Env steps in each sampled env (the run takes `steps_per_env * envs.len()`).
    pub steps_per_env: u64,
    #[serde(default)]
    pub demos: AdversarialDemos,
    /// PPO of the policy; its `normalize_reward` must be off (the discriminators' rewards
    /// have their own scale) and `num_envs` counts the envs of each sampled dynamics.
    #[serde(default = "rime_ppo", deserialize_with = "over_rime_ppo")]
    pub ppo: PpoConfig,
    #[serde(default)]
    pub discriminator: DiscriminatorConfig,
    /// Only for `bc-pooled` (its defaults apply when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bc: Option<PooledBcConfig>,
    #[serde(default)]
    pub eval: DynamicsEval,
}

/// `bc-pooled`: the policy's mean (PPO's actor, `ppo.hidden` wide) fitted by MSE to the
/// pooled demo actions, inputs normalised by the demo states' mean and std.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PooledBcConfig {
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
}

impl Default for PooledBcConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            batch_size: 256,
            learning_rate: 1e-3,
        }
    }
}

/// The demos: `episodes` successful episodes of each sampled env's expert (its mean action),
/// collected with a seed derived from the run seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdversarialDemos {
    pub episodes: usize,
    /// The experts, one per env, in the order of `envs` (a policy file or a directory holding
    /// `policy.safetensors`); empty: `<experts dir>/<env>` for each env (the checkout's
    /// `experts/`, or `$FUNNEL_EXPERTS`).
    pub experts: Vec<String>,
}

impl Default for AdversarialDemos {
    fn default() -> Self {
        Self {
            episodes: 50,
            experts: Vec::new(),
        }
    }
}

/// RIME's PPO (its `arguments.py`): CleanRL's defaults with 4 epochs per update and no reward
/// scaling of its own.
pub fn rime_ppo() -> PpoConfig {
    PpoConfig {
        update_epochs: 4,
        normalize_reward: false,
        ..PpoConfig::default()
    }
}

/// A `[ppo]` section: its fields over [`rime_ppo`]'s (not over CleanRL's defaults).
fn over_rime_ppo<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PpoConfig, D::Error> {
    use serde::de::Error as _;
    let given = toml::Table::deserialize(d)?;
    let mut table = toml::Table::try_from(rime_ppo()).map_err(D::Error::custom)?;
    for (k, v) in given {
        table.insert(k, v);
    }
    // unknown fields are refused by PpoConfig itself
    PpoConfig::deserialize(toml::Value::Table(table)).map_err(D::Error::custom)
}

/// The discriminators: an MLP of (normalised state, action) to a logit, trained with binary
/// cross-entropy (expert 1, policy 0) and a gradient penalty on uniform interpolates; the
/// reward of a step is `-ln(1 - sigmoid(D) + 1e-8)` over the running std of its discounted
/// return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DiscriminatorConfig {
    /// Hidden widths (tanh).
    pub hidden: Vec<usize>,
    pub learning_rate: f64,
    /// Policy and expert samples per minibatch (each).
    pub batch_size: usize,
    /// Passes over the rollout per PPO update.
    pub epochs: usize,
    /// For the first `warmup_updates` updates, `warmup_epochs` passes instead; the
    /// observation normaliser is updated during them and frozen after.
    pub warmup_updates: usize,
    pub warmup_epochs: usize,
    /// Weight of `(||grad D(x)|| - 1)^2`.
    pub gradient_penalty: f64,
}

impl Default for DiscriminatorConfig {
    fn default() -> Self {
        Self {
            hidden: vec![100, 100],
            learning_rate: 1e-3,
            batch_size: 128,
            epochs: 5,
            warmup_updates: 10,
            warmup_epochs: 100,
            gradient_penalty: 10.0,
        }
    }
}

/// Which dynamics parameter a grid scales.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DynamicsParameter {
    Gravity,
    Mass,
}

impl DynamicsParameter {
    /// The env config field that scales it.
    pub fn field(self) -> &'static str {
        match self {
            DynamicsParameter::Gravity => "gravity_scale",
            DynamicsParameter::Mass => "mass_scale",
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            DynamicsParameter::Gravity => "gravity",
            DynamicsParameter::Mass => "mass",
        }
    }
}

/// The evaluation over a grid of dynamics: the trained policy's mean action, `episodes`
/// episodes per grid value, the env's own return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamicsEval {
    /// The nominal env the grid scales (its `gravity_scale` / `mass_scale` set to each grid
    /// value): required.
    pub env: String,
    pub parameters: Vec<DynamicsParameter>,
    /// The scales of each parameter (RIME: 0.10 .. 2.30 by 0.05 for one parameter; 0.5 ..
    /// 1.5 by 0.2 on both for the 2-D grid).
    pub scales: Vec<f64>,
    pub episodes: usize,
}

impl Default for DynamicsEval {
    fn default() -> Self {
        Self {
            env: String::new(),
            parameters: vec![DynamicsParameter::Gravity],
            scales: (0..45).map(|i| 0.10 + 0.05 * f64::from(i)).collect(),
            episodes: 10,
        }
    }
}

impl AdversarialConfig {
    /// Reads, parses and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::parse(&crate::error::read(path)?, path)
    }

    /// Parses and validates config text (`path` is used in messages).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        crate::error::parse_validated(text, path, Self::validate)
    }

    /// Reads a study (`configs/studies/<study>.toml`) run by `method`; see
    /// [`AdversarialConfig::parse_study`].
    pub fn load_study(path: &Path, method: Option<AdversarialMethod>) -> Result<Self, ConfigError> {
        Self::parse_study(&crate::error::read(path)?, path, method)
    }

    /// Parses a study, every field but `method` (the dynamics, budget, demos and evaluation
    /// every method of a table shares), as run by `method`; or, with `method` `None`, a whole
    /// config that names its method. A file that names another method than `method` is
    /// refused.
    pub fn parse_study(
        text: &str,
        path: &Path,
        method: Option<AdversarialMethod>,
    ) -> Result<Self, ConfigError> {
        let Some(method) = method else {
            return Self::parse(text, path);
        };
        let parse_err = |source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        };
        let mut table: toml::Table = toml::from_str(text).map_err(parse_err)?;
        if let Some(named) = table.get("method").and_then(toml::Value::as_str)
            && named != method.as_str()
        {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                source: FieldError::new(
                    "method",
                    format!("the file names '{named}', the run is of '{method}'"),
                ),
            });
        }
        table.insert("method".into(), method.as_str().into());
        let cfg = Self::deserialize(toml::Value::Table(table)).map_err(parse_err)?;
        cfg.validate().map_err(|source| ConfigError::Invalid {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        if self.envs.is_empty() || self.envs.iter().any(String::is_empty) {
            return Err(FieldError::new("envs", "must name at least one env"));
        }
        if let Some(dup) = self
            .envs
            .iter()
            .enumerate()
            .find(|(i, e)| self.envs[..*i].contains(e))
        {
            return Err(FieldError::new(
                "envs",
                format!("'{}' is listed twice", dup.1),
            ));
        }
        if self.steps_per_env == 0 {
            return Err(FieldError::new("steps_per_env", "must be at least 1"));
        }
        let d = &self.demos;
        if d.episodes == 0 {
            return Err(FieldError::new("demos.episodes", "must be at least 1"));
        }
        if !d.experts.is_empty() && d.experts.len() != self.envs.len() {
            return Err(FieldError::new(
                "demos.experts",
                format!(
                    "lists {} experts for {} envs: one per env, or none for experts/<env>",
                    d.experts.len(),
                    self.envs.len()
                ),
            ));
        }
        self.ppo.validate().map_err(|e| e.under("ppo"))?;
        if self.ppo.normalize_reward {
            return Err(FieldError::new(
                "ppo.normalize_reward",
                "must be false: the discriminators' rewards are scaled by their own returns",
            ));
        }
        let disc = &self.discriminator;
        if disc.hidden.is_empty() || disc.hidden.contains(&0) {
            return Err(FieldError::new(
                "discriminator.hidden",
                "must list at least one positive width",
            ));
        }
        for (field, v) in [
            ("batch_size", disc.batch_size),
            ("epochs", disc.epochs),
            ("warmup_epochs", disc.warmup_epochs),
        ] {
            if v == 0 {
                return Err(FieldError::new(
                    format!("discriminator.{field}"),
                    "must be at least 1",
                ));
            }
        }
        if disc.batch_size > self.ppo.batch_size() {
            return Err(FieldError::new(
                "discriminator.batch_size",
                format!(
                    "{} is more than a rollout of one env ({} steps)",
                    disc.batch_size,
                    self.ppo.batch_size()
                ),
            ));
        }
        if !(disc.learning_rate.is_finite() && disc.learning_rate > 0.0) {
            return Err(FieldError::new(
                "discriminator.learning_rate",
                format!("must be positive, got {}", disc.learning_rate),
            ));
        }
        if !(disc.gradient_penalty.is_finite() && disc.gradient_penalty >= 0.0) {
            return Err(FieldError::new(
                "discriminator.gradient_penalty",
                format!("must be >= 0, got {}", disc.gradient_penalty),
            ));
        }
        match (&self.bc, self.method) {
            (Some(_), m) if m != AdversarialMethod::BcPooled => {
                return Err(FieldError::new(
                    "bc",
                    format!("method '{m}' does not use a [bc] section; remove it"),
                ));
            }
            (Some(bc), _) => {
                if bc.epochs == 0 || bc.batch_size == 0 {
                    return Err(FieldError::new(
                        "bc",
                        "epochs and batch_size must be at least 1",
                    ));
                }
                if !(bc.learning_rate.is_finite() && bc.learning_rate > 0.0) {
                    return Err(FieldError::new(
                        "bc.learning_rate",
                        format!("must be positive, got {}", bc.learning_rate),
                    ));
                }
            }
            (None, _) => {}
        }
        let e = &self.eval;
        if e.env.is_empty() {
            return Err(FieldError::new(
                "eval.env",
                "must name the nominal env the grid scales (e.g. \"hopper\")",
            ));
        }
        if e.episodes == 0 {
            return Err(FieldError::new("eval.episodes", "must be at least 1"));
        }
        if e.parameters.is_empty() || e.parameters.len() > 2 {
            return Err(FieldError::new(
                "eval.parameters",
                "must list one parameter (a 1-D grid) or two (a 2-D grid)",
            ));
        }
        if e.parameters.len() == 2 && e.parameters[0] == e.parameters[1] {
            return Err(FieldError::new(
                "eval.parameters",
                "a 2-D grid needs two different parameters",
            ));
        }
        if e.scales.is_empty() || e.scales.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(FieldError::new("eval.scales", "must list positive scales"));
        }
        Ok(())
    }

    /// The resolved config as TOML, every field written out (saved with checkpoints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The canonical form: the fields that differ from their defaults, keys sorted (as
    /// [`crate::ExperimentConfig::canonical`]): a field added later with a default leaves
    /// every existing config's identity as it was.
    pub fn canonical(&self) -> serde_json::Value {
        use crate::identity::{prune, to_value};
        let defaults = serde_json::json!({
            "description": "",
            "demos": to_value(&AdversarialDemos::default()),
            "ppo": to_value(&rime_ppo()),
            "discriminator": to_value(&DiscriminatorConfig::default()),
            "bc": to_value(&PooledBcConfig::default()),
            "eval": to_value(&DynamicsEval::default()),
        });
        prune(to_value(self), Some(&defaults))
            .unwrap_or_else(|| serde_json::Value::Object(Default::default()))
    }

    /// The config's identity: the hash of [`AdversarialConfig::canonical`] (16 hex digits).
    pub fn hash(&self) -> String {
        funnel_core::hash::short_hash(self.canonical().to_string().as_bytes())
    }

    /// The config with its training budget scaled by `budget` (a sweep's `budget`): the env
    /// steps per sampled env and, for `bc-pooled`, the BC epochs (each at least 1 PPO
    /// rollout / 1 epoch).
    pub fn with_budget(&self, budget: f64) -> Self {
        let mut c = self.clone();
        if (budget - 1.0).abs() < 1e-12 {
            return c;
        }
        let f = budget.max(0.0);
        let rollout = self.ppo.batch_size() as u64;
        c.steps_per_env = ((self.steps_per_env as f64 * f).round() as u64).max(rollout);
        if self.method == AdversarialMethod::BcPooled {
            let bc = c.bc.get_or_insert_with(PooledBcConfig::default);
            bc.epochs = ((bc.epochs as f64 * f).round() as usize).max(1);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<AdversarialConfig, String> {
        AdversarialConfig::parse(text, Path::new("x.toml")).map_err(|e| match e {
            ConfigError::Invalid { source, .. } => source.to_string(),
            other => format!("{other}: {:?}", std::error::Error::source(&other)),
        })
    }

    const TOP: &str = "method = \"rime\"\nenvs = [\"a\", \"b\"]\nsteps_per_env = 4096\n";
    const EVAL: &str = "[eval]\nenv = \"a\"\n";

    /// The minimal config with `section` (a TOML table) added.
    fn with(section: &str) -> String {
        format!("{TOP}{section}{EVAL}")
    }

    #[test]
    fn defaults_are_rimes() {
        let c = parse(&with("")).expect("valid");
        assert_eq!(c.method, AdversarialMethod::Rime);
        assert_eq!((c.ppo.update_epochs, c.ppo.normalize_reward), (4, false));
        let d = &c.discriminator;
        assert_eq!((d.batch_size, d.epochs, d.warmup_epochs), (128, 5, 100));
        assert_eq!(
            (d.hidden.clone(), d.gradient_penalty),
            (vec![100, 100], 10.0)
        );
        assert_eq!(c.eval.scales.len(), 45);
        // a [ppo] section changes its fields only: the rest stay RIME's
        let c = parse(&with("[ppo]\nnum_steps = 256\n")).expect("valid");
        assert_eq!((c.ppo.num_steps, c.ppo.update_epochs), (256, 4));
        assert!(!c.ppo.normalize_reward);
        assert!(parse(&with("[ppo]\nnum_stepz = 64\n")).is_err());
        assert!((c.eval.scales[44] - 2.30).abs() < 1e-9);
    }

    #[test]
    fn identity_ignores_defaults_written_out_and_budget_scales_training() {
        let minimal = parse(&with("")).expect("valid");
        let written = parse(&minimal.to_toml()).expect("its own TOML");
        assert_eq!(minimal.hash(), written.hash());
        let other = parse(&with("[discriminator]\nepochs = 6\n")).expect("valid");
        assert_ne!(minimal.hash(), other.hash());
        let keys: Vec<String> = minimal
            .canonical()
            .as_object()
            .map(|m| m.keys().cloned().collect())
            .unwrap_or_default();
        assert_eq!(keys, ["envs", "eval", "method", "steps_per_env"]);
        let scaled = minimal.with_budget(0.5);
        assert_eq!(scaled.steps_per_env, 2048);
        assert_ne!(scaled.hash(), minimal.hash());
        // never below one rollout of each env
        assert_eq!(minimal.with_budget(1e-6).steps_per_env, 2048);
        let bc = parse(&with("").replace("\"rime\"", "\"bc-pooled\"")).expect("valid");
        assert_eq!(bc.with_budget(0.1).bc.expect("bc").epochs, 10);
    }

    #[test]
    fn bad_fields_are_named() {
        let cases = [
            (with("").replace("[\"a\", \"b\"]", "[\"a\", \"a\"]"), "envs"),
            (with("").replace("4096", "0"), "steps_per_env"),
            (
                with("[ppo]\nnormalize_reward = true\n"),
                "ppo.normalize_reward",
            ),
            (with("[demos]\nexperts = [\"x\"]\n"), "demos.experts"),
            (
                with("[discriminator]\nbatch_size = 5000\n"),
                "discriminator.batch_size",
            ),
            (
                format!("{}parameters = [\"mass\", \"mass\"]\n", with("")),
                "eval.parameters",
            ),
            (with("").replace("env = \"a\"", "episodes = 3"), "eval.env"),
        ];
        for (text, field) in cases {
            let e = parse(&text).expect_err(field);
            assert!(e.contains(&format!("`{field}`")), "{field}: {e}");
        }
        assert!(parse(&with("").replace("rime", "gail")).is_err());
    }
}
