//! The `funnel` binary end to end: demos, inspect-demos, eval, and its error messages.

use std::path::Path;
use std::process::{Command, Output};

fn funnel(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_funnel"))
        .args(args)
        .current_dir(cwd)
        .env("RUST_LOG", "warn")
        .output()
        .expect("funnel runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn demos_then_inspect() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = funnel(
        &[
            "demos",
            "--env",
            "point-umaze",
            "--episodes",
            "3",
            "--seed",
            "0",
            "--out",
            "d/umaze.safetensors",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("3 episodes"), "{}", text(&out));
    let file = dir.path().join("d/umaze.safetensors");
    assert!(file.is_file());
    let out = funnel(&["inspect-demos", file.to_str().expect("utf8")], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("valid for env 'point-umaze'"),
        "{}",
        text(&out)
    );
    assert!(!text(&out).contains("episode length"), "{}", text(&out));
    let out = funnel(
        &["inspect-demos", "--stats", file.to_str().expect("utf8")],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(t.contains("episode length: min "), "{t}");
    assert!(t.lines().any(|l| l.trim_start().starts_with("a1 ")), "{t}");
    let out = funnel(
        &[
            "inspect-demos",
            file.to_str().expect("utf8"),
            "--env",
            "point-room5x11",
        ],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(
        text(&out).contains("made for env 'point-umaze', not 'point-room5x11'"),
        "{}",
        text(&out)
    );
}

#[test]
fn eval_writes_report_and_heat_map() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = funnel(
        &[
            "eval",
            "--env",
            "point-umaze",
            "--actor",
            "expert",
            "--trials",
            "5",
            "--in-dist-trials",
            "5",
            "--out",
            "ev",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(
        t.contains("in-distribution") && t.contains("robustness") && t.contains("%"),
        "{t}"
    );
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("ev/report.json")).expect("report"),
    )
    .expect("json");
    assert_eq!(json["env"], "point-umaze");
    assert_eq!(json["robustness"]["trials"], 65);
    assert_eq!(json["groups"].as_array().map(Vec::len), Some(13));
    assert!(dir.path().join("ev/heatmap.png").is_file());
    // `funnel report` on evaluation reports: one line each, with the successes
    let out = funnel(&["report", "ev/report.json"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let successes = json["robustness"]["successes"].as_u64().expect("successes");
    let actor = json["actor"].as_str().expect("actor");
    let t = text(&out);
    assert!(
        t.lines().any(|l| l.starts_with("point-umaze")
            && l.contains(actor)
            && l.ends_with(&format!("{successes}/65"))),
        "{t}"
    );
}

#[test]
fn errors_name_what_is_wrong() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = funnel(&["eval", "--env", "point-nowhere"], dir.path());
    assert!(!out.status.success());
    assert!(
        text(&out).contains("unknown env 'point-nowhere'") && text(&out).contains("point-umaze"),
        "{}",
        text(&out)
    );
    std::fs::write(dir.path().join("junk.safetensors"), b"junk").expect("write");
    let out = funnel(&["inspect-demos", "junk.safetensors"], dir.path());
    assert!(!out.status.success());
    assert!(
        text(&out).contains("not a valid demo file"),
        "{}",
        text(&out)
    );
    let out = funnel(
        &[
            "demos",
            "--env",
            "point-umaze",
            "--expert",
            "oracle",
            "--out",
            "x.safetensors",
        ],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(
        text(&out).contains("no expert named 'oracle'"),
        "{}",
        text(&out)
    );
}

/// `funnel eval --goals`: the planner towards every goal cell, a table and goals.json; an
/// actor that acts for one task only is refused by name.
#[test]
fn eval_goals_moves_the_goal_to_every_cell() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = funnel(
        &[
            "eval",
            "--env",
            "point-umaze",
            "--goals",
            "--trials",
            "1",
            "--out",
            "g",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("12 goal cells x 1 trials"),
        "{}",
        text(&out)
    );
    let reports: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("g/goals.json")).expect("goals.json"),
    )
    .expect("json");
    assert_eq!(reports[0]["actor"], "planner");
    assert_eq!(reports[0]["goals"].as_array().map(Vec::len), Some(12));
    assert!(dir.path().join("g/goals.png").is_file());
    let out = funnel(
        &[
            "eval",
            "--env",
            "hopper",
            "--actor",
            "experts/hopper",
            "--goals",
            "--trials",
            "1",
        ],
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")),
    );
    assert!(!out.status.success());
    assert!(text(&out).contains("no goals to move"), "{}", text(&out));
}

/// A policy that saw only part of the observation (`[learner] hide`) evaluates on its own
/// from its checkpoint like any other: the same counts as its job.
#[test]
fn a_partially_observed_policy_evaluates_from_its_checkpoint() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let shipped =
        std::fs::read_to_string(format!("{root}/configs/experiments/bc/point-umaze.toml"))
            .expect("bc config");
    let config = dir.path().join("bc-pos.toml");
    std::fs::write(
        &config,
        shipped.replace("method = \"bc\"\n", "method = \"bc\"\nvariant = \"pos\"\n")
            + "\n[learner]\nhide = [\"v*\"]\n",
    )
    .expect("write config");
    let trials = ["--trials", "2", "--in-dist-trials", "3"];
    let config = config.to_string_lossy();
    let mut train = vec![
        "train", "--config", &config, "--seed", "5", "--budget", "0.005",
    ];
    train.extend(trials);
    train.extend(["--out", "run"]);
    let out = funnel(&train, dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("bc-pos on point-umaze (seed 5)"),
        "{}",
        text(&out)
    );
    let mut eval = vec!["eval", "--policy", "run/policy.safetensors"];
    eval.extend(trials);
    eval.extend(["--out", "again"]);
    let out = funnel(&eval, dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let json = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(p)).expect("read"))
            .expect("json")
    };
    let (job, report) = (json("run/result.json"), json("again/report.json"));
    for key in ["robustness", "in_distribution", "env_steps"] {
        assert_eq!(report[key], job["policy"][key], "{key}");
    }
}

