//! Running statistics of observations and returns, as gymnasium's `NormalizeObservation` and
//! `NormalizeReward` keep them (parallel-variance update, initial count 1e-4, eps 1e-8).

use serde::{Deserialize, Serialize};

const EPS: f64 = 1e-8;

/// Per-component running mean and (population) variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds a batch of `rows` rows of `dim()` values each.
    pub fn update(&mut self, data: &[f32], rows: usize) {
        let d = self.dim();
        if rows == 0 {
            return;
        }
        debug_assert_eq!(data.len(), rows * d);
        let n = rows as f64;
        let mut batch_mean = vec![0.0; d];
        for r in 0..rows {
            for (m, x) in batch_mean.iter_mut().zip(&data[r * d..(r + 1) * d]) {
                *m += f64::from(*x);
            }
        }
        for m in &mut batch_mean {
            *m /= n;
        }
        let mut batch_var = vec![0.0; d];
        for r in 0..rows {
            for ((v, x), m) in batch_var
                .iter_mut()
                .zip(&data[r * d..(r + 1) * d])
                .zip(&batch_mean)
            {
                let e = f64::from(*x) - m;
                *v += e * e;
            }
        }
        for v in &mut batch_var {
            *v /= n;
        }
        let total = self.count + n;
        for i in 0..d {
            let delta = batch_mean[i] - self.mean[i];
            let m2 = self.var[i] * self.count
                + batch_var[i] * n
                + delta * delta * self.count * n / total;
            self.mean[i] += delta * n / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }

    /// Adds one scalar (a 1-d statistic).
    pub fn update_scalar(&mut self, x: f64) {
        self.update(&[x as f32], 1);
    }
}

/// Observation normalisation: `clip((obs - mean) / sqrt(var + 1e-8), +-clip)`, with the
/// statistics updated from every observation seen until frozen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    pub stats: RunningMeanStd,
    pub clip: f64,
    /// Off: observations pass unchanged.
    pub enabled: bool,
    /// The statistics no longer change (adversarial imitation freezes them after its first
    /// updates, so that the discriminators see one fixed input scale).
    #[serde(default)]
    pub frozen: bool,
}

impl ObsNormalizer {
    pub fn new(dim: usize, clip: f64, enabled: bool) -> Self {
        Self {
            stats: RunningMeanStd::new(dim),
            clip,
            enabled,
            frozen: false,
        }
    }

    /// Updates the statistics with `rows` observations (when enabled and not frozen).
    pub fn observe(&mut self, obs: &[f32], rows: usize) {
        if self.enabled && !self.frozen {
            self.stats.update(obs, rows);
        }
    }

    /// Normalises `obs` (rows of `dim` values) in place.
    pub fn apply(&self, obs: &mut [f32]) {
        if !self.enabled {
            return;
        }
        let d = self.stats.dim();
        let scale: Vec<f64> = self
            .stats
            .var
            .iter()
            .map(|v| 1.0 / (v + EPS).sqrt())
            .collect();
        for row in obs.chunks_exact_mut(d) {
            for ((x, m), s) in row.iter_mut().zip(&self.stats.mean).zip(&scale) {
                *x = ((f64::from(*x) - m) * s).clamp(-self.clip, self.clip) as f32;
            }
        }
    }
}

/// Reward scaling by the running std of each env's discounted return (reset when an episode
/// terminates), then clipping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub stats: RunningMeanStd,
    pub returns: Vec<f64>,
    pub gamma: f64,
    pub clip: f64,
    pub enabled: bool,
}

impl RewardScaler {
    pub fn new(envs: usize, gamma: f64, clip: f64, enabled: bool) -> Self {
        Self {
            stats: RunningMeanStd::new(1),
            returns: vec![0.0; envs],
            gamma,
            clip,
            enabled,
        }
    }

    /// The scaled reward of env `i`'s step.
    pub fn scale(&mut self, i: usize, reward: f64, terminated: bool) -> f64 {
        if !self.enabled {
            return reward;
        }
        let g = &mut self.returns[i];
        *g = *g * self.gamma + reward;
        let g = *g;
        self.stats.update_scalar(g);
        if terminated {
            self.returns[i] = 0.0;
        }
        (reward / (self.stats.var[0] + EPS).sqrt()).clamp(-self.clip, self.clip)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_match_the_whole_sample() {
        let data: Vec<f32> = (0..40)
            .map(|i| ((i * 37) % 11) as f32 * 0.5 - 2.0)
            .collect();
        let mut a = RunningMeanStd::new(2);
        a.update(&data, 20);
        let mut b = RunningMeanStd::new(2);
        b.update(&data[..14], 7);
        b.update(&data[14..], 13);
        for i in 0..2 {
            assert!((a.mean[i] - b.mean[i]).abs() < 1e-9);
            assert!((a.var[i] - b.var[i]).abs() < 1e-9);
        }
        // against the direct formulas (the 1e-4 prior count barely moves them)
        let col: Vec<f64> = (0..20).map(|r| f64::from(data[2 * r])).collect();
        let mean = col.iter().sum::<f64>() / 20.0;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 20.0;
        assert!((a.mean[0] - mean).abs() < 1e-4 && (a.var[0] - var).abs() < 1e-3);
    }

    #[test]
    fn normalised_observations_are_standard_and_clipped() {
        let mut n = ObsNormalizer::new(1, 3.0, true);
        let data: Vec<f32> = (0..1000).map(|i| 5.0 + (i % 10) as f32).collect();
        n.observe(&data, 1000);
        let mut x = vec![9.5, 5.0, 1000.0];
        n.apply(&mut x);
        assert!(x[0].abs() < 1e-3, "{x:?}");
        assert!((x[1] + 1.567).abs() < 1e-2, "{x:?}");
        assert_eq!(x[2], 3.0);
        let off = ObsNormalizer::new(1, 3.0, false);
        let mut y = vec![7.0];
        off.apply(&mut y);
        assert_eq!(y, vec![7.0]);
    }

    #[test]
    fn returns_restart_after_termination() {
        let mut s = RewardScaler::new(2, 0.5, 10.0, true);
        s.scale(0, 1.0, false);
        s.scale(0, 1.0, true);
        assert_eq!(s.returns[0], 0.0);
        s.scale(1, 2.0, false);
        assert_eq!(s.returns[1], 2.0);
        s.scale(1, 2.0, false);
        assert_eq!(s.returns[1], 3.0);
    }
}
