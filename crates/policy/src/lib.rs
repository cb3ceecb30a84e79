//! Training algorithms behind one interface: a [`Trainer`] turns demonstrations into a
//! [`TorchPolicy`] (an [`Actor`]) plus a training log.
//!
//! * [`bc`]: behaviour cloning.
//! * [`bmil`]: BMIL, Algorithm 1 of the paper (backwards model + backwards traces).
//! * [`bmil_fwd`]: the forwards-model ablation (paper Table 2).
//! * [`vins`]: VINS (Luo et al. 2020), the value-based baseline.
//! * [`dagger`]: DAgger (Ross et al. 2011), interactive: the expert labels the learner's states.
//! * [`dart`]: DART (Laskey et al. 2017), interactive: a noised demonstrator, intended labels.
//! * [`gcbc`]: goal-conditioned BC with hindsight relabelling (goals from later demo states).
//!
//! Every method trains the same policy network for the same number of gradient steps
//! (`policy.epochs * policy.steps_per_epoch`) on batches of `policy.batch_size` (VINS: its
//! BC prior).
//! Adding a method = one file with a `Trainer`, one variant of `funnel_config::Method` and
//! one arm in [`trainer`]. A method's epochs save and restore what they carry through
//! [`resume`], so that a stopped run continues with the same numbers.
//!
//! Invariant: trainers never compute evaluation statistics, and [`Trainer::fit`] sees only
//! demonstrations. The env and an expert reach a trainer only through
//! [`Trainer::fit_interactive`], which the job calls only for a trainer that says it is
//! [`Trainer::interactive`] (DAgger, DART); BC, BMIL, BMIL-fwd and VINS are not.

pub mod actor;
pub mod bc;
pub mod bmil;
pub mod bmil_fwd;
pub mod dagger;
pub mod dart;
pub mod data;
pub mod gcbc;
pub mod inspect;
pub mod recurrent;
pub mod resume;
pub mod view;
pub mod vins;

use std::time::Instant;

pub use actor::TorchPolicy;
pub use funnel_config::{ConfigError, ExperimentConfig, Method};
pub use funnel_envs::Actor;

use funnel_experts::demos::DemoSet;
use funnel_models::dynamics::{FitLog, ModelError};
use serde::{Deserialize, Serialize};

/// What a trainer is given.
pub struct TrainInput<'a> {
    pub demos: &'a DemoSet,
    /// Lower/upper observation bounds of the env (for clamping model predictions).
    pub obs_low: Vec<f32>,
    pub obs_high: Vec<f32>,
    /// The run seed; every random stream of training is derived from it.
    pub seed: u64,
    /// Where and how often training saves the state it continues from (none: it does not).
    pub checkpoint: Option<&'a resume::Checkpointing>,
    /// The env's task goal in observation components (what a goal-conditioned policy acts
    /// with; the other methods ignore it).
    pub goal: Option<funnel_envs::TaskGoal>,
}

impl TrainInput<'_> {
    /// The shape and seed a checkpoint of this run is restored with.
    pub fn shape(&self) -> PolicyShape {
        PolicyShape {
            obs_dim: self.demos.meta.obs_dim,
            act_dim: self.demos.meta.act_dim,
            seed: self.seed,
        }
    }
}

/// What restoring a checkpoint needs besides the config: the observation and action widths
/// and the run seed (VINS's acting noise stream comes from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyShape {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub seed: u64,
}

/// One epoch of training, as reported to the progress callback and kept in the log.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub epochs: usize,
    /// Mean policy loss over the epoch's gradient steps.
    pub policy_loss: f64,
    pub policy_steps: usize,
    /// The dynamics model's training this epoch (model-based methods).
    pub model: Option<FitLog>,
    /// Trace length and number of model samples this epoch.
    pub trace_length: Option<usize>,
    pub model_samples: Option<usize>,
    /// Seconds spent generating the model samples (the model's fit is in `model`).
    #[serde(default)]
    pub trace_seconds: Option<f64>,
    pub seconds: f64,
}

/// A training phase that is not a policy epoch (VINS's value and dynamics training).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseLog {
    pub phase: String,
    pub passes: usize,
    pub grad_steps: usize,
    pub mean_loss: f64,
    pub seconds: f64,
}

/// One round of an interactive method (DAgger, DART): what it collected and how much data it
/// then had.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RoundLog {
    /// 0 = DAgger's demos alone, DART's noise-free iteration.
    pub round: usize,
    /// DAgger: the probability of executing the expert's action at each step of the round.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<f64>,
    /// DART: the covariance of the noise on the demonstrator's actions (row-major,
    /// act_dim x act_dim).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub noise_cov: Vec<f64>,
    pub episodes: usize,
    /// Of them, those that succeeded.
    pub successes: usize,
    /// States visited and labelled with the expert's action this round.
    pub labels: usize,
    /// Rows of the aggregate after the round (demo transitions + every label so far).
    pub data: usize,
    pub seconds: f64,
}

