//! Confidence intervals.

/// z for a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for `successes` out of `trials` at normal quantile `z`.
/// Returns `(low, high)`; `(0, 1)` when there are no trials.
pub fn wilson(successes: u64, trials: u64, z: f64) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Mean and 95% half-width `1.96 * s / sqrt(n)` (sample std) of per-seed values.
/// The half-width is 0 for a single value; `None` for none.
pub fn mean_ci95(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some((mean, 0.0));
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some((mean, 1.96 * var.sqrt() / (n as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_known_values() {
        // 81 of 263 (a textbook example): Wilson 95% = [0.2553, 0.3662]
        let (lo, hi) = wilson(81, 263, Z95);
        assert!(
            (lo - 0.2553).abs() < 1e-3 && (hi - 0.3662).abs() < 1e-3,
            "{lo} {hi}"
        );
        // all successes: the upper bound is 1, the lower strictly below
        let (lo, hi) = wilson(100, 100, Z95);
        assert!((hi - 1.0).abs() < 1e-12 && lo < 1.0 && lo > 0.95, "{lo}");
        let (lo, hi) = wilson(0, 10, Z95);
        assert!(lo.abs() < 1e-12 && hi > 0.2 && hi < 0.35, "{hi}");
        assert_eq!(wilson(0, 0, Z95), (0.0, 1.0));
    }

    #[test]
    fn mean_ci_over_seeds() {
        let (m, h) = mean_ci95(&[0.4, 0.5, 0.6]).expect("three values");
        assert!((m - 0.5).abs() < 1e-12);
        assert!((h - 1.96 * 0.1 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(mean_ci95(&[0.3]), Some((0.3, 0.0)));
        assert_eq!(mean_ci95(&[]), None);
    }
}
