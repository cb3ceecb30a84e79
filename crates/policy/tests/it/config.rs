//! Experiment configs: the shipped files load; bad files are refused with file and field named.

use std::path::{Path, PathBuf};

use funnel_policy::ExperimentConfig;

fn experiments() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/experiments"
    ))
}

#[test]
fn every_shipped_config_loads() {
    let mut n = 0;
    for method in std::fs::read_dir(experiments())
        .expect("configs/experiments")
        .flatten()
    {
        for file in std::fs::read_dir(method.path())
            .expect("method dir")
            .flatten()
        {
            let cfg = ExperimentConfig::load(&file.path()).unwrap_or_else(|e| panic!("{e}"));
            // the directory is the row: the method, or `<method>-<variant>`
            assert_eq!(
                method.file_name().to_string_lossy(),
                cfg.row().as_str(),
                "{}",
                file.path().display()
            );
            assert_eq!(
                file.path()
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned()),
                Some(cfg.env.clone())
            );
            n += 1;
        }
    }
    assert!(
        n >= 9,
        "expected configs for bc, bmil, bmil-fwd on three mazes, found {n}"
    );
}

#[test]
fn equal_policy_steps_across_methods() {
    for env in ["point-umaze", "point-room5x11", "point-corridor7x7"] {
        let steps: Vec<usize> = [
            "bc",
            "bmil",
            "bmil-ref",
            "bmil-resample",
            "bmil-fwd",
            "dagger",
        ]
        .iter()
        .map(|m| {
            ExperimentConfig::load(&experiments().join(m).join(format!("{env}.toml")))
                .expect("config")
                .policy_steps()
        })
        .collect();
        assert!(steps.iter().all(|&s| s == 200_000), "{env}: {steps:?}");
    }
    // Fetch: 200 epochs x 100 steps, batch 64, for all four (VINS's BC prior included)
    for env in ["fetch-push", "fetch-pick-and-place"] {
        for m in [
            "bc",
            "bmil",
            "bmil-ref",
            "bmil-resample",
            "bmil-fwd",
            "vins",
        ] {
            let c = ExperimentConfig::load(&experiments().join(m).join(format!("{env}.toml")))
                .expect("config");
            assert_eq!(c.policy_steps(), 20_000, "{m} {env}");
            assert_eq!(c.policy.batch_size, 64, "{m} {env}");
            assert_eq!(
                (c.eval.trials_per_group, c.eval.in_distribution_trials),
                (10_000, 1_000),
                "{m} {env}"
            );
            assert_eq!(c.demos.action_noise, 0.1, "{m} {env}");
            assert!(
                c.demos.stop_at_success,
                "{m} {env}: the reference's demos stop there"
            );
        }
    }
}

#[test]
fn relocate_configs_follow_methods_md() {
    // 600 epochs x 50 steps at batch 64, 20 sampled demos, 1,000 trials, for every method
    for m in [
        "bc",
        "bmil",
        "bmil-ref",
        "bmil-resample",
        "bmil-fwd",
        "vins",
        "dagger",
        "dart",
    ] {
        let c = ExperimentConfig::load(&experiments().join(m).join("adroit-relocate.toml"))
            .expect("config");
        assert_eq!(c.policy_steps(), 30_000, "{m}");
        assert_eq!(c.policy.batch_size, 64, "{m}");
        assert_eq!((c.demos.episodes, c.demos.sample), (20, true), "{m}");
        assert_eq!(
            (c.eval.trials_per_group, c.eval.in_distribution_trials),
            (1_000, 1_000),
            "{m}"
        );
    }
    let b = ExperimentConfig::load(&experiments().join("bmil").join("adroit-relocate.toml"))
        .expect("bmil");
    let bmil = b.bmil.expect("[bmil]");
    assert_eq!(bmil.demo_ratio, 0.8);
    assert_eq!(
        bmil.action_strategy,
        funnel_config::ActionStrategy::Scale { c: 3.0 }
    );
    assert_eq!(
        (
            bmil.rollout_length.start,
            bmil.rollout_length.end,
            bmil.rollout_length.from_epoch
        ),
        (1, 10, 100)
    );
}

