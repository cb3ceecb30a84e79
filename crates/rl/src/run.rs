//! One RL run into a directory: train (or resume, or find it done), evaluate, write.
//!
//! The directory holds `policy.safetensors` (the trained policy), `curve.csv` (one line per
//! update), `train_log.json` (config, counts, times, the final evaluation, the curve) and,
//! while the run is under way, `state.safetensors`: the networks, the optimisers' moments,
//! the normalisers (PPO) or the replay buffer (SAC) and the curve so far, written every
//! `checkpoint_every` updates, each time with a snapshot of the policy as it then was in
//! `snapshots/`. Running
//! the same config and seed into the directory again continues from that state (the episodes
//! in progress when it was written start over), or, when the run finished, only reports it.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use funnel_config::rl::{Algorithm, RlConfig};
use funnel_core::seed;
use funnel_envs::{RolloutOptions, World, run_episodes};
use funnel_models::adam::AdamState;
use serde::{Deserialize, Serialize};
use tch::nn::VarStore;

use crate::RlError;
use crate::policy::{self, RlPolicy};
use crate::ppo::Ppo;
use crate::sac::Sac;
use crate::task::{ShapedWorld, Shaping};
use crate::vec_env::Episode;

pub const POLICY_FILE: &str = "policy.safetensors";
pub const STATE_FILE: &str = "state.safetensors";
pub const CURVE_FILE: &str = "curve.csv";
pub const LOG_FILE: &str = "train_log.json";
/// Where a checkpoint also leaves the policy as it then was, as
/// `policy-<env steps, 9 digits>.safetensors`: evaluable like the final one.
pub const SNAPSHOT_DIR: &str = "snapshots";

/// The path of the policy snapshot a checkpoint at `steps` env steps writes.
pub fn snapshot_path(out: &Path, steps: u64) -> PathBuf {
    out.join(SNAPSHOT_DIR)
        .join(format!("policy-{steps:09}.safetensors"))
}

/// One line of the learning curve: what an update saw and did (PPO: one rollout and its
/// epochs; SAC: `steps_per_update` env steps and their gradient steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateLog {
    /// 1-based.
    pub update: usize,
    /// Env steps so far (all envs).
    pub steps: u64,
    /// Episodes that ended during this update.
    pub episodes: usize,
    /// Their mean raw return (`None` when no episode ended).
    pub return_mean: Option<f64>,
    pub return_min: Option<f64>,
    pub return_max: Option<f64>,
    pub length_mean: Option<f64>,
    /// Seconds of this update (acting, env steps and optimisation).
    pub seconds: f64,
    /// Of which acting and env steps.
    pub rollout_seconds: f64,
    /// The algorithm's own numbers, means over the update (PPO: `lr`, `policy_loss`,
    /// `value_loss`, `entropy`, `approx_kl`, `clip_fraction`; SAC: `q_loss`, `q_mean`,
    /// `actor_loss`, `entropy`, `alpha`, `alpha_loss`, `buffer`); a number that the update
    /// did not produce (SAC before learning starts) is absent.
    #[serde(flatten)]
    pub stats: BTreeMap<String, f64>,
}

impl UpdateLog {
    /// The line of update `update` that ended after `steps` env steps, with the episodes
    /// that ended in it.
    pub(crate) fn new(
        update: usize,
        steps: u64,
        episodes: &[Episode],
        stats: BTreeMap<String, f64>,
        elapsed: Duration,
        rollout_seconds: f64,
    ) -> Self {
        let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        let lengths: Vec<f64> = episodes.iter().map(|e| e.length as f64).collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        Self {
            update,
            steps,
            episodes: episodes.len(),
            return_mean: mean(&returns),
            return_min: returns.iter().copied().reduce(f64::min),
            return_max: returns.iter().copied().reduce(f64::max),
            length_mean: mean(&lengths),
            seconds: elapsed.as_secs_f64(),
            rollout_seconds,
            stats: stats.into_iter().filter(|(_, v)| v.is_finite()).collect(),
        }
    }

