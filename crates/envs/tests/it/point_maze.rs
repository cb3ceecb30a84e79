//! Point-maze env: determinism, observation layout, walls, success, start distributions, configs.

use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::maze::Rect;
use funnel_envs::{EnvError, StartState, World, load_world};
use rand::Rng as _;

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

const MAZES: [&str; 3] = ["point-umaze", "point-room5x11", "point-corridor7x7"];

fn at(x: f64, y: f64, heading: f64) -> StartState {
    StartState {
        qpos: vec![x, y, heading],
        qvel: vec![0.0; 3],
    }
}

#[test]
fn specs_match_envs_md() {
    for (id, cells) in [
        ("point-umaze", 13),
        ("point-room5x11", 51),
        ("point-corridor7x7", 41),
    ] {
        let w = world(id);
        let s = w.spec();
        assert_eq!((s.obs_dim, s.act_dim, s.horizon), (7, 2, 400), "{id}");
        assert_eq!(
            s.obs_labels,
            ["x", "y", "heading", "vx", "vy", "vheading", "time"]
        );
        assert_eq!(w.robust_groups().len(), cells, "{id}");
        assert_eq!(s.config_hash.len(), 16);
    }
}

#[test]
fn same_start_and_actions_give_identical_episodes() {
    for id in MAZES {
        let w = world(id);
        let run = |seed_value: u64| {
            let mut rng = seed::rng(seed_value);
            let start = w.sample_robust_start(3, &mut rng);
            let mut env = w.make_env();
            let mut trace = vec![env.reset(&start)];
            let mut actions = seed::rng(seed_value + 1);
            for _ in 0..300 {
                let a = [
                    actions.random_range(-1.0f32..=1.0),
                    actions.random_range(-1.0f32..=1.0),
                ];
                let step = env.step(&a);
                trace.push(step.obs);
                if step.done {
                    break;
                }
            }
            trace
        };
        let a = run(11);
        assert_eq!(a, run(11), "{id}: same seed must repeat bit for bit");
        assert_ne!(a, run(12), "{id}: another seed must differ");
    }
}

