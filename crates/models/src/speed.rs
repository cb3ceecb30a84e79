//! Measurements for the benchmark programs: the machine's matmul rate, which the rates a
//! training achieves are set against in the same run.

use std::time::Instant;

/// A 1024^3 f32 matmul on torch's threads, GFLOP/s (median of 5 batches of 4).
pub fn sgemm_gflops() -> f64 {
    let n = 1024i64;
    let mut rng = funnel_core::seed::rng(1);
    let a = crate::random::uniform(&mut rng, &[n, n], -1.0, 1.0);
    let b = crate::random::uniform(&mut rng, &[n, n], -1.0, 1.0);
    let _ = a.matmul(&b);
    let mut rates: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..4 {
                let _ = a.matmul(&b);
            }
            4.0 * 2.0 * (n * n * n) as f64 / t.elapsed().as_secs_f64() / 1e9
        })
        .collect();
    rates.sort_by(f64::total_cmp);
    rates[2]
}

/// Multiply-adds of one row through an MLP `input -> hidden.. -> output`.
pub fn mlp_macs(input: i64, hidden: &[i64], output: i64) -> f64 {
    let mut widths = vec![input];
    widths.extend_from_slice(hidden);
    widths.push(output);
    widths.windows(2).map(|w| (w[0] * w[1]) as f64).sum()
}
