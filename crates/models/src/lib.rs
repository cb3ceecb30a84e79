//! Neural networks of funnel, on libtorch through `tch` (CPU).
//!
//! * [`mlp`]: the MLP builder every network is made of.
//! * [`policy`]: the policy network with its `deterministic` (tanh + MSE) or `gaussian`
//!   (diagonal, negative log-likelihood) head.
//! * [`prob`]: the probabilistic net (mean + soft-bounded log-variance) and its loss.
//! * [`dynamics`]: the backwards model B = B_A * B_S and the forwards model, trained to
//!   convergence with holdout early stopping.
//! * [`dense`]: a copy of an MLP for acting, forward passes in plain Rust.
//! * [`checkpoint`]: var stores saved as safetensors with metadata, loadable from Python.
//! * [`vins`]: the value net, dynamics net and normaliser of the VINS baseline.
//! * [`random`]: seeded initialisation and noise (never libtorch's global generator).
//! * [`speed`]: the matmul rate benchmarks set their rates against.
//!
//! Invariant: this crate never steps an environment.

pub mod adam;
pub mod checkpoint;
pub mod dense;
pub mod dynamics;
pub mod policy;
pub mod prob;
pub mod random;
pub mod recurrent;
pub mod speed;
pub mod tensor;
pub mod vins;

use tch::nn::{self, Module};

/// Hidden-layer nonlinearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Relu,
    Tanh,
}

/// A multi-layer perceptron: `input -> hidden[0] -> ... -> output`, with `activation` after
/// every hidden layer and none after the output layer. Parameters live under `path`.
pub fn mlp(
    path: &nn::Path,
    input: i64,
    hidden: &[i64],
    output: i64,
    activation: Activation,
) -> nn::Sequential {
    let mut seq = nn::seq();
    let mut width = input;
    for (i, &h) in hidden.iter().enumerate() {
        seq = seq.add(nn::linear(
            path / format!("l{i}"),
            width,
            h,
            Default::default(),
        ));
        seq = match activation {
            Activation::Relu => seq.add_fn(|x| x.relu()),
            Activation::Tanh => seq.add_fn(|x| x.tanh()),
        };
        width = h;
    }
    seq.add(nn::linear(
        path / format!("l{}", hidden.len()),
        width,
        output,
        Default::default(),
    ))
}

/// Number of scalar parameters in a var store.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum()
}

/// Runs `net` on a `[rows, cols]` batch of `f32` values and returns the flat output.
pub fn forward_f32(
    net: &impl Module,
    rows: usize,
    cols: usize,
    data: &[f32],
) -> Result<(Vec<f32>, usize), tch::TchError> {
    let x = tch::Tensor::from_slice(data).f_reshape([rows as i64, cols as i64])?;
    let y = tch::no_grad(|| net.forward(&x));
    let width = y.size().last().copied().unwrap_or(0) as usize;
    let out = Vec::<f32>::try_from(y.f_flatten(0, -1)?)?;
    Ok((out, width))
}

/// Caps the intra-op threads torch uses in this process (a worker that shares a machine with
/// others sets this to its share of the cores).
pub fn set_torch_threads(n: usize) {
    tch::set_num_threads(n.clamp(1, i32::MAX as usize) as i32);
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind, nn::OptimizerConfig};

    #[test]
    fn mlp_shapes_and_parameter_count() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = mlp(&vs.root(), 7, &[256, 256, 256], 2, Activation::Relu);
        // (7*256 + 256) + 2 * (256*256 + 256) + (256*2 + 2)
        assert_eq!(
            parameter_count(&vs),
            7 * 256 + 256 + 2 * (256 * 256 + 256) + 256 * 2 + 2
        );
        let (out, width) = forward_f32(&net, 5, 7, &[0.5; 35]).expect("forward");
        assert_eq!((out.len(), width), (10, 2));
    }

    #[test]
    fn same_seed_same_init_and_training_reduces_loss() {
        let run = |seed: u64| {
            let mut rng = funnel_core::seed::rng(seed);
            let vs = nn::VarStore::new(Device::Cpu);
            let net = mlp(&vs.root(), 3, &[32, 32], 1, Activation::Tanh);
            crate::random::init_var_store(&vs, &mut rng);
            let mut opt = nn::Adam::default().build(&vs, 1e-2).expect("adam");
            let x = crate::random::uniform(&mut rng, &[64, 3], 0.0, 1.0);
            let y = x.sum_dim_intlist([1i64].as_slice(), true, Kind::Float);
            let mut losses = Vec::new();
            for _ in 0..200 {
                let loss = net.forward(&x).mse_loss(&y, tch::Reduction::Mean);
                opt.backward_step(&loss);
                losses.push(loss.double_value(&[]));
            }
            losses
        };
        let a = run(1);
        assert_eq!(a, run(1), "same seed, same losses");
        assert_ne!(a, run(2));
        assert!(
            a[199] < 0.1 * a[0],
            "fitting a sum must cut the loss tenfold: {} -> {}",
            a[0],
            a[199]
        );
    }
}
