//! The dynamics models recover known dynamics; checkpoints round-trip.

use std::collections::BTreeMap;

use funnel_core::seed;
use funnel_models::checkpoint;
use funnel_models::dynamics::{
    BackwardModel, ForwardModel, ModelTrainConfig, StateBounds, Transitions,
};
use funnel_models::random::uniform;
use funnel_models::tensor::to_vec;
use tch::{Kind, Tensor};

/// s' = 0.9 s + 0.1 [a, -a]: the reverse dynamics s = (s' - 0.1 [a, -a]) / 0.9 is linear.
fn linear_data(n: i64, seed_value: u64) -> Transitions {
    let mut rng = seed::rng(seed_value);
    let obs = uniform(&mut rng, &[n, 2], -1.0, 1.0);
    let act = uniform(&mut rng, &[n, 1], -1.0, 1.0);
    let push = Tensor::cat(&[&act, &(-&act)], 1) * 0.1;
    let next_obs = &obs * 0.9 + push;
    Transitions { obs, act, next_obs }
}

fn small_cfg() -> ModelTrainConfig {
    ModelTrainConfig {
        hidden: vec![64, 64, 64],
        batch_size: 128,
        max_passes: 300,
        ..Default::default()
    }
}

fn bounds() -> StateBounds {
    StateBounds::new(&[-10.0, -10.0], &[10.0, 10.0])
}

#[test]
fn backward_model_recovers_linear_reverse_dynamics() {
    let data = linear_data(2000, 0);
    let mut rng = seed::rng(0);
    let mut model = BackwardModel::new(2, 1, bounds(), &small_cfg(), &mut rng).expect("model");
    let log = model.fit(&data, &mut rng).expect("fit");
    assert!(
        log.passes >= 5 && log.passes < 300,
        "converged after {} passes",
        log.passes
    );
    let test = linear_data(500, 100);
    let (mu, lv) = tch::no_grad(|| model.state_dist(&test.next_obs, &test.act));
    let predicted_prev = &test.next_obs + mu;
    let err = (predicted_prev - &test.obs)
        .abs()
        .mean(Kind::Float)
        .double_value(&[]);
    assert!(
        err < 0.02,
        "mean abs error of the recovered previous state: {err}"
    );
    let std = lv.exp().sqrt().mean(Kind::Float).double_value(&[]);
    assert!(
        std < 0.05,
        "a deterministic system should give a small predicted std, got {std}"
    );
    // B_A: actions are uniform given s'; the mean stays inside the action bounds
    let (amu, _) = tch::no_grad(|| model.action_dist(&test.next_obs));
    assert!(amu.abs().max().double_value(&[]) <= 1.0);
}

#[test]
fn forward_model_recovers_linear_dynamics() {
    let data = linear_data(2000, 1);
    let mut rng = seed::rng(1);
    let mut model = ForwardModel::new(2, 1, bounds(), &small_cfg(), &mut rng).expect("model");
    model.fit(&data, &mut rng).expect("fit");
    let test = linear_data(500, 101);
    let (mu, _) = tch::no_grad(|| model.state_dist(&test.obs, &test.act));
    let err = (&test.obs + mu - &test.next_obs)
        .abs()
        .mean(Kind::Float)
        .double_value(&[]);
    assert!(err < 0.02, "forward prediction error {err}");
}

#[test]
fn predicted_states_respect_the_bounds() {
    let data = linear_data(500, 2);
    let tight = StateBounds::new(&[-0.5, -0.5], &[0.5, 0.5]);
    let model = BackwardModel::new(2, 1, tight, &small_cfg(), &mut seed::rng(2)).expect("model");
    let (mu, _) = tch::no_grad(|| model.state_dist(&(&data.next_obs * 0.4), &data.act));
    let prev = &data.next_obs * 0.4 + mu;
    assert!(prev.abs().max().double_value(&[]) <= 0.5 + 1e-6);
}

