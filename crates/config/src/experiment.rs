//! Experiment configs: `configs/experiments/<method>/<env>.toml`.
//!
//! Every hyper-parameter is a config value (defaults are those of methods.md). Unknown fields
//! are rejected; every error names the file, the field and what was expected.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dagger::DaggerConfig;
use crate::dart::DartConfig;
use crate::error::{ConfigError, FieldError};
use crate::method::{Method, Row};
use crate::model::ModelTrainConfig;
use crate::schedule::LengthSchedule;
use crate::trace::{ActionStrategy, PerturbSteps, TraceNoise};
use crate::vins::VinsConfig;

/// A whole experiment: method, env, demos, policy, method section, evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    pub method: Method,
    /// A named variant of the method (`ref` makes the row `bmil-ref`): the config then lives in
    /// `configs/experiments/<method>-<variant>/`, and tables list it as its own row.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
    /// Env id (a file stem of configs/envs/).
    pub env: String,
    #[serde(default)]
    pub description: String,
    pub demos: DemoConfig,
    #[serde(default)]
    pub policy: PolicyConfig,
    /// Required for `bmil`, refused otherwise.
    pub bmil: Option<BmilConfig>,
    /// Required for `bmil-fwd`, refused otherwise.
    #[serde(rename = "bmil-fwd")]
    pub bmil_fwd: Option<ForwardConfig>,
    /// Only for `vins` (its defaults apply when absent).
    pub vins: Option<VinsConfig>,
    /// Only for `dagger` (its defaults apply when absent).
    pub dagger: Option<DaggerConfig>,
    /// Only for `dart` (its defaults apply when absent).
    pub dart: Option<DartConfig>,
    /// What the method sees of the observation (absent: all of it).
    pub learner: Option<LearnerConfig>,
    #[serde(default)]
    pub eval: EvalSection,
}

/// A partially observed task: observation components hidden from the method and its policy.
/// The env, its expert, its starts and the demo files keep the whole observation (the expert
/// needs the full state to act), so a run with `[learner]` is paired with the fully observed
/// runs of the same env and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerConfig {
    /// Observation labels (the env's `obs_labels`, e.g. `vx` or `v_rootz`) hidden from the
    /// learner; `name*` hides every label that starts with `name` (`v_*`: the velocities).
    pub hide: Vec<String>,
}

/// Which demonstrations to train from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// Successful expert episodes to collect (with the seed derived from the run seed), unless
    /// `file` is given.
    pub episodes: usize,
    /// The expert that collects them and whose robustness is reported beside the policy's:
    /// `expert` (the env's default), an expert's name (`planner`, `pusher`, `picker`), or the
    /// path of a policy trained by `funnel rl train` (its directory or its
    /// `policy.safetensors`; relative to the working directory).
    #[serde(default = "default_expert")]
    pub expert: String,
    /// Collect the demos with this seed in every run, whatever the run's seed: one demo set
    /// per env across seeds, as the reference used (its intervals then leave out the
    /// variation between demo sets). Default: a seed derived from the run's seed.
    #[serde(default)]
    pub seed: Option<u64>,
    /// A demo file to use instead of collecting (must hold `episodes` episodes).
    pub file: Option<PathBuf>,
    /// Std of Gaussian noise on the expert's actions while collecting (Fetch: its S_0 is one
    /// state, so noise-free demos would all be the same episode). Not used with `file` (the
    /// file's `expert` metadata names the noise it was made with).
    #[serde(default)]
    pub action_noise: f64,
    /// The expert draws its actions from its own distribution (an RL or DAPG policy: its mean
    /// plus its learned std times N(0, 1)), with a stream of the demo seed: the paper's
    /// Relocate demos were 20 such episodes of the DAPG policy. Refused by experts that act as
    /// a function of the state (use `action_noise`). Not used with `file`.
    #[serde(default)]
    pub sample: bool,
    /// End every demo episode at its first success (the reference's Fetch demos were recorded
    /// with `terminate_on_success`; without it a Fetch demo holds the block at the goal until
    /// step 50). Not used with `file`.
    #[serde(default)]
    pub stop_at_success: bool,
    /// The actions the policy learns: `executed` (default: the actions the demos took, noise
    /// included, as the reference's demos recorded them) or `intended` (the expert's own
    /// actions at those states, DART-style; needs demos collected with `action_noise`, which
    /// keep both). The dynamics models always learn the executed actions.
    #[serde(default)]
    pub labels: DemoLabels,
}