#[test]
fn train_then_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let config = format!("{root}/configs/experiments/bc/point-umaze.toml");
    let out = funnel(
        &[
            "train",
            "--config",
            &config,
            "--seed",
            "3",
            "--budget",
            "0.005",
            "--trials",
            "2",
            "--in-dist-trials",
            "3",
            "--out",
            "run",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("bc on point-umaze (seed 3)"),
        "{}",
        text(&out)
    );
    for f in [
        "result.json",
        "train_log.json",
        "policy.safetensors",
        "heatmap.png",
        "heatmap-expert.png",
    ] {
        assert!(dir.path().join("run").join(f).is_file(), "{f}");
    }
    let out = funnel(&["report", "run/result.json"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    let row = t
        .lines()
        .find(|l| l.starts_with("point-umaze"))
        .unwrap_or_else(|| panic!("{t}"));
    assert!(
        row.contains(" bc ") && row.contains("49.0 +- 1.9"),
        "the paper's BC number is printed beside ours: {row}"
    );
    let out = funnel(&["report", "--markdown", "run/result.json"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    let cells = |l: &str| -> Vec<String> {
        l.trim()
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_string())
            .collect()
    };
    assert!(
        t.lines().map(cells).any(|c| c.len() > 4
            && c[..3] == ["point-umaze", "bc", "1"]
            && c[c.len() - 2..] == ["49.0 +- 1.9", "1.00"]),
        "{t}"
    );

    let out = funnel(
        &["report", "--per-seed", "--markdown", "run/result.json"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert_eq!(
        cells(t.lines().next().unwrap_or_default()),
        ["env", "method", "seed 3"],
        "{t}"
    );
    let robust = serde_json::from_str::<serde_json::Value>(
        &std::fs::read_to_string(dir.path().join("run/result.json")).expect("read"),
    )
    .expect("json")["policy"]["robustness"]["rate"]
        .as_f64()
        .expect("rate");
    assert!(
        t.lines()
            .map(cells)
            .any(|c| c == ["point-umaze", "bc", &format!("{:.1}", 100.0 * robust)]),
        "{t}"
    );

    // a result with a multi-goal evaluation gets the goals table after the robustness table
    let mut with_goals = serde_json::from_str::<serde_json::Value>(
        &std::fs::read_to_string(dir.path().join("run/result.json")).expect("read"),
    )
    .expect("json");
    let goal_report = |actor: &str, successes: u64| {
        serde_json::json!({
            "env": "point-umaze", "config_hash": "h", "actor": actor, "eval_seed": 1,
            "code_version": "v", "horizon": 300, "radius": 0.6, "trials_per_goal": 4,
            "success": {"successes": successes, "trials": 8, "rate": successes as f64 / 8.0,
                        "ci_low": 0.0, "ci_high": 1.0},
            "goals": [], "episodes": 8, "env_steps": 800, "seconds": 1.0
        })
    };
    with_goals["goals"] =
        serde_json::json!({"policy": goal_report("bc", 3), "expert": goal_report("planner", 8)});
    std::fs::create_dir_all(dir.path().join("goals")).expect("mkdir");
    std::fs::write(
        dir.path().join("goals/result.json"),
        serde_json::to_string(&with_goals).expect("json"),
    )
    .expect("write");
    let out = funnel(&["report", "goals/result.json"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    let (robust, goals) = t
        .split_once("towards every other free cell")
        .unwrap_or_else(|| panic!("no goals table: {t}"));
    assert!(robust.contains("49.0 +- 1.9"), "{t}");
    let row = goals
        .lines()
        .find(|l| l.starts_with("point-umaze"))
        .unwrap_or_else(|| panic!("{t}"));
    assert!(
        row.contains(" bc ") && row.contains("37.5") && row.contains("100.0"),
        "3 of 8 towards the goals, the expert 8 of 8: {row}"
    );

    // the same run twice: refused, naming both files
    std::fs::create_dir_all(dir.path().join("copy")).expect("mkdir");
    std::fs::copy(
        dir.path().join("run/result.json"),
        dir.path().join("copy/result.json"),
    )
    .expect("copy");
    let out = funnel(
        &["report", "run/result.json", "copy/result.json"],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(
        text(&out).contains(
            "run/result.json and copy/result.json are both bc on point-umaze with seed 3"
        ),
        "{}",
        text(&out)
    );

    // a run stopped after training resumes with --resume: evaluation only, same counts
    let result = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("run/result.json")).expect("read"))
            .expect("json")
    };
    let first = result(dir.path());
    std::fs::remove_file(dir.path().join("run/result.json")).expect("rm");
    let out = funnel(
        &[
            "train",
            "--config",
            &config,
            "--seed",
            "3",
            "--budget",
            "0.005",
            "--trials",
            "2",
            "--in-dist-trials",
            "3",
            "--out",
            "run",
            "--resume",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let again = result(dir.path());
    assert!(again["train"]["resumed_from"].is_string(), "{again}");
    assert_eq!(again["policy"]["robustness"], first["policy"]["robustness"]);
    assert_eq!(again["policy"]["env_steps"], first["policy"]["env_steps"]);

    // the checkpoint evaluates on its own: its env and run seed from its metadata, the same
    // starts as its job, the same counts
    let out = funnel(
        &[
            "eval",
            "--policy",
            "run/policy.safetensors",
            "--trials",
            "2",
            "--in-dist-trials",
            "3",
            "--out",
            "again",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("again/report.json")).expect("report"),
    )
    .expect("json");
    for key in ["robustness", "in_distribution", "env_steps"] {
        assert_eq!(report[key], first["policy"][key], "{key}");
    }
    assert!(dir.path().join("again/heatmap.png").is_file());
    // on another env, or a file that is no checkpoint: refused, saying why
    let out = funnel(
        &[
            "eval",
            "--policy",
            "run/policy.safetensors",
            "--env",
            "point-room5x11",
        ],
        dir.path(),
    );
    assert!(!out.status.success());
    assert!(
        text(&out).contains("was trained on point-umaze, not on --env point-room5x11"),
        "{}",
        text(&out)
    );
    let out = funnel(&["eval", "--policy", "run/result.json"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("run/result.json"), "{}", text(&out));
}

#[test]
fn train_refuses_a_bad_config_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join("bad.toml"), "method = \"bc\"\nenv = \"point-umaze\"\n[demos]\nepisodes = 20\n[policy]\nbatch_sise = 3\n").expect("write");
    let out = funnel(&["train", "--config", "bad.toml"], dir.path());
    assert!(!out.status.success());
    let t = text(&out);
    assert!(t.contains("bad.toml") && t.contains("batch_sise"), "{t}");
    let out = funnel(&["train", "--config", "missing.toml"], dir.path());
    assert!(
        !out.status.success() && text(&out).contains("missing.toml"),
        "{}",
        text(&out)
    );
}

#[test]
fn traces_reports_each_state_dimension() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let bmil = format!("{root}/configs/experiments/bmil/point-umaze.toml");
    let out = funnel(
        &[
            "traces",
            "--config",
            &bmil,
            "--fits",
            "1",
            "--length",
            "2",
            "--threads",
            "1",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(t.contains("1 fits") && t.contains("of length 2"), "{t}");
    for dim in ["x", "y", "heading", "vx", "vy", "vheading", "time"] {
        let row = t
            .lines()
            .find(|l| l.split_whitespace().next() == Some(dim))
            .unwrap_or_else(|| panic!("no row {dim}: {t}"));
        assert_eq!(row.split_whitespace().count(), 8, "{row}");
    }
    let bc = format!("{root}/configs/experiments/bc/point-umaze.toml");
    let out = funnel(&["traces", "--config", &bc], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("needs a bmil config"), "{}", text(&out));
    let out = funnel(
        &["traces", "--config", &bmil, "--trace-noise", "variance"],
        dir.path(),
    );
    assert!(!out.status.success());
    let t = text(&out);
    assert!(
        t.contains("--trace-noise") && t.contains("variance") && t.contains("reference"),
        "{t}"
    );
}

#[test]
fn sweep_plan_lists_the_jobs_and_estimates_them_from_a_store() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = funnel_core::paths::checkout();
    let sweep = root.join("configs/sweeps/default.toml");
    let store = root.join("results/table1-point/store.db");
    let args = |costs: bool| {
        let mut a = vec![
            "sweep".to_string(),
            "plan".into(),
            sweep.display().to_string(),
            "--cores".into(),
            "2".into(),
        ];
        if costs {
            a.extend(["--costs".into(), store.display().to_string()]);
        }
        a
    };
    let run = |a: Vec<String>| {
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        funnel(&refs, dir.path())
    };
    let out = run(args(true));
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(t.starts_with("sweep 'default': 9 jobs"), "{t}");
    // env, row, jobs, epochs (800 x 0.05), trials (100 + 13 cells x 100), core-hours; the
    // variant without runs in the store is estimated from its method's
    for row in ["bmil", "bmil-resample"] {
        let line: Vec<&str> = t
            .lines()
            .map(|l| l.split_whitespace().collect::<Vec<_>>())
            .find(|l| l.len() > 5 && l[0] == "point-umaze" && l[1] == row)
            .unwrap_or_else(|| panic!("{row}: {t}"));
        assert_eq!(line[..5], ["point-umaze", row, "3", "40", "1400"], "{t}");
        let hours: f64 = line[5].parse().expect("core-hours");
        assert!(hours > 0.0, "{t}");
    }
    assert!(t.contains("core-hours, about"), "{t}");
    // without a store: the jobs, no estimate
    let out = run(args(false));
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("no measurement"), "{}", text(&out));
    // adversarial studies: PPO updates and grid episodes per job, costed from a store's grid runs
    let rime = root.join("configs/sweeps/rime-hopper-gravity.toml");
    let grid_store = root.join("results/rime-hopper-gravity/store.db");
    let out = run(vec![
        "sweep".into(),
        "plan".into(),
        rime.display().to_string(),
        "--costs".into(),
        grid_store.display().to_string(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    let line: Vec<&str> = t
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .find(|l| l.len() > 5 && l[1] == "rime")
        .unwrap_or_else(|| panic!("{t}"));
    // 1M steps per env / 2,048 per update; 45 grid values x 10 episodes
    assert_eq!(
        line[..5],
        ["hopper-gravity-2", "rime", "3", "489", "450"],
        "{t}"
    );
    assert!(line[5].parse::<f64>().is_ok_and(|h| h > 0.0), "{t}");
    // a sweep file that does not plan: refused naming the field, nothing else done
    std::fs::write(
        dir.path().join("bad.toml"),
        "name = \"x\"\nenvs = [\"point-umaze\"]\nmethods = [\"bcc\"]\nseeds = [0]\n",
    )
    .expect("write");
    let out = funnel(&["sweep", "plan", "bad.toml"], dir.path());
    assert!(!out.status.success());
    assert!(text(&out).contains("methods[0]"), "{}", text(&out));
}

#[test]
fn rl_train_writes_its_run_reports_it_again_and_evaluates_the_policy() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("tiny.toml"),
        "env = \"hopper\"\nalgorithm = \"ppo\"\ntotal_steps = 256\neval_episodes = 2\n[ppo]\nnum_steps = 128\nnum_minibatches = 4\nupdate_epochs = 2\n",
    )
    .expect("config");
    let args = [
        "--threads",
        "1",
        "rl",
        "train",
        "--config",
        "tiny.toml",
        "--seed",
        "3",
        "--out",
        "r",
    ];
    let out = funnel(&args, dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(
        t.contains("ppo on hopper (seed 3): 256 env steps in 2 updates"),
        "{t}"
    );
    for f in [
        "policy.safetensors",
        "curve.csv",
        "curve.png",
        "train_log.json",
        "command.txt",
    ] {
        assert!(dir.path().join("r").join(f).is_file(), "{f} missing: {t}");
    }
    assert!(!dir.path().join("r/state.safetensors").exists());
    let csv = std::fs::read_to_string(dir.path().join("r/curve.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let again = funnel(&args, dir.path());
    assert!(again.status.success(), "{}", text(&again));
    assert!(
        text(&again).contains("already holds this run"),
        "{}",
        text(&again)
    );
    let eval = funnel(
        &[
            "rl",
            "eval",
            "--policy",
            "r/policy.safetensors",
            "--episodes",
            "2",
            "--seed",
            "3",
        ],
        dir.path(),
    );
    assert!(eval.status.success(), "{}", text(&eval));
    // the same starts (seed 3) as the run's own final episodes: the same returns
    let line = |s: &str| {
        s.lines()
            .find(|l| l.contains("mean action"))
            .map(str::to_string)
            .unwrap_or_default()
    };
    assert_eq!(line(&text(&eval)), line(&t));
    let bad = funnel(
        &[
            "rl",
            "train",
            "--config",
            "tiny.toml",
            "--seed",
            "4",
            "--out",
            "r",
        ],
        dir.path(),
    );
    assert!(!bad.status.success());
    assert!(text(&bad).contains("holds another run"), "{}", text(&bad));
}

#[test]
fn adversarial_train_and_grid_write_their_files_and_a_bad_config_is_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("tiny.toml"),
        "envs = [\"hopper\", \"hopper-gravity1.5\"]\nsteps_per_env = 128\n\
         [demos]\nepisodes = 1\n[ppo]\nnum_steps = 64\nnum_minibatches = 4\nupdate_epochs = 1\n\
         [discriminator]\nbatch_size = 32\nwarmup_updates = 1\nwarmup_epochs = 1\nepochs = 1\n\
         [eval]\nenv = \"hopper\"\nscales = [0.5, 1.0]\nepisodes = 1\n",
    )
    .expect("config");
    let train = [
        "--threads",
        "1",
        "adversarial",
        "train",
        "--config",
        "tiny.toml",
        "--method",
        "rime",
        "--out",
        "r",
    ];
    let out = funnel(&train, dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(
        t.contains("rime on hopper + hopper-gravity1.5 (seed 0): 256 env steps in 2 updates"),
        "{t}"
    );
    for f in ["policy.safetensors", "curve.csv", "train_log.json"] {
        assert!(dir.path().join("r").join(f).is_file(), "{f} missing: {t}");
    }
    let grid = funnel(
        &["--threads", "1", "adversarial", "grid", "--run", "r"],
        dir.path(),
    );
    assert!(grid.status.success(), "{}", text(&grid));
    assert!(
        text(&grid).contains("rime over 2 cells of hopper"),
        "{}",
        text(&grid)
    );
    let csv = std::fs::read_to_string(dir.path().join("r/grid.csv")).expect("grid.csv");
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(dir.path().join("r/grid.png").is_file());
    let plot = funnel(
        &["adversarial", "plot", "--runs", "r", "--out", "all.png"],
        dir.path(),
    );
    assert!(plot.status.success(), "{}", text(&plot));
    assert!(dir.path().join("all.png").is_file());
    // a config naming an unknown method is refused with the file named
    std::fs::write(
        dir.path().join("bad.toml"),
        "method = \"rimee\"\nenvs = [\"hopper\"]\nsteps_per_env = 1\n[eval]\nenv = \"hopper\"\n",
    )
    .expect("config");
    let bad = funnel(
        &["adversarial", "train", "--config", "bad.toml"],
        dir.path(),
    );
    assert!(!bad.status.success());
    assert!(text(&bad).contains("bad.toml"), "{}", text(&bad));
    // a study run without a method is refused, naming the field
    let bad = funnel(
        &[
            "adversarial",
            "train",
            "--config",
            "tiny.toml",
            "--out",
            "s",
        ],
        dir.path(),
    );
    assert!(!bad.status.success());
    assert!(text(&bad).contains("method"), "{}", text(&bad));
}
