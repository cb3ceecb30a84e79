//! Training end to end: BC solves the U maze from 20 demos, runs are reproducible, jobs write
//! loadable checkpoints and results, divergence is an error. The full-budget BMIL check is
//! `#[ignore]`d (minutes of CPU): `just test-slow` runs it.

use funnel_config::Method;
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use funnel_core::seed;
use funnel_envs::{Batch, World, load_world};
use funnel_eval::{EvalConfig, evaluate};
use funnel_experts::{demos, make_expert};
use funnel_policy::{ExperimentConfig, TrainError, TrainInput, trainer};
use funnel_worker::job::{self, JobSpec, Quiet, Resume};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn config(method: &str, env: &str) -> ExperimentConfig {
    ExperimentConfig::load(&root().join(format!("configs/experiments/{method}/{env}.toml")))
        .expect("config")
}

fn world(env: &str) -> std::sync::Arc<dyn World> {
    load_world(env, &root().join("configs")).expect("world")
}

fn demo_set(
    w: &std::sync::Arc<dyn World>,
    episodes: usize,
    seed_value: u64,
) -> funnel_experts::demos::DemoSet {
    let mut expert = make_expert(w, "expert").expect("expert");
    demos::collect(
        w.as_ref(),
        expert.as_mut(),
        episodes,
        seed_value,
        demos::CollectOptions::default(),
        &|_| {},
    )
    .expect("demos")
}

/// A job of `config` and `seed` writing into `out_dir`, with the checkout's env configs.
fn job_spec<'a>(
    config: &'a ExperimentConfig,
    seed: u64,
    out_dir: &'a Path,
    resume: Resume,
) -> JobSpec<'a> {
    static CONFIGS: LazyLock<PathBuf> = LazyLock::new(|| root().join("configs"));
    JobSpec {
        config,
        seed,
        configs_dir: &CONFIGS,
        out_dir,
        resume,
        save_state_every: None,
    }
}

/// A tiny BMIL config for fast checks.
fn tiny_bmil() -> ExperimentConfig {
    let mut c = config("bmil", "point-umaze");
    c.policy.epochs = 3;
    c.policy.steps_per_epoch = 10;
    c.policy.hidden = vec![32, 32];
    let b = c.bmil.as_mut().expect("bmil");
    b.model.hidden = vec![32, 32];
    b.model.max_passes = 4;
    b.rollout_length = funnel_config::LengthSchedule {
        start: 1,
        end: 3,
        from_epoch: 0,
        to_epoch: 3,
    };
    c.eval.trials_per_group = 2;
    c.eval.in_distribution_trials = 4;
    c.demos.episodes = 2;
    c
}

/// `tiny_bmil` as BMIL-forwards: the same model, rollout lengths and mixing.
fn tiny_bmil_fwd() -> ExperimentConfig {
    let mut c = tiny_bmil();
    let b = c.bmil.take().expect("bmil");
    c.method = Method::BmilFwd;
    c.bmil_fwd = Some(funnel_config::ForwardConfig {
        demo_ratio: b.demo_ratio,
        traces_per_state: b.traces_per_state,
        rollout_length: b.rollout_length,
        model: b.model,
    });
    c
}

#[test]
fn bc_reaches_95_percent_from_s0_on_umaze() {
    let w = world("point-umaze");
    // the planner's demos (the env's expert; the shipped config takes the SAC demonstrator's);
    // a quarter of the paper's budget at a higher learning rate keeps CI short
    let mut c = config("bc", "point-umaze");
    c.policy.epochs = BC_TEST_EPOCHS;
    c.policy.lr = 1e-3;
    let d = demo_set(&w, 20, seed::derive(0, "demos"));
    let (lo, hi) = w.obs_bounds();
    let trained = trainer(&c)
        .fit(
            &TrainInput {
                demos: &d,
                obs_low: lo,
                obs_high: hi,
                seed: 0,
                checkpoint: None,
                goal: None,
            },
            &mut |_| {},
        )
        .expect("train");
    let mut policy = trained.policy;
    let cfg = EvalConfig {
        trials_per_group: 1,
        in_distribution_trials: 100,
        ..EvalConfig::new(seed::derive(0, "eval"))
    };
    let report = evaluate(w.as_ref(), policy.as_mut(), &cfg, &|_| {}).expect("eval");
    assert!(
        report.in_distribution.rate >= 0.95,
        "BC in-distribution success {} after {} epochs",
        report.in_distribution.rate,
        c.policy.epochs
    );
}

/// Epochs of 250 steps (batch 256) in the BC test above.
const BC_TEST_EPOCHS: usize = 100;