/// Which of a demo's actions a policy is trained on (see [`DemoConfig::labels`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemoLabels {
    /// The action executed (expert + noise).
    #[default]
    Executed,
    /// The expert's intended action.
    Intended,
}

fn default_expert() -> String {
    "expert".into()
}

/// Which head the policy network has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyHead {
    /// `a = tanh(f(s))`, loss `mean((a - a_demo)^2)` (what the reference used).
    Deterministic,
    /// `f(s) = [m, log_std]`, mean `tanh(m)`, loss the negative log-likelihood of the demo
    /// action (the paper's Eq. 2). Acting uses the mean.
    Gaussian,
    /// A Gaussian mixture (robomimic's GMM head): `[policy.gmm] modes` components with tanh
    /// means, softplus stds plus `min_std` and mixture logits; loss the mixture's negative
    /// log-likelihood. Acting draws a component by its weight and takes its mean
    /// (robomimic's low-noise evaluation).
    Gmm,
}

/// The GMM head's parameters (`[policy.gmm]`, robomimic's defaults); only read by `head =
/// "gmm"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GmmConfig {
    pub modes: usize,
    pub min_std: f64,
}

impl Default for GmmConfig {
    fn default() -> Self {
        Self {
            modes: 5,
            min_std: 1e-4,
        }
    }
}

/// The recurrent layers of a recurrent policy (`[policy.recurrent]`, robomimic's BC-RNN).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RecurrentCell {
    #[default]
    Lstm,
    Gru,
}

/// A recurrent policy: `layers` x `hidden` recurrent layers over the observations before the
/// MLP (`policy.hidden`) and the head. Trained on windows of `sequence` consecutive demo steps
/// from a zero state; acting, each episode keeps its own state and starts it afresh every
/// `sequence` steps (robomimic's defaults: LSTM, 2 x 400, 10). BC only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecurrentConfig {
    pub cell: RecurrentCell,
    pub layers: usize,
    pub hidden: usize,
    pub sequence: usize,
}

impl Default for RecurrentConfig {
    fn default() -> Self {
        Self {
            cell: RecurrentCell::Lstm,
            layers: 2,
            hidden: 400,
            sequence: 10,
        }
    }
}

/// The policy and its optimisation (shared by every method).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    pub hidden: Vec<i64>,
    pub head: PolicyHead,
    /// The GMM head's modes and std floor (`head = "gmm"` only).
    pub gmm: GmmConfig,
    /// Recurrent layers before the MLP (BC only); none: a memoryless MLP policy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recurrent: Option<RecurrentConfig>,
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
            gmm: GmmConfig::default(),
            recurrent: None,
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
    /// How a trace's actions are drawn from B_A (the paper's action selection strategy): the
    /// first action of each trace, or every action with `perturb = "every"`.
    pub action_strategy: ActionStrategy,
    /// Which actions `action_strategy` draws: `first` (default, methods.md) or `every` (every
    /// action of the trace, as the reference's sampler does).
    #[serde(default)]
    pub perturb: PerturbSteps,
    /// L per epoch.
    pub rollout_length: LengthSchedule,
    /// The std of the traces' Gaussian draws: `std` (default), exp(logvar / 2); `reference`,
    /// exp(logvar), the variance passed as the std as the reference implementation does.
    #[serde(default)]
    pub trace_noise: TraceNoise,
    #[serde(default)]
    pub model: ModelTrainConfig,
}

fn one() -> usize {
    1
}

/// BMIL-forwards (`[bmil-fwd]`): its forwards model, rollouts and mixing. Its rollouts take
/// the policy's own actions, so it has no action strategy and no trace noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForwardConfig {
    /// p_d: fraction of each policy batch drawn from the demos.
    pub demo_ratio: f64,
    /// Rollouts per demo state.
    #[serde(default = "one")]
    pub traces_per_state: usize,
    /// L per epoch.
    pub rollout_length: LengthSchedule,
    #[serde(default)]
    pub model: ModelTrainConfig,
}

