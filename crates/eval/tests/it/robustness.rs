//! Robustness evaluation: the expert meets its bar, starts are paired, one actor call per
//! step, counts are honest, plots are written.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use funnel_envs::{ActError, Actor, Batch, World};
use funnel_eval::robustness::{robust_starts, train_starts};
use funnel_eval::{EvalConfig, evaluate, plot};
use funnel_experts::make_expert;

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

/// The full evaluation of envs.md/evaluation.md: 100 S_0 trials, 100 trials per cell.
#[test]
fn expert_meets_the_bar_on_all_three_mazes() {
    for id in ["point-umaze", "point-room5x11", "point-corridor7x7"] {
        let w = world(id);
        let mut expert = make_expert(&w, "expert").expect("expert");
        let report =
            evaluate(w.as_ref(), expert.as_mut(), &EvalConfig::new(7), &|_| {}).expect("eval");
        assert_eq!(report.in_distribution.trials, 100);
        assert_eq!(
            report.robustness.trials,
            100 * w.robust_groups().len() as u64
        );
        assert!(
            report.in_distribution.rate >= 0.99,
            "{id}: expert S_0 success {}",
            report.in_distribution.rate
        );
        assert!(
            report.robustness.rate >= 0.95,
            "{id}: expert robustness {}\n{}",
            report.robustness.rate,
            report.table()
        );
    }
}

/// Does nothing: succeeds only from starts already in the goal.
struct Still;

impl Actor for Still {
    fn name(&self) -> &str {
        "still"
    }
    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        Ok(Batch::zeros(obs.rows, 2))
    }
}

#[test]
fn counts_follow_first_hit_success() {
    let w = world("point-umaze");
    let cfg = EvalConfig {
        trials_per_group: 40,
        in_distribution_trials: 30,
        ..EvalConfig::new(3)
    };
    let report = evaluate(w.as_ref(), &mut Still, &cfg, &|_| {}).expect("eval");
    assert_eq!(report.in_distribution.successes, 0);
    let task = w.maze_task().expect("maze");
    for (g, group) in report.groups.iter().enumerate() {
        // the still agent succeeds exactly on the starts that lie in the goal region
        let in_goal = robust_starts(w.as_ref(), &cfg, g)
            .iter()
            .filter(|s| task.goal.contains([s.qpos[0], s.qpos[1]]))
            .count() as u64;
        assert_eq!(group.counts.successes, in_goal, "{}", group.label);
        assert_eq!(group.counts.trials, 40);
    }
    let goal_cell = report
        .groups
        .iter()
        .find(|g| g.cell == Some((5, 1)))
        .expect("goal cell");
    assert!(goal_cell.counts.successes > 0 && goal_cell.counts.successes < 40);
    // a still agent that never reaches the goal runs the full horizon
    let expected_steps: u64 = 400 * (report.episodes - report.robustness.successes);
    assert_eq!(report.env_steps, expected_steps);
    let mean: f64 = report.groups.iter().map(|g| g.counts.rate).sum::<f64>() / 13.0;
    assert!((report.robustness.rate - mean).abs() < 1e-12);
}

#[test]
fn starts_depend_only_on_the_eval_seed() {
    let w = world("point-room5x11");
    let a = EvalConfig::new(10);
    assert_eq!(train_starts(w.as_ref(), &a), train_starts(w.as_ref(), &a));
    assert_eq!(
        robust_starts(w.as_ref(), &a, 7),
        robust_starts(w.as_ref(), &a, 7)
    );
    assert_ne!(
        robust_starts(w.as_ref(), &a, 7),
        robust_starts(w.as_ref(), &a, 8)
    );
    assert_ne!(
        train_starts(w.as_ref(), &a),
        train_starts(w.as_ref(), &EvalConfig::new(11))
    );
    // fewer trials = a prefix of the same draws (paired across budgets too)
    let small = EvalConfig {
        trials_per_group: 10,
        ..a
    };
    assert_eq!(
        robust_starts(w.as_ref(), &small, 7)[..],
        robust_starts(w.as_ref(), &a, 7)[..10]
    );
}

/// Records the first observation it is shown in each call, and counts calls and rows.
struct Recorder {
    inner: Box<dyn Actor>,
    calls: Arc<AtomicUsize>,
    rows: Arc<Mutex<Vec<usize>>>,
}

impl Actor for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        self.rows.lock().map_err(|e| e.to_string())?.push(obs.rows);
        self.inner.act(obs)
    }
}

#[test]
fn one_batched_actor_call_per_step() {
    let w = world("point-corridor7x7");
    let calls = Arc::new(AtomicUsize::new(0));
    let rows = Arc::new(Mutex::new(Vec::new()));
    let mut actor = Recorder {
        inner: make_expert(&w, "expert").expect("expert"),
        calls: calls.clone(),
        rows: rows.clone(),
    };
    let cfg = EvalConfig {
        trials_per_group: 5,
        in_distribution_trials: 5,
        ..EvalConfig::new(1)
    };
    let report = evaluate(w.as_ref(), &mut actor, &cfg, &|_| {}).expect("eval");
    let rows = rows.lock().expect("lock").clone();
    // every call batches all live episodes: the first call sees all of them, the number of
    // live episodes never grows, and the total rows equal the env steps taken
    assert_eq!(rows[0] as u64, report.episodes - count_start_hits(&w, &cfg));
    assert!(rows.windows(2).all(|p| p[1] <= p[0]));
    assert_eq!(rows.iter().sum::<usize>() as u64, report.env_steps);
    assert!(calls.load(Ordering::SeqCst) <= w.spec().horizon);
}