#[test]
fn fetch_bmil_defaults_follow_methods_md() {
    for (env, demos, c) in [("fetch-push", 5, 3.0), ("fetch-pick-and-place", 10, 30.0)] {
        let cfg = ExperimentConfig::load(&experiments().join(format!("bmil/{env}.toml")))
            .expect("config");
        let b = cfg.bmil.as_ref().expect("bmil section");
        assert_eq!(cfg.demos.episodes, demos, "{env}");
        assert_eq!(b.demo_ratio, 0.5, "{env}");
        assert_eq!(
            format!("{:?}", b.action_strategy),
            format!("Scale {{ c: {c:?} }}"),
            "{env}"
        );
    }
}

#[test]
fn methods_md_defaults() {
    let c = ExperimentConfig::load(&experiments().join("bmil/point-umaze.toml")).expect("config");
    let b = c.bmil.as_ref().expect("bmil section");
    assert_eq!(
        (
            c.policy.batch_size,
            c.policy.epochs,
            c.policy.steps_per_epoch
        ),
        (256, 800, 250)
    );
    assert_eq!(b.demo_ratio, 0.8);
    // the rows of BMIL: the paper (SC with methods.md's c on the first action), the reference
    // code (SC with its c on every action, the variance as the std), the resample ablation
    use funnel_config::{ActionStrategy, PerturbSteps, TraceNoise};
    for (env, c) in [
        ("point-umaze", 40.0),
        ("point-room5x11", 1.0),
        ("point-corridor7x7", 1.0),
        ("fetch-push", 3.0),
        ("fetch-pick-and-place", 30.0),
    ] {
        let row = |row: &str| {
            let cfg = ExperimentConfig::load(&experiments().join(format!("{row}/{env}.toml")))
                .expect("config");
            let b = cfg.bmil.expect("bmil section");
            (b.action_strategy, b.perturb, b.trace_noise)
        };
        assert_eq!(
            row("bmil"),
            (
                ActionStrategy::Scale { c },
                PerturbSteps::First,
                TraceNoise::Std
            ),
            "{env}"
        );
        assert_eq!(
            row("bmil-ref"),
            (
                ActionStrategy::Scale { c },
                PerturbSteps::Every,
                TraceNoise::Reference
            ),
            "{env}"
        );
        assert_eq!(
            row("bmil-resample"),
            (
                ActionStrategy::Resample { b: 2.0 },
                PerturbSteps::Every,
                TraceNoise::Std
            ),
            "{env}"
        );
    }
    assert_eq!(
        (
            b.rollout_length.start,
            b.rollout_length.end,
            b.rollout_length.from_epoch
        ),
        (1, 10, 100)
    );
    assert_eq!(b.model.hidden, vec![256, 256, 256, 256]);
}

#[test]
fn budget_scales_epochs_and_schedule() {
    let c = ExperimentConfig::load(&experiments().join("bmil/point-umaze.toml")).expect("config");
    let small = c.with_budget(0.05);
    assert_eq!(small.policy.epochs, 40);
    let sched = small.bmil.expect("bmil").rollout_length;
    assert_eq!((sched.from_epoch, sched.to_epoch), (5, 40));
    assert_eq!(sched.at(39), 10);
    assert_eq!(c.with_budget(1.0), c);
}

#[test]
fn budget_scales_vins_value_and_model_epochs() {
    let c = ExperimentConfig::load(&experiments().join("vins/point-umaze.toml")).expect("config");
    let small = c.with_budget(0.1);
    assert_eq!(small.policy.epochs, 80);
    let v = small.vins.expect("vins");
    assert_eq!((v.value_epochs, v.model_epochs), (800, 150));
}

const BASE: &str = r#"
method = "bmil"
env = "point-umaze"
[demos]
episodes = 20
[bmil]
demo_ratio = 0.8
action_strategy = { kind = "scale", c = 40.0 }
rollout_length = { start = 1, end = 10, from_epoch = 100, to_epoch = 800 }
"#;

fn refused(text: &str) -> String {
    let path = Path::new("configs/experiments/bmil/test.toml");
    let e = ExperimentConfig::parse(text, path).expect_err("must be refused");
    funnel_core::error_chain(&e)
}

