//! The ant mazes' expert: a missing or foreign walker is refused with what to do; a walker
//! trained on a maze's walking task walks every ant maze; the committed walker meets the
//! mazes' gate.

use funnel_envs::load_shipped;
use funnel_experts::ExpertError;
use funnel_experts::ant::{AntMazeExpert, default_walker};

fn chain(e: &ExpertError) -> String {
    let mut out = e.to_string();
    let mut s = std::error::Error::source(e);
    while let Some(inner) = s {
        out.push_str(": ");
        out.push_str(&inner.to_string());
        s = inner.source();
    }
    out
}

#[test]
fn a_missing_or_foreign_walker_is_refused() {
    let world = load_shipped("ant-umaze").expect("ant maze");
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("policy.safetensors");
    let Err(e) = AntMazeExpert::load(world.as_ref(), &missing) else {
        panic!("no walker file")
    };
    let text = chain(&e);
    assert!(
        text.contains(&missing.display().to_string())
            && text.contains("ant-locomotion/command.txt"),
        "{text}"
    );
    let hopper = funnel_core::paths::experts_dir()
        .join("hopper")
        .join("policy.safetensors");
    let Err(e) = AntMazeExpert::load(world.as_ref(), &hopper) else {
        panic!("a hopper is no walker")
    };
    let text = chain(&e);
    assert!(
        text.contains("'hopper'")
            && text.contains("neither an ant arena nor an ant maze's walking task"),
        "{text}"
    );
    assert!(default_walker().ends_with("ant-locomotion/policy.safetensors"));
    // a walking task has no planner-walker: its observation is the walker's input already
    let walk = load_shipped("ant-umaze-walk").expect("walking task");
    assert!(!AntMazeExpert::supports(walk.as_ref()));
    let Err(e) = AntMazeExpert::load(walk.as_ref(), &hopper) else {
        panic!("a walking task has no planner-walker")
    };
    assert!(chain(&e).contains("walking task"), "{}", chain(&e));
}

/// A walker of the walking task (a few PPO updates: what matters is where it may come from)
/// is the walker of every ant maze with the same ant, and acts on their observations.
#[test]
fn a_walker_of_a_mazes_walking_task_walks_every_ant_maze() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = r#"
env = "ant-umaze-walk"
algorithm = "ppo"
total_steps = 256
eval_episodes = 1

[ppo]
num_steps = 128
num_minibatches = 2
update_epochs = 1
"#;
    let cfg = funnel_config::rl::RlConfig::parse(text, std::path::Path::new("walk.toml"))
        .expect("config");
    let world = load_shipped("ant-umaze-walk").expect("walking task");
    let opts = funnel_rl::run::RunOptions {
        config: cfg,
        seed: 0,
        out: dir.path().to_path_buf(),
        checkpoint_every: 1,
        init: None,
    };
    funnel_rl::run::train(world, &opts, &mut |_| std::ops::ControlFlow::Continue(()))
        .expect("train");
    let walker = dir.path().join(funnel_rl::run::POLICY_FILE);
    for id in ["ant-umaze", "ant-corridor7x7"] {
        let maze = load_shipped(id).expect("ant maze");
        let mut expert = AntMazeExpert::load(maze.as_ref(), &walker)
            .unwrap_or_else(|e| panic!("{id}: {}", chain(&e)));
        let mut rng = funnel_core::seed::rng(1);
        let mut env = maze.make_env();
        let obs = env.reset(&maze.sample_train_start(&mut rng));
        let batch = funnel_envs::Batch {
            rows: 1,
            cols: obs.len(),
            data: obs,
        };
        use funnel_envs::Actor as _;
        let a = expert.act(&batch).expect("act");
        assert_eq!((a.rows, a.cols), (1, 8), "{id}");
    }
}

/// The gate of the committed walker (`experts/ant-locomotion`): the planner-walker expert
/// reaches the goal from at least 19 of 20 S_0 starts on each ant maze (`funnel eval --env
/// ant-<maze> --actor expert` runs 100).
#[test]
fn the_committed_walker_reaches_every_ant_mazes_goal_from_s0() {
    const STARTS: u64 = 20;
    const AT_LEAST: usize = 19;
    let walker = default_walker();
    let mut failed = Vec::new();
    for id in ["ant-umaze", "ant-room5x11", "ant-corridor7x7"] {
        let maze = load_shipped(id).expect("ant maze");
        let mut expert = AntMazeExpert::load(maze.as_ref(), &walker)
            .unwrap_or_else(|e| panic!("{id}: {}", chain(&e)));
        let starts: Vec<_> = (0..STARTS)
            .map(|i| {
                let seed = funnel_core::seed::derive_indexed(0, "walker-gate", i);
                maze.sample_train_start(&mut funnel_core::seed::rng(seed))
            })
            .collect();
        let results = funnel_envs::run_episodes(
            maze.as_ref(),
            &mut expert,
            &starts,
            funnel_envs::RolloutOptions::default(),
            &|_| {},
        )
        .expect("episodes");
        let reached = results.iter().filter(|r| r.success).count();
        println!("{id}: {reached}/{STARTS} from S_0");
        if reached < AT_LEAST {
            failed.push(format!("{id} {reached}/{STARTS}"));
        }
    }
    assert!(failed.is_empty(), "below {AT_LEAST}/{STARTS}: {failed:?}");
}