#[test]
fn same_seed_same_losses() {
    let w = world("point-umaze");
    let d = demo_set(&w, 2, 1);
    let (lo, hi) = w.obs_bounds();
    for c in [tiny_bmil(), tiny_bmil_fwd(), {
        let mut b = tiny_bmil();
        b.method = Method::Bc;
        b.bmil = None;
        b
    }] {
        let run = |s: u64| {
            trainer(&c)
                .fit(
                    &TrainInput {
                        demos: &d,
                        obs_low: lo.clone(),
                        obs_high: hi.clone(),
                        seed: s,
                        checkpoint: None,
                        goal: None,
                    },
                    &mut |_| {},
                )
                .expect("train")
        };
        let (a, b, other) = (run(5), run(5), run(6));
        let losses = |t: &funnel_policy::Trained| {
            t.log
                .epochs
                .iter()
                .map(|e| (e.policy_loss, e.model.as_ref().map(|m| m.train_loss)))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            losses(&a),
            losses(&b),
            "{}: same seed must give identical losses",
            c.method
        );
        assert_ne!(
            losses(&a),
            losses(&other),
            "{}: another seed must differ",
            c.method
        );
        let obs = Batch::from_rows(7, &[d.obs[..7].to_vec()]);
        let (mut pa, mut pb) = (a.policy, b.policy);
        assert_eq!(pa.act(&obs).expect("act"), pb.act(&obs).expect("act"));
    }
}

#[test]
fn bmil_mixes_model_samples_with_growing_traces() {
    let w = world("point-umaze");
    let d = demo_set(&w, 2, 2);
    let (lo, hi) = w.obs_bounds();
    let c = tiny_bmil();
    let t = trainer(&c)
        .fit(
            &TrainInput {
                demos: &d,
                obs_low: lo,
                obs_high: hi,
                seed: 0,
                checkpoint: None,
                goal: None,
            },
            &mut |_| {},
        )
        .expect("train");
    let lengths: Vec<usize> = t
        .log
        .epochs
        .iter()
        .map(|e| e.trace_length.expect("length"))
        .collect();
    assert_eq!(lengths, vec![1, 2, 3]);
    for e in &t.log.epochs {
        assert_eq!(e.model_samples, Some(d.len() * e.trace_length.unwrap_or(0)));
        let m = e.model.as_ref().expect("model fit each epoch");
        assert!(m.passes >= 1 && m.passes <= 4 && m.holdout_mse.is_finite());
    }
    assert_eq!(t.log.policy_steps, 30);
}

#[test]
fn diverging_training_is_an_error() {
    let w = world("point-umaze");
    let mut d = demo_set(&w, 2, 3);
    d.obs[3] = f32::NAN;
    let (lo, hi) = w.obs_bounds();
    let mut c = tiny_bmil();
    c.method = Method::Bc;
    c.bmil = None;
    let err = trainer(&c)
        .fit(
            &TrainInput {
                demos: &d,
                obs_low: lo,
                obs_high: hi,
                seed: 0,
                checkpoint: None,
                goal: None,
            },
            &mut |_| {},
        )
        .err()
        .expect("must fail");
    assert!(matches!(err, TrainError::Diverged { .. }), "{err}");
    assert!(err.to_string().contains("diverged"), "{err}");
}

#[test]
fn a_job_writes_a_loadable_checkpoint_and_paired_results() {
    let dir = tempfile::tempdir().expect("tempdir");
    let c = tiny_bmil();
    let spec = job_spec(&c, 4, dir.path(), Resume::Never);
    let r = job::run(&spec, &Quiet).expect("job");
    for f in [
        "policy.safetensors",
        "result.json",
        "train_log.json",
        "heatmap.png",
        "heatmap-expert.png",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    assert_eq!(
        r.policy.eval_seed, r.expert.eval_seed,
        "policy and expert face the same starts"
    );
    assert_eq!(r.policy.robustness.trials, 26);
    let back: job::JobResult = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("result.json")).expect("read"),
    )
    .expect("json");
    assert_eq!(back, r);
    // the checkpoint reproduces the evaluated policy's actions
    let mut fresh = funnel_policy::TorchPolicy::new(
        "bmil",
        7,
        2,
        &c.policy.hidden,
        c.policy.head,
        &mut seed::rng(99),
    );
    let meta = fresh
        .load(&dir.path().join("policy.safetensors"))
        .expect("load");
    assert_eq!(meta.get("method").map(String::as_str), Some("bmil"));
    assert_eq!(meta.get("seed").map(String::as_str), Some("4"));
    let again = job::run(
        &JobSpec {
            out_dir: &dir.path().join("again"),
            ..spec
        },
        &Quiet,
    )
    .expect("job again");
    let counts = |e: &funnel_eval::EvalReport| {
        (
            e.in_distribution.clone(),
            e.robustness.clone(),
            e.groups.clone(),
            e.env_steps,
        )
    };
    assert_eq!(
        counts(&again.policy),
        counts(&r.policy),
        "same config + seed, same counts"
    );
    assert_eq!(again.config_hash, r.config_hash);
}