/// What every model-based method mixes into its batches, checked alike.
fn validate_mixing(
    section: &str,
    demo_ratio: f64,
    traces_per_state: usize,
    rollout_length: &LengthSchedule,
    model: &ModelTrainConfig,
) -> Result<(), FieldError> {
    if !(0.0..=1.0).contains(&demo_ratio) {
        return Err(FieldError::new(
            format!("{section}.demo_ratio"),
            format!("must be in [0, 1], got {demo_ratio}"),
        ));
    }
    if traces_per_state == 0 {
        return Err(FieldError::new(
            format!("{section}.traces_per_state"),
            "must be at least 1",
        ));
    }
    rollout_length
        .validate()
        .map_err(|e| e.under(&format!("{section}.rollout_length")))?;
    model
        .validate()
        .map_err(|e| e.under(&format!("{section}.model")))
}

/// Evaluation budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSection {
    pub trials_per_group: usize,
    pub in_distribution_trials: usize,
    /// Trials from S_0 towards every other free cell of a maze (the multi-goal evaluation of
    /// a goal-conditioned policy, beside the env's default expert on the same starts and
    /// goals); 0: none.
    pub goal_trials: usize,
    /// With `goal_trials`: success within this distance of a goal cell's centre.
    pub goal_radius: f64,
}

impl Default for EvalSection {
    fn default() -> Self {
        Self {
            trials_per_group: 100,
            in_distribution_trials: 100,
            goal_trials: 0,
            goal_radius: 0.6,
        }
    }
}

/// `configs_dir/experiments/<row>/<env>.toml`, the config of a method or a variant of one on
/// `env`.
pub fn config_path(row: &Row, env: &str, configs_dir: &Path) -> PathBuf {
    configs_dir
        .join("experiments")
        .join(row.as_str())
        .join(format!("{env}.toml"))
}

