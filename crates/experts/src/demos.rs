//! Demonstrations: collecting them with an expert and the demo file format.
//!
//! A demo file is a safetensors file (readable from Python with `safetensors.numpy`) with
//!
//! | tensor     | dtype | shape               |
//! |------------|-------|---------------------|
//! | `obs`      | F32   | `[n, obs_dim]`      |
//! | `act`      | F32   | `[n, act_dim]`      |
//! | `next_obs` | F32   | `[n, obs_dim]`      |
//! | `done`     | U8    | `[n]` (1 at the last transition of each episode) |
//! | `episode`  | I64   | `[n]` (0-based episode index, non-decreasing)    |
//! | `intended` | F32   | `[n, act_dim]`, optional: the expert's own action where `act` is the executed one (demos collected with action noise) |
//!
//! and string metadata `format`, `env`, `config_hash`, `seed`, `expert`, `code_version`,
//! `episodes`, `obs_dim`, `act_dim`. Only successful episodes are stored.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use funnel_core::seed;
use funnel_envs::rollout::{RolloutError, RolloutOptions, run_episodes};
use funnel_envs::{Actor, EnvSpec, World};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

/// The value of the `format` metadata key of demo files written by this version.
pub const FORMAT: &str = "funnel-demos/1";

/// Provenance of a demo set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DemoMeta {
    pub env: String,
    pub config_hash: String,
    pub seed: u64,
    pub expert: String,
    pub code_version: String,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub episodes: usize,
}

/// A set of demonstration transitions.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSet {
    pub meta: DemoMeta,
    /// `[n, obs_dim]`, row-major.
    pub obs: Vec<f32>,
    /// `[n, act_dim]`, row-major.
    pub act: Vec<f32>,
    /// `[n, obs_dim]`, row-major.
    pub next_obs: Vec<f32>,
    /// `[n]`: true at the last transition of each episode.
    pub done: Vec<bool>,
    /// `[n]`: episode index of each transition.
    pub episode: Vec<i64>,
    /// `[n, act_dim]`: the expert's intended action at each state, when `act` holds the
    /// action executed with noise on it (collected with action noise); `None` otherwise.
    pub intended: Option<Vec<f32>>,
}

/// Why demos could not be collected, written or read.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(
        "demo action noise (`[demos] action_noise` / `--action-noise`) must be a finite std >= 0, got {0}"
    )]
    BadNoise(f64),
    #[error("cannot read demo file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write demo file {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not a valid demo file (truncated or not safetensors): {source}")]
    Corrupt {
        path: PathBuf,
        source: safetensors::SafeTensorError,
    },
    #[error("demo file {path}: tensor `{name}` is missing")]
    MissingTensor { path: PathBuf, name: String },
    #[error("demo file {path}: tensor `{name}` has dtype {got}, expected {expected}")]
    WrongDtype {
        path: PathBuf,
        name: String,
        got: String,
        expected: String,
    },
    #[error("demo file {path}: tensor `{name}` has shape {got:?}, expected {expected}")]
    WrongShape {
        path: PathBuf,
        name: String,
        got: Vec<usize>,
        expected: String,
    },
    #[error("demo file {path}: metadata `{key}`: {message}")]
    Metadata {
        path: PathBuf,
        key: String,
        message: String,
    },
    #[error("demo file {path}: {message}")]
    Inconsistent { path: PathBuf, message: String },
    #[error("demo file {path} was made for env '{found}', not '{expected}'")]
    WrongEnv {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("demo file {path} has {what} dimension {found}, env '{env}' has {expected}")]
    WrongDims {
        path: PathBuf,
        env: String,
        what: &'static str,
        expected: usize,
        found: usize,
    },
    #[error(
        "demo file {path} was made from config {found} of env '{env}', the current config is {expected}"
    )]
    WrongConfig {
        path: PathBuf,
        env: String,
        expected: String,
        found: String,
    },
    #[error(
        "the expert succeeded in only {got} of {tried} episodes; {wanted} successful demos were asked for"
    )]
    TooFewSuccesses {
        wanted: usize,
        got: usize,
        tried: usize,
    },
    #[error(
        "`[demos] labels = \"intended\"` needs demos that keep the expert's intended actions (collected with `action_noise` > 0); these ({expert}) have none"
    )]
    NoIntended { expert: String },
    #[error(transparent)]
    Rollout(#[from] RolloutError),
}

