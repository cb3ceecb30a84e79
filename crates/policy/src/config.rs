//! Experiment configs: `configs/experiments/<method>/<env>.toml`.
//!
//! Every hyper-parameter is a config value (defaults are those of methods.md). Unknown fields
//! are rejected; every error names the file, the field and what was expected.

use std::path::{Path, PathBuf};

use funnel_models::dynamics::ModelTrainConfig;
use funnel_models::policy::PolicyHead;
use funnel_rollout_gen::{FirstAction, LengthSchedule, PerturbSteps, TraceNoise};
use serde::{Deserialize, Serialize};

/// Why a config was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid config {path}: field `{field}`: {message}")]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
}

/// A whole experiment: method, env, demos, policy, method section, evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// `bc`, `bmil`, `bmil-fwd` or `vins`.
    pub method: String,
    /// Env id (a file stem of configs/envs/).
    pub env: String,
    #[serde(default)]
    pub description: String,
    pub demos: DemoConfig,
    #[serde(default)]
    pub policy: PolicyConfig,
    /// Required for `bmil` and `bmil-fwd`, refused otherwise.
    pub bmil: Option<BmilConfig>,
    /// Only for `vins` (its defaults apply when absent).
    pub vins: Option<crate::vins::VinsConfig>,
    #[serde(default)]
    pub eval: EvalSection,
}

/// Which demonstrations to train from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// Successful expert episodes to collect (with the seed derived from the run seed), unless
    /// `file` is given.
    pub episodes: usize,
    /// A demo file to use instead of collecting (must hold `episodes` episodes).
    pub file: Option<PathBuf>,
    /// Std of Gaussian noise on the expert's actions while collecting (Fetch: its S_0 is one
    /// state, so noise-free demos would all be the same episode). Not used with `file` (the
    /// file's `expert` metadata names the noise it was made with).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub action_noise: f64,
    /// End every demo episode at its first success (the reference's Fetch demos were recorded
    /// with `terminate_on_success`; without it a Fetch demo holds the block at the goal until
    /// step 50). Not used with `file`.
    #[serde(default, skip_serializing_if = "is_false")]
    pub stop_at_success: bool,
}

fn is_false(x: &bool) -> bool {
    !*x
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The policy and its optimisation (shared by every method).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    pub hidden: Vec<i64>,
    pub head: PolicyHead,
    pub lr: f64,
    pub batch_size: usize,
    pub epochs: usize,
    pub steps_per_epoch: usize,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256],
            head: PolicyHead::Deterministic,
            lr: 3e-4,
            batch_size: 256,
            epochs: 800,
            steps_per_epoch: 250,
        }
    }
}

/// BMIL (and its forwards ablation): model, traces, mixing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BmilConfig {
    /// p_d: fraction of each policy batch drawn from the demos.
    pub demo_ratio: f64,
    /// K: traces per demo state.
    #[serde(default = "one")]
    pub traces_per_state: usize,
    /// How the first action of each backwards trace is drawn.
    pub first_action: FirstAction,
    /// Which actions `first_action` draws: `first` (default, methods.md) or `every` (every
    /// action of the trace, as the reference's entropy mode does).
    #[serde(default, skip_serializing_if = "PerturbSteps::is_first")]
    pub perturb: PerturbSteps,
    /// L per epoch.
    pub rollout_length: LengthSchedule,
    /// The std of the traces' Gaussian draws: `std` (default), exp(logvar / 2); `reference`,
    /// exp(logvar), the variance passed as the std as the reference implementation does.
    #[serde(default, skip_serializing_if = "TraceNoise::is_std")]
    pub trace_noise: TraceNoise,
    #[serde(default)]
    pub model: ModelTrainConfig,
}

fn one() -> usize {
    1
}

/// Evaluation budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSection {
    pub trials_per_group: usize,
    pub in_distribution_trials: usize,
}

impl Default for EvalSection {
    fn default() -> Self {
        Self {
            trials_per_group: 100,
            in_distribution_trials: 100,
        }
    }
}

impl ExperimentConfig {
    /// Reads, parses and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates config text (`path` is used in messages).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// The config as TOML text (the resolved config recorded with results).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Total policy gradient steps.
    pub fn policy_steps(&self) -> usize {
        self.policy.epochs * self.policy.steps_per_epoch
    }

