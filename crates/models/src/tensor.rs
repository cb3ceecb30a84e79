//! Moving data between row-major `f32` buffers and tensors.

use tch::{Device, Kind, Tensor};

/// A `[rows, cols]` float tensor from a row-major slice.
pub fn matrix(data: &[f32], rows: usize, cols: usize) -> Tensor {
    Tensor::from_slice(data).reshape([rows as i64, cols as i64])
}

/// The values of a float tensor, flattened row-major.
pub fn to_vec(t: &Tensor) -> Vec<f32> {
    let flat = t
        .to_kind(Kind::Float)
        .to_device(Device::Cpu)
        .contiguous()
        .view([-1]);
    let n = flat.numel();
    let mut out = vec![0f32; n];
    flat.copy_data(&mut out, n);
    out
}

/// Rows `idx` of `t` (an index tensor built from `usize` positions).
pub fn rows(t: &Tensor, idx: &[usize]) -> Tensor {
    let idx: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
    t.index_select(0, &Tensor::from_slice(&idx))
}

/// Sets every subnormal parameter of `vs` (|x| < `f32::MIN_POSITIVE`, not 0) to 0 and returns
/// how many there were.
///
/// Adam with weight decay leaves the weights of units that stopped learning subnormal (a
/// trained VINS dynamics net: 14% of its 500 x 500 layer), and x86 multiplies subnormals
/// through a slow microcode path: that layer's matmul took 30x as long. A subnormal weight
/// adds at most ~1e-38 x activation to a sum, below the rounding of any normal f32 result, so
/// the outputs do not change (checked bit for bit on that net).
pub fn flush_subnormals(vs: &tch::nn::VarStore) -> usize {
    let mut flushed = 0;
    tch::no_grad(|| {
        for (_, mut t) in vs.variables() {
            let before = t.count_nonzero(None).int64_value(&[]);
            zero_subnormals(&mut t);
            flushed += (before - t.count_nonzero(None).int64_value(&[])) as usize;
        }
    });
    flushed
}

/// Sets the entries of `t` below `f32::MIN_POSITIVE` in magnitude (the subnormals) to 0, in
/// place; call it under `tch::no_grad` on parameters.
pub fn zero_subnormals(t: &mut Tensor) {
    let small = t.abs().lt(f64::from(f32::MIN_POSITIVE));
    let _ = t.masked_fill_(&small, 0.0);
}

/// The scalar value of a one-element tensor.
pub fn scalar(t: &Tensor) -> f64 {
    t.double_value(&[])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subnormal_parameters_become_zero_and_nothing_else_changes() {
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let w = vs.root().zeros("w", &[5]);
        tch::no_grad(|| {
            w.shallow_clone()
                .copy_(&Tensor::from_slice(&[1e-39f32, -3e-40, 0.0, 1.5e-38, -2.0]))
        });
        assert_eq!(flush_subnormals(&vs), 2);
        assert_eq!(to_vec(&w), vec![0.0, 0.0, 0.0, 1.5e-38, -2.0]);
        assert_eq!(flush_subnormals(&vs), 0);
    }
}
