//! Batched network inputs and small tensor conversions.

use burn::prelude::*;

/// Batched network inputs.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// `[B, 10, G, G, G]`.
    pub grid: Tensor<5>,
    /// `[B, 1, s, s]`.
    pub image: Tensor<4>,
    /// `[B, 6]`.
    pub pose: Tensor<2>,
    /// `[B, K, F]` candidate rows.
    pub candidates: Tensor<3>,
}

/// A `[B, 3]` tensor from rows.
pub fn rows3(rows: &[[f32; 3]], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [rows.len(), 3]), device)
}

/// A `[B]` tensor.
pub fn vec1(v: &[f32], device: &Device) -> Tensor<1> {
    Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), device)
}

/// Rows of a `[B, 3]` tensor.
pub fn to_rows3(t: Tensor<2>) -> Vec<[f32; 3]> {
    let v = crate::testing::values(t);
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
