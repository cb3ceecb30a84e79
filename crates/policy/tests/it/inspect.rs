//! The backwards-model report of `funnel traces`: its spreads are the demos' and the traces'
//! own, and it refuses an empty request.

use funnel_config::BmilConfig;
use funnel_envs::load_world;
use funnel_experts::demos::{CollectOptions, DemoSet, collect};
use funnel_experts::make_expert;
use funnel_policy::inspect::backward_model_report;
use funnel_policy::{ExperimentConfig, TrainInput};

/// Population std of column `j` of a row-major `[n, d]` matrix.
fn col_std(data: &[f32], d: usize, j: usize) -> f64 {
    let col: Vec<f64> = data
        .iter()
        .skip(j)
        .step_by(d)
        .map(|&v| f64::from(v))
        .collect();
    let n = col.len() as f64;
    let mean = col.iter().sum::<f64>() / n;
    (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

/// Point-umaze: `episodes` expert demos collected with `seed`, the env's observation bounds,
/// and the `[bmil]` section of its BMIL config.
fn umaze(episodes: usize, seed: u64) -> (DemoSet, (Vec<f32>, Vec<f32>), BmilConfig) {
    let w = load_world("point-umaze", &funnel_core::paths::configs_dir()).expect("world");
    let mut expert = make_expert(&w, "expert").expect("expert");
    let demos = collect(
        w.as_ref(),
        expert.as_mut(),
        episodes,
        seed,
        CollectOptions::default(),
        &|_| {},
    )
    .expect("demos");
    let cfg = ExperimentConfig::load(
        &funnel_core::paths::configs_dir().join("experiments/bmil/point-umaze.toml"),
    )
    .expect("config");
    (demos, w.obs_bounds(), cfg.bmil.expect("bmil section"))
}

#[test]
fn report_spreads_are_those_of_the_demos_and_the_traces() {
    let (demos, (obs_low, obs_high), mut bmil) = umaze(2, 3);
    bmil.model.hidden = vec![32, 32];
    bmil.model.max_passes = 3;
    let input = TrainInput {
        demos: &demos,
        obs_low,
        obs_high,
        seed: 0,
        checkpoint: None,
        goal: None,
    };
    let mut seen = Vec::new();
    let r = backward_model_report(&input, &bmil, 2, 3, &mut |i, _| seen.push(i)).expect("report");
    assert_eq!(seen, [1, 2]);
    assert_eq!(r.fits.len(), 2);
    assert!(r.fits.iter().all(|f| f.passes <= 3));
    assert_eq!(r.traces, demos.len() * bmil.traces_per_state * 3);
    let d = demos.meta.obs_dim;
    assert_eq!(r.dims.len(), d);
    let delta: Vec<f32> = demos
        .obs
        .iter()
        .zip(&demos.next_obs)
        .map(|(s, n)| s - n)
        .collect();
    for (j, dim) in r.dims.iter().enumerate() {
        let want = col_std(&delta, d, j);
        assert!(
            (dim.demo_delta_std - want).abs() < 1e-4 * (1.0 + want),
            "dim {j}: {dim:?} vs {want}"
        );
        let want = col_std(&demos.obs, d, j);
        assert!(
            (dim.demo_obs_std - want).abs() < 1e-4 * (1.0 + want),
            "dim {j}: {dim:?} vs {want}"
        );
        assert!(
            dim.model_delta_std > 0.0 && dim.trace_obs_std > 0.0,
            "dim {j}: {dim:?}"
        );
    }
    // the trace samples, step by step, with actions inside the bounds
    assert_eq!(r.trace_obs.len(), r.traces * d);
    assert_eq!(r.trace_act.len(), r.traces * demos.meta.act_dim);
    assert!(r.trace_act.iter().all(|a| (-1.0..=1.0).contains(a)));
    // the same seed, the same report (but for the seconds each fit took)
    let again = backward_model_report(&input, &bmil, 2, 3, &mut |_, _| {}).expect("report");
    let untimed = |mut r: funnel_policy::inspect::TraceReport| {
        r.fits.iter_mut().for_each(|f| f.seconds = 0.0);
        r
    };
    assert_eq!(untimed(again), untimed(r));
    for (fits, length) in [(0, 3), (2, 0)] {
        let e = backward_model_report(&input, &bmil, fits, length, &mut |_, _| {})
            .expect_err("nothing to report");
        assert!(e.to_string().contains("at least one"), "{e}");
    }
}

/// B_S's mean error on the time feature after five fits on `demos` within `bounds`, and the
/// demos' mean time.
fn time_error(bmil: &BmilConfig, demos: &DemoSet, bounds: (Vec<f32>, Vec<f32>)) -> (f64, f64) {
    let (obs_low, obs_high) = bounds;
    let input = TrainInput {
        demos,
        obs_low,
        obs_high,
        seed: 0,
        checkpoint: None,
        goal: None,
    };
    let r = backward_model_report(&input, bmil, 5, 1, &mut |_, _| {}).expect("report");
    let time = r.dims.last().expect("time dimension");
    let d = demos.meta.obs_dim;
    let mean_time =
        demos.obs.iter().skip(d - 1).step_by(d).sum::<f32>() as f64 / demos.len() as f64;
    (time.model_delta_err, mean_time)
}

/// The time feature moves by exactly -0.001 per step back, and B_S must learn that: with the
/// shipped point-umaze config (the reference's log-variance form, the loss on the raw means)
/// it does within five fits (docs/findings/2026-12-16-point-maze-bmil-model-settings.md has
/// what the other settings did).
#[test]
fn the_shipped_backwards_model_learns_the_time_step_of_the_point_maze() {
    let (demos, bounds, bmil) = umaze(5, 0);
    let (err, mean_time) = time_error(&bmil, &demos, bounds);
    assert!(
        err < 0.75 * mean_time,
        "B_S's time error {err} against a mean time of {mean_time}"
    );
}

/// B_A's mean is clamped to [-1, 1]. With the shipped point-umaze config B_A fits the umaze
/// actions within five fits: its holdout error falls far below the actions' own spread (about
/// 0.48), where the soft log-variance form with clamped means left it on a plateau.
#[test]
fn the_shipped_backwards_model_fits_the_umaze_actions() {
    let (demos, (obs_low, obs_high), bmil) = umaze(5, 0);
    let input = TrainInput {
        demos: &demos,
        obs_low,
        obs_high,
        seed: 0,
        checkpoint: None,
        goal: None,
    };
    let r = backward_model_report(&input, &bmil, 5, 1, &mut |_, _| {}).expect("report");
    let mse = r.fits.last().expect("fits").holdout_mse;
    assert!(mse < 0.05, "holdout MSE {mse} after five fits");
}
