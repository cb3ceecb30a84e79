//! PPO with a clipped surrogate (Schulman et al. 2017), read as CleanRL's
//! `ppo_continuous_action.py` computes it, one update at a time:
//!
//! ```text
//! lr = lr0 * (1 - (k - 1) / updates)                     (anneal_lr)
//! rollout: num_steps steps of every env; a ~ N(mean(s), exp(log_std)); obs normalised by
//!   running statistics, rewards scaled by the running std of the discounted return;
//!   a truncated episode's reward gets + gamma V(final obs) (its value is not 0)
//! GAE(gamma, lambda) advantages; returns = advantages + values
//! update_epochs x num_minibatches: ratio = exp(log pi(a|s) - log pi_old(a|s)),
//!   loss = max(-A ratio, -A clip(ratio, 1 +- eps)) + vf_coef * 0.5 max((V - R)^2,
//!   (V_old + clip(V - V_old, +-eps) - R)^2) - ent_coef * entropy; Adam (eps 1e-5) with the
//!   gradient's global norm clipped to max_grad_norm; stop early past target_kl
//! ```
//! Every random draw comes from streams derived from the run seed and the update number
//! (actions, minibatch order) or the env and episode number (starts), so a run is repeated
//! exactly by the same seed and config.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use funnel_config::rl::{PpoConfig, RlConfig};
use funnel_core::seed::{self, Rng};
use funnel_envs::World;
use funnel_models::Activation;
use funnel_models::adam::Adam;
use funnel_models::dense::DenseNet;
use rand::Rng as _;
use rand::seq::SliceRandom;
use rand_distr::StandardNormal;
use tch::{Kind, Tensor};

use crate::RlError;
use crate::agent::{ActorCritic, HALF_LN_2PI};
use crate::normalize::{ObsNormalizer, RewardScaler};
use crate::run::{self, Learner, UpdateLog};
use crate::vec_env::{Episode, VecEnv};

/// Everything a PPO run carries from one update to the next.
pub struct Ppo {
    pub cfg: PpoConfig,
    pub seed: u64,
    pub total_steps: u64,
    pub ac: ActorCritic,
    pub opt: Adam,
    pub obs_norm: ObsNormalizer,
    pub rewards: RewardScaler,
    /// Updates done.
    pub update: usize,
    pub steps: u64,
    envs: VecEnv,
    /// Copies of the actor's mean and the critic for the rollouts (refreshed before each).
    actor: DenseNet,
    critic: DenseNet,
    /// The envs' current observations, normalised (`None` until the first rollout: the
    /// statistics a resumed run restores must see them first).
    obs: Option<Vec<f32>>,
}

impl Ppo {
    /// A fresh run on `worlds` (one, or several of one observation and action shape:
    /// `num_envs` envs of each, [`VecEnv::mixed`]).
    pub fn new(
        worlds: Vec<Arc<dyn World>>,
        cfg: &PpoConfig,
        total_steps: u64,
        seed: u64,
    ) -> Result<Self, RlError> {
        let (obs_dim, act_dim) = shape(&worlds)?;
        let mut init = seed::rng(seed::derive(seed, "ppo-init"));
        let ac = ActorCritic::new(obs_dim, act_dim, &cfg.hidden, &mut init);
        Self::assemble(worlds, cfg, total_steps, seed, ac, "starts", 0)
    }

    /// A run continued after `update` updates with these networks (the caller restores the
    /// optimiser, normalisers and counters). The episodes that were running when the state
    /// was saved are not: every env starts a new episode, from starts of their own stream.
    pub fn resumed(
        worlds: Vec<Arc<dyn World>>,
        cfg: &PpoConfig,
        total_steps: u64,
        seed: u64,
        ac: ActorCritic,
        update: usize,
    ) -> Result<Self, RlError> {
        Self::assemble(
            worlds,
            cfg,
            total_steps,
            seed,
            ac,
            &format!("starts-after-{update}"),
            update,
        )
    }

