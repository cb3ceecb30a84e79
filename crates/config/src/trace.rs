//! How a backwards trace draws its actions and states (the sampling itself is
//! `funnel_rollout_gen::perturb`).

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// The paper's action selection strategy, given B_A's `(mu, logvar)`: how the first action
/// of each trace is drawn, or every action with [`PerturbSteps::Every`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ActionStrategy {
    /// Sample N(mu, std) as is ([`TraceNoise`] gives the std).
    None,
    /// SC: std = c * (-logvar) * exp(logvar), floored at 1e-6: wider for peakier
    /// distributions (the entropy-scaled strategy). The reference passed this value as the
    /// std of its Normal; so do we.
    Scale { c: f64 },
    /// RS: a' = a + U(-b, b) * (per-dimension std of the demo actions), a ~ N(mu, std).
    Resample { b: f64 },
}

impl ActionStrategy {
    /// Checks the parameter; the field is named relative to the strategy (`c`, `b`).
    pub fn validate(&self) -> Result<(), FieldError> {
        match self {
            ActionStrategy::None => Ok(()),
            ActionStrategy::Scale { c } if c.is_finite() && *c > 0.0 => Ok(()),
            ActionStrategy::Scale { c } => Err(FieldError::new(
                "c",
                format!("must be a positive number, got {c}"),
            )),
            ActionStrategy::Resample { b } if b.is_finite() && *b >= 0.0 => Ok(()),
            ActionStrategy::Resample { b } => Err(FieldError::new(
                "b",
                format!("must be a non-negative number, got {b}"),
            )),
        }
    }
}

/// Which actions of a trace the [`ActionStrategy`] draws.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PerturbSteps {
    /// The first action only (methods.md); later actions are N(mu, std) draws.
    #[default]
    First,
    /// Every action of the trace, as the reference's sampler does (its `generate_trace`
    /// widens every step whatever the trace length).
    Every,
}

impl PerturbSteps {
    /// Whether step `t` (0 = the first action) is drawn with the strategy.
    pub fn applies(self, t: usize) -> bool {
        t == 0 || self == PerturbSteps::Every
    }
}

/// How a trace turns a Gaussian head's `logvar` into the std of its draws, for every draw but
/// the `scale(c)` strategy's (whose std is its own formula).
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

/// Parses the config's spelling (`std`, `reference`), so a command-line override and
/// `[bmil] trace_noise` accept the same names.
impl std::str::FromStr for TraceNoise {
    type Err = serde::de::value::Error;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        use serde::de::{IntoDeserializer, value::Error};
        TraceNoise::deserialize(IntoDeserializer::<Error>::into_deserializer(s))
    }
}
