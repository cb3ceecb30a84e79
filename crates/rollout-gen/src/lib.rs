//! Model traces for BMIL and its forwards ablation.
//!
//! * [`perturb`]: how the first action of each trace is drawn with its [`ActionStrategy`]
//!   (`none`, `scale(c)`, `resample(b)`); later actions are plain samples, unless
//!   [`PerturbSteps::Every`] draws them all that way. The settings are plain data in
//!   `funnel_config::trace`; the trace length per epoch is `funnel_config::LengthSchedule`.
//! * [`backward_traces`]: from every demo state s', K traces of L steps backwards in time
//!   (a ~ B_A(. | s'), s ~ B_S(. | a, s'), then s' := s).
//! * [`forward_traces`]: from every demo state, L steps forwards with the current policy's
//!   own action (the ablation; no perturbation, as in the reference).
//!
//! Invariant: this crate generates samples; it never chooses batches for the policy.
//! Randomness comes from the caller's seeded [`Rng`] (never libtorch's global generator).

pub mod perturb;

use funnel_core::seed::Rng;
use funnel_models::dynamics::{BackwardModel, ForwardModel};
use funnel_models::random::normal;
use tch::{Kind, Tensor};

pub use funnel_config::{ActionStrategy, PerturbSteps, TraceNoise};

/// Generated transitions `(s, a, s')`, flattened to `[n, d]`.
#[derive(Debug)]
pub struct Traces {
    pub obs: Tensor,
    pub act: Tensor,
    pub next_obs: Tensor,
}

impl Traces {
    pub fn len(&self) -> usize {
        self.obs.size()[0] as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn gaussian(mu: &Tensor, std: &Tensor, rng: &mut Rng) -> Tensor {
    mu + std * normal(rng, &mu.size())
}

/// What backwards traces to draw: `k` per start state, `length` steps each, the actions
/// `steps` selects (the first by default) with `first`, every other draw with `noise`'s std.
#[derive(Debug, Clone)]
pub struct TraceSpec<'a> {
    pub k: usize,
    pub length: usize,
    pub first: &'a ActionStrategy,
    pub steps: PerturbSteps,
    pub noise: TraceNoise,
}

/// Backwards traces (methods.md, Algorithm 1 line 3).
///
/// Step t of a trace draws `a ~ B_A(. | s')` (the first, or every one with
/// [`PerturbSteps::Every`], with `spec.first`; the others from N(mu, exp(logvar)) with
/// `spec.noise`'s std, by default `exp(logvar / 2)`), clips it to
/// [-1, 1] as the env would, then `s = s' + delta`, `delta ~ N(mu_S, exp(logvar_S))` with the
/// same std rule, records `(s, a, s')` and continues from `s`. `act_std` is the per-dimension
/// std of the demo actions (for `resample`).
pub fn backward_traces(
    model: &BackwardModel,
    starts: &Tensor,
    spec: &TraceSpec,
    act_std: &Tensor,
    rng: &mut Rng,
) -> Traces {
    tch::no_grad(|| {
        let mut s_next = starts.repeat([spec.k as i64, 1]);
        let (mut obs, mut act, mut next) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..spec.length {
            let (amu, alv) = model.action_dist(&s_next);
            let a = if spec.steps.applies(t) {
                perturb::draw_action(spec.first, &amu, &alv, act_std, spec.noise, rng)
            } else {
                gaussian(&amu, &perturb::noise_std(spec.noise, &alv), rng)
            };
            let a = a.clamp(-1.0, 1.0);
            let (smu, slv) = model.state_dist(&s_next, &a);
            let s = &s_next + gaussian(&smu, &perturb::noise_std(spec.noise, &slv), rng);
            obs.push(s.shallow_clone());
            act.push(a);
            next.push(s_next);
            s_next = s;
        }
        Traces {
            obs: Tensor::cat(&obs, 0),
            act: Tensor::cat(&act, 0),
            next_obs: Tensor::cat(&next, 0),
        }
    })
}

/// Forwards traces (the ablation, as in the reference): from every start, `length` steps with
/// `policy`'s own action, `s' = s + delta`, `delta ~ N(mu_F, exp(logvar_F))`; each sample is
/// labelled with the action the policy took. Diversity comes only from the model's noise.
pub fn forward_traces(
    model: &ForwardModel,
    policy: &dyn Fn(&Tensor) -> Tensor,
    starts: &Tensor,
    k: usize,
    length: usize,
    rng: &mut Rng,
) -> Traces {
    tch::no_grad(|| {
        let mut s = starts.repeat([k as i64, 1]);
        let (mut obs, mut act, mut next) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..length {
            let a = policy(&s).to_kind(Kind::Float).clamp(-1.0, 1.0);
            let (mu, lv) = model.state_dist(&s, &a);
            let s_next = &s + gaussian(&mu, &(&lv * 0.5).exp(), rng);
            obs.push(s.shallow_clone());
            act.push(a);
            next.push(s_next.shallow_clone());
            s = s_next;
        }
        Traces {
            obs: Tensor::cat(&obs, 0),
            act: Tensor::cat(&act, 0),
            next_obs: Tensor::cat(&next, 0),
        }
    })
}
