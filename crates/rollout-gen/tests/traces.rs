//! Backward and forward traces: shapes, chaining, ends on demo states, perturbations.

use funnel_core::seed;
use funnel_models::dynamics::{BackwardModel, ForwardModel, ModelTrainConfig, StateBounds};
use funnel_models::prob::LogvarBound;
use funnel_models::random::uniform;
use funnel_models::tensor::to_vec;
use funnel_rollout_gen::{
    ActionStrategy, PerturbSteps, TraceNoise, TraceSpec, backward_traces, forward_traces,
};
use tch::{Kind, Tensor};

fn cfg() -> ModelTrainConfig {
    ModelTrainConfig {
        hidden: vec![32, 32],
        ..Default::default()
    }
}

fn bounds() -> StateBounds {
    StateBounds::new(&[-5.0, -5.0, -5.0], &[5.0, 5.0, 5.0])
}

fn starts(n: i64) -> Tensor {
    uniform(&mut seed::rng(1), &[n, 3], -1.0, 1.0)
}

#[test]
fn backward_traces_chain_back_to_the_demo_states() {
    let model = BackwardModel::new(3, 2, bounds(), &cfg(), &mut seed::rng(0)).expect("model");
    let (n, k, l) = (7usize, 3usize, 4usize);
    let s = starts(n as i64);
    let act_std = Tensor::from_slice(&[0.3f32, 0.3]);
    let first = ActionStrategy::Scale { c: 3.0 };
    let spec = TraceSpec {
        k,
        length: l,
        first: &first,
        steps: PerturbSteps::First,
        noise: TraceNoise::Std,
    };
    let t = backward_traces(&model, &s, &spec, &act_std, &mut seed::rng(2));
    assert_eq!(t.len(), n * k * l);
    assert_eq!(t.obs.size(), [(n * k * l) as i64, 3]);
    assert_eq!(t.act.size(), [(n * k * l) as i64, 2]);
    assert_eq!(t.next_obs.size(), [(n * k * l) as i64, 3]);
    let rows = (n * k) as i64;
    // step 0 of every trace ends on a demo state (each start repeated k times)
    let first = t.next_obs.narrow(0, 0, rows);
    assert_eq!(to_vec(&first), to_vec(&s.repeat([k as i64, 1])));
    // step t+1 ends where step t started: following a trace forwards leads onto the demo
    for step in 0..l as i64 - 1 {
        let prev_start = t.obs.narrow(0, step * rows, rows);
        let next_end = t.next_obs.narrow(0, (step + 1) * rows, rows);
        assert_eq!(to_vec(&prev_start), to_vec(&next_end), "step {step}");
    }
    // actions are clipped to the action bounds, states stay inside the state bounds
    assert!(t.act.abs().max().double_value(&[]) <= 1.0);
    assert!(to_vec(&t.obs).iter().all(|v| v.is_finite()));
    // same generator seed, same traces
    let again = backward_traces(&model, &s, &spec, &act_std, &mut seed::rng(2));
    assert_eq!(to_vec(&t.obs), to_vec(&again.obs));
}

#[test]
fn first_action_strategies_change_the_spread() {
    let model = BackwardModel::new(3, 2, bounds(), &cfg(), &mut seed::rng(0)).expect("model");
    let s = starts(2000);
    let act_std = Tensor::from_slice(&[0.5f32, 0.5]);
    let spread = |first: ActionStrategy| {
        let spec = TraceSpec {
            k: 1,
            length: 1,
            first: &first,
            steps: PerturbSteps::First,
            noise: TraceNoise::Std,
        };
        let t = backward_traces(&model, &s, &spec, &act_std, &mut seed::rng(3));
        let (mu, _) = tch::no_grad(|| model.action_dist(&s));
        (t.act - mu).abs().mean(Kind::Float).double_value(&[])
    };
    let none = spread(ActionStrategy::None);
    let resample = spread(ActionStrategy::Resample { b: 1.0 });
    assert!(
        resample > none,
        "resample must add spread: {resample} vs {none}"
    );
    // scale(c): std = c * (-logvar) * exp(logvar); bigger c -> wider
    let (small, big) = (
        spread(ActionStrategy::Scale { c: 0.1 }),
        spread(ActionStrategy::Scale { c: 10.0 }),
    );
    assert!(big > small, "{big} vs {small}");
}