/// Full paper budget (800 x 250 policy steps plus the model): about an hour of CPU.
#[test]
#[ignore = "full budget; run with `just test-slow`"]
fn bmil_full_budget_solves_umaze_from_s0() {
    // The floating-point mode `funnel train` and `worker run` use (subnormals flushed).
    funnel_core::numerics::init();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut c = config("bmil", "point-umaze");
    // the planner's demos: a check of the training, not of how well the SAC demonstrator's
    // backwards-driving demos can be copied (results/table1-report measures that)
    c.demos.expert = "planner".into();
    let r = job::run(&job_spec(&c, 0, dir.path(), Resume::Never), &Quiet).expect("job");
    let ci = |c: &funnel_eval::Counts| {
        format!(
            "{:.1}% [{:.1}, {:.1}]",
            100.0 * c.rate,
            100.0 * c.ci_low,
            100.0 * c.ci_high
        )
    };
    eprintln!(
        "BMIL point-umaze seed 0, planner demos, full budget: in-distribution {}, robustness {} (expert {}), \
         {:.0} s of training",
        ci(&r.policy.in_distribution),
        ci(&r.policy.robustness),
        ci(&r.expert.robustness),
        r.train.seconds
    );
    assert!(
        r.policy.in_distribution.rate >= 0.90,
        "BMIL in-distribution success {}",
        r.policy.in_distribution.rate
    );
}

/// A tiny VINS config for fast checks.
fn tiny_vins() -> ExperimentConfig {
    let mut c = config("vins", "point-umaze");
    c.policy.epochs = 2;
    c.policy.steps_per_epoch = 20;
    c.policy.hidden = vec![32, 32];
    let v = c.vins.as_mut().expect("vins");
    v.value_epochs = 3;
    v.model_epochs = 3;
    v.value_hidden = vec![32, 32];
    v.model_hidden = vec![32, 32];
    v.candidates = 50;
    c.demos.episodes = 2;
    c
}

#[test]
fn vins_action_selection_never_lowers_v_below_the_bc_action() {
    let w = world("point-umaze");
    let d = demo_set(&w, 2, 7);
    let (lo, hi) = w.obs_bounds();
    let c = tiny_vins();
    let mut vins = funnel_policy::vins::Vins::new(&c)
        .fit_vins(&TrainInput {
            demos: &d,
            obs_low: lo,
            obs_high: hi,
            seed: 0,
            checkpoint: None,
            goal: None,
        })
        .expect("train");
    // states on and off the demos
    let n = 300;
    let mut obs = funnel_models::tensor::matrix(&d.obs[..n * 7], n, 7);
    obs = &obs + funnel_models::random::normal(&mut seed::rng(1), &[n as i64, 7]) * 0.5;
    let chosen = vins.select(&obs);
    let prior = vins.prior(&obs);
    let (v_chosen, v_prior) = (
        vins.lookahead_value(&obs, &chosen),
        vins.lookahead_value(&obs, &prior),
    );
    let worse = (v_chosen - v_prior)
        .lt(-1e-6)
        .sum(tch::Kind::Int64)
        .int64_value(&[]);
    assert_eq!(
        worse, 0,
        "VINS picked an action with a lower V than the BC prior's"
    );
    assert!(chosen.abs().max().double_value(&[]) <= 1.0);
}

#[test]
fn vins_job_runs_and_logs_its_phases() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut c = tiny_vins();
    c.eval.trials_per_group = 1;
    c.eval.in_distribution_trials = 2;
    let r = job::run(&job_spec(&c, 1, dir.path(), Resume::Never), &Quiet).expect("job");
    assert_eq!(r.method, Method::Vins);
    assert_eq!(
        r.train.policy_steps, 40,
        "the BC prior gets the policy steps"
    );
    assert!(r.train.model_steps > 0);
    let log: funnel_policy::TrainLog = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("train_log.json")).expect("log"),
    )
    .expect("json");
    let phases: Vec<&str> = log.phases.iter().map(|p| p.phase.as_str()).collect();
    assert_eq!(phases, vec!["value", "dynamics"]);
}

/// Records the phases a job goes through.
#[derive(Default)]
struct Phases(std::sync::Mutex<Vec<String>>);

impl job::Progress for Phases {
    fn phase(&self, name: &str, _: u64) {
        if let Ok(mut p) = self.0.lock() {
            p.push(name.to_string());
        }
    }
    fn advance(&self, _: u64) {}
    fn epoch(&self, _: &funnel_policy::EpochLog) {}
    fn done(&self) {}
}

impl Phases {
    fn names(&self) -> Vec<String> {
        self.0.lock().map(|p| p.clone()).unwrap_or_default()
    }
}

#[test]
fn a_resumed_job_skips_training_and_reproduces_the_counts() {
    let mut vins = tiny_vins();
    vins.eval.trials_per_group = 1;
    vins.eval.in_distribution_trials = 2;
    for c in [tiny_bmil(), vins] {
        let dir = tempfile::tempdir().expect("tempdir");
        // nothing to resume from yet: trains
        let spec = job_spec(&c, 3, dir.path(), Resume::Strict);
        let first_phases = Phases::default();
        let first = job::run(&spec, &first_phases).expect("job");
        assert!(first_phases.names().contains(&"train".to_string()));
        assert_eq!(first.train.resumed_from, None);
        // a run stopped after training: its result is gone, its checkpoint and log remain
        std::fs::remove_file(dir.path().join("result.json")).expect("rm");
        let phases = Phases::default();
        let resumed = job::run(&spec, &phases).expect("resumed job");
        assert!(
            !phases.names().contains(&"train".to_string()),
            "{}: resuming trained again: {:?}",
            c.method,
            phases.names()
        );
        assert_eq!(
            resumed.train.resumed_from.as_deref(),
            Some(funnel_core::code_version())
        );
        assert_eq!(resumed.train.policy_steps, first.train.policy_steps);
        assert_eq!(
            resumed.train.final_policy_loss,
            first.train.final_policy_loss
        );
        assert_eq!(
            (
                &resumed.policy.in_distribution,
                &resumed.policy.robustness,
                &resumed.policy.groups,
                resumed.policy.env_steps
            ),
            (
                &first.policy.in_distribution,
                &first.policy.robustness,
                &first.policy.groups,
                first.policy.env_steps
            ),
            "{}: the restored policy acts as the trained one did",
            c.method
        );
    }
}

