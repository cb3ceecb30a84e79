//! DART (Laskey et al. 2017): the demonstrator executes pi*(s) + eps, eps ~ N(0, Sigma), and
//! every state it visits is labelled with its intended action pi*(s). The first iteration is
//! noise-free; before each iteration of `update_at`, Sigma is re-estimated as the mean of
//! (pi*(s) - pi_hat(s))(pi*(s) - pi_hat(s))^T (the full covariance) over the states of the last
//! `holdout` episodes, pi_hat trained on the episodes before them. The policy then trains on
//! every labelled state with the same gradient steps as every method.
//!
//! DART collects its own `iterations x episodes_per_iteration` episodes from the demos' expert
//! (interactive: only [`Trainer::fit_interactive`] gives it the env and the expert); the
//! demos the job collected are not used.

use std::time::Instant;

use funnel_config::{DartConfig, ExperimentConfig, PolicyConfig};
use funnel_core::seed::{self, Rng};
use funnel_envs::{ActError, Actor, Batch, RolloutOptions, run_episodes};
use rand_distr::{Distribution, StandardNormal};
use tch::{Kind, Tensor};

use crate::data::Pairs;
use crate::{
    EpochLog, Interaction, RoundLog, TrainError, TrainInput, TrainLog, Trained, Trainer, elapsed,
    new_policy, policy_epoch,
};

pub struct Dart {
    policy: PolicyConfig,
    dart: DartConfig,
}

impl Dart {
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            dart: cfg.dart.clone().unwrap_or_default(),
        }
    }
}

/// The labelled states collected so far, with where each episode's rows begin.
struct Collected {
    obs: Vec<f32>,
    act: Vec<f32>,
    /// First row of each episode.
    episode_starts: Vec<usize>,
    obs_dim: usize,
    act_dim: usize,
}

impl Collected {
    fn rows(&self) -> usize {
        self.obs.len() / self.obs_dim.max(1)
    }

    /// Rows `[from, to)` as training pairs.
    fn pairs(&self, from: usize, to: usize) -> Pairs {
        Pairs::new(
            &self.obs[from * self.obs_dim..to * self.obs_dim],
            &self.act[from * self.act_dim..to * self.act_dim],
            self.obs_dim,
            self.act_dim,
        )
    }
}

