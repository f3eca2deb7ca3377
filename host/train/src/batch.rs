//! Batched network inputs and small tensor conversions.

use burn::prelude::*;
use hestia_core::observation::{CANDIDATE_FEATURES, CANDIDATES};

use crate::buffer::CompactObs;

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

/// Batched inputs of `obs` on `device`.
pub fn inputs(obs: &[&CompactObs], g: usize, s: usize, device: &Device) -> Inputs {
    let b = obs.len();
    let mut grid = Vec::with_capacity(b * 10 * g * g * g);
    let mut image = Vec::with_capacity(b * s * s);
    let mut pose = Vec::with_capacity(b * 6);
    let mut cands = Vec::with_capacity(b * CANDIDATES * CANDIDATE_FEATURES);
    for o in obs {
        o.expand_grid_into(&mut grid);
        image.extend_from_slice(&o.image);
        pose.extend_from_slice(&o.pose);
        cands.extend_from_slice(&o.candidates);
    }
    Inputs {
        grid: Tensor::from_data(TensorData::new(grid, [b, 10, g, g, g]), device),
        image: Tensor::from_data(TensorData::new(image, [b, 1, s, s]), device),
        pose: Tensor::from_data(TensorData::new(pose, [b, 6]), device),
        candidates: Tensor::from_data(
            TensorData::new(cands, [b, CANDIDATES, CANDIDATE_FEATURES]),
            device,
        ),
    }
}

/// `[B, K]`: 0 on real candidates, -1e4 on padding (added to scores before a softmax).
pub fn padding_mask(obs: &[&CompactObs], device: &Device) -> Tensor<2> {
    let m: Vec<f32> = obs
        .iter()
        .flat_map(|o| (0..CANDIDATES).map(move |i| if i < o.valid { 0.0 } else { -1e4 }))
        .collect();
    Tensor::from_data(TensorData::new(m, [obs.len(), CANDIDATES]), device)
}
