//! Behaviour cloning: supervised learning of the policy on the demo (s, a) pairs, with the
//! same network, batch size and number of gradient steps as BMIL; with `[policy.recurrent]`
//! a recurrent policy on windows of demo steps ([`crate::recurrent`]).

use funnel_core::seed;
use funnel_models::policy::PolicyNet;

use crate::data::DemoTensors;
use crate::{EpochLog, TrainError, TrainInput, TrainLog, Trained, Trainer, new_policy};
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
        let mut log = TrainLog::new(self.name());
        clone_demos(
            &policy.net,
            &mut opt,
            &demos,
            &self.policy,
            input.seed,
            progress,
            &mut log,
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

/// `policy.epochs` epochs of `policy.steps_per_epoch` BC steps on the demos alone (BC itself,
/// and the prior of VINS).
pub(crate) fn clone_demos(
    net: &PolicyNet,
    opt: &mut funnel_models::adam::Adam,
    demos: &DemoTensors,
    cfg: &PolicyConfig,
    seed_value: u64,
    progress: &mut dyn FnMut(&EpochLog),
    log: &mut TrainLog,
) -> Result<(), TrainError> {
    let mut rng = seed::rng(seed::derive(seed_value, "batches"));
    crate::supervised_epochs(
        net,
        opt,
        &demos.pairs(),
        cfg,
        &mut rng,
        0..cfg.epochs,
        progress,
        log,
    )?;
    Ok(())
}
