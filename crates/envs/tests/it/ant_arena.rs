//! The ant arena: the walker's input does not depend on the ant's heading or position, the
//! reward is the distance to the target gained per second, an ant on its back ends the
//! episode, the targets are a function of the start, and bad settings are refused by name.

use funnel_core::seed;
use funnel_envs::ant_arena::{AntArenaWorld, walker_input};
use funnel_envs::{StartState, World, load_shipped, load_world};

fn arena() -> std::sync::Arc<dyn World> {
    load_shipped("ant-arena").expect("ant-arena")
}

/// `(w, x, y, z)` turned by `yaw` about the vertical: q_yaw * q.
fn turned(q: [f64; 4], yaw: f64) -> [f64; 4] {
    let (s, c) = (yaw / 2.0).sin_cos();
    let [w, x, y, z] = q;
    [c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w]
}

fn rotate(v: [f64; 2], yaw: f64) -> [f64; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

#[test]
fn the_walker_sees_the_same_state_at_any_heading_and_place() {
    let w = arena();
    let start = w.sample_train_start(&mut seed::rng(3));
    let (qpos, mut qvel) = (start.qpos.clone(), start.qvel.clone());
    qvel[0] = 0.7;
    qvel[1] = -0.2;
    let target = [3.0, 1.5];
    let mut base = Vec::new();
    walker_input(&qpos, &qvel, target, 6.0, &mut base);
    assert_eq!(base.len(), w.spec().obs_dim);
    for (yaw, shift) in [(0.9, [5.0, -2.0]), (-2.5, [-40.0, 13.0]), (3.1, [0.0, 0.0])] {
        let mut q2 = qpos.clone();
        let xy = rotate([qpos[0], qpos[1]], yaw);
        q2[0] = xy[0] + shift[0];
        q2[1] = xy[1] + shift[1];
        let quat = turned([qpos[3], qpos[4], qpos[5], qpos[6]], yaw);
        q2[3..7].copy_from_slice(&quat);
        let mut v2 = qvel.clone();
        let v = rotate([qvel[0], qvel[1]], yaw);
        v2[..2].copy_from_slice(&v);
        let t = rotate(target, yaw);
        let mut seen = Vec::new();
        walker_input(&q2, &v2, [t[0] + shift[0], t[1] + shift[1]], 6.0, &mut seen);
        for (i, (a, b)) in base.iter().zip(&seen).enumerate() {
            assert!(
                (a - b).abs() < 1e-4,
                "yaw {yaw}: component {} {a} vs {b}",
                w.spec().obs_labels[i]
            );
        }
    }
    // a far target is shown at the longest distance, in its direction
    let mut far = Vec::new();
    walker_input(&qpos, &qvel, [qpos[0] + 60.0, qpos[1]], 6.0, &mut far);
    let d = &far[27..29];
    assert!((d[0].hypot(d[1]) - 6.0).abs() < 1e-4, "{d:?}");
}

#[test]
fn the_reward_is_the_distance_gained_per_second() {
    let w = arena();
    assert_eq!(w.spec().obs_labels[27..], ["target_x", "target_y"]);
    let ctrl_cost = w
        .as_any()
        .downcast_ref::<AntArenaWorld>()
        .expect("an arena")
        .targets()
        .ctrl_cost;
    assert!(ctrl_cost > 0.0);
    let mut env = w.make_env();
    let start = w.sample_train_start(&mut seed::rng(5));
    let mut obs = env.reset(&start);
    let seconds = 0.03 * 5.0;
    let mut rng = seed::rng(6);
    for _ in 0..30 {
        let a: Vec<f32> = (0..8)
            .map(|_| rand::Rng::random_range(&mut rng, -1.0..1.0))
            .collect();
        let before = f64::from(obs[27].hypot(obs[28]));
        let step = env.step(&a);
        let after = f64::from(step.obs[27].hypot(step.obs[28]));
        let ctrl: f64 = a.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        let expected = (before - after) / seconds - ctrl_cost * ctrl;
        assert!(
            (step.reward - expected).abs() < 1e-3,
            "{} vs {expected}",
            step.reward
        );
        assert!(!step.done && !step.success);
        obs = step.obs;
    }
}

#[test]
fn the_targets_follow_from_the_start_and_a_fall_ends_the_episode() {
    let w = arena();
    let mut env = w.make_env();
    let a = w.sample_train_start(&mut seed::rng(1));
    let b = w.sample_train_start(&mut seed::rng(2));
    let first = env.reset(&a);
    let other = env.reset(&b);
    assert_ne!(first[27..], other[27..], "another start, another target");
    assert_eq!(env.reset(&a), first, "the same start, the same target");
    // upside down (the torso turned half about x): the first step ends the episode, a fall
    let mut qpos = a.qpos.clone();
    qpos[2] = 0.3;
    qpos[3..7].copy_from_slice(&[0.0, 1.0, 0.0, 0.0]);
    env.reset(&StartState {
        qpos,
        qvel: vec![0.0; 14],
    });
    let step = env.step(&[0.0; 8]);
    assert!(step.terminated && step.done && !step.success);
}

#[test]
fn bad_arena_settings_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::create_dir_all(dir.path().join("envs")).expect("mkdir");
    let cases = [
        ("reach = 2.5", "targets.reach"),
        ("max_distance = 1.0", "targets.max_distance"),
        ("ctrl_cost = -1.0", "targets.ctrl_cost"),
        ("min_distance = 0.0", "targets.min_distance"),
        ("max_turn = 270.0", "targets.max_turn"),
    ];
    for (i, (line, field)) in cases.iter().enumerate() {
        let id = format!("arena{i}");
        std::fs::write(
            dir.path().join("envs").join(format!("{id}.toml")),
            format!("kind = \"ant-arena\"\n[targets]\n{line}\n"),
        )
        .expect("write");
        let Err(e) = load_world(&id, dir.path()) else {
            panic!("{line} accepted")
        };
        assert!(e.to_string().contains(field), "{line}: {e}");
    }
    let w = arena();
    let a = w
        .as_any()
        .downcast_ref::<AntArenaWorld>()
        .expect("an arena");
    assert_eq!(a.model().opt().timestep, 0.03);
    assert!(a.model().actuator_gear().iter().all(|g| g[0] == 10.0));
}
