//! Demo collection and the demo file: round trip, determinism and every bad-file error.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use funnel_envs::World;
use funnel_experts::demos::{CollectOptions, DemoError, DemoSet, FORMAT, collect};
use funnel_experts::make_expert;
use safetensors::tensor::{Dtype, TensorView};

fn world(id: &str) -> Arc<dyn World> {
    funnel_envs::load_shipped(id).unwrap_or_else(|e| panic!("{id}: {e}"))
}

fn demos(id: &str, n: usize, seed: u64) -> DemoSet {
    let w = world(id);
    let mut expert = make_expert(&w, "expert").expect("expert");
    collect(
        w.as_ref(),
        expert.as_mut(),
        n,
        seed,
        CollectOptions::default(),
        &|_| {},
    )
    .expect("collect")
}

fn noisy_demos(id: &str, n: usize, seed: u64, noise: f64) -> DemoSet {
    let w = world(id);
    let mut expert = make_expert(&w, "expert").expect("expert");
    let opts = CollectOptions {
        action_noise: noise,
        ..Default::default()
    };
    collect(w.as_ref(), expert.as_mut(), n, seed, opts, &|_| {}).expect("collect")
}

fn episode_actions(set: &DemoSet, e: i64) -> Vec<f32> {
    let d = set.meta.act_dim;
    (0..set.len())
        .filter(|&i| set.episode[i] == e)
        .flat_map(|i| set.act[i * d..(i + 1) * d].to_vec())
        .collect()
}

#[test]
fn action_noise_varies_fetch_demos_reproducibly() {
    // Fetch's S_0 is one state: without noise every demo is the same episode
    let plain = noisy_demos("fetch-push", 2, 0, 0.0);
    assert_eq!(episode_actions(&plain, 0), episode_actions(&plain, 1));
    assert_eq!(plain.meta.expert, "pusher");
    let noisy = noisy_demos("fetch-push", 2, 0, 0.1);
    assert_ne!(episode_actions(&noisy, 0), episode_actions(&noisy, 1));
    assert!(noisy.meta.expert.contains("0.1"), "{}", noisy.meta.expert);
    assert!(noisy.act.iter().all(|a| (-1.0..=1.0).contains(a)));
    let again = noisy_demos("fetch-push", 2, 0, 0.1);
    assert_eq!(noisy.act, again.act, "same seed, same demos");
    let other = noisy_demos("fetch-push", 2, 1, 0.1);
    assert_ne!(noisy.act, other.act, "another seed, other demos");
}

#[test]
fn noisy_demos_keep_the_experts_intended_actions_through_a_file() {
    let noisy = noisy_demos("point-umaze", 2, 3, 0.2);
    let intended = noisy
        .intended
        .clone()
        .expect("noisy demos keep the intended actions");
    assert_eq!(intended.len(), noisy.act.len());
    // the expert's own actions at the demo states, not the executed ones
    let w = world("point-umaze");
    let mut expert = make_expert(&w, "expert").expect("expert");
    let again = expert
        .act(&funnel_envs::Batch {
            rows: noisy.len(),
            cols: noisy.meta.obs_dim,
            data: noisy.obs.clone(),
        })
        .expect("act");
    assert_eq!(intended, again.data);
    let moved = intended
        .iter()
        .zip(&noisy.act)
        .filter(|(i, a)| i != a)
        .count();
    assert!(
        moved > noisy.act.len() / 2,
        "{moved} of {}",
        noisy.act.len()
    );
    use funnel_config::DemoLabels;
    assert_eq!(
        noisy.labels(DemoLabels::Intended).expect("kept"),
        &intended[..]
    );
    assert_eq!(
        noisy.labels(DemoLabels::Executed).expect("act"),
        &noisy.act[..]
    );
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("noisy.safetensors");
    noisy.save(&path).expect("save");
    assert_eq!(DemoSet::load(&path).expect("load"), noisy);
    // noise-free demos have nothing to keep, and say so when asked
    let plain = demos("point-umaze", 1, 3);
    assert!(plain.intended.is_none());
    let e = plain.labels(DemoLabels::Intended).expect_err("none kept");
    assert!(e.to_string().contains("action_noise"), "{e}");
}

