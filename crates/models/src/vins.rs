//! The networks of VINS (Luo et al. 2020): a value net with LayerNorm, a dynamics net that
//! predicts the normalised state delta, and the normaliser both use.

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::{Activation, mlp};

/// Per-dimension standardisation fitted on data: `clamp((x - mean) / max(std, eps), -clip, clip)`.
#[derive(Debug)]
pub struct Normalizer {
    pub mean: Tensor,
    pub std: Tensor,
    pub clip: Option<f64>,
}

impl Normalizer {
    /// Fits on the rows of `data` (population std floored at 1e-6).
    pub fn fit(data: &Tensor, clip: Option<f64>) -> Self {
        let mean = data.mean_dim([0i64].as_slice(), true, Kind::Float);
        let std = data.std_dim([0i64].as_slice(), false, true).clamp_min(1e-6);
        Self { mean, std, clip }
    }

    pub fn transform(&self, x: &Tensor) -> Tensor {
        let z = (x - &self.mean) / &self.std;
        match self.clip {
            Some(c) => z.clamp(-c, c),
            None => z,
        }
    }

    pub fn inverse(&self, z: &Tensor) -> Tensor {
        &self.mean + &self.std * z
    }
}

/// V(s): `[256, 256]` hidden layers, each Linear -> LayerNorm -> ReLU, then a linear output.
#[derive(Debug)]
pub struct ValueNet {
    seq: nn::Sequential,
}

impl ValueNet {
    pub fn new(path: &nn::Path, obs_dim: i64, hidden: &[i64]) -> Self {
        let mut seq = nn::seq();
        let mut width = obs_dim;
        for (i, &h) in hidden.iter().enumerate() {
            seq = seq
                .add(nn::linear(
                    path / format!("l{i}"),
                    width,
                    h,
                    Default::default(),
                ))
                .add(nn::layer_norm(
                    path / format!("ln{i}"),
                    vec![h],
                    Default::default(),
                ))
                .add_fn(|x| x.relu());
            width = h;
        }
        Self {
            seq: seq.add(nn::linear(
                path / format!("l{}", hidden.len()),
                width,
                1,
                Default::default(),
            )),
        }
    }

    /// `[rows]` values of already-normalised inputs.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.seq.forward(x).squeeze_dim(1)
    }
}

/// f(s, a): an MLP on `[s, a]` predicting the normalised delta `s' - s`.
#[derive(Debug)]
pub struct DeltaNet {
    seq: nn::Sequential,
}

impl DeltaNet {
    pub fn new(path: &nn::Path, obs_dim: i64, act_dim: i64, hidden: &[i64]) -> Self {
        Self {
            seq: mlp(path, obs_dim + act_dim, hidden, obs_dim, Activation::Relu),
        }
    }

    /// The normalised delta for each `(s, a)` row.
    pub fn forward(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        self.seq.forward(&Tensor::cat(&[obs, act], 1))
    }
}
