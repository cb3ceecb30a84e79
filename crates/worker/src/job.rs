//! One job: demos -> train -> checkpoint -> evaluate (policy and expert, paired) -> result.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use funnel_core::seed;
use funnel_envs::{EnvError, World, load_world};
use funnel_eval::cache::{evaluate_cached, starts_cached};
use funnel_eval::plot::{self, PlotError};
use funnel_eval::robustness::evaluate_on;
use funnel_eval::{EvalConfig, EvalError, EvalReport};
use funnel_experts::demos::{self, DemoError, DemoSet};
use funnel_experts::{Acting, ExpertError, make_expert, make_expert_acting};
use funnel_models::checkpoint::CheckpointError;
use funnel_policy::resume::{Checkpointing, OnSaved};
use funnel_policy::view::LearnerView;
use funnel_policy::{
    EpochLog, ExperimentConfig, Method, TrainError, TrainInput, TrainLog, trainer,
};
use serde::{Deserialize, Serialize};

/// Why a job failed.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Demo(#[from] DemoError),
    #[error(transparent)]
    Expert(#[from] ExpertError),
    #[error("training failed")]
    Train(#[from] TrainError),
    #[error("the adversarial run failed")]
    Adversarial(#[from] funnel_adversarial::AdversarialError),
    #[error("evaluation failed")]
    Eval(#[from] EvalError),
    #[error("demo file {path} holds {found} episodes, the config asks for {wanted}")]
    DemoCount {
        path: PathBuf,
        wanted: usize,
        found: usize,
    },
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("cannot save the checkpoint {path}")]
    Save {
        path: PathBuf,
        #[source]
        source: CheckpointError,
    },
    #[error("cannot draw the region plots in {dir}")]
    Plot {
        dir: PathBuf,
        #[source]
        source: PlotError,
    },
    #[error(
        "env '{env}' is not a maze: `[eval] goal_trials` (the multi-goal evaluation) needs one"
    )]
    GoalsWithoutMaze { env: String },
    #[error("cannot resume from {path}")]
    Resume {
        path: PathBuf,
        #[source]
        source: ResumeError,
    },
}

/// Why a saved checkpoint cannot stand in for training.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    #[error("cannot read its metadata")]
    Metadata(#[source] CheckpointError),
    #[error("it was saved with {key} {saved}, this run has {wanted}{hint}")]
    Mismatch {
        key: String,
        saved: String,
        wanted: String,
        /// What to do about it, or nothing.
        hint: &'static str,
    },
    #[error("it was trained by code {trained_by}, this is {this}")]
    OtherCode { trained_by: String, this: String },
    #[error("cannot read its training log {path}")]
    LogIo {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("its training log {path} is not valid")]
    LogJson {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
}

/// What a job needs.
pub struct JobSpec<'a> {
    pub config: &'a ExperimentConfig,
    pub seed: u64,
    /// Where env configs live.
    pub configs_dir: &'a Path,
    /// Where the job writes its files (created if missing).
    pub out_dir: &'a Path,
    /// What to do with a checkpoint already in `out_dir`; with `save_state_every`, also what
    /// to do with a training state there (`Never`: train from the start; `Strict`: continue
    /// it, refusing another run's; `IfIdentical`: continue it when this code saved it for
    /// this job, else train from the start).
    pub resume: Resume,
    /// Save the training state (`train_state.safetensors`) at epoch boundaries this far
    /// apart, so that the job can continue mid-training after a stop; `None`: never.
    pub save_state_every: Option<std::time::Duration>,
}

/// The files that let a job skip training: the policy checkpoint and its training log.
pub const CHECKPOINT_FILES: [&str; 2] = ["policy.safetensors", "train_log.json"];

pub use funnel_policy::resume::STATE_FILE;

/// The checkpoint metadata a training state must share with the job to be continued: the
/// job's identity and the code version (other code would not continue the same numbers).
const STATE_IDENTITY: [&str; 6] = [
    "method",
    "env",
    "seed",
    "train_config_hash",
    "env_config_hash",
    "code_version",
];

