//! The adversarial learner: one PPO policy acting in every sampled env at once, its rewards
//! from the method's discriminators, trained on each rollout before it rewards it.
//!
//! ```text
//! per update k (PPO's rollout: num_steps steps of num_envs envs of each sampled env):
//!   1. every discriminator network: E passes (E = warmup_epochs for k <= warmup_updates,
//!      else epochs) over minibatches of batch_size rollout rows of its envs and as many
//!      demo rows of its experts (states normalised by the policy's normaliser), each head
//!      one Adam step per minibatch (the penalised cross-entropy of `discriminator`)
//!   2. every head that rewards env i: r = -ln(1 - sigmoid(D) + 1e-8) on env i's rows, divided
//!      by the running std of its discounted return (one statistic per head and env, the
//!      return restarting after every episode end); the method combines them (min, ...)
//!   3. PPO's GAE and epochs on these rewards (a truncated episode's last reward gets
//!      gamma * V of the observation it ended in)
//!   the observation normaliser learns during the first warmup_updates updates, then is frozen
//! ```
//! Every random draw (starts, actions, minibatches, interpolation weights, initialisation)
//! comes from the run seed, so the same seed and config give the same numbers.

use std::collections::BTreeMap;
use std::sync::Arc;

use funnel_config::adversarial::AdversarialConfig;
use funnel_core::seed;
use funnel_envs::World;
use funnel_models::adam::AdamState;
use funnel_models::tensor;
use funnel_rl::agent::ActorCritic;
use funnel_rl::normalize::{ObsNormalizer, RunningMeanStd};
use funnel_rl::ppo::{Ppo, Rollout};
use funnel_rl::run::UpdateLog;
use funnel_rl::vec_env::VecEnv;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::AdversarialError;
use crate::discriminator::{Discriminator, Group};
use crate::scheme::{Net, Scheme, scheme};

/// One expert's demonstrations: raw observations and actions, row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Demos {
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub rows: usize,
}

/// The running std of one reward stream's discounted return (per env slot), by which its
/// rewards are divided; the mean is not subtracted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReturnScale {
    pub stats: RunningMeanStd,
    pub returns: Vec<f64>,
}

impl ReturnScale {
    pub fn new(slots: usize) -> Self {
        Self {
            stats: RunningMeanStd::new(1),
            returns: vec![0.0; slots],
        }
    }

    /// The scaled reward of slot `slot`'s step; `done`: the step ended its episode.
    pub fn scale(&mut self, slot: usize, reward: f64, done: bool, gamma: f64) -> f32 {
        let g = &mut self.returns[slot];
        *g = *g * gamma + reward;
        self.stats.update_scalar(*g);
        if done {
            *g = 0.0;
        }
        (reward / (self.stats.var[0] + 1e-8).sqrt()) as f32
    }
}

/// A run of one adversarial method.
pub struct Adversarial {
    pub cfg: AdversarialConfig,
    pub seed: u64,
    pub ppo: Ppo,
    scheme: Box<dyn Scheme>,
    layout: Vec<Net>,
    pub nets: Vec<Discriminator>,
    demos: Vec<Demos>,
    /// Keyed `net.head.env`.
    scales: BTreeMap<String, ReturnScale>,
}

impl Adversarial {
    /// A fresh run in `worlds` (the sampled envs, in the config's order) with each world's
    /// demos.
    pub fn new(
        worlds: Vec<Arc<dyn World>>,
        demos: Vec<Demos>,
        cfg: &AdversarialConfig,
        seed: u64,
    ) -> Result<Self, AdversarialError> {
        let (od, ad) = shape(&worlds)?;
        let ac = ActorCritic::new(
            od,
            ad,
            &cfg.ppo.hidden,
            &mut seed::rng(seed::derive(seed, "ppo-init")),
        );
        Self::assemble(worlds, demos, cfg, seed, ac, 0)
    }

