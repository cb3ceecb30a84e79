//! PPO on the real Hopper (MuJoCo), with tiny budgets: it learns, it repeats itself, it stops
//! and resumes, its checkpoint acts as it trained, and a directory of another run is refused.

use std::ops::ControlFlow;
use std::path::Path;

use funnel_config::rl::RlConfig;
use funnel_envs::{Actor, Batch};
use funnel_rl::RlError;
use funnel_rl::run;

mod common;
use common::{go, hopper, options};

/// PPO with short rollouts: `updates` updates of 1024 steps.
fn config(updates: u64) -> RlConfig {
    let text = format!(
        "env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = {}\neval_episodes = 2\n[ppo]\nnum_steps = 1024\nnum_minibatches = 16\n",
        1024 * updates
    );
    RlConfig::parse(&text, Path::new("test.toml")).expect("config")
}

#[test]
fn ppo_learns_to_hop_and_repeats_itself() {
    let dir = tempfile::tempdir().expect("tmp");
    let a = run::train(
        hopper(),
        &options(config(8), 3, &dir.path().join("a")),
        &mut go,
    )
    .expect("run a");
    let curve = &a.log.curve;
    assert_eq!(curve.len(), 8);
    let first = curve[0]
        .return_mean
        .expect("episodes end in the first update");
    let last = curve[7]
        .return_mean
        .expect("episodes end in the last update");
    // a random Hopper falls at once (returns ~15); after 8k steps it stays up for longer
    println!(
        "return {first:.1} -> {last:.1}, eval {:.1}",
        a.log.eval.return_mean
    );
    assert!(last > 2.0 * first, "return {first:.1} -> {last:.1}");
    assert!(a.log.eval.return_mean > first, "{:?}", a.log.eval);
    let b = run::train(
        hopper(),
        &options(config(8), 3, &dir.path().join("b")),
        &mut go,
    )
    .expect("run b");
    for (x, y) in a.log.curve.iter().zip(&b.log.curve) {
        assert_eq!(
            (x.return_mean, x.stat("policy_loss"), x.stat("value_loss")),
            (y.return_mean, y.stat("policy_loss"), y.stat("value_loss")),
            "update {}",
            x.update
        );
    }
    assert_eq!(a.log.eval, b.log.eval);
    let c = run::train(
        hopper(),
        &options(config(8), 4, &dir.path().join("c")),
        &mut go,
    )
    .expect("run c");
    assert_ne!(a.log.curve[0].return_mean, c.log.curve[0].return_mean);
}

#[test]
fn a_stopped_run_resumes_and_a_finished_one_is_only_reported() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("run");
    let opts = options(config(4), 1, &out);
    let mut stop_at_2 = |p: &run::Progress| {
        if p.log.update == 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    };
    match run::train(hopper(), &opts, &mut stop_at_2) {
        Err(RlError::Stopped { update: 2, .. }) => {}
        other => panic!("expected a stop after update 2, got {other:?}"),
    }
    assert!(out.join(run::STATE_FILE).is_file());
    assert!(!out.join(run::POLICY_FILE).exists());
    let snapshot = run::snapshot_path(&out, 2 * 1024);
    let early = funnel_rl::policy::load(&snapshot).expect("the checkpoint's snapshot loads");
    assert_eq!(early.meta.get("seed").map(String::as_str), Some("1"));
    let resumed = run::train(hopper(), &opts, &mut go).expect("resumed");
    assert_eq!(resumed.resumed_from, 2);
    assert_eq!(resumed.log.updates, 4);
    assert_eq!(resumed.log.resumed_at_updates, vec![2]);
    assert!(
        !out.join(run::STATE_FILE).exists(),
        "the state is removed when done"
    );
    // the updates before the stop are those of an uninterrupted run
    let whole = run::train(
        hopper(),
        &options(config(4), 1, &dir.path().join("w")),
        &mut go,
    )
    .expect("whole");
    assert_eq!(
        resumed.log.curve[..2],
        whole.log.curve[..2]
            .iter()
            .map(|l| {
                let mut l = l.clone();
                l.seconds = resumed.log.curve[l.update - 1].seconds;
                l.rollout_seconds = resumed.log.curve[l.update - 1].rollout_seconds;
                l
            })
            .collect::<Vec<_>>()[..]
    );
    let again = run::train(hopper(), &opts, &mut go).expect("again");
    assert!(again.already_done);
    assert_eq!(again.log.eval, resumed.log.eval);
    // another seed into the same directory is refused
    match run::train(hopper(), &options(config(4), 2, &out), &mut go) {
        Err(RlError::OtherRun { .. }) => {}
        other => panic!("expected OtherRun, got {other:?}"),
    }
}

