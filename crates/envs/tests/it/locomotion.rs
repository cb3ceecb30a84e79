//! Locomotion robots: parity with gymnasium 1.4.0's v5 envs (values recorded once by
//! scripts/record_locomotion_parity.py), the dynamics scaling, starts and config errors.

use std::path::Path;
use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::{StartState, SuccessRule, World, load_world};
use serde_json::Value;

use super::floats;

const ROBOTS: [(&str, usize, usize); 4] = [
    ("hopper", 11, 3),
    ("walker2d", 17, 6),
    ("half-cheetah", 17, 6),
    ("ant", 27, 8),
];
/// Observations are f32 here; both sides run MuJoCo 3.17.0 on the same f32-valued actions.
const OBS_TOL: f64 = 1e-5;
const REWARD_TOL: f64 = 1e-9;

fn recorded() -> Value {
    super::recorded("locomotion_parity.json")
}

fn shipped_text(id: &str) -> String {
    let path = funnel_core::paths::configs_dir().join(format!("envs/{id}.toml"));
    std::fs::read_to_string(path).expect("shipped config")
}

/// A configs dir holding one env file.
fn configs_with(dir: &Path, id: &str, text: &str) {
    std::fs::create_dir_all(dir.join("envs")).expect("mkdir");
    std::fs::write(dir.join(format!("envs/{id}.toml")), text).expect("write");
}

fn world_for(case: &str) -> (Arc<dyn World>, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("tmp");
    let w = if case == "hopper-rescaled" {
        let text = shipped_text("hopper")
            .replace("gravity_scale = 1.0", "gravity_scale = 1.5")
            .replace("mass_scale = 1.0", "mass_scale = 0.5");
        configs_with(dir.path(), case, &text);
        load_world(case, dir.path())
    } else {
        funnel_envs::load_shipped(case)
    };
    (w.unwrap_or_else(|e| panic!("{case}: {e}")), dir)
}

#[test]
fn specs_are_gymnasium_v5s() {
    for (id, obs, act) in ROBOTS {
        let (w, _dir) = world_for(id);
        let s = w.spec();
        assert_eq!((s.obs_dim, s.act_dim, s.horizon), (obs, act, 1000), "{id}");
        assert_eq!(s.obs_labels.len(), obs, "{id}");
        assert_eq!(s.success_rule, SuccessRule::FinalStep, "{id}");
    }
}

#[test]
fn steps_match_gymnasium_step_by_step() {
    let data = recorded();
    let cases = data.as_object().expect("cases");
    assert_eq!(cases.len(), 5);
    for (name, case) in cases {
        let (w, _dir) = world_for(name);
        let mut env = w.make_env();
        let start = StartState {
            qpos: floats(&case["start"]["qpos"]),
            qvel: floats(&case["start"]["qvel"]),
        };
        let obs0 = env.reset(&start);
        let mut worst = max_diff(&obs0, &floats(&case["obs0"]));
        assert!(worst < 1e-6, "{name}: first observation off by {worst}");
        let actions = case["actions"].as_array().expect("actions");
        let rewards = floats(&case["rewards"]);
        let mut worst_reward = 0.0f64;
        for (t, a) in actions.iter().enumerate() {
            let a: Vec<f32> = floats(a).into_iter().map(|x| x as f32).collect();
            let step = env.step(&a);
            let d = max_diff(&step.obs, &floats(&case["obs"][t]));
            assert!(d < OBS_TOL, "{name} step {t}: observation off by {d}");
            worst = worst.max(d);
            let dr = (step.reward - rewards[t]).abs();
            assert!(
                dr < REWARD_TOL,
                "{name} step {t}: reward {} vs {}",
                step.reward,
                rewards[t]
            );
            worst_reward = worst_reward.max(dr);
            let terminated = case["terminated"][t].as_bool().expect("bool");
            assert_eq!(step.terminated, terminated, "{name} step {t}: terminated");
            assert_eq!(step.done, terminated, "{name} step {t}: done");
            assert_eq!(step.success, !terminated || name == "half-cheetah");
        }
        println!(
            "{name}: {} steps, worst observation error {worst:.2e}, reward {worst_reward:.2e}",
            actions.len()
        );
    }
}

