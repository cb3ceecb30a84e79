//! Confidence intervals and paired comparisons.

use rand::Rng as _;
use statrs::distribution::{ContinuousCDF, StudentsT};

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

/// The two-sided 95% quantile of Student's t with `df` degrees of freedom (`t_{0.975, df}`).
///
/// # Panics
/// If `df` is 0.
pub fn t95(df: usize) -> f64 {
    assert!(df > 0, "Student's t needs at least one degree of freedom");
    StudentsT::new(0.0, 1.0, df as f64)
        .map(|t| t.inverse_cdf(0.975))
        .unwrap_or(f64::NAN)
}

/// Mean and 95% half-width `t_{0.975, n-1} * s / sqrt(n)` (sample std, Student's t) of
/// per-seed values. The half-width is 0 for a single value; `None` for none.
pub fn mean_t95(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some((mean, 0.0));
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some((mean, t95(n - 1) * var.sqrt() / (n as f64).sqrt()))
}

/// A method against BC over the same seeds (paired: same demos and starts per seed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedRatio {
    /// Mean robustness of the method over mean robustness of BC.
    pub ratio: f64,
    /// Paired bootstrap 95% interval of the ratio (percentiles of `BOOTSTRAP_DRAWS` ratios,
    /// each over seeds drawn with replacement, the pairs kept together); `None` below two
    /// seeds.
    pub interval: Option<(f64, f64)>,
    /// Two-sided p-value of the paired t-test of the per-seed differences (method - BC);
    /// `None` below two seeds. 1 when every difference is 0; 0 when they are all equal and
    /// not 0.
    pub p_value: Option<f64>,
}

/// Resamples of the paired bootstrap.
pub const BOOTSTRAP_DRAWS: usize = 10_000;

/// `method[i]` and `bc[i]` of the same seed `i`: their ratio of means, its paired bootstrap
/// interval (draws from `seed`) and the paired t-test. `None` without pairs or when BC's mean
/// is 0.
pub fn paired_ratio(method: &[f64], bc: &[f64], seed: u64) -> Option<PairedRatio> {
    let n = method.len().min(bc.len());
    if n == 0 {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (m, b) = (mean(&method[..n]), mean(&bc[..n]));
    if b <= 0.0 {
        return None;
    }
    if n == 1 {
        return Some(PairedRatio {
            ratio: m / b,
            interval: None,
            p_value: None,
        });
    }
    let mut rng = funnel_core::seed::rng(seed);
    let mut ratios: Vec<f64> = (0..BOOTSTRAP_DRAWS)
        .filter_map(|_| {
            let (mut sm, mut sb) = (0.0, 0.0);
            for _ in 0..n {
                let i = rng.random_range(0..n);
                sm += method[i];
                sb += bc[i];
            }
            (sb > 0.0).then(|| sm / sb)
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    let pick =
        |q: f64| ratios[((q * (ratios.len() - 1) as f64).round() as usize).min(ratios.len() - 1)];
    let interval = (!ratios.is_empty()).then(|| (pick(0.025), pick(0.975)));
    let d: Vec<f64> = method[..n]
        .iter()
        .zip(&bc[..n])
        .map(|(x, y)| x - y)
        .collect();
    let md = mean(&d);
    let sd = (d.iter().map(|v| (v - md).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let p_value = if sd == 0.0 {
        if md == 0.0 { 1.0 } else { 0.0 }
    } else {
        let t = md / (sd / (n as f64).sqrt());
        StudentsT::new(0.0, 1.0, (n - 1) as f64)
            .map(|dist| 2.0 * (1.0 - dist.cdf(t.abs())))
            .unwrap_or(f64::NAN)
    };
    Some(PairedRatio {
        ratio: m / b,
        interval,
        p_value: Some(p_value),
    })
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
    fn t_quantiles_are_the_tabulated_ones() {
        // Student's t, two-sided 95%, from printed tables
        for (df, want) in [(1, 12.706), (2, 4.303), (4, 2.776), (9, 2.262), (30, 2.042)] {
            assert!((t95(df) - want).abs() < 1e-3, "df {df}: {}", t95(df));
        }
        assert!((t95(100_000) - Z95).abs() < 1e-4);
    }

    #[test]
    fn mean_ci_over_seeds() {
        let (m, h) = mean_t95(&[0.4, 0.5, 0.6]).expect("three values");
        assert!((m - 0.5).abs() < 1e-12);
        // s = 0.1 over 3 seeds: 4.303 * 0.1 / sqrt(3), 2.2x the normal 1.96
        assert!(
            (h - 4.302_652_729_749_464 * 0.1 / 3f64.sqrt()).abs() < 1e-9,
            "{h}"
        );
        assert_eq!(mean_t95(&[0.3]), Some((0.3, 0.0)));
        assert_eq!(mean_t95(&[]), None);
    }

    #[test]
    fn the_paired_comparison_by_hand() {
        // the straight-line room of an earlier table: BMIL's mean below BC's, although the
        // mean of per-seed ratios was 1.78
        let bmil = [0.02, 0.10, 0.024];
        let bc = [0.10, 0.02, 0.126];
        let r = paired_ratio(&bmil, &bc, 7).expect("pairs");
        assert!((r.ratio - 0.144 / 0.246).abs() < 1e-12, "{}", r.ratio);
        // differences -0.08, 0.08, -0.102: mean -0.034, sd 0.09905...; t = -0.5945 on 2 df
        let d = [-0.08f64, 0.08, -0.102];
        let md = d.iter().sum::<f64>() / 3.0;
        let sd = (d.iter().map(|v| (v - md).powi(2)).sum::<f64>() / 2.0).sqrt();
        let t = md / (sd / 3f64.sqrt());
        // two-sided p of t on 2 df: 1 - |t| / sqrt(2 + t^2) (the closed form for df = 2)
        let want = 1.0 - t.abs() / (2.0 + t * t).sqrt();
        let p = r.p_value.expect("p");
        assert!((p - want).abs() < 1e-9, "{p} vs {want}");
        assert!(p > 0.05, "not significant");
        let (lo, hi) = r.interval.expect("interval");
        assert!(lo < r.ratio && r.ratio < hi && lo > 0.0, "{lo} {hi}");
        // the same seed, the same interval; identical methods: ratio 1, p 1
        assert_eq!(paired_ratio(&bmil, &bc, 7), Some(r));
        let same = paired_ratio(&bc, &bc, 1).expect("pairs");
        assert_eq!((same.ratio, same.p_value), (1.0, Some(1.0)));
        assert_eq!(same.interval, Some((1.0, 1.0)));
        // a clear gain on every seed is significant
        let gain =
            paired_ratio(&[0.5, 0.62, 0.55, 0.6], &[0.3, 0.4, 0.33, 0.41], 2).expect("pairs");
        assert!(gain.p_value.expect("p") < 0.01, "{gain:?}");
        assert_eq!(paired_ratio(&[0.5], &[0.25], 0).map(|r| r.ratio), Some(2.0));
        assert_eq!(paired_ratio(&[0.5], &[0.0], 0), None);
    }
}