    /// One of the algorithm's numbers (NaN when the update has none).
    pub fn stat(&self, key: &str) -> f64 {
        self.stats.get(key).copied().unwrap_or(f64::NAN)
    }
}

/// An algorithm as a run drives it: one update at a time, its state saved between them.
pub(crate) trait Learner {
    /// Trains the next update.
    fn train_update(&mut self) -> UpdateLog;
    /// Updates done.
    fn update(&self) -> usize;
    /// Updates of the whole run.
    fn num_updates(&self) -> usize;
    /// Env steps done.
    fn steps(&self) -> u64;
    /// Writes what continues the run (its networks, optimisers and the like, with `meta`).
    fn save_state(&self, meta: BTreeMap<String, String>, path: &Path) -> Result<(), RlError>;
    /// Writes the trained policy (`meta` added to its metadata).
    fn save_policy(&self, meta: &BTreeMap<String, String>, path: &Path) -> Result<(), RlError>;
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: RlConfig,
    pub seed: u64,
    pub out: PathBuf,
    /// Write the resume state every this many updates.
    pub checkpoint_every: usize,
    /// A PPO policy (`policy.safetensors` of another run, of the same shapes) to start from
    /// instead of fresh networks: its actor-critic and observation normaliser (fine-tuning).
    /// Recorded in the run's metadata with the file's hash; a resume must name the same.
    pub init: Option<PathBuf>,
}

/// The deterministic policy's episodes after training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    pub episodes: usize,
    pub return_mean: f64,
    pub return_std: f64,
    pub return_min: f64,
    pub return_max: f64,
    pub length_mean: f64,
    pub success_rate: f64,
}

/// `train_log.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainLog {
    pub algorithm: Algorithm,
    pub env: String,
    pub env_config_hash: String,
    pub seed: u64,
    pub config: String,
    pub config_hash: String,
    pub code_version: String,
    pub steps: u64,
    pub updates: usize,
    /// Training seconds of this run (a resumed run: the sum of its parts).
    pub seconds: f64,
    pub steps_per_second: f64,
    pub resumed_at_updates: Vec<usize>,
    pub eval: EvalSummary,
    pub curve: Vec<UpdateLog>,
    /// Set when the policy is not the run's final one but its best snapshot
    /// (`funnel rl pick`); `eval` is then the picked policy's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked: Option<crate::pick::Picked>,
}

/// How the run went.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub log: TrainLog,
    /// The run was already finished in the directory; nothing was trained.
    pub already_done: bool,
    /// Updates restored from a saved state (0 for a fresh run).
    pub resumed_from: usize,
}

/// What the trainer reports after every update (the callback's `Break` stops the run there,
/// its state saved, to be resumed by the same call).
pub struct Progress<'a> {
    pub log: &'a UpdateLog,
    pub num_updates: usize,
    pub total_steps: u64,
}

/// What every saved state holds besides the algorithm's own: where the run is.
struct Position {
    update: usize,
    curve: Vec<UpdateLog>,
    resumed_at: Vec<usize>,
    seconds: f64,
}