#[test]
fn bad_configs_name_file_and_field() {
    ExperimentConfig::parse(BASE, Path::new("x.toml")).expect("the base config is valid");
    let cases = [
        (BASE.replace("demo_ratio", "demo_raito"), "demo_raito"),
        (BASE.replace("0.8", "1.5"), "bmil.demo_ratio"),
        (BASE.replace("\"bmil\"", "\"bmi\""), "bmi"),
        (
            BASE.replace("method = \"bmil\"", "method = \"bc\""),
            "does not use a [bmil] section",
        ),
        (
            BASE.replace("c = 40.0", "c = -1.0"),
            "bmil.action_strategy.c",
        ),
        (
            BASE.replace("kind = \"scale\"", "kind = \"stretch\""),
            "stretch",
        ),
        (
            BASE.replace("demo_ratio = 0.8", "demo_ratio = 0.8\nperturb = \"all\""),
            "perturb",
        ),
        (
            BASE.replace("to_epoch = 800", "to_epoch = 50"),
            "bmil.rollout_length.to_epoch",
        ),
        (
            BASE.replace("episodes = 20", "episodes = 0"),
            "demos.episodes",
        ),
        (BASE.replace("episodes = 20", "episodes = -3"), "episodes"),
        (
            BASE.replace("episodes = 20", "episodes = 20\naction_noise = -0.1"),
            "demos.action_noise",
        ),
        (
            BASE.replace("episodes = 20", "episodes = 20\naction_noise = nan"),
            "demos.action_noise",
        ),
        (format!("{BASE}\n[policy]\nlr = 0.0\n"), "policy.lr"),
        (format!("{BASE}\n[policy]\nhidden = []\n"), "policy.hidden"),
        (format!("{BASE}\n[learner]\nhide = []\n"), "learner.hide"),
        (
            format!("{BASE}\n[learner]\nhide = [\"*\"]\n"),
            "learner.hide",
        ),
        (format!("{BASE}\n[learner]\nshow = [\"x\"]\n"), "show"),
        (
            BASE.split("[bmil]")
                .next()
                .expect("head")
                .replace("method = \"bmil\"", "method = \"dagger\"")
                + "\n[learner]\nhide = [\"vx\"]\n",
            "learner",
        ),
    ];
    for (text, needle) in cases {
        let msg = refused(&text);
        assert!(msg.contains(needle), "`{msg}` should mention `{needle}`");
        assert!(
            msg.contains("configs/experiments/bmil/test.toml"),
            "`{msg}` should name the file"
        );
    }
    let bc_without = BASE
        .split("[bmil]")
        .next()
        .expect("head")
        .replace("\"bmil\"", "\"bc\"");
    ExperimentConfig::parse(&bc_without, Path::new("x.toml")).expect("bc needs no bmil section");
    let msg = refused(BASE.split("[bmil]").next().expect("head"));
    assert!(msg.contains("needs a [bmil] section"), "{msg}");
}

#[test]
fn trace_noise_defaults_to_the_std_and_takes_the_reference_rule() {
    let path = experiments().join("bmil/point-room5x11.toml");
    // the shipped file spells the default out; this test leaves it out
    let text = std::fs::read_to_string(&path)
        .expect("config text")
        .replace("trace_noise = \"std\"\n", "");
    let c = ExperimentConfig::parse(&text, &path).expect("config");
    let b = c.bmil.as_ref().expect("bmil");
    assert_eq!(b.trace_noise, funnel_config::TraceNoise::Std);
    // the default leaves the identity of every config that does not set it as it was
    let explicit = text.replace("[bmil]\n", "[bmil]\ntrace_noise = \"std\"\n");
    let e = ExperimentConfig::parse(&explicit, &path).expect("explicit default");
    assert_eq!(e.identity(), c.identity());
    let with = text.replace("[bmil]\n", "[bmil]\ntrace_noise = \"reference\"\n");
    let r = ExperimentConfig::parse(&with, &path).expect("reference noise");
    assert_eq!(
        r.bmil.as_ref().expect("bmil").trace_noise,
        funnel_config::TraceNoise::Reference
    );
    assert!(r.to_toml().contains("trace_noise = \"reference\""));
    assert_ne!(r.identity(), c.identity());
    let bad = text.replace("[bmil]\n", "[bmil]\ntrace_noise = \"variance\"\n");
    let err = funnel_core::error_chain(
        &ExperimentConfig::parse(&bad, &path).expect_err("an unknown rule is refused"),
    );
    assert!(
        err.contains("point-room5x11.toml") && err.contains("variance"),
        "{err}"
    );
}
