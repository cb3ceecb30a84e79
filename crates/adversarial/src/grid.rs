//! The evaluation over a grid of dynamics (RIME's): the trained policy's mean action on the
//! nominal env with its gravity and / or mass scaled to each grid value, `episodes` episodes
//! per cell from the same S_0 starts (paired across cells and methods), the env's own return.
//! The summary is the mean and the minimum over the cells of each cell's mean return.

use std::path::Path;

use funnel_config::adversarial::{DynamicsEval, DynamicsParameter};
use funnel_rl::run::EvalSummary;
use serde::{Deserialize, Serialize};

use crate::AdversarialError;

/// One grid cell: the scale of each parameter and the policy's episodes there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub scales: Vec<(DynamicsParameter, f64)>,
    pub eval: EvalSummary,
}

/// The grid's cells and their summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub env: String,
    pub parameters: Vec<DynamicsParameter>,
    pub cells: Vec<Cell>,
    /// Over the cells, of each cell's mean return.
    pub mean: f64,
    pub min: f64,
}

/// The cells of `eval`: every scale of its one parameter, or every pair of scales of its two.
pub fn cells(eval: &DynamicsEval) -> Vec<Vec<(DynamicsParameter, f64)>> {
    match eval.parameters.as_slice() {
        [p] => eval.scales.iter().map(|&s| vec![(*p, s)]).collect(),
        [p, q] => eval
            .scales
            .iter()
            .flat_map(|&a| eval.scales.iter().map(move |&b| vec![(*p, a), (*q, b)]))
            .collect(),
        _ => Vec::new(),
    }
}

/// Evaluates the policy at `policy` over `eval`'s grid of `eval.env` (from `configs_dir`);
/// episode starts come from `seed`. `progress` is told each cell done (of all).
pub fn evaluate(
    policy: &Path,
    eval: &DynamicsEval,
    configs_dir: &Path,
    seed: u64,
    progress: &dyn Fn(usize, usize),
) -> Result<Grid, AdversarialError> {
    let mut actor = funnel_rl::policy::load(policy)?;
    let all = cells(eval);
    let mut out = Vec::with_capacity(all.len());
    for (i, scales) in all.iter().enumerate() {
        let mut overrides = toml::Table::new();
        for (p, s) in scales {
            overrides.insert(p.field().to_string(), toml::Value::Float(*s));
        }
        let world =
            funnel_envs::load_world_with(&eval.env, configs_dir, &overrides).map_err(|source| {
                AdversarialError::Env {
                    env: eval.env.clone(),
                    source: Box::new(source),
                }
            })?;
        let spec = world.spec();
        if (spec.obs_dim, spec.act_dim) != (actor.net.obs_dim(), actor.net.act_dim()) {
            return Err(AdversarialError::Config(format!(
                "the policy {} has {} observation and {} action components, env '{}' {} and {}",
                policy.display(),
                actor.net.obs_dim(),
                actor.net.act_dim(),
                eval.env,
                spec.obs_dim,
                spec.act_dim
            )));
        }
        let e = funnel_rl::run::evaluate(world.as_ref(), &mut actor, eval.episodes, seed)?;
        out.push(Cell {
            scales: scales.clone(),
            eval: e,
        });
        progress(i + 1, all.len());
    }
    let means: Vec<f64> = out.iter().map(|c| c.eval.return_mean).collect();
    Ok(Grid {
        env: eval.env.clone(),
        parameters: eval.parameters.clone(),
        mean: means.iter().sum::<f64>() / means.len().max(1) as f64,
        min: means.iter().copied().fold(f64::INFINITY, f64::min),
        cells: out,
    })
}

impl Grid {
    /// One line per cell: the scales, then the episodes' return mean, std, min and max.
    pub fn to_csv(&self) -> String {
        let mut s: String = self
            .parameters
            .iter()
            .map(|p| format!("{}_scale,", p.as_str()))
            .collect();
        s.push_str("episodes,return_mean,return_std,return_min,return_max,length_mean\n");
        for c in &self.cells {
            for (_, v) in &c.scales {
                s.push_str(&format!("{v},"));
            }
            let e = &c.eval;
            s.push_str(&format!(
                "{},{},{},{},{},{}\n",
                e.episodes, e.return_mean, e.return_std, e.return_min, e.return_max, e.length_mean
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_1d_grid_is_its_scales_and_a_2d_grid_every_pair() {
        let mut e = DynamicsEval {
            env: "hopper".into(),
            parameters: vec![DynamicsParameter::Gravity],
            scales: vec![0.5, 1.0, 1.5],
            episodes: 1,
        };
        assert_eq!(cells(&e).len(), 3);
        assert_eq!(cells(&e)[2], vec![(DynamicsParameter::Gravity, 1.5)]);
        e.parameters.push(DynamicsParameter::Mass);
        let c = cells(&e);
        assert_eq!(c.len(), 9);
        assert_eq!(
            c[5],
            vec![
                (DynamicsParameter::Gravity, 1.0),
                (DynamicsParameter::Mass, 1.5)
            ]
        );
        // RIME's default 1-D grid: 0.10 .. 2.30 by 0.05
        assert_eq!(cells(&DynamicsEval::default()).len(), 45);
    }
}