/// Whether a job reuses `out_dir/policy.safetensors` (and its `train_log.json`) instead of
/// training: then training is skipped and evaluation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resume {
    /// Always train (a checkpoint there is overwritten).
    Never,
    /// Reuse a checkpoint of the same method, env, seed and config (`funnel train --resume`);
    /// a checkpoint of anything else is an error, never silently replaced.
    Strict,
    /// Reuse a checkpoint that this very code saved for the same method, env, seed and config
    /// (an attempt of a sweep job that was stopped after training); anything else (another
    /// run's files, another code version, a checkpoint without its log) is trained over, with
    /// a warning. What `worker run` does with a job's directory. The code version is `git
    /// describe --dirty`: two uncommitted builds of one commit count as the same code.
    IfIdentical,
}

/// How a job reports progress (the CLI shows bars; tests ignore it).
pub trait Progress: Sync {
    /// A new phase with `total` units of work.
    fn phase(&self, name: &str, total: u64);
    /// `n` more units of the current phase are done.
    fn advance(&self, n: u64);
    /// A training epoch finished.
    fn epoch(&self, e: &EpochLog);
    /// The current phase is over.
    fn done(&self);
}

/// Progress that goes nowhere.
pub struct Quiet;

impl Progress for Quiet {
    fn phase(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn epoch(&self, _: &EpochLog) {}
    fn done(&self) {}
}

/// Demo provenance in a result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoSummary {
    pub episodes: usize,
    pub transitions: usize,
    pub expert: String,
    pub seed: u64,
    pub file: Option<PathBuf>,
}

/// Training summary in a result (the per-epoch log is in `train_log.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    pub epochs: usize,
    pub policy_steps: usize,
    pub model_steps: usize,
    /// States the expert labelled while training (interactive methods: DAgger); 0 for the
    /// methods that learn from the demos alone.
    #[serde(default)]
    pub expert_labels: usize,
    pub final_policy_loss: Option<f64>,
    pub seconds: f64,
    /// Set when training was skipped (`resume`): the code version that trained the checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resumed_from: Option<String>,
    /// Where training continued from a saved training state (phase and epoch), in order;
    /// absent for a training run from start to end in one go.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub resumed_at: Vec<funnel_policy::resume::Stage>,
}

/// Everything a job produces, as written to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    pub method: Method,
    /// The config's variant of the method (the row `<method>-<variant>` of a table).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
    pub env: String,
    pub seed: u64,
    /// Hash of the resolved config text below.
    pub config_hash: String,
    pub config_toml: String,
    pub code_version: String,
    pub demos: DemoSummary,
    pub train: TrainSummary,
    /// The learned policy.
    pub policy: EvalReport,
    /// The expert on the same start states (the upper bound).
    pub expert: EvalReport,
    /// The multi-goal evaluation (`[eval] goal_trials`), when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goals: Option<GoalResults>,
    pub seconds: f64,
}

/// The policy and the env's default expert towards every other free cell of a maze, on the
/// same starts and goals (`funnel_eval::goals`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalResults {
    pub policy: funnel_eval::GoalReport,
    pub expert: funnel_eval::GoalReport,
}

impl JobResult {
    /// The table row of the run: its method, or `<method>-<variant>`.
    pub fn row(&self) -> String {
        match &self.variant {
            Some(v) => format!("{}-{v}", self.method),
            None => self.method.to_string(),
        }
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), JobError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| JobError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    funnel_core::fs::write_atomic(path, (text + "\n").as_bytes()).map_err(|source| {
        JobError::Write {
            path: path.to_path_buf(),
            source,
        }
    })
}