/// Summary of one action dimension over every transition of a demo set.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionDimStats {
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub mean_abs: f64,
    /// Fraction of transitions at a bound of the action box (|a| >= 1 - 1e-6).
    pub at_bound: f64,
}

/// What a demo set holds: episode lengths and per-dimension action statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoStats {
    /// Transitions per episode, in episode order.
    pub lengths: Vec<usize>,
    pub actions: Vec<ActionDimStats>,
}

impl DemoSet {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.done.len()
    }

    pub fn is_empty(&self) -> bool {
        self.done.is_empty()
    }

    /// The actions a policy learns by `labels`: the executed ones, or the expert's intended
    /// ones (an error for demos that do not keep them).
    pub fn labels(&self, labels: funnel_config::DemoLabels) -> Result<&[f32], DemoError> {
        match labels {
            funnel_config::DemoLabels::Executed => Ok(&self.act),
            funnel_config::DemoLabels::Intended => {
                self.intended
                    .as_deref()
                    .ok_or_else(|| DemoError::NoIntended {
                        expert: self.meta.expert.clone(),
                    })
            }
        }
    }

    /// Episode lengths and per-dimension action statistics (`funnel inspect-demos --stats`);
    /// `None` for a set without transitions ([`DemoSet::load`] refuses such files).
    pub fn stats(&self) -> Option<DemoStats> {
        if self.is_empty() {
            return None;
        }
        let mut lengths: Vec<usize> = Vec::new();
        let mut last = None;
        for &e in &self.episode {
            if last != Some(e) {
                lengths.push(0);
                last = Some(e);
            }
            if let Some(n) = lengths.last_mut() {
                *n += 1;
            }
        }
        let d = self.meta.act_dim;
        let n = self.len();
        let actions = (0..d)
            .map(|j| {
                let col = || self.act.iter().skip(j).step_by(d.max(1)).map(|&a| a as f64);
                let count = n as f64;
                let mean = col().sum::<f64>() / count;
                let var = col().map(|a| (a - mean) * (a - mean)).sum::<f64>() / count;
                ActionDimStats {
                    mean,
                    std: var.sqrt(),
                    min: col().fold(f64::INFINITY, f64::min),
                    max: col().fold(f64::NEG_INFINITY, f64::max),
                    mean_abs: col().map(f64::abs).sum::<f64>() / count,
                    at_bound: col().filter(|a| a.abs() >= 1.0 - 1e-6).count() as f64 / count,
                }
            })
            .collect();
        Some(DemoStats { lengths, actions })
    }

    /// Checks that these demos belong to the env described by `spec`.
    pub fn check_env(&self, spec: &EnvSpec, path: &Path) -> Result<(), DemoError> {
        let p = || path.to_path_buf();
        if self.meta.env != spec.id {
            return Err(DemoError::WrongEnv {
                path: p(),
                expected: spec.id.clone(),
                found: self.meta.env.clone(),
            });
        }
        for (what, expected, found) in [
            ("observation", spec.obs_dim, self.meta.obs_dim),
            ("action", spec.act_dim, self.meta.act_dim),
        ] {
            if expected != found {
                return Err(DemoError::WrongDims {
                    path: p(),
                    env: spec.id.clone(),
                    what,
                    expected,
                    found,
                });
            }
        }
        if self.meta.config_hash != spec.config_hash {
            return Err(DemoError::WrongConfig {
                path: p(),
                env: spec.id.clone(),
                expected: spec.config_hash.clone(),
                found: self.meta.config_hash.clone(),
            });
        }
        Ok(())
    }

    /// Writes the demo file atomically (temp file in the same directory, then rename).
    pub fn save(&self, path: &Path) -> Result<(), DemoError> {
        let werr = |source| DemoError::Write {
            path: path.to_path_buf(),
            source,
        };
        let n = self.len();
        let m = &self.meta;
        let f32_bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let obs = f32_bytes(&self.obs);
        let act = f32_bytes(&self.act);
        let next_obs = f32_bytes(&self.next_obs);
        let done: Vec<u8> = self.done.iter().map(|&d| u8::from(d)).collect();
        let episode: Vec<u8> = self.episode.iter().flat_map(|e| e.to_le_bytes()).collect();
        let intended = self.intended.as_deref().map(f32_bytes);
        fn view(
            dtype: Dtype,
            shape: Vec<usize>,
            data: &[u8],
        ) -> Result<TensorView<'_>, std::io::Error> {
            TensorView::new(dtype, shape, data).map_err(|e| std::io::Error::other(e.to_string()))
        }
        let mut tensors = vec![
            (
                "obs",
                view(Dtype::F32, vec![n, m.obs_dim], &obs).map_err(werr)?,
            ),
            (
                "act",
                view(Dtype::F32, vec![n, m.act_dim], &act).map_err(werr)?,
            ),
            (
                "next_obs",
                view(Dtype::F32, vec![n, m.obs_dim], &next_obs).map_err(werr)?,
            ),
            ("done", view(Dtype::U8, vec![n], &done).map_err(werr)?),
            (
                "episode",
                view(Dtype::I64, vec![n], &episode).map_err(werr)?,
            ),
        ];
        if let Some(intended) = &intended {
            tensors.push((
                "intended",
                view(Dtype::F32, vec![n, m.act_dim], intended).map_err(werr)?,
            ));
        }
        let info: HashMap<String, String> = [
            ("format", FORMAT.to_string()),
            ("env", m.env.clone()),
            ("config_hash", m.config_hash.clone()),
            ("seed", m.seed.to_string()),
            ("expert", m.expert.clone()),
            ("code_version", m.code_version.clone()),
            ("obs_dim", m.obs_dim.to_string()),
            ("act_dim", m.act_dim.to_string()),
            ("episodes", m.episodes.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let bytes = safetensors::serialize(tensors, Some(info))
            .map_err(|e| werr(std::io::Error::other(e.to_string())))?;
        funnel_core::fs::write_atomic(path, &bytes).map_err(werr)
    }

    /// Reads and validates a demo file; every problem is reported with what is wrong.
    pub fn load(path: &Path) -> Result<DemoSet, DemoError> {
        let p = || path.to_path_buf();
        let bytes = std::fs::read(path).map_err(|source| DemoError::Read { path: p(), source })?;
        let corrupt =
            |source: safetensors::SafeTensorError| DemoError::Corrupt { path: p(), source };
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(corrupt)?;
        let st = SafeTensors::deserialize(&bytes).map_err(corrupt)?;
        let info = header.metadata().clone().unwrap_or_default();
        let get = |key: &str| {
            info.get(key).cloned().ok_or_else(|| DemoError::Metadata {
                path: p(),
                key: key.into(),
                message: "missing".into(),
            })
        };
        let num = |key: &str| -> Result<u64, DemoError> {
            let v = get(key)?;
            v.parse::<u64>().map_err(|_| DemoError::Metadata {
                path: p(),
                key: key.into(),
                message: format!("'{v}' is not a non-negative integer"),
            })
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(DemoError::Metadata {
                path: p(),
                key: "format".into(),
                message: format!("'{format}' is not supported (expected '{FORMAT}')"),
            });
        }
        let meta = DemoMeta {
            env: get("env")?,
            config_hash: get("config_hash")?,
            seed: num("seed")?,
            expert: get("expert")?,
            code_version: get("code_version")?,
            obs_dim: num("obs_dim")? as usize,
            act_dim: num("act_dim")? as usize,
            episodes: num("episodes")? as usize,
        };
        let tensor = |name: &str,
                      dtype: Dtype,
                      width: Option<usize>|
         -> Result<(Vec<usize>, Vec<u8>), DemoError> {
            let t = st.tensor(name).map_err(|_| DemoError::MissingTensor {
                path: p(),
                name: name.into(),
            })?;
            if t.dtype() != dtype {
                return Err(DemoError::WrongDtype {
                    path: p(),
                    name: name.into(),
                    got: format!("{:?}", t.dtype()),
                    expected: format!("{dtype:?}"),
                });
            }
            let shape = t.shape().to_vec();
            let ok = match width {
                Some(w) => shape.len() == 2 && shape[1] == w,
                None => shape.len() == 1,
            };
            if !ok {
                let expected = match width {
                    Some(w) => format!("[n, {w}]"),
                    None => "[n]".into(),
                };
                return Err(DemoError::WrongShape {
                    path: p(),
                    name: name.into(),
                    got: shape,
                    expected,
                });
            }
            Ok((shape, t.data().to_vec()))
        };
        let f32s = |b: &[u8]| {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect::<Vec<f32>>()
        };
        let (obs_shape, obs) = tensor("obs", Dtype::F32, Some(meta.obs_dim))?;
        let n = obs_shape[0];
        let (act_shape, act) = tensor("act", Dtype::F32, Some(meta.act_dim))?;
        let (next_shape, next_obs) = tensor("next_obs", Dtype::F32, Some(meta.obs_dim))?;
        let (done_shape, done) = tensor("done", Dtype::U8, None)?;
        let (ep_shape, episode) = tensor("episode", Dtype::I64, None)?;
        let intended = if st.names().contains(&"intended") {
            Some(tensor("intended", Dtype::F32, Some(meta.act_dim))?)
        } else {
            None
        };
        let intended_shape = intended.as_ref().map(|(shape, _)| shape.clone());
        for (name, shape) in [
            ("act", Some(&act_shape)),
            ("next_obs", Some(&next_shape)),
            ("done", Some(&done_shape)),
            ("episode", Some(&ep_shape)),
            ("intended", intended_shape.as_ref()),
        ] {
            let Some(shape) = shape else { continue };
            if shape[0] != n {
                return Err(DemoError::WrongShape {
                    path: p(),
                    name: name.into(),
                    got: shape.clone(),
                    expected: format!("{n} rows like `obs`"),
                });
            }
        }
        let episode: Vec<i64> = episode
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect();
        let done: Vec<bool> = done.iter().map(|&d| d != 0).collect();
        let set = DemoSet {
            meta,
            obs: f32s(&obs),
            act: f32s(&act),
            next_obs: f32s(&next_obs),
            done,
            episode,
            intended: intended.map(|(_, bytes)| f32s(&bytes)),
        };
        set.check_consistent(path)?;
        Ok(set)
    }

    fn check_consistent(&self, path: &Path) -> Result<(), DemoError> {
        let bad = |message: String| DemoError::Inconsistent {
            path: path.to_path_buf(),
            message,
        };
        if self.is_empty() {
            return Err(bad("it holds no transitions".into()));
        }
        if let Some(i) = self
            .obs
            .iter()
            .chain(&self.act)
            .chain(&self.next_obs)
            .chain(self.intended.iter().flatten())
            .position(|x| !x.is_finite())
        {
            return Err(bad(format!(
                "non-finite value at flat index {i} of obs/act/next_obs/intended"
            )));
        }
        let mut expected = 0i64;
        for (i, (&e, &d)) in self.episode.iter().zip(&self.done).enumerate() {
            if e != expected {
                return Err(bad(format!(
                    "transition {i} has episode {e}, expected {expected}"
                )));
            }
            if d {
                expected += 1;
            }
        }
        if self.done.last() != Some(&true) {
            return Err(bad("the last transition does not end an episode".into()));
        }
        if expected as usize != self.meta.episodes {
            return Err(bad(format!(
                "metadata says {} episodes, the data holds {expected}",
                self.meta.episodes
            )));
        }
        Ok(())
    }
}