#[test]
fn the_checkpoint_acts_as_the_trained_policy() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("run");
    let r = run::train(hopper(), &options(config(2), 5, &out), &mut go).expect("run");
    let mut p = funnel_rl::policy::load(&out.join(run::POLICY_FILE)).expect("load");
    let w = hopper();
    p.check_env(w.spec(), &out).expect("its env");
    assert_eq!(p.meta["seed"], "5");
    assert_eq!(p.meta["config_hash"], r.log.config_hash);
    let again = run::evaluate(w.as_ref(), &mut p, 2, 5).expect("eval");
    assert_eq!(again, r.log.eval);
    let obs = Batch::zeros(3, w.spec().obs_dim);
    let a = p.act(&obs).expect("act");
    assert_eq!((a.rows, a.cols), (3, 3));
    for (x, y) in a.row(0).iter().zip(a.row(2)) {
        assert!((x - y).abs() < 1e-6, "{:?} vs {:?}", a.row(0), a.row(2));
    }
    let wrong = Batch::zeros(1, 4);
    assert!(p.act(&wrong).is_err());
    let fetch = funnel_envs::load_shipped("point-umaze").expect("maze");
    let e = p.check_env(fetch.spec(), &out).expect_err("another env");
    assert!(e.to_string().contains("hopper"), "{e}");
}

#[test]
fn pick_writes_the_best_snapshot_scored_on_episodes_of_its_own() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("run");
    let opts = options(config(4), 3, &out);
    let trained = run::train(hopper(), &opts, &mut go).expect("trained");
    let log = funnel_rl::pick::finished(&out).expect("finished");
    let all = funnel_rl::pick::candidates(&out, &log).expect("candidates");
    // a snapshot per update before the last, then the final policy
    let steps: Vec<u64> = all.iter().map(|c| c.0).collect();
    assert_eq!(steps, [1024, 2048, 3072, 4096]);
    let world = hopper();
    let picked_dir = dir.path().join("expert");
    let picked =
        funnel_rl::pick::pick(world.as_ref(), &out, &picked_dir, 2, &|_, _| {}).expect("picked");
    let p = picked.picked.clone().expect("the pick is recorded");
    assert_eq!(p.candidates.len(), 4);
    let best = p
        .candidates
        .iter()
        .map(|c| c.1)
        .fold(f64::NEG_INFINITY, f64::max);
    let chosen = p
        .candidates
        .iter()
        .find(|c| c.0 == p.steps)
        .expect("chosen");
    assert_eq!(chosen.1, best);
    // the selection scores come from the candidates' own episodes...
    let path = &all.iter().find(|c| c.0 == p.steps).expect("path").1;
    let mut policy = funnel_rl::policy::load(path).expect("snapshot");
    let again = run::evaluate(world.as_ref(), &mut policy, 2, p.selection_seed).expect("e");
    assert_eq!(again.return_mean, chosen.1);
    // ...and the recorded evaluation from the run's, made on the policy written
    let mut written = funnel_rl::policy::load(&picked_dir.join(run::POLICY_FILE)).expect("w");
    let recorded = run::evaluate(world.as_ref(), &mut written, 2, log.seed).expect("e");
    assert_eq!(recorded, picked.eval);
    assert_eq!(
        (picked.curve.len(), picked.config_hash.as_str()),
        (trained.log.curve.len(), trained.log.config_hash.as_str())
    );
    let reread = funnel_rl::pick::finished(&picked_dir).expect("the expert's log");
    assert_eq!(reread.picked, Some(p));
    // into its own run directory: refused
    assert!(funnel_rl::pick::pick(world.as_ref(), &out, &out, 2, &|_, _| {}).is_err());
}

