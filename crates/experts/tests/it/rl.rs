//! A policy trained by `funnel rl train` as an expert, named by its path.

use funnel_envs::Batch;
use funnel_experts::{ExpertError, make_expert};

#[test]
fn a_committed_rl_policy_is_an_expert_of_its_own_env_only() {
    let dir = funnel_core::paths::experts_dir().join("hopper");
    let path = dir.to_string_lossy().into_owned();
    let hopper = funnel_envs::load_shipped("hopper").expect("hopper");
    let mut expert = make_expert(&hopper, &path).expect("the hopper expert");
    assert!(expert.name().starts_with("ppo-"), "{}", expert.name());
    // the directory and its policy file are the same expert
    let file = dir
        .join("policy.safetensors")
        .to_string_lossy()
        .into_owned();
    let same = make_expert(&hopper, &file).expect("by its file");
    assert_eq!(expert.name(), same.name());
    let obs = Batch::zeros(2, hopper.spec().obs_dim);
    let a = expert.act(&obs).expect("act");
    assert_eq!((a.rows, a.cols), (2, hopper.spec().act_dim));
    for (x, y) in a.row(0).iter().zip(a.row(1)) {
        assert!(
            (x - y).abs() < 1e-5,
            "the mean action: {:?} vs {:?}",
            a.row(0),
            a.row(1)
        );
    }

    let walker = funnel_envs::load_shipped("walker2d").expect("walker2d");
    match make_expert(&walker, &path) {
        Err(e @ ExpertError::Policy { .. }) => {
            let chain = format!(
                "{e}: {}",
                std::error::Error::source(&e)
                    .map(|s| s.to_string())
                    .unwrap_or_default()
            );
            assert!(
                chain.contains("walker2d") && chain.contains("hopper"),
                "{chain}"
            );
        }
        Err(other) => panic!("expected a policy error, got {other}"),
        Ok(_) => panic!("a hopper policy is no walker2d expert"),
    }
    let Err(e) = make_expert(&hopper, "no/such/policy") else {
        panic!("a missing policy file is refused")
    };
    assert!(e.to_string().contains("no/such/policy"), "{e}");
}

#[test]
fn rl_names_the_policy_committed_for_each_env() {
    let hopper = funnel_envs::load_shipped("hopper").expect("hopper");
    assert!(funnel_experts::expert_names(hopper.as_ref()).contains(&"rl"));
    let path = funnel_core::paths::experts_dir()
        .join("hopper")
        .to_string_lossy()
        .into_owned();
    let by_name = make_expert(&hopper, "rl").expect("hopper's committed expert");
    let by_path = make_expert(&hopper, &path).expect("by its path");
    assert_eq!(by_name.name(), by_path.name());
    // an env with no policy committed has no "rl" expert, and says what it has
    let push = funnel_envs::load_shipped("fetch-push").expect("fetch-push");
    assert!(!funnel_experts::expert_names(push.as_ref()).contains(&"rl"));
    let Err(e) = make_expert(&push, "rl") else {
        panic!("fetch-push has no RL expert")
    };
    assert!(e.to_string().contains("available: pusher"), "{e}");
}
