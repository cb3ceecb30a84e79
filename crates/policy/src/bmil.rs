//! BMIL: Backwards Model-based Imitation Learning (the paper's Algorithm 1).
//!
//! ```text
//! for N epochs:
//!     train the backwards model B = B_A * B_S on the demos to convergence     (line 2)
//!     from EVERY demo state generate K traces of length L(epoch) backwards    (line 3)
//!     for M steps: policy step on a batch mixing demos and traces at p_d      (lines 4-7)
//! ```
//!
//! Lines 2-3 are below; the epoch loop and lines 4-7 are `model_based_loop` (shared with the
//! forwards ablation).

use funnel_core::seed::{self, Rng};
use funnel_models::dynamics::{BackwardModel, FitLog, StateBounds};
use funnel_rollout_gen::{TraceSpec, Traces, backward_traces};
use tch::Tensor;

use crate::data::DemoTensors;
use crate::resume::Part;
use crate::{
    EpochLog, Mixing, ModelStep, TrainError, TrainInput, Trained, Trainer, model_based_loop,
};
use funnel_config::{BmilConfig, ExperimentConfig, PolicyConfig};
use funnel_models::policy::PolicyNet;

pub struct Bmil {
    policy: PolicyConfig,
    /// The demo actions the policy learns (`[demos] labels`).
    labels: funnel_config::DemoLabels,
    bmil: BmilConfig,
}

impl Bmil {
    /// # Panics
    /// If the config has no `[bmil]` section (validation guarantees it does).
    pub fn new(cfg: &ExperimentConfig) -> Self {
        Self {
            policy: cfg.policy.clone(),
            labels: cfg.demos.labels,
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
        let demos = DemoTensors::with_labels(input.demos, self.labels)?;
        let mut step = BackwardStep {
            backwards: Backwards::new(input, &demos, b)?,
            demos: &demos,
        };
        model_based_loop(
            self.name(),
            &self.policy,
            Mixing {
                demo_ratio: b.demo_ratio,
                rollout_length: &b.rollout_length,
            },
            input,
            &demos,
            progress,
            &mut step,
        )
    }

    fn restore(
        &self,
        shape: &crate::PolicyShape,
        path: &std::path::Path,
    ) -> Result<Box<dyn crate::Policy>, TrainError> {
        crate::restore_policy(self.name(), &self.policy, shape, path)
    }
}

/// Lines 2-3 of BMIL's epochs.
struct BackwardStep<'a> {
    backwards: Backwards<'a>,
    demos: &'a DemoTensors,
}

impl ModelStep for BackwardStep<'_> {
    fn step(&mut self, length: usize, _policy: &PolicyNet) -> Result<(FitLog, Traces), TrainError> {
        // line 2: the backwards model, to convergence (warm start, fresh holdout split)
        let fit = self.backwards.fit(self.demos)?;
        // line 3: K traces of length L back in time from every demo state
        Ok((fit, self.backwards.traces(self.demos, length)))
    }

    fn parts(&mut self) -> Vec<Part<'_>> {
        let b = &mut self.backwards;
        let (vs, opt) = b.model.training_state();
        vec![
            Part::Vars("model", vs),
            Part::Adam("model-adam", opt),
            Part::Rng("model-splits", &mut b.splits),
            Part::Rng("traces", &mut b.noise),
        ]
    }
}

/// BMIL's backwards model with the run seed's streams for it ("model-init", "model-splits",
/// "traces"): what training and `funnel traces` (`inspect`) share, so both see the same model.
pub(crate) struct Backwards<'a> {
    pub(crate) model: BackwardModel,
    cfg: &'a BmilConfig,
    splits: Rng,
    noise: Rng,
    act_std: Tensor,
}

impl<'a> Backwards<'a> {
    pub(crate) fn new(
        input: &TrainInput,
        demos: &DemoTensors,
        cfg: &'a BmilConfig,
    ) -> Result<Self, TrainError> {
        let m = &input.demos.meta;
        let bounds = StateBounds::new(&input.obs_low, &input.obs_high);
        let mut init = seed::rng(seed::derive(input.seed, "model-init"));
        let model = BackwardModel::new(
            m.obs_dim as i64,
            m.act_dim as i64,
            bounds,
            &cfg.model,
            &mut init,
        )?;
        Ok(Self {
            model,
            cfg,
            splits: seed::rng(seed::derive(input.seed, "model-splits")),
            noise: seed::rng(seed::derive(input.seed, "traces")),
            act_std: demos.act_std(),
        })
    }

    /// Algorithm 1, line 2: B to convergence on the demos (warm start, a fresh holdout split).
    pub(crate) fn fit(&mut self, demos: &DemoTensors) -> Result<FitLog, TrainError> {
        Ok(self.model.fit(&demos.transitions(), &mut self.splits)?)
    }

    /// Algorithm 1, line 3: K traces of `length` steps back in time from every demo state.
    pub(crate) fn traces(&mut self, demos: &DemoTensors, length: usize) -> Traces {
        let spec = TraceSpec {
            k: self.cfg.traces_per_state,
            length,
            first: &self.cfg.action_strategy,
            steps: self.cfg.perturb,
            noise: self.cfg.trace_noise,
        };
        backward_traces(
            &self.model,
            &demos.obs,
            &spec,
            &self.act_std,
            &mut self.noise,
        )
    }
}