/// The whole training log.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainLog {
    pub method: String,
    pub epochs: Vec<EpochLog>,
    #[serde(default)]
    pub phases: Vec<PhaseLog>,
    /// Interactive methods' rounds (empty for the others).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rounds: Vec<RoundLog>,
    /// States the expert labelled during training (interactive methods; 0 for the others).
    #[serde(default)]
    pub expert_labels: usize,
    /// Where training continued from a saved state ([`resume`]), in order; empty for a run
    /// trained from start to end in one go.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub resumed_at: Vec<resume::Stage>,
    pub policy_steps: usize,
    pub model_steps: usize,
    pub seconds: f64,
}

impl TrainLog {
    fn new(method: &str) -> Self {
        Self {
            method: method.to_string(),
            ..Default::default()
        }
    }

    fn push(&mut self, e: EpochLog) {
        self.policy_steps += e.policy_steps;
        self.model_steps += e.model.as_ref().map_or(0, |m| m.grad_steps);
        self.seconds += e.seconds;
        self.epochs.push(e);
    }

    fn record_phase(
        &mut self,
        phase: &str,
        passes: usize,
        grad_steps: usize,
        mean_loss: f64,
        seconds: f64,
    ) {
        self.model_steps += grad_steps;
        self.seconds += seconds;
        self.phases.push(PhaseLog {
            phase: phase.to_string(),
            passes,
            grad_steps,
            mean_loss,
            seconds,
        });
    }