/// Gaussian noise on an actor's actions (clipped to [-1, 1]): demos from a deterministic start
/// and a deterministic expert would all be the same episode. Drawn from `derive(seed,
/// "demo-noise")` in call order, so the same seed and episode count give the same demos (a
/// smaller set is not a prefix of a larger one: the stream runs over whole batches).
/// With `std` 0 it acts as its inner actor. It keeps the inner actor's own actions (the
/// intended ones) per episode.
struct NoisyActor<'a> {
    inner: &'a mut dyn Actor,
    std: f64,
    rng: seed::Rng,
    intended: funnel_envs::EpisodeActions,
}

impl Actor for NoisyActor<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn episodes(&mut self, rows: &funnel_envs::EpisodeRows<'_>) {
        self.intended.episodes(rows);
        self.inner.episodes(rows);
    }

    fn act(
        &mut self,
        obs: &funnel_envs::Batch,
    ) -> Result<funnel_envs::Batch, funnel_envs::ActError> {
        let mut out = self.inner.act(obs)?;
        if self.std == 0.0 {
            return Ok(out);
        }
        if !self.intended.is_idle() {
            self.intended.record(&out)?;
        }
        let normal = rand_distr::Normal::new(0.0, self.std)
            .map_err(|e| format!("action noise std {}: {e}", self.std))?;
        for a in &mut out.data {
            let n: f64 = rand_distr::Distribution::sample(&normal, &mut self.rng);
            *a = (f64::from(*a) + n).clamp(-1.0, 1.0) as f32;
        }
        Ok(out)
    }
}