/// Trains `opts.config` on `world` into `opts.out` (see the module docs).
pub fn train(
    world: Arc<dyn World>,
    opts: &RunOptions,
    on_update: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<RunOutcome, RlError> {
    train_in(vec![world], opts, on_update)
}

/// Trains `opts.config` in `worlds`: the config's `env` first, then its `also` envs in their
/// order (a PPO run over several envs). The policy is the first world's.
pub fn train_in(
    worlds: Vec<Arc<dyn World>>,
    opts: &RunOptions,
    on_update: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<RunOutcome, RlError> {
    let cfg = &opts.config;
    let ids: Vec<&str> = worlds.iter().map(|w| w.spec().id.as_str()).collect();
    let want: Vec<&str> = std::iter::once(cfg.env.as_str())
        .chain(cfg.also.iter().map(String::as_str))
        .collect();
    if ids != want {
        return Err(RlError::Config(format!(
            "the config trains in {want:?} (env, then also), the worlds are {ids:?}"
        )));
    }
    let world = worlds[0].clone();
    let spec = world.spec().clone();
    let missing = |section: &str| RlError::Config(format!("no [{section}] section"));
    // what the learner trains on: the env's own task, or the config's shaped one
    let task_world: Arc<dyn World> = match &cfg.task {
        Some(task) => Arc::new(ShapedWorld::new(world.clone(), task)?),
        None => world.clone(),
    };
    // the envs the learner acts in: the task's, then the `also` envs' own (a config with
    // `also` has no [task])
    let task_worlds: Vec<Arc<dyn World>> = std::iter::once(task_world.clone())
        .chain(worlds[1..].iter().cloned())
        .collect();
    // what a goal-conditioned policy needs to rebuild its input on the env itself (the task
    // is in the config)
    let goal_meta = match cfg.task.as_ref().filter(|t| t.goal_input) {
        Some(task) => {
            let [x, y] = Shaping::new(task, &spec.id, &spec.obs_labels)?.position();
            Some(format!("[{x}, {y}]"))
        }
        None => None,
    };
    std::fs::create_dir_all(&opts.out).map_err(|source| RlError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let mut meta = BTreeMap::new();
    if let Some(xy) = goal_meta {
        meta.insert(crate::policy::GOAL_XY.into(), xy);
    }
    meta.insert("algorithm".into(), cfg.algorithm.to_string());
    meta.insert("env".into(), spec.id.clone());
    meta.insert("env_config_hash".into(), spec.config_hash.clone());
    if worlds.len() > 1 {
        let hashes: Vec<&str> = worlds[1..]
            .iter()
            .map(|w| w.spec().config_hash.as_str())
            .collect();
        meta.insert("also_config_hashes".into(), hashes.join(","));
    }
    meta.insert("seed".into(), opts.seed.to_string());
    meta.insert("config".into(), cfg.to_toml());
    meta.insert("config_hash".into(), cfg.hash());
    meta.insert(
        "code_version".into(),
        funnel_core::code_version().to_string(),
    );

    if let Some(init) = &opts.init {
        if cfg.algorithm != Algorithm::Ppo {
            return Err(RlError::Config(format!(
                "--init {}: only a PPO run starts from a policy",
                init.display()
            )));
        }
        let bytes = std::fs::read(init).map_err(|source| RlError::Io {
            path: init.clone(),
            source,
        })?;
        meta.insert("init".into(), init.display().to_string());
        meta.insert("init_hash".into(), funnel_core::hash::short_hash(&bytes));
    }

    let log_path = opts.out.join(LOG_FILE);
    if let Some(done) = finished_log(&log_path, &meta)? {
        return Ok(RunOutcome {
            log: done,
            already_done: true,
            resumed_from: 0,
        });
    }
    let state_path = opts.out.join(STATE_FILE);
    let (mut run, mut pos): (Box<dyn Learner>, Position) = if state_path.is_file() {
        let saved = state_meta(&state_path, &meta)?;
        let pos = position(&saved, &state_path)?;
        let run: Box<dyn Learner> = match cfg.algorithm {
            Algorithm::Ppo => Box::new(Ppo::from_state(
                task_worlds.clone(),
                cfg,
                opts.seed,
                pos.update,
                &saved,
                &state_path,
            )?),
            Algorithm::Sac => Box::new(Sac::from_state(
                task_world.clone(),
                cfg,
                opts.seed,
                pos.update,
                &saved,
                &state_path,
            )?),
        };
        tracing::info!(update = pos.update, path = %state_path.display(), "resuming");
        (run, pos)
    } else {
        let run: Box<dyn Learner> = match cfg.algorithm {
            Algorithm::Ppo => {
                let p = cfg.ppo().ok_or_else(|| missing("ppo"))?;
                let mut ppo = Ppo::new(task_worlds.clone(), p, cfg.total_steps, opts.seed)?;
                if let Some(init) = &opts.init {
                    ppo.start_from(init)?;
                    tracing::info!(init = %init.display(), "starting from a policy");
                }
                Box::new(ppo)
            }
            Algorithm::Sac => {
                let s = cfg.sac().ok_or_else(|| missing("sac"))?;
                Box::new(Sac::new(task_world.clone(), s, cfg.total_steps, opts.seed))
            }
        };
        let pos = Position {
            update: 0,
            curve: Vec::new(),
            resumed_at: Vec::new(),
            seconds: 0.0,
        };
        (run, pos)
    };
    if pos.update > 0 {
        pos.resumed_at.push(pos.update);
    }
    let resumed_from = run.update();
    let steps_before = run.steps();
    let num_updates = run.num_updates();
    let t0 = Instant::now();
    let finished = |run: &dyn Learner| run.update() >= run.num_updates();
    while !finished(run.as_ref()) {
        let log = run.train_update();
        pos.curve.push(log.clone());
        let flow = on_update(&Progress {
            log: &log,
            num_updates,
            total_steps: cfg.total_steps,
        });
        let done = finished(run.as_ref());
        let stop = flow.is_break() && !done;
        if stop || (run.update().is_multiple_of(opts.checkpoint_every.max(1)) && !done) {
            let mut m = meta.clone();
            m.insert("update".into(), run.update().to_string());
            m.insert("curve".into(), to_json(&pos.curve));
            m.insert("resumed_at".into(), to_json(&pos.resumed_at));
            m.insert(
                "seconds".into(),
                (pos.seconds + t0.elapsed().as_secs_f64()).to_string(),
            );
            run.save_state(m, &state_path)?;
            write_curve(&pos.curve, &opts.out.join(CURVE_FILE))?;
            let snapshot = snapshot_path(&opts.out, run.steps());
            if let Some(dir) = snapshot.parent() {
                std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
                    path: dir.to_path_buf(),
                    source,
                })?;
            }
            run.save_policy(&meta, &snapshot)?;
        }
        if stop {
            return Err(RlError::Stopped {
                update: run.update(),
                dir: opts.out.clone(),
            });
        }
    }
    let seconds = pos.seconds + t0.elapsed().as_secs_f64();
    run.save_policy(&meta, &opts.out.join(POLICY_FILE))?;
    write_curve(&pos.curve, &opts.out.join(CURVE_FILE))?;
    let mut trained = policy::load(&opts.out.join(POLICY_FILE))?;
    let eval = evaluate(world.as_ref(), &mut trained, cfg.eval_episodes, opts.seed)?;
    let log = TrainLog {
        algorithm: cfg.algorithm,
        env: spec.id.clone(),
        env_config_hash: spec.config_hash.clone(),
        seed: opts.seed,
        config: cfg.to_toml(),
        config_hash: cfg.hash(),
        code_version: funnel_core::code_version().to_string(),
        steps: run.steps(),
        updates: run.update(),
        seconds,
        steps_per_second: (run.steps() - steps_before) as f64
            / (t0.elapsed().as_secs_f64().max(1e-9)),
        resumed_at_updates: pos.resumed_at,
        eval,
        curve: pos.curve,
        picked: None,
    };
    let text = serde_json::to_string_pretty(&log).unwrap_or_default();
    funnel_core::fs::write_atomic(&log_path, text.as_bytes()).map_err(|source| RlError::Io {
        path: log_path.clone(),
        source,
    })?;
    if state_path.is_file() {
        std::fs::remove_file(&state_path).map_err(|source| RlError::Io {
            path: state_path.clone(),
            source,
        })?;
    }
    Ok(RunOutcome {
        log,
        already_done: false,
        resumed_from,
    })
}

/// The metadata of a saved state, checked to be of this run.
fn state_meta(
    path: &Path,
    want: &BTreeMap<String, String>,
) -> Result<BTreeMap<String, String>, RlError> {
    let meta = funnel_models::checkpoint::metadata(path).map_err(|source| RlError::Load {
        path: path.to_path_buf(),
        source,
    })?;
    for key in [
        "config_hash",
        "seed",
        "env_config_hash",
        "also_config_hashes",
    ] {
        if meta.get(key) != want.get(key) {
            return Err(RlError::OtherRun {
                dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
                found: format!(
                    "{key} {}",
                    meta.get(key).map(String::as_str).unwrap_or("none")
                ),
                wanted: format!(
                    "{key} {}",
                    want.get(key).map(String::as_str).unwrap_or("none")
                ),
            });
        }
    }
    Ok(meta)
}

fn position(meta: &BTreeMap<String, String>, path: &Path) -> Result<Position, RlError> {
    Ok(Position {
        update: meta_number(meta, "update", path)?,
        curve: json_field(meta, "curve", path)?,
        resumed_at: json_field(meta, "resumed_at", path)?,
        seconds: meta_number(meta, "seconds", path).unwrap_or(0.0),
    })
}

/// `episodes` episodes of `policy` (its mean action) from S_0 starts drawn with
/// `derive(seed, "rl-eval")`, on the env's own task (a run with a shaped `[task]` is
/// evaluated on the env's reward and success).
pub fn evaluate(
    world: &dyn World,
    policy: &mut RlPolicy,
    episodes: usize,
    seed: u64,
) -> Result<EvalSummary, RlError> {
    let starts: Vec<_> = (0..episodes as u64)
        .map(|i| world.sample_train_start(&mut seed::rng(seed::derive_indexed(seed, "rl-eval", i))))
        .collect();
    let results = run_episodes(world, policy, &starts, RolloutOptions::default(), &|_| {})?;
    let n = results.len().max(1) as f64;
    let rets: Vec<f64> = results.iter().map(|r| r.ret).collect();
    let mean = rets.iter().sum::<f64>() / n;
    let var = rets.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok(EvalSummary {
        episodes: results.len(),
        return_mean: mean,
        return_std: var.sqrt(),
        return_min: rets.iter().copied().fold(f64::INFINITY, f64::min),
        return_max: rets.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        length_mean: results.iter().map(|r| r.steps as f64).sum::<f64>() / n,
        success_rate: results.iter().filter(|r| r.success).count() as f64 / n,
    })
}

/// The log of a finished run of this same config and seed, if the directory holds one; an
/// error if it holds a run of something else.
fn finished_log(path: &Path, meta: &BTreeMap<String, String>) -> Result<Option<TrainLog>, RlError> {
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|source| RlError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let log: TrainLog = serde_json::from_str(&text).map_err(|e| RlError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if log.config_hash != meta["config_hash"] || log.seed.to_string() != meta["seed"] {
        return Err(RlError::OtherRun {
            dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
            found: format!("config {} seed {}", log.config_hash, log.seed),
            wanted: format!("config {} seed {}", meta["config_hash"], meta["seed"]),
        });
    }
    Ok(Some(log))
}

/// The curve as CSV: one line per update, the algorithm's numbers after the common ones.
pub fn write_curve(curve: &[UpdateLog], path: &Path) -> Result<(), RlError> {
    let opt = |v: Option<f64>| v.map(|x| format!("{x}")).unwrap_or_default();
    let keys: std::collections::BTreeSet<&str> = curve
        .iter()
        .flat_map(|l| l.stats.keys().map(String::as_str))
        .collect();
    let mut text = String::from(
        "update,steps,episodes,return_mean,return_min,return_max,length_mean,seconds,rollout_seconds",
    );
    for k in &keys {
        text.push(',');
        text.push_str(k);
    }
    text.push('\n');
    for l in curve {
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}",
            l.update,
            l.steps,
            l.episodes,
            opt(l.return_mean),
            opt(l.return_min),
            opt(l.return_max),
            opt(l.length_mean),
            l.seconds,
            l.rollout_seconds
        ));
        for k in &keys {
            text.push(',');
            text.push_str(&opt(l.stats.get(*k).copied()));
        }
        text.push('\n');
    }
    funnel_core::fs::write_atomic(path, text.as_bytes()).map_err(|source| RlError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The optimiser's moments as variables `<label>_m<i>` / `<label>_v<i>` of a var store,
/// `shapes` those of its parameters (zeros when `state` is `None`, to load into).
pub(crate) fn adam_store(label: &str, state: Option<&AdamState>, shapes: &[Vec<i64>]) -> VarStore {
    let vs = VarStore::new(tch::Device::Cpu);
    let root = vs.root();
    for (i, shape) in shapes.iter().enumerate() {
        for (part, values) in [("m", state.map(|s| &s.m[i])), ("v", state.map(|s| &s.v[i]))] {
            let name = format!("{label}_{part}{i}");
            match values {
                Some(v) => {
                    let t = tch::Tensor::from_slice(v).view(shape.as_slice());
                    let _ = root.var_copy(&name, &t);
                }
                None => {
                    let _ = root.zeros(&name, shape);
                }
            }
        }
    }
    vs
}

/// The shapes of a var store's trainable variables, in its order.
pub(crate) fn shapes(vs: &VarStore) -> Vec<Vec<i64>> {
    vs.trainable_variables().iter().map(|t| t.size()).collect()
}

/// Reads the moments [`adam_store`] wrote under `label` (the step count from the metadata
/// key `<label>_step`).
pub(crate) fn load_adam(
    label: &str,
    shapes: &[Vec<i64>],
    meta: &BTreeMap<String, String>,
    path: &Path,
) -> Result<AdamState, RlError> {
    let mut store = adam_store(label, None, shapes);
    funnel_models::checkpoint::load(&mut store, path).map_err(|source| RlError::Load {
        path: path.to_path_buf(),
        source,
    })?;
    let vars = store.variables();
    let read =
        |part: &str, i: usize| funnel_models::tensor::to_vec(&vars[&format!("{label}_{part}{i}")]);
    Ok(AdamState {
        step: meta_number(meta, &format!("{label}_step"), path)?,
        m: (0..shapes.len()).map(|i| read("m", i)).collect(),
        v: (0..shapes.len()).map(|i| read("v", i)).collect(),
    })
}

/// A metadata value parsed as a number.
pub(crate) fn meta_number<T: std::str::FromStr>(
    meta: &BTreeMap<String, String>,
    key: &str,
    path: &Path,
) -> Result<T, RlError> {
    let bad = |message: String| RlError::Checkpoint {
        path: path.to_path_buf(),
        message,
    };
    let text = meta
        .get(key)
        .ok_or_else(|| bad(format!("no `{key}` in its metadata")))?;
    text.parse()
        .map_err(|_| bad(format!("`{key}` = '{text}' is not a number")))
}

/// A metadata value holding JSON, parsed.
pub(crate) fn json_field<T: serde::de::DeserializeOwned>(
    meta: &BTreeMap<String, String>,
    key: &str,
    path: &Path,
) -> Result<T, RlError> {
    let bad = |message: String| RlError::Checkpoint {
        path: path.to_path_buf(),
        message,
    };
    let text = meta
        .get(key)
        .ok_or_else(|| bad(format!("no `{key}` in its metadata")))?;
    serde_json::from_str(text).map_err(|e| bad(format!("`{key}`: {e}")))
}

/// A metadata value as JSON.
pub(crate) fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}