    /// Mean policy loss of the last epoch.
    pub fn final_policy_loss(&self) -> Option<f64> {
        self.epochs.last().map(|e| e.policy_loss)
    }
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(
        "policy loss became {value} at epoch {epoch}, step {step}: training diverged (lower the learning rate or check the demos)"
    )]
    Diverged {
        value: f64,
        epoch: usize,
        step: usize,
    },
    #[error("dynamics model: {0}")]
    Model(#[from] ModelError),
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    #[error(transparent)]
    Checkpoint(#[from] funnel_models::checkpoint::CheckpointError),
    #[error("training state {path} {problem}")]
    State {
        path: std::path::PathBuf,
        problem: String,
    },
    #[error("checkpoint {path}: metadata `{key}` {problem}")]
    CheckpointMetadata {
        path: std::path::PathBuf,
        key: String,
        problem: String,
    },
    #[error(
        "the report needs at least one fit and traces of at least one step (got {fits} fits, length {length})"
    )]
    EmptyReport { fits: usize, length: usize },
    #[error(
        "method '{method}' trains interactively: it needs the env and an expert (`funnel train` and the worker give them)"
    )]
    NeedsInteraction { method: &'static str },
    #[error(
        "method '{method}' acts with the env's goal, and this env has none that its observation (as the learner sees it) shows (the point mazes and Fetch have)"
    )]
    NoGoal { method: &'static str },
    #[error("the env's goal: {0}")]
    BadGoal(String),
    #[error("what the learner sees ([learner]): {0}")]
    View(String),
    #[error("interaction with the env")]
    Rollout(#[from] funnel_envs::RolloutError),
    #[error("the demos")]
    Demos(#[from] funnel_experts::demos::DemoError),
    #[error("invalid [{section}] for these demos")]
    Config {
        section: &'static str,
        #[source]
        source: funnel_config::FieldError,
    },
}

/// A learned policy: an [`Actor`] that can be saved as a checkpoint.
pub trait Policy: Actor {
    /// Writes every parameter (safetensors) with `metadata`.
    fn save(
        &self,
        path: &std::path::Path,
        metadata: &std::collections::BTreeMap<String, String>,
    ) -> Result<(), funnel_models::checkpoint::CheckpointError>;
}

/// A trained policy and how it was trained.
pub struct Trained {
    pub policy: Box<dyn Policy>,
    pub log: TrainLog,
}

/// What an interactive method may use beyond the demos: the env to roll out in and the
/// expert to label the states it visits. Only [`Trainer::fit_interactive`] receives it.
pub struct Interaction<'a> {
    pub world: &'a dyn funnel_envs::World,
    pub expert: &'a mut dyn Actor,
}

/// `n` S_0 starts of `world` for an interactive method, start i drawn from
/// `derive_indexed(seed, label, i)`.
pub(crate) fn train_starts(
    world: &dyn funnel_envs::World,
    seed: u64,
    label: &str,
    n: usize,
) -> Vec<funnel_envs::StartState> {
    (0..n)
        .map(|i| {
            world.sample_train_start(&mut funnel_core::seed::rng(
                funnel_core::seed::derive_indexed(seed, label, i as u64),
            ))
        })
        .collect()
}

/// A learning method.
pub trait Trainer {
    /// The method's name (`bc`, `bmil`, ...).
    fn name(&self) -> &'static str;

    /// Trains from `input.demos`; `progress` is told after every epoch.
    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError>;

    /// Whether the method trains with the env and an expert ([`Trainer::fit_interactive`])
    /// rather than from the demos alone.
    fn interactive(&self) -> bool {
        false
    }

    /// Trains with the env and an expert besides the demos. Only an [`Trainer::interactive`]
    /// method implements it; the others train from the demos alone, as [`Trainer::fit`].
    fn fit_interactive(
        &self,
        input: &TrainInput,
        interaction: &mut Interaction,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let _ = interaction;
        self.fit(input, progress)
    }

    /// The policy a previous `fit` of the same config saved at `path` (its `Policy::save`),
    /// ready to act exactly as the freshly trained one did: same parameters, same action
    /// noise stream.
    fn restore(
        &self,
        shape: &PolicyShape,
        path: &std::path::Path,
    ) -> Result<Box<dyn Policy>, TrainError>;
}

/// The trainer of `cfg.method` (one arm per method: adding a method is one file and one arm).
pub fn trainer(cfg: &ExperimentConfig) -> Box<dyn Trainer> {
    match cfg.method {
        Method::Bc => Box::new(bc::Bc::new(cfg)),
        Method::Bmil => Box::new(bmil::Bmil::new(cfg)),
        Method::BmilFwd => Box::new(bmil_fwd::BmilForward::new(cfg)),
        Method::Vins => Box::new(vins::Vins::new(cfg)),
        Method::Dagger => Box::new(dagger::Dagger::new(cfg)),
        Method::Dart => Box::new(dart::Dart::new(cfg)),
        Method::Gcbc => Box::new(gcbc::Gcbc::new(cfg)),
    }
}

pub(crate) fn elapsed(t: Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

/// Algorithm 1, lines 4-7 (and all of BC): `steps` gradient steps of the policy loss on
/// batches mixing `round(p_d * B)` demo samples with model samples (demos only without them).
#[allow(clippy::too_many_arguments)]
pub(crate) fn policy_epoch(
    net: &funnel_models::policy::PolicyNet,
    opt: &mut funnel_models::adam::Adam,
    demos: &data::Pairs,
    model: Option<&funnel_rollout_gen::Traces>,
    p_d: f64,
    cfg: &funnel_config::PolicyConfig,
    rng: &mut funnel_core::seed::Rng,
    epoch: usize,
) -> Result<f64, TrainError> {
    use funnel_models::tensor::scalar;
    let n_model = model.map_or(0, |m| m.len());
    let mut batch = data::BatchBuffers::new(cfg.batch_size, &demos.obs, &demos.act);
    let mut total = 0.0;
    for step in 0..cfg.steps_per_epoch {
        let (di, mi) = data::mixed_indices(cfg.batch_size, p_d, demos.n, n_model, rng);
        batch.gather(0, &demos.obs, &demos.act, &di);
        if let Some(m) = model {
            batch.gather(di.len(), &m.obs, &m.act, &mi);
        }
        let loss = net.loss(&batch.obs, &batch.act);
        let value = scalar(&loss);
        let value = finite(value, epoch, step)?;
        opt.backward_step(&loss);
        total += value;
    }
    Ok(total / cfg.steps_per_epoch as f64)
}

/// `value`, a loss at `epoch` and `step`, unless it is NaN or infinite: then training diverged.
pub(crate) fn finite(value: f64, epoch: usize, step: usize) -> Result<f64, TrainError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(TrainError::Diverged { value, epoch, step })
    }
}

