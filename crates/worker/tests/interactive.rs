//! The interactive methods end to end on a real maze: DAgger's aggregate grows by the expert's
//! labels every round, DART's labels are the intended actions and its noise is estimated from
//! held-out episodes, the demos-only methods never get the env, jobs report their
//! expert-labelled states.

use std::path::PathBuf;

use funnel_config::{BetaSchedule, DaggerConfig, DartConfig, Method};
use funnel_envs::{World, load_world};
use funnel_experts::demos::{self, DemoSet};
use funnel_experts::make_expert;
use funnel_policy::{ExperimentConfig, Interaction, TrainError, TrainInput, trainer};
use funnel_worker::job::{self, JobSpec, Quiet, Resume};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn tiny(method: &str) -> ExperimentConfig {
    let mut c = ExperimentConfig::load(
        &root().join(format!("configs/experiments/{method}/point-umaze.toml")),
    )
    .expect("config");
    c.policy.epochs = 6;
    c.policy.steps_per_epoch = 10;
    c.policy.hidden = vec![32, 32];
    c.demos.episodes = 2;
    c.eval.trials_per_group = 2;
    c.eval.in_distribution_trials = 4;
    c
}

fn tiny_dagger() -> ExperimentConfig {
    let mut c = tiny("dagger");
    c.dagger = Some(DaggerConfig {
        rounds: 3,
        episodes_per_round: 2,
        beta: BetaSchedule::Squared { start: 0.5 },
    });
    c
}

fn world() -> std::sync::Arc<dyn World> {
    load_world("point-umaze", &root().join("configs")).expect("world")
}

/// Two of the planner's demos.
fn two_demos(w: &std::sync::Arc<dyn World>, expert: &mut dyn funnel_envs::Actor) -> DemoSet {
    demos::collect(
        w.as_ref(),
        expert,
        2,
        5,
        demos::CollectOptions::default(),
        &|_| {},
    )
    .expect("demos")
}

#[test]
fn the_aggregate_grows_by_the_experts_labels_every_round() {
    let w = world();
    let mut expert = make_expert(&w, "expert").expect("expert");
    let d = two_demos(&w, expert.as_mut());
    let (obs_low, obs_high) = w.obs_bounds();
    let input = TrainInput {
        demos: &d,
        obs_low,
        obs_high,
        seed: 1,
        checkpoint: None,
        goal: None,
    };
    let cfg = tiny_dagger();
    let t = trainer(&cfg);
    assert!(t.interactive());
    // without the env and an expert it cannot train
    match t.fit(&input, &mut |_| {}) {
        Err(TrainError::NeedsInteraction { method: "dagger" }) => {}
        Err(e) => panic!("expected NeedsInteraction, got {e}"),
        Ok(_) => panic!("expected NeedsInteraction, got a policy"),
    }
    let mut epochs = 0;
    let mut interaction = Interaction {
        world: w.as_ref(),
        expert: expert.as_mut(),
    };
    let log = t
        .fit_interactive(&input, &mut interaction, &mut |_| epochs += 1)
        .expect("train")
        .log;
    // every method's gradient steps: 6 epochs x 10 steps, split over the rounds
    assert_eq!((epochs, log.policy_steps), (6, 60));
    let r = &log.rounds;
    assert_eq!(r.len(), 3);
    assert_eq!((r[0].labels, r[0].data, r[0].beta), (0, d.len(), Some(1.0)));
    assert_eq!((r[1].beta, r[2].beta), (Some(0.5), Some(0.25)));
    for i in 1..3 {
        assert_eq!(r[i].episodes, 2);
        assert!(r[i].labels > 0, "round {i} labelled nothing");
        assert_eq!(r[i].data, r[i - 1].data + r[i].labels, "round {i}");
    }
    assert_eq!(log.expert_labels, r[1].labels + r[2].labels);
    // the same seed, the same rounds
    let mut again = Interaction {
        world: w.as_ref(),
        expert: expert.as_mut(),
    };
    let log2 = t
        .fit_interactive(&input, &mut again, &mut |_| {})
        .expect("train");
    let labels =
        |l: &funnel_policy::TrainLog| l.rounds.iter().map(|r| r.labels).collect::<Vec<_>>();
    assert_eq!(labels(&log2.log), labels(&log));
    assert_eq!(
        log2.log.final_policy_loss(),
        log.final_policy_loss(),
        "same seed, same losses"
    );
}