    fn assemble(
        worlds: Vec<Arc<dyn World>>,
        cfg: &PpoConfig,
        total_steps: u64,
        seed: u64,
        ac: ActorCritic,
        starts: &str,
        update: usize,
    ) -> Result<Self, RlError> {
        let envs = VecEnv::mixed(worlds, cfg.num_envs, seed, starts)
            .map_err(|e| RlError::Config(e.to_string()))?;
        Ok(Self::on_envs(envs, cfg, total_steps, seed, ac, update))
    }

    /// A run on `envs` (of one world or several, [`VecEnv::mixed`]) after `update` updates
    /// (0: a fresh run) with these networks; a rollout is `num_steps` steps of every env and
    /// `total_steps` counts the steps of all of them.
    pub fn on_envs(
        envs: VecEnv,
        cfg: &PpoConfig,
        total_steps: u64,
        seed: u64,
        ac: ActorCritic,
        update: usize,
    ) -> Self {
        let opt = Adam::new(&ac.vs, cfg.learning_rate, 0.0).with_eps(cfg.adam_eps);
        let dense = |prefix| {
            DenseNet::from_var_store(&ac.vs, prefix, Activation::Tanh)
                .expect("the actor-critic's own MLPs")
        };
        let (actor, critic) = (dense("actor"), dense("critic"));
        let batch = envs.len() * cfg.num_steps;
        Self {
            obs_norm: ObsNormalizer::new(envs.obs_dim(), cfg.obs_clip, cfg.normalize_obs),
            rewards: RewardScaler::new(
                envs.len(),
                cfg.gamma,
                cfg.reward_clip,
                cfg.normalize_reward,
            ),
            cfg: cfg.clone(),
            seed,
            total_steps,
            ac,
            opt,
            update,
            steps: update as u64 * batch as u64,
            envs,
            actor,
            critic,
            obs: None,
        }
    }

    /// Env steps of one rollout (every env's `num_steps`).
    pub fn batch_size(&self) -> usize {
        self.envs.len() * self.cfg.num_steps
    }

    /// The envs the run acts in.
    pub fn envs(&self) -> &VecEnv {
        &self.envs
    }

    /// Updates of the whole run: enough for `total_steps` env steps.
    pub fn num_updates(&self) -> usize {
        self.total_steps.div_ceil(self.batch_size() as u64) as usize
    }

    pub fn finished(&self) -> bool {
        self.update >= self.num_updates()
    }

    /// The normalised observations of the envs as they are now (the statistics see them).
    fn fresh_observations(&mut self) -> Vec<f32> {
        let mut obs = self.envs.observations();
        self.obs_norm.observe(&obs, self.envs.len());
        self.obs_norm.apply(&mut obs);
        obs
    }

    /// One rollout and one optimisation on the env's rewards: the next update of the run.
    pub fn train_update(&mut self) -> UpdateLog {
        self.update_with(None)
    }

    /// One rollout, its rewards from `reward` ([`RewardFn`]) instead of the envs', and one
    /// optimisation. What `reward` returns beside the rewards joins the update's numbers.
    pub fn train_update_rewarded(&mut self, reward: &mut RewardFn<'_>) -> UpdateLog {
        self.update_with(Some(reward))
    }

