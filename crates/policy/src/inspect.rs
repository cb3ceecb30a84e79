//! What BMIL's backwards model makes of the demos: its predicted spread of each state
//! dimension beside the demos' own, and how far the traces it generates wander
//! (`funnel traces`).
//!
//! BMIL labels a trace state with the action B_A says led to the next one. Spread that comes
//! from B_S's noise instead of from the actions is not corrected by those labels, so a model
//! whose predicted std of a dimension is many times the demos' own teaches the policy to
//! ignore that dimension.

use funnel_models::dynamics::FitLog;
use funnel_models::tensor::to_vec;
use tch::{Kind, Tensor};

use crate::bmil::Backwards;
use crate::data::DemoTensors;
use crate::{TrainError, TrainInput};
use funnel_config::BmilConfig;

/// One state dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct DimSpread {
    /// Std over the demos of the delta `s - s'`.
    pub demo_delta_std: f64,
    /// B_S's predicted std of that delta, mean over the demo transitions.
    pub model_delta_std: f64,
    /// Mean absolute error of B_S's predicted mean of that delta over the demo transitions.
    pub model_delta_err: f64,
    /// Std of the delta `s - s'` over every step of the traces.
    pub trace_delta_std: f64,
    /// Std of the state over the demos and over the traces' states.
    pub demo_obs_std: f64,
    pub trace_obs_std: f64,
}

/// The backwards model after `fits` fits (one per BMIL epoch) and traces of one length.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceReport {
    pub fits: Vec<FitLog>,
    pub length: usize,
    pub traces: usize,
    pub dims: Vec<DimSpread>,
    /// The traces' states and action labels, row-major `[traces, obs_dim]` and
    /// `[traces, act_dim]`, step by step: rows `t * n .. (t + 1) * n` are step `t` of every
    /// trace (`n = traces / length`; step 0 holds the first actions).
    pub trace_obs: Vec<f32>,
    pub trace_act: Vec<f32>,
}

fn std_cols(t: &Tensor) -> Vec<f64> {
    let s = t
        .to_kind(Kind::Double)
        .std_dim([0i64].as_slice(), false, false);
    Vec::<f64>::try_from(s).unwrap_or_default()
}

fn mean_cols(t: &Tensor) -> Vec<f64> {
    let m = t
        .to_kind(Kind::Double)
        .mean_dim([0i64].as_slice(), false, None);
    Vec::<f64>::try_from(m).unwrap_or_default()
}

/// Fits the backwards model of `bmil` `fits` times as BMIL does (warm start, a fresh holdout
/// split each time, the run seed's streams), then draws `traces_per_state` traces of `length`
/// steps from every demo state with the config's first-action strategy and trace noise.
/// `on_fit` gets each fit's log.
pub fn backward_model_report(
    input: &TrainInput,
    bmil: &BmilConfig,
    fits: usize,
    length: usize,
    on_fit: &mut dyn FnMut(usize, &FitLog),
) -> Result<TraceReport, TrainError> {
    if fits == 0 || length == 0 {
        return Err(TrainError::EmptyReport { fits, length });
    }
    let demos = DemoTensors::new(input.demos);
    let m = &input.demos.meta;
    let mut backwards = Backwards::new(input, &demos, bmil)?;
    let mut logs = Vec::with_capacity(fits);
    for i in 0..fits {
        let log = backwards.fit(&demos)?;
        on_fit(i + 1, &log);
        logs.push(log);
    }
    let delta = &demos.obs - &demos.next_obs;
    let (model_std, model_err, traces) = tch::no_grad(|| {
        let (mu, lv) = backwards.model.state_dist(&demos.next_obs, &demos.act);
        let traces = backwards.traces(&demos, length);
        (
            mean_cols(&(lv * 0.5).exp()),
            mean_cols(&(mu - &delta).abs()),
            traces,
        )
    });
    let columns = [
        std_cols(&delta),
        model_std,
        model_err,
        std_cols(&(&traces.obs - &traces.next_obs)),
        std_cols(&demos.obs),
        std_cols(&traces.obs),
    ];
    let dims = (0..m.obs_dim)
        .map(|j| {
            let at = |c: usize| columns[c].get(j).copied().unwrap_or(f64::NAN);
            DimSpread {
                demo_delta_std: at(0),
                model_delta_std: at(1),
                model_delta_err: at(2),
                trace_delta_std: at(3),
                demo_obs_std: at(4),
                trace_obs_std: at(5),
            }
        })
        .collect();
    Ok(TraceReport {
        fits: logs,
        length,
        traces: traces.len(),
        dims,
        trace_obs: to_vec(&traces.obs),
        trace_act: to_vec(&traces.act),
    })
}