/// How demos are collected, beyond the expert, the count and the seed.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CollectOptions {
    /// `> 0` adds N(0, action_noise^2) to every action the expert takes (the demo records the
    /// action taken).
    pub action_noise: f64,
    /// End each episode at its first successful step (on Fetch, whose success is judged at
    /// the last step, a demo otherwise goes on holding the block at the goal).
    pub stop_at_success: bool,
}

/// Runs `expert` from S_0 until `episodes` successful episodes are collected (at most
/// `10 * episodes` attempts) and returns them. Start `i` is drawn from the seed
/// `derive_indexed(seed, "demo-start", i)`, so the same seed gives the same demos. The demo's
/// `expert` metadata names the options (noise, stopping at success) beside the expert.
pub fn collect(
    world: &dyn World,
    expert: &mut dyn Actor,
    episodes: usize,
    seed: u64,
    opts: CollectOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<DemoSet, DemoError> {
    let action_noise = opts.action_noise;
    if !(action_noise.is_finite() && action_noise >= 0.0) {
        return Err(DemoError::BadNoise(action_noise));
    }
    let spec = world.spec().clone();
    let mut expert_name = if action_noise > 0.0 {
        format!("{} + N(0, {action_noise}^2) action noise", expert.name())
    } else {
        expert.name().to_string()
    };
    if opts.stop_at_success {
        expert_name.push_str(", stopped at the first success");
    }
    let mut noisy = NoisyActor {
        inner: expert,
        std: action_noise,
        rng: seed::rng(seed::derive(seed, "demo-noise")),
        intended: funnel_envs::EpisodeActions::default(),
    };
    let max_attempts = episodes.saturating_mul(10).max(1);
    let mut set = DemoSet {
        meta: DemoMeta {
            env: spec.id.clone(),
            config_hash: spec.config_hash.clone(),
            seed,
            expert: expert_name,
            code_version: funnel_core::code_version().to_string(),
            obs_dim: spec.obs_dim,
            act_dim: spec.act_dim,
            episodes: 0,
        },
        obs: Vec::new(),
        act: Vec::new(),
        next_obs: Vec::new(),
        done: Vec::new(),
        episode: Vec::new(),
        intended: None,
    };
    let mut tried = 0;
    while set.meta.episodes < episodes && tried < max_attempts {
        let batch = (episodes - set.meta.episodes).min(max_attempts - tried);
        let starts: Vec<_> = (tried..tried + batch)
            .map(|i| {
                world.sample_train_start(&mut seed::rng(seed::derive_indexed(
                    seed,
                    "demo-start",
                    i as u64,
                )))
            })
            .collect();
        tried += batch;
        let results = run_episodes(
            world,
            &mut noisy,
            &starts,
            RolloutOptions {
                record: true,
                stop_at_success: opts.stop_at_success,
                ..Default::default()
            },
            &|_| {},
        )?;
        for (e, r) in results.into_iter().enumerate() {
            let intended = noisy.intended.take(e);
            let Some(trace) = r.trace.filter(|_| r.success && r.steps > 0) else {
                continue;
            };
            if action_noise > 0.0 {
                // the expert's own action at every state it visited: the label a
                // DART-style policy learns
                set.intended
                    .get_or_insert_with(Vec::new)
                    .extend_from_slice(&intended);
            }
            let idx = set.meta.episodes as i64;
            set.obs.extend_from_slice(&trace.obs);
            set.act.extend_from_slice(&trace.act);
            set.next_obs.extend_from_slice(&trace.next_obs);
            set.episode.extend(std::iter::repeat_n(idx, r.steps));
            set.done.extend((0..r.steps).map(|i| i + 1 == r.steps));
            set.meta.episodes += 1;
            progress(1);
        }
    }
    if set.meta.episodes < episodes {
        return Err(DemoError::TooFewSuccesses {
            wanted: episodes,
            got: set.meta.episodes,
            tried,
        });
    }
    Ok(set)
}
