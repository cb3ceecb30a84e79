//! The expert-evaluation cache: a hit returns the same report (and start points); anything the
//! report depends on changes the key; a damaged file is recomputed.

use std::path::PathBuf;
use std::sync::Arc;

use funnel_envs::{World, load_world};
use funnel_eval::EvalConfig;
use funnel_eval::cache::{cache_path, evaluate_cached};
use funnel_experts::make_expert;

fn world(id: &str) -> Arc<dyn World> {
    let configs = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
    load_world(id, &configs).unwrap_or_else(|e| panic!("{id}: {e}"))
}

fn cfg(seed: u64, trials: usize) -> EvalConfig {
    EvalConfig {
        seed,
        trials_per_group: trials,
        in_distribution_trials: 2,
        ..EvalConfig::new(seed)
    }
}

#[test]
fn a_cached_expert_report_is_the_computed_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let w = world("fetch-push");
    let mut expert = make_expert(&w, "expert").expect("expert");
    let c = cfg(5, 6);
    let (first, hit) =
        evaluate_cached(w.as_ref(), expert.as_mut(), &c, dir.path(), &|_| {}).expect("evaluate");
    assert!(!hit);
    assert_eq!(first.points.len(), 6, "one start point per S_R trial");
    let (second, hit) =
        evaluate_cached(w.as_ref(), expert.as_mut(), &c, dir.path(), &|_| {}).expect("evaluate");
    assert!(hit);
    assert_eq!(first, second, "report and points from the cache");

    // another seed or trial count is another entry
    let other = cache_path(dir.path(), w.as_ref(), "pusher", &cfg(6, 6));
    assert_ne!(other, cache_path(dir.path(), w.as_ref(), "pusher", &c));
    assert_ne!(
        cache_path(dir.path(), w.as_ref(), "pusher", &cfg(5, 7)),
        cache_path(dir.path(), w.as_ref(), "pusher", &c)
    );

    // a damaged entry is recomputed and rewritten
    std::fs::write(
        cache_path(dir.path(), w.as_ref(), "pusher", &c),
        b"{not json",
    )
    .expect("write");
    let (third, hit) =
        evaluate_cached(w.as_ref(), expert.as_mut(), &c, dir.path(), &|_| {}).expect("evaluate");
    assert!(!hit);
    assert_eq!(third.robustness, first.robustness);
    assert_eq!(third.points, first.points);
}
