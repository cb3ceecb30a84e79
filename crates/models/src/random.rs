//! Randomness for networks without libtorch's process-global generator.
//!
//! libtorch has one generator per process, shared by every thread, so two trainings (or two
//! tests) running at once would disturb each other's draws. funnel therefore draws every
//! random number of a run from its own seeded [`Rng`] and hands the values to libtorch:
//! weight initialisation ([`init_var_store`]) and sampling noise ([`normal`], [`uniform`]).

use funnel_core::seed::Rng;
use rand::Rng as _;
use rand_distr::StandardNormal;
use tch::Tensor;
use tch::nn::VarStore;

/// A tensor of standard normal draws.
pub fn normal(rng: &mut Rng, shape: &[i64]) -> Tensor {
    let n: i64 = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Tensor::from_slice(&v).view(shape)
}

/// A tensor of U(lo, hi) draws.
pub fn uniform(rng: &mut Rng, shape: &[i64], lo: f32, hi: f32) -> Tensor {
    let n: i64 = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(lo..hi)).collect();
    Tensor::from_slice(&v).view(shape)
}

/// Re-initialises every linear layer of `vs` like PyTorch's default (weights and biases
/// U(-1/sqrt(fan_in), 1/sqrt(fan_in))), drawing from `rng` in the order of the variable names.
/// Variables that are not `*.weight`/`*.bias` of a linear layer keep their initial values.
pub fn init_var_store(vs: &VarStore, rng: &mut Rng) {
    let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    let fan_in = |prefix: &str| {
        vars.iter()
            .find(|(n, _)| n == &format!("{prefix}.weight"))
            .and_then(|(_, w)| w.size().get(1).copied())
    };
    let mut updates = Vec::new();
    for (name, var) in &vars {
        let (prefix, kind) = match name.rsplit_once('.') {
            Some(p) => p,
            None => continue,
        };
        if !matches!(kind, "weight" | "bias") {
            continue;
        }
        let Some(fan) = fan_in(prefix) else { continue };
        let bound = 1.0 / (fan as f32).sqrt();
        updates.push((
            var.shallow_clone(),
            uniform(rng, &var.size(), -bound, bound),
        ));
    }
    tch::no_grad(|| {
        for (mut var, value) in updates {
            var.copy_(&value);
        }
    });
}

/// A `[rows, cols]` matrix with orthonormal rows or columns, times `gain`, as
/// `torch.nn.init.orthogonal_` makes it (the Q of a QR decomposition of a standard normal
/// matrix, its signs fixed by R's diagonal), drawn from `rng`.
pub fn orthogonal(rng: &mut Rng, rows: i64, cols: i64, gain: f64) -> Tensor {
    let tall = rows >= cols;
    let (r, c) = if tall { (rows, cols) } else { (cols, rows) };
    let a = normal(rng, &[r, c]).to_kind(tch::Kind::Double);
    let (q, upper) = Tensor::linalg_qr(&a, "reduced");
    let q = q * upper.diagonal(0, 0, 1).sign().unsqueeze(0);
    let q = if tall { q } else { q.tr() };
    (q * gain).to_kind(tch::Kind::Float).contiguous()
}