    fn assemble(
        worlds: Vec<Arc<dyn World>>,
        demos: Vec<Demos>,
        cfg: &AdversarialConfig,
        seed: u64,
        ac: ActorCritic,
        update: usize,
    ) -> Result<Self, AdversarialError> {
        let n = worlds.len();
        if demos.len() != n {
            return Err(AdversarialError::Config(format!(
                "{} demo sets for {n} envs",
                demos.len()
            )));
        }
        let (od, ad) = shape(&worlds)?;
        for (i, d) in demos.iter().enumerate() {
            if d.rows == 0 || d.obs.len() != d.rows * od || d.act.len() != d.rows * ad {
                return Err(AdversarialError::Config(format!(
                    "the demos of '{}' are empty or not of its shape",
                    cfg.envs[i]
                )));
            }
        }
        let label = if update == 0 {
            "starts".to_string()
        } else {
            format!("starts-after-{update}")
        };
        let envs = VecEnv::mixed(worlds, cfg.ppo.num_envs, seed, &label)
            .map_err(|e| AdversarialError::Config(e.to_string()))?;
        let total = cfg.steps_per_env * n as u64;
        let ppo = Ppo::on_envs(envs, &cfg.ppo, total, seed, ac, update);
        let scheme = scheme(cfg.method).ok_or_else(|| {
            AdversarialError::Config(format!("'{}' trains no discriminators", cfg.method))
        })?;
        let layout = scheme.nets(n);
        let d = &cfg.discriminator;
        let nets = layout
            .iter()
            .enumerate()
            .map(|(i, net)| {
                Discriminator::new(
                    od + ad,
                    &d.hidden,
                    net.heads.len(),
                    d.learning_rate,
                    &mut seed::rng(seed::derive_indexed(seed, "disc-init", i as u64)),
                )
            })
            .collect();
        Ok(Self {
            cfg: cfg.clone(),
            seed,
            ppo,
            scheme,
            layout,
            nets,
            demos,
            scales: BTreeMap::new(),
        })
    }

    pub fn num_updates(&self) -> usize {
        self.ppo.num_updates()
    }

    pub fn finished(&self) -> bool {
        self.ppo.finished()
    }

    /// The next update: discriminators, rewards, PPO.
    pub fn train_update(&mut self) -> UpdateLog {
        let Self {
            cfg,
            seed,
            ppo,
            scheme,
            layout,
            nets,
            demos,
            scales,
        } = self;
        let parts = Parts {
            cfg,
            seed: *seed,
            scheme: scheme.as_ref(),
            layout,
            demos,
        };
        let log =
            ppo.train_update_rewarded(&mut |r, norm, k| parts.reward(nets, scales, r, norm, k));
        if ppo.update >= cfg.discriminator.warmup_updates {
            ppo.obs_norm.frozen = true;
        }
        log
    }

    /// Every tensor of the run's state (the actor-critic, the optimisers' moments, the
    /// discriminators) by name, and the metadata that goes with them.
    pub fn state(&self) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>) {
        let mut tensors = BTreeMap::new();
        let mut meta = BTreeMap::new();
        for (name, t) in self.ppo.ac.vs.variables() {
            tensors.insert(name, t.detach().copy());
        }
        put_adam("ppo_adam", &self.ppo.opt.state(), &mut tensors, &mut meta);
        for (i, net) in self.nets.iter().enumerate() {
            for (name, t) in net.vs.variables() {
                tensors.insert(format!("disc{i}.{name}"), t.detach().copy());
            }
            for (h, s) in net.opt_states().iter().enumerate() {
                put_adam(&format!("disc{i}_adam{h}"), s, &mut tensors, &mut meta);
            }
        }
        meta.insert("obs_norm".into(), json(&self.ppo.obs_norm));
        meta.insert("scales".into(), json(&self.scales));
        (tensors, meta)
    }

    /// The run as [`Adversarial::state`] left it after `update` updates.
    pub fn restore(
        worlds: Vec<Arc<dyn World>>,
        demos: Vec<Demos>,
        cfg: &AdversarialConfig,
        seed: u64,
        update: usize,
        tensors: &BTreeMap<String, Tensor>,
        meta: &BTreeMap<String, String>,
    ) -> Result<Self, AdversarialError> {
        let (od, ad) = shape(&worlds)?;
        let bad = |m: String| AdversarialError::State(m);
        let ac = ActorCritic::shaped(od, ad, &cfg.ppo.hidden);
        copy_into(&ac.vs, "", tensors).map_err(bad)?;
        let mut run = Self::assemble(worlds, demos, cfg, seed, ac, update)?;
        let adam =
            take_adam("ppo_adam", run.ppo.opt.state().m.len(), tensors, meta).map_err(bad)?;
        run.ppo
            .opt
            .restore(adam)
            .map_err(|e| bad(format!("ppo_adam: {e}")))?;
        for (i, net) in run.nets.iter_mut().enumerate() {
            copy_into(&net.vs, &format!("disc{i}."), tensors).map_err(bad)?;
            let states = (0..net.heads())
                .map(|h| {
                    take_adam(
                        &format!("disc{i}_adam{h}"),
                        net.opt_shapes(h).len(),
                        tensors,
                        meta,
                    )
                })
                .collect::<Result<Vec<_>, _>>()
                .map_err(bad)?;
            net.restore_opts(states)
                .map_err(|e| bad(format!("disc{i}: {e}")))?;
        }
        let field = |key: &str| {
            meta.get(key)
                .ok_or_else(|| bad(format!("no `{key}` in its metadata")))
        };
        run.ppo.obs_norm = serde_json::from_str::<ObsNormalizer>(field("obs_norm")?)
            .map_err(|e| bad(format!("`obs_norm`: {e}")))?;
        run.scales =
            serde_json::from_str(field("scales")?).map_err(|e| bad(format!("`scales`: {e}")))?;
        Ok(run)
    }
}

