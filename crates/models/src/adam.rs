//! Adam (Kingma & Ba) with L2 weight decay, as `torch.optim.Adam` computes it, that keeps no
//! subnormal numbers in its parameters or moments.
//!
//! With weight decay, the weights of units that stopped learning (and their first moments)
//! decay geometrically through the subnormal range; x86 handles subnormal operands through a
//! slow microcode path, and a Fetch backwards model's matmuls ran about 10x slower with a few
//! hundred of them in its trunk. After every step, parameters and moments below
//! `f32::MIN_POSITIVE` in magnitude are set to 0. A subnormal weight contributes at most
//! ~1e-38 x activation to a sum, below the rounding of any normal f32 result.
//!
//! Per parameter `p` with gradient `g` at step `t`:
//! ```text
//! g = g + weight_decay * p
//! m = beta1 m + (1 - beta1) g            v = beta2 v + (1 - beta2) g^2
//! p = p - lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//! ```

use tch::Tensor;
use tch::nn::VarStore;

use crate::tensor::zero_subnormals;

/// Adam over every trainable variable of a var store.
#[derive(Debug)]
pub struct Adam {
    params: Vec<Tensor>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: i32,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
}

impl Adam {
    /// Adam with torch's defaults (betas 0.9 / 0.999, eps 1e-8) for the variables of `vs`.
    pub fn new(vs: &VarStore, lr: f64, weight_decay: f64) -> Self {
        let params = vs.trainable_variables();
        let zeros = |p: &Tensor| p.zeros_like();
        Self {
            m: params.iter().map(zeros).collect(),
            v: params.iter().map(zeros).collect(),
            params,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
        }
    }

    /// Zeroes the gradients, back-propagates `loss` and takes one step.
    pub fn backward_step(&mut self, loss: &Tensor) {
        for p in &mut self.params {
            p.zero_grad();
        }
        loss.backward();
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step);
        let bc2_sqrt = (1.0 - self.beta2.powi(self.step)).sqrt();
        tch::no_grad(|| {
            for ((p, m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let grad = p.grad();
                if !grad.defined() {
                    continue;
                }
                let g = if self.weight_decay != 0.0 {
                    &grad + &*p * self.weight_decay
                } else {
                    grad
                };
                let _ = m.lerp_(&g, 1.0 - self.beta1);
                let _ = v.g_mul_scalar_(self.beta2);
                let _ = v.g_add_(&(g.square() * (1.0 - self.beta2)));
                let denom = v.sqrt() / bc2_sqrt + self.eps;
                let _ = p.g_sub_(&(&*m / denom * (self.lr / bc1)));
                for t in [&mut *p, &mut *m, &mut *v] {
                    zero_subnormals(t);
                }
            }
        });
    }

    /// Steps taken so far.
    pub fn steps(&self) -> i32 {
        self.step
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::OptimizerConfig;
    use tch::{Device, Kind};

    /// A quadratic bowl: the same trajectory as libtorch's Adam (to f32 rounding), and no
    /// subnormal values ever left behind.
    #[test]
    fn follows_torch_adam_and_leaves_no_subnormals() {
        let target = Tensor::from_slice(&[1.0f32, -2.0, 3e-39, 0.5]);
        let run_ours = || {
            let vs = VarStore::new(Device::Cpu);
            let w = vs.root().zeros("w", &[4]);
            let mut opt = Adam::new(&vs, 1e-2, 1e-3);
            for _ in 0..200 {
                opt.backward_step(&(&w - &target).square().sum(Kind::Float));
            }
            assert_eq!(opt.steps(), 200);
            Vec::<f32>::try_from(&w).expect("values")
        };
        let vs = VarStore::new(Device::Cpu);
        let w = vs.root().zeros("w", &[4]);
        let mut torch = tch::nn::Adam {
            wd: 1e-3,
            ..Default::default()
        }
        .build(&vs, 1e-2)
        .expect("optimizer");
        for _ in 0..200 {
            torch.backward_step(&(&w - &target).square().sum(Kind::Float));
        }
        let theirs = Vec::<f32>::try_from(&w).expect("values");
        let ours = run_ours();
        for (a, b) in ours.iter().zip(&theirs) {
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                "{ours:?} vs {theirs:?}"
            );
        }
        assert!(
            ours.iter()
                .all(|x| *x == 0.0 || x.abs() >= f32::MIN_POSITIVE)
        );
    }
}