fn tiny_dart() -> ExperimentConfig {
    let mut c = tiny("dart");
    c.dart = Some(DartConfig {
        iterations: 4,
        episodes_per_iteration: 2,
        update_at: vec![2],
        holdout: 1,
        scale: 1.0,
        estimate_fraction: 0.5,
    });
    c
}

#[test]
fn only_dagger_and_dart_train_interactively() {
    for m in Method::ALL {
        let cfg = match m {
            Method::Dagger => tiny_dagger(),
            Method::Dart => tiny_dart(),
            _ => tiny(m.as_str()),
        };
        let interactive = matches!(m, Method::Dagger | Method::Dart);
        assert_eq!(trainer(&cfg).interactive(), interactive, "{m}");
    }
}

#[test]
fn darts_labels_are_the_intended_actions_of_the_noised_expert() {
    let w = world();
    let mut expert = make_expert(&w, "expert").expect("expert");
    let starts: Vec<_> = (0..3)
        .map(|i| w.sample_train_start(&mut funnel_core::seed::rng(i)))
        .collect();
    // std 0.3 on each action dimension, correlated
    let chol = [0.3, 0.0, 0.15, 0.26];
    let mut rng = funnel_core::seed::rng(4);
    let c = funnel_policy::dart::collect(w.as_ref(), expert.as_mut(), &starts, &chol, &mut rng)
        .expect("collect");
    let rows: usize = c.lengths.iter().sum();
    assert!(rows > 10, "{rows}");
    let again = expert
        .act(&funnel_envs::Batch {
            rows,
            cols: w.spec().obs_dim,
            data: c.obs.clone(),
        })
        .expect("act");
    assert_eq!(
        c.intended, again.data,
        "the labels are the expert's own actions"
    );
    let moved = c
        .executed
        .iter()
        .zip(&c.intended)
        .filter(|(e, i)| (*e - *i).abs() > 1e-6)
        .count();
    assert!(
        moved > rows,
        "the executed actions are noised: {moved} of {}",
        2 * rows
    );
    // without noise the demonstrator executes what it intends
    let c0 =
        funnel_policy::dart::collect(w.as_ref(), expert.as_mut(), &starts, &[0.0; 4], &mut rng)
            .expect("collect");
    assert_eq!(c0.executed, c0.intended);
}

#[test]
fn dart_estimates_its_noise_from_held_out_episodes() {
    let w = world();
    let mut expert = make_expert(&w, "expert").expect("expert");
    let d = two_demos(&w, expert.as_mut());
    let (obs_low, obs_high) = w.obs_bounds();
    let input = TrainInput {
        demos: &d,
        obs_low,
        obs_high,
        seed: 2,
        checkpoint: None,
        goal: None,
    };
    let t = trainer(&tiny_dart());
    let mut interaction = Interaction {
        world: w.as_ref(),
        expert: expert.as_mut(),
    };
    let log = t
        .fit_interactive(&input, &mut interaction, &mut |_| {})
        .expect("train")
        .log;
    assert_eq!(log.policy_steps, 60);
    let r = &log.rounds;
    assert_eq!(r.len(), 4);
    // noise-free until the update before iteration 2, then a covariance: symmetric, positive
    // on the diagonal
    for round in &r[..2] {
        assert!(round.noise_cov.iter().all(|&c| c == 0.0), "{round:?}");
    }
    for round in &r[2..] {
        let c = &round.noise_cov;
        assert_eq!(c.len(), 4);
        assert!(c[0] > 0.0 && c[3] > 0.0, "{c:?}");
        assert!((c[1] - c[2]).abs() < 1e-9, "{c:?}");
    }
    assert_eq!(r[3].noise_cov, r[2].noise_cov);
    assert_eq!(log.expert_labels, r.iter().map(|x| x.labels).sum::<usize>());
    assert_eq!(r[3].data, log.expert_labels);
}

#[test]
fn a_dagger_job_reports_its_expert_labelled_states() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = tiny_dagger();
    let configs = root().join("configs");
    let spec = JobSpec {
        config: &cfg,
        seed: 3,
        configs_dir: &configs,
        out_dir: dir.path(),
        resume: Resume::Never,
        save_state_every: None,
    };
    let r = job::run(&spec, &Quiet).expect("job");
    assert_eq!(r.method, Method::Dagger);
    assert!(r.train.expert_labels > 0, "{:?}", r.train);
    let text = std::fs::read_to_string(dir.path().join("result.json")).expect("result.json");
    assert!(text.contains("\"expert_labels\""), "{text}");
    let log = std::fs::read_to_string(dir.path().join("train_log.json")).expect("train_log");
    assert!(log.contains("\"rounds\""), "{log}");
}
