//! DAgger (Ross et al. 2011): round 0 trains on the demos; every later round runs the beta
//! mixture from S_0 starts (at each step the expert's action with probability beta, else the
//! learner's), labels every state it visits with the expert's action, adds those pairs to the
//! data and trains on the aggregate. Interactive: it needs the env and the expert, which only
//! [`Trainer::fit_interactive`] gives.
//!
//! The policy takes the same gradient steps as every method (`policy.epochs` x
//! `policy.steps_per_epoch`), split over the rounds by epochs; the policy is trained on (warm
//! started), not re-initialised, each round, as the `imitation` library does.

use std::time::Instant;

use funnel_config::{DaggerConfig, ExperimentConfig, PolicyConfig};
use funnel_core::seed::{self, Rng};
use funnel_envs::{ActError, Actor, Batch, RolloutOptions, run_episodes};
use rand::Rng as _;

use crate::data::Pairs;
use crate::{
    EpochLog, Interaction, RoundLog, TrainError, TrainInput, TrainLog, Trained, Trainer, elapsed,
    new_policy,
};

pub struct Dagger {
    policy: PolicyConfig,
    dagger: DaggerConfig,
    /// The demo actions round 0 learns (`[demos] labels`); later rounds' labels are the
    /// expert's actions.
    labels: funnel_config::DemoLabels,
}

impl Dagger {
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            dagger: cfg.dagger.clone().unwrap_or_default(),
            labels: cfg.demos.labels,
        }
    }
}

/// The first epoch of `round` of `rounds` when `epochs` are split evenly over them.
fn first_epoch(round: usize, rounds: usize, epochs: usize) -> usize {
    round * epochs / rounds
}

impl Trainer for Dagger {
    fn name(&self) -> &'static str {
        "dagger"
    }

    fn fit(
        &self,
        _input: &TrainInput,
        _progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        Err(TrainError::NeedsInteraction {
            method: self.name(),
        })
    }

    fn interactive(&self) -> bool {
        true
    }

    fn fit_interactive(
        &self,
        input: &TrainInput,
        interaction: &mut Interaction,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let (obs_dim, act_dim) = (input.demos.meta.obs_dim, input.demos.meta.act_dim);
        let (mut policy, mut opt) = new_policy(self.name(), &self.policy, input)?;
        let mut log = TrainLog::new(self.name());
        let mut obs = input.demos.obs.clone();
        let mut act = input.demos.labels(self.labels)?.to_vec();
        let mut batches = seed::rng(seed::derive(input.seed, "batches"));
        let mut mixing = seed::rng(seed::derive(input.seed, "dagger-mixing"));
        let (rounds, epochs) = (self.dagger.rounds, self.policy.epochs);
        for round in 0..rounds {
            let t = Instant::now();
            let beta = self.dagger.beta.at(round);
            let (mut episodes, mut successes, mut labels) = (0, 0, 0);
            if round > 0 {
                let starts = crate::train_starts(
                    interaction.world,
                    input.seed,
                    &format!("dagger-start/{round}"),
                    self.dagger.episodes_per_round,
                );
                let mut mixture = Mixture {
                    learner: &mut policy,
                    expert: &mut *interaction.expert,
                    beta,
                    rng: &mut mixing,
                    obs: Vec::new(),
                    labels: Vec::new(),
                };
                let results = run_episodes(
                    interaction.world,
                    &mut mixture,
                    &starts,
                    RolloutOptions::default(),
                    &|_| {},
                )?;
                episodes = results.len();
                successes = results.iter().filter(|r| r.success).count();
                labels = mixture.obs.len() / obs_dim.max(1);
                obs.extend_from_slice(&mixture.obs);
                act.extend_from_slice(&mixture.labels);
            }
            let data = Pairs::new(&obs, &act, obs_dim, act_dim);
            crate::supervised_epochs(
                &policy.net,
                &policy.vs,
                &mut opt,
                &data,
                &self.policy,
                &mut batches,
                first_epoch(round, rounds, epochs)..first_epoch(round + 1, rounds, epochs),
                progress,
                &mut log,
                // the rounds roll the expert out: not resumable (see `resume`)
                (
                    &mut crate::resume::Saver::off(),
                    crate::POLICY_PHASE,
                    &mut [],
                ),
            )?;
            log.expert_labels += labels;
            let r = RoundLog {
                round,
                beta: Some(beta),
                noise_cov: Vec::new(),
                episodes,
                successes,
                labels,
                data: data.n,
                seconds: elapsed(t),
            };
            tracing::info!(
                round,
                beta,
                episodes,
                successes,
                labels,
                data = data.n,
                "dagger round"
            );
            log.rounds.push(r);
        }
        // the learner acted in the rounds: start its acting stream as a restored checkpoint's
        policy.seed_acting(crate::acting_seed(input.seed));
        Ok(Trained {
            policy: Box::new(policy),
            log,
        })
    }

    fn restore(
        &self,
        shape: &crate::PolicyShape,
        path: &std::path::Path,
    ) -> Result<Box<dyn crate::Policy>, TrainError> {
        crate::restore_policy(self.name(), &self.policy, shape, path)
    }
}

