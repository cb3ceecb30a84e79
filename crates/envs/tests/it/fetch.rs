//! Fetch Push and PickAndPlace: parity with gymnasium-robotics (values recorded once by
//! scripts/record_fetch_parity.py), the fixed placements, S_R and determinism.

use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::fetch::FetchWorld;
use funnel_envs::{StartState, SuccessRule, World, load_world};
use serde_json::Value;

use super::floats;

const TASKS: [&str; 2] = ["fetch-push", "fetch-pick-and-place"];
/// Observation components 0..9 are positions (grip, object, object - grip).
const POSITIONS: usize = 9;
const POSITION_TOL: f64 = 1e-5;
/// Rotations, finger state and velocities (per-step displacements, metres or radians).
const OTHER_TOL: f64 = 1e-4;

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

fn fetch(w: &Arc<dyn World>) -> &FetchWorld {
    w.as_any()
        .downcast_ref::<FetchWorld>()
        .expect("a Fetch world")
}

fn recorded() -> Value {
    super::recorded("fetch_parity.json")
}

fn start_of(case: &Value) -> StartState {
    StartState {
        qpos: floats(&case["start"]["qpos"]),
        qvel: floats(&case["start"]["qvel"]),
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn specs_are_the_fetch_tasks_of_envs_md() {
    for id in TASKS {
        let w = world(id);
        let s = w.spec();
        assert_eq!((s.obs_dim, s.act_dim, s.horizon), (25, 4, 50), "{id}");
        assert_eq!(s.success_rule, SuccessRule::FinalStep, "{id}");
        assert_eq!(w.robust_groups().len(), 1, "{id}");
    }
    assert!(fetch(&world("fetch-push")).block_gripper());
    assert!(!fetch(&world("fetch-pick-and-place")).block_gripper());
}

#[test]
fn placement_matches_the_reference() {
    let data = recorded();
    for id in TASKS {
        let w = world(id);
        let f = fetch(&w);
        let task = &data["tasks"][id];
        let g = f.initial_gripper();
        let d = max_abs_diff(&g, &floats(&task["initial_gripper"]));
        assert!(d < POSITION_TOL, "{id}: initial gripper off by {d}");
        let d = max_abs_diff(&f.goal(), &floats(&task["goal"]));
        assert!(d < POSITION_TOL, "{id}: goal off by {d}");
        let o = f.object_xy();
        assert!((o[0] - g[0] - 0.0375).abs() < 1e-12 && (o[1] - g[1] - 0.0375).abs() < 1e-12);
    }
}

#[test]
fn starts_match_the_reference() {
    let data = recorded();
    for id in TASKS {
        let w = world(id);
        let f = fetch(&w);
        for case in data["tasks"][id]["cases"].as_array().expect("cases") {
            let ours = match case["sr_offset"].as_array() {
                None => w.sample_train_start(&mut seed::rng(0)),
                Some(_) => {
                    let o = floats(&case["sr_offset"]);
                    f.robust_start_at([o[0], o[1]])
                }
            };
            let theirs = start_of(case);
            let dq = max_abs_diff(&ours.qpos, &theirs.qpos);
            let dv = max_abs_diff(&ours.qvel, &theirs.qvel);
            assert!(
                dq < POSITION_TOL,
                "{id} {}: qpos off by {dq}",
                case["sr_offset"]
            );
            assert!(
                dv < OTHER_TOL,
                "{id} {}: qvel off by {dv}",
                case["sr_offset"]
            );
        }
    }
}

#[test]
fn observations_match_the_reference_step_by_step() {
    let data = recorded();
    for id in TASKS {
        let w = world(id);
        let task = &data["tasks"][id];
        let actions: Vec<Vec<f32>> = task["actions"]
            .as_array()
            .expect("actions")
            .iter()
            .map(|a| floats(a).into_iter().map(|x| x as f32).collect())
            .collect();
        for case in task["cases"].as_array().expect("cases") {
            let mut env = w.make_env();
            let expected: Vec<Vec<f64>> = case["obs"]
                .as_array()
                .expect("obs")
                .iter()
                .map(floats)
                .collect();
            let successes: Vec<bool> = case["success"]
                .as_array()
                .expect("success")
                .iter()
                .map(|b| b.as_bool().expect("bool"))
                .collect();
            let mut obs = env.reset(&start_of(case));
            let (mut worst_pos, mut worst_other) = (0.0f64, 0.0f64);
            for t in 0..=actions.len() {
                let want = &expected[t];
                for (i, (o, e)) in obs.iter().zip(want).enumerate() {
                    let d = (f64::from(*o) - e).abs();
                    let (tol, worst) = if i < POSITIONS {
                        (POSITION_TOL, &mut worst_pos)
                    } else {
                        (OTHER_TOL, &mut worst_other)
                    };
                    *worst = worst.max(d);
                    assert!(
                        d < tol,
                        "{id} {} step {t}: obs[{i}] = {o}, reference {e} (off by {d})",
                        case["sr_offset"]
                    );
                }
                if t < actions.len() {
                    let step = env.step(&actions[t]);
                    assert_eq!(step.success, successes[t], "{id} step {t}: success");
                    assert_eq!(step.done, t + 1 == actions.len(), "{id} step {t}: done");
                    obs = step.obs;
                }
            }
            println!(
                "{id} {}: worst position error {worst_pos:.2e}, other {worst_other:.2e}",
                case["sr_offset"]
            );
        }
    }
}

#[test]
fn robust_starts_spread_over_the_square_and_are_deterministic() {
    for id in TASKS {
        let w = world(id);
        let f = fetch(&w);
        let g = f.initial_gripper();
        let draw =
            |i: u64| w.sample_robust_start(0, &mut seed::rng(seed::derive_indexed(3, "t", i)));
        let starts: Vec<StartState> = (0..12).map(draw).collect();
        assert_eq!(starts[5], draw(5), "{id}: same rng, same start");
        let xy: Vec<[f64; 3]> = starts.iter().map(|s| f.gripper_position(s)).collect();
        for p in &xy {
            // the arm settles close to its target within the square (+ a little lag)
            assert!(
                (p[0] - g[0]).abs() < 0.16 && (p[1] - g[1]).abs() < 0.16,
                "{id}: {p:?}"
            );
        }
        let spread = xy.iter().map(|p| p[0]).fold(f64::MIN, f64::max)
            - xy.iter().map(|p| p[0]).fold(f64::MAX, f64::min);
        assert!(spread > 0.1, "{id}: starts spread only {spread} m in x");
    }
}

#[test]
fn the_object_stays_within_5mm_when_the_arm_holds_still() {
    for id in TASKS {
        let w = world(id);
        let f = fetch(&w);
        let mut env = w.make_env();
        let first = env.reset(&w.sample_train_start(&mut seed::rng(0)));
        let o = f.object_xy();
        assert!(
            (f64::from(first[3]) - o[0]).abs() < 1e-5 && (f64::from(first[4]) - o[1]).abs() < 1e-5
        );
        let mut last = first.clone();
        for _ in 0..50 {
            last = env.step(&[0.0, 0.0, 0.0, 0.0]).obs;
        }
        for i in 3..6 {
            assert!(
                (last[i] - first[i]).abs() < 5e-3,
                "{id}: object moved in axis {} by {} (grip {:?} -> {:?})",
                i - 3,
                last[i] - first[i],
                &first[..3],
                &last[..3]
            );
        }
    }
}

#[test]
fn bad_fetch_configs_name_file_and_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::create_dir_all(dir.path().join("envs")).expect("mkdir");
    let base =
        std::fs::read_to_string(funnel_core::paths::configs_dir().join("envs/fetch-push.toml"))
            .expect("config");
    let cases = [
        (
            "missing-model",
            base.replace("fetch/push.xml", "fetch/nothing.xml"),
            "model",
        ),
        (
            "joint-width",
            base.replace(
                "\"robot0:slide0\" = [0.405]",
                "\"robot0:slide0\" = [0.405, 1.0]",
            ),
            "initial_qpos.robot0:slide0",
        ),
        (
            "unknown-joint",
            base.replace("\"robot0:slide0\"", "\"robot0:slide9\""),
            "robot0:slide9",
        ),
        (
            "typo",
            base.replace("substeps = 20", "substep = 20"),
            "substep",
        ),
        (
            "zero-horizon",
            base.replace("horizon = 50", "horizon = 0"),
            "horizon",
        ),
        (
            "no-trials",
            base.replace("trials = 10000", "trials = 0"),
            "eval.trials",
        ),
        (
            "nan-lift",
            base.replace("lift = 0.02", "lift = nan"),
            "robust.lift",
        ),
        (
            "inf-offset",
            base.replace("goal_offset = [0.075, 0.075]", "goal_offset = [inf, 0.075]"),
            "goal_offset",
        ),
        (
            "negative-range",
            base.replace("range = [0.15, 0.15]", "range = [-0.15, 0.15]"),
            "robust.range",
        ),
    ];
    for (id, text, needle) in cases {
        std::fs::write(dir.path().join("envs").join(format!("{id}.toml")), &text).expect("write");
        let msg = match load_world(id, dir.path()) {
            Ok(_) => panic!("{id} must be rejected"),
            Err(e) => funnel_core::error_chain(&e),
        };
        assert!(
            msg.contains(needle),
            "{id}: `{msg}` should mention `{needle}`"
        );
        assert!(
            msg.contains(&format!("{id}.toml")),
            "{id}: `{msg}` should name the file"
        );
    }
}
