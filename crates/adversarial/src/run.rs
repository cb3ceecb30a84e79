//! One adversarial run into a directory: the demos (collected once into `demos/`), training
//! (resumed from `state.safetensors` when the same config and seed left one), the trained
//! policy (`policy.safetensors`, a PPO policy any env of the same shape can run), the curve
//! (`curve.csv`) and `train_log.json` with the deterministic policy's return on every sampled
//! env.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use funnel_config::adversarial::{AdversarialConfig, AdversarialMethod};
use funnel_core::seed;
use funnel_envs::World;
use funnel_experts::demos::{self, CollectOptions, DemoSet};
use funnel_rl::run::{EvalSummary, Progress, UpdateLog};
use serde::{Deserialize, Serialize};

use crate::AdversarialError;
use crate::train::{Adversarial, Demos};

pub const POLICY_FILE: &str = funnel_rl::run::POLICY_FILE;
pub const STATE_FILE: &str = "state.safetensors";
pub const CURVE_FILE: &str = "curve.csv";
pub const LOG_FILE: &str = "train_log.json";
pub const DEMOS_DIR: &str = "demos";

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: AdversarialConfig,
    pub seed: u64,
    pub out: PathBuf,
    /// Write the resume state every this many updates,
    pub checkpoint_every: usize,
    /// and also at the first update this long after the last write (`None`: by count only).
    pub checkpoint_seconds: Option<std::time::Duration>,
    /// Where `<env>` experts are found when the config names none.
    pub experts_dir: PathBuf,
}

/// `train_log.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainLog {
    pub method: String,
    pub envs: Vec<String>,
    pub seed: u64,
    pub config: String,
    pub config_hash: String,
    pub code_version: String,
    pub steps: u64,
    pub updates: usize,
    pub seconds: f64,
    pub steps_per_second: f64,
    pub resumed_at_updates: Vec<usize>,
    /// The deterministic policy on each sampled env (the env's own return), in `envs` order.
    pub eval: Vec<EvalSummary>,
    pub curve: Vec<UpdateLog>,
}

/// How the run went.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub log: TrainLog,
    pub already_done: bool,
    pub resumed_from: usize,
}