#[test]
fn every_method_restores_the_policy_it_saved_bit_for_bit() {
    let w = world("point-umaze");
    let d = demo_set(&w, 2, 9);
    let (lo, hi) = w.obs_bounds();
    let input = TrainInput {
        demos: &d,
        obs_low: lo,
        obs_high: hi,
        seed: 2,
        checkpoint: None,
        goal: None,
    };
    let mut bc = tiny_bmil();
    bc.method = Method::Bc;
    bc.bmil = None;
    let mut bc_gmm = bc.clone();
    bc_gmm.policy.head = funnel_config::PolicyHead::Gmm;
    let configs = vec![tiny_bmil(), tiny_vins(), bc, bc_gmm, tiny_bmil_fwd()];
    let n = 64;
    let obs = Batch {
        rows: n,
        cols: 7,
        data: d.obs[..n * 7].iter().map(|x| x + 0.3).collect(),
    };
    for c in configs {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("policy.safetensors");
        let t = trainer(&c);
        let mut trained = t.fit(&input, &mut |_| {}).expect("train").policy;
        trained.save(&path, &Default::default()).expect("save");
        let mut restored = t.restore(&input.shape(), &path).expect("restore");
        // twice: VINS's candidate noise stream continues identically too
        for _ in 0..2 {
            let (a, b) = (
                trained.act(&obs).expect("act"),
                restored.act(&obs).expect("act"),
            );
            assert_eq!(a.data, b.data, "{}: restored actions differ", c.method);
        }
    }
}

#[test]
fn resume_refuses_a_checkpoint_of_another_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let c = tiny_bmil();
    let spec = job_spec(&c, 4, dir.path(), Resume::Never);
    job::run(&spec, &Quiet).expect("job");
    let err = job::run(
        &JobSpec {
            seed: 5,
            resume: Resume::Strict,
            ..spec
        },
        &Quiet,
    )
    .expect_err("another seed's checkpoint must not be reused");
    let text = funnel_core::error_chain(&err);
    assert!(matches!(err, job::JobError::Resume { .. }), "{text}");
    assert!(
        text.contains("policy.safetensors") && text.contains("seed 4") && text.contains("has 5"),
        "{text}"
    );
    assert!(text.ends_with("; use another --out or remove it"), "{text}");
    let mut other = tiny_bmil();
    other.policy.lr *= 2.0;
    let err = job::run(
        &JobSpec {
            config: &other,
            resume: Resume::Strict,
            ..spec
        },
        &Quiet,
    )
    .expect_err("another config's checkpoint must not be reused");
    let text = funnel_core::error_chain(&err);
    assert!(text.contains("train_config_hash"), "{text}");
}

#[test]
fn resume_evaluates_a_checkpoint_again_with_other_trial_counts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let c = tiny_bmil();
    let spec = job_spec(&c, 4, dir.path(), Resume::Never);
    let first = job::run(&spec, &Quiet).expect("job");
    let mut more = tiny_bmil();
    more.eval.trials_per_group += 1;
    more.eval.in_distribution_trials += 2;
    let phases = Phases::default();
    let again = job::run(
        &JobSpec {
            config: &more,
            resume: Resume::Strict,
            ..spec
        },
        &phases,
    )
    .expect("the eval budget is not part of the checkpoint's identity");
    assert!(
        !phases.names().contains(&"train".to_string()),
        "{:?}",
        phases.names()
    );
    assert_ne!(again.config_hash, first.config_hash);
    assert_eq!(
        again.policy.in_distribution.trials,
        first.policy.in_distribution.trials + 2
    );
    assert!(again.policy.robustness.trials > first.policy.robustness.trials);
}