#[test]
fn stop_at_success_ends_a_fetch_demo_at_its_first_success() {
    let w = world("fetch-pick-and-place");
    let mut expert = make_expert(&w, "expert").expect("expert");
    let opts = |stop_at_success| CollectOptions {
        action_noise: 0.1,
        stop_at_success,
    };
    let full = collect(w.as_ref(), expert.as_mut(), 1, 3, opts(false), &|_| {}).expect("full");
    let short = collect(w.as_ref(), expert.as_mut(), 1, 3, opts(true), &|_| {}).expect("short");
    let horizon = w.spec().horizon;
    assert_eq!(
        full.len(),
        horizon,
        "success is judged at the last step: all of it"
    );
    let k = short.len();
    assert!(k > 0 && k < horizon, "{k} steps");
    assert!(
        short.meta.expert.ends_with("stopped at the first success"),
        "{}",
        short.meta.expert
    );
    // the same episode up to there (same start, same noise stream), ending where it succeeds
    let (od, ad) = (short.meta.obs_dim, short.meta.act_dim);
    assert_eq!(short.obs, full.obs[..k * od]);
    assert_eq!(short.act, full.act[..k * ad]);
    assert_eq!(short.done.iter().filter(|d| **d).count(), 1);
    let mut env = w.make_env();
    env.reset(&w.sample_train_start(&mut funnel_core::seed::rng(0)));
    let hits: Vec<bool> = (0..k)
        .map(|t| env.step(&short.act[t * ad..(t + 1) * ad]).success)
        .collect();
    assert_eq!(hits.iter().position(|h| *h), Some(k - 1), "{hits:?}");
}

#[test]
fn bad_action_noise_is_refused() {
    let w = world("fetch-push");
    let mut expert = make_expert(&w, "expert").expect("expert");
    for bad in [-0.1, f64::NAN, f64::INFINITY] {
        let opts = CollectOptions {
            action_noise: bad,
            ..Default::default()
        };
        let err = collect(w.as_ref(), expert.as_mut(), 1, 0, opts, &|_| {}).expect_err("refused");
        assert!(matches!(err, DemoError::BadNoise(_)), "{err}");
    }
}

#[test]
fn collected_demos_are_successful_episodes() {
    let w = world("point-umaze");
    let set = demos("point-umaze", 5, 0);
    assert_eq!(set.meta.episodes, 5);
    assert_eq!(set.meta.env, "point-umaze");
    assert_eq!(set.meta.expert, "planner");
    assert_eq!(set.meta.config_hash, w.spec().config_hash);
    assert_eq!(set.obs.len(), set.len() * 7);
    assert_eq!(set.act.len(), set.len() * 2);
    assert_eq!(set.done.iter().filter(|d| **d).count(), 5);
    let task = w.maze_task().expect("maze");
    for i in 0..set.len() {
        // next_obs of a transition is the obs of the next one within an episode
        if !set.done[i] {
            assert_eq!(
                &set.next_obs[i * 7..(i + 1) * 7],
                &set.obs[(i + 1) * 7..(i + 2) * 7]
            );
        } else {
            let xy = [
                f64::from(set.next_obs[i * 7]),
                f64::from(set.next_obs[i * 7 + 1]),
            ];
            assert!(
                task.goal.contains(xy),
                "episode must end in the goal, ended at {xy:?}"
            );
        }
        assert!(set.act[i * 2..(i + 1) * 2].iter().all(|a| a.abs() <= 1.0));
    }
}

#[test]
fn same_seed_same_demos() {
    assert_eq!(
        demos("point-corridor7x7", 3, 4),
        demos("point-corridor7x7", 3, 4)
    );
    assert_ne!(
        demos("point-corridor7x7", 3, 4).obs,
        demos("point-corridor7x7", 3, 5).obs
    );
}

#[test]
fn round_trip_through_a_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("sub").join("umaze.safetensors");
    let set = demos("point-umaze", 3, 1);
    set.save(&path).expect("save");
    let back = DemoSet::load(&path).expect("load");
    assert_eq!(back, set);
    back.check_env(world("point-umaze").spec(), &path)
        .expect("valid for umaze");
    // no temp file left behind
    let names: Vec<_> = std::fs::read_dir(path.parent().expect("dir"))
        .expect("ls")
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

fn saved(dir: &Path) -> (PathBuf, DemoSet) {
    let path = dir.join("d.safetensors");
    let set = demos("point-umaze", 2, 2);
    set.save(&path).expect("save");
    (path, set)
}