fn read_log(path: &Path) -> Result<TrainLog, ResumeError> {
    let text = std::fs::read_to_string(path).map_err(|source| ResumeError::LogIo {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| ResumeError::LogJson {
        path: path.to_path_buf(),
        source,
    })
}

/// Checks that the checkpoint at `path` was saved by a run with this job's identity (`meta`:
/// method, env, seed, env config hash and the hash of everything in the config that training
/// reads) and returns the code version that trained it. `hint` ends the message of a
/// checkpoint that is not this job's.
///
/// The `[eval]` section is not part of that identity: a policy can be evaluated again with
/// other trial counts.
fn resumable(
    path: &Path,
    meta: &BTreeMap<String, String>,
    hint: &'static str,
) -> Result<String, ResumeError> {
    let saved = funnel_models::checkpoint::metadata(path).map_err(ResumeError::Metadata)?;
    for key in [
        "method",
        "env",
        "seed",
        "train_config_hash",
        "env_config_hash",
    ] {
        let (have, want) = (saved.get(key), meta.get(key));
        if have != want {
            return Err(ResumeError::Mismatch {
                key: key.to_string(),
                saved: have.map_or("(none)", String::as_str).to_string(),
                wanted: want.map_or("(none)", String::as_str).to_string(),
                hint,
            });
        }
    }
    Ok(saved
        .get("code_version")
        .cloned()
        .unwrap_or_else(|| "unknown".to_string()))
}

/// The demos of a run: the config's demo file, or the env's expert run from S_0 with the
/// config's demo options and the run seed's `derive(seed, "demos")` (so every method of a seed
/// gets the same demos).
pub fn demos_for(
    cfg: &ExperimentConfig,
    world: &Arc<dyn World>,
    seed_value: u64,
    progress: &dyn Progress,
) -> Result<DemoSet, JobError> {
    let demo_seed = cfg
        .demos
        .seed
        .unwrap_or_else(|| seed::derive(seed_value, "demos"));
    Ok(match &cfg.demos.file {
        Some(path) => {
            let set = DemoSet::load(path)?;
            set.check_env(world.spec(), path)?;
            if set.meta.episodes != cfg.demos.episodes {
                return Err(JobError::DemoCount {
                    path: path.clone(),
                    wanted: cfg.demos.episodes,
                    found: set.meta.episodes,
                });
            }
            set
        }
        None => {
            let acting = if cfg.demos.sample {
                Acting::Sample(seed::derive(demo_seed, "demo-sample"))
            } else {
                Acting::Mean
            };
            let mut expert = make_expert_acting(world, &cfg.demos.expert, acting)?;
            progress.phase("demos", cfg.demos.episodes as u64);
            let set = demos::collect(
                world.as_ref(),
                expert.as_mut(),
                cfg.demos.episodes,
                demo_seed,
                demos::CollectOptions {
                    action_noise: cfg.demos.action_noise,
                    stop_at_success: cfg.demos.stop_at_success,
                },
                &|n| progress.advance(n as u64),
            )?;
            progress.done();
            set
        }
    })
}

/// What identifies a job's checkpoint, and the hashes its result records.
struct Identity {
    config_toml: String,
    config_hash: String,
    /// Checkpoint metadata: method, env, seed, the hashes, the code version, the net's shape.
    meta: BTreeMap<String, String>,
}

impl Identity {
    fn new(cfg: &ExperimentConfig, seed: u64, world: &dyn World, demos: &DemoSet) -> Self {
        let config_toml = cfg.to_toml();
        let config_hash = cfg.identity();
        // what training reads: the config without its evaluation budget
        let train_config_hash = {
            let mut train_cfg = cfg.clone();
            train_cfg.eval = Default::default();
            train_cfg.identity()
        };
        let meta = [
            ("env", cfg.env.clone()),
            ("method", cfg.method.to_string()),
            ("seed", seed.to_string()),
            ("config_hash", config_hash.clone()),
            ("train_config_hash", train_config_hash),
            ("env_config_hash", world.spec().config_hash.clone()),
            ("code_version", funnel_core::code_version().to_string()),
            ("obs_dim", demos.meta.obs_dim.to_string()),
            ("act_dim", demos.meta.act_dim.to_string()),
            ("head", format!("{:?}", cfg.policy.head).to_lowercase()),
            ("hidden", format!("{:?}", cfg.policy.hidden)),
            ("config", config_toml.clone()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        Self {
            config_toml,
            config_hash,
            meta,
        }
    }
}

/// A trained (or restored) policy, its log, and the code that trained it when restored.
struct Policy {
    policy: Box<dyn funnel_policy::Policy>,
    log: TrainLog,
    resumed_from: Option<String>,
}

/// Steps 2 and 3: the checkpoint in `spec.out_dir` when `spec.resume` allows it, else
/// training, then the checkpoint and its log written.
fn train_or_restore(
    spec: &JobSpec,
    world: &Arc<dyn World>,
    input: &TrainInput,
    id: &Identity,
    view: Option<&LearnerView>,
    progress: &dyn Progress,
) -> Result<Policy, JobError> {
    let cfg = spec.config;
    let trainer = trainer(cfg);
    // a policy of the learner's components, as a policy of the env's observation
    let whole = |policy| match view {
        Some(view) => view.wrap(policy),
        None => policy,
    };
    let ckpt = spec.out_dir.join(CHECKPOINT_FILES[0]);
    let log_path = spec.out_dir.join(CHECKPOINT_FILES[1]);
    // the saved policy, its log and the code that trained it; `same_code` also asks that this
    // code trained it
    let restore_saved = |same_code: bool, hint: &'static str| -> Result<Policy, JobError> {
        let resume_err = |source| JobError::Resume {
            path: ckpt.clone(),
            source,
        };
        let trained_by = resumable(&ckpt, &id.meta, hint).map_err(resume_err)?;
        let this = funnel_core::code_version();
        if same_code && trained_by != this {
            return Err(resume_err(ResumeError::OtherCode {
                trained_by,
                this: this.to_string(),
            }));
        }
        let policy = whole(trainer.restore(&input.shape(), &ckpt)?);
        let log = read_log(&log_path).map_err(resume_err)?;
        Ok(Policy {
            policy,
            log,
            resumed_from: Some(trained_by),
        })
    };
    let restored = match spec.resume {
        Resume::Strict if ckpt.is_file() => {
            Some(restore_saved(false, "; use another --out or remove it")?)
        }
        Resume::IfIdentical if ckpt.is_file() => match restore_saved(true, "") {
            Ok(r) => Some(r),
            Err(e) => {
                tracing::warn!(error = %funnel_core::error_chain(&e), "not reusing the checkpoint there: training");
                None
            }
        },
        Resume::Never | Resume::Strict | Resume::IfIdentical => None,
    };
    if let Some(r) = restored {
        tracing::info!(checkpoint = %ckpt.display(), trained_by = ?r.resumed_from, "resuming: training skipped, evaluating the saved policy");
        return Ok(r);
    }
    // an older log must never end up beside this run's checkpoint
    match std::fs::remove_file(&log_path) {
        Err(source) if source.kind() != std::io::ErrorKind::NotFound => {
            return Err(JobError::Write {
                path: log_path.clone(),
                source,
            });
        }
        _ => {}
    }
    progress.phase("train", cfg.policy.epochs as u64);
    let mut on_epoch = |e: &funnel_policy::EpochLog| {
        progress.epoch(e);
        progress.advance(1);
    };
    // the env and the expert reach only a method that trains interactively (DAgger)
    let trained = if trainer.interactive() {
        let mut expert = make_expert(world, &cfg.demos.expert)?;
        let mut interaction = funnel_policy::Interaction {
            world: world.as_ref(),
            expert: expert.as_mut(),
        };
        trainer.fit_interactive(input, &mut interaction, &mut on_epoch)?
    } else {
        trainer.fit(input, &mut on_epoch)?
    };
    progress.done();
    let trained = funnel_policy::Trained {
        policy: whole(trained.policy),
        log: trained.log,
    };
    trained
        .policy
        .save(&ckpt, &id.meta)
        .map_err(|source| JobError::Save {
            path: ckpt.clone(),
            source,
        })?;
    write_json(&log_path, &trained.log)?;
    // the policy and its log are saved: the training state has served
    let state = spec.out_dir.join(STATE_FILE);
    match std::fs::remove_file(&state) {
        Err(source) if source.kind() != std::io::ErrorKind::NotFound => {
            return Err(JobError::Write {
                path: state,
                source,
            });
        }
        _ => {}
    }
    Ok(Policy {
        policy: trained.policy,
        log: trained.log,
        resumed_from: None,
    })
}

/// Step 4: the policy and the expert on the same starts, with their region plots.
fn evaluate_paired(
    spec: &JobSpec,
    world: &Arc<dyn World>,
    policy: &mut dyn funnel_policy::Policy,
    progress: &dyn Progress,
) -> Result<(EvalReport, EvalReport), JobError> {
    let cfg = spec.config;
    let eval_cfg = EvalConfig {
        seed: seed::derive(spec.seed, "eval"),
        trials_per_group: cfg.eval.trials_per_group,
        in_distribution_trials: cfg.eval.in_distribution_trials,
        ..EvalConfig::new(0)
    };
    let total = (eval_cfg.in_distribution_trials
        + eval_cfg.trials_per_group * world.robust_groups().len()) as u64;
    // every method of a seed faces the same starts, and the deterministic expert's report on
    // them is shared by every method: both are drawn once and kept beside the runs
    let cache_dir = spec
        .out_dir
        .parent()
        .unwrap_or(Path::new("."))
        .join(".eval-cache");
    let (starts, _) = starts_cached(world.as_ref(), &eval_cfg, &cache_dir)?;
    progress.phase("eval policy", total);
    let policy_report = evaluate_on(world.as_ref(), policy, &eval_cfg, &starts, &|n| {
        progress.advance(n as u64)
    })?;
    progress.done();
    let mut expert = make_expert(world, &cfg.demos.expert)?;
    progress.phase("eval expert", total);
    let (expert_report, cached) = evaluate_cached(
        world.as_ref(),
        expert.as_mut(),
        &eval_cfg,
        &starts,
        &cache_dir,
        &|n| progress.advance(n as u64),
    )?;
    if cached {
        tracing::info!(dir = %cache_dir.display(), "expert evaluation from the cache");
    }
    progress.done();
    for (report, suffix) in [(&policy_report, ""), (&expert_report, "-expert")] {
        plot::region_plot(world.as_ref(), report, spec.out_dir, suffix).map_err(|source| {
            JobError::Plot {
                dir: spec.out_dir.to_path_buf(),
                source,
            }
        })?;
    }
    Ok((policy_report, expert_report))
}

/// Step 4b: with `[eval] goal_trials`, the policy and the env's default expert towards every
/// other free cell (the seed's own starts and goals: paired across the methods of a seed).
fn evaluate_goals(
    spec: &JobSpec,
    world: &Arc<dyn World>,
    policy: &mut dyn funnel_policy::Policy,
    progress: &dyn Progress,
) -> Result<Option<GoalResults>, JobError> {
    let eval = &spec.config.eval;
    if eval.goal_trials == 0 {
        return Ok(None);
    }
    let cfg = funnel_eval::GoalEvalConfig {
        seed: seed::derive(spec.seed, "eval-goals"),
        trials_per_goal: eval.goal_trials,
        radius: eval.goal_radius,
    };
    let total = (funnel_eval::goal_cells(world.as_ref())?.len() * cfg.trials_per_goal) as u64;
    progress.phase("goals policy", total);
    let policy_report = funnel_eval::evaluate_goals(world.as_ref(), policy, &cfg, &|n| {
        progress.advance(n as u64)
    })?;
    progress.done();
    let mut expert = make_expert(world, "expert")?;
    progress.phase("goals expert", total);
    let expert_report = funnel_eval::evaluate_goals(world.as_ref(), expert.as_mut(), &cfg, &|n| {
        progress.advance(n as u64)
    })?;
    progress.done();
    Ok(Some(GoalResults {
        policy: policy_report,
        expert: expert_report,
    }))
}

/// Runs one job and writes `policy.safetensors`, `train_log.json`, `result.json` and the heat
/// maps (mazes) into `spec.out_dir`.
pub fn run(spec: &JobSpec, progress: &dyn Progress) -> Result<JobResult, JobError> {
    let started = Instant::now();
    let cfg = spec.config;
    let world = load_world(&cfg.env, spec.configs_dir)?;
    // refused before any training: the multi-goal evaluation needs a maze's cells
    if cfg.eval.goal_trials > 0 && world.maze_task().is_none() {
        return Err(JobError::GoalsWithoutMaze {
            env: cfg.env.clone(),
        });
    }
    std::fs::create_dir_all(spec.out_dir).map_err(|source| JobError::Write {
        path: spec.out_dir.to_path_buf(),
        source,
    })?;

    // 1. demos: the same run seed gives every method the same demos
    let demos = demos_for(cfg, &world, spec.seed, progress)?;
    tracing::info!(env = %cfg.env, method = %cfg.method, seed = spec.seed, transitions = demos.len(), "demos ready");
    // the method learns from what `[learner]` lets it see (all of the observation without it)
    let view = LearnerView::of(world.spec(), cfg)?;
    let learner_demos = match &view {
        Some(view) => std::borrow::Cow::Owned(view.demos(&demos)?),
        None => std::borrow::Cow::Borrowed(&demos),
    };
    let id = Identity::new(cfg, spec.seed, world.as_ref(), &learner_demos);

    // 2. train (or restore) and 3. checkpoint
    let (obs_low, obs_high) = match &view {
        Some(view) => view.bounds(world.obs_bounds()),
        None => world.obs_bounds(),
    };
    let checkpointing = spec.save_state_every.map(|every| Checkpointing {
        path: spec.out_dir.join(STATE_FILE),
        every,
        identity: STATE_IDENTITY
            .iter()
            .filter_map(|&k| id.meta.get(k).map(|v| (k.to_string(), v.clone())))
            .collect(),
        on_saved: match spec.resume {
            Resume::Never => OnSaved::Ignore,
            Resume::Strict => OnSaved::Continue,
            Resume::IfIdentical => OnSaved::ContinueOrStartOver,
        },
    });
    let input = TrainInput {
        demos: &learner_demos,
        obs_low,
        obs_high,
        seed: spec.seed,
        checkpoint: checkpointing.as_ref(),
        goal: match &view {
            Some(view) => world.task_goal().and_then(|g| view.goal(g)),
            None => world.task_goal(),
        },
    };
    let Policy {
        mut policy,
        log,
        resumed_from,
    } = train_or_restore(spec, &world, &input, &id, view.as_ref(), progress)?;

    // 4. evaluate the policy and the expert on the same starts
    let (policy_report, expert_report) = evaluate_paired(spec, &world, policy.as_mut(), progress)?;
    let goals = evaluate_goals(spec, &world, policy.as_mut(), progress)?;

    // 5. the result
    let result = JobResult {
        method: cfg.method,
        variant: cfg.variant.clone(),
        env: cfg.env.clone(),
        seed: spec.seed,
        config_hash: id.config_hash,
        config_toml: id.config_toml,
        code_version: funnel_core::code_version().to_string(),
        demos: DemoSummary {
            episodes: demos.meta.episodes,
            transitions: demos.len(),
            expert: demos.meta.expert.clone(),
            seed: demos.meta.seed,
            file: cfg.demos.file.clone(),
        },
        train: TrainSummary {
            epochs: log.epochs.len(),
            policy_steps: log.policy_steps,
            model_steps: log.model_steps,
            expert_labels: log.expert_labels,
            final_policy_loss: log.final_policy_loss(),
            seconds: log.seconds,
            resumed_from,
            resumed_at: log.resumed_at.clone(),
        },
        policy: policy_report,
        expert: expert_report,
        goals,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_json(&spec.out_dir.join("result.json"), &result)?;
    Ok(result)
}