impl Trainer for Dart {
    fn name(&self) -> &'static str {
        "dart"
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
        let mut log = TrainLog::new(self.name());
        let mut data = Collected {
            obs: Vec::new(),
            act: Vec::new(),
            episode_starts: Vec::new(),
            obs_dim,
            act_dim,
        };
        let mut noise_rng = seed::rng(seed::derive(input.seed, "dart-noise"));
        let mut cov = vec![0.0; act_dim * act_dim];
        for it in 0..self.dart.iterations {
            let t = Instant::now();
            if self.dart.update_at.contains(&it) {
                match self.estimate(input, &data)? {
                    Some(c) => cov = c,
                    None => tracing::warn!(
                        iteration = it,
                        episodes = data.episode_starts.len(),
                        "too few episodes to estimate the noise: kept as it was"
                    ),
                }
            }
            let chol = cholesky(&cov, act_dim);
            let starts = crate::train_starts(
                interaction.world,
                input.seed,
                &format!("dart-start/{it}"),
                self.dart.episodes_per_iteration,
            );
            let before = data.rows();
            let c = collect(
                interaction.world,
                &mut *interaction.expert,
                &starts,
                &chol,
                &mut noise_rng,
            )?;
            let mut row = before;
            for &len in &c.lengths {
                data.episode_starts.push(row);
                row += len;
            }
            data.obs.extend_from_slice(&c.obs);
            data.act.extend_from_slice(&c.intended);
            let labels = data.rows() - before;
            log.expert_labels += labels;
            let round = RoundLog {
                round: it,
                beta: None,
                noise_cov: cov.clone(),
                episodes: c.lengths.len(),
                successes: c.successes,
                labels,
                data: data.rows(),
                seconds: elapsed(t),
            };
            tracing::info!(
                iteration = it,
                noise_trace = (0..act_dim).map(|i| cov[i * act_dim + i]).sum::<f64>(),
                episodes = round.episodes,
                successes = round.successes,
                labels,
                "dart iteration"
            );
            log.rounds.push(round);
        }
        // the policy on every labelled state, with every method's gradient steps
        let (policy, mut opt) = new_policy(self.name(), &self.policy, input)?;
        let all = data.pairs(0, data.rows());
        let mut batches = seed::rng(seed::derive(input.seed, "batches"));
        crate::supervised_epochs(
            &policy.net,
            &policy.vs,
            &mut opt,
            &all,
            &self.policy,
            &mut batches,
            0..self.policy.epochs,
            progress,
            &mut log,
            // the rounds roll the expert out: not resumable (see `resume`)
            (
                &mut crate::resume::Saver::off(),
                crate::POLICY_PHASE,
                &mut [],
            ),
        )?;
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

impl Dart {
    /// Sigma from the last `holdout` episodes, pi_hat trained on the episodes before them,
    /// times `scale`; `None` without two episodes (`validate` asks for more than `holdout`
    /// before every update, but an episode that starts at the goal has no steps).
    fn estimate(
        &self,
        input: &TrainInput,
        data: &Collected,
    ) -> Result<Option<Vec<f64>>, TrainError> {
        let episodes = data.episode_starts.len();
        if episodes < 2 {
            return Ok(None);
        }
        let held_from = data.episode_starts[episodes.saturating_sub(self.dart.holdout).max(1)];
        let epochs =
            ((self.policy.epochs as f64 * self.dart.estimate_fraction).round() as usize).max(1);
        let cfg = PolicyConfig {
            epochs,
            ..self.policy.clone()
        };
        let est_input = TrainInput {
            demos: input.demos,
            obs_low: input.obs_low.clone(),
            obs_high: input.obs_high.clone(),
            seed: seed::derive(input.seed, &format!("dart-estimate/{episodes}")),
            checkpoint: None,
            goal: None,
        };
        let (pi_hat, mut opt) = new_policy("dart-estimate", &cfg, &est_input)?;
        let train = data.pairs(0, held_from);
        let mut batches = seed::rng(seed::derive(est_input.seed, "batches"));
        for epoch in 0..epochs {
            policy_epoch(
                &pi_hat.net,
                &mut opt,
                &train,
                None,
                1.0,
                &cfg,
                &mut batches,
                epoch,
            )?;
        }
        let held = data.pairs(held_from, data.rows());
        let diff = tch::no_grad(|| &held.act - pi_hat.net.act(&held.obs));
        let cov = diff.transpose(0, 1).matmul(&diff) / held.n as f64 * self.dart.scale;
        let cov = cov.to_kind(Kind::Double).contiguous().view([-1]);
        Ok(Some(Vec::<f64>::try_from(&cov)?))
    }
}

/// The lower Cholesky factor of the covariance `cov` (`d` x `d`, row-major), with a jitter of
/// 1e-10 on the diagonal so that a singular estimate still factors; zero for a zero `cov`.
fn cholesky(cov: &[f64], d: usize) -> Vec<f64> {
    if cov.iter().all(|&c| c == 0.0) {
        return vec![0.0; d * d];
    }
    let m = Tensor::from_slice(cov).view([d as i64, d as i64])
        + Tensor::eye(d as i64, (Kind::Double, tch::Device::Cpu)) * 1e-10;
    let l = m.linalg_cholesky(false).contiguous().view([-1]);
    Vec::<f64>::try_from(&l).unwrap_or_else(|_| vec![0.0; d * d])
}

/// One iteration's episodes of the noised demonstrator, every state with the expert's
/// intended action there (every funnel expert acts as a function of the state, so asking it
/// again on the recorded states gives the action it intended).
pub struct Collection {
    /// The states, episode after episode, row-major.
    pub obs: Vec<f32>,
    /// The actions executed there (intended + noise).
    pub executed: Vec<f32>,
    /// The expert's intended actions there: DART's labels.
    pub intended: Vec<f32>,
    /// Steps of each episode.
    pub lengths: Vec<usize>,
    pub successes: usize,
}

/// Runs the expert from `starts` with noise L z on its actions (`chol` = L, row-major; zero
/// for none), z ~ N(0, I) from `rng`.
pub fn collect(
    world: &dyn funnel_envs::World,
    expert: &mut dyn Actor,
    starts: &[funnel_envs::StartState],
    chol: &[f64],
    rng: &mut Rng,
) -> Result<Collection, TrainError> {
    let mut noised = Noised {
        expert: &mut *expert,
        chol,
        rng,
        intended: funnel_envs::EpisodeActions::default(),
    };
    let results = run_episodes(
        world,
        &mut noised,
        starts,
        RolloutOptions {
            record: true,
            ..Default::default()
        },
        &|_| {},
    )?;
    let mut c = Collection {
        obs: Vec::new(),
        executed: Vec::new(),
        intended: Vec::new(),
        lengths: Vec::new(),
        successes: 0,
    };
    for (e, r) in results.into_iter().enumerate() {
        c.successes += usize::from(r.success);
        let intended = noised.intended.take(e);
        let Some(trace) = r.trace.filter(|_| r.steps > 0) else {
            continue;
        };
        c.obs.extend_from_slice(&trace.obs);
        c.executed.extend_from_slice(&trace.act);
        c.intended.extend_from_slice(&intended);
        c.lengths.push(r.steps);
    }
    Ok(c)
}

/// The noised demonstrator: each row acts the expert's action plus L z, and keeps the
/// expert's own action per episode.
struct Noised<'a> {
    expert: &'a mut dyn Actor,
    chol: &'a [f64],
    rng: &'a mut Rng,
    intended: funnel_envs::EpisodeActions,
}

