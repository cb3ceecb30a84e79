//! Drawing a trace's actions and states: the [`ActionStrategy`] (the paper's action selection
//! strategy) and the [`TraceNoise`] rule, both set in `[bmil]` (`funnel_config::trace`).

use funnel_config::{ActionStrategy, TraceNoise};
use funnel_core::seed::Rng;
use funnel_models::random::{normal, uniform};
use tch::Tensor;

/// Floor of the scaled std.
pub const MIN_STD: f64 = 1e-6;

/// The std of a trace's Gaussian draws given the head's `logvar`.
pub fn noise_std(noise: TraceNoise, logvar: &Tensor) -> Tensor {
    match noise {
        TraceNoise::Std => (logvar * 0.5).exp(),
        TraceNoise::Reference => logvar.exp(),
    }
}

/// One action per row with `strategy`; `noise` gives the std of the N(mu, std) draws.
pub fn draw_action(
    strategy: &ActionStrategy,
    mu: &Tensor,
    logvar: &Tensor,
    demo_act_std: &Tensor,
    noise: TraceNoise,
    rng: &mut Rng,
) -> Tensor {
    let std = noise_std(noise, logvar);
    let eps = normal(rng, &mu.size());
    match strategy {
        ActionStrategy::None => mu + std * eps,
        ActionStrategy::Scale { c } => {
            let std = (-logvar * logvar.exp() * *c).clamp_min(MIN_STD);
            mu + std * eps
        }
        ActionStrategy::Resample { b } => {
            let a = mu + std * eps;
            let u = uniform(rng, &mu.size(), -1.0, 1.0) * *b;
            a + u * demo_act_std
        }
    }
}
