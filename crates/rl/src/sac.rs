//! SAC (Haarnoja et al. 2018) with twin Q nets, Polyak-averaged targets and an automatically
//! tuned entropy temperature, read as CleanRL's `sac_continuous_action.py` computes it:
//!
//! ```text
//! every vec step: a = U(-1, 1) before learning_starts env steps, else tanh(mean + std z);
//!   (s, a, r, s', terminated) into the replay buffer (s' the final observation of a
//!   truncated episode, so a horizon is not a death)
//! then one Q step on a batch: y = r + gamma (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s'))
//!   with a' ~ pi(s'); loss = sum_j mean (Q_j(s, a) - y)^2
//! every policy_frequency Q steps, policy_frequency actor steps: loss = mean(alpha log pi(a|s)
//!   - min_j Q_j(s, a)), a ~ pi(s) reparameterised; then (autotune) log alpha steps on
//!   -mean(alpha (log pi + target_entropy)), target_entropy = -act_dim
//! every target_network_frequency Q steps: Q' = tau Q + (1 - tau) Q'
//! ```
//! The actor is a ReLU MLP whose output is the mean and the log std (squashed by tanh into
//! [log_std_min, log_std_max]); an action is tanh of a Gaussian draw, its log-probability
//! corrected by log(1 - tanh^2 + 1e-6). Actions live in [-1, 1] (every env's range), so no
//! rescaling. Networks start as PyTorch's defaults do, drawn from the run seed.
//!
//! Every draw comes from streams derived from the run seed and the update number (actions,
//! batches, the reparameterisation noise), so a run is repeated exactly by its seed.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use funnel_config::rl::{RlConfig, SacConfig};
use funnel_core::seed::{self, Rng};
use funnel_envs::World;
use funnel_models::adam::Adam;
use funnel_models::{Activation, mlp};
use rand::Rng as _;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::RlError;
use crate::agent::HALF_LN_2PI;
use crate::run::{self, Learner, UpdateLog};
use crate::vec_env::{Episode, VecEnv};

/// The squashed Gaussian actor (`actor.*` in its var store).
pub struct SacActor {
    pub vs: nn::VarStore,
    net: nn::Sequential,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
    pub log_std_min: f64,
    pub log_std_max: f64,
}

impl std::fmt::Debug for SacActor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SacActor")
            .field("obs_dim", &self.obs_dim)
            .field("act_dim", &self.act_dim)
            .field("hidden", &self.hidden)
            .finish()
    }
}

impl SacActor {
    /// The network with any values (to load a checkpoint into, or to initialise).
    pub fn shaped(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        log_std_bounds: (f64, f64),
    ) -> Self {
        let vs = nn::VarStore::new(Device::Cpu);
        let h: Vec<i64> = hidden.iter().map(|&w| w as i64).collect();
        let net = mlp(
            &(&vs.root() / "actor"),
            obs_dim as i64,
            &h,
            2 * act_dim as i64,
            Activation::Relu,
        );
        Self {
            vs,
            net,
            obs_dim,
            act_dim,
            hidden: hidden.to_vec(),
            log_std_min: log_std_bounds.0,
            log_std_max: log_std_bounds.1,
        }
    }

    /// The mean (before tanh) and log std of each row of `obs`.
    pub fn mean_log_std(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let out = self.net.forward(obs);
        let ad = self.act_dim as i64;
        let mean = out.narrow(1, 0, ad);
        let (lo, hi) = (self.log_std_min, self.log_std_max);
        let log_std = (out.narrow(1, ad, ad).tanh() + 1.0) * (0.5 * (hi - lo)) + lo;
        (mean, log_std)
    }

    /// Actions `tanh(mean + std * noise)` and their log-probabilities (`[n]`), differentiable
    /// in the actor's parameters.
    pub fn sample(&self, obs: &Tensor, noise: &Tensor) -> (Tensor, Tensor) {
        let (mean, log_std) = self.mean_log_std(obs);
        let x = &mean + log_std.exp() * noise;
        let a = x.tanh();
        let squash: Tensor = (a.square() * -1.0 + (1.0 + 1e-6)).log();
        let log_prob = (noise.square() * -0.5 - &log_std - HALF_LN_2PI - squash).sum_dim_intlist(
            -1,
            false,
            Kind::Float,
        );
        (a, log_prob)
    }

