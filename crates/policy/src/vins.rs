//! VINS: Value Iteration with Negative Sampling (Luo et al. 2020), the paper's baseline.
//!
//! ```text
//! 1. value function V on the demos (every transition `repeat` times), `value_epochs` passes:
//!      target(s)   = r + (1 - done) * gamma * V_target(s')        (r = goal_reward at the goal)
//!      negatives   = n_perturb copies s + mask * eps * std_demo_obs, labelled
//!                    target(s) - ns_coef * ||mask * eps|| / ||mask||        (eps ~ N(0, I))
//!      interpolate = n_interpolations points t*s + (1-t)*s', labelled t*target + (1-t)*(target+1)
//!      (inputs normalised by the demo mean/std, clipped to +-5; target net by Polyak tau)
//! 2. a BC prior: the policy network trained as BC (the same gradient steps as BC and BMIL)
//! 3. a dynamics model f(s, a) -> normalised s' - s, `model_epochs` passes, RMSE loss
//! 4. acting: candidates pi_BC(s) + alpha * U(-1, 1)^d (clipped; the prior itself is one of
//!    them), pick argmax_a V(s + f(s, a))
//! ```
//!
//! The interpolation labels (`target + 1` at s') follow the reference implementation.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use funnel_core::seed::{self, Rng};
use funnel_envs::{ActError, Actor, Batch};
use funnel_models::checkpoint::{self, CheckpointError};
use funnel_models::policy::PolicyNet;
use funnel_models::random::{init_var_store, normal, uniform};
use funnel_models::tensor::{matrix, rows, scalar, to_vec};
use funnel_models::vins::{DeltaNet, Normalizer, ValueNet};
use rand::seq::SliceRandom;

use funnel_models::adam::Adam;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::data::DemoTensors;
use crate::resume::{Part, Saver, Stage, policy_parts};
use crate::{
    EpochLog, Policy, PolicyShape, TrainError, TrainInput, TrainLog, Trained, Trainer, elapsed,
};
use funnel_config::{ExperimentConfig, PolicyConfig, VinsConfig};

pub struct Vins {
    policy: PolicyConfig,
    /// The demo actions the policy learns (`[demos] labels`).
    labels: funnel_config::DemoLabels,
    vins: VinsConfig,
}

impl Vins {
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            labels: cfg.demos.labels,
            vins: cfg.vins.clone().unwrap_or_default(),
        }
    }
}

/// The phase of a training state in the BC prior's epochs (the value function trained).
const PRIOR_PHASE: &str = "prior";

/// Normalised value-net inputs are clipped to +-this.
const OBS_CLIP: f64 = 5.0;

/// Rows (states x candidates) scored per forward pass when acting.
const ACT_ROWS: usize = 2048;

/// The three trained networks of VINS and their var stores.
struct Networks {
    value_vs: VarStore,
    value: ValueNet,
    bc_vs: VarStore,
    bc: PolicyNet,
    delta_vs: VarStore,
    delta: DeltaNet,
}

/// The acting part of VINS: BC prior, dynamics model, value function and their normalisers.
pub struct VinsPolicy {
    /// value, BC prior, dynamics
    stores: [VarStore; 3],
    bc: PolicyNet,
    value: ValueNet,
    delta: DeltaNet,
    obs_norm: Normalizer,
    delta_norm: Normalizer,
    candidates: usize,
    alpha: f64,
    obs_dim: usize,
    act_dim: usize,
    rng: Rng,
}

impl VinsPolicy {
    /// V(s + f(s, a)) for every row pair.
    pub fn lookahead_value(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        tch::no_grad(|| {
            let next = obs + self.delta_norm.inverse(&self.delta.forward(obs, act));
            self.value.forward(&self.obs_norm.transform(&next))
        })
    }

    /// The BC prior's actions.
    pub fn prior(&self, obs: &Tensor) -> Tensor {
        tch::no_grad(|| self.bc.act(obs))
    }

