//! Behaviour cloning: supervised learning of the policy on the demo (s, a) pairs, with the
//! same network, batch size and number of gradient steps as BMIL.

use std::time::Instant;

use funnel_core::seed;

use crate::config::{ExperimentConfig, PolicyConfig};
use crate::data::DemoTensors;
use crate::{
    EpochLog, TrainError, TrainInput, TrainLog, Trained, Trainer, elapsed, new_policy, policy_epoch,
};

pub struct Bc {
    policy: PolicyConfig,
}

impl Bc {
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
        }
    }
}

impl Trainer for Bc {
    fn name(&self) -> &'static str {
        "bc"
    }

    fn fit(
        &self,
        input: &TrainInput,
        progress: &mut dyn FnMut(&EpochLog),
    ) -> Result<Trained, TrainError> {
        let demos = DemoTensors::new(input.demos);
        let (policy, mut opt) = new_policy(self.name(), &self.policy, input)?;
        let mut rng = seed::rng(seed::derive(input.seed, "batches"));
        let mut log = TrainLog::new(self.name());
        for epoch in 0..self.policy.epochs {
            let t = Instant::now();
            let loss = policy_epoch(
                &policy.net,
                &mut opt,
                &demos,
                None,
                1.0,
                &self.policy,
                &mut rng,
                epoch,
            )?;
            let e = EpochLog {
                epoch,
                epochs: self.policy.epochs,
                policy_loss: loss,
                policy_steps: self.policy.steps_per_epoch,
                seconds: elapsed(t),
                ..Default::default()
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