    fn update_with(&mut self, reward: Option<&mut RewardFn<'_>>) -> UpdateLog {
        let t0 = Instant::now();
        let k = self.update + 1;
        let cfg = self.cfg.clone();
        let lr = if cfg.anneal_lr {
            cfg.learning_rate * (1.0 - (k - 1) as f64 / self.num_updates() as f64)
        } else {
            cfg.learning_rate
        };
        self.opt.set_lr(lr);
        let rollout = self.collect(k);
        let rollout_seconds = t0.elapsed().as_secs_f64();
        let mut extra = BTreeMap::new();
        let rewards = match reward {
            Some(f) => {
                let (r, stats) = f(&rollout, &self.obs_norm, k);
                assert_eq!(r.len(), rollout.rows, "one reward per row of the rollout");
                extra = stats;
                r
            }
            None => self.scaled_env_rewards(&rollout),
        };
        let episodes = rollout.episodes.clone();
        let batch = self.finish(rollout, rewards);
        let stats = self.optimise(&batch, k);
        self.update = k;
        self.steps += batch.rows as u64;
        let names = [
            "policy_loss",
            "value_loss",
            "entropy",
            "approx_kl",
            "clip_fraction",
        ];
        let mut stats: BTreeMap<String, f64> = names
            .iter()
            .zip(stats)
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        stats.insert("lr".into(), lr);
        stats.extend(extra);
        UpdateLog::new(
            k,
            self.steps,
            &episodes,
            stats,
            t0.elapsed(),
            rollout_seconds,
        )
    }

    /// The envs' rewards scaled by the running std of each env's discounted return, in step
    /// order.
    fn scaled_env_rewards(&mut self, r: &Rollout) -> Vec<f32> {
        (0..r.rows)
            .map(|row| {
                let i = row % r.envs;
                self.rewards.scale(i, r.env_rewards[row], r.terminated[row]) as f32
            })
            .collect()
    }

    /// `num_steps` steps of every env with actions drawn from the policy.
    fn collect(&mut self, k: usize) -> Rollout {
        let cfg = self.cfg.clone();
        let (n, t_max) = (self.envs.len(), cfg.num_steps);
        let (od, ad) = (self.envs.obs_dim(), self.envs.act_dim());
        let mut rng = seed::rng(seed::derive_indexed(self.seed, "ppo-actions", k as u64));
        for net in [&mut self.actor, &mut self.critic] {
            net.refresh(&self.ac.vs)
                .expect("the actor-critic's own MLPs");
        }
        let std: Vec<f32> = self.ac.log_std_values().iter().map(|l| l.exp()).collect();
        let log_std_sum: f64 = self.ac.log_std_values().iter().map(|&l| f64::from(l)).sum();
        let rows = n * t_max;
        let mut r = Rollout {
            rows,
            envs: n,
            obs_dim: od,
            act_dim: ad,
            obs: Vec::with_capacity(rows * od),
            actions: Vec::with_capacity(rows * ad),
            log_probs: Vec::with_capacity(rows),
            values: Vec::with_capacity(rows),
            env_rewards: Vec::with_capacity(rows),
            terminated: Vec::with_capacity(rows),
            dones: Vec::with_capacity(rows),
            final_values: Vec::with_capacity(rows),
            next_values: Vec::new(),
            world: (0..n).map(|i| self.envs.world_of(i)).collect(),
            episodes: Vec::new(),
        };
        let mut obs = match self.obs.take() {
            Some(obs) => obs,
            None => self.fresh_observations(),
        };
        for _ in 0..t_max {
            let (mean, values) = (self.actor.forward(&obs, n), self.critic.forward(&obs, n));
            let mut actions = mean.clone();
            let mut log_probs = vec![0f32; n];
            for (i, row) in actions.chunks_exact_mut(ad).enumerate() {
                let mut lp = -log_std_sum - ad as f64 * HALF_LN_2PI;
                for (a, s) in row.iter_mut().zip(&std) {
                    let z: f32 = rng.sample(StandardNormal);
                    *a += s * z;
                    lp -= 0.5 * f64::from(z) * f64::from(z);
                }
                log_probs[i] = lp as f32;
            }
            let step = self.envs.step(&actions);
            for fin in &step.final_obs {
                let v = match fin {
                    Some(fin) => {
                        let mut f = fin.clone();
                        self.obs_norm.observe(&f, 1);
                        self.obs_norm.apply(&mut f);
                        self.critic.forward(&f, 1)[0]
                    }
                    None => 0.0,
                };
                r.final_values.push(v);
            }
            r.obs.extend_from_slice(&obs);
            r.actions.extend_from_slice(&actions);
            r.log_probs.extend_from_slice(&log_probs);
            r.values.extend_from_slice(&values);
            r.env_rewards.extend_from_slice(&step.rewards);
            r.terminated.extend_from_slice(&step.terminated);
            r.dones
                .extend((0..n).map(|i| step.terminated[i] || step.truncated[i]));
            r.episodes.extend(step.episodes);
            obs = self.fresh_observations();
        }
        r.next_values = self.critic.forward(&obs, n);
        self.obs = Some(obs);
        r
    }