fn count_start_hits(w: &Arc<dyn World>, cfg: &EvalConfig) -> u64 {
    let task = w.maze_task().expect("maze");
    let mut starts = train_starts(w.as_ref(), cfg);
    for g in 0..w.robust_groups().len() {
        starts.extend(robust_starts(w.as_ref(), cfg, g));
    }
    starts
        .iter()
        .filter(|s| task.goal.contains([s.qpos[0], s.qpos[1]]))
        .count() as u64
}

#[test]
fn heat_map_is_a_png_of_the_maze() {
    let w = world("point-umaze");
    let cfg = EvalConfig {
        trials_per_group: 4,
        in_distribution_trials: 4,
        ..EvalConfig::new(0)
    };
    let report = evaluate(w.as_ref(), &mut Still, &cfg, &|_| {}).expect("eval");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("map.png");
    plot::maze_heatmap(w.maze_task().expect("maze"), &report, &path).expect("plot");
    let bytes = std::fs::read(&path).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let width = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
    let height = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
    assert!(width >= 5 * 56 && height >= 7 * 56, "{width}x{height}");
    assert_eq!(
        std::fs::read_dir(dir.path()).expect("ls").count(),
        1,
        "no temp file left"
    );
    // colours: 0 -> red, 1 -> green
    let (r0, r1) = (plot::rate_color(0.0), plot::rate_color(1.0));
    assert!(r0.0 > 200 && r0.1 < 80 && r1.1 > 140 && r1.0 < 50);
}

#[test]
fn report_serialises_to_json_and_back() {
    let w = world("point-umaze");
    let cfg = EvalConfig {
        trials_per_group: 3,
        in_distribution_trials: 3,
        ..EvalConfig::new(0)
    };
    let report = evaluate(w.as_ref(), &mut Still, &cfg, &|_| {}).expect("eval");
    let json = serde_json::to_string(&report).expect("json");
    let back: funnel_eval::EvalReport = serde_json::from_str(&json).expect("parse");
    assert_eq!(back, report);
    let table = report.table();
    assert!(
        table.contains("in-distribution") && table.contains("robustness"),
        "{table}"
    );
}

/// The picker, except that it opens its fingers from step 35 on (the block has been at the
/// goal since about step 20 and then falls).
struct LetsGo {
    inner: Box<dyn Actor>,
    calls: usize,
}

impl Actor for LetsGo {
    fn name(&self) -> &str {
        "lets-go"
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        let mut out = self.inner.act(obs)?;
        self.calls += 1;
        if self.calls > 35 {
            for r in 0..out.rows {
                out.row_mut(r).copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
            }
        }
        Ok(out)
    }
}

/// On Fetch (success judged at step 50) the report also counts the trials that reached the
/// goal at any step; on the mazes (first-hit success) that would be the same number, so
/// there is none.
#[test]
fn reached_counts_the_goal_at_any_step_where_success_is_judged_at_the_end() {
    let w = world("fetch-pick-and-place");
    let cfg = EvalConfig {
        trials_per_group: 4,
        in_distribution_trials: 2,
        ..EvalConfig::new(3)
    };
    let mut expert = make_expert(&w, "expert").expect("expert");
    let held = evaluate(w.as_ref(), expert.as_mut(), &cfg, &|_| {}).expect("eval");
    let reached = held.reached.as_ref().expect("Fetch reports reached");
    assert_eq!(held.in_distribution.successes, 2);
    assert_eq!(reached.in_distribution.successes, 2);
    assert_eq!(reached.robustness.trials, 4);
    assert!(reached.robustness.successes >= held.robustness.successes);

    let mut dropper = LetsGo {
        inner: make_expert(&w, "expert").expect("expert"),
        calls: 0,
    };
    let dropped = evaluate(w.as_ref(), &mut dropper, &cfg, &|_| {}).expect("eval");
    let reached = dropped.reached.as_ref().expect("reached");
    assert_eq!(dropped.in_distribution.successes, 0, "the block fell");
    assert_eq!(reached.in_distribution.successes, 2, "it was at the goal");
    let json = serde_json::to_string(&dropped).expect("json");
    assert!(json.contains("\"reached\""), "{json}");
    let table = dropped.table();
    let line = |name: &str| {
        table
            .lines()
            .find(|l| l.trim_start().starts_with(name))
            .unwrap_or_else(|| panic!("no '{name}' line in:\n{table}"))
            .to_string()
    };
    assert!(line("in-distribution").ends_with(" 0/2"), "{table}");
    assert!(line("reached, S_0").ends_with(" 2/2"), "{table}");
    assert!(
        line("reached, S_R").ends_with(&format!(" {}/4", reached.robustness.successes)),
        "{table}"
    );

    let maze = world("point-umaze");
    let mut expert = make_expert(&maze, "expert").expect("expert");
    let cfg = EvalConfig {
        trials_per_group: 1,
        in_distribution_trials: 1,
        ..EvalConfig::new(3)
    };
    let r = evaluate(maze.as_ref(), expert.as_mut(), &cfg, &|_| {}).expect("eval");
    assert!(r.reached.is_none());
    assert!(!serde_json::to_string(&r).expect("json").contains("reached"));
    assert!(!r.table().contains("reached"), "{}", r.table());
}