fn max_diff(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_horizon_truncates_and_halfcheetah_never_terminates() {
    let (w, _dir) = world_for("half-cheetah");
    let mut env = w.make_env();
    env.reset(&w.sample_train_start(&mut seed::rng(1)));
    for t in 1..=1000 {
        let step = env.step(&[0.3, -0.2, 0.1, 0.5, -0.5, 0.0]);
        assert!(!step.terminated);
        assert_eq!(step.done, t == 1000, "t = {t}");
        if t == 1000 {
            assert!(step.truncated());
        }
    }
}

#[test]
fn starts_are_seeded_and_robust_starts_spread_wider() {
    let (w, _dir) = world_for("hopper");
    let spread = |draw: &dyn Fn(u64) -> StartState| {
        let qpos0 = draw(0).qpos;
        (1..50)
            .map(|i| {
                let q = draw(i).qpos;
                q.iter()
                    .zip(&qpos0)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    };
    let train = |i: u64| w.sample_train_start(&mut seed::rng(seed::derive_indexed(5, "s", i)));
    let robust = |i: u64| w.sample_robust_start(0, &mut seed::rng(seed::derive_indexed(5, "r", i)));
    assert_eq!(train(3), train(3));
    let (a, b) = (spread(&train), spread(&robust));
    assert!(
        a > 0.0 && a <= 0.01 && b > 0.02 && b <= 0.1,
        "S_0 {a}, S_R {b}"
    );
}

#[test]
fn heavier_gravity_makes_a_passive_hopper_fall_sooner() {
    let fall_step = |gravity: &str| {
        let dir = tempfile::tempdir().expect("tmp");
        let text = shipped_text("hopper").replace("gravity_scale = 1.0", gravity);
        configs_with(dir.path(), "h", &text);
        let w = load_world("h", dir.path()).expect("world");
        let mut env = w.make_env();
        env.reset(&w.sample_train_start(&mut seed::rng(0)));
        (1..=1000)
            .find(|_| env.step(&[0.0, 0.0, 0.0]).terminated)
            .expect("a passive hopper falls")
    };
    let (light, normal, heavy) = (
        fall_step("gravity_scale = 0.5"),
        fall_step("gravity_scale = 1.0"),
        fall_step("gravity_scale = 1.5"),
    );
    assert!(light > normal && normal > heavy, "{light} {normal} {heavy}");
}

#[test]
fn bad_configs_name_the_field() {
    let text = shipped_text("hopper");
    for (from, to, field) in [
        ("frame_skip = 4", "frame_skip = 0", "frame_skip"),
        ("mass_scale = 1.0", "mass_scale = -1.0", "mass_scale"),
        ("qpos = 1, range", "qpos = 99, range", "healthy.z.qpos"),
        ("[-0.2, 0.2]", "[0.2, -0.2]", "healthy.angle.range"),
        ("hopper.xml", "nope.xml", "model"),
    ] {
        let dir = tempfile::tempdir().expect("tmp");
        assert!(text.contains(from), "{from}");
        configs_with(dir.path(), "bad", &text.replace(from, to));
        let err = match load_world("bad", dir.path()) {
            Ok(_) => panic!("{to}: accepted"),
            Err(e) => e.to_string(),
        };
        assert!(err.contains(&format!("`{field}`")), "{to}: {err}");
    }
    let dir = tempfile::tempdir().expect("tmp");
    configs_with(
        dir.path(),
        "bad",
        &text.replace("forward_reward_weight", "forward_weight"),
    );
    let err = funnel_core::error_chain(&load_world("bad", dir.path()).err().expect("rejected"));
    assert!(err.contains("forward_weight"), "{err}");
}

#[test]
fn a_variant_extends_its_parent_and_only_changes_what_it_says() {
    let base = funnel_envs::load_shipped("hopper").expect("hopper");
    let heavy = funnel_envs::load_shipped("hopper-gravity1.5").expect("variant");
    let (b, h) = (base.spec(), heavy.spec());
    assert_eq!(
        (b.obs_dim, b.act_dim, b.horizon),
        (h.obs_dim, h.act_dim, h.horizon)
    );
    assert_ne!(b.config_hash, h.config_hash);
    let gravity = |w: &Arc<dyn World>| {
        w.as_any()
            .downcast_ref::<funnel_envs::locomotion::LocomotionWorld>()
            .expect("locomotion")
            .model()
            .opt()
            .gravity[2]
    };
    assert!((gravity(&heavy) - 1.5 * gravity(&base)).abs() < 1e-12);
    let dir = tempfile::tempdir().expect("tmp");
    configs_with(dir.path(), "a", "extends = \"b\"\n");
    configs_with(dir.path(), "b", "extends = \"a\"\n");
    configs_with(dir.path(), "c", "extends = \"nothing\"\n");
    for (id, want) in [("a", "a cycle"), ("c", "no env 'nothing'")] {
        let e = load_world(id, dir.path())
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("`extends`") && e.contains(want), "{id}: {e}");
    }
}

/// Every shipped dynamics variant of a robot (`<robot>-gravity<g>`, `-mass<m>`, both) loads,
/// keeps its robot's shapes and scales its gravity and its total mass by what its id says.
#[test]
fn every_shipped_dynamics_variant_scales_what_its_name_says() {
    let configs = funnel_core::paths::configs_dir();
    let model = |w: &Arc<dyn World>| {
        let m = w
            .as_any()
            .downcast_ref::<funnel_envs::locomotion::LocomotionWorld>()
            .expect("locomotion")
            .model();
        (m.opt().gravity[2], m.body_mass().iter().sum::<f64>())
    };
    let mut n = 0;
    for (robot, obs, act) in ROBOTS {
        let base = funnel_envs::load_shipped(robot).expect("robot");
        let (g0, m0) = model(&base);
        for id in funnel_envs::available_envs(&configs) {
            let Some(rest) = id.strip_prefix(&format!("{robot}-")) else {
                continue;
            };
            let scale = |key: &str| {
                rest.split('-')
                    .find_map(|part| part.strip_prefix(key))
                    .and_then(|v| v.parse::<f64>().ok())
            };
            let (g, m) = (scale("gravity"), scale("mass"));
            if g.is_none() && m.is_none() {
                continue;
            }
            let w = funnel_envs::load_shipped(&id).unwrap_or_else(|e| panic!("{id}: {e}"));
            assert_eq!((w.spec().obs_dim, w.spec().act_dim), (obs, act), "{id}");
            let (gv, mv) = model(&w);
            assert!(
                (gv - g.unwrap_or(1.0) * g0).abs() < 1e-9,
                "{id}: gravity {gv}"
            );
            assert!(
                (mv - m.unwrap_or(1.0) * m0).abs() < 1e-6 * m0,
                "{id}: mass {mv}"
            );
            n += 1;
        }
    }
    // hopper and walker2d: 4 single and 4 corner variants each; half-cheetah and ant alike
    assert_eq!(n, 32);
}