impl ExperimentConfig {
    /// Reads, parses and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::parse(&crate::error::read(path)?, path)
    }

    /// Parses and validates config text (`path` is used in messages).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        crate::error::parse_validated(text, path, Self::validate)
    }

    /// The config as TOML text, every field written out (the resolved config recorded with
    /// jobs and results). Its identity is [`ExperimentConfig::identity`], not this text's hash.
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
        let epochs_scale = c.policy.epochs as f64 / self.policy.epochs as f64;
        if let Some(b) = c.bmil.as_mut() {
            b.rollout_length = b.rollout_length.scaled(epochs_scale);
        }
        if let Some(f) = c.bmil_fwd.as_mut() {
            f.rollout_length = f.rollout_length.scaled(epochs_scale);
        }
        if c.method == Method::Vins {
            let v = c.vins.get_or_insert_with(Default::default);
            v.value_epochs = ((v.value_epochs as f64 * f).round() as usize).max(1);
            v.model_epochs = ((v.model_epochs as f64 * f).round() as usize).max(1);
        }
        c
    }

    /// The table row the config makes: its method, or `<method>-<variant>`.
    pub fn row(&self) -> Row {
        // `validate` refuses a variant that does not make a row of this method
        Row::new(self.method, self.variant.as_deref()).unwrap_or_else(|_| Row::of(self.method))
    }

    /// Checks every field; the error names the first bad one by its dotted path.
    pub fn validate(&self) -> Result<(), FieldError> {
        if let Some(v) = &self.variant {
            match Row::new(self.method, Some(v)) {
                Ok(_) => {}
                Err(e) => return Err(FieldError::new("variant", e.to_string())),
            }
        }
        // each method's own section: refused elsewhere; BMIL's two are required
        for (section, present, owner, required) in [
            ("bmil", self.bmil.is_some(), Method::Bmil, true),
            ("bmil-fwd", self.bmil_fwd.is_some(), Method::BmilFwd, true),
            ("vins", self.vins.is_some(), Method::Vins, false),
            ("dagger", self.dagger.is_some(), Method::Dagger, false),
            ("dart", self.dart.is_some(), Method::Dart, false),
        ] {
            if present && self.method != owner {
                return Err(FieldError::new(
                    section,
                    format!(
                        "method '{}' does not use a [{section}] section; remove it",
                        self.method
                    ),
                ));
            }
            if required && !present && self.method == owner {
                return Err(FieldError::new(
                    section,
                    format!("method '{}' needs a [{section}] section", self.method),
                ));
            }
        }
        if let Some(v) = &self.vins {
            v.validate(None).map_err(|e| e.under("vins"))?;
        }
        if let Some(d) = &self.dagger {
            d.validate().map_err(|e| e.under("dagger"))?;
        }
        if let Some(d) = &self.dart {
            d.validate().map_err(|e| e.under("dart"))?;
        }
        if let Some(learner) = &self.learner {
            if learner.hide.is_empty() || learner.hide.iter().any(|p| p.is_empty() || p == "*") {
                return Err(FieldError::new(
                    "learner.hide",
                    "must name the observation components to hide (and not all of them: `*`)",
                ));
            }
            if matches!(self.method, Method::Dagger | Method::Dart) {
                return Err(FieldError::new(
                    "learner",
                    format!(
                        "method '{}' rolls its policy out beside the expert, which it does not do with hidden observation components; remove [learner]",
                        self.method
                    ),
                ));
            }
        }
        if self.demos.episodes == 0 {
            return Err(FieldError::new("demos.episodes", "must be at least 1"));
        }
        let noise = self.demos.action_noise;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(FieldError::new(
                "demos.action_noise",
                format!("must be a finite std >= 0, got {noise}"),
            ));
        }
        if self.demos.labels == DemoLabels::Intended && noise == 0.0 && self.demos.file.is_none() {
            return Err(FieldError::new(
                "demos.labels",
                "\"intended\" needs demos with noise on the executed actions: set \
                 demos.action_noise > 0 (or a demos.file that keeps the intended actions)",
            ));
        }
        let p = &self.policy;
        // a recurrent policy's MLP may be a single linear layer on the recurrent features
        if (p.hidden.is_empty() && p.recurrent.is_none()) || p.hidden.iter().any(|&h| h <= 0) {
            return Err(FieldError::new(
                "policy.hidden",
                format!(
                    "must be a non-empty list of positive widths (empty only with \
                     [policy.recurrent]), got {:?}",
                    p.hidden
                ),
            ));
        }
        if !(1..=64).contains(&p.gmm.modes) {
            return Err(FieldError::new(
                "policy.gmm.modes",
                format!("must be 1..=64, got {}", p.gmm.modes),
            ));
        }
        if !(p.gmm.min_std.is_finite() && p.gmm.min_std > 0.0) {
            return Err(FieldError::new(
                "policy.gmm.min_std",
                format!("must be a positive number, got {}", p.gmm.min_std),
            ));
        }
        if p.head != PolicyHead::Gmm && p.gmm != GmmConfig::default() {
            return Err(FieldError::new(
                "policy.gmm",
                format!(
                    "is read by head = \"gmm\" only, and the head is {:?}; remove it",
                    p.head
                ),
            ));
        }
        if let Some(r) = &p.recurrent {
            if self.method != Method::Bc {
                return Err(FieldError::new(
                    "policy.recurrent",
                    format!(
                        "only bc trains a recurrent policy, the method is '{}'",
                        self.method
                    ),
                ));
            }
            for (field, v) in [
                ("layers", r.layers),
                ("hidden", r.hidden),
                ("sequence", r.sequence),
            ] {
                if v == 0 {
                    return Err(FieldError::new(
                        format!("policy.recurrent.{field}"),
                        "must be at least 1",
                    ));
                }
            }
        }
        if !(p.lr.is_finite() && p.lr > 0.0) {
            return Err(FieldError::new(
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
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        if self.eval.trials_per_group == 0 || self.eval.in_distribution_trials == 0 {
            return Err(FieldError::new("eval", "trial counts must be at least 1"));
        }
        if !(self.eval.goal_radius.is_finite() && self.eval.goal_radius > 0.0) {
            return Err(FieldError::new(
                "eval.goal_radius",
                format!("must be a positive distance, got {}", self.eval.goal_radius),
            ));
        }
        if let Some(b) = &self.bmil {
            validate_mixing(
                "bmil",
                b.demo_ratio,
                b.traces_per_state,
                &b.rollout_length,
                &b.model,
            )?;
            b.action_strategy
                .validate()
                .map_err(|e| e.under("bmil.action_strategy"))?;
        }
        if let Some(f) = &self.bmil_fwd {
            validate_mixing(
                "bmil-fwd",
                f.demo_ratio,
                f.traces_per_state,
                &f.rollout_length,
                &f.model,
            )?;
        }
        Ok(())
    }
}
