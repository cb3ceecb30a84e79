//! Every committed RL expert (`experts/<env>/policy.safetensors`, trained by `funnel rl
//! train` with the command in its `command.txt`) belongs to its env's config as it is now,
//! recorded a mean return of at least its gate over its 10 final episodes, and still scores
//! that over the first 3 of them. The point mazes' SAC demonstrators are gated by success
//! from S_0 instead: at least 99% of their recorded final episodes (100), and 95% of 50
//! more here (seeded, so the same every run).
//! The ant mazes' walker (`experts/ant-locomotion`, trained in an ant arena or on a maze's
//! walking task) is gated by the mazes themselves: funnel-experts' `ant` tests.

use std::path::Path;
use std::sync::Arc;

use funnel_envs::World;
use funnel_rl::policy::RlPolicy;
use funnel_rl::run::{self, TrainLog};

/// The gates: mean return of the mean action over 10 episodes from S_0.
fn gate(env: &str) -> Option<f64> {
    if env.starts_with("hopper") {
        Some(2500.0)
    } else if env.starts_with("walker2d") {
        Some(3000.0)
    } else {
        None
    }
}

/// The point mazes' demonstrators: success from S_0 (the gate).
const SUCCESS_GATE: f64 = 0.99;

/// Episodes of a point-maze demonstrator run again here (a point maze steps fast), and the
/// share of them that must succeed.
const SUCCESS_EPISODES: usize = 50;
const SUCCESS_AGAIN: f64 = 0.95;

/// Experts whose directory is not named for their env: (directory, the envs it may have
/// been trained on).
const NAMED_FOR_USE: [(&str, &[&str]); 1] = [(
    "ant-locomotion",
    &[
        "ant-arena",
        "ant-arena-path",
        "ant-umaze-walk",
        "ant-room5x11-walk",
        "ant-corridor7x7-walk",
        "ant-umaze-walk-s0",
        "ant-room5x11-walk-s0",
        "ant-corridor7x7-walk-s0",
    ],
)];

#[test]
fn committed_experts_pass_their_gates() {
    let root = funnel_core::paths::experts_dir();
    let Ok(entries) = std::fs::read_dir(&root) else {
        panic!("no experts directory at {}", root.display());
    };
    let mut checked = 0;
    for entry in entries.flatten() {
        let dir = entry.path();
        let policy_path = dir.join(run::POLICY_FILE);
        if !policy_path.is_file() {
            continue;
        }
        let env = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let log: TrainLog = serde_json::from_str(
            &std::fs::read_to_string(dir.join(run::LOG_FILE)).expect("train_log.json"),
        )
        .expect("a train log");
        assert!(
            Path::new(&dir.join("command.txt")).is_file(),
            "{env}: no command.txt"
        );
        if let Some((_, trained_on)) = NAMED_FOR_USE.iter().find(|(d, _)| *d == env) {
            assert!(
                trained_on.contains(&log.env.as_str()),
                "{env}: trained on '{}', not one of {trained_on:?}",
                log.env
            );
            load_checked(&log.env, &log, &dir);
            checked += 1;
            continue;
        }
        let (mut policy, world) = load_checked(&env, &log, &dir);
        if env.starts_with("point-") {
            assert!(
                log.eval.success_rate >= SUCCESS_GATE,
                "{env}: recorded success {:.3} < {SUCCESS_GATE}",
                log.eval.success_rate
            );
            let seed = funnel_core::seed::derive(log.seed, "experts-test");
            let e = run::evaluate(world.as_ref(), &mut policy, SUCCESS_EPISODES, seed)
                .expect("episodes");
            assert!(
                e.success_rate >= SUCCESS_AGAIN,
                "{env}: success {:.3} over {SUCCESS_EPISODES} new episodes < {SUCCESS_AGAIN}",
                e.success_rate
            );
        } else {
            let gate = gate(&env).unwrap_or_else(|| panic!("{env}: no gate for this expert"));
            assert!(
                log.eval.return_mean >= gate,
                "{env}: recorded return {:.0} < {gate}",
                log.eval.return_mean
            );
            let e = run::evaluate(world.as_ref(), &mut policy, 3, log.seed).expect("episodes");
            assert!(
                e.return_mean >= gate,
                "{env}: 3 episodes return {:.0} < {gate}",
                e.return_mean
            );
        }
        checked += 1;
    }
    assert!(checked > 0, "no committed expert under {}", root.display());
}

/// The expert in `dir`, trained on `env` (its log says so), loaded and checked against the
/// env's config as it is now.
fn load_checked(env: &str, log: &TrainLog, dir: &Path) -> (RlPolicy, Arc<dyn World>) {
    assert_eq!(log.env, env, "{}: trained on another env", dir.display());
    let policy_path = dir.join(run::POLICY_FILE);
    let policy = funnel_rl::policy::load(&policy_path).expect("the expert");
    let world = funnel_envs::load_shipped(env).expect("its env");
    policy
        .check_env(world.spec(), &policy_path)
        .expect("trained on the env's current config");
    (policy, world)
}