/// One round's beta mixture: each row executes the expert's action with probability `beta`,
/// else the learner's; every row's state is kept with the expert's action as its label.
pub struct Mixture<'a> {
    pub learner: &'a mut dyn Actor,
    pub expert: &'a mut dyn Actor,
    pub beta: f64,
    pub rng: &'a mut Rng,
    /// The states acted in, row-major.
    pub obs: Vec<f32>,
    /// The expert's action in each of them.
    pub labels: Vec<f32>,
}

impl Actor for Mixture<'_> {
    fn name(&self) -> &str {
        "dagger-mixture"
    }

    fn episodes(&mut self, rows: &funnel_envs::EpisodeRows<'_>) {
        self.expert.episodes(rows);
        self.learner.episodes(rows);
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        let expert = self.expert.act(obs)?;
        self.obs.extend_from_slice(&obs.data);
        self.labels.extend_from_slice(&expert.data);
        if self.beta >= 1.0 {
            return Ok(expert);
        }
        let mut out = self.learner.act(obs)?;
        let cols = out.cols;
        for r in 0..out.rows {
            if self.rng.random::<f64>() < self.beta {
                out.data[r * cols..(r + 1) * cols]
                    .copy_from_slice(&expert.data[r * cols..(r + 1) * cols]);
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Acts `value` in every dimension.
    struct Constant(f32);

    impl Actor for Constant {
        fn name(&self) -> &str {
            "constant"
        }
        fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
            Ok(Batch {
                rows: obs.rows,
                cols: 2,
                data: vec![self.0; obs.rows * 2],
            })
        }
    }

    fn mix(beta: f64) -> (Batch, Vec<f32>, Vec<f32>) {
        let (mut learner, mut expert) = (Constant(-1.0), Constant(1.0));
        let mut rng = seed::rng(3);
        let mut m = Mixture {
            learner: &mut learner,
            expert: &mut expert,
            beta,
            rng: &mut rng,
            obs: Vec::new(),
            labels: Vec::new(),
        };
        let obs = Batch {
            rows: 1000,
            cols: 3,
            data: (0..3000).map(|i| i as f32).collect(),
        };
        let out = m.act(&obs).expect("act");
        (out, m.obs, m.labels)
    }

    #[test]
    fn the_label_is_the_experts_action_whoever_acts() {
        for beta in [0.0, 0.3, 1.0] {
            let (out, obs, labels) = mix(beta);
            assert_eq!(obs.len(), 3000);
            assert_eq!(obs[2999], 2999.0);
            assert!(labels.iter().all(|&a| a == 1.0), "beta {beta}");
            let expert_rows = out.data.chunks(2).filter(|r| r[0] == 1.0).count();
            match beta {
                0.0 => assert_eq!(expert_rows, 0),
                1.0 => assert_eq!(expert_rows, 1000),
                _ => assert!((250..350).contains(&expert_rows), "{expert_rows}"),
            }
        }
    }

    #[test]
    fn the_epochs_are_split_over_the_rounds() {
        let split = |rounds, epochs| -> Vec<usize> {
            (0..rounds)
                .map(|r| first_epoch(r + 1, rounds, epochs) - first_epoch(r, rounds, epochs))
                .collect()
        };
        assert_eq!(split(4, 8), [2, 2, 2, 2]);
        assert_eq!(split(3, 8), [2, 3, 3]);
        assert_eq!(split(10, 4).iter().sum::<usize>(), 4);
        assert_eq!(first_epoch(10, 10, 800), 800);
    }
}