/// The observation and action widths of the worlds (one shape for all).
fn shape(worlds: &[Arc<dyn World>]) -> Result<(usize, usize), AdversarialError> {
    let first = worlds
        .first()
        .ok_or_else(|| AdversarialError::Config("no envs".into()))?;
    let s = first.spec();
    Ok((s.obs_dim, s.act_dim))
}

/// What the reward of a rollout needs besides the networks and their statistics.
struct Parts<'a> {
    cfg: &'a AdversarialConfig,
    seed: u64,
    scheme: &'a dyn Scheme,
    layout: &'a [Net],
    demos: &'a [Demos],
}

impl Parts<'_> {
    /// Trains the discriminators on rollout `r` (update `k`) and returns its rewards.
    fn reward(
        &self,
        nets: &mut [Discriminator],
        scales: &mut BTreeMap<String, ReturnScale>,
        r: &Rollout,
        norm: &ObsNormalizer,
        k: usize,
    ) -> (Vec<f32>, BTreeMap<String, f64>) {
        let n = self.demos.len();
        let (od, ad) = (r.obs_dim, r.act_dim);
        let width = od + ad;
        // each sampled env's rows of the rollout, in row (time) order
        let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); n];
        for row in 0..r.rows {
            rows_of[r.world[row % r.envs]].push(row);
        }
        let policy: Vec<Tensor> = rows_of
            .iter()
            .map(|rows| {
                let mut x = Vec::with_capacity(rows.len() * width);
                for &row in rows {
                    x.extend_from_slice(&r.obs[row * od..(row + 1) * od]);
                    x.extend_from_slice(&r.actions[row * ad..(row + 1) * ad]);
                }
                tensor::matrix(&x, rows.len(), width)
            })
            .collect();
        let expert: Vec<Tensor> = self
            .demos
            .iter()
            .map(|d| {
                let mut obs = d.obs.clone();
                norm.apply(&mut obs);
                let mut x = Vec::with_capacity(d.rows * width);
                for i in 0..d.rows {
                    x.extend_from_slice(&obs[i * od..(i + 1) * od]);
                    x.extend_from_slice(&d.act[i * ad..(i + 1) * ad]);
                }
                tensor::matrix(&x, d.rows, width)
            })
            .collect();
        let dc = &self.cfg.discriminator;
        let epochs = if k <= dc.warmup_updates {
            dc.warmup_epochs
        } else {
            dc.epochs
        };
        let (mut loss, mut penalty, mut d_e, mut d_p, mut steps) = (0.0, 0.0, 0.0, 0.0, 0usize);
        let update_seed = seed::derive_indexed(self.seed, "disc", k as u64);
        for (ni, net) in self.layout.iter().enumerate() {
            let mut rng = seed::rng(seed::derive_indexed(update_seed, "net", ni as u64));
            let pairs: Vec<(usize, usize)> =
                net.heads.iter().flat_map(|h| h.pairs.clone()).collect();
            let lens = pairs
                .iter()
                .flat_map(|&(e, x)| [rows_of[e].len(), self.demos[x].rows]);
            let shortest = lens.min().unwrap_or(0);
            let batch = dc.batch_size.min(shortest);
            if batch == 0 {
                continue;
            }
            let per_epoch = shortest / batch;
            let order = |len: usize, rng: &mut seed::Rng| {
                let mut v: Vec<i64> = (0..len as i64).collect();
                v.shuffle(rng);
                Tensor::from_slice(&v)
            };
            for _ in 0..epochs {
                // one order of every env's rows and every expert's rows per pass, shared by
                // the network's heads
                let mut env_order: Vec<Option<Tensor>> = (0..n).map(|_| None).collect();
                let mut exp_order: Vec<Option<Tensor>> = (0..n).map(|_| None).collect();
                for &(e, x) in &pairs {
                    if env_order[e].is_none() {
                        env_order[e] = Some(order(rows_of[e].len(), &mut rng));
                    }
                    if exp_order[x].is_none() {
                        exp_order[x] = Some(order(self.demos[x].rows, &mut rng));
                    }
                }
                for b in 0..per_epoch {
                    let take = |o: &Option<Tensor>| {
                        o.as_ref().expect("an order for every pair").narrow(
                            0,
                            (b * batch) as i64,
                            batch as i64,
                        )
                    };
                    for (h, head) in net.heads.iter().enumerate() {
                        let groups: Vec<Group> = head
                            .pairs
                            .iter()
                            .map(|&(e, x)| Group {
                                policy: policy[e].index_select(0, &take(&env_order[e])),
                                expert: expert[x].index_select(0, &take(&exp_order[x])),
                            })
                            .collect();
                        let log = nets[ni].step(h, &groups, dc.gradient_penalty, &mut rng);
                        loss += log.loss;
                        penalty += log.penalty;
                        d_e += log.d_expert;
                        d_p += log.d_policy;
                        steps += 1;
                    }
                }
            }
        }
        let gamma = self.cfg.ppo.gamma;
        let mut out = vec![0f32; r.rows];
        for (env, rows) in rows_of.iter().enumerate() {
            let (heads, combine) = self.scheme.reward(n, env);
            let per_head: Vec<Vec<f32>> = heads
                .iter()
                .map(|&(ni, h)| {
                    let raw = nets[ni].rewards(h, &policy[env]);
                    let scale = scales
                        .entry(format!("{ni}.{h}.{env}"))
                        .or_insert_with(|| ReturnScale::new(r.envs));
                    raw.iter()
                        .zip(rows)
                        .map(|(&x, &row)| {
                            scale.scale(row % r.envs, f64::from(x), r.dones[row], gamma)
                        })
                        .collect()
                })
                .collect();
            for (v, &row) in combine.apply(&per_head).0.iter().zip(rows) {
                out[row] = *v;
            }
        }
        let m = steps.max(1) as f64;
        let reward_mean = out.iter().map(|&x| f64::from(x)).sum::<f64>() / out.len().max(1) as f64;
        let stats = BTreeMap::from([
            ("disc_loss".to_string(), loss / m),
            ("disc_penalty".to_string(), penalty / m),
            ("d_expert".to_string(), d_e / m),
            ("d_policy".to_string(), d_p / m),
            ("disc_steps".to_string(), steps as f64),
            ("reward_mean".to_string(), reward_mean),
        ]);
        (out, stats)
    }
}