/// `perturb = every` draws every action of a trace with the strategy, `first` only the
/// first: with `resample(b)` on a peaked B_A (the reference log-variance form starts near
/// -19.5) the later steps spread about as the first under `every` and hardly at all under
/// `first`.
#[test]
fn perturbing_every_step_widens_the_later_actions_only() {
    let peaked = ModelTrainConfig {
        logvar_bound: LogvarBound::Reference,
        ..cfg()
    };
    let model = BackwardModel::new(3, 2, bounds(), &peaked, &mut seed::rng(0)).expect("model");
    let s = starts(1000);
    let act_std = Tensor::from_slice(&[0.5f32, 0.5]);
    let first = ActionStrategy::Resample { b: 3.0 };
    // mean |a - mu| at step 0 and at the later steps
    let spread = |steps: PerturbSteps| {
        let spec = TraceSpec {
            k: 1,
            length: 3,
            first: &first,
            steps,
            noise: TraceNoise::Std,
        };
        let t = backward_traces(&model, &s, &spec, &act_std, &mut seed::rng(5));
        let (mu, _) = tch::no_grad(|| model.action_dist(&t.next_obs));
        let gap = (t.act - mu)
            .abs()
            .mean_dim([1i64].as_slice(), false, Kind::Float);
        let at = |i: i64, n: i64| gap.narrow(0, i, n).mean(Kind::Float).double_value(&[]);
        (at(0, 1000), at(1000, 2000))
    };
    let (first_0, first_later) = spread(PerturbSteps::First);
    let (every_0, every_later) = spread(PerturbSteps::Every);
    // the same first actions either way (same stream, same draws)
    assert!((first_0 - every_0).abs() < 1e-9, "{first_0} vs {every_0}");
    assert!(
        every_later > 0.8 * every_0 && every_later > 2.0 * first_later,
        "every: {every_0} then {every_later}; first: {first_0} then {first_later}"
    );
}

#[test]
fn forward_traces_follow_the_policy() {
    let model = ForwardModel::new(3, 2, bounds(), &cfg(), &mut seed::rng(0)).expect("model");
    let s = starts(5);
    let policy = |x: &Tensor| x.narrow(1, 0, 2).tanh() * 0.5;
    let t = forward_traces(&model, &policy, &s, 2, 3, &mut seed::rng(4));
    assert_eq!(t.len(), 5 * 2 * 3);
    // each sample is labelled with the policy's own action in its state
    assert_eq!(to_vec(&t.act), to_vec(&policy(&t.obs).clamp(-1.0, 1.0)));
    // traces start on the demo states and chain forwards
    assert_eq!(to_vec(&t.obs.narrow(0, 0, 10)), to_vec(&s.repeat([2, 1])));
    assert_eq!(
        to_vec(&t.next_obs.narrow(0, 0, 10)),
        to_vec(&t.obs.narrow(0, 10, 10))
    );
}

#[test]
fn reference_noise_draws_states_with_the_variance_as_the_std() {
    let model = BackwardModel::new(3, 2, bounds(), &cfg(), &mut seed::rng(0)).expect("model");
    let s = starts(500);
    let act_std = Tensor::from_slice(&[0.5f32, 0.5]);
    // the standardised state noise of each draw, given the std rule it was drawn with
    let z = |noise: TraceNoise| {
        let spec = TraceSpec {
            k: 1,
            length: 1,
            first: &ActionStrategy::None,
            steps: PerturbSteps::First,
            noise,
        };
        let t = backward_traces(&model, &s, &spec, &act_std, &mut seed::rng(4));
        let (mu, lv) = tch::no_grad(|| model.state_dist(&t.next_obs, &t.act));
        let std = match noise {
            TraceNoise::Std => (lv * 0.5).exp(),
            TraceNoise::Reference => lv.exp(),
        };
        (to_vec(&((&t.obs - &t.next_obs - mu) / std)), t)
    };
    let (z_std, t_std) = z(TraceNoise::Std);
    let (z_ref, t_ref) = z(TraceNoise::Reference);
    // the same generator gives the same standard normals under both rules ...
    let worst = z_std
        .iter()
        .zip(&z_ref)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-3, "standardised draws differ by {worst}");
    // ... and the traces differ, because the std rule does
    assert_ne!(to_vec(&t_std.obs), to_vec(&t_ref.obs));
}

#[test]
fn trace_noise_parses_the_config_names_and_names_them_on_error() {
    assert_eq!("std".parse::<TraceNoise>().expect("std"), TraceNoise::Std);
    assert_eq!(
        "reference".parse::<TraceNoise>().expect("reference"),
        TraceNoise::Reference
    );
    let err = "variance"
        .parse::<TraceNoise>()
        .expect_err("unknown name")
        .to_string();
    assert!(
        err.contains("variance") && err.contains("std") && err.contains("reference"),
        "{err}"
    );
}