/// Epochs `epochs` (of `cfg.epochs`) of plain supervised policy steps on `pairs`, each told to
/// `progress` and kept in `log`: BC, VINS's prior, DAgger's rounds, DART's final fit. After
/// each, `saver` may save the policy's parts with `extra` (the caller's other state) as
/// stage `phase`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn supervised_epochs(
    net: &funnel_models::policy::PolicyNet,
    vs: &tch::nn::VarStore,
    opt: &mut funnel_models::adam::Adam,
    pairs: &data::Pairs,
    cfg: &funnel_config::PolicyConfig,
    rng: &mut funnel_core::seed::Rng,
    epochs: std::ops::Range<usize>,
    progress: &mut dyn FnMut(&EpochLog),
    log: &mut TrainLog,
    (saver, phase, extra): (&mut resume::Saver, &'static str, &mut [resume::Part]),
) -> Result<(), TrainError> {
    for epoch in epochs {
        let t = Instant::now();
        let loss = policy_epoch(net, opt, pairs, None, 1.0, cfg, rng, epoch)?;
        let e = EpochLog {
            epoch,
            epochs: cfg.epochs,
            policy_loss: loss,
            policy_steps: cfg.steps_per_epoch,
            seconds: elapsed(t),
            ..Default::default()
        };
        progress(&e);
        log.push(e);
        saver.boundary(
            resume::Stage::new(phase, epoch + 1),
            log,
            &mut resume::policy_parts(vs, opt, rng),
            extra,
        )?;
    }
    Ok(())
}

/// How a model-based method mixes its samples in: p_d and the trace length per epoch.
pub(crate) struct Mixing<'a> {
    pub demo_ratio: f64,
    pub rollout_length: &'a funnel_config::LengthSchedule,
}

/// Lines 2-3 of Algorithm 1 for a model-based method: what its epochs share besides the
/// policy.
pub(crate) trait ModelStep {
    /// Trains the dynamics model and generates the model samples, given the epoch's trace
    /// length and the current policy.
    fn step(
        &mut self,
        length: usize,
        policy: &funnel_models::policy::PolicyNet,
    ) -> Result<(FitLog, funnel_rollout_gen::Traces), TrainError>;

    /// What the model carries from one epoch to the next (parameters, optimiser, streams).
    fn parts(&mut self) -> Vec<resume::Part<'_>>;
}

/// The phase of a training state in a policy epoch (BC, BMIL, BMIL-fwd, recurrent BC).
pub(crate) const POLICY_PHASE: &str = "policy";

/// Algorithm 1's outer loop, shared by BMIL and BMIL-forwards. Each epoch `model.step(L,
/// policy)` trains the dynamics model and generates the model samples (lines 2-3, given the
/// epoch's trace length and the current policy); then `policy.steps_per_epoch` policy steps on
/// batches mixing demos and model samples at p_d (lines 4-7). Resumable: see [`resume`].
pub(crate) fn model_based_loop(
    name: &'static str,
    cfg: &funnel_config::PolicyConfig,
    mixing: Mixing,
    input: &TrainInput,
    demos: &data::DemoTensors,
    progress: &mut dyn FnMut(&EpochLog),
    model: &mut dyn ModelStep,
) -> Result<Trained, TrainError> {
    let (policy, mut opt) = new_policy(name, cfg, input)?;
    let mut batches = funnel_core::seed::rng(funnel_core::seed::derive(input.seed, "batches"));
    let mut log = TrainLog::new(name);
    let mut saver = resume::Saver::new(input.checkpoint);
    let mut start = 0;
    if let Some(saved) = saver.saved()? {
        saved.expect_phase(&[POLICY_PHASE])?;
        saved.restore(
            &mut resume::policy_parts(&policy.vs, &mut opt, &mut batches),
            &mut model.parts(),
        )?;
        log = saved.log();
        start = saved.stage.epoch;
    }
    let pairs = demos.pairs();
    for epoch in start..cfg.epochs {
        let t = Instant::now();
        let length = mixing.rollout_length.at(epoch);
        let (fit, traces) = model.step(length, &policy.net)?;
        let trace_seconds = (elapsed(t) - fit.seconds).max(0.0);
        let loss = policy_epoch(
            &policy.net,
            &mut opt,
            &pairs,
            Some(&traces),
            mixing.demo_ratio,
            cfg,
            &mut batches,
            epoch,
        )?;
        let e = EpochLog {
            epoch,
            epochs: cfg.epochs,
            policy_loss: loss,
            policy_steps: cfg.steps_per_epoch,
            model: Some(fit),
            trace_length: Some(length),
            model_samples: Some(traces.len()),
            trace_seconds: Some(trace_seconds),
            seconds: elapsed(t),
        };
        progress(&e);
        log.push(e);
        saver.boundary(
            resume::Stage::new(POLICY_PHASE, epoch + 1),
            &log,
            &mut resume::policy_parts(&policy.vs, &mut opt, &mut batches),
            &mut model.parts(),
        )?;
    }
    Ok(Trained {
        policy: Box::new(policy),
        log,
    })
}

