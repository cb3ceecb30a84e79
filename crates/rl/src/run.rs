//! One RL run into a directory: train (or resume, or find it done), evaluate, write.
//!
//! The directory holds `policy.safetensors` (the trained policy), `curve.csv` (one line per
//! update), `train_log.json` (config, counts, times, the final evaluation, the curve) and,
//! while the run is under way, `state.safetensors`: the networks, the optimiser's moments,
//! the normalisers and the curve so far, written every `checkpoint_every` updates. Running
//! the same config and seed into the directory again continues from that state (the episodes
//! in progress when it was written start over), or, when the run finished, only reports it.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use funnel_config::rl::{Algorithm, RlConfig};
use funnel_core::seed;
use funnel_envs::{RolloutOptions, World, run_episodes};
use funnel_models::adam::AdamState;
use serde::{Deserialize, Serialize};
use tch::nn::VarStore;

use crate::RlError;
use crate::normalize::{ObsNormalizer, RewardScaler};
use crate::policy::{self, RlPolicy};
use crate::ppo::{Ppo, UpdateLog};

pub const POLICY_FILE: &str = "policy.safetensors";
pub const STATE_FILE: &str = "state.safetensors";
pub const CURVE_FILE: &str = "curve.csv";
pub const LOG_FILE: &str = "train_log.json";

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: RlConfig,
    pub seed: u64,
    pub out: PathBuf,
    /// Write the resume state every this many updates.
    pub checkpoint_every: usize,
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