/// `--init`: a run started from another run's policy starts from its networks (with a
/// learning rate too small to move them, its policy is the other's) and records which file
/// it started from; a policy of other shapes is refused, naming the shape.
#[test]
fn a_run_started_from_a_policy_starts_from_its_networks() {
    let dir = tempfile::tempdir().expect("tmp");
    run::train(
        hopper(),
        &options(config(2), 3, &dir.path().join("a")),
        &mut go,
    )
    .expect("run a");
    let a_policy = dir.path().join("a").join(run::POLICY_FILE);
    let still = |extra: &str| {
        let text = format!(
            "env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 1024\neval_episodes = 1\n[ppo]\nnum_steps = 1024\nnum_minibatches = 16\nlearning_rate = 1e-12\n{extra}"
        );
        RlConfig::parse(&text, Path::new("still.toml")).expect("config")
    };
    let mut opts = options(still(""), 5, &dir.path().join("b"));
    opts.init = Some(a_policy.clone());
    run::train(hopper(), &opts, &mut go).expect("run b");
    let a = funnel_models::checkpoint::load_named(&a_policy).expect("a");
    let b = funnel_models::checkpoint::load_named(&dir.path().join("b").join(run::POLICY_FILE))
        .expect("b");
    assert_eq!(
        a.tensors.keys().collect::<Vec<_>>(),
        b.tensors.keys().collect::<Vec<_>>()
    );
    for (name, t) in &a.tensors {
        let diff = (t - &b.tensors[name]).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "{name} moved by {diff}");
    }
    assert_eq!(b.metadata["init"], a_policy.display().to_string());
    assert_eq!(
        b.metadata["init_hash"].len(),
        a.metadata["config_hash"].len()
    );
    // a fresh run of the same seed does not start there
    let fresh = dir.path().join("c");
    run::train(hopper(), &options(still(""), 5, &fresh), &mut go).expect("run c");
    let c = funnel_models::checkpoint::load_named(&fresh.join(run::POLICY_FILE)).expect("c");
    let moved = a
        .tensors
        .iter()
        .map(|(n, t)| (t - &c.tensors[n]).abs().max().double_value(&[]))
        .fold(0.0, f64::max);
    assert!(moved > 1e-3, "fresh networks are not run a's");
    // other shapes: refused before training
    let mut wide = options(still("hidden = [32, 32]\n"), 5, &dir.path().join("d"));
    wide.init = Some(a_policy);
    let Err(e) = run::train(hopper(), &wide, &mut go) else {
        panic!("a policy of other shapes")
    };
    assert!(e.to_string().contains("hidden"), "{e}");
}

#[test]
fn a_run_in_several_envs_acts_in_each_and_resumes_only_in_the_same_ones() {
    let configs = funnel_core::paths::configs_dir();
    let load = |id: &str| funnel_envs::load_shipped(id).expect(id);
    let cfg = |also: &str, num_envs: usize| {
        let text = format!(
            "env = \"hopper\"\n{also}algorithm = \"ppo\"\ntotal_steps = 1024\neval_episodes = 1\n[ppo]\nnum_envs = {num_envs}\nnum_steps = 256\nnum_minibatches = 4\n"
        );
        RlConfig::parse(&text, Path::new("also.toml")).expect("config")
    };
    let dir = tempfile::tempdir().expect("tmp");
    let both = vec![hopper(), load("hopper-gravity0.5")];
    let mixed = run::train_in(
        both.clone(),
        &options(
            cfg("also = [\"hopper-gravity0.5\"]\n", 1),
            3,
            &dir.path().join("a"),
        ),
        &mut go,
    )
    .expect("run in two envs");
    // one env of each world, 256 steps each per update: two updates of 512
    assert_eq!((mixed.log.updates, mixed.log.steps), (2, 1024));
    // the same seeds and batch in Hopper alone: the second env's episodes are not the same
    let alone = run::train(
        hopper(),
        &options(cfg("", 2), 3, &dir.path().join("b")),
        &mut go,
    )
    .expect("run in Hopper");
    assert_eq!(alone.log.steps, 1024);
    assert_ne!(
        mixed.log.curve[0].return_mean, alone.log.curve[0].return_mean,
        "the second env is of half gravity"
    );

    // a stopped run resumes only in envs of the same configs
    let out = dir.path().join("c");
    let two = cfg("also = [\"hopper-gravity0.5\"]\n", 1);
    let mut stop = |p: &run::Progress| {
        if p.log.update == 1 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    };
    assert!(matches!(
        run::train_in(both.clone(), &options(two.clone(), 3, &out), &mut stop),
        Err(RlError::Stopped { update: 1, .. })
    ));
    let mut over = toml::Table::new();
    over.insert("gravity_scale".into(), toml::Value::Float(0.6));
    let other = funnel_envs::load_world_with("hopper-gravity0.5", &configs, &over).expect("env");
    let Err(e) = run::train_in(
        vec![hopper(), other],
        &options(two.clone(), 3, &out),
        &mut go,
    ) else {
        panic!("resumed in an env of another config")
    };
    assert!(e.to_string().contains("also_config_hashes"), "{e}");
    let resumed = run::train_in(both, &options(two.clone(), 3, &out), &mut go).expect("resumed");
    assert_eq!(resumed.log.resumed_at_updates, vec![1]);

    // worlds that are not the config's, or of another shape, are refused by name
    let Err(e) = run::train(hopper(), &options(two, 3, &dir.path().join("d")), &mut go) else {
        panic!("the also env is missing")
    };
    assert!(e.to_string().contains("hopper-gravity0.5"), "{e}");
    let Err(e) = run::train_in(
        vec![hopper(), load("walker2d")],
        &options(cfg("also = [\"walker2d\"]\n", 1), 3, &dir.path().join("e")),
        &mut go,
    ) else {
        panic!("a walker2d env for a hopper policy")
    };
    assert!(
        e.to_string().contains("walker2d") && e.to_string().contains("one policy"),
        "{e}"
    );
}