    /// The rollout with its rewards (a truncated episode's last reward gets `gamma` times the
    /// value of the observation it ended in), GAE advantages and returns.
    fn finish(&self, r: Rollout, rewards: Vec<f32>) -> Batch {
        let (n, t_max) = (r.envs, r.rows / r.envs.max(1));
        let (gamma, lambda) = (self.cfg.gamma as f32, self.cfg.gae_lambda as f32);
        let rewards: Vec<f32> = rewards
            .iter()
            .zip(&r.final_values)
            .map(|(rw, v)| rw + gamma * v)
            .collect();
        // GAE over each env's sequence (row t * n + i is env i at step t)
        let mut advantages = vec![0f32; r.rows];
        for (i, &bootstrap) in r.next_values.iter().enumerate() {
            let mut last = 0f32;
            for t in (0..t_max).rev() {
                let row = t * n + i;
                let not_done = if r.dones[row] { 0.0 } else { 1.0 };
                let next_v = if t + 1 == t_max {
                    bootstrap
                } else {
                    r.values[row + n]
                };
                let delta = rewards[row] + gamma * next_v * not_done - r.values[row];
                last = delta + gamma * lambda * not_done * last;
                advantages[row] = last;
            }
        }
        let returns = advantages
            .iter()
            .zip(&r.values)
            .map(|(a, v)| a + v)
            .collect();
        Batch {
            rows: r.rows,
            obs_dim: r.obs_dim,
            act_dim: r.act_dim,
            obs: r.obs,
            actions: r.actions,
            log_probs: r.log_probs,
            values: r.values,
            advantages,
            returns,
        }
    }

