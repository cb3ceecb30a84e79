//! Every committed RL expert (`experts/<env>/policy.safetensors`, trained by `funnel rl
//! train` with the command in its `command.txt`) belongs to its env's config as it is now,
//! recorded a mean return of at least its gate over its 10 final episodes, and still scores
//! that over the first 3 of them. The ant mazes' walker (`experts/ant-locomotion`, trained in
//! the ant arena) is gated by the mazes themselves: funnel-experts' `ant` tests.

use std::path::Path;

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

/// Experts whose directory is not named for their env: (directory, env).
const NAMED_FOR_USE: [(&str, &str); 1] = [("ant-locomotion", "ant-arena")];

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
        if let Some((_, used_on)) = NAMED_FOR_USE.iter().find(|(d, _)| *d == env) {
            assert_eq!(log.env, *used_on, "{}", dir.display());
            let policy = funnel_rl::policy::load(&policy_path).expect("the expert");
            let world = funnel_envs::load_shipped(used_on).expect("its env");
            policy
                .check_env(world.spec(), &policy_path)
                .expect("trained on the env's current config");
            checked += 1;
            continue;
        }
        let gate = gate(&env).unwrap_or_else(|| panic!("{env}: no gate for this expert"));
        assert_eq!(
            log.env,
            env,
            "{}: the directory is named for its env",
            dir.display()
        );
        assert!(
            log.eval.return_mean >= gate,
            "{env}: recorded return {:.0} < {gate}",
            log.eval.return_mean
        );
        let mut policy = funnel_rl::policy::load(&policy_path).expect("the expert");
        let world = funnel_envs::load_shipped(&env).expect("its env");
        policy
            .check_env(world.spec(), &policy_path)
            .expect("trained on the env's current config");
        let e = run::evaluate(world.as_ref(), &mut policy, 3, log.seed).expect("episodes");
        assert!(
            e.return_mean >= gate,
            "{env}: 3 episodes return {:.0} < {gate}",
            e.return_mean
        );
        checked += 1;
    }
    assert!(checked > 0, "no committed expert under {}", root.display());
}
