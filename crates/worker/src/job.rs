//! One job: demos -> train -> checkpoint -> evaluate (policy and expert, paired) -> result.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use funnel_core::{hash, seed};
use funnel_envs::{EnvError, World, load_world};
use funnel_eval::cache::{evaluate_cached, starts_cached};
use funnel_eval::robustness::evaluate_on;
use funnel_eval::{EvalConfig, EvalError, EvalReport, plot};
use funnel_experts::demos::{self, DemoError, DemoSet};
use funnel_experts::{ExpertError, make_expert};
use funnel_policy::{EpochLog, ExperimentConfig, TrainError, TrainInput, TrainLog, trainer};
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
    #[error("training failed: {0}")]
    Train(#[from] TrainError),
    #[error("evaluation failed: {0}")]
    Eval(#[from] EvalError),
    #[error("demo file {path} holds {found} episodes, the config asks for {wanted}")]
    DemoCount {
        path: PathBuf,
        wanted: usize,
        found: usize,
    },
    #[error("method '{0}' has no trainer")]
    UnknownMethod(String),
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("cannot resume from {path}: {message}")]
    Resume { path: PathBuf, message: String },
}

/// What a job needs.
pub struct JobSpec<'a> {
    pub config: &'a ExperimentConfig,
    pub seed: u64,
    /// Where env configs live.
    pub configs_dir: &'a Path,
    /// Where the job writes its files (created if missing).
    pub out_dir: &'a Path,
    /// What to do with a checkpoint already in `out_dir`.
    pub resume: Resume,
}

/// The files that let a job skip training: the policy checkpoint and its training log.
pub const CHECKPOINT_FILES: [&str; 2] = ["policy.safetensors", "train_log.json"];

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
    pub final_policy_loss: Option<f64>,
    pub seconds: f64,
    /// Set when training was skipped (`resume`): the code version that trained the checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resumed_from: Option<String>,
}

