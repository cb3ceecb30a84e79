//! A copy of an MLP's weights for acting: forward passes in plain Rust, without libtorch's
//! cost per operation. For the small nets of RL, stepped one observation (or a few) at a
//! time, that cost is most of a forward pass: a 2x64 tanh net does about 5k multiply-adds,
//! a few microseconds here, against tens of microseconds for the seven or so libtorch calls.
//! The copy is taken after each update ([`DenseNet::refresh`]); training stays in libtorch.
//!
//! The sums run in a fixed order (eight partial sums per dot product), so a forward pass
//! gives the same bits for the same weights on every machine; they are not the bits of
//! libtorch's matmul.

use tch::nn::VarStore;

use crate::Activation;

#[derive(Debug, Clone)]
struct Layer {
    /// `[out, in]`, row-major (libtorch's `nn::linear` layout).
    weight: Vec<f32>,
    bias: Vec<f32>,
    inputs: usize,
    outputs: usize,
}

/// The layers `<prefix>.l0` .. `<prefix>.l<n>` of a var store (as [`crate::mlp`] names
/// them), with `activation` after every layer but the last.
#[derive(Debug, Clone)]
pub struct DenseNet {
    prefix: String,
    layers: Vec<Layer>,
    activation: Activation,
}

/// The var store has no MLP under the prefix, or its layers do not chain.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no MLP `{prefix}.l0..` in the var store: {message}")]
pub struct DenseNetError {
    pub prefix: String,
    pub message: String,
}

impl DenseNet {
    /// Copies the MLP under `prefix` out of `vs`.
    pub fn from_var_store(
        vs: &VarStore,
        prefix: &str,
        activation: Activation,
    ) -> Result<Self, DenseNetError> {
        let mut net = Self {
            prefix: prefix.to_string(),
            layers: Vec::new(),
            activation,
        };
        net.refresh(vs)?;
        Ok(net)
    }

    /// Copies the current weights again (after an optimiser step).
    pub fn refresh(&mut self, vs: &VarStore) -> Result<(), DenseNetError> {
        let vars = vs.variables();
        let err = |message: String| DenseNetError {
            prefix: self.prefix.clone(),
            message,
        };
        let mut layers = Vec::new();
        while let Some(w) = vars.get(&format!("{}.l{}.weight", self.prefix, layers.len())) {
            let b = vars
                .get(&format!("{}.l{}.bias", self.prefix, layers.len()))
                .ok_or_else(|| err(format!("layer {} has no bias", layers.len())))?;
            let size = w.size();
            let [outputs, inputs] = size[..] else {
                return Err(err(format!("layer {} weight is {size:?}", layers.len())));
            };
            let layer = Layer {
                weight: crate::tensor::to_vec(&w.detach()),
                bias: crate::tensor::to_vec(&b.detach()),
                inputs: inputs as usize,
                outputs: outputs as usize,
            };
            if let Some(prev) = layers.last().map(|l: &Layer| l.outputs)
                && prev != layer.inputs
            {
                return Err(err(format!(
                    "layer {} takes {} inputs after {prev} outputs",
                    layers.len(),
                    layer.inputs
                )));
            }
            layers.push(layer);
        }
        if layers.is_empty() {
            return Err(err("no layer l0".into()));
        }
        self.layers = layers;
        Ok(())
    }

    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }

    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }

    /// The outputs for `rows` inputs (row-major), row after row.
    ///
    /// # Panics
    /// If `x.len() != rows * self.inputs()`.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        assert_eq!(
            x.len(),
            rows * self.inputs(),
            "DenseNet::forward: input width"
        );
        let width = self.layers.iter().map(|l| l.outputs).max().unwrap_or(0);
        let (mut a, mut b) = (vec![0f32; width], vec![0f32; width]);
        let mut out = Vec::with_capacity(rows * self.outputs());
        let last = self.layers.len() - 1;
        for row in x.chunks_exact(self.inputs()) {
            for (i, l) in self.layers.iter().enumerate() {
                let input: &[f32] = if i == 0 { row } else { &a[..l.inputs] };
                for (o, y) in b[..l.outputs].iter_mut().enumerate() {
                    *y = l.bias[o] + dot(&l.weight[o * l.inputs..(o + 1) * l.inputs], input);
                }
                if i < last {
                    match self.activation {
                        Activation::Tanh => b[..l.outputs].iter_mut().for_each(|v| *v = v.tanh()),
                        Activation::Relu => b[..l.outputs].iter_mut().for_each(|v| *v = v.max(0.0)),
                    }
                }
                std::mem::swap(&mut a, &mut b);
            }
            out.extend_from_slice(&a[..self.outputs()]);
        }
        out
    }
}

/// A dot product with eight partial sums (vectorised by the compiler, a fixed order).
fn dot(w: &[f32], x: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (wc, xc) = (w.chunks_exact(8), x.chunks_exact(8));
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (w8, x8) in wc.zip(xc) {
        for k in 0..8 {
            acc[k] += w8[k] * x8[k];
        }
    }
    let mut s = acc.iter().sum::<f32>();
    for (w, x) in wr.iter().zip(xr) {
        s += w * x;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::Module;

    #[test]
    fn matches_the_libtorch_net() {
        for activation in [Activation::Tanh, Activation::Relu] {
            let vs = VarStore::new(tch::Device::Cpu);
            let net = crate::mlp(&(vs.root() / "pi"), 11, &[64, 64], 3, activation);
            crate::random::init_var_store(&vs, &mut funnel_core::seed::rng(2));
            let dense = DenseNet::from_var_store(&vs, "pi", activation).expect("an MLP");
            assert_eq!((dense.inputs(), dense.outputs()), (11, 3));
            let x: Vec<f32> = (0..5 * 11)
                .map(|i| ((i * 7) % 13) as f32 * 0.3 - 1.5)
                .collect();
            let ours = dense.forward(&x, 5);
            let theirs = crate::tensor::to_vec(&tch::no_grad(|| {
                net.forward(&crate::tensor::matrix(&x, 5, 11))
            }));
            for (a, b) in ours.iter().zip(&theirs) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn a_refresh_follows_the_weights_and_a_missing_net_is_an_error() {
        let vs = VarStore::new(tch::Device::Cpu);
        let _net = crate::mlp(&(vs.root() / "q"), 2, &[4], 1, Activation::Relu);
        let mut dense = DenseNet::from_var_store(&vs, "q", Activation::Relu).expect("an MLP");
        tch::no_grad(|| {
            for (_, mut v) in vs.variables() {
                let _ = v.fill_(0.5);
            }
        });
        dense.refresh(&vs).expect("refresh");
        // relu(0.5 * (1 + 1) + 0.5) = 1.5 per hidden unit; 4 * 0.5 * 1.5 + 0.5 = 3.5
        assert_eq!(dense.forward(&[1.0, 1.0], 1), vec![3.5]);
        let e = DenseNet::from_var_store(&vs, "nope", Activation::Relu).expect_err("no net");
        assert!(e.to_string().contains("nope"), "{e}");
    }
}