    /// Deterministic actions `tanh(mean)` of `rows` observations (no gradient).
    pub fn means(&self, obs: &[f32], rows: usize) -> Vec<f32> {
        let x = funnel_models::tensor::matrix(obs, rows, self.obs_dim);
        tch::no_grad(|| funnel_models::tensor::to_vec(&self.mean_log_std(&x).0.tanh()))
    }

    /// Actions drawn from the policy for `rows` observations with noise from `rng`.
    pub fn draws(&self, obs: &[f32], rows: usize, rng: &mut Rng) -> Vec<f32> {
        let x = funnel_models::tensor::matrix(obs, rows, self.obs_dim);
        let noise = funnel_models::random::normal(rng, &[rows as i64, self.act_dim as i64]);
        tch::no_grad(|| funnel_models::tensor::to_vec(&self.sample(&x, &noise).0))
    }
}

/// The twin Q nets `<prefix>1.*`, `<prefix>2.*` of one var store, each
/// `[obs, action] -> value`.
pub struct QPair {
    pub vs: nn::VarStore,
    prefix: String,
    q1: nn::Sequential,
    q2: nn::Sequential,
}

impl QPair {
    pub fn shaped(prefix: &str, obs_dim: usize, act_dim: usize, hidden: &[usize]) -> Self {
        let vs = nn::VarStore::new(Device::Cpu);
        let h: Vec<i64> = hidden.iter().map(|&w| w as i64).collect();
        let input = (obs_dim + act_dim) as i64;
        let q1 = mlp(
            &(&vs.root() / format!("{prefix}1")),
            input,
            &h,
            1,
            Activation::Relu,
        );
        let q2 = mlp(
            &(&vs.root() / format!("{prefix}2")),
            input,
            &h,
            1,
            Activation::Relu,
        );
        Self {
            vs,
            prefix: prefix.to_string(),
            q1,
            q2,
        }
    }

    /// The variables by their names without the prefix.
    fn by_role(&self) -> BTreeMap<String, Tensor> {
        self.vs
            .variables()
            .into_iter()
            .map(|(name, t)| (name[self.prefix.len()..].to_string(), t))
            .collect()
    }

    /// Both values (`[n]` each) of the rows of `[obs, actions]`.
    pub fn values(&self, obs_actions: &Tensor) -> (Tensor, Tensor) {
        (
            self.q1.forward(obs_actions).squeeze_dim(-1),
            self.q2.forward(obs_actions).squeeze_dim(-1),
        )
    }

    /// `self = tau * src + (1 - tau) * self`, variable by variable.
    fn polyak(&mut self, src: &QPair, tau: f64) {
        let from = src.by_role();
        tch::no_grad(|| {
            for (role, mut t) in self.by_role() {
                let _ = t.lerp_(&from[&role], tau);
            }
        });
    }

    fn copy_from(&mut self, src: &QPair) {
        let from = src.by_role();
        tch::no_grad(|| {
            for (role, mut t) in self.by_role() {
                t.copy_(&from[&role]);
            }
        });
    }
}

/// Transitions kept for off-policy learning: a ring of `capacity` rows, the oldest replaced.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    pub capacity: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    /// 1 where the episode terminated (no bootstrap), else 0.
    pub terminated: Vec<f32>,
    /// The row the next transition goes to.
    pub pos: usize,
}

/// A sampled batch as tensors.
pub struct Sampled {
    pub obs: Tensor,
    pub actions: Tensor,
    pub rewards: Tensor,
    pub next_obs: Tensor,
    pub terminated: Tensor,
}

