//! BC with a recurrent policy (`[policy.recurrent]`, robomimic's BC-RNN): the policy learns
//! from windows of `sequence` consecutive demo steps, run from a zero state; acting, every
//! episode keeps its own recurrent state (from [`Actor::episodes`]) and starts it afresh every
//! `sequence` steps, as robomimic resets its rollouts' hidden state.
//!
//! A window that would run past its episode's end is padded with the episode's last step, and
//! the padding takes no part in the loss.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use funnel_config::{PolicyConfig, RecurrentConfig};
use funnel_core::seed::{self, Rng};
use funnel_envs::{ActError, Actor, Batch, EpisodeRows};
use funnel_models::checkpoint::{self, CheckpointError};
use funnel_models::policy::Head;
use funnel_models::random::init_var_store;
use funnel_models::recurrent::{RecurrentNet, State, init_recurrent};
use funnel_models::tensor::{matrix, scalar, to_vec};
use rand::Rng as _;
use tch::nn::VarStore;
use tch::{Device, Tensor};

use crate::data::DemoTensors;
use crate::resume::{Saver, Stage, policy_parts};
use crate::{EpochLog, TrainError, TrainInput, TrainLog, Trained};

/// A recurrent policy network and the state of each episode it is acting in.
pub struct RecurrentPolicy {
    name: String,
    pub vs: VarStore,
    pub net: RecurrentNet,
    cfg: RecurrentConfig,
    obs_dim: usize,
    act_dim: usize,
    /// Per episode id of the current `run_episodes` call: its state and steps taken.
    episodes: Vec<Option<(State, usize)>>,
    /// The episodes of the next `act`'s rows.
    rows: Vec<usize>,
}

impl RecurrentPolicy {
    /// A freshly initialised policy with weights drawn from `rng`.
    pub fn new(
        name: &str,
        obs_dim: usize,
        act_dim: usize,
        policy: &PolicyConfig,
        cfg: RecurrentConfig,
        rng: &mut Rng,
    ) -> Self {
        let vs = VarStore::new(Device::Cpu);
        let net = RecurrentNet::new(
            &(vs.root() / "policy"),
            cfg.cell,
            obs_dim as i64,
            act_dim as i64,
            cfg.layers as i64,
            cfg.hidden as i64,
            &policy.hidden,
            Head::of(policy),
        );
        init_var_store(&vs, rng);
        init_recurrent(&vs, cfg.hidden as i64, rng);
        Self {
            name: name.to_string(),
            vs,
            net,
            cfg,
            obs_dim,
            act_dim,
            episodes: Vec::new(),
            rows: Vec::new(),
        }
    }

    pub fn load(&mut self, path: &Path) -> Result<BTreeMap<String, String>, CheckpointError> {
        checkpoint::load(&mut self.vs, path)
    }
}

impl crate::Policy for RecurrentPolicy {
    fn save(
        &self,
        path: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), CheckpointError> {
        checkpoint::save(&self.vs, path, metadata)
    }
}

impl Actor for RecurrentPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn episodes(&mut self, rows: &EpisodeRows<'_>) {
        self.rows.clear();
        self.rows.extend_from_slice(rows.episode);
        for (&e, &first) in rows.episode.iter().zip(rows.first) {
            if e >= self.episodes.len() {
                self.episodes.resize_with(e + 1, || None);
            }
            if first {
                self.episodes[e] = None;
            }
        }
    }

    /// Rows of episodes announced by [`Actor::episodes`] carry their state on; any other call
    /// acts on each row from a fresh state.
    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        if obs.cols != self.obs_dim {
            return Err(format!(
                "policy '{}' expects {} observation columns, got {}",
                self.name, self.obs_dim, obs.cols
            )
            .into());
        }
        let x = matrix(&obs.data, obs.rows, obs.cols);
        let tracked = self.rows.len() == obs.rows;
        let zero = self.net.zero_state(1);
        let sequence = self.cfg.sequence;
        let states: Vec<&State> = (0..obs.rows)
            .map(|r| {
                let kept = tracked
                    .then(|| self.episodes[self.rows[r]].as_ref())
                    .flatten()
                    .filter(|(_, steps)| steps % sequence != 0);
                kept.map_or(&zero, |(s, _)| s)
            })
            .collect();
        let state = State::stack(&states);
        let (a, next) = tch::no_grad(|| {
            let (features, next) = self.net.step(&x, &state);
            (self.net.head.act(&features), next)
        });
        if tracked {
            for r in 0..obs.rows {
                let e = self.rows[r];
                let steps = self.episodes[e].as_ref().map_or(0, |(_, n)| *n);
                self.episodes[e] = Some((next.row(r as i64), steps + 1));
            }
        }
        self.rows.clear();
        Ok(Batch {
            rows: obs.rows,
            cols: self.act_dim,
            data: to_vec(&a),
        })
    }
}