/// A policy network of `cfg`'s shape holding the parameters of the checkpoint at `path`.
pub(crate) fn restore_policy(
    name: &str,
    cfg: &funnel_config::PolicyConfig,
    shape: &PolicyShape,
    path: &std::path::Path,
) -> Result<Box<dyn Policy>, TrainError> {
    // the initial weights are overwritten by the checkpoint's
    let mut rng = funnel_core::seed::rng(0);
    let (obs, act) = (shape.obs_dim, shape.act_dim);
    let head = funnel_models::policy::Head::of(cfg);
    let mut policy = TorchPolicy::new(name, obs, act, &cfg.hidden, head, &mut rng);
    policy.load(path)?;
    policy.seed_acting(acting_seed(shape.seed));
    Ok(Box::new(policy))
}

/// The policy and its Adam optimizer, initialised from the run seed.
pub(crate) fn new_policy(
    name: &str,
    cfg: &funnel_config::PolicyConfig,
    input: &TrainInput,
) -> Result<(TorchPolicy, funnel_models::adam::Adam), TrainError> {
    let m = &input.demos.meta;
    let mut rng = funnel_core::seed::rng(funnel_core::seed::derive(input.seed, "policy-init"));
    let head = funnel_models::policy::Head::of(cfg);
    let mut policy = TorchPolicy::new(name, m.obs_dim, m.act_dim, &cfg.hidden, head, &mut rng);
    policy.seed_acting(acting_seed(input.seed));
    let opt = funnel_models::adam::Adam::new(&policy.vs, cfg.lr, 0.0);
    Ok((policy, opt))
}

/// The seed of a policy's acting stream (a GMM head's mode draws) in a run of `seed`: a
/// trained policy and its restored checkpoint start it alike.
pub(crate) fn acting_seed(seed: u64) -> u64 {
    funnel_core::seed::derive(seed, "policy-act")
}

/// A policy a job saved (its `policy.safetensors`), ready to act as it did at the end of its
/// run, with the config and metadata the job wrote beside its parameters.
pub struct SavedPolicy {
    pub policy: Box<dyn Policy>,
    /// The resolved experiment config that trained it.
    pub config: ExperimentConfig,
    /// Its widths (from the metadata) and run seed.
    pub shape: PolicyShape,
    /// Every metadata entry of the checkpoint (env, method, hashes, code version, shape).
    pub meta: std::collections::BTreeMap<String, String>,
    /// The observation components the policy sees when its config hid some (`[learner]`):
    /// `shape.obs_dim` is then their number, and `policy` takes the env's whole observation.
    pub view: Option<view::LearnerView>,
}

impl SavedPolicy {
    /// The width of the observations `policy` takes: the env's.
    pub fn env_obs_dim(&self) -> usize {
        self.view
            .as_ref()
            .map_or(self.shape.obs_dim, view::LearnerView::full)
    }
}

/// Opens the checkpoint at `path` with the trainer of the method its config names.
///
/// The checkpoint must carry the metadata a job writes: `config` (the resolved TOML), `seed`,
/// `obs_dim` and `act_dim`; the config must agree with `method` and `env` of the metadata.
pub fn load_saved(path: &std::path::Path) -> Result<SavedPolicy, TrainError> {
    let meta = funnel_models::checkpoint::metadata(path)?;
    let bad = |key: &str, problem: String| TrainError::CheckpointMetadata {
        path: path.to_path_buf(),
        key: key.to_string(),
        problem,
    };
    let get = |key: &str| {
        meta.get(key).ok_or_else(|| {
            bad(
                key,
                "is missing (not a checkpoint a funnel job wrote, or one written before checkpoints carried their config)"
                    .to_string(),
            )
        })
    };
    let number = |key: &str| -> Result<u64, TrainError> {
        let text = get(key)?;
        text.parse()
            .map_err(|_| bad(key, format!("is `{text}`, not a whole number")))
    };
    let config = ExperimentConfig::parse(get("config")?, path)
        .map_err(|e| bad("config", funnel_core::error_chain(&e)))?;
    for (key, value) in [
        ("method", config.method.as_str()),
        ("env", config.env.as_str()),
    ] {
        let saved = get(key)?;
        if saved != value {
            return Err(bad(
                key,
                format!("is `{saved}` but its config says `{value}`"),
            ));
        }
    }
    let shape = PolicyShape {
        obs_dim: number("obs_dim")? as usize,
        act_dim: number("act_dim")? as usize,
        seed: number("seed")?,
    };
    let policy = trainer(&config).restore(&shape, path)?;
    let view = view::LearnerView::from_meta(path, &meta)?;
    let policy = match &view {
        Some(view) => view.wrap(policy),
        None => policy,
    };
    Ok(SavedPolicy {
        policy,
        config,
        shape,
        meta,
        view,
    })
}