impl ReplayBuffer {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            pos: 0,
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, next: &[f32], term: bool) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let t = if term { 1.0 } else { 0.0 };
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.next_obs.extend_from_slice(next);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward);
            self.terminated.push(t);
        } else {
            let i = self.pos;
            self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
            self.next_obs[i * od..(i + 1) * od].copy_from_slice(next);
            self.actions[i * ad..(i + 1) * ad].copy_from_slice(action);
            self.rewards[i] = reward;
            self.terminated[i] = t;
        }
        self.pos = (self.pos + 1) % self.capacity;
    }

    /// `n` rows drawn uniformly with replacement.
    ///
    /// # Panics
    /// If the buffer is empty.
    pub fn sample(&self, n: usize, rng: &mut Rng) -> Sampled {
        assert!(!self.is_empty(), "sampling an empty replay buffer");
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut obs = Vec::with_capacity(n * od);
        let mut next_obs = Vec::with_capacity(n * od);
        let mut actions = Vec::with_capacity(n * ad);
        let mut rewards = Vec::with_capacity(n);
        let mut terminated = Vec::with_capacity(n);
        for _ in 0..n {
            let i = rng.random_range(0..self.len());
            obs.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            next_obs.extend_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            actions.extend_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            rewards.push(self.rewards[i]);
            terminated.push(self.terminated[i]);
        }
        let m = funnel_models::tensor::matrix;
        Sampled {
            obs: m(&obs, n, od),
            actions: m(&actions, n, ad),
            rewards: Tensor::from_slice(&rewards),
            next_obs: m(&next_obs, n, od),
            terminated: Tensor::from_slice(&terminated),
        }
    }
}

/// Everything a SAC run carries from one update (`steps_per_update` env steps and their
/// gradient steps) to the next.
pub struct Sac {
    pub cfg: SacConfig,
    pub seed: u64,
    pub total_steps: u64,
    pub actor: SacActor,
    pub q: QPair,
    pub target: QPair,
    /// `log_alpha` (one value).
    pub alpha_vs: nn::VarStore,
    log_alpha: Tensor,
    pub actor_opt: Adam,
    pub q_opt: Adam,
    pub alpha_opt: Adam,
    pub buffer: ReplayBuffer,
    /// Updates done.
    pub update: usize,
    pub steps: u64,
    /// Q steps taken (the actor's and the targets' schedules count them).
    pub q_steps: u64,
    envs: VecEnv,
}

impl Sac {
    /// A fresh run on `world`.
    pub fn new(world: Arc<dyn World>, cfg: &SacConfig, total_steps: u64, seed: u64) -> Self {
        let mut run = Self::assemble(world, cfg, total_steps, seed, "starts", 0);
        let mut init = seed::rng(seed::derive(seed, "sac-init"));
        funnel_models::random::init_var_store(&run.actor.vs, &mut init);
        funnel_models::random::init_var_store(&run.q.vs, &mut init);
        let q = &run.q;
        run.target.copy_from(q);
        tch::no_grad(|| {
            let _ = run.log_alpha.fill_(cfg.initial_alpha.ln());
        });
        run
    }

    /// A run to continue after `update` updates: the networks and buffers are the caller's to
    /// restore ([`Sac::actor`], [`Sac::q`], ...). The episodes under way when the state was
    /// saved start over, from starts of their own stream.
    pub fn resumed(
        world: Arc<dyn World>,
        cfg: &SacConfig,
        total_steps: u64,
        seed: u64,
        update: usize,
    ) -> Self {
        Self::assemble(
            world,
            cfg,
            total_steps,
            seed,
            &format!("starts-after-{update}"),
            update,
        )
    }

    fn assemble(
        world: Arc<dyn World>,
        cfg: &SacConfig,
        total_steps: u64,
        seed: u64,
        starts: &str,
        update: usize,
    ) -> Self {
        let spec = world.spec().clone();
        let (od, ad) = (spec.obs_dim, spec.act_dim);
        let actor = SacActor::shaped(od, ad, &cfg.hidden, (cfg.log_std_min, cfg.log_std_max));
        let q = QPair::shaped("q", od, ad, &cfg.hidden);
        let mut target = QPair::shaped("target_q", od, ad, &cfg.hidden);
        target.vs.freeze();
        let alpha_vs = nn::VarStore::new(Device::Cpu);
        let log_alpha = alpha_vs.root().zeros("log_alpha", &[1]);
        Self {
            actor_opt: Adam::new(&actor.vs, cfg.policy_lr, 0.0),
            q_opt: Adam::new(&q.vs, cfg.q_lr, 0.0),
            alpha_opt: Adam::new(&alpha_vs, cfg.alpha_lr, 0.0),
            buffer: ReplayBuffer::new(cfg.buffer_size, od, ad),
            envs: VecEnv::new(world, cfg.num_envs, seed, starts),
            cfg: cfg.clone(),
            seed,
            total_steps,
            actor,
            q,
            target,
            alpha_vs,
            log_alpha,
            update,
            steps: update as u64 * cfg.steps_per_update,
            q_steps: 0,
        }
    }