/// Trains `opts.config` on `world` into `opts.out` (see the module docs).
pub fn train(
    world: Arc<dyn World>,
    opts: &RunOptions,
    on_update: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<RunOutcome, RlError> {
    let cfg = &opts.config;
    let ppo_cfg = cfg
        .ppo()
        .ok_or_else(|| RlError::Config("no [ppo] section".into()))?;
    let spec = world.spec().clone();
    if spec.id != cfg.env {
        return Err(RlError::Config(format!(
            "the config trains env '{}', the world is '{}'",
            cfg.env, spec.id
        )));
    }
    std::fs::create_dir_all(&opts.out).map_err(|source| RlError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let mut meta = BTreeMap::new();
    meta.insert("algorithm".into(), cfg.algorithm.to_string());
    meta.insert("env".into(), spec.id.clone());
    meta.insert("env_config_hash".into(), spec.config_hash.clone());
    meta.insert("seed".into(), opts.seed.to_string());
    meta.insert("config".into(), cfg.to_toml());
    meta.insert("config_hash".into(), cfg.hash());
    meta.insert(
        "code_version".into(),
        funnel_core::code_version().to_string(),
    );

    let log_path = opts.out.join(LOG_FILE);
    if let Some(done) = finished_log(&log_path, &meta)? {
        return Ok(RunOutcome {
            log: done,
            already_done: true,
            resumed_from: 0,
        });
    }
    let state_path = opts.out.join(STATE_FILE);
    let mut resumed_at = Vec::new();
    let mut seconds = 0.0;
    let mut run = if state_path.is_file() {
        let saved = load_state(&state_path, &spec, ppo_cfg, &meta)?;
        let mut run = Ppo::resumed(
            world.clone(),
            ppo_cfg,
            cfg.total_steps,
            opts.seed,
            saved.ac,
            saved.update,
        );
        run.opt
            .restore(saved.adam)
            .map_err(|e| RlError::Checkpoint {
                path: state_path.clone(),
                message: e.to_string(),
            })?;
        run.obs_norm = saved.obs_norm;
        run.rewards = saved.rewards;
        run.curve = saved.curve;
        resumed_at = saved.resumed_at;
        resumed_at.push(saved.update);
        seconds = saved.seconds;
        tracing::info!(update = saved.update, path = %state_path.display(), "resuming");
        run
    } else {
        Ppo::new(world.clone(), ppo_cfg, cfg.total_steps, opts.seed)
    };
    let resumed_from = run.update;
    let num_updates = run.num_updates();
    let t0 = Instant::now();
    while !run.finished() {
        let log = run.train_update();
        let flow = on_update(&Progress {
            log: &log,
            num_updates,
            total_steps: num_updates as u64 * ppo_cfg.batch_size() as u64,
        });
        let stop = flow.is_break() && !run.finished();
        if stop || (run.update.is_multiple_of(opts.checkpoint_every.max(1)) && !run.finished()) {
            let s = seconds + t0.elapsed().as_secs_f64();
            save_state(&run, &meta, &resumed_at, s, &state_path)?;
            write_curve(&run.curve, &opts.out.join(CURVE_FILE))?;
        }
        if stop {
            return Err(RlError::Stopped {
                update: run.update,
                dir: opts.out.clone(),
            });
        }
    }
    seconds += t0.elapsed().as_secs_f64();
    policy::save(&run.ac, &run.obs_norm, &meta, &opts.out.join(POLICY_FILE))?;
    write_curve(&run.curve, &opts.out.join(CURVE_FILE))?;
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
        steps: run.steps,
        updates: run.update,
        seconds,
        steps_per_second: (run.steps as f64 - resumed_from as f64 * ppo_cfg.batch_size() as f64)
            / (t0.elapsed().as_secs_f64().max(1e-9)),
        resumed_at_updates: resumed_at,
        eval,
        curve: run.curve.clone(),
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

/// `episodes` episodes of `policy` (its mean action) from S_0 starts drawn with
/// `derive(seed, "rl-eval")`.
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

/// The curve as CSV: one line per update.
pub fn write_curve(curve: &[UpdateLog], path: &Path) -> Result<(), RlError> {
    let opt = |v: Option<f64>| v.map(|x| format!("{x}")).unwrap_or_default();
    let mut text = String::from(
        "update,steps,episodes,return_mean,return_min,return_max,length_mean,lr,policy_loss,value_loss,entropy,approx_kl,clip_fraction,seconds,rollout_seconds\n",
    );
    for l in curve {
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            l.update,
            l.steps,
            l.episodes,
            opt(l.return_mean),
            opt(l.return_min),
            opt(l.return_max),
            opt(l.length_mean),
            l.lr,
            l.policy_loss,
            l.value_loss,
            l.entropy,
            l.approx_kl,
            l.clip_fraction,
            l.seconds,
            l.rollout_seconds
        ));
    }
    funnel_core::fs::write_atomic(path, text.as_bytes()).map_err(|source| RlError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The saved state of a run under way.
struct Saved {
    ac: crate::agent::ActorCritic,
    adam: AdamState,
    obs_norm: ObsNormalizer,
    rewards: RewardScaler,
    update: usize,
    curve: Vec<UpdateLog>,
    resumed_at: Vec<usize>,
    seconds: f64,
}

/// The optimiser's moments as variables `adam_m<i>` / `adam_v<i>` of a var store.
fn adam_store(state: &AdamState, shapes: &[Vec<i64>]) -> VarStore {
    let vs = VarStore::new(tch::Device::Cpu);
    let root = vs.root();
    for (i, shape) in shapes.iter().enumerate() {
        for (label, values) in [("m", &state.m[i]), ("v", &state.v[i])] {
            let t = tch::Tensor::from_slice(values).view(shape.as_slice());
            let _ = root.var_copy(&format!("adam_{label}{i}"), &t);
        }
    }
    vs
}

fn save_state(
    run: &Ppo,
    meta: &BTreeMap<String, String>,
    resumed_at: &[usize],
    seconds: f64,
    path: &Path,
) -> Result<(), RlError> {
    let adam = run.opt.state();
    let shapes: Vec<Vec<i64>> = run
        .ac
        .vs
        .trainable_variables()
        .iter()
        .map(|t| t.size())
        .collect();
    let moments = adam_store(&adam, &shapes);
    let mut meta = meta.clone();
    meta.insert("update".into(), run.update.to_string());
    meta.insert("adam_step".into(), adam.step.to_string());
    meta.insert("obs_norm".into(), to_json(&run.obs_norm));
    meta.insert("rewards".into(), to_json(&run.rewards));
    meta.insert("curve".into(), to_json(&run.curve));
    meta.insert("resumed_at".into(), to_json(&resumed_at.to_vec()));
    meta.insert("seconds".into(), seconds.to_string());
    meta.insert("obs_dim".into(), run.ac.obs_dim.to_string());
    meta.insert("act_dim".into(), run.ac.act_dim.to_string());
    meta.insert("hidden".into(), to_json(&run.ac.hidden));
    funnel_models::checkpoint::save_many(&[&run.ac.vs, &moments], path, &meta).map_err(|source| {
        RlError::Save {
            path: path.to_path_buf(),
            source,
        }
    })
}

fn load_state(
    path: &Path,
    spec: &funnel_envs::EnvSpec,
    cfg: &funnel_config::rl::PpoConfig,
    want: &BTreeMap<String, String>,
) -> Result<Saved, RlError> {
    let load_err = |source| RlError::Load {
        path: path.to_path_buf(),
        source,
    };
    let bad = |message: String| RlError::Checkpoint {
        path: path.to_path_buf(),
        message,
    };
    let meta = funnel_models::checkpoint::metadata(path).map_err(load_err)?;
    for key in ["config_hash", "seed", "env_config_hash"] {
        if meta.get(key) != want.get(key) {
            return Err(RlError::OtherRun {
                dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
                found: format!("{key} {}", meta.get(key).map(String::as_str).unwrap_or("?")),
                wanted: format!("{key} {}", want[key]),
            });
        }
    }
    let field = |key: &str| {
        meta.get(key)
            .ok_or_else(|| bad(format!("no `{key}` in its metadata")))
    };
    let update: usize = field("update")?
        .parse()
        .map_err(|_| bad("`update` is not a number".into()))?;
    let adam_step: i32 = field("adam_step")?
        .parse()
        .map_err(|_| bad("`adam_step` is not a number".into()))?;
    let seconds: f64 = field("seconds")?.parse().unwrap_or(0.0);
    let obs_norm: ObsNormalizer = json_field(&meta, "obs_norm", path)?;
    let rewards: RewardScaler = json_field(&meta, "rewards", path)?;
    let curve: Vec<UpdateLog> = json_field(&meta, "curve", path)?;
    let resumed_at: Vec<usize> = json_field(&meta, "resumed_at", path)?;
    let mut ac = crate::agent::ActorCritic::shaped(spec.obs_dim, spec.act_dim, &cfg.hidden);
    let shapes: Vec<Vec<i64>> = ac
        .vs
        .trainable_variables()
        .iter()
        .map(|t| t.size())
        .collect();
    let zeros = AdamState {
        step: adam_step,
        m: shapes
            .iter()
            .map(|s| vec![0f32; s.iter().product::<i64>() as usize])
            .collect(),
        v: shapes
            .iter()
            .map(|s| vec![0f32; s.iter().product::<i64>() as usize])
            .collect(),
    };
    let mut moments = adam_store(&zeros, &shapes);
    funnel_models::checkpoint::load(&mut ac.vs, path).map_err(load_err)?;
    funnel_models::checkpoint::load(&mut moments, path).map_err(load_err)?;
    let vars = moments.variables();
    let read =
        |label: &str, i: usize| funnel_models::tensor::to_vec(&vars[&format!("adam_{label}{i}")]);
    let adam = AdamState {
        step: adam_step,
        m: (0..shapes.len()).map(|i| read("m", i)).collect(),
        v: (0..shapes.len()).map(|i| read("v", i)).collect(),
    };
    Ok(Saved {
        ac,
        adam,
        obs_norm,
        rewards,
        update,
        curve,
        resumed_at,
        seconds,
    })
}

/// A metadata value holding JSON, parsed.
fn json_field<T: serde::de::DeserializeOwned>(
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
fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}
