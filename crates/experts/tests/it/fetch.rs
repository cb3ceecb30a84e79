//! The scripted Fetch experts: the bar of envs.md (>= 99% from S_0) and a high success rate
//! from S_R starts (their robustness bounds the learned policies'; the full 10,000-trial numbers
//! are in the README, from `funnel eval`).

use std::sync::Arc;

use funnel_core::seed;
use funnel_envs::World;
use funnel_envs::rollout::{RolloutOptions, run_episodes};
use funnel_experts::fetch::{FetchPickPlaceExpert, FetchPushExpert};
use funnel_experts::{expert_names, make_expert};

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

fn success_rate(id: &str, robust: bool, n: usize) -> f64 {
    let w = world(id);
    let mut expert = make_expert(&w, "expert").expect("expert");
    let starts: Vec<_> = (0..n)
        .map(|i| {
            let mut rng = seed::rng(seed::derive_indexed(11, "t", i as u64));
            if robust {
                w.sample_robust_start(0, &mut rng)
            } else {
                w.sample_train_start(&mut rng)
            }
        })
        .collect();
    let results = run_episodes(
        w.as_ref(),
        expert.as_mut(),
        &starts,
        RolloutOptions::default(),
        &|_| {},
    )
    .expect("rollout");
    assert!(
        results.iter().all(|r| r.steps == 50),
        "{id}: final-step tasks run 50 steps"
    );
    results.iter().filter(|r| r.success).count() as f64 / n as f64
}

#[test]
fn each_fetch_task_has_its_expert() {
    assert_eq!(
        expert_names(world("fetch-push").as_ref()),
        vec![FetchPushExpert::NAME]
    );
    assert_eq!(
        expert_names(world("fetch-pick-and-place").as_ref()),
        vec![FetchPickPlaceExpert::NAME]
    );
    // the pusher cannot drive the fingers, the picker needs them
    assert!(make_expert(&world("fetch-push"), FetchPickPlaceExpert::NAME).is_err());
    assert!(make_expert(&world("fetch-pick-and-place"), FetchPushExpert::NAME).is_err());
    assert!(make_expert(&world("point-umaze"), FetchPushExpert::NAME).is_err());
}

#[test]
fn experts_succeed_from_s0() {
    for id in ["fetch-push", "fetch-pick-and-place"] {
        // S_0 is one state and the experts are deterministic: one episode decides it
        assert_eq!(success_rate(id, false, 2), 1.0, "{id}");
    }
}

#[test]
fn experts_succeed_from_most_of_s_r() {
    for id in ["fetch-push", "fetch-pick-and-place"] {
        let rate = success_rate(id, true, 200);
        assert!(rate >= 0.95, "{id}: {rate} of 200 S_R starts");
    }
}
