//! The evaluation cache: a hit returns the same report (and start points) or the same start
//! states bit for bit; anything an entry depends on changes its key; a damaged file is
//! recomputed.

use std::sync::Arc;

use funnel_envs::World;
use funnel_eval::cache::{cache_path, evaluate_cached, starts_cached};
use funnel_eval::robustness::{all_starts, evaluate_on};
use funnel_eval::{EvalConfig, EvalError, evaluate};
use funnel_experts::make_expert;

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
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
    let starts = all_starts(w.as_ref(), &c);
    let mut run = || {
        evaluate_cached(
            w.as_ref(),
            expert.as_mut(),
            &c,
            &starts,
            dir.path(),
            &|_| {},
        )
        .expect("evaluate")
    };
    let (first, hit) = run();
    assert!(!hit);
    assert_eq!(first.points.len(), 6, "one start point per S_R trial");
    let (second, hit) = run();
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
    let (third, hit) = run();
    assert!(!hit);
    assert_eq!(third.robustness, first.robustness);
    assert_eq!(third.points, first.points);
}

#[test]
fn cached_starts_are_the_drawn_ones_bit_for_bit() {
    let dir = tempfile::tempdir().expect("tempdir");
    let w = world("fetch-pick-and-place");
    let c = cfg(3, 5);
    let drawn = all_starts(w.as_ref(), &c);
    assert_eq!(drawn.len(), 7, "2 from S_0, then 5 from S_R");
    let (first, hit) = starts_cached(w.as_ref(), &c, dir.path()).expect("starts");
    assert!(!hit);
    assert_eq!(first, drawn);
    let (second, hit) = starts_cached(w.as_ref(), &c, dir.path()).expect("starts");
    assert!(hit);
    assert_eq!(second, drawn, "the cache holds every f64 exactly");
    // other trial counts are another entry
    let (other, hit) = starts_cached(w.as_ref(), &cfg(3, 4), dir.path()).expect("starts");
    assert!(!hit);
    assert_eq!(other.len(), 6);

    // a truncated file is redrawn
    let path = cache_path(dir.path(), w.as_ref(), "starts", &c).with_extension("bin");
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() - 8]).expect("write");
    let (third, hit) = starts_cached(w.as_ref(), &c, dir.path()).expect("starts");
    assert!(!hit);
    assert_eq!(third, drawn);

    // evaluating on the cached starts is evaluating
    let mut expert = make_expert(&w, "expert").expect("expert");
    let direct = evaluate(w.as_ref(), expert.as_mut(), &c, &|_| {}).expect("evaluate");
    let on = evaluate_on(w.as_ref(), expert.as_mut(), &c, &second, &|_| {}).expect("evaluate");
    assert_eq!(
        (
            &on.in_distribution,
            &on.robustness,
            &on.groups,
            on.env_steps
        ),
        (
            &direct.in_distribution,
            &direct.robustness,
            &direct.groups,
            direct.env_steps
        )
    );
    assert_eq!(on.points, direct.points);

    // starts for other trial counts are refused
    let err = evaluate_on(w.as_ref(), expert.as_mut(), &c, &other, &|_| {})
        .expect_err("wrong number of starts");
    assert!(
        matches!(
            err,
            EvalError::StartCount {
                expected: 7,
                found: 6
            }
        ),
        "{err}"
    );
}
