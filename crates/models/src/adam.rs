//! Adam (Kingma & Ba) with L2 weight decay, as `torch.optim.Adam` computes it, fused: one
//! pass over each parameter's memory per step instead of libtorch's eight or so kernels.
//!
//! Every network of funnel trains with it. libtorch's per-tensor Adam runs add, lerp, mul,
//! addcmul, sqrt, div, add and sub over each tensor and a zeroing of each gradient, each a
//! dispatch and a pass over memory; on the dynamics models, whose steps are small, that was a
//! large part of a step. Here the moments are plain `f32` buffers, and one loop per
//! parameter (split over the rayon pool for large ones) reads the gradient, updates both
//! moments and the parameter, and zeroes the gradient for the next backward pass. Gradients
//! are zeroed, not unset: a parameter a loss does not reach is stepped with a zero gradient
//! (its moments decay), where libtorch's own `zero_grad` would skip it; every loss of funnel
//! reaches every parameter.
//!
//! Per parameter `p` with gradient `g` at step `t` (the optional clip scales every `g` by
//! `min(1, max_norm / (||g||_2 + 1e-6))`, the norm over all parameters, as
//! `torch.nn.utils.clip_grad_norm_`):
//! ```text
//! g = g + weight_decay * p
//! m = beta1 m + (1 - beta1) g            v = beta2 v + (1 - beta2) g^2
//! p = p - lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//! ```

use rayon::prelude::*;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

/// Adam over every trainable variable of a var store.
#[derive(Debug)]
pub struct Adam {
    params: Vec<Tensor>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    step: i32,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
}

/// What [`Adam::state`] returns: enough to continue the same run of steps.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    pub step: i32,
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

/// An [`AdamState`] of other variables than the optimiser's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the optimiser state belongs to other variables (shapes differ)")]
pub struct AdamStateMismatch;

/// The step's constants, in the precision of the update.
struct Coefficients {
    beta1: f32,
    beta2: f32,
    weight_decay: f32,
    step_size: f32,
    bc2_sqrt: f32,
    eps: f32,
    grad_scale: f32,
}

impl Adam {
    /// Adam with torch's defaults (betas 0.9 / 0.999, eps 1e-8) for the variables of `vs`.
    ///
    /// # Panics
    /// If a trainable variable is not a contiguous `f32` CPU tensor (every var store of funnel
    /// holds only those).
    pub fn new(vs: &VarStore, lr: f64, weight_decay: f64) -> Self {
        Self::over(vs.trainable_variables(), lr, weight_decay)
    }