#[test]
fn a_worker_job_reuses_only_a_checkpoint_this_code_saved_for_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let c = tiny_bmil();
    let spec = job_spec(&c, 4, dir.path(), Resume::IfIdentical);
    let first = job::run(&spec, &Quiet).expect("job");
    assert_eq!(first.train.resumed_from, None, "nothing there yet: trained");
    let phases = Phases::default();
    let again = job::run(&spec, &phases).expect("job again");
    assert!(
        !phases.names().contains(&"train".to_string()),
        "{:?}",
        phases.names()
    );
    assert_eq!(
        again.train.resumed_from.as_deref(),
        Some(funnel_core::code_version())
    );
    assert_eq!(again.policy.robustness, first.policy.robustness);
    // the same job's checkpoint from other code: trained again
    set_code_version(&dir.path().join("policy.safetensors"), "0.0.0+other");
    let phases = Phases::default();
    let retrained = job::run(&spec, &phases).expect("retrains");
    assert!(
        phases.names().contains(&"train".to_string()),
        "{:?}",
        phases.names()
    );
    assert_eq!(retrained.train.resumed_from, None);
    assert_eq!(retrained.policy.robustness, first.policy.robustness);
    // another seed's checkpoint: trained over, where Strict refuses it
    let other = JobSpec { seed: 5, ..spec };
    let phases = Phases::default();
    let fifth = job::run(&other, &phases).expect("trains over another seed's checkpoint");
    assert!(phases.names().contains(&"train".to_string()));
    assert_eq!(fifth.train.resumed_from, None);
    // a checkpoint without its log (stopped between the two writes): trained over too
    std::fs::remove_file(dir.path().join("train_log.json")).expect("rm");
    let e = funnel_core::error_chain(
        &job::run(
            &JobSpec {
                resume: Resume::Strict,
                ..other
            },
            &Quiet,
        )
        .expect_err("Strict needs the log"),
    );
    // it names the missing log; removing the output would not be the remedy
    assert!(
        e.contains("train_log.json") && !e.contains("remove it"),
        "{e}"
    );
    let phases = Phases::default();
    let redone = job::run(&other, &phases).expect("trains again");
    assert!(phases.names().contains(&"train".to_string()));
    assert_eq!(
        redone.train.final_policy_loss,
        fifth.train.final_policy_loss
    );
}

#[test]
fn a_new_attempt_adopts_the_newest_complete_checkpoint_of_the_earlier_ones() {
    let work = tempfile::tempdir().expect("tempdir");
    let job = |id: i64, attempt: u32| funnel_proto::v1::Job {
        job_id: id,
        attempt,
        method: "bmil".into(),
        env: "point-umaze".into(),
        seed: 2,
        config_hash: "0123456789abcdef".into(),
        ..Default::default()
    };
    let job_dir = funnel_worker::runner::job_dir;
    let attempt = |n: u32| job_dir(work.path(), &job(7, n), n);
    let put = |n: u32, files: &[&str]| {
        std::fs::create_dir_all(attempt(n)).expect("mkdir");
        for f in files {
            std::fs::write(attempt(n).join(f), format!("{f} of attempt {n}")).expect("write");
        }
    };
    put(1, &["policy.safetensors", "train_log.json"]);
    put(2, &["policy.safetensors"]); // stopped before its log was written
    put(4, &["policy.safetensors", "train_log.json"]); // a later attempt: not looked at
    let dir = attempt(3);
    std::fs::create_dir_all(&dir).expect("mkdir");
    let adopt = funnel_worker::runner::adopt_checkpoint;
    assert_eq!(
        adopt(work.path(), &job(7, 3), &dir).expect("adopt"),
        Some(attempt(1))
    );
    for f in ["policy.safetensors", "train_log.json"] {
        assert_eq!(
            std::fs::read_to_string(dir.join(f)).expect("copied"),
            format!("{f} of attempt 1")
        );
    }
    // a directory with its own checkpoint keeps it
    assert_eq!(adopt(work.path(), &job(7, 3), &dir).expect("adopt"), None);
    // the first attempt has nothing earlier
    let first = job_dir(work.path(), &job(8, 1), 1);
    std::fs::create_dir_all(&first).expect("mkdir");
    assert_eq!(adopt(work.path(), &job(8, 1), &first).expect("adopt"), None);
    assert!(!first.join("policy.safetensors").exists());
    // job 7 of another store, another seed: another directory, nothing adopted from this one
    let other = funnel_proto::v1::Job {
        seed: 3,
        ..job(7, 2)
    };
    let other_dir = job_dir(work.path(), &other, 2);
    assert_ne!(other_dir, attempt(2));
    std::fs::create_dir_all(&other_dir).expect("mkdir");
    assert_eq!(adopt(work.path(), &other, &other_dir).expect("adopt"), None);
}

#[test]
fn job_dirs_name_the_job_and_differ_for_different_work() {
    let job = funnel_proto::v1::Job {
        job_id: 33,
        method: "bmil-fwd".into(),
        env: "point-corridor7x7".into(),
        seed: 2,
        config_hash: "2b5a0915252de139".into(),
        ..Default::default()
    };
    let job_dir =
        |j: &funnel_proto::v1::Job, n| funnel_worker::runner::job_dir(Path::new("w"), j, n);
    assert_eq!(
        job_dir(&job, 1),
        Path::new("w/job33-bmil-fwd-point-corridor7x7-seed2-2b5a0915-attempt1")
    );
    let with = |f: &dyn Fn(&mut funnel_proto::v1::Job)| {
        let mut j = job.clone();
        f(&mut j);
        job_dir(&j, 1)
    };
    let variants = [
        with(&|j| j.seed = 0),
        with(&|j| j.method = "bc".into()),
        with(&|j| j.env = "point-umaze".into()),
        with(&|j| j.config_hash = "ffff0915252de139".into()),
        job_dir(&job, 2),
    ];
    for v in &variants {
        assert_ne!(v, &job_dir(&job, 1));
    }
    // a coordinator's string cannot leave the work dir
    let odd = with(&|j| j.env = "../../etc".into());
    assert_eq!(odd.parent(), Some(Path::new("w")));
    assert!(
        odd.to_string_lossy().contains("-.._.._etc-"),
        "{}",
        odd.display()
    );
}

