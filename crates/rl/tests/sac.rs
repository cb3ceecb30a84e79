//! SAC on the real Hopper (MuJoCo), with tiny budgets: it learns to stay up, it repeats
//! itself, it stops and resumes with its replay buffer, and its checkpoint acts as it trained.

use std::ops::ControlFlow;
use std::path::Path;

use funnel_config::rl::RlConfig;
use funnel_envs::{Actor, Batch};
use funnel_rl::RlError;
use funnel_rl::run;

mod common;
use common::{go, hopper, options};

/// SAC with small nets, `updates` updates of 500 steps, learning after 500.
fn config(updates: u64, extra: &str) -> RlConfig {
    let text = format!(
        "env = \"hopper\"\nalgorithm = \"sac\"\ntotal_steps = {}\neval_episodes = 2\n[sac]\nhidden = [64, 64]\nbatch_size = 64\nlearning_starts = 500\nsteps_per_update = 500\n{extra}",
        500 * updates
    );
    RlConfig::parse(&text, Path::new("test.toml")).expect("config")
}

#[test]
fn sac_learns_to_stay_up_and_repeats_itself() {
    let dir = tempfile::tempdir().expect("tmp");
    let a = run::train(
        hopper(),
        &options(config(8, ""), 3, &dir.path().join("a")),
        &mut go,
    )
    .expect("run a");
    let curve = &a.log.curve;
    assert_eq!(curve.len(), 8);
    // the first update acts at random; the temperature is tuned from 1 downwards
    assert!(!curve[0].stats.contains_key("q_loss"), "{:?}", curve[0]);
    let alphas: Vec<f64> = curve[1..].iter().map(|l| l.stat("alpha")).collect();
    assert!(alphas.windows(2).all(|w| w[1] < w[0]), "{alphas:?}");
    let first = curve[0].length_mean.expect("random episodes end");
    let eval = &a.log.eval;
    // a random Hopper falls after ~20 steps; 3,500 gradient steps keep it up for longer
    println!(
        "random episodes last {first:.1} steps; the trained policy {:.1} (return {:.1})",
        eval.length_mean, eval.return_mean
    );
    assert!(eval.length_mean > 2.0 * first, "{first:.1} -> {eval:?}");
    // the same seed, a shorter run: the same first updates
    let b = run::train(
        hopper(),
        &options(config(3, ""), 3, &dir.path().join("b")),
        &mut go,
    )
    .expect("run b");
    assert_eq!(b.log.curve.len(), 3);
    for (x, y) in a.log.curve.iter().zip(&b.log.curve) {
        assert_eq!(
            (x.return_mean, &x.stats.get("q_loss"), &x.stats.get("alpha")),
            (y.return_mean, &y.stats.get("q_loss"), &y.stats.get("alpha")),
            "update {}",
            x.update
        );
    }
}

#[test]
fn a_stopped_sac_run_resumes_with_its_buffer_and_its_checkpoint_acts_as_trained() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("run");
    // a buffer smaller than the run: the ring has wrapped when the state is saved
    let opts = options(config(4, "buffer_size = 700\n"), 1, &out);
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
    let meta = funnel_models::checkpoint::metadata(&out.join(run::STATE_FILE)).expect("meta");
    assert_eq!(
        (meta["replay_len"].as_str(), meta["replay_pos"].as_str()),
        ("700", "300")
    );
    let resumed = run::train(hopper(), &opts, &mut go).expect("resumed");
    assert_eq!(resumed.resumed_from, 2);
    assert_eq!((resumed.log.updates, resumed.log.steps), (4, 2000));
    assert!(!out.join(run::STATE_FILE).exists());
    // the resumed part starts from the saved learner: its first Q loss is of a trained Q,
    // near the second update's, not of a fresh net's
    let whole = run::train(
        hopper(),
        &options(config(4, "buffer_size = 700\n"), 1, &dir.path().join("w")),
        &mut go,
    )
    .expect("whole");
    for i in 0..2 {
        let (r, w) = (&resumed.log.curve[i], &whole.log.curve[i]);
        assert_eq!(
            (r.return_mean, r.stats.get("q_loss")),
            (w.return_mean, w.stats.get("q_loss"))
        );
    }
    // the alpha schedule continues where it stopped
    let (a2, a3) = (
        resumed.log.curve[1].stat("alpha"),
        resumed.log.curve[2].stat("alpha"),
    );
    assert!(a3 < a2 && a3 > 0.5 * a2, "{a2} -> {a3}");

    let mut p = funnel_rl::policy::load(&out.join(run::POLICY_FILE)).expect("load");
    let w = hopper();
    p.check_env(w.spec(), &out).expect("its env");
    assert_eq!(p.meta["algorithm"], "sac");
    let again = run::evaluate(w.as_ref(), &mut p, 2, 1).expect("eval");
    assert_eq!(again, resumed.log.eval);
    let obs = Batch::zeros(2, w.spec().obs_dim);
    let a = p.act(&obs).expect("act");
    assert!(a.data.iter().all(|x| x.abs() <= 1.0), "{:?}", a.data);
    assert_eq!(a.row(0), a.row(1));
}

#[test]
fn a_goal_conditioned_policy_follows_its_waypoints_on_the_env_itself() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("maze");
    let text = "env = \"point-umaze\"\nalgorithm = \"sac\"\ntotal_steps = 1000\neval_episodes = 2\n\
        [task]\nwaypoints = [[12.0, 8.0]]\ngoal = [16.0, 16.0]\ndistance_scale = 8.0\n\
        [sac]\nhidden = [32]\nbatch_size = 32\nlearning_starts = 500\nsteps_per_update = 500\n";
    let cfg = RlConfig::parse(text, Path::new("maze.toml")).expect("config");
    let maze = funnel_envs::load_shipped("point-umaze").expect("maze");
    let done = run::train(maze.clone(), &options(cfg, 1, &out), &mut go).expect("trained");
    // the learner saw the observation, the point aimed at and the position
    let mut p = funnel_rl::policy::load(&out.join(run::POLICY_FILE)).expect("load");
    assert_eq!(p.net.obs_dim(), maze.spec().obs_dim + 4);
    assert!(p.goal.is_some());
    p.check_env(maze.spec(), &out)
        .expect("made for the plain maze");
    // on the maze itself it rebuilds that input per episode: the final evaluation again
    let again = run::evaluate(maze.as_ref(), &mut p, 2, 1).expect("eval");
    assert_eq!(again, done.log.eval);
    // separate states have no waypoints passed to follow
    let e = p
        .act(&Batch::zeros(2, maze.spec().obs_dim))
        .expect_err("outside an episode");
    assert!(e.to_string().contains("run_episodes"), "{e}");
}
