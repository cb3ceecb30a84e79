//! Adroit Relocate: parity with gymnasium-robotics' AdroitHandRelocate-v1 (values recorded
//! once by scripts/record_adroit_parity.py), the fixed ball and target, S_R and determinism.

use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::{Env, StartState, SuccessRule, World};
use serde_json::Value;

use super::floats;

/// Joint positions and the difference vectors (metres, radians) after up to 30 steps.
const TOL: f64 = 1e-6;

fn world() -> Arc<dyn World> {
    funnel_envs::load_shipped("adroit-relocate").expect("adroit-relocate")
}

fn start_of(case: &Value) -> StartState {
    StartState {
        qpos: floats(&case["qpos"]),
        qvel: floats(&case["qvel"]),
    }
}

fn assert_close(what: &str, got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        // observations are f32: their rounding, or TOL, whichever is wider
        let tol = TOL.max(2.0 * f64::from(f32::EPSILON) * w.abs());
        assert!((f64::from(*g) - w).abs() <= tol, "{what}[{i}]: {g} vs {w}");
    }
}

/// Steps `env` from `case`'s start through its actions, checking every observation, success
/// flag and distance against the recorded ones.
fn replay(env: &mut dyn Env, case: &Value) {
    let name = case["name"].as_str().expect("name");
    let obs0 = env.reset(&start_of(case));
    assert_close(&format!("{name} obs0"), &obs0, &floats(&case["obs0"]));
    let actions = case["actions"].as_array().expect("actions");
    for (t, a) in actions.iter().enumerate() {
        let a: Vec<f32> = floats(a).iter().map(|&v| v as f32).collect();
        let step = env.step(&a);
        assert_close(
            &format!("{name} step {t}"),
            &step.obs,
            &floats(&case["obs"][t]),
        );
        assert_eq!(
            step.success,
            case["success"][t].as_bool().expect("flag"),
            "{name} step {t}: success"
        );
        if step.done {
            assert!(step.success, "{name}: ended at step {t} without success");
            return;
        }
    }
}

#[test]
fn the_spec_is_the_relocate_task_of_envs_md() {
    let w = world();
    let s = w.spec();
    assert_eq!((s.obs_dim, s.act_dim, s.horizon), (39, 30, 200));
    assert_eq!(s.success_rule, SuccessRule::FirstHit);
    assert_eq!(s.obs_labels[0], "ARTx");
    assert_eq!(s.obs_labels[36], "object_target_x");
    let t = w.eval_trials();
    assert_eq!((t.per_group, t.in_distribution), (1000, 1000));
}

#[test]
fn steps_match_gymnasium_robotics() {
    let data = super::recorded("adroit_parity.json");
    let w = world();
    let mut env = w.make_env();
    for case in data["starts"].as_array().expect("starts") {
        replay(env.as_mut(), case);
    }
    // a ball placed on the target succeeds at once and the episode ends there
    for case in data["success_starts"].as_array().expect("success starts") {
        replay(env.as_mut(), case);
    }
    // the recorded S_0 is the world's
    let s0 = w.sample_train_start(&mut seed::rng(0));
    assert_eq!(s0, start_of(&data["starts"][0]));
}

#[test]
fn robust_starts_move_every_joint_by_at_most_the_noise_and_leave_velocities() {
    let w = world();
    let s0 = w.sample_train_start(&mut seed::rng(0));
    let mut rng = seed::rng(7);
    let starts: Vec<StartState> = (0..200)
        .map(|_| w.sample_robust_start(0, &mut rng))
        .collect();
    let mut widest = 0.0f64;
    for s in &starts {
        assert_eq!(s.qvel, s0.qvel);
        for (q, q0) in s.qpos.iter().zip(&s0.qpos) {
            let d = (q - q0).abs();
            assert!(d < 0.1, "{d}");
            widest = widest.max(d);
        }
    }
    assert!(widest > 0.09, "the draws span the range: {widest}");
    // the scatter's point is the ball's displacement
    let p = w.start_point(&starts[0]).expect("a start point");
    assert_eq!(p, [starts[0].qpos[30], starts[0].qpos[31]]);
    // the same seed, the same starts
    let mut again = seed::rng(7);
    assert_eq!(w.sample_robust_start(0, &mut again), starts[0]);
}