#[test]
fn checkpoint_round_trip_and_mismatch() {
    let a = BackwardModel::new(2, 1, bounds(), &small_cfg(), &mut seed::rng(3)).expect("a");
    let mut b = BackwardModel::new(2, 1, bounds(), &small_cfg(), &mut seed::rng(4)).expect("b");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("model.safetensors");
    let meta = BTreeMap::from([("env".to_string(), "point-umaze".to_string())]);
    checkpoint::save(&a.vs, &path, &meta).expect("save");
    let x = uniform(&mut seed::rng(5), &[4, 2], 0.0, 1.0);
    let before = to_vec(&tch::no_grad(|| b.action_dist(&x).0));
    let back = checkpoint::load(&mut b.vs, &path).expect("load");
    assert_eq!(back.get("env").map(String::as_str), Some("point-umaze"));
    let (xa, xb) = (
        to_vec(&tch::no_grad(|| a.action_dist(&x).0)),
        to_vec(&tch::no_grad(|| b.action_dist(&x).0)),
    );
    assert_eq!(xa, xb, "loaded weights give the same outputs");
    assert_ne!(before, xb);
    // a different architecture is refused with the variable named
    let mut other = BackwardModel::new(
        2,
        1,
        bounds(),
        &ModelTrainConfig {
            hidden: vec![8],
            ..small_cfg()
        },
        &mut seed::rng(6),
    )
    .expect("other");
    let err = checkpoint::load(&mut other.vs, &path).expect_err("mismatch");
    assert!(err.to_string().contains("does not match"), "{err}");
    std::fs::write(&path, b"garbage").expect("write");
    assert!(checkpoint::load(&mut b.vs, &path).is_err());
}

#[test]
fn repeat_makes_a_pass_go_over_copies_of_every_row() {
    use std::cell::RefCell;
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let w = vs.root().zeros("w", &[1]);
    let mut opt = funnel_models::adam::Adam::new(&vs, 1e-2, 0.0);
    let (trained, held) = (RefCell::new(Vec::new()), RefCell::new(Vec::new()));
    let cfg = ModelTrainConfig {
        batch_size: 16,
        max_passes: 1,
        repeat: 10,
        ..Default::default()
    };
    let log = funnel_models::dynamics::fit_to_convergence(
        50,
        &cfg,
        &mut seed::rng(1),
        &mut opt,
        "toy",
        |rows| {
            trained.borrow_mut().extend_from_slice(rows);
            (&w - 1.0).square().sum(Kind::Float)
        },
        |rows| {
            held.borrow_mut().extend_from_slice(rows);
            1.0
        },
    )
    .expect("fit");
    // 500 copies: 100 held out, 400 trained on in batches of 16
    assert_eq!(log.grad_steps, 25);
    assert_eq!((trained.borrow().len(), held.borrow().len()), (400, 100));
    let mut counts = [0usize; 50];
    for &r in trained.borrow().iter().chain(held.borrow().iter()) {
        counts[r] += 1;
    }
    assert!(counts.iter().all(|&c| c == 10), "{counts:?}");
}

/// The train/holdout split is over the copies (the reference's replay buffer): 9 transitions
/// held 10 times can be trained on, 9 held once cannot, and the error says why.
#[test]
fn too_few_rows_is_an_error_counted_over_the_copies() {
    let vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let w = vs.root().zeros("w", &[1]);
    let fit = |repeat: usize| {
        let mut opt = funnel_models::adam::Adam::new(&vs, 1e-2, 0.0);
        let cfg = ModelTrainConfig {
            max_passes: 2,
            repeat,
            ..Default::default()
        };
        funnel_models::dynamics::fit_to_convergence(
            9,
            &cfg,
            &mut seed::rng(1),
            &mut opt,
            "backward model",
            |_| (&w - 1.0).square().sum(Kind::Float),
            |_| 1.0,
        )
    };
    let err = fit(1).expect_err("9 rows");
    assert!(
        err.to_string()
            .contains("backward model on 9 transitions (1 copies of each): its train/holdout split needs at least 10 rows"),
        "{err}"
    );
    assert_eq!(fit(10).expect("90 rows").passes, 2);
}