/// Rewrites the `code_version` in a safetensors file's metadata (its JSON header), as if other
/// code had saved it.
fn set_code_version(path: &Path, version: &str) {
    let bytes = std::fs::read(path).expect("read checkpoint");
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("header length")) as usize;
    let mut header: serde_json::Value =
        serde_json::from_slice(&bytes[8..8 + n]).expect("header json");
    header["__metadata__"]["code_version"] = version.into();
    let text = serde_json::to_vec(&header).expect("json");
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    std::fs::write(path, out).expect("write checkpoint");
    let meta = funnel_models::checkpoint::metadata(path).expect("metadata");
    assert_eq!(meta["code_version"], version);
}

/// The parameters of a trained policy as saved (name -> values), for exact comparison.
fn saved_parameters(policy: &dyn funnel_policy::Policy, path: &Path) -> Vec<(String, Vec<f32>)> {
    policy.save(path, &Default::default()).expect("save policy");
    let named = funnel_models::checkpoint::load_named(path).expect("load policy");
    named
        .tensors
        .iter()
        .map(|(k, t)| (k.clone(), funnel_models::tensor::to_vec(t)))
        .collect()
}

/// Stops a training run at `epoch` (an unwind without the panic hook's report).
fn stop_at_epoch(e: &funnel_policy::EpochLog, epoch: usize) {
    if e.epoch == epoch {
        std::panic::resume_unwind(Box::new(format!("stopped at epoch {epoch}")));
    }
}

/// Each resumable method stopped mid-training (a panic in its progress callback, after the
/// state of an earlier epoch was saved) and then continued from its training state ends with
/// the same parameters, to the bit, and the same log as a training run without a stop; the
/// log records where it continued. VINS is stopped at its first prior epoch (its value phase
/// then comes from the state); BMIL-fwd's state is refused by BMIL (another run's), and a
/// state at a phase the method does not have is an error naming it.
#[test]
fn training_stopped_mid_way_continues_from_its_state_with_the_same_parameters() {
    use funnel_policy::resume::{Checkpointing, OnSaved, STATE_FILE, Stage};
    let w = world("point-umaze");
    let d = demo_set(&w, 2, 7);
    let (lo, hi) = w.obs_bounds();
    let mut rnn = config("bc-rnn", "point-umaze");
    rnn.policy.epochs = 3;
    rnn.policy.steps_per_epoch = 5;
    rnn.demos.episodes = 2;
    let mut bc = config("bc", "point-umaze");
    bc.policy.epochs = 4;
    bc.policy.steps_per_epoch = 10;
    bc.policy.hidden = vec![32, 32];
    let mut gcbc = bc.clone();
    gcbc.method = Method::Gcbc;
    let dir = tempfile::tempdir().expect("tmp");
    for (cfg, stop_at) in [
        (bc, 2),
        (gcbc, 3),
        (tiny_bmil(), 1),
        (tiny_bmil_fwd(), 2),
        (tiny_vins(), 0),
        (rnn, 1),
    ] {
        let name = cfg.row().to_string();
        let t = trainer(&cfg);
        let input = |checkpoint| TrainInput {
            demos: &d,
            obs_low: lo.clone(),
            obs_high: hi.clone(),
            seed: 3,
            checkpoint,
            goal: w.task_goal(),
        };
        let whole = t.fit(&input(None), &mut |_| {}).expect("uninterrupted");
        let state = Checkpointing {
            path: dir.path().join(&name).join(STATE_FILE),
            every: std::time::Duration::ZERO,
            identity: [("method".to_string(), name.clone())].into_iter().collect(),
            on_saved: OnSaved::Continue,
        };
        let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            t.fit(&input(Some(&state)), &mut |e| stop_at_epoch(e, stop_at))
        }));
        assert!(stopped.is_err(), "{name}: the stop did not happen");
        assert!(state.path.is_file(), "{name}: no training state");
        let mut epochs_seen = Vec::new();
        let resumed = t
            .fit(&input(Some(&state)), &mut |e| epochs_seen.push(e.epoch))
            .expect("continued");
        let phase = if name == "vins" { "prior" } else { "policy" };
        assert_eq!(
            resumed.log.resumed_at,
            vec![Stage::new(phase, stop_at)],
            "{name}"
        );
        assert_eq!(
            epochs_seen,
            (stop_at..cfg.policy.epochs).collect::<Vec<_>>(),
            "{name}"
        );
        let a = saved_parameters(whole.policy.as_ref(), &dir.path().join(format!("{name}-a")));
        let b = saved_parameters(
            resumed.policy.as_ref(),
            &dir.path().join(format!("{name}-b")),
        );
        assert_eq!(a, b, "{name}: parameters differ after continuing");
        let losses = |l: &funnel_policy::TrainLog| {
            l.epochs.iter().map(|e| e.policy_loss).collect::<Vec<_>>()
        };
        assert_eq!(losses(&whole.log), losses(&resumed.log), "{name}");
        assert_eq!(whole.log.phases.len(), resumed.log.phases.len(), "{name}");
        assert_eq!(whole.log.model_steps, resumed.log.model_steps, "{name}");
    }
    // another run's state is refused, naming the entry that differs
    let other = Checkpointing {
        path: dir.path().join("bmil-fwd").join(STATE_FILE),
        every: std::time::Duration::ZERO,
        identity: [("method".to_string(), "bmil".to_string())]
            .into_iter()
            .collect(),
        on_saved: OnSaved::Continue,
    };
    let bmil = tiny_bmil();
    std::fs::create_dir_all(dir.path().join("bmil-fwd")).expect("dir");
    let fwd_state = Checkpointing {
        identity: [("method".to_string(), "bmil-fwd".to_string())]
            .into_iter()
            .collect(),
        ..other.clone()
    };
    // a state of BMIL-fwd left mid-training
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        trainer(&tiny_bmil_fwd()).fit(
            &TrainInput {
                demos: &d,
                obs_low: lo.clone(),
                obs_high: hi.clone(),
                seed: 3,
                checkpoint: Some(&fwd_state),
                goal: None,
            },
            &mut |e| stop_at_epoch(e, 1),
        )
    }));
    let input = TrainInput {
        demos: &d,
        obs_low: lo.clone(),
        obs_high: hi.clone(),
        seed: 3,
        checkpoint: Some(&other),
        goal: None,
    };
    let err = trainer(&bmil)
        .fit(&input, &mut |_| {})
        .err()
        .expect("another run's state");
    let text = funnel_core::error_chain(&err);
    assert!(
        text.contains("`method` is bmil-fwd, this run's is bmil"),
        "{text}"
    );
    // VINS finds a state of a phase it does not have
    let vins_at_policy = Checkpointing {
        identity: Default::default(),
        ..other.clone()
    };
    let err = trainer(&tiny_vins())
        .fit(
            &TrainInput {
                checkpoint: Some(&vins_at_policy),
                ..input
            },
            &mut |_| {},
        )
        .err()
        .expect("a policy-phase state");
    let text = funnel_core::error_chain(&err);
    assert!(text.contains("phase `policy`"), "{text}");
}