    /// VINS's actions for `obs` (`[n, obs_dim]`): the best of the candidates by lookahead value.
    pub fn select(&mut self, obs: &Tensor) -> Tensor {
        let n = obs.size()[0];
        let k = self.candidates as i64;
        let d = self.act_dim as i64;
        let prior = self.prior(obs);
        let noise = uniform(&mut self.rng, &[n, k, d], -1.0, 1.0) * self.alpha;
        // candidate 0 is the prior itself: the choice never does worse than BC by V
        let noise = noise.index_fill(1, &Tensor::from_slice(&[0i64]), 0.0);
        let cand = (prior.unsqueeze(1) + noise)
            .clamp(-1.0, 1.0)
            .reshape([n * k, d]);
        let rep = obs
            .unsqueeze(1)
            .expand([n, k, self.obs_dim as i64], false)
            .reshape([n * k, self.obs_dim as i64]);
        let values = self.lookahead_value(&rep, &cand).reshape([n, k]);
        let best = values.argmax(1, false);
        let idx = Tensor::arange(n, (Kind::Int64, Device::Cpu)) * k + best;
        cand.index_select(0, &idx)
    }
}

impl Policy for VinsPolicy {
    fn save(
        &self,
        path: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        let mut meta = metadata.clone();
        for (name, t) in [
            ("obs_mean", &self.obs_norm.mean),
            ("obs_std", &self.obs_norm.std),
            ("delta_mean", &self.delta_norm.mean),
            ("delta_std", &self.delta_norm.std),
        ] {
            meta.insert(format!("vins_{name}"), format!("{:?}", to_vec(t)));
        }
        checkpoint::save_many(
            &[&self.stores[0], &self.stores[1], &self.stores[2]],
            path,
            &meta,
        )
    }
}

impl Actor for VinsPolicy {
    fn name(&self) -> &str {
        "vins"
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols != self.obs_dim {
            return Err(format!(
                "VINS expects {} observation columns, got {}",
                self.obs_dim, obs.cols
            )
            .into());
        }
        // candidates x states rows per forward pass: activations of ~2,048 rows stay in cache
        // (a point-maze VINS evaluation ran 1.68x faster on one core than with 65,536-row
        // passes; the noise stream, drawn in state order, does not depend on the chunk size)
        let chunk = (ACT_ROWS / self.candidates.max(1)).max(1);
        let mut out = Vec::with_capacity(obs.rows * self.act_dim);
        for start in (0..obs.rows).step_by(chunk) {
            let end = (start + chunk).min(obs.rows);
            let x = matrix(
                &obs.data[start * obs.cols..end * obs.cols],
                end - start,
                obs.cols,
            );
            out.extend(to_vec(&self.select(&x)));
        }
        Ok(Batch {
            rows: obs.rows,
            cols: self.act_dim,
            data: out,
        })
    }
}

/// `[1.5, -2e-6]` (the `Debug` text of a `Vec<f32>`, exact for every f32) back to numbers.
fn parse_list(text: &str) -> Option<Vec<f32>> {
    let inner = text.trim().strip_prefix('[')?.strip_suffix(']')?.trim();
    if inner.is_empty() {
        return Some(Vec::new());
    }
    inner.split(',').map(|x| x.trim().parse().ok()).collect()
}

/// (target, source) tensor pairs of two var stores with the same variables, paired by name once.
fn paired_variables(target: &VarStore, source: &VarStore) -> Vec<(Tensor, Tensor)> {
    let src = source.variables();
    target
        .variables()
        .into_iter()
        .filter_map(|(name, t)| src.get(&name).map(|s| (t, s.shallow_clone())))
        .collect()
}

/// Polyak update `t <- (1 - tau) t + tau s` of every pair.
fn soft_update(pairs: &mut [(Tensor, Tensor)], tau: f64) {
    tch::no_grad(|| {
        for (t, s) in pairs.iter_mut() {
            let _ = t.lerp_(&*s, tau);
        }
    });
}