    /// Updates of the whole run: enough for `total_steps` env steps.
    pub fn num_updates(&self) -> usize {
        self.total_steps.div_ceil(self.cfg.steps_per_update) as usize
    }

    pub fn finished(&self) -> bool {
        self.update >= self.num_updates()
    }

    /// The temperature in use.
    pub fn alpha(&self) -> f64 {
        if self.cfg.autotune {
            f64::try_from(self.log_alpha.exp()).unwrap_or(f64::NAN)
        } else {
            self.cfg.alpha
        }
    }

    /// Sets the tuned temperature's logarithm (a resumed run).
    pub fn set_log_alpha(&mut self, value: f64) {
        tch::no_grad(|| {
            let _ = self.log_alpha.fill_(value);
        });
    }

    pub fn log_alpha(&self) -> f64 {
        f64::try_from(&self.log_alpha).unwrap_or(f64::NAN)
    }

    /// The next `steps_per_update` env steps (each vec step followed by one Q step once
    /// learning has started).
    pub fn train_update(&mut self) -> UpdateLog {
        let t0 = Instant::now();
        let k = self.update + 1;
        let mut act_rng = seed::rng(seed::derive_indexed(self.seed, "sac-actions", k as u64));
        let mut batch_rng = seed::rng(seed::derive_indexed(self.seed, "sac-batches", k as u64));
        let n = self.envs.len();
        let ad = self.envs.act_dim();
        let od = self.envs.obs_dim();
        let end = (k as u64 * self.cfg.steps_per_update).min(self.total_steps);
        let mut episodes: Vec<Episode> = Vec::new();
        let mut acting = 0.0;
        let mut sums = [0f64; 5];
        let mut counts = [0usize; 2];
        let mut obs = self.envs.observations();
        while self.steps < end {
            let ta = Instant::now();
            let actions: Vec<f32> = if self.steps < self.cfg.learning_starts {
                (0..n * ad)
                    .map(|_| act_rng.random_range(-1f32..=1.0))
                    .collect()
            } else {
                self.actor.draws(&obs, n, &mut act_rng)
            };
            let step = self.envs.step(&actions);
            let next = self.envs.observations();
            for i in 0..n {
                let real_next = match &step.final_obs[i] {
                    Some(fin) => fin.as_slice(),
                    None => &next[i * od..(i + 1) * od],
                };
                self.buffer.push(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    step.rewards[i] as f32,
                    real_next,
                    step.terminated[i],
                );
            }
            episodes.extend(step.episodes);
            obs = next;
            self.steps += n as u64;
            acting += ta.elapsed().as_secs_f64();
            if self.steps > self.cfg.learning_starts {
                let s = self.gradient_step(&mut batch_rng);
                sums[0] += s.q_loss;
                sums[1] += s.q_mean;
                counts[0] += 1;
                if let Some((actor_loss, entropy, alpha_loss)) = s.actor {
                    sums[2] += actor_loss;
                    sums[3] += entropy;
                    sums[4] += alpha_loss;
                    counts[1] += 1;
                }
            }
        }
        self.update = k;
        let avg = |sum: f64, n: usize| if n > 0 { sum / n as f64 } else { f64::NAN };
        let stats = BTreeMap::from([
            ("q_loss".to_string(), avg(sums[0], counts[0])),
            ("q_mean".to_string(), avg(sums[1], counts[0])),
            ("actor_loss".to_string(), avg(sums[2], counts[1])),
            ("entropy".to_string(), avg(sums[3], counts[1])),
            ("alpha_loss".to_string(), avg(sums[4], counts[1])),
            ("alpha".to_string(), self.alpha()),
            ("buffer".to_string(), self.buffer.len() as f64),
        ]);
        UpdateLog::new(k, self.steps, &episodes, stats, t0.elapsed(), acting)
    }