#[test]
fn truncated_and_garbage_files_are_reported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (path, _) = saved(dir.path());
    let bytes = std::fs::read(&path).expect("read");
    for cut in [0, 5, 40, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).expect("write");
        match DemoSet::load(&path) {
            Err(DemoError::Corrupt { path: p, .. }) => assert_eq!(p, path),
            other => panic!("cut at {cut}: expected Corrupt, got {other:?}"),
        }
    }
    std::fs::write(&path, b"this is not a demo file at all, just text").expect("write");
    assert!(matches!(
        DemoSet::load(&path),
        Err(DemoError::Corrupt { .. })
    ));
    let missing = dir.path().join("nope.safetensors");
    assert!(matches!(
        DemoSet::load(&missing),
        Err(DemoError::Read { .. })
    ));
}

#[test]
fn wrong_env_and_dims_are_reported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (path, set) = saved(dir.path());
    let err = set
        .check_env(world("point-room5x11").spec(), &path)
        .expect_err("wrong env");
    assert!(matches!(err, DemoError::WrongEnv { .. }), "{err}");
    assert!(err.to_string().contains("point-umaze") && err.to_string().contains("point-room5x11"));
    let mut spec = world("point-umaze").spec().clone();
    spec.obs_dim = 30;
    let err = set.check_env(&spec, &path).expect_err("wrong dims");
    assert!(
        matches!(
            err,
            DemoError::WrongDims {
                what: "observation",
                expected: 30,
                found: 7,
                ..
            }
        ),
        "{err}"
    );
    let mut spec = world("point-umaze").spec().clone();
    spec.config_hash = "0000000000000000".into();
    assert!(matches!(
        set.check_env(&spec, &path),
        Err(DemoError::WrongConfig { .. })
    ));
}

/// Writes a file with the given tensors and metadata (to forge broken demo files).
fn forge(path: &Path, tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)>, meta: &[(&str, &str)]) {
    let views: Vec<(&str, TensorView)> = tensors
        .iter()
        .map(|(n, d, s, b)| (*n, TensorView::new(*d, s.clone(), b).expect("view")))
        .collect();
    let info = meta
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    std::fs::write(
        path,
        safetensors::serialize(views, Some(info)).expect("serialize"),
    )
    .expect("write");
}

fn good_meta(n_episodes: &str) -> Vec<(&'static str, String)> {
    vec![
        ("format", FORMAT.to_string()),
        ("env", "point-umaze".into()),
        ("config_hash", "x".into()),
        ("seed", "0".into()),
        ("expert", "planner".into()),
        ("code_version", "test".into()),
        ("obs_dim", "7".into()),
        ("act_dim", "2".into()),
        ("episodes", n_episodes.into()),
    ]
}

fn f32s(n: usize) -> Vec<u8> {
    (0..n)
        .flat_map(|i| (i as f32 * 0.01).to_le_bytes())
        .collect()
}