impl Trainer for Vins {
    fn name(&self) -> &'static str {
        "vins"
    }

    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let (policy, log) = self.train(input, progress)?;
        Ok(Trained {
            policy: Box::new(policy),
            log,
        })
    }

    fn restore(&self, shape: &PolicyShape, path: &Path) -> Result<Box<dyn Policy>, TrainError> {
        Ok(Box::new(self.restore_vins(shape, path)?))
    }
}

impl Vins {
    /// Trains and returns the concrete VINS policy (for inspection and tests).
    pub fn fit_vins(&self, input: &TrainInput) -> Result<VinsPolicy, TrainError> {
        self.train(input, &mut |_| {}).map(|(p, _)| p)
    }

    /// The VINS policy that a `fit` of this config saved at `path`: the three networks, the
    /// normalisers (from the checkpoint's metadata) and the acting noise stream of the seed.
    pub fn restore_vins(&self, shape: &PolicyShape, path: &Path) -> Result<VinsPolicy, TrainError> {
        let m = shape;
        let obs_dim = m.obs_dim as i64;
        let mut nets = self.networks(shape);
        checkpoint::load(&mut nets.value_vs, path)?;
        checkpoint::load(&mut nets.bc_vs, path)?;
        let meta = checkpoint::load(&mut nets.delta_vs, path)?;
        let stat = |name: &str| -> Result<Tensor, TrainError> {
            let key = format!("vins_{name}");
            let bad = |what: &str| TrainError::CheckpointMetadata {
                path: path.to_path_buf(),
                key: key.clone(),
                problem: what.to_string(),
            };
            let text = meta.get(&key).ok_or_else(|| bad("is missing"))?;
            let values = parse_list(text).ok_or_else(|| bad("is not a list of numbers"))?;
            if values.len() != m.obs_dim {
                return Err(bad(&format!(
                    "has {} values, the observations have {}",
                    values.len(),
                    m.obs_dim
                )));
            }
            Ok(Tensor::from_slice(&values).view([1, obs_dim]))
        };
        let obs_norm = Normalizer {
            mean: stat("obs_mean")?,
            std: stat("obs_std")?,
            clip: Some(OBS_CLIP),
        };
        let delta_norm = Normalizer {
            mean: stat("delta_mean")?,
            std: stat("delta_std")?,
            clip: None,
        };
        Ok(self.acting_policy(shape, nets, [obs_norm, delta_norm]))
    }

    /// The value net, BC prior and dynamics net of this config, freshly built, each in its own
    /// var store (so that each optimizer touches only its own network).
    fn networks(&self, shape: &PolicyShape) -> Networks {
        let m = shape;
        let (obs_dim, act_dim) = (m.obs_dim as i64, m.act_dim as i64);
        let value_vs = VarStore::new(Device::Cpu);
        let value = ValueNet::new(
            &(value_vs.root() / "value"),
            obs_dim,
            &self.vins.value_hidden,
        );
        let bc_vs = VarStore::new(Device::Cpu);
        let bc = PolicyNet::new(
            &(bc_vs.root() / "policy"),
            obs_dim,
            act_dim,
            &self.policy.hidden,
            funnel_models::policy::Head::of(&self.policy),
        );
        let delta_vs = VarStore::new(Device::Cpu);
        let delta = DeltaNet::new(
            &(delta_vs.root() / "dynamics"),
            obs_dim,
            act_dim,
            &self.vins.model_hidden,
        );
        Networks {
            value_vs,
            value,
            bc_vs,
            bc,
            delta_vs,
            delta,
        }
    }

    /// The acting policy from trained or restored networks (value, BC prior, dynamics) and
    /// normalisers (observations, deltas), the seed's acting noise stream.
    fn acting_policy(
        &self,
        shape: &PolicyShape,
        nets: Networks,
        [obs_norm, delta_norm]: [Normalizer; 2],
    ) -> VinsPolicy {
        let stores = [nets.value_vs, nets.bc_vs, nets.delta_vs];
        let m = shape;
        VinsPolicy {
            stores,
            bc: nets.bc,
            value: nets.value,
            delta: nets.delta,
            obs_norm,
            delta_norm,
            candidates: self.vins.candidates,
            alpha: self.vins.alpha,
            obs_dim: m.obs_dim,
            act_dim: m.act_dim,
            rng: seed::rng(seed::derive(shape.seed, "vins-act")),
        }
    }