impl Actor for Noised<'_> {
    fn name(&self) -> &str {
        "dart-demonstrator"
    }

    fn episodes(&mut self, rows: &funnel_envs::EpisodeRows<'_>) {
        self.intended.episodes(rows);
        self.expert.episodes(rows);
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        let mut out = self.expert.act(obs)?;
        if !self.intended.is_idle() {
            self.intended.record(&out)?;
        }
        let d = out.cols;
        if self.chol.iter().all(|&c| c == 0.0) {
            return Ok(out);
        }
        let mut z = vec![0.0f64; d];
        for row in out.data.chunks_mut(d) {
            for v in z.iter_mut() {
                *v = StandardNormal.sample(&mut *self.rng);
            }
            for (i, a) in row.iter_mut().enumerate() {
                let eps: f64 = (0..=i).map(|j| self.chol[i * d + j] * z[j]).sum();
                *a += eps as f32;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_has_the_covariance_asked_for() {
        struct Zero;
        impl Actor for Zero {
            fn name(&self) -> &str {
                "zero"
            }
            fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
                Ok(Batch {
                    rows: obs.rows,
                    cols: 2,
                    data: vec![0.0; obs.rows * 2],
                })
            }
        }
        let cov = [0.04, 0.012, 0.012, 0.01];
        let chol = cholesky(&cov, 2);
        let mut rng = seed::rng(1);
        let mut expert = Zero;
        let mut n = Noised {
            expert: &mut expert,
            chol: &chol,
            rng: &mut rng,
            intended: funnel_envs::EpisodeActions::default(),
        };
        let rows = 40_000;
        let out = n
            .act(&Batch {
                rows,
                cols: 1,
                data: vec![0.0; rows],
            })
            .expect("act");
        let mut m = [0.0f64; 4];
        for r in out.data.chunks(2) {
            let (x, y) = (r[0] as f64, r[1] as f64);
            m[0] += x * x;
            m[1] += x * y;
            m[3] += y * y;
        }
        let m: Vec<f64> = m.iter().map(|v| v / rows as f64).collect();
        for (got, want) in [(m[0], 0.04), (m[1], 0.012), (m[3], 0.01)] {
            assert!((got - want).abs() < 0.1 * want, "{got} vs {want}");
        }
        assert_eq!(cholesky(&[0.0; 4], 2), vec![0.0; 4]);
    }
}
