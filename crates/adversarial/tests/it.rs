//! Adversarial runs on real MuJoCo Hopper (1.0x and 1.5x gravity, the committed PPO experts
//! making the demos) at a tiny budget: a stopped run resumes to the same numbers as an
//! unbroken one, and the run's parts do what the method says.

use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

use funnel_adversarial::run::{self, RunOptions};
use funnel_config::adversarial::AdversarialConfig;
use funnel_envs::World;

fn config(method: &str) -> AdversarialConfig {
    let text = format!(
        r#"
method = "{method}"
envs = ["hopper", "hopper-gravity1.5"]
steps_per_env = 192
[demos]
episodes = 1
[ppo]
num_steps = 64
num_minibatches = 4
update_epochs = 2
normalize_reward = false
[discriminator]
batch_size = 32
epochs = 1
warmup_updates = 1
warmup_epochs = 2
[eval]
env = "hopper"
episodes = 1
"#
    );
    AdversarialConfig::parse(&text, Path::new("test.toml")).expect("a valid config")
}

fn worlds(cfg: &AdversarialConfig) -> Vec<Arc<dyn World>> {
    cfg.envs
        .iter()
        .map(|e| funnel_envs::load_shipped(e).expect("a shipped env"))
        .collect()
}

fn options(cfg: AdversarialConfig, out: &Path) -> RunOptions {
    RunOptions {
        config: cfg,
        seed: 7,
        out: out.to_path_buf(),
        checkpoint_every: 100,
        checkpoint_seconds: None,
        experts_dir: funnel_core::paths::experts_dir(),
    }
}

/// The numbers of a curve line that do not depend on the clock.
fn numbers(log: &run::TrainLog) -> Vec<Vec<(String, f64)>> {
    log.curve
        .iter()
        .map(|l| {
            let mut v: Vec<(String, f64)> = l.stats.iter().map(|(k, x)| (k.clone(), *x)).collect();
            v.push(("return_mean".into(), l.return_mean.unwrap_or(f64::NAN)));
            v.push(("steps".into(), l.steps as f64));
            v
        })
        .collect()
}

/// The trained policy's variables, by name, and its observation normaliser.
fn policy(dir: &Path) -> (Vec<(String, Vec<f32>)>, funnel_rl::normalize::ObsNormalizer) {
    let p = funnel_rl::policy::load(&dir.join(run::POLICY_FILE)).expect("a policy");
    let funnel_rl::policy::PolicyNet::Gaussian(ac) = &p.net else {
        panic!("a PPO policy")
    };
    let mut vars: Vec<(String, Vec<f32>)> = ac
        .vs
        .variables()
        .into_iter()
        .map(|(k, t)| (k, funnel_models::tensor::to_vec(&t)))
        .collect();
    vars.sort_by(|x, y| x.0.cmp(&y.0));
    (vars, p.obs_norm)
}