fn json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// Adds an optimiser's moments as `<label>.m<i>` / `<label>.v<i>` (flat) and its step count
/// as metadata `<label>_step`.
fn put_adam(
    label: &str,
    s: &AdamState,
    tensors: &mut BTreeMap<String, Tensor>,
    meta: &mut BTreeMap<String, String>,
) {
    for (i, (m, v)) in s.m.iter().zip(&s.v).enumerate() {
        tensors.insert(format!("{label}.m{i}"), Tensor::from_slice(m));
        tensors.insert(format!("{label}.v{i}"), Tensor::from_slice(v));
    }
    meta.insert(format!("{label}_step"), s.step.to_string());
}

/// The optimiser state [`put_adam`] wrote under `label` for `params` parameters.
fn take_adam(
    label: &str,
    params: usize,
    tensors: &BTreeMap<String, Tensor>,
    meta: &BTreeMap<String, String>,
) -> Result<AdamState, String> {
    let get = |key: String| {
        tensors
            .get(&key)
            .map(tensor::to_vec)
            .ok_or_else(|| format!("no tensor `{key}`"))
    };
    let step_key = format!("{label}_step");
    let step = meta
        .get(&step_key)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("no number `{step_key}` in its metadata"))?;
    Ok(AdamState {
        step,
        m: (0..params)
            .map(|i| get(format!("{label}.m{i}")))
            .collect::<Result<_, _>>()?,
        v: (0..params)
            .map(|i| get(format!("{label}.v{i}")))
            .collect::<Result<_, _>>()?,
    })
}

/// Copies `tensors[prefix + name]` into every variable `name` of `vs`.
fn copy_into(
    vs: &tch::nn::VarStore,
    prefix: &str,
    tensors: &BTreeMap<String, Tensor>,
) -> Result<(), String> {
    for (name, mut var) in vs.variables() {
        let key = format!("{prefix}{name}");
        let t = tensors
            .get(&key)
            .ok_or_else(|| format!("no tensor `{key}`"))?;
        if t.size() != var.size() {
            return Err(format!(
                "`{key}` is {:?}, the network has {:?}",
                t.size(),
                var.size()
            ));
        }
        tch::no_grad(|| var.copy_(t));
    }
    Ok(())
}