    /// The config with every epoch count multiplied by `budget` (at least 1 epoch), for smoke
    /// runs: `--budget 0.05` trains 5% of the epochs with the same schedule shape.
    pub fn with_budget(&self, budget: f64) -> Self {
        let mut c = self.clone();
        if (budget - 1.0).abs() < 1e-12 {
            return c;
        }
        let f = budget.max(0.0);
        c.policy.epochs = ((self.policy.epochs as f64 * f).round() as usize).max(1);
        if let Some(b) = c.bmil.as_mut() {
            b.rollout_length = b
                .rollout_length
                .scaled(c.policy.epochs as f64 / self.policy.epochs as f64);
        }
        if c.method == "vins" {
            let v = c.vins.get_or_insert_with(Default::default);
            v.value_epochs = ((v.value_epochs as f64 * f).round() as usize).max(1);
            v.model_epochs = ((v.model_epochs as f64 * f).round() as usize).max(1);
        }
        c
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |field: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field: field.to_string(),
            message,
        };
        let methods = crate::method_names();
        if !methods.contains(&self.method.as_str()) {
            return Err(bad(
                "method",
                format!(
                    "unknown method '{}'; known: {}",
                    self.method,
                    methods.join(", ")
                ),
            ));
        }
        let needs_bmil = matches!(self.method.as_str(), "bmil" | "bmil-fwd");
        match (&self.bmil, needs_bmil) {
            (None, true) => {
                return Err(bad(
                    "bmil",
                    format!("method '{}' needs a [bmil] section", self.method),
                ));
            }
            (Some(_), false) => {
                return Err(bad(
                    "bmil",
                    format!(
                        "method '{}' does not use a [bmil] section; remove it",
                        self.method
                    ),
                ));
            }
            _ => {}
        }
        if self.vins.is_some() && self.method != "vins" {
            return Err(bad(
                "vins",
                format!(
                    "method '{}' does not use a [vins] section; remove it",
                    self.method
                ),
            ));
        }
        if let Some(v) = &self.vins {
            v.validate(None)
                .map_err(|(f, m)| bad(&format!("vins.{f}"), m))?;
        }
        if self.demos.episodes == 0 {
            return Err(bad("demos.episodes", "must be at least 1".into()));
        }
        let noise = self.demos.action_noise;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(bad(
                "demos.action_noise",
                format!("must be a finite std >= 0, got {noise}"),
            ));
        }
        let p = &self.policy;
        if p.hidden.is_empty() || p.hidden.iter().any(|&h| h <= 0) {
            return Err(bad(
                "policy.hidden",
                format!(
                    "must be a non-empty list of positive widths, got {:?}",
                    p.hidden
                ),
            ));
        }
        if !(p.lr.is_finite() && p.lr > 0.0) {
            return Err(bad(
                "policy.lr",
                format!("must be a positive number, got {}", p.lr),
            ));
        }
        for (field, v) in [
            ("policy.batch_size", p.batch_size),
            ("policy.epochs", p.epochs),
            ("policy.steps_per_epoch", p.steps_per_epoch),
        ] {
            if v == 0 {
                return Err(bad(field, "must be at least 1".into()));
            }
        }
        if self.eval.trials_per_group == 0 || self.eval.in_distribution_trials == 0 {
            return Err(bad("eval", "trial counts must be at least 1".into()));
        }
        if let Some(b) = &self.bmil {
            if !(0.0..=1.0).contains(&b.demo_ratio) {
                return Err(bad(
                    "bmil.demo_ratio",
                    format!("must be in [0, 1], got {}", b.demo_ratio),
                ));
            }
            if b.traces_per_state == 0 {
                return Err(bad("bmil.traces_per_state", "must be at least 1".into()));
            }
            b.first_action
                .validate()
                .map_err(|(f, m)| bad(&format!("bmil.first_action.{f}"), m))?;
            b.rollout_length
                .validate()
                .map_err(|(f, m)| bad(&format!("bmil.rollout_length.{f}"), m))?;
            let m = &b.model;
            if m.hidden.iter().any(|&h| h <= 0) {
                return Err(bad(
                    "bmil.model.hidden",
                    format!("widths must be positive, got {:?}", m.hidden),
                ));
            }
            if !(m.holdout_ratio > 0.0 && m.holdout_ratio < 1.0) {
                return Err(bad(
                    "bmil.model.holdout_ratio",
                    format!("must be in (0, 1), got {}", m.holdout_ratio),
                ));
            }
            if !(m.lr.is_finite() && m.lr > 0.0)
                || m.batch_size == 0
                || m.max_passes == 0
                || m.repeat == 0
            {
                return Err(bad(
                    "bmil.model",
                    "lr must be positive, batch_size, max_passes and repeat at least 1".into(),
                ));
            }
        }
        Ok(())
    }
}
