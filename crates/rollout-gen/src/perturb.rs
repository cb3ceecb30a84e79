//! How the first action of a backwards trace is drawn (the paper's action selection strategy).

use funnel_core::seed::Rng;
use funnel_models::random::{normal, uniform};
use serde::{Deserialize, Serialize};
use tch::Tensor;

/// Strategy for the FIRST action of each trace (every action with [`PerturbSteps::Every`]),
/// given B_A's `(mu, logvar)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FirstAction {
    /// Sample N(mu, exp(logvar)) as is.
    None,
    /// SC: std = c * (-logvar) * exp(logvar), floored at 1e-6: wider for peakier
    /// distributions (the entropy-scaled strategy). The reference passed this value as the
    /// std of its Normal; so do we.
    Scale { c: f64 },
    /// RS: a' = a + U(-b, b) * (per-dimension std of the demo actions), a ~ N(mu, exp(logvar)).
    Resample { b: f64 },
}

/// Which actions of a trace the [`FirstAction`] strategy draws.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PerturbSteps {
    /// The first action only (methods.md); later actions are N(mu, std) draws.
    #[default]
    First,
    /// Every action of the trace, as the reference's entropy mode does (its `generate_trace`
    /// widens every step whatever the trace length).
    Every,
}

impl PerturbSteps {
    pub fn is_first(&self) -> bool {
        *self == PerturbSteps::First
    }

    /// Whether step `t` (0 = the first action) is drawn with the strategy.
    pub fn applies(self, t: usize) -> bool {
        t == 0 || self == PerturbSteps::Every
    }
}

/// How a trace turns a Gaussian head's `logvar` into the std of its draws, for every draw but
/// the `scale(c)` first action (whose std is its own formula).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TraceNoise {
    /// std = exp(logvar / 2), the head's own std.
    #[default]
    Std,
    /// std = exp(logvar): the reference passed the variance as the std of its Normals, for
    /// trace actions and trace states alike. Below a variance of 1 that is the smaller of the
    /// two (a std of 0.05 becomes 0.0025), so its traces stay closer to the demos.
    Reference,
}

impl TraceNoise {
    pub fn std(self, logvar: &Tensor) -> Tensor {
        match self {
            TraceNoise::Std => (logvar * 0.5).exp(),
            TraceNoise::Reference => logvar.exp(),
        }
    }

    pub fn is_std(&self) -> bool {
        *self == TraceNoise::Std
    }
}

/// Parses the config's spelling (`std`, `reference`), so a command-line override and
/// `[bmil] trace_noise` accept the same names.
impl std::str::FromStr for TraceNoise {
    type Err = serde::de::value::Error;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        use serde::de::{IntoDeserializer, value::Error};
        TraceNoise::deserialize(IntoDeserializer::<Error>::into_deserializer(s))
    }
}

/// Floor of the scaled std.
pub const MIN_STD: f64 = 1e-6;

impl FirstAction {
    /// One action per row; `noise` gives the std of the N(mu, exp(logvar)) draws.
    pub fn sample(
        &self,
        mu: &Tensor,
        logvar: &Tensor,
        demo_act_std: &Tensor,
        noise: TraceNoise,
        rng: &mut Rng,
    ) -> Tensor {
        let std = noise.std(logvar);
        let noise = normal(rng, &mu.size());
        match self {
            FirstAction::None => mu + std * noise,
            FirstAction::Scale { c } => {
                let std = (-logvar * logvar.exp() * *c).clamp_min(MIN_STD);
                mu + std * noise
            }
            FirstAction::Resample { b } => {
                let a = mu + std * noise;
                let u = uniform(rng, &mu.size(), -1.0, 1.0) * *b;
                a + u * demo_act_std
            }
        }
    }

    /// Checks the parameter; errors are `(field, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        match self {
            FirstAction::None => Ok(()),
            FirstAction::Scale { c } if c.is_finite() && *c > 0.0 => Ok(()),
            FirstAction::Scale { c } => {
                Err(("c".into(), format!("must be a positive number, got {c}")))
            }
            FirstAction::Resample { b } if b.is_finite() && *b >= 0.0 => Ok(()),
            FirstAction::Resample { b } => Err((
                "b".into(),
                format!("must be a non-negative number, got {b}"),
            )),
        }
    }
}
