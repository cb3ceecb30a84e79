//! Behaviour cloning: supervised learning of the policy on the demo (s, a) pairs, with the
//! same network, batch size and number of gradient steps as BMIL; with `[policy.recurrent]`
//! a recurrent policy on windows of demo steps ([`crate::recurrent`]).

use funnel_core::seed;

use crate::data::DemoTensors;
use crate::resume::{Saver, policy_parts};
use crate::{
    EpochLog, POLICY_PHASE, TrainError, TrainInput, TrainLog, Trained, Trainer, new_policy,
};
use funnel_config::{ExperimentConfig, PolicyConfig};

pub struct Bc {
    policy: PolicyConfig,
    /// The demo actions the policy learns (`[demos] labels`).
    labels: funnel_config::DemoLabels,
}

impl Bc {
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            labels: cfg.demos.labels,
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
        if let Some(r) = self.policy.recurrent {
            return crate::recurrent::fit(
                self.name(),
                &self.policy,
                r,
                self.labels,
                input,
                progress,
            );
        }
        let demos = DemoTensors::with_labels(input.demos, self.labels)?;
        let (policy, mut opt) = new_policy(self.name(), &self.policy, input)?;
        let mut batches = seed::rng(seed::derive(input.seed, "batches"));
        let mut log = TrainLog::new(self.name());
        let mut saver = Saver::new(input.checkpoint);
        let mut start = 0;
        if let Some(saved) = saver.saved()? {
            saved.expect_phase(&[POLICY_PHASE])?;
            saved.restore(
                &mut policy_parts(&policy.vs, &mut opt, &mut batches),
                &mut [],
            )?;
            log = saved.log();
            start = saved.stage.epoch;
        }
        crate::supervised_epochs(
            &policy.net,
            &policy.vs,
            &mut opt,
            &demos.pairs(),
            &self.policy,
            &mut batches,
            start..self.policy.epochs,
            progress,
            &mut log,
            (&mut saver, POLICY_PHASE, &mut []),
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
        if let Some(r) = self.policy.recurrent {
            return crate::recurrent::restore(self.name(), &self.policy, r, shape, path);
        }
        crate::restore_policy(self.name(), &self.policy, shape, path)
    }
}