    /// The epochs of minibatch steps; returns the mean policy loss, value loss, entropy,
    /// approximate KL and clip fraction over the minibatches.
    fn optimise(&mut self, b: &Batch, k: usize) -> [f64; 5] {
        let cfg = &self.cfg;
        let mut rng: Rng = seed::rng(seed::derive_indexed(self.seed, "ppo-minibatches", k as u64));
        let rows = b.rows;
        let m = |v: &[f32], cols: usize| funnel_models::tensor::matrix(v, rows, cols);
        let obs = m(&b.obs, b.obs_dim);
        let actions = m(&b.actions, b.act_dim);
        let log_probs = Tensor::from_slice(&b.log_probs);
        let advantages = Tensor::from_slice(&b.advantages);
        let returns = Tensor::from_slice(&b.returns);
        let values = Tensor::from_slice(&b.values);
        let minibatch = rows / cfg.num_minibatches;
        let clip = cfg.clip_coef;
        let mut order: Vec<i64> = (0..rows as i64).collect();
        let mut sums = [0f64; 5];
        let mut count = 0usize;
        for _ in 0..cfg.update_epochs {
            order.shuffle(&mut rng);
            let mut kl_sum = 0.0;
            let mut kl_n = 0usize;
            for chunk in order.chunks(minibatch.max(1)) {
                let idx = Tensor::from_slice(chunk);
                let mb_obs = obs.index_select(0, &idx);
                let mb_actions = actions.index_select(0, &idx);
                let mean = self.ac.mean(&mb_obs);
                let new_value = self.ac.value(&mb_obs);
                let (new_log_prob, entropy) = self.ac.log_prob_entropy(&mean, &mb_actions);
                let log_ratio = new_log_prob - log_probs.index_select(0, &idx);
                let ratio = log_ratio.exp();
                let (approx_kl, clip_fraction) = tch::no_grad(|| {
                    let kl = ((&ratio - 1.0) - &log_ratio).mean(Kind::Float);
                    let cf = (&ratio - 1.0)
                        .abs()
                        .gt(clip)
                        .to_kind(Kind::Float)
                        .mean(Kind::Float);
                    (
                        f64::try_from(kl).unwrap_or(0.0),
                        f64::try_from(cf).unwrap_or(0.0),
                    )
                });
                let mut adv = advantages.index_select(0, &idx);
                if cfg.norm_adv && chunk.len() > 1 {
                    adv = (&adv - adv.mean(Kind::Float)) / (adv.std(true) + 1e-8);
                }
                let pg1 = -&adv * &ratio;
                let pg2 = -&adv * ratio.clamp(1.0 - clip, 1.0 + clip);
                let pg_loss = pg1.maximum(&pg2).mean(Kind::Float);
                let mb_returns = returns.index_select(0, &idx);
                let v_unclipped = (&new_value - &mb_returns).square();
                let v_loss = if cfg.clip_vloss {
                    let old = values.index_select(0, &idx);
                    let v_clipped = &old + (&new_value - &old).clamp(-clip, clip);
                    let v_clipped = (v_clipped - &mb_returns).square();
                    v_unclipped.maximum(&v_clipped).mean(Kind::Float) * 0.5
                } else {
                    v_unclipped.mean(Kind::Float) * 0.5
                };
                let entropy = entropy.mean(Kind::Float);
                let loss = &pg_loss - &entropy * cfg.ent_coef + &v_loss * cfg.vf_coef;
                self.opt.backward_step_clip_norm(&loss, cfg.max_grad_norm);
                for (s, t) in sums.iter_mut().zip([&pg_loss, &v_loss, &entropy]) {
                    *s += f64::try_from(t.detach()).unwrap_or(f64::NAN);
                }
                sums[3] += approx_kl;
                sums[4] += clip_fraction;
                kl_sum += approx_kl;
                kl_n += 1;
                count += 1;
            }
            if let Some(target) = cfg.target_kl
                && kl_sum / kl_n.max(1) as f64 > target
            {
                break;
            }
        }
        sums.map(|s| s / count.max(1) as f64)
    }
}

impl Ppo {
    /// Replaces the fresh actor-critic and observation normaliser by those of the PPO policy
    /// in `path` (written by `save_gaussian`); its shapes must be this run's.
    pub fn start_from(&mut self, path: &Path) -> Result<(), RlError> {
        let meta = crate::policy::checkpoint_metadata(path)?;
        let bad = |message: String| RlError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        if meta.get("algorithm").map(String::as_str) != Some("ppo") {
            return Err(bad("not a PPO policy (its `algorithm` is not ppo)".into()));
        }
        let want = [
            ("obs_dim", self.ac.obs_dim.to_string()),
            ("act_dim", self.ac.act_dim.to_string()),
            ("hidden", run::to_json(&self.ac.hidden)),
        ];
        for (key, value) in want {
            let got = meta.get(key).map(String::as_str).unwrap_or("none");
            if got != value {
                return Err(bad(format!("its `{key}` is {got}, this run's {value}")));
            }
        }
        funnel_models::checkpoint::load(&mut self.ac.vs, path).map_err(|source| RlError::Load {
            path: path.to_path_buf(),
            source,
        })?;
        let norm: ObsNormalizer = run::json_field(&meta, "obs_norm", path)?;
        if norm.stats.dim() != self.ac.obs_dim {
            return Err(bad(format!(
                "its observation normaliser has {} components, this run's policy {}",
                norm.stats.dim(),
                self.ac.obs_dim
            )));
        }
        self.obs_norm = norm;
        Ok(())
    }