/// The demos of sampled env `i` of the run: read from `out/demos/<env>.safetensors` when an
/// earlier call of this run collected them, else collected from the env's expert (its mean
/// action, `demos.episodes` successful episodes from S_0, seeded by `derive(seed, "demos", i)`)
/// and written there.
pub fn demos_for(
    world: &Arc<dyn World>,
    i: usize,
    opts: &RunOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<DemoSet, AdversarialError> {
    let cfg = &opts.config;
    let env = cfg.envs[i].clone();
    let path = opts.out.join(DEMOS_DIR).join(format!("{env}.safetensors"));
    let demo_seed = seed::derive_indexed(opts.seed, "demos", i as u64);
    let err = |source| AdversarialError::Demos {
        env: env.clone(),
        source: Box::new(source),
    };
    if path.is_file() {
        let set = DemoSet::load(&path).map_err(err)?;
        set.check_env(world.spec(), &path).map_err(err)?;
        if set.meta.seed == demo_seed && set.meta.episodes == cfg.demos.episodes {
            return Ok(set);
        }
    }
    let expert_path = match cfg.demos.experts.get(i) {
        Some(p) => PathBuf::from(p),
        None => opts.experts_dir.join(&env),
    };
    let name = expert_path.to_string_lossy().into_owned();
    let name = if funnel_experts::rl::RlExpert::is_path(&name) {
        name
    } else {
        format!("./{name}")
    };
    let mut expert =
        funnel_experts::make_expert(world, &name).map_err(|source| AdversarialError::Expert {
            env: env.clone(),
            expert: expert_path.clone(),
            source: Box::new(source),
        })?;
    let set = demos::collect(
        world.as_ref(),
        expert.as_mut(),
        cfg.demos.episodes,
        demo_seed,
        CollectOptions::default(),
        progress,
    )
    .map_err(err)?;
    if set.meta.episodes < cfg.demos.episodes {
        return Err(AdversarialError::Config(format!(
            "the expert {} succeeded in {} of {} episodes on '{env}' within the attempts allowed",
            expert_path.display(),
            set.meta.episodes,
            cfg.demos.episodes
        )));
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| AdversarialError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    set.save(&path).map_err(err)?;
    Ok(set)
}

/// Trains `opts.config` in `worlds` (its sampled envs, in order) into `opts.out`; `on_update`
/// is told every update (`Break` stops the run there, its state saved, to be resumed by the
/// same call).
pub fn train(
    worlds: Vec<Arc<dyn World>>,
    opts: &RunOptions,
    on_update: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<RunOutcome, AdversarialError> {
    let cfg = &opts.config;
    if worlds.len() != cfg.envs.len()
        || worlds.iter().zip(&cfg.envs).any(|(w, e)| &w.spec().id != e)
    {
        return Err(AdversarialError::Config(
            "the worlds are not the config's envs, in order".into(),
        ));
    }
    // one policy acts in every env: refuse envs of other shapes before collecting any demos
    funnel_rl::vec_env::VecEnv::mixed(worlds.clone(), 0, opts.seed, "shape")
        .map_err(|e| AdversarialError::Config(e.to_string()))?;
    std::fs::create_dir_all(&opts.out).map_err(|source| AdversarialError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let mut meta = BTreeMap::new();
    meta.insert("algorithm".to_string(), "ppo".to_string());
    meta.insert("method".into(), cfg.method.to_string());
    meta.insert("env".into(), cfg.envs[0].clone());
    meta.insert(
        "env_config_hash".into(),
        worlds[0].spec().config_hash.clone(),
    );
    meta.insert(
        "envs".into(),
        serde_json::to_string(&cfg.envs).unwrap_or_default(),
    );
    meta.insert("seed".into(), opts.seed.to_string());
    meta.insert("config".into(), cfg.to_toml());
    meta.insert("config_hash".into(), cfg.hash());
    meta.insert(
        "code_version".into(),
        funnel_core::code_version().to_string(),
    );
    let log_path = opts.out.join(LOG_FILE);
    if log_path.is_file() {
        let text = std::fs::read_to_string(&log_path).map_err(|source| AdversarialError::Io {
            path: log_path.clone(),
            source,
        })?;
        let log: TrainLog = serde_json::from_str(&text)
            .map_err(|e| AdversarialError::State(format!("{}: {e}", log_path.display())))?;
        if log.config_hash != meta["config_hash"] || log.seed != opts.seed {
            return Err(other_run(&opts.out, &log.config_hash, log.seed, &meta));
        }
        return Ok(RunOutcome {
            log,
            already_done: true,
            resumed_from: 0,
        });
    }
    let demo_sets: Vec<Demos> = worlds
        .iter()
        .enumerate()
        .map(|(i, w)| {
            demos_for(w, i, opts, &|_| {}).map(|s| Demos {
                rows: s.len(),
                obs: s.obs,
                act: s.act,
            })
        })
        .collect::<Result<_, _>>()?;
    if cfg.method == AdversarialMethod::BcPooled {
        return train_bc(&worlds, &demo_sets, opts, &meta, on_update);
    }
    let state_path = opts.out.join(STATE_FILE);
    let ckpt_err = |source| AdversarialError::Checkpoint {
        path: state_path.clone(),
        source,
    };
    let (mut run, mut curve, resumed_at, seconds_before) = if state_path.is_file() {
        let named = funnel_models::checkpoint::load_named(&state_path).map_err(ckpt_err)?;
        let saved = &named.metadata;
        let found_hash = saved.get("config_hash").cloned().unwrap_or_default();
        let found_seed = saved.get("seed").and_then(|s| s.parse().ok());
        if found_hash != meta["config_hash"] || found_seed != Some(opts.seed) {
            return Err(other_run(
                &opts.out,
                &found_hash,
                found_seed.unwrap_or(u64::MAX),
                &meta,
            ));
        }
        let bad = |m: &str| AdversarialError::State(format!("{}: {m}", state_path.display()));
        let update: usize = saved
            .get("update")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("no `update`"))?;
        let curve: Vec<UpdateLog> = saved
            .get("curve")
            .and_then(|s| serde_json::from_str(s).ok())
            .ok_or_else(|| bad("no `curve`"))?;
        let mut resumed_at: Vec<usize> = saved
            .get("resumed_at")
            .and_then(|s| serde_json::from_str(s).ok())
            .unwrap_or_default();
        resumed_at.push(update);
        let seconds = saved
            .get("seconds")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0.0);
        let run = Adversarial::restore(
            worlds.clone(),
            demo_sets,
            cfg,
            opts.seed,
            update,
            &named.tensors,
            saved,
        )?;
        tracing::info!(update, path = %state_path.display(), "resuming");
        (run, curve, resumed_at, seconds)
    } else {
        let run = Adversarial::new(worlds.clone(), demo_sets, cfg, opts.seed)?;
        (run, Vec::new(), Vec::new(), 0.0)
    };
    let resumed_from = run.ppo.update;
    let steps_before = run.ppo.steps;
    let num_updates = run.num_updates();
    let total_steps = cfg.steps_per_env * cfg.envs.len() as u64;
    let t0 = Instant::now();
    let mut last_save = Instant::now();
    while !run.finished() {
        let log = run.train_update();
        curve.push(log.clone());
        let flow = on_update(&Progress {
            log: &log,
            num_updates,
            total_steps,
        });
        let done = run.finished();
        let stop = flow.is_break() && !done;
        let due = run.ppo.update.is_multiple_of(opts.checkpoint_every.max(1))
            || opts
                .checkpoint_seconds
                .is_some_and(|every| last_save.elapsed() >= every);
        if stop || (due && !done) {
            last_save = Instant::now();
            let (tensors, mut m) = run.state();
            m.extend(meta.clone());
            m.insert("update".into(), run.ppo.update.to_string());
            m.insert(
                "curve".into(),
                serde_json::to_string(&curve).unwrap_or_default(),
            );
            m.insert(
                "resumed_at".into(),
                serde_json::to_string(&resumed_at).unwrap_or_default(),
            );
            m.insert(
                "seconds".into(),
                (seconds_before + t0.elapsed().as_secs_f64()).to_string(),
            );
            funnel_models::checkpoint::save_named(&tensors, &state_path, &m).map_err(ckpt_err)?;
            funnel_rl::run::write_curve(&curve, &opts.out.join(CURVE_FILE))?;
        }
        if stop {
            return Err(AdversarialError::Rl(funnel_rl::RlError::Stopped {
                update: run.ppo.update,
                dir: opts.out.clone(),
            }));
        }
    }
    let seconds = seconds_before + t0.elapsed().as_secs_f64();
    let policy_path = opts.out.join(POLICY_FILE);
    funnel_rl::policy::save_gaussian(&run.ppo.ac, &run.ppo.obs_norm, &meta, &policy_path)?;
    funnel_rl::run::write_curve(&curve, &opts.out.join(CURVE_FILE))?;
    finish(
        &worlds,
        opts,
        &policy_path,
        run.ppo.steps,
        seconds,
        run.ppo.steps - steps_before,
        resumed_at,
        curve,
    )
    .map(|mut outcome| {
        outcome.log.updates = run.ppo.update;
        outcome.resumed_from = resumed_from;
        outcome
    })
}

/// Evaluates the saved policy on every sampled env and writes `train_log.json` (the resume
/// state, if any, removed): the end of every run.
#[allow(clippy::too_many_arguments)]
fn finish(
    worlds: &[Arc<dyn World>],
    opts: &RunOptions,
    policy_path: &Path,
    steps: u64,
    seconds: f64,
    steps_now: u64,
    resumed_at: Vec<usize>,
    curve: Vec<UpdateLog>,
) -> Result<RunOutcome, AdversarialError> {
    let cfg = &opts.config;
    let mut eval = Vec::with_capacity(worlds.len());
    for w in worlds {
        let mut policy = funnel_rl::policy::load(policy_path)?;
        eval.push(funnel_rl::run::evaluate(
            w.as_ref(),
            &mut policy,
            cfg.eval.episodes,
            opts.seed,
        )?);
    }
    let log = TrainLog {
        method: cfg.method.to_string(),
        envs: cfg.envs.clone(),
        seed: opts.seed,
        config: cfg.to_toml(),
        config_hash: cfg.hash(),
        code_version: funnel_core::code_version().to_string(),
        steps,
        updates: curve.len(),
        seconds,
        steps_per_second: steps_now as f64 / seconds.max(1e-9),
        resumed_at_updates: resumed_at,
        eval,
        curve,
    };
    let log_path = opts.out.join(LOG_FILE);
    let text = serde_json::to_string_pretty(&log).unwrap_or_default();
    funnel_core::fs::write_atomic(&log_path, text.as_bytes()).map_err(|source| {
        AdversarialError::Io {
            path: log_path.clone(),
            source,
        }
    })?;
    let state_path = opts.out.join(STATE_FILE);
    if state_path.is_file() {
        std::fs::remove_file(&state_path).map_err(|source| AdversarialError::Io {
            path: state_path.clone(),
            source,
        })?;
    }
    Ok(RunOutcome {
        log,
        already_done: false,
        resumed_from: 0,
    })
}

fn other_run(
    dir: &Path,
    hash: &str,
    seed: u64,
    meta: &BTreeMap<String, String>,
) -> AdversarialError {
    AdversarialError::Rl(funnel_rl::RlError::OtherRun {
        dir: dir.to_path_buf(),
        found: format!("config {hash} seed {seed}"),
        wanted: format!("config {} seed {}", meta["config_hash"], meta["seed"]),
    })
}

/// `bc-pooled`: fits the policy to the pooled demos (one curve line per epoch, its mean loss
/// as `bc_loss`), then saves and evaluates it as [`train`] does.
fn train_bc(
    worlds: &[Arc<dyn World>],
    demos: &[Demos],
    opts: &RunOptions,
    meta: &BTreeMap<String, String>,
    on_update: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<RunOutcome, AdversarialError> {
    let cfg = &opts.config;
    let spec = worlds[0].spec();
    let t0 = Instant::now();
    let epochs = cfg.bc.clone().unwrap_or_default().epochs;
    let mut curve = Vec::with_capacity(epochs);
    let mut last = Instant::now();
    let fitted = crate::bc_pooled::fit(
        demos,
        spec.obs_dim,
        spec.act_dim,
        cfg,
        opts.seed,
        &mut |epoch, loss| {
            let line = UpdateLog {
                update: epoch,
                steps: 0,
                episodes: 0,
                return_mean: None,
                return_min: None,
                return_max: None,
                length_mean: None,
                seconds: last.elapsed().as_secs_f64(),
                rollout_seconds: 0.0,
                stats: BTreeMap::from([("bc_loss".to_string(), loss)]),
            };
            last = Instant::now();
            // a fit is short and not resumable: a stop request is not honoured mid-fit
            let _ = on_update(&Progress {
                log: &line,
                num_updates: epochs,
                total_steps: 0,
            });
            curve.push(line);
        },
    );
    let policy_path = opts.out.join(POLICY_FILE);
    funnel_rl::policy::save_gaussian(&fitted.ac, &fitted.obs_norm, meta, &policy_path)?;
    funnel_rl::run::write_curve(&curve, &opts.out.join(CURVE_FILE))?;
    finish(
        worlds,
        opts,
        &policy_path,
        0,
        t0.elapsed().as_secs_f64(),
        0,
        Vec::new(),
        curve,
    )
}
