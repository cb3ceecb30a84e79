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

/// The scalar value of a one-element tensor.
pub fn scalar(t: &Tensor) -> f64 {
    t.double_value(&[])
}