#[test]
fn observation_layout_and_kinematics() {
    let w = world("point-umaze");
    let mut env = w.make_env();
    let start = StartState {
        qpos: vec![1.0, 2.0, 0.0],
        qvel: vec![0.0; 3],
    };
    let obs = env.reset(&start);
    assert_eq!(obs, vec![1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // full forward at heading 0: x += 0.2
    let step = env.step(&[1.0, 0.0]);
    assert!(
        (step.obs[0] - 1.2).abs() < 1e-6 && (step.obs[1] - 2.0).abs() < 1e-6,
        "{:?}",
        step.obs
    );
    assert!(
        (step.obs[6] - 0.001).abs() < 1e-9,
        "time feature after one step: {}",
        step.obs[6]
    );
    // the env turns first (by 0.25 * a1), then moves along the new heading
    let step = env.step(&[1.0, 1.0]);
    let h = 0.25f64;
    assert!((f64::from(step.obs[2]) - h).abs() < 1e-6);
    assert!((f64::from(step.obs[0]) - (1.2 + 0.2 * h.cos())).abs() < 1e-5);
    assert!((f64::from(step.obs[1]) - (2.0 + 0.2 * h.sin())).abs() < 1e-5);
    // actions are clipped to [-1, 1]: a huge a0 moves exactly 0.2
    let before = env.observe();
    let step = env.step(&[50.0, 0.0]);
    let moved = ((step.obs[0] - before[0]).powi(2) + (step.obs[1] - before[1]).powi(2)).sqrt();
    assert!((moved - 0.2).abs() < 1e-5, "moved {moved}");
    assert_eq!(env.t(), 3);
    // velocities come from qvel
    let mut env = w.make_env();
    let obs = env.reset(&StartState {
        qpos: vec![0.0; 3],
        qvel: vec![0.1, -0.2, 0.3],
    });
    assert_eq!(&obs[3..6], &[0.1, -0.2, 0.3]);
}

#[test]
fn heading_wraps_to_pi() {
    let w = world("point-umaze");
    let mut env = w.make_env();
    env.reset(&at(0.0, 0.0, 3.1));
    let step = env.step(&[0.0, 1.0]);
    let expected = 3.1 + 0.25 - 2.0 * std::f64::consts::PI;
    assert!(
        (f64::from(step.obs[2]) - expected).abs() < 1e-6,
        "{}",
        step.obs[2]
    );
}

#[test]
fn random_walks_never_enter_walls() {
    for id in MAZES {
        let w = world(id);
        let task = w.maze_task().expect("maze");
        let walls: Vec<Rect> = task.maze.wall_rects();
        let mut rng = seed::rng(5);
        for g in 0..w.robust_groups().len() {
            let start = w.sample_robust_start(g, &mut rng);
            let mut env = w.make_env();
            let obs = env.reset(&start);
            let free_start = !task
                .maze
                .collides([f64::from(obs[0]), f64::from(obs[1])], task.agent_radius);
            // a persistent random walk (heading changes slowly) reaches walls often
            for _ in 0..400 {
                let a = [
                    rng.random_range(0.3f32..=1.0),
                    rng.random_range(-0.4f32..=0.4),
                ];
                let step = env.step(&a);
                let xy = [f64::from(step.obs[0]), f64::from(step.obs[1])];
                assert!(
                    !walls.iter().any(|r| r.contains(xy)),
                    "{id}: agent inside a wall at {xy:?}"
                );
                if free_start {
                    assert!(
                        !task.maze.collides(xy, task.agent_radius),
                        "{id}: agent within radius of a wall at {xy:?}"
                    );
                }
            }
        }
    }
}

/// One step of `a0 = 1` along `heading` from (x, y) at rest in umaze; the new (x, y).
fn umaze_move(x: f64, y: f64, heading: f64) -> (f64, f64) {
    let w = world("point-umaze");
    let mut env = w.make_env();
    env.reset(&at(x, y, heading));
    let step = env.step(&[1.0, 0.0]);
    (f64::from(step.obs[0]), f64::from(step.obs[1]))
}

#[test]
fn a_move_into_a_wall_bounces_back_with_restitution() {
    // umaze: the wall left of the start cell is the square x <= -4; grown by the radius 0.4
    // its line is x = -3.6. From x = -3.5 a step of 0.2 ends at -3.7, 0.1 past the line: the
    // agent is reflected to -3.6 + 0.8 * 0.1
    let (x, y) = umaze_move(-3.5, 0.0, std::f64::consts::PI);
    assert!((x + 3.52).abs() < 1e-5 && y.abs() < 1e-5, "({x}, {y})");
    // turning still happens
    let w = world("point-umaze");
    let mut env = w.make_env();
    env.reset(&at(-3.5, 0.0, std::f64::consts::PI));
    let step = env.step(&[0.0, 1.0]);
    assert!(
        (f64::from(step.obs[2]) - (std::f64::consts::PI + 0.25 - 2.0 * std::f64::consts::PI)).abs()
            < 1e-6
    );
}

#[test]
fn a_move_into_a_wall_at_45_degrees_slides_along_it() {
    // the wall above the start cell has its line at y = -3.6; from (0, -3.5) a step towards
    // (+x, -y) crosses it at (0.1, -3.6) and keeps 0.8 of the mirrored rest: along the wall
    let (x, y) = umaze_move(0.0, -3.5, -std::f64::consts::FRAC_PI_4);
    let rest = 0.2 * std::f64::consts::FRAC_1_SQRT_2 - 0.1;
    assert!((x - (0.1 + 0.8 * rest)).abs() < 1e-5, "x {x}");
    assert!((y - (-3.6 + 0.8 * rest)).abs() < 1e-5, "y {y}");
    assert!(y > -3.6 && x > 0.1);
}

#[test]
fn a_move_into_a_corner_stays_out_of_both_walls() {
    // the top-left corner of the start cell: reflected in one wall line, the move would
    // cross the other, so the agent stays where it was
    let (x, y) = umaze_move(-3.5, -3.5, -3.0 * std::f64::consts::FRAC_PI_4);
    assert!(
        (x + 3.5).abs() < 1e-5 && (y + 3.5).abs() < 1e-5,
        "({x}, {y})"
    );
}

#[test]
fn success_at_the_region_boundary() {
    let w = world("point-umaze");
    let mut env = w.make_env();
    for (x, y, inside) in [
        (0.0, 32.0, true),
        (-2.0, 34.0, true),
        (0.001, 32.0, false),
        (0.0, 31.999, false),
        (-3.0, 20.0, false),
    ] {
        env.reset(&at(x, y, 0.0));
        assert_eq!(env.success(), inside, "umaze goal at ({x}, {y})");
    }
    // first-hit: stepping across x = 0 into the region ends the episode with success
    env.reset(&at(0.1, 33.0, std::f64::consts::PI));
    assert!(!env.success());
    let step = env.step(&[1.0, 0.0]);
    assert!(step.success && step.done, "{step:?}");

    let w = world("point-room5x11");
    let mut env = w.make_env();
    for (x, y, inside) in [
        (40.0, 0.0, true),
        (39.41, 0.0, true),
        (39.39, 0.0, false),
        (40.0, 0.61, false),
    ] {
        env.reset(&at(x, y, 0.0));
        assert_eq!(env.success(), inside, "room5x11 goal at ({x}, {y})");
    }
}

#[test]
fn episode_ends_at_the_horizon() {
    let w = world("point-corridor7x7");
    let mut env = w.make_env();
    env.reset(&at(0.0, 0.0, 0.0));
    for t in 1..=400 {
        let step = env.step(&[0.0, 0.0]);
        assert_eq!(step.done, t == 400, "t = {t}");
        assert!(!step.success);
    }
}

#[test]
fn robust_starts_lie_in_their_shrunk_cells() {
    for id in MAZES {
        let w = world(id);
        let task = w.maze_task().expect("maze");
        let mut rng = seed::rng(9);
        for (g, group) in w.robust_groups().iter().enumerate() {
            let (r, c) = group.cell.expect("maze groups are cells");
            let rect = task.maze.shrunk_cell(r, c, 1.0);
            let cell = task.maze.cell_rect(r, c);
            // a side is pulled in by 1 exactly when a wall is behind it
            let (ri, ci) = (r as i64, c as i64);
            for (shrunk, wall) in [
                (rect.x0 - cell.x0, task.maze.is_wall(ri, ci - 1)),
                (cell.x1 - rect.x1, task.maze.is_wall(ri, ci + 1)),
                (rect.y0 - cell.y0, task.maze.is_wall(ri - 1, ci)),
                (cell.y1 - rect.y1, task.maze.is_wall(ri + 1, ci)),
            ] {
                assert!(
                    (shrunk - if wall { 1.0 } else { 0.0 }).abs() < 1e-12,
                    "{id} {}",
                    group.label
                );
            }
            let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
            for _ in 0..200 {
                let s = w.sample_robust_start(g, &mut rng);
                let xy = [s.qpos[0], s.qpos[1]];
                assert!(
                    rect.contains(xy),
                    "{id} {}: {xy:?} outside {rect:?}",
                    group.label
                );
                assert!(s.qpos[2].abs() <= 0.1 && s.qvel.len() == 3);
                for k in 0..2 {
                    lo[k] = lo[k].min(xy[k]);
                    hi[k] = hi[k].max(xy[k]);
                }
            }
            // uniform over the whole box: 200 draws reach within 10% of every side
            let span = [rect.x1 - rect.x0, rect.y1 - rect.y0];
            assert!(
                lo[0] - rect.x0 < 0.1 * span[0] && rect.x1 - hi[0] < 0.1 * span[0],
                "{id} {}",
                group.label
            );
            assert!(
                lo[1] - rect.y0 < 0.1 * span[1] && rect.y1 - hi[1] < 0.1 * span[1],
                "{id} {}",
                group.label
            );
        }
    }
}

#[test]
fn observations_stay_within_the_bounds() {
    let w = world("point-umaze");
    let (lo, hi) = w.obs_bounds();
    assert_eq!((lo.len(), hi.len()), (7, 7));
    assert_eq!((lo[0], hi[0], lo[1], hi[1]), (-4.0, 20.0, -4.0, 36.0));
    // velocities and time are unbounded, as in the reference (a tight bound on a dimension
    // stops the dynamics models learning it: see `obs_bounds`)
    assert!(lo[3..].iter().all(|&l| l == f32::MIN), "{lo:?}");
    assert!(hi[3..].iter().all(|&h| h == f32::MAX), "{hi:?}");
    let mut rng = seed::rng(2);
    let mut env = w.make_env();
    for g in 0..w.robust_groups().len() {
        let mut obs = env.reset(&w.sample_robust_start(g, &mut rng));
        for _ in 0..400 {
            assert!(
                obs.iter()
                    .zip(&lo)
                    .zip(&hi)
                    .all(|((o, l), h)| o >= l && o <= h),
                "{obs:?}"
            );
            let step = env.step(&[
                rng.random_range(-1.0f32..=1.0),
                rng.random_range(-1.0f32..=1.0),
            ]);
            if step.done {
                break;
            }
            obs = step.obs;
        }
    }
}

#[test]
fn train_starts_are_the_noisy_origin() {
    let w = world("point-room5x11");
    let mut rng = seed::rng(1);
    let starts: Vec<StartState> = (0..500).map(|_| w.sample_train_start(&mut rng)).collect();
    assert!(starts.iter().all(|s| s.qpos.iter().all(|q| q.abs() <= 0.1)));
    let mean_vx = starts.iter().map(|s| s.qvel[0]).sum::<f64>() / 500.0;
    let var_vx = starts
        .iter()
        .map(|s| (s.qvel[0] - mean_vx).powi(2))
        .sum::<f64>()
        / 499.0;
    assert!(
        mean_vx.abs() < 0.03 && (var_vx.sqrt() - 0.1).abs() < 0.02,
        "qvel noise mean {mean_vx} std {}",
        var_vx.sqrt()
    );
}

fn write_config(dir: &std::path::Path, id: &str, text: &str) {
    std::fs::create_dir_all(dir.join("envs")).expect("mkdir");
    std::fs::write(dir.join("envs").join(format!("{id}.toml")), text).expect("write");
}

#[test]
fn a_new_maze_is_a_new_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_config(
        dir.path(),
        "point-tiny",
        "kind = \"point-maze\"\nscale = 4.0\nlayout = [\"B B B B\", \"B R E B\", \"B B B B\"]\n[goal]\npoint = [4.0, 0.0]\nradius = 0.6\n",
    );
    let w = load_world("point-tiny", dir.path()).expect("tiny maze loads");
    assert_eq!(w.robust_groups().len(), 2);
}

#[test]
fn bad_configs_name_file_and_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let base = "kind = \"point-maze\"\nscale = 4.0\nlayout = [\"B B B B\", \"B R E B\", \"B B B B\"]\n[goal]\npoint = [4.0, 0.0]\nradius = 0.6\n";
    let cases = [
        ("typo", base.replace("scale", "scael"), "scael"),
        (
            "badcell",
            base.replace("B R E B", "B R X B"),
            "row 1, column 2",
        ),
        (
            "agent",
            format!("{base}[agent]\nradius = -1.0\n"),
            "agent.radius",
        ),
        (
            "kind",
            base.replace("point-maze", "hover-maze"),
            "hover-maze",
        ),
        ("goal", base.replace("radius = 0.6\n", ""), "goal.radius"),
        (
            "type",
            base.replace("scale = 4.0", "scale = \"big\""),
            "scale",
        ),
    ];
    for (id, text, needle) in cases {
        write_config(dir.path(), id, &text);
        let err = load_world(id, dir.path())
            .err()
            .unwrap_or_else(|| panic!("{id} must be rejected"));
        let msg = funnel_core::error_chain(&err);
        assert!(
            msg.contains(needle),
            "{id}: `{msg}` should mention `{needle}`"
        );
        assert!(
            msg.contains(&format!("{id}.toml")),
            "{id}: `{msg}` should name the file"
        );
    }
    match load_world("nope", &funnel_core::paths::configs_dir()) {
        Err(EnvError::UnknownEnv { available, .. }) => assert!(available.contains("point-umaze")),
        other => panic!("expected UnknownEnv, got {:?}", other.err()),
    }
}
