//! Many episodes stepped together: each env steps on its own thread of the rayon pool, ended
//! episodes restart at once from a fresh S_0 start, and every episode's raw return, length and
//! success are recorded. The envs are of one world, or of several worlds of one observation
//! and action shape (one policy in several dynamics, [`VecEnv::mixed`]).
//!
//! Starts are seeded per env and per episode (`derive(seed, "starts", env)`, then the episode
//! number), so a run's episodes do not depend on how steps were split between threads.

use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::{Env, World};
use rayon::prelude::*;

/// An episode that ended during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// The sum of the env's rewards.
    pub ret: f64,
    pub length: usize,
    pub success: bool,
    /// Ended inside the task (a fall), not by the horizon.
    pub terminated: bool,
}

/// What one step of every env gives.
#[derive(Debug, Clone, Default)]
pub struct VecStep {
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    /// The horizon ended the episode; `final_obs[i]` is the observation it ended in.
    pub truncated: Vec<bool>,
    pub final_obs: Vec<Option<Vec<f32>>>,
    /// Episodes that ended in this step.
    pub episodes: Vec<Episode>,
}

struct Slot {
    /// Index into `VecEnv::worlds`.
    world: usize,
    env: Box<dyn Env>,
    obs: Vec<f32>,
    ret: f64,
    episode: u64,
    seed: u64,
}

/// Envs of one or more worlds, stepped together.
pub struct VecEnv {
    worlds: Vec<Arc<dyn World>>,
    slots: Vec<Slot>,
    obs_dim: usize,
    act_dim: usize,
}

/// Worlds that one policy cannot act in together.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("env '{env}' has {got}, env '{first}' has {want}: one policy cannot act in both")]
pub struct ShapeMismatch {
    pub first: String,
    pub env: String,
    pub want: String,
    pub got: String,
}

impl VecEnv {
    /// `n` envs, each reset to its first start; `label` separates the streams of different
    /// uses of one seed (training, a resumed run).
    pub fn new(world: Arc<dyn World>, n: usize, run_seed: u64, label: &str) -> Self {
        Self::build(vec![world], n, run_seed, label)
    }

    /// `per_world` envs of each world (envs `w * per_world ..` are of world `w`), seeded as
    /// [`VecEnv::new`] seeds its envs, by their index.
    pub fn mixed(
        worlds: Vec<Arc<dyn World>>,
        per_world: usize,
        run_seed: u64,
        label: &str,
    ) -> Result<Self, ShapeMismatch> {
        if let Some(first) = worlds.first() {
            let a = first.spec();
            for w in &worlds[1..] {
                let b = w.spec();
                if (a.obs_dim, a.act_dim) != (b.obs_dim, b.act_dim) {
                    let shape = |s: &funnel_envs::EnvSpec| {
                        format!(
                            "{} observation and {} action components",
                            s.obs_dim, s.act_dim
                        )
                    };
                    return Err(ShapeMismatch {
                        first: a.id.clone(),
                        env: b.id.clone(),
                        want: shape(a),
                        got: shape(b),
                    });
                }
            }
        }
        Ok(Self::build(worlds, per_world, run_seed, label))
    }

    fn build(worlds: Vec<Arc<dyn World>>, per_world: usize, run_seed: u64, label: &str) -> Self {
        let (obs_dim, act_dim) = worlds
            .first()
            .map_or((0, 0), |w| (w.spec().obs_dim, w.spec().act_dim));
        let slots = (0..worlds.len() * per_world)
            .map(|i| {
                let world = i / per_world.max(1);
                let mut slot = Slot {
                    world,
                    env: worlds[world].make_env(),
                    obs: Vec::new(),
                    ret: 0.0,
                    episode: 0,
                    seed: seed::derive_indexed(run_seed, label, i as u64),
                };
                restart(worlds[world].as_ref(), &mut slot);
                slot
            })
            .collect();
        Self {
            worlds,
            slots,
            obs_dim,
            act_dim,
        }
    }

    /// The world env `i` is of (its index among the worlds given).
    pub fn world_of(&self, i: usize) -> usize {
        self.slots[i].world
    }

    pub fn worlds(&self) -> &[Arc<dyn World>] {
        &self.worlds
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The current observation of every env, row after row.
    pub fn observations(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.slots.len() * self.obs_dim);
        for s in &self.slots {
            out.extend_from_slice(&s.obs);
        }
        out
    }

    /// Steps env `i` with row `i` of `actions`; envs whose episode ended restart.
    pub fn step(&mut self, actions: &[f32]) -> VecStep {
        let act_dim = self.act_dim();
        assert_eq!(
            actions.len(),
            self.slots.len() * act_dim,
            "one action row per env"
        );
        let worlds = &self.worlds;
        let one = |(slot, a): (&mut Slot, &[f32])| {
            let step = slot.env.step(a);
            slot.ret += step.reward;
            let mut ended = None;
            let mut final_obs = None;
            if step.done {
                ended = Some(Episode {
                    ret: slot.ret,
                    length: slot.env.t(),
                    success: step.success,
                    terminated: step.terminated,
                });
                if step.truncated() {
                    final_obs = Some(step.obs);
                }
                restart(worlds[slot.world].as_ref(), slot);
            } else {
                slot.obs = step.obs;
            }
            (step.reward, step.terminated, final_obs, ended)
        };
        let results: Vec<_> = if self.slots.len() > 1 {
            self.slots
                .par_iter_mut()
                .zip(actions.par_chunks(act_dim))
                .map(one)
                .collect()
        } else {
            self.slots
                .iter_mut()
                .zip(actions.chunks(act_dim))
                .map(one)
                .collect()
        };
        let mut out = VecStep::default();
        for (reward, terminated, final_obs, ended) in results {
            out.rewards.push(reward);
            out.terminated.push(terminated);
            out.truncated.push(final_obs.is_some());
            out.final_obs.push(final_obs);
            out.episodes.extend(ended);
        }
        out
    }
}

/// Puts `slot` at the start of its next episode.
fn restart(world: &dyn World, slot: &mut Slot) {
    let mut rng = seed::rng(seed::derive_indexed(slot.seed, "episode", slot.episode));
    let start = world.sample_train_start(&mut rng);
    slot.obs = slot.env.reset(&start);
    slot.ret = 0.0;
    slot.episode += 1;
}