/// Row indices of `batch` windows of `len` steps, each starting at a uniformly drawn demo
/// step and padded with its episode's last step; and which of them count (`[batch * len]`).
fn windows(episode_end: &[usize], batch: usize, len: usize, rng: &mut Rng) -> (Vec<i64>, Vec<i64>) {
    let n = episode_end.len();
    let mut index = Vec::with_capacity(batch * len);
    let mut valid = Vec::with_capacity(batch * len);
    for b in 0..batch {
        let start = rng.random_range(0..n);
        let end = episode_end[start];
        for t in 0..len {
            let row = start + t;
            if row < end {
                valid.push((b * len + t) as i64);
                index.push(row as i64);
            } else {
                index.push((end - 1) as i64);
            }
        }
    }
    (index, valid)
}

/// BC of a recurrent policy on the demos: `epochs` x `steps_per_epoch` steps of `batch_size`
/// windows.
pub(crate) fn fit(
    name: &str,
    policy: &PolicyConfig,
    cfg: RecurrentConfig,
    labels: funnel_config::DemoLabels,
    input: &TrainInput,
    progress: &mut dyn FnMut(&EpochLog),
) -> Result<Trained, TrainError> {
    let demos = DemoTensors::with_labels(input.demos, labels)?;
    let m = &input.demos.meta;
    let mut init = seed::rng(seed::derive(input.seed, "policy-init"));
    let net = RecurrentPolicy::new(name, m.obs_dim, m.act_dim, policy, cfg, &mut init);
    let mut opt = funnel_models::adam::Adam::new(&net.vs, policy.lr, 0.0);
    // the end (exclusive) of the episode of every demo row
    let episode_end = crate::data::episode_ends(&input.demos.episode);
    let mut rng = seed::rng(seed::derive(input.seed, "batches"));
    let mut log = TrainLog::new(name);
    let mut saver = Saver::new(input.checkpoint);
    let mut start = 0;
    if let Some(saved) = saver.saved()? {
        saved.expect_phase(&[crate::POLICY_PHASE])?;
        saved.restore(&mut policy_parts(&net.vs, &mut opt, &mut rng), &mut [])?;
        log = saved.log();
        start = saved.stage.epoch;
    }
    let od = m.obs_dim as i64;
    let (b, t) = (policy.batch_size, cfg.sequence);
    for epoch in start..policy.epochs {
        let started = Instant::now();
        let mut total = 0.0;
        for step in 0..policy.steps_per_epoch {
            let (index, valid) = windows(&episode_end, b, t, &mut rng);
            let index = Tensor::from_slice(&index);
            let valid = Tensor::from_slice(&valid);
            let obs = demos
                .obs
                .index_select(0, &index)
                .view([b as i64, t as i64, od]);
            let act = demos.labels.index_select(0, &index).index_select(0, &valid);
            let features = net.net.features(&obs).reshape([-1, cfg.hidden as i64]);
            let loss = net.net.head.loss(&features.index_select(0, &valid), &act);
            let value = scalar(&loss);
            let value = crate::finite(value, epoch, step)?;
            opt.backward_step(&loss);
            total += value;
        }
        let e = EpochLog {
            epoch,
            epochs: policy.epochs,
            policy_loss: total / policy.steps_per_epoch as f64,
            policy_steps: policy.steps_per_epoch,
            seconds: crate::elapsed(started),
            ..Default::default()
        };
        progress(&e);
        log.push(e);
        saver.boundary(
            Stage::new(crate::POLICY_PHASE, epoch + 1),
            &log,
            &mut policy_parts(&net.vs, &mut opt, &mut rng),
            &mut [],
        )?;
    }
    Ok(Trained {
        policy: Box::new(net),
        log,
    })
}

