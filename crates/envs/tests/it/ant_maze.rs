//! Ant mazes: the reference's edits and the walls are in the model, walls stop the ant, S_R
//! starts touch no wall, the same start and actions give the same episode.

use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::ant_maze::AntMazeWorld;
use funnel_envs::{StartState, World, load_shipped};
use mujoco_rs::prelude::MjData;
use rand::Rng as _;

const MAZES: [&str; 3] = ["ant-umaze", "ant-room5x11", "ant-corridor7x7"];

fn world(id: &str) -> Arc<dyn World> {
    load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

fn ant(w: &dyn World) -> &AntMazeWorld {
    w.as_any()
        .downcast_ref::<AntMazeWorld>()
        .expect("an ant maze")
}

#[test]
fn the_reference_edits_and_the_walls_are_in_the_model() {
    for id in MAZES {
        let w = world(id);
        let m = ant(w.as_ref()).model();
        assert_eq!(m.opt().timestep, 0.03, "{id}");
        assert!(m.actuator_gear().iter().all(|g| g[0] == 10.0), "{id}");
        assert_eq!(m.actuator_gear().len(), 8);
        assert!(m.geom_solref().iter().all(|s| *s == [0.02, 1.0]), "{id}");
        assert!(
            m.geom_solimp().iter().all(|s| s[..3] == [0.8, 0.8, 0.01]),
            "{id}"
        );
        let (walls, ant_geoms) = ant(w.as_ref()).geoms();
        let task = w.maze_task().expect("maze");
        assert_eq!(walls.len(), task.maze.wall_rects().len(), "{id}");
        for &g in walls {
            assert_eq!((m.geom_contype()[g], m.geom_conaffinity()[g]), (1, 1));
        }
        assert_eq!(ant_geoms.len(), 13, "torso + 4 x (hip, leg, ankle)");
        assert_eq!(w.spec().obs_dim, 30);
        assert_eq!(w.spec().act_dim, 8);
    }
}

/// Every S_R start keeps every ant geom clear of every wall.
#[test]
fn s_r_starts_touch_no_wall() {
    for id in MAZES {
        let w = world(id);
        let a = ant(w.as_ref());
        let (walls, ant_geoms) = a.geoms();
        let mut data = MjData::new(a.model());
        for g in 0..w.robust_groups().len() {
            for i in 0..20 {
                let s = w.sample_robust_start(
                    g,
                    &mut seed::rng(seed::derive_indexed(1, id, (g * 20 + i) as u64)),
                );
                s.load_into(&mut data);
                for &wall in walls {
                    for &part in ant_geoms {
                        let d = data.geom_distance(wall, part, 1.0, None);
                        assert!(
                            d > 0.0,
                            "{id} cell {}: geom {part} {d} into wall {wall}",
                            w.robust_groups()[g].label
                        );
                    }
                }
            }
        }
    }
}

/// Pushed at 8 m/s towards the wall above the start cell, the ant stops at the wall's face;
/// the same push in the open carries it well past that distance.
#[test]
fn walls_stop_the_ant() {
    let w = world("ant-umaze");
    let a = ant(w.as_ref());
    let task = w.maze_task().expect("maze");
    let (r, c) = task.maze.start_cell();
    assert!(
        task.maze.is_wall(r as i64 - 1, c as i64),
        "a wall above the start"
    );
    let face = task.maze.cell_rect(r, c).y0;
    let run = |xy: [f64; 2]| -> f64 {
        let mut s = w.sample_train_start(&mut seed::rng(3));
        s.qpos[0] = xy[0];
        s.qpos[1] = xy[1];
        s.qvel = vec![0.0; s.qvel.len()];
        s.qvel[1] = -8.0;
        let mut data = MjData::new(a.model());
        s.load_into(&mut data);
        let mut lowest = xy[1];
        for _ in 0..200 {
            data.step();
            lowest = lowest.min(data.qpos()[1]);
        }
        lowest
    };
    let centre = task.maze.cell_center(r, c);
    let lowest = run([centre[0], face + 1.5]);
    assert!(
        lowest > face + 0.2,
        "the torso ({lowest}) went into the wall's face at {face}"
    );
    let below = task.maze.cell_center(r + 1, c + 1);
    let open = below[1] - run(below);
    assert!(
        open > 1.5 + 0.5,
        "in the open the push carried it only {open}"
    );
}

/// The same start and actions give the same observations; the goal region ends an episode.
#[test]
fn the_same_start_and_actions_give_the_same_episode() {
    let w = world("ant-umaze");
    let start = w.sample_train_start(&mut seed::rng(9));
    let episode = |start: &StartState| -> Vec<Vec<f32>> {
        let mut env = w.make_env();
        let mut rng = seed::rng(5);
        let mut obs = vec![env.reset(start)];
        for _ in 0..50 {
            let a: Vec<f32> = (0..8).map(|_| rng.random_range(-1.0f32..=1.0)).collect();
            obs.push(env.step(&a).obs);
        }
        obs
    };
    let first = episode(&start);
    assert_eq!(first, episode(&start));
    assert_eq!(first[0].len(), 30);
    assert!((first[0][0] as f64 - start.qpos[0]).abs() < 1e-6);
    // a start inside the goal region is a success at the first step
    let goal = w.task_goal().expect("goal").value;
    let mut inside = start.clone();
    inside.qpos[0] = f64::from(goal[0]);
    inside.qpos[1] = f64::from(goal[1]);
    let mut env = w.make_env();
    env.reset(&inside);
    let step = env.step(&[0.0; 8]);
    assert!(step.success && step.done);
}

/// The walking task: the walker's input with the planner's aim, the path gained per second
/// as the reward (a potential: the rewards of an episode add up to the path gained), starts
/// in every cell, success at the goal.
#[test]
fn the_walking_task_rewards_the_path_gained() {
    use funnel_envs::ant_arena::{WALKER_OBS, walker_input};
    use funnel_envs::planner::GridPlanner;
    let w = world("ant-umaze-walk");
    let a = ant(w.as_ref());
    let walk = a.walk().expect("a walking task").clone();
    assert_eq!(w.spec().obs_dim, WALKER_OBS);
    assert!(w.task_goal().is_none(), "no position in its observation");
    let task = w.maze_task().expect("maze").clone();
    // the maze's own planner settings (`[planner]`: the visible aim)
    let planner = GridPlanner::new(&task, "ant-umaze-walk")
        .expect("planner")
        .configured(&a.planner());
    let dt = a.ant().step_seconds();
    let mut rng = seed::rng(7);
    // starts from every part of the maze, not only S_0's cell
    let cells: std::collections::BTreeSet<_> = (0..60)
        .map(|_| {
            let s = w.sample_train_start(&mut rng);
            task.maze.locate([s.qpos[0], s.qpos[1]])
        })
        .collect();
    assert!(cells.len() >= 8, "starts in {} cells", cells.len());
    let start = w.sample_train_start(&mut rng);
    let mut env = w.make_env();
    let obs = env.reset(&start);
    let aim = planner.aim([start.qpos[0], start.qpos[1]]);
    let mut want = Vec::new();
    walker_input(&start.qpos, &start.qvel, aim, walk.max_distance, &mut want);
    assert_eq!(obs, want, "the walker's input with the planner's aim");
    let before = planner.remaining([start.qpos[0], start.qpos[1]]);
    let (mut sum, mut ctrl, mut actions) = (0.0, 0.0, Vec::new());
    for t in 0..40 {
        let action: Vec<f32> = (0..8)
            .map(|i| if (t / 5 + i) % 2 == 0 { 0.8 } else { -0.8 })
            .collect();
        let step = env.step(&action);
        sum += step.reward * dt;
        ctrl += walk.ctrl_cost * action.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() * dt;
        assert!(!step.success, "not at the goal yet");
        actions.push(action);
        if step.done {
            break;
        }
    }
    // the same start and actions in the Table 1 maze (the same physics) show where it went
    let plain = world("ant-umaze");
    let mut replay = plain.make_env();
    let mut last = replay.reset(&start);
    for action in &actions {
        last = replay.step(action).obs;
    }
    let xy = [f64::from(last[0]), f64::from(last[1])];
    let gained = before - planner.remaining(xy);
    assert!(
        gained.abs() > 1e-3,
        "the ant moved along the path: {gained}"
    );
    assert!(
        (sum + ctrl - gained).abs() < 1e-4,
        "rewards {sum} + ctrl cost {ctrl} != path gained {gained}"
    );
    // a start inside the goal: success at once, which ends the episode
    let goal = task.goal_target().expect("goal");
    let mut inside = start.clone();
    inside.qpos[0] = goal[0];
    inside.qpos[1] = goal[1];
    env.reset(&inside);
    let step = env.step(&[0.0; 8]);
    assert!(step.success && step.terminated && step.done);
    // the goal bonus is paid on the step that reaches the goal (corridor7x7's S_0 task: the
    // goal is a point in a corner cell beside two walls)
    let s0 = world("ant-corridor7x7-walk-s0");
    let bonus = ant(s0.as_ref()).walk().expect("a walking task").goal_bonus;
    assert!(bonus > 0.0);
    let goal = s0.maze_task().expect("maze").goal_target().expect("goal");
    let mut start = s0.sample_train_start(&mut rng);
    let mut env = s0.make_env();
    env.reset(&start);
    let away = env.step(&[0.0; 8]);
    assert!(
        !away.success && away.reward.abs() < 0.5 * bonus,
        "{}",
        away.reward
    );
    start.qpos[0] = goal[0];
    start.qpos[1] = goal[1];
    env.reset(&start);
    let there = env.step(&[0.0; 8]);
    assert!(
        there.success && there.reward > 0.9 * bonus,
        "{}",
        there.reward
    );
}

#[test]
fn bad_walking_task_settings_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::create_dir_all(dir.path().join("envs")).expect("mkdir");
    let umaze =
        std::fs::read_to_string(funnel_core::paths::configs_dir().join("envs/point-umaze.toml"))
            .expect("point-umaze");
    let cases = [
        ("max_distance = 0.0", "walk.max_distance"),
        ("ctrl_cost = -1.0", "walk.ctrl_cost"),
        ("goal_bonus = -1.0", "walk.goal_bonus"),
        ("starts = \"anywhere\"", "starts"),
    ];
    for (i, (line, field)) in cases.iter().enumerate() {
        let id = format!("walk{i}");
        // the point maze's layout and goal as an ant maze with a [walk] section
        let text = umaze.replace("kind = \"point-maze\"", "kind = \"ant-maze\"");
        std::fs::write(
            dir.path().join("envs").join(format!("{id}.toml")),
            format!("{text}\n[walk]\n{line}\n"),
        )
        .expect("write");
        let Err(e) = funnel_envs::load_world(&id, dir.path()) else {
            panic!("{line} accepted")
        };
        let chain = format!(
            "{e} {:?}",
            std::error::Error::source(&e).map(|s| s.to_string())
        );
        assert!(chain.contains(field), "{line}: {chain}");
    }
}