    fn gradient_step(&mut self, rng: &mut Rng) -> StepStats {
        let cfg = &self.cfg;
        let bsz = cfg.batch_size as i64;
        let ad = self.actor.act_dim as i64;
        let b = self.buffer.sample(cfg.batch_size, rng);
        let alpha = self.alpha();
        let noise = funnel_models::random::normal(rng, &[bsz, ad]);
        let target = tch::no_grad(|| {
            let (a2, lp2) = self.actor.sample(&b.next_obs, &noise);
            let (t1, t2) = self.target.values(&Tensor::cat(&[&b.next_obs, &a2], 1));
            let soft = t1.minimum(&t2) - lp2 * alpha;
            &b.rewards + (1.0 - &b.terminated) * soft * cfg.gamma
        });
        let (q1, q2) = self.q.values(&Tensor::cat(&[&b.obs, &b.actions], 1));
        let q_loss =
            (&q1 - &target).square().mean(Kind::Float) + (&q2 - &target).square().mean(Kind::Float);
        let q_mean = f64::try_from(q1.detach().mean(Kind::Float)).unwrap_or(f64::NAN);
        let q_loss_value = f64::try_from(q_loss.detach()).unwrap_or(f64::NAN);
        self.q_opt.backward_step(&q_loss);
        self.q_steps += 1;
        let mut actor = None;
        if self.q_steps.is_multiple_of(cfg.policy_frequency) {
            let mut sums = (0.0, 0.0, 0.0);
            for _ in 0..cfg.policy_frequency {
                let alpha = self.alpha();
                let noise = funnel_models::random::normal(rng, &[bsz, ad]);
                // the Q nets only pass the gradient on to the action
                self.q.vs.freeze();
                let (pi, lp) = self.actor.sample(&b.obs, &noise);
                let (v1, v2) = self.q.values(&Tensor::cat(&[&b.obs, &pi], 1));
                let loss = (&lp * alpha - v1.minimum(&v2)).mean(Kind::Float);
                sums.0 += f64::try_from(loss.detach()).unwrap_or(f64::NAN);
                sums.1 -= f64::try_from(lp.detach().mean(Kind::Float)).unwrap_or(f64::NAN);
                self.actor_opt.backward_step(&loss);
                self.q.vs.unfreeze();
                if cfg.autotune {
                    let noise = funnel_models::random::normal(rng, &[bsz, ad]);
                    let lp = tch::no_grad(|| self.actor.sample(&b.obs, &noise).1);
                    let target_entropy = -(self.actor.act_dim as f64);
                    let loss = (-self.log_alpha.exp() * (lp + target_entropy)).mean(Kind::Float);
                    sums.2 += f64::try_from(loss.detach()).unwrap_or(f64::NAN);
                    self.alpha_opt.backward_step(&loss);
                }
            }
            let pf = cfg.policy_frequency as f64;
            actor = Some((sums.0 / pf, sums.1 / pf, sums.2 / pf));
        }
        if self.q_steps.is_multiple_of(cfg.target_network_frequency) {
            let tau = cfg.tau;
            let q = &self.q;
            self.target.polyak(q, tau);
        }
        StepStats {
            q_loss: q_loss_value,
            q_mean,
            actor,
        }
    }
}