/// A saved recurrent policy of `shape`.
pub(crate) fn restore(
    name: &str,
    policy: &PolicyConfig,
    cfg: RecurrentConfig,
    shape: &crate::PolicyShape,
    path: &Path,
) -> Result<Box<dyn crate::Policy>, TrainError> {
    // the initial weights are overwritten by the checkpoint's
    let mut rng = seed::rng(0);
    let mut p = RecurrentPolicy::new(name, shape.obs_dim, shape.act_dim, policy, cfg, &mut rng);
    p.load(path)?;
    Ok(Box::new(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Trainer as _;
    use funnel_experts::demos::{DemoMeta, DemoSet};

    /// A task that needs memory: each episode shows a cue (+1 or -1) at its first step only,
    /// then zeros; the action at every step is the cue.
    fn cue_demos(episodes: usize, len: usize) -> DemoSet {
        let mut set = DemoSet {
            meta: DemoMeta {
                env: "cue".into(),
                config_hash: "h".into(),
                seed: 0,
                expert: "x".into(),
                code_version: "v".into(),
                obs_dim: 2,
                act_dim: 1,
                episodes,
            },
            obs: Vec::new(),
            act: Vec::new(),
            next_obs: Vec::new(),
            done: Vec::new(),
            episode: Vec::new(),
            intended: None,
        };
        for e in 0..episodes {
            let cue = if e % 2 == 0 { 0.8 } else { -0.8 };
            for t in 0..len {
                // the cue, and a step counter
                let o = [if t == 0 { cue } else { 0.0 }, t as f32 / len as f32];
                set.obs.extend(o);
                set.next_obs.extend(o);
                set.act.push(cue);
                set.done.push(t + 1 == len);
                set.episode.push(e as i64);
            }
        }
        set
    }

    /// The mean |action - cue| over fresh episodes acted step by step as `run_episodes` does.
    fn cue_error(policy: &mut dyn Actor, len: usize) -> f64 {
        let cues = [0.8f32, -0.8];
        let mut err = 0.0;
        for t in 0..len {
            policy.episodes(&EpisodeRows {
                episode: &[0, 1],
                first: &[t == 0, t == 0],
            });
            let rows: Vec<[f32; 2]> = cues
                .iter()
                .map(|&c| [if t == 0 { c } else { 0.0 }, t as f32 / len as f32])
                .collect();
            let a = policy.act(&Batch::from_rows(2, &rows)).expect("act");
            err += a
                .data
                .iter()
                .zip(cues)
                .map(|(a, c)| f64::from((a - c).abs()))
                .sum::<f64>();
        }
        err / (2 * len) as f64
    }

    #[test]
    fn a_recurrent_policy_remembers_what_the_mlp_cannot_see() {
        let len = 8;
        let demos = cue_demos(8, len);
        let input = TrainInput {
            demos: &demos,
            obs_low: vec![f32::MIN; 2],
            obs_high: vec![f32::MAX; 2],
            seed: 5,
            checkpoint: None,
            goal: None,
        };
        let mut cfg = funnel_config::ExperimentConfig::parse(
            "method = \"bc\"\nenv = \"cue\"\n[demos]\nepisodes = 8\n[policy]\nhidden = [32]\nbatch_size = 16\nepochs = 30\nsteps_per_epoch = 20\nlr = 3e-3\n",
            Path::new("cue.toml"),
        )
        .expect("config");
        let mlp = crate::bc::Bc::new(&cfg)
            .fit(&input, &mut |_| {})
            .expect("mlp");
        cfg.policy.recurrent = Some(RecurrentConfig {
            hidden: 32,
            layers: 1,
            sequence: len,
            ..Default::default()
        });
        let rnn = crate::bc::Bc::new(&cfg)
            .fit(&input, &mut |_| {})
            .expect("rnn");
        let (mut mlp, mut rnn) = (mlp.policy, rnn.policy);
        let (e_mlp, e_rnn) = (cue_error(mlp.as_mut(), len), cue_error(rnn.as_mut(), len));
        println!("mean |a - cue|: mlp {e_mlp:.3}, recurrent {e_rnn:.3}");
        // the MLP sees the cue at the first step only and averages the rest to about 0
        assert!(e_mlp > 0.6, "{e_mlp}");
        assert!(e_rnn < 0.2, "{e_rnn}");
        // on separate states (no episodes announced) each row starts afresh
        let fresh = rnn
            .act(&Batch::from_rows(2, &[[0.0f32, 0.5], [0.0, 0.5]]))
            .expect("act");
        assert_eq!(fresh.row(0), fresh.row(1));
    }

    #[test]
    fn windows_stay_in_their_episode_and_mark_the_padding() {
        // episodes of 3 and 2 steps
        let ends = [3, 3, 3, 5, 5];
        let mut rng = seed::rng(4);
        for _ in 0..50 {
            let (index, valid) = windows(&ends, 1, 3, &mut rng);
            let start = index[0] as usize;
            let end = ends[start];
            for (t, &row) in index.iter().enumerate() {
                let row = row as usize;
                assert!(row < end && row >= start);
                assert_eq!(valid.contains(&(t as i64)), start + t < end);
            }
        }
    }
}