    /// The run saved in `path` (its metadata `meta`, checked to be this run's) after
    /// `update` updates.
    pub(crate) fn from_state(
        worlds: Vec<Arc<dyn World>>,
        cfg: &RlConfig,
        seed: u64,
        update: usize,
        meta: &BTreeMap<String, String>,
        path: &Path,
    ) -> Result<Self, RlError> {
        let ppo = cfg
            .ppo()
            .ok_or_else(|| RlError::Config("no [ppo] section".into()))?;
        let (obs_dim, act_dim) = shape(&worlds)?;
        let mut ac = ActorCritic::shaped(obs_dim, act_dim, &ppo.hidden);
        funnel_models::checkpoint::load(&mut ac.vs, path).map_err(|source| RlError::Load {
            path: path.to_path_buf(),
            source,
        })?;
        let adam = run::load_adam("adam", &run::shapes(&ac.vs), meta, path)?;
        let mut run = Self::resumed(worlds, ppo, cfg.total_steps, seed, ac, update)?;
        run.opt.restore(adam).map_err(|e| RlError::Checkpoint {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        run.obs_norm = run::json_field(meta, "obs_norm", path)?;
        run.rewards = run::json_field(meta, "rewards", path)?;
        Ok(run)
    }
}

/// The observation and action dimensions of the first of `worlds` (the others are checked
/// against it when their envs are made).
fn shape(worlds: &[Arc<dyn World>]) -> Result<(usize, usize), RlError> {
    worlds
        .first()
        .map(|w| (w.spec().obs_dim, w.spec().act_dim))
        .ok_or_else(|| RlError::Config("a run needs at least one env".into()))
}

impl Learner for Ppo {
    fn train_update(&mut self) -> UpdateLog {
        Ppo::train_update(self)
    }

    fn update(&self) -> usize {
        self.update
    }

    fn num_updates(&self) -> usize {
        Ppo::num_updates(self)
    }

    fn steps(&self) -> u64 {
        self.steps
    }

    fn save_state(&self, mut meta: BTreeMap<String, String>, path: &Path) -> Result<(), RlError> {
        let adam = self.opt.state();
        let moments = run::adam_store("adam", Some(&adam), &run::shapes(&self.ac.vs));
        meta.insert("adam_step".into(), adam.step.to_string());
        meta.insert("obs_norm".into(), run::to_json(&self.obs_norm));
        meta.insert("rewards".into(), run::to_json(&self.rewards));
        funnel_models::checkpoint::save_many(&[&self.ac.vs, &moments], path, &meta).map_err(
            |source| RlError::Save {
                path: path.to_path_buf(),
                source,
            },
        )
    }

    fn save_policy(&self, meta: &BTreeMap<String, String>, path: &Path) -> Result<(), RlError> {
        crate::policy::save_gaussian(&self.ac, &self.obs_norm, meta, path)
    }
}

/// What the reward of an adversarial learner is computed from: the rollout, the observation
/// normaliser it was normalised with and the update's number (1-based); it returns one reward
/// per row and numbers for the update's log.
pub type RewardFn<'a> =
    dyn FnMut(&Rollout, &ObsNormalizer, usize) -> (Vec<f32>, BTreeMap<String, f64>) + 'a;

/// A rollout before its rewards: `num_steps` steps of every env, row `t * envs + i` for env
/// `i` at step `t`.
pub struct Rollout {
    pub rows: usize,
    pub envs: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// The observations acted on, normalised as the policy saw them.
    pub obs: Vec<f32>,
    /// The actions taken (drawn from the Gaussian, not clipped).
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    /// The envs' own rewards.
    pub env_rewards: Vec<f64>,
    /// The step ended its episode inside the task (a fall).
    pub terminated: Vec<bool>,
    /// The step ended its episode (terminated or truncated by the horizon).
    pub dones: Vec<bool>,
    /// The value of the observation a truncated episode ended in (0 elsewhere).
    final_values: Vec<f32>,
    next_values: Vec<f32>,
    /// The world of each env (`world[i]` for env `i`).
    pub world: Vec<usize>,
    /// The episodes that ended during the rollout.
    pub episodes: Vec<Episode>,
}

/// A rollout's samples, row `t * num_envs + i` for env `i` at step `t`.
struct Batch {
    rows: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}