#[test]
fn malformed_contents_are_reported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("f.safetensors");
    let n = 3;
    let ok = || {
        vec![
            ("obs", Dtype::F32, vec![n, 7], f32s(n * 7)),
            ("act", Dtype::F32, vec![n, 2], f32s(n * 2)),
            ("next_obs", Dtype::F32, vec![n, 7], f32s(n * 7)),
            ("done", Dtype::U8, vec![n], vec![0, 0, 1]),
            (
                "episode",
                Dtype::I64,
                vec![n],
                [0i64, 0, 0].iter().flat_map(|e| e.to_le_bytes()).collect(),
            ),
        ]
    };
    let meta = good_meta("1");
    let meta_ref: Vec<(&str, &str)> = meta.iter().map(|(k, v)| (*k, v.as_str())).collect();
    forge(&path, ok(), &meta_ref);
    DemoSet::load(&path).expect("the forged baseline is valid");

    // missing tensor
    let mut t = ok();
    t.retain(|x| x.0 != "act");
    forge(&path, t, &meta_ref);
    assert!(
        matches!(DemoSet::load(&path), Err(DemoError::MissingTensor { ref name, .. }) if name == "act")
    );
    // wrong dtype
    let mut t = ok();
    t[3] = ("done", Dtype::F32, vec![n], f32s(n));
    forge(&path, t, &meta_ref);
    assert!(
        matches!(DemoSet::load(&path), Err(DemoError::WrongDtype { ref name, .. }) if name == "done")
    );
    // wrong width vs metadata
    let mut t = ok();
    t[1] = ("act", Dtype::F32, vec![n, 3], f32s(n * 3));
    forge(&path, t, &meta_ref);
    let err = DemoSet::load(&path).expect_err("wrong width");
    assert!(
        matches!(err, DemoError::WrongShape { ref name, .. } if name == "act"),
        "{err}"
    );
    assert!(err.to_string().contains("[n, 2]"), "{err}");
    // row counts disagree
    let mut t = ok();
    t[2] = ("next_obs", Dtype::F32, vec![n - 1, 7], f32s((n - 1) * 7));
    forge(&path, t, &meta_ref);
    assert!(
        matches!(DemoSet::load(&path), Err(DemoError::WrongShape { ref name, .. }) if name == "next_obs")
    );
    // metadata missing / malformed / unsupported format
    for (key, value) in [
        ("env", None),
        ("seed", Some("minus one")),
        ("format", Some("other/9")),
    ] {
        let meta: Vec<(&str, &str)> = meta_ref
            .iter()
            .filter(|(k, _)| *k != key)
            .copied()
            .chain(value.map(|v| (key, v)))
            .collect();
        forge(&path, ok(), &meta);
        let err = DemoSet::load(&path).expect_err("bad metadata");
        assert!(
            matches!(err, DemoError::Metadata { key: ref k, .. } if k == key),
            "{key}: {err}"
        );
    }
    // episode bookkeeping disagrees with the metadata
    let meta2 = good_meta("2");
    let meta2: Vec<(&str, &str)> = meta2.iter().map(|(k, v)| (*k, v.as_str())).collect();
    forge(&path, ok(), &meta2);
    assert!(matches!(
        DemoSet::load(&path),
        Err(DemoError::Inconsistent { .. })
    ));
    // last transition not ending an episode
    let mut t = ok();
    t[3] = ("done", Dtype::U8, vec![n], vec![0, 0, 0]);
    forge(&path, t, &meta_ref);
    assert!(matches!(
        DemoSet::load(&path),
        Err(DemoError::Inconsistent { .. })
    ));
    // non-finite values
    let mut t = ok();
    let mut obs = f32s(n * 7);
    obs[..4].copy_from_slice(&f32::NAN.to_le_bytes());
    t[0] = ("obs", Dtype::F32, vec![n, 7], obs);
    forge(&path, t, &meta_ref);
    assert!(matches!(
        DemoSet::load(&path),
        Err(DemoError::Inconsistent { .. })
    ));
}

#[test]
fn stats_count_episodes_and_summarise_each_action_dimension() {
    let mut set = demos("point-umaze", 3, 0);
    let stats = set.stats().expect("stats");
    assert_eq!(stats.lengths.len(), 3);
    assert_eq!(stats.lengths.iter().sum::<usize>(), set.len());
    assert_eq!(stats.actions.len(), set.meta.act_dim);
    // a hand-made action column: 1, -1, 0.5, 0.5 (then the rest)
    let d = set.meta.act_dim;
    set.act.truncate(4 * d);
    set.done.truncate(4);
    set.episode = vec![0, 0, 1, 1];
    for (i, a) in [1.0f32, -1.0, 0.5, 0.5].into_iter().enumerate() {
        set.act[i * d] = a;
    }
    let s = set.stats().expect("stats");
    assert_eq!(s.lengths, [2, 2]);
    let a0 = &s.actions[0];
    assert!((a0.mean - 0.25).abs() < 1e-9, "{a0:?}");
    assert!((a0.mean_abs - 0.75).abs() < 1e-9, "{a0:?}");
    assert!((a0.at_bound - 0.5).abs() < 1e-9, "{a0:?}");
    assert_eq!((a0.min, a0.max), (-1.0, 1.0));
    let var: f64 = [0.75f64, -1.25, 0.25, 0.25]
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        / 4.0;
    assert!((a0.std - var.sqrt()).abs() < 1e-9, "{a0:?}");
    set.act.clear();
    set.done.clear();
    set.episode.clear();
    assert_eq!(set.stats(), None);
}