impl Sac {
    /// The run saved in `path` (its metadata `meta`, checked to be this run's) after
    /// `update` updates.
    pub(crate) fn from_state(
        world: Arc<dyn World>,
        cfg: &RlConfig,
        seed: u64,
        update: usize,
        meta: &BTreeMap<String, String>,
        path: &Path,
    ) -> Result<Self, RlError> {
        let sac = cfg
            .sac()
            .ok_or_else(|| RlError::Config("no [sac] section".into()))?;
        let mut run = Self::resumed(world, sac, cfg.total_steps, seed, update);
        let load_err = |source| RlError::Load {
            path: path.to_path_buf(),
            source,
        };
        for vs in [
            &mut run.actor.vs,
            &mut run.q.vs,
            &mut run.target.vs,
            &mut run.alpha_vs,
        ] {
            funnel_models::checkpoint::load(vs, path).map_err(load_err)?;
        }
        let restore = |opt: &mut Adam, label: &str, vs: &nn::VarStore| {
            let state = run::load_adam(label, &run::shapes(vs), meta, path)?;
            opt.restore(state).map_err(|e| RlError::Checkpoint {
                path: path.to_path_buf(),
                message: format!("{label}: {e}"),
            })
        };
        restore(&mut run.actor_opt, "adam_actor", &run.actor.vs)?;
        restore(&mut run.q_opt, "adam_q", &run.q.vs)?;
        restore(&mut run.alpha_opt, "adam_alpha", &run.alpha_vs)?;
        run.q_steps = run::meta_number(meta, "q_steps", path)?;
        let len: usize = run::meta_number(meta, "replay_len", path)?;
        let pos: usize = run::meta_number(meta, "replay_pos", path)?;
        let (od, ad) = (run.buffer.obs_dim, run.buffer.act_dim);
        if len > sac.buffer_size || pos >= sac.buffer_size.max(1) {
            return Err(RlError::Checkpoint {
                path: path.to_path_buf(),
                message: format!(
                    "a replay buffer of {len} rows at {pos} does not fit buffer_size {}",
                    sac.buffer_size
                ),
            });
        }
        let mut store = replay_store(None, len, od, ad);
        funnel_models::checkpoint::load(&mut store, path).map_err(load_err)?;
        let vars = store.variables();
        let read = |name: &str| funnel_models::tensor::to_vec(&vars[name]);
        run.buffer.obs = read("replay_obs");
        run.buffer.next_obs = read("replay_next_obs");
        run.buffer.actions = read("replay_actions");
        run.buffer.rewards = read("replay_rewards");
        run.buffer.terminated = read("replay_terminated");
        run.buffer.pos = pos;
        Ok(run)
    }
}

/// The replay buffer as variables `replay_*` of a var store (zeros of `len` rows when
/// `buffer` is `None`, to load into).
fn replay_store(buffer: Option<&ReplayBuffer>, len: usize, od: usize, ad: usize) -> nn::VarStore {
    let vs = nn::VarStore::new(Device::Cpu);
    let root = vs.root();
    let parts: [(&str, usize, Option<&Vec<f32>>); 5] = [
        ("replay_obs", od, buffer.map(|b| &b.obs)),
        ("replay_next_obs", od, buffer.map(|b| &b.next_obs)),
        ("replay_actions", ad, buffer.map(|b| &b.actions)),
        ("replay_rewards", 1, buffer.map(|b| &b.rewards)),
        ("replay_terminated", 1, buffer.map(|b| &b.terminated)),
    ];
    for (name, width, values) in parts {
        let shape = [len as i64, width as i64];
        match values {
            Some(v) => {
                let _ = root.var_copy(name, &Tensor::from_slice(v).view(shape));
            }
            None => {
                let _ = root.zeros(name, &shape);
            }
        }
    }
    vs
}

impl Learner for Sac {
    fn train_update(&mut self) -> UpdateLog {
        Sac::train_update(self)
    }

    fn update(&self) -> usize {
        self.update
    }

    fn num_updates(&self) -> usize {
        Sac::num_updates(self)
    }

    fn steps(&self) -> u64 {
        self.steps
    }

    fn save_state(&self, mut meta: BTreeMap<String, String>, path: &Path) -> Result<(), RlError> {
        let mut stores = Vec::new();
        for (label, opt, vs) in [
            ("adam_actor", &self.actor_opt, &self.actor.vs),
            ("adam_q", &self.q_opt, &self.q.vs),
            ("adam_alpha", &self.alpha_opt, &self.alpha_vs),
        ] {
            let state = opt.state();
            meta.insert(format!("{label}_step"), state.step.to_string());
            stores.push(run::adam_store(label, Some(&state), &run::shapes(vs)));
        }
        let b = &self.buffer;
        stores.push(replay_store(Some(b), b.len(), b.obs_dim, b.act_dim));
        meta.insert("q_steps".into(), self.q_steps.to_string());
        meta.insert("replay_len".into(), b.len().to_string());
        meta.insert("replay_pos".into(), b.pos.to_string());
        let mut all: Vec<&nn::VarStore> =
            vec![&self.actor.vs, &self.q.vs, &self.target.vs, &self.alpha_vs];
        all.extend(stores.iter());
        funnel_models::checkpoint::save_many(&all, path, &meta).map_err(|source| RlError::Save {
            path: path.to_path_buf(),
            source,
        })
    }

