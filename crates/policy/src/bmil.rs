//! BMIL: Backwards Model-based Imitation Learning (the paper's Algorithm 1).
//!
//! ```text
//! for N epochs:
//!     train the backwards model B = B_A * B_S on the demos to convergence     (line 2)
//!     from EVERY demo state generate K traces of length L(epoch) backwards    (line 3)
//!     for M steps: policy step on a batch mixing demos and traces at p_d      (lines 4-7)
//! ```

use std::time::Instant;

use funnel_core::seed;
use funnel_models::dynamics::{BackwardModel, StateBounds};
use funnel_rollout_gen::backward_traces;

use crate::config::{BmilConfig, ExperimentConfig, PolicyConfig};
use crate::data::DemoTensors;
use crate::{
    EpochLog, TrainError, TrainInput, TrainLog, Trained, Trainer, elapsed, new_policy, policy_epoch,
};

pub struct Bmil {
    policy: PolicyConfig,
    bmil: BmilConfig,
}

impl Bmil {
    /// # Panics
    /// If the config has no `[bmil]` section (validation guarantees it does).
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            bmil: cfg.bmil.clone().expect("validated: bmil section present"),
        }
    }
}

impl Trainer for Bmil {
    fn name(&self) -> &'static str {
        "bmil"
    }

    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let b = &self.bmil;
        let demos = DemoTensors::new(input.demos);
        let (policy, mut opt) = new_policy(self.name(), &self.policy, input)?;
        let m = &input.demos.meta;
        let bounds = StateBounds::new(&input.obs_low, &input.obs_high);
        let mut init = seed::rng(seed::derive(input.seed, "model-init"));
        let mut model = BackwardModel::new(
            m.obs_dim as i64,
            m.act_dim as i64,
            bounds,
            &b.model,
            &mut init,
        )?;
        let mut noise = seed::rng(seed::derive(input.seed, "traces"));
        let act_std = demos.act_std();
        let mut batches = seed::rng(seed::derive(input.seed, "batches"));
        let mut splits = seed::rng(seed::derive(input.seed, "model-splits"));
        let mut log = TrainLog::new(self.name());
        for epoch in 0..self.policy.epochs {
            let t = Instant::now();
            // line 2: the backwards model, to convergence (warm start, fresh holdout split)
            let fit = model.fit(&demos.transitions(), &mut splits)?;
            // line 3: K traces of length L from every demo state
            let length = b.rollout_length.at(epoch);
            let traces = backward_traces(
                &model,
                &demos.obs,
                b.traces_per_state,
                length,
                &b.first_action,
                &act_std,
                &mut noise,
            );
            // lines 4-7: M policy steps on mixed batches
            let loss = policy_epoch(
                &policy.net,
                &mut opt,
                &demos,
                Some(&traces),
                b.demo_ratio,
                &self.policy,
                &mut batches,
                epoch,
            )?;
            let e = EpochLog {
                epoch,
                epochs: self.policy.epochs,
                policy_loss: loss,
                policy_steps: self.policy.steps_per_epoch,
                model: Some(fit),
                trace_length: Some(length),
                model_samples: Some(traces.len()),
                seconds: elapsed(t),
            };
            progress(&e);
            log.push(e);
        }
        Ok(Trained {
            policy: Box::new(policy),
            log,
        })
    }
}