/// Everything a job produces, as written to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    pub method: String,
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
    pub seconds: f64,
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), JobError> {
    let err = |message: String| JobError::Write {
        path: path.to_path_buf(),
        message,
    };
    let text = serde_json::to_string_pretty(value).map_err(|e| err(e.to_string()))?;
    funnel_core::fs::write_atomic(path, (text + "\n").as_bytes()).map_err(|e| err(e.to_string()))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, JobError> {
    let err = |message: String| JobError::Resume {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| err(e.to_string()))
}

/// Checks that the checkpoint at `path` was saved by a run with this job's identity (`meta`:
/// method, env, seed, env config hash and the hash of everything in the config that training
/// reads) and returns the code version that trained it.
///
/// The `[eval]` section is not part of that identity: a policy can be evaluated again with
/// other trial counts. Checkpoints saved before `train_config_hash` was recorded are matched
/// on the whole config's `config_hash` instead.
fn resumable(path: &Path, meta: &BTreeMap<String, String>) -> Result<String, JobError> {
    let saved = funnel_models::checkpoint::metadata(path).map_err(|e| JobError::Resume {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let config_key = if saved.contains_key("train_config_hash") {
        "train_config_hash"
    } else {
        "config_hash"
    };
    for key in ["method", "env", "seed", config_key, "env_config_hash"] {
        let (have, want) = (saved.get(key), meta.get(key));
        if have != want {
            return Err(JobError::Resume {
                path: path.to_path_buf(),
                message: format!(
                    "it was saved with {key} {}, this run has {}",
                    have.map_or("(none)", String::as_str),
                    want.map_or("(none)", String::as_str)
                ),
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
    let demo_seed = seed::derive(seed_value, "demos");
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
            let mut expert = make_expert(world, "expert")?;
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

/// Runs one job and writes `policy.safetensors`, `train_log.json`, `result.json` and the heat
/// maps (mazes) into `spec.out_dir`.
pub fn run(spec: &JobSpec, progress: &dyn Progress) -> Result<JobResult, JobError> {
    let started = Instant::now();
    let cfg = spec.config;
    let world = load_world(&cfg.env, spec.configs_dir)?;
    std::fs::create_dir_all(spec.out_dir).map_err(|e| JobError::Write {
        path: spec.out_dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let config_toml = cfg.to_toml();
    let config_hash = hash::short_hash(config_toml.as_bytes());
    // what training reads: the config without its evaluation budget
    let train_config_hash = {
        let mut train_cfg = cfg.clone();
        train_cfg.eval = Default::default();
        hash::short_hash(train_cfg.to_toml().as_bytes())
    };

    // 1. demos: the same run seed gives every method the same demos
    let demos = demos_for(cfg, &world, spec.seed, progress)?;
    tracing::info!(env = %cfg.env, method = %cfg.method, seed = spec.seed, transitions = demos.len(), "demos ready");

    // 2. train (or restore) and 3. checkpoint
    let trainer = trainer(cfg).ok_or_else(|| JobError::UnknownMethod(cfg.method.clone()))?;
    let (obs_low, obs_high) = world.obs_bounds();
    let input = TrainInput {
        demos: &demos,
        obs_low,
        obs_high,
        seed: spec.seed,
    };
    let meta: BTreeMap<String, String> = [
        ("env", cfg.env.clone()),
        ("method", cfg.method.clone()),
        ("seed", spec.seed.to_string()),
        ("config_hash", config_hash.clone()),
        ("train_config_hash", train_config_hash),
        ("env_config_hash", world.spec().config_hash.clone()),
        ("code_version", funnel_core::code_version().to_string()),
        ("obs_dim", demos.meta.obs_dim.to_string()),
        ("act_dim", demos.meta.act_dim.to_string()),
        ("head", format!("{:?}", cfg.policy.head).to_lowercase()),
        ("hidden", format!("{:?}", cfg.policy.hidden)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let ckpt = spec.out_dir.join(CHECKPOINT_FILES[0]);
    let log_path = spec.out_dir.join(CHECKPOINT_FILES[1]);
    // the saved policy, its log and the code that trained it. `same_code` also asks that this
    // code trained it; `hint` ends the message of a checkpoint that is not this job's.
    let restore_saved = |same_code: bool, hint: &str| -> Result<_, JobError> {
        let trained_by = resumable(&ckpt, &meta).map_err(|e| match e {
            JobError::Resume { path, message } => JobError::Resume {
                path,
                message: format!("{message}{hint}"),
            },
            e => e,
        })?;
        if same_code && trained_by != funnel_core::code_version() {
            return Err(JobError::Resume {
                path: ckpt.clone(),
                message: format!(
                    "it was trained by code {trained_by}, this is {}",
                    funnel_core::code_version()
                ),
            });
        }
        let policy = trainer.restore(&input, &ckpt)?;
        let log: TrainLog = read_json(&log_path)?;
        Ok((policy, log, trained_by))
    };
    let restored = match spec.resume {
        Resume::Strict if ckpt.is_file() => {
            Some(restore_saved(false, "; use another --out or remove it")?)
        }
        Resume::IfIdentical if ckpt.is_file() => match restore_saved(true, "") {
            Ok(r) => Some(r),
            Err(e) => {
                tracing::warn!(error = %e, "not reusing the checkpoint there: training");
                None
            }
        },
        Resume::Never | Resume::Strict | Resume::IfIdentical => None,
    };
    let (mut policy, log, resumed_from) = if let Some((policy, log, trained_by)) = restored {
        tracing::info!(checkpoint = %ckpt.display(), trained_by = %trained_by, "resuming: training skipped, evaluating the saved policy");
        (policy, log, Some(trained_by))
    } else {
        // an older log must never end up beside this run's checkpoint
        match std::fs::remove_file(&log_path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(JobError::Write {
                    path: log_path.clone(),
                    message: e.to_string(),
                });
            }
            _ => {}
        }
        progress.phase("train", cfg.policy.epochs as u64);
        let trained = trainer.fit(&input, &mut |e| {
            progress.epoch(e);
            progress.advance(1);
        })?;
        progress.done();
        trained
            .policy
            .save(&ckpt, &meta)
            .map_err(|e| JobError::Write {
                path: ckpt.clone(),
                message: e.to_string(),
            })?;
        write_json(&log_path, &trained.log)?;
        (trained.policy, trained.log, None)
    };

    // 4. evaluate the policy and the expert on the same starts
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
    let policy_report = evaluate_on(world.as_ref(), policy.as_mut(), &eval_cfg, &starts, &|n| {
        progress.advance(n as u64)
    })?;
    progress.done();
    let mut expert = make_expert(&world, "expert")?;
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
        plot::region_plot(world.as_ref(), report, spec.out_dir, suffix).map_err(|e| {
            JobError::Write {
                path: spec.out_dir.to_path_buf(),
                message: e.to_string(),
            }
        })?;
    }

    let result = JobResult {
        method: cfg.method.clone(),
        env: cfg.env.clone(),
        seed: spec.seed,
        config_hash,
        config_toml,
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
            final_policy_loss: log.final_policy_loss(),
            seconds: log.seconds,
            resumed_from,
        },
        policy: policy_report,
        expert: expert_report,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_json(&spec.out_dir.join("result.json"), &result)?;
    Ok(result)
}