    /// Adam as [`Adam::new`] over some of a var store's variables only (networks that share
    /// a trunk between heads, each head with its own optimiser over the trunk and itself).
    ///
    /// # Panics
    /// As [`Adam::new`].
    pub fn over(params: Vec<Tensor>, lr: f64, weight_decay: f64) -> Self {
        for p in &params {
            assert!(
                is_plain_f32(p),
                "Adam needs contiguous f32 CPU parameters, got {:?} on {:?}",
                p.kind(),
                p.device()
            );
        }
        let zeros = |p: &Tensor| vec![0f32; p.numel()];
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

    /// Back-propagates `loss` and takes one step (the gradients are left at zero).
    pub fn backward_step(&mut self, loss: &Tensor) {
        loss.backward();
        self.update(1.0);
    }

    /// As [`backward_step`](Self::backward_step), with the gradients scaled down first so
    /// that their global L2 norm is at most `max_norm`.
    pub fn backward_step_clip_norm(&mut self, loss: &Tensor, max_norm: f64) {
        loss.backward();
        let mut squares = 0f64;
        for p in &self.params {
            let g = p.grad();
            if g.defined() {
                squares += grad_values(&g)
                    .iter()
                    .map(|&x| f64::from(x * x))
                    .sum::<f64>();
            }
        }
        let coef = max_norm / (squares.sqrt() + 1e-6);
        self.update(coef.min(1.0));
    }

    /// Steps taken so far.
    pub fn steps(&self) -> i32 {
        self.step
    }

    /// The same optimiser with another epsilon (PPO uses 1e-5).
    pub fn with_eps(mut self, eps: f64) -> Self {
        self.eps = eps;
        self
    }

    /// Sets the learning rate for the following steps (schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// The step count and both moments of every parameter, in the var store's order (to
    /// save with a checkpoint that training resumes from).
    pub fn state(&self) -> AdamState {
        AdamState {
            step: self.step,
            m: self.m.clone(),
            v: self.v.clone(),
        }
    }

    /// Restores a [`state`](Self::state) taken from an optimiser over the same variables.
    pub fn restore(&mut self, state: AdamState) -> Result<(), AdamStateMismatch> {
        let fits = |x: &[Vec<f32>]| {
            x.len() == self.m.len() && x.iter().zip(&self.m).all(|(a, b)| a.len() == b.len())
        };
        if !fits(&state.m) || !fits(&state.v) {
            return Err(AdamStateMismatch);
        }
        self.step = state.step;
        self.m = state.m;
        self.v = state.v;
        Ok(())
    }

    fn update(&mut self, grad_scale: f64) {
        self.step += 1;
        let c = Coefficients {
            beta1: self.beta1 as f32,
            beta2: self.beta2 as f32,
            weight_decay: self.weight_decay as f32,
            step_size: (self.lr / (1.0 - self.beta1.powi(self.step))) as f32,
            bc2_sqrt: (1.0 - self.beta2.powi(self.step)).sqrt() as f32,
            eps: self.eps as f32,
            grad_scale: grad_scale as f32,
        };
        for ((p, m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
            let mut g = p.grad();
            if !g.defined() {
                continue;
            }
            if is_plain_f32(&g) {
                fused_step(p, &mut g, m, v, &c);
            } else {
                // a gradient libtorch laid out otherwise (never seen for linear layers): step
                // with a contiguous copy, then zero the gradient itself
                fused_step(p, &mut g.contiguous(), m, v, &c);
                let _ = g.zero_();
            }
        }
    }
}

fn is_plain_f32(t: &Tensor) -> bool {
    t.kind() == Kind::Float && t.device() == Device::Cpu && t.is_contiguous()
}

/// A gradient's values (a contiguous f32 CPU tensor, checked by the caller).
fn grad_values(g: &Tensor) -> &[f32] {
    let n = g.numel();
    let ptr = g.data_ptr() as *const f32;
    // SAFETY: `g` is a contiguous f32 CPU tensor (the caller checked `is_plain_f32`), so its
    // data pointer addresses `numel` initialised f32 values, kept alive by the borrow of `g`;
    // nothing writes to them while the slice lives (autograd is not running).
    #[allow(unsafe_code)]
    unsafe {
        std::slice::from_raw_parts(ptr, n)
    }
}

/// One Adam step on `p` with its gradient `g` (zeroed afterwards) and moments `m`, `v`.
fn fused_step(p: &mut Tensor, g: &mut Tensor, m: &mut [f32], v: &mut [f32], c: &Coefficients) {
    let n = m.len();
    assert!(
        p.numel() == n && g.numel() == n && v.len() == n && is_plain_f32(p) && is_plain_f32(g),
        "Adam state out of step with its parameter"
    );
    let (pp, gp) = (p.data_ptr() as *mut f32, g.data_ptr() as *mut f32);
    assert_ne!(pp, gp, "a parameter cannot be its own gradient");
    // SAFETY: `p` and `g` are distinct contiguous f32 CPU tensors of `n` elements (asserted
    // above), so each pointer addresses `n` initialised f32 values of its own storage. The
    // mutable borrows of both handles keep them alive; no other handle to them is used while
    // the slices live (the var store's handles are not touched during a step, autograd is not
    // running, and funnel shares no var store between threads).
    #[allow(unsafe_code)]
    let (p, g) = unsafe {
        (
            std::slice::from_raw_parts_mut(pp, n),
            std::slice::from_raw_parts_mut(gp, n),
        )
    };
    // large tensors are split over the rayon pool (each element's update is independent, so
    // the result is the same for any number of threads)
    p.par_chunks_mut(CHUNK)
        .zip(g.par_chunks_mut(CHUNK))
        .zip(m.par_chunks_mut(CHUNK))
        .zip(v.par_chunks_mut(CHUNK))
        .for_each(|(((p, g), m), v)| update(p, g, m, v, c));
}

/// Elements per task when a step is split over threads.
const CHUNK: usize = 16 * 1024;

fn update(p: &mut [f32], g: &mut [f32], m: &mut [f32], v: &mut [f32], c: &Coefficients) {
    for (((p, g), m), v) in p.iter_mut().zip(g.iter_mut()).zip(m).zip(v) {
        let grad = *g * c.grad_scale + c.weight_decay * *p;
        *m += (grad - *m) * (1.0 - c.beta1);
        *v = c.beta2 * *v + (1.0 - c.beta2) * grad * grad;
        *p -= c.step_size * *m / (v.sqrt() / c.bc2_sqrt + c.eps);
        *g = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::OptimizerConfig;

    fn bowl(w: &Tensor, target: &Tensor) -> Tensor {
        (w - target).square().sum(Kind::Float)
    }

    /// A quadratic bowl: the same trajectory as libtorch's Adam (to f32 rounding), with and
    /// without weight decay and gradient clipping.
    #[test]
    fn follows_torch_adam() {
        let target = Tensor::from_slice(&[1.0f32, -2.0, 3e-3, 0.5, 40.0]);
        for (wd, clip) in [(0.0, None), (1e-3, None), (1e-3, Some(0.5))] {
            let vs = VarStore::new(Device::Cpu);
            let w = vs.root().zeros("w", &[5]);
            let mut ours = Adam::new(&vs, 1e-2, wd);
            for _ in 0..300 {
                match clip {
                    None => ours.backward_step(&bowl(&w, &target)),
                    Some(c) => ours.backward_step_clip_norm(&bowl(&w, &target), c),
                }
            }
            assert_eq!(ours.steps(), 300);
            let ours = Vec::<f32>::try_from(&w).expect("values");

            let vs = VarStore::new(Device::Cpu);
            let w = vs.root().zeros("w", &[5]);
            let mut torch = tch::nn::Adam {
                wd,
                ..Default::default()
            }
            .build(&vs, 1e-2)
            .expect("optimizer");
            for _ in 0..300 {
                match clip {
                    None => torch.backward_step(&bowl(&w, &target)),
                    Some(c) => torch.backward_step_clip_norm(&bowl(&w, &target), c),
                }
            }
            let theirs = Vec::<f32>::try_from(&w).expect("values");
            for (a, b) in ours.iter().zip(&theirs) {
                assert!(
                    (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                    "wd {wd} clip {clip:?}: {ours:?} vs {theirs:?}"
                );
            }
            // and it moved: 300 steps of 1e-2 bring the near targets home
            assert!(
                (ours[0] - 1.0).abs() < 0.1 && (ours[3] - 0.5).abs() < 0.1,
                "wd {wd} clip {clip:?}: {ours:?}"
            );
        }
    }

    /// Gradients are consumed by the step: after it they are zero, and a second step with a
    /// loss that leaves out `b` moves both parameters as libtorch's Adam does when `b`'s
    /// gradient is a defined zero (libtorch's own `zero_grad` unsets gradients instead, and
    /// then skips `b`; every loss of funnel reaches every parameter, so the two agree there).
    #[test]
    fn gradients_are_zeroed_by_the_step() {
        let losses = |a: &Tensor, b: &Tensor, zero_b: bool| {
            let second = (a * 3.0).sum(Kind::Float);
            [
                (a * b.sum(Kind::Float)).sum(Kind::Float),
                if zero_b {
                    second + (b * 0.0).sum(Kind::Float)
                } else {
                    second
                },
            ]
        };
        let vs = VarStore::new(Device::Cpu);
        let (a, b) = (vs.root().ones("a", &[3]), vs.root().ones("b", &[2]));
        let mut ours = Adam::new(&vs, 0.1, 0.0);
        for i in 0..2 {
            ours.backward_step(&losses(&a, &b, false)[i]);
            assert_eq!(
                Vec::<f32>::try_from(a.grad()).expect("grad"),
                vec![0.0; 3],
                "step {i}"
            );
        }
        let vs2 = VarStore::new(Device::Cpu);
        let (a2, b2) = (vs2.root().ones("a", &[3]), vs2.root().ones("b", &[2]));
        let mut torch = tch::nn::Adam::default()
            .build(&vs2, 0.1)
            .expect("optimizer");
        for i in 0..2 {
            torch.backward_step(&losses(&a2, &b2, true)[i]);
        }
        for (x, y) in [(&a, &a2), (&b, &b2)] {
            let (x, y) = (
                Vec::<f32>::try_from(x).expect("x"),
                Vec::<f32>::try_from(y).expect("y"),
            );
            assert!(
                x.iter().zip(&y).all(|(p, q)| (p - q).abs() < 1e-5),
                "{x:?} vs {y:?}"
            );
        }
    }
}
