//! Stacking observations into batched tensors.

use burn::prelude::*;

use crate::env::Obs;

/// Batched network inputs.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// `[B, 10, G, G, G]`.
    pub grid: Tensor<5>,
    /// `[B, 1, s, s]`.
    pub image: Tensor<4>,
    /// `[B, 6]`.
    pub pose: Tensor<2>,
}

/// Stacks `obs` (all with grid `g` and image side `s`) on `device`.
pub fn stack(obs: &[&Obs], g: usize, s: usize, device: &Device) -> Inputs {
    let b = obs.len();
    let mut grid = Vec::with_capacity(b * 10 * g * g * g);
    let mut image = Vec::with_capacity(b * s * s);
    let mut pose = Vec::with_capacity(b * 6);
    for o in obs {
        grid.extend_from_slice(&o.grid);
        image.extend_from_slice(&o.image);
        pose.extend_from_slice(&o.pose);
    }
    Inputs {
        grid: Tensor::from_data(TensorData::new(grid, [b, 10, g, g, g]), device),
        image: Tensor::from_data(TensorData::new(image, [b, 1, s, s]), device),
        pose: Tensor::from_data(TensorData::new(pose, [b, 6]), device),
    }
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