/// A run stopped after its first update, then resumed by the same call.
fn stopped_and_resumed(cfg: &AdversarialConfig, out: &Path) -> run::RunOutcome {
    let stopped = run::train(worlds(cfg), &options(cfg.clone(), out), &mut |p| {
        if p.log.update == 1 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert!(stopped.is_err(), "the stop is reported");
    assert!(out.join(run::STATE_FILE).is_file());
    run::train(worlds(cfg), &options(cfg.clone(), out), &mut |_| {
        ControlFlow::Continue(())
    })
    .expect("the resumed run")
}

#[test]
fn a_stopped_run_resumes_where_it_stopped_and_the_same_seed_repeats_it() {
    let cfg = config("rime");
    let dirs: Vec<_> = (0..3).map(|_| tempfile::tempdir().expect("tmp")).collect();
    let whole = run::train(
        worlds(&cfg),
        &options(cfg.clone(), dirs[0].path()),
        &mut |_| ControlFlow::Continue(()),
    )
    .expect("an unbroken run");
    assert_eq!(whole.log.updates, 3);
    assert_eq!(whole.log.steps, 3 * 2 * 64);
    let b = stopped_and_resumed(&cfg, dirs[1].path());
    let c = stopped_and_resumed(&cfg, dirs[2].path());
    assert_eq!(
        (b.resumed_from, b.log.resumed_at_updates.clone()),
        (1, vec![1])
    );
    assert_eq!(b.log.updates, 3);
    // the update before the stop is the unbroken run's; after it, the episodes start anew
    // (from starts of their own stream), the same for the same seed
    assert_eq!(numbers(&b.log)[0], numbers(&whole.log)[0]);
    assert_eq!(numbers(&b.log), numbers(&c.log));
    assert_eq!(b.log.eval, c.log.eval);
    let (wb, nb) = policy(dirs[1].path());
    let (wc, nc) = policy(dirs[2].path());
    assert_eq!((wb, &nb), (wc, &nc));
    // the observation normaliser learned during the warm-up only, and is saved frozen
    assert!(nb.frozen);
    assert!(policy(dirs[0].path()).1.frozen);
    // the demos were collected once, and the finished run only reports itself
    assert!(
        dirs[1]
            .path()
            .join("demos/hopper-gravity1.5.safetensors")
            .is_file()
    );
    let again = run::train(worlds(&cfg), &options(cfg, dirs[0].path()), &mut |_| {
        ControlFlow::Continue(())
    })
    .expect("a finished run");
    assert!(again.already_done);
}

#[test]
fn every_method_trains_its_discriminators_and_rewards_every_env() {
    for method in ["gail-single", "gail-mixture", "omme", "rime-wsd"] {
        let mut cfg = config(method);
        cfg.steps_per_env = 64;
        let dir = tempfile::tempdir().expect("tmp");
        let out = run::train(worlds(&cfg), &options(cfg, dir.path()), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap_or_else(|e| panic!("{method}: {e:#}"));
        let line = &out.log.curve[0];
        // warm-up: 2 passes of 64 / 32 = 2 minibatches, one step per head and minibatch
        let heads = match method {
            "gail-single" => 2.0,
            "gail-mixture" => 1.0,
            "omme" | "rime-wsd" => 4.0,
            _ => unreachable!(),
        };
        assert_eq!(line.stat("disc_steps"), 2.0 * 2.0 * heads, "{method}");
        assert!(line.stat("disc_loss").is_finite(), "{method}");
        assert!(
            line.stat("reward_mean") > 0.0,
            "{method}: rewards are positive"
        );
        assert_eq!(out.log.eval.len(), 2);
    }
}

#[test]
fn pooled_bc_fits_the_demos_of_every_env_and_is_evaluated_on_each() {
    let mut cfg = config("bc-pooled");
    cfg.bc = Some(funnel_config::adversarial::PooledBcConfig {
        epochs: 4,
        batch_size: 128,
        learning_rate: 1e-3,
    });
    let dir = tempfile::tempdir().expect("tmp");
    let out = run::train(worlds(&cfg), &options(cfg, dir.path()), &mut |_| {
        ControlFlow::Continue(())
    })
    .expect("a BC run");
    let losses: Vec<f64> = out.log.curve.iter().map(|l| l.stat("bc_loss")).collect();
    assert_eq!(losses.len(), 4);
    assert!(losses[3] < losses[0], "{losses:?}");
    assert_eq!(out.log.eval.len(), 2);
    assert!(dir.path().join(run::POLICY_FILE).is_file());
    assert!(dir.path().join("demos/hopper.safetensors").is_file());
}

#[test]
fn a_config_of_envs_of_other_shapes_is_refused() {
    let mut cfg = config("rime");
    cfg.envs = vec!["hopper".into(), "walker2d".into()];
    let dir = tempfile::tempdir().expect("tmp");
    let Err(e) = run::train(worlds(&cfg), &options(cfg, dir.path()), &mut |_| {
        ControlFlow::Continue(())
    }) else {
        panic!("hopper and walker2d cannot share a policy")
    };
    let text = format!("{e:#}");
    assert!(
        text.contains("walker2d") && text.contains("hopper"),
        "{text}"
    );
}

#[test]
fn the_grid_scales_the_nominal_env_and_its_unit_cell_is_the_env_itself() {
    use funnel_config::adversarial::{DynamicsEval, DynamicsParameter};
    let expert = funnel_core::paths::experts_dir().join("hopper/policy.safetensors");
    let eval = DynamicsEval {
        env: "hopper".into(),
        parameters: vec![DynamicsParameter::Gravity],
        scales: vec![0.5, 1.0, 1.5],
        episodes: 1,
    };
    let grid = funnel_adversarial::grid::evaluate(
        &expert,
        &eval,
        &funnel_core::paths::configs_dir(),
        3,
        &|_, _| {},
    )
    .expect("the grid");
    assert_eq!(grid.cells.len(), 3);
    // gravity x1.0 is the shipped hopper: the same episode as on the env itself
    let world = funnel_envs::load_shipped("hopper").expect("hopper");
    let mut policy = funnel_rl::policy::load(&expert).expect("the expert");
    let plain = funnel_rl::run::evaluate(world.as_ref(), &mut policy, 1, 3).expect("episodes");
    assert_eq!(grid.cells[1].eval, plain);
    // scaled gravity is other physics: the same policy from the same start does otherwise
    for i in [0, 2] {
        assert_ne!(
            grid.cells[i].eval.return_mean, plain.return_mean,
            "cell {i}"
        );
    }
    let returns: Vec<f64> = grid.cells.iter().map(|c| c.eval.return_mean).collect();
    assert_eq!(
        grid.min,
        returns.iter().copied().fold(f64::INFINITY, f64::min)
    );
    assert!((grid.mean - returns.iter().sum::<f64>() / 3.0).abs() < 1e-9);
    assert_eq!(grid.to_csv().lines().count(), 4);
}