    fn save_policy(&self, meta: &BTreeMap<String, String>, path: &Path) -> Result<(), RlError> {
        crate::policy::save_squashed(&self.actor, meta, path)
    }
}

/// One gradient step's numbers: the Q loss, the mean Q of the batch and, when the actor
/// stepped, its loss, the entropy estimate and the temperature's loss (means over its steps).
struct StepStats {
    q_loss: f64,
    q_mean: f64,
    actor: Option<(f64, f64, f64)>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::StandardNormal;

    fn normals(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.sample(StandardNormal)).collect()
    }

    #[test]
    fn squashed_log_prob_is_the_change_of_variables() {
        let actor = SacActor::shaped(3, 2, &[8], (-5.0, 2.0));
        funnel_models::random::init_var_store(&actor.vs, &mut seed::rng(0));
        let obs = Tensor::from_slice(&[0.3f32, -0.2, 0.9]).view([1, 3]);
        let z = normals(&mut seed::rng(1), 2);
        let noise = Tensor::from_slice(&z).view([1, 2]);
        let (a, lp) = actor.sample(&obs, &noise);
        let (mean, log_std) = actor.mean_log_std(&obs);
        let (m, s) = (
            funnel_models::tensor::to_vec(&mean),
            funnel_models::tensor::to_vec(&log_std),
        );
        let a = funnel_models::tensor::to_vec(&a);
        let mut want = 0f64;
        for j in 0..2 {
            let x = f64::from(m[j]) + f64::from(s[j]).exp() * f64::from(z[j]);
            assert!((x.tanh() - f64::from(a[j])).abs() < 1e-5);
            assert!((-5.0..=2.0).contains(&f64::from(s[j])));
            let gauss = -0.5 * f64::from(z[j]).powi(2) - f64::from(s[j]) - HALF_LN_2PI;
            want += gauss - (1.0 - x.tanh().powi(2) + 1e-6).ln();
        }
        let got = f64::try_from(lp.sum(Kind::Float)).expect("scalar");
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    }

    #[test]
    fn the_buffer_is_a_ring_and_samples_what_it_holds() {
        let mut b = ReplayBuffer::new(3, 1, 1);
        for i in 0..5 {
            let v = i as f32;
            b.push(&[v], &[v], v, &[v + 0.5], i == 4);
        }
        assert_eq!(b.len(), 3);
        let mut held = b.obs.clone();
        held.sort_by(f32::total_cmp);
        assert_eq!(held, vec![2.0, 3.0, 4.0]);
        let s = b.sample(64, &mut seed::rng(3));
        let obs = funnel_models::tensor::to_vec(&s.obs);
        let next = funnel_models::tensor::to_vec(&s.next_obs);
        let term = funnel_models::tensor::to_vec(&s.terminated);
        for ((o, n), t) in obs.iter().zip(&next).zip(&term) {
            assert!([2.0, 3.0, 4.0].contains(o), "{o}");
            assert_eq!(*n, o + 0.5);
            assert_eq!(*t, if *o == 4.0 { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn polyak_moves_the_targets_by_tau() {
        let mut a = QPair::shaped("target_q", 2, 1, &[4]);
        let b = QPair::shaped("q", 2, 1, &[4]);
        funnel_models::random::init_var_store(&a.vs, &mut seed::rng(0));
        funnel_models::random::init_var_store(&b.vs, &mut seed::rng(1));
        let before = a.vs.variables()["target_q1.l0.weight"].copy();
        a.polyak(&b, 0.25);
        let want = &before * 0.75 + &b.vs.variables()["q1.l0.weight"] * 0.25;
        let diff = f64::try_from(
            (&a.vs.variables()["target_q1.l0.weight"] - want)
                .abs()
                .max(),
        )
        .expect("scalar");
        assert!(diff < 1e-6, "{diff}");
    }
}