/// GC-BC: as a job on point-umaze it trains and evaluates with the maze's goal; its
/// checkpoint carries that goal and restores a policy that acts as the trained one did; a
/// run without the env's goal is refused by name.
#[test]
fn gcbc_acts_with_the_task_goal_and_restores_with_it() {
    let w = world("point-umaze");
    let mut c = config("gcbc", "point-umaze");
    c.policy.epochs = 2;
    c.policy.steps_per_epoch = 10;
    c.policy.hidden = vec![32, 32];
    c.demos.episodes = 2;
    c.eval.trials_per_group = 2;
    c.eval.in_distribution_trials = 4;
    // the shipped config asks for the multi-goal evaluation: fewer trials here
    assert!(
        c.eval.goal_trials > 0,
        "the gcbc configs evaluate towards every cell"
    );
    c.eval.goal_trials = 2;
    let dir = tempfile::tempdir().expect("tmp");
    let r = job::run(&job_spec(&c, 0, dir.path(), Resume::Never), &Quiet).expect("gcbc job");
    assert_eq!(r.method, Method::Gcbc);
    assert_eq!(r.train.policy_steps, 20);
    // towards every free cell but the start's, the policy and the planner on the same goals
    let goals = r.goals.as_ref().expect("the multi-goal evaluation");
    let cells = w.maze_task().expect("maze").maze.free_cells().len() - 1;
    for report in [&goals.policy, &goals.expert] {
        assert_eq!(report.goals.len(), cells);
        assert_eq!(report.success.trials, 2 * cells as u64);
        assert_eq!(
            report.eval_seed, goals.policy.eval_seed,
            "the same starts and goals"
        );
    }
    assert!(
        goals.expert.success.rate >= 0.9,
        "the planner reaches the cells: {:?}",
        goals.expert.success
    );
    let saved: job::JobResult = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("result.json")).expect("result.json"),
    )
    .expect("parse");
    assert_eq!(saved.goals.as_ref(), Some(goals), "result.json keeps it");
    let ckpt = dir.path().join("policy.safetensors");
    let meta = funnel_models::checkpoint::metadata(&ckpt).expect("metadata");
    let goal = w.task_goal().expect("the maze has a goal");
    assert_eq!(meta["gcbc_goal_indices"], "[0,1]");
    let saved: Vec<f32> = serde_json::from_str(&meta["gcbc_goal"]).expect("goal json");
    assert_eq!(saved, goal.value);

    let d = demo_set(&w, 2, 7);
    let (lo, hi) = w.obs_bounds();
    let input = TrainInput {
        demos: &d,
        obs_low: lo,
        obs_high: hi,
        seed: 4,
        checkpoint: None,
        goal: Some(goal),
    };
    let t = trainer(&c);
    let mut trained = t.fit(&input, &mut |_| {}).expect("fit").policy;
    let path = dir.path().join("fit.safetensors");
    trained.save(&path, &Default::default()).expect("save");
    let mut restored = t.restore(&input.shape(), &path).expect("restore");
    let obs = Batch {
        rows: 5,
        cols: d.meta.obs_dim,
        data: d.obs[..5 * d.meta.obs_dim].to_vec(),
    };
    let at_goal = trained.act(&obs).expect("act").data;
    assert_eq!(at_goal, restored.act(&obs).expect("act").data);
    // told another goal it acts for that one, told the task's again it acts as before
    let task_goal = w.task_goal().expect("goal");
    let elsewhere = funnel_envs::TaskGoal {
        value: vec![40.0, 0.0],
        ..task_goal.clone()
    };
    assert!(restored.retarget(&elsewhere));
    assert_ne!(restored.act(&obs).expect("act").data, at_goal);
    assert!(restored.retarget(&task_goal));
    assert_eq!(restored.act(&obs).expect("act").data, at_goal);
    let other_parts = funnel_envs::TaskGoal {
        indices: vec![0, 2],
        ..task_goal
    };
    assert!(
        !restored.retarget(&other_parts),
        "a goal of other components"
    );
    let err = t
        .fit(
            &TrainInput {
                goal: None,
                ..input
            },
            &mut |_| {},
        )
        .err()
        .expect("no goal");
    assert!(
        err.to_string().contains("acts with the env's goal"),
        "{err}"
    );
}