    fn train(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<(VinsPolicy, TrainLog), TrainError> {
        let v = &self.vins;
        let m = &input.demos.meta;
        v.validate(Some(m.obs_dim))
            .map_err(|source| TrainError::Config {
                section: "vins",
                source,
            })?;
        let demos = DemoTensors::with_labels(input.demos, self.labels)?;
        let n = demos.n;

        let nets = self.networks(&input.shape());
        let mut init = seed::rng(seed::derive(input.seed, "vins-init"));
        for vs in [&nets.value_vs, &nets.bc_vs, &nets.delta_vs] {
            init_var_store(vs, &mut init);
        }
        let mut log = TrainLog::new("vins");
        let mut order: Vec<usize> = (0..n * v.repeat.max(1)).map(|i| i % n).collect();
        let mut popt = Adam::new(&nets.bc_vs, self.policy.lr, 0.0);
        let mut batches = seed::rng(seed::derive(input.seed, "batches"));
        // what the prior's epochs carry besides the prior: the value net and the shuffle order
        // (the dynamics phase goes on shuffling it)
        let mut saver = Saver::new(input.checkpoint);
        let saved = saver.saved()?;
        let mut prior_start = 0;
        if let Some(saved) = &saved {
            saved.expect_phase(&[PRIOR_PHASE])?;
            saved.restore(
                &mut policy_parts(&nets.bc_vs, &mut popt, &mut batches),
                &mut [
                    Part::Vars("value", &nets.value_vs),
                    Part::Indices("order", &mut order),
                ],
            )?;
            log = saved.log();
            prior_start = saved.stage.epoch;
        } else {
            self.train_value(input, &demos, &nets, &mut order, &mut log)?;
            saver.boundary(
                Stage::new(PRIOR_PHASE, 0),
                &log,
                &mut policy_parts(&nets.bc_vs, &mut popt, &mut batches),
                &mut [
                    Part::Vars("value", &nets.value_vs),
                    Part::Indices("order", &mut order),
                ],
            )?;
        }

        // 2. the BC prior: the same policy steps as BC and BMIL
        crate::supervised_epochs(
            &nets.bc,
            &nets.bc_vs,
            &mut popt,
            &demos.pairs(),
            &self.policy,
            &mut batches,
            prior_start..self.policy.epochs,
            progress,
            &mut log,
            (
                &mut saver,
                PRIOR_PHASE,
                &mut [
                    Part::Vars("value", &nets.value_vs),
                    Part::Indices("order", &mut order),
                ],
            ),
        )?;

        // 3. the dynamics model on normalised deltas
        let deltas = &demos.next_obs - &demos.obs;
        let delta_norm = Normalizer::fit(&deltas, None);
        let target_delta = delta_norm.transform(&deltas);
        let mut mopt = Adam::new(&nets.delta_vs, v.model_lr, v.model_weight_decay);
        let mut mrng = seed::rng(seed::derive(input.seed, "vins-model"));
        let t0 = Instant::now();
        let (mut msum, mut msteps) = (0.0, 0);
        for epoch in 0..v.model_epochs {
            order.shuffle(&mut mrng);
            for chunk in order.chunks(v.model_batch_size) {
                let pred = nets
                    .delta
                    .forward(&rows(&demos.obs, chunk), &rows(&demos.act, chunk));
                let loss = (pred - rows(&target_delta, chunk))
                    .square()
                    .mean_dim([1i64].as_slice(), false, Kind::Float)
                    .sqrt()
                    .mean(Kind::Float);
                let lv = crate::finite(scalar(&loss), epoch, msteps)?;
                mopt.backward_step_clip_norm(&loss, v.max_grad_norm);
                msum += lv;
                msteps += 1;
            }
        }
        log.record_phase(
            "dynamics",
            v.model_epochs,
            msteps,
            msum / msteps.max(1) as f64,
            elapsed(t0),
        );

        let obs_norm = Normalizer::fit(&demos.obs, Some(OBS_CLIP));
        let policy = self.acting_policy(&input.shape(), nets, [obs_norm, delta_norm]);
        Ok((policy, log))
    }

    /// Phase 1: the value function with negative sampling and interpolation (shuffling
    /// `order` as it goes).
    fn train_value(
        &self,
        input: &TrainInput,
        demos: &DemoTensors,
        nets: &Networks,
        order: &mut [usize],
        log: &mut TrainLog,
    ) -> Result<(), TrainError> {
        let v = &self.vins;
        let m = &input.demos.meta;
        let obs_dim = m.obs_dim as i64;
        let done = Tensor::from_slice(
            &input
                .demos
                .done
                .iter()
                .map(|&d| if d { 1f32 } else { 0.0 })
                .collect::<Vec<_>>(),
        );
        let reward = &done * v.goal_reward;
        let obs_norm = Normalizer::fit(&demos.obs, Some(OBS_CLIP));
        let obs_std = demos.obs.std_dim([0i64].as_slice(), false, true);
        let mut mask = vec![0f32; m.obs_dim];
        for &i in &v.perturb_dims {
            mask[i] = v.perturb_scale as f32;
        }
        let mask = Tensor::from_slice(&mask).view([1, obs_dim]);
        let mask_norm = scalar(&mask.norm()).max(1e-6);
        let mut target_vs = VarStore::new(Device::Cpu);
        let target = ValueNet::new(&(target_vs.root() / "value"), obs_dim, &v.value_hidden);
        target_vs.copy(&nets.value_vs)?;
        let mut rng = seed::rng(seed::derive(input.seed, "vins-value"));
        let mut vopt = Adam::new(&nets.value_vs, v.value_lr, 0.0);
        let mut polyak = paired_variables(&target_vs, &nets.value_vs);
        let t0 = Instant::now();
        let mut loss_sum = 0.0;
        let mut steps = 0;
        for epoch in 0..v.value_epochs {
            order.shuffle(&mut rng);
            for chunk in order.chunks(v.value_batch_size) {
                let (s, s2) = (rows(&demos.obs, chunk), rows(&demos.next_obs, chunk));
                let (r, d) = (rows(&reward, chunk), rows(&done, chunk));
                let tgt = tch::no_grad(|| {
                    &r + (1.0 - &d) * v.gamma * target.forward(&obs_norm.transform(&s2))
                });
                let b = chunk.len() as i64;
                let (mut xs, mut ys) = (Vec::new(), Vec::new());
                for _ in 0..v.n_perturb {
                    let eps = normal(&mut rng, &[b, obs_dim]) * &mask;
                    let dist = eps.norm_scalaropt_dim(2.0, [1i64].as_slice(), false) / mask_norm;
                    xs.push(&s + &eps * &obs_std);
                    ys.push(&tgt - dist * v.ns_coef);
                }
                for _ in 0..v.n_interpolations {
                    let t = f64::from(uniform(&mut rng, &[1], 0.0, 1.0).double_value(&[0]) as f32);
                    xs.push(&s * t + &s2 * (1.0 - t));
                    ys.push(&tgt * t + (&tgt + 1.0) * (1.0 - t));
                }
                let (x, y) = (Tensor::cat(&xs, 0), Tensor::cat(&ys, 0));
                let loss = (nets.value.forward(&obs_norm.transform(&x)) - y)
                    .square()
                    .mean(Kind::Float);
                let lv = crate::finite(scalar(&loss), epoch, steps)?;
                vopt.backward_step(&loss);
                soft_update(&mut polyak, v.tau);
                loss_sum += lv;
                steps += 1;
            }
        }
        log.record_phase(
            "value",
            v.value_epochs,
            steps,
            loss_sum / steps.max(1) as f64,
            elapsed(t0),
        );
        Ok(())
    }
}
