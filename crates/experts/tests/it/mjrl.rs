//! The DAPG Relocate expert, read at run time from `../shared/experts/relocate-v0.pickle`
//! (third-party data, never in the repository): it succeeds from S_0 acting by its mean and
//! by draws from its Gaussian, and a missing or foreign file is refused with a message that
//! says where the file comes from.

use std::path::Path;
use std::sync::Arc;

use funnel_envs::rollout::{RolloutOptions, run_episodes};
use funnel_envs::{Actor, World};
use funnel_experts::mjrl::{self, DapgExpert};
use funnel_experts::{Acting, ExpertError, make_expert, make_expert_acting};

fn world() -> Arc<dyn World> {
    funnel_envs::load_shipped("adroit-relocate").expect("adroit-relocate")
}

fn success_from_s0(world: &dyn World, expert: &mut dyn Actor, episodes: usize) -> f64 {
    let starts: Vec<_> = (0..episodes as u64)
        .map(|i| world.sample_train_start(&mut funnel_core::seed::rng(i)))
        .collect();
    let results =
        run_episodes(world, expert, &starts, RolloutOptions::default(), &|_| {}).expect("run");
    results.iter().filter(|r| r.success).count() as f64 / episodes as f64
}

#[test]
fn the_dapg_policy_relocates_the_ball_from_s0() {
    let w = world();
    if !mjrl::default_path().is_file() {
        // CI lays the expert file beside the clone; a user's checkout may not have it
        assert!(
            std::env::var_os("CI").is_none(),
            "the DAPG expert is read from {} (docs/envs.md, Experts)",
            mjrl::default_path().display()
        );
        eprintln!(
            "skipped: no DAPG expert at {} (docs/envs.md, Experts, says where to get it)",
            mjrl::default_path().display()
        );
        return;
    }
    let mut mean = make_expert(&w, "expert").expect("the env's expert");
    assert!(mean.name().starts_with("dapg-"), "{}", mean.name());
    let rate = success_from_s0(w.as_ref(), mean.as_mut(), 10);
    assert!(rate >= 0.99, "mean actions: {rate}");
    let mut sampled = make_expert_acting(&w, "dapg", Acting::Sample(3)).expect("sampled");
    assert!(
        sampled.name().starts_with("dapg-sampled-"),
        "{}",
        sampled.name()
    );
    let rate = success_from_s0(w.as_ref(), sampled.as_mut(), 10);
    assert!(rate >= 0.99, "sampled actions: {rate}");
    // draws differ from the mean, and the same seed draws the same
    let obs = funnel_envs::Batch::zeros(1, 39);
    let a = mean.act(&obs).expect("act");
    let b = sampled.act(&obs).expect("act");
    assert_ne!(a, b);
    let mut again = make_expert_acting(&w, "dapg", Acting::Sample(3)).expect("sampled");
    let mut fresh = make_expert_acting(&w, "dapg", Acting::Sample(3)).expect("sampled");
    assert_eq!(again.act(&obs).expect("act"), fresh.act(&obs).expect("act"));
    assert!(a.data.iter().all(|v| v.abs() <= 1.0));
}

#[test]
fn a_missing_or_foreign_file_is_refused_with_where_to_get_it() {
    let w = world();
    let dir = tempfile::tempdir().expect("tmp");
    let missing = dir.path().join("relocate-v0.pickle");
    let Err(e) = DapgExpert::load(w.as_ref(), &missing, None) else {
        panic!("no file there")
    };
    let text = e.to_string();
    assert!(matches!(e, ExpertError::Dapg { .. }), "{text}");
    for part in ["relocate-v0.pickle", "aravindr93/hand_dapg", mjrl::PATH_VAR] {
        assert!(text.contains(part), "{part} not in: {text}");
    }
    let foreign = dir.path().join("foreign.pickle");
    std::fs::write(&foreign, b"not a pickle").expect("write");
    let Err(e) = DapgExpert::load(w.as_ref(), &foreign, None) else {
        panic!("not a DAPG pickle")
    };
    assert!(e.to_string().contains("foreign.pickle"), "{e}");
    // scripted experts have no distribution to sample
    let maze = funnel_envs::load_shipped("point-umaze").expect("maze");
    assert!(matches!(
        make_expert_acting(&maze, "expert", Acting::Sample(1)),
        Err(ExpertError::NoDistribution { .. })
    ));
    assert!(!Path::new(&missing).exists());
}