/// A partially observed run (`[learner] hide`): the method trains on the visible components
/// only, its checkpoint says which they are, and the saved policy takes the env's whole
/// observation, its actions blind to the hidden components; the demos and the expert's report
/// are those of the fully observed run of the same seed.
#[test]
fn a_learner_that_hides_the_velocities_acts_on_positions_only() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut full = config("bc", "point-umaze");
    full.policy.epochs = 2;
    full.policy.steps_per_epoch = 10;
    full.policy.hidden = vec![32, 32];
    full.eval.trials_per_group = 1;
    full.eval.in_distribution_trials = 3;
    full.demos.episodes = 2;
    let mut blind = full.clone();
    blind.variant = Some("pos".into());
    blind.learner = Some(funnel_config::LearnerConfig {
        hide: vec!["v*".into()],
    });
    let seen = job::run(
        &job_spec(&full, 2, &dir.path().join("full"), Resume::Never),
        &Quiet,
    )
    .expect("fully observed job");
    let r = job::run(
        &job_spec(&blind, 2, &dir.path().join("pos"), Resume::Never),
        &Quiet,
    )
    .expect("partially observed job");
    assert_eq!(r.demos, seen.demos, "the same demos");
    assert_eq!(
        r.expert, seen.expert,
        "the same expert report on the same starts"
    );

    let saved = funnel_policy::load_saved(&dir.path().join("pos/policy.safetensors"))
        .expect("the checkpoint loads");
    // x, y, heading, vx, vy, vheading, time: the velocities hidden
    assert_eq!(saved.shape.obs_dim, 4);
    assert_eq!(saved.env_obs_dim(), 7);
    assert_eq!(
        saved.meta.get("learner_obs").map(String::as_str),
        Some("0,1,2,6")
    );
    let mut policy = saved.policy;
    let state = [3.0f32, 4.0, 0.5, 0.2, -0.1, 0.05, 0.01];
    let mut moving = state;
    moving[3..6].copy_from_slice(&[-3.0, 2.5, 1.0]);
    let act = |p: &mut Box<dyn funnel_policy::Policy>, obs: &[f32]| {
        p.act(&Batch::from_rows(7, &[obs])).expect("acts").data
    };
    let a = act(&mut policy, &state);
    assert_eq!(a, act(&mut policy, &moving), "blind to the velocities");
    let mut elsewhere = state;
    elsewhere[0] = 10.0;
    assert_ne!(a, act(&mut policy, &elsewhere), "sees the position");
    let short = policy.act(&Batch::from_rows(4, &[[3.0f32, 4.0, 0.5, 0.01]]));
    assert!(short.is_err(), "takes the whole observation, not the cut");

    let mut wrong = blind.clone();
    wrong.learner = Some(funnel_config::LearnerConfig {
        hide: vec!["speed".into()],
    });
    let e = job::run(
        &job_spec(&wrong, 2, &dir.path().join("wrong"), Resume::Never),
        &Quiet,
    )
    .expect_err("an unknown component is refused");
    let msg = funnel_core::error_chain(&e);
    assert!(msg.contains("speed") && msg.contains("vheading"), "{msg}");
}

/// The multi-goal evaluation needs a maze: asked for elsewhere, the job stops before it trains.
#[test]
fn goal_trials_outside_a_maze_are_refused_before_training() {
    let mut c = config("bc", "fetch-push");
    c.eval.goal_trials = 2;
    let dir = tempfile::tempdir().expect("tmp");
    let Err(e) = job::run(&job_spec(&c, 0, dir.path(), Resume::Never), &Quiet) else {
        panic!("goal trials on Fetch")
    };
    assert!(matches!(e, job::JobError::GoalsWithoutMaze { .. }), "{e}");
    assert!(
        e.to_string().contains("fetch-push") && e.to_string().contains("goal_trials"),
        "{e}"
    );
    assert!(
        !dir.path().join("policy.safetensors").exists(),
        "nothing trained"
    );
}
