//! Compact storage of observations for replay and rollout buffers.
//!
//! A grid tensor is 10 x G^3 f32 (320 KB at G = 20), but channels 1..3 are the fixed
//! positional encoding and channels 4..9 are 0/1 face bits. Storing the probability
//! channel and one face byte per voxel (40 KB) keeps thousands of samples in memory;
//! [`CompactObs::expand`] gives back the exact contract tensor.

use std::sync::Arc;

use crate::env::Obs;

/// An observation without its redundant channels.
#[derive(Debug, Clone)]
pub struct CompactObs {
    prob: Vec<f32>,
    faces: Vec<u8>,
    coords: Arc<Vec<f32>>,
    /// Image `[1, s, s]`.
    pub image: Vec<f32>,
    /// Pose vector.
    pub pose: [f32; 6],
    /// Ground-truth look-at target.
    pub gt_look_at: Option<[f32; 3]>,
}

/// Shares the positional-encoding channels between all stored observations.
#[derive(Debug, Default, Clone)]
pub struct Compactor {
    coords: Option<Arc<Vec<f32>>>,
}

impl Compactor {
    /// Compacts `o`; `None` when `o` does not have the contract's layout (face channels
    /// not 0/1, or a different positional encoding), so it cannot be stored losslessly.
    pub fn compact(&mut self, o: &Obs) -> Option<CompactObs> {
        let n = o.grid.len() / 10;
        if n * 10 != o.grid.len() {
            return None;
        }
        let coords = &o.grid[n..4 * n];
        let shared = match &self.coords {
            Some(c) if c.as_slice() == coords => c.clone(),
            Some(_) => return None,
            None => self.coords.insert(Arc::new(coords.to_vec())).clone(),
        };
        let mut faces = vec![0u8; n];
        for bit in 0..6 {
            let ch = &o.grid[(4 + bit) * n..(5 + bit) * n];
            for (f, &v) in faces.iter_mut().zip(ch) {
                if v == 1.0 {
                    *f |= 1 << bit;
                } else if v != 0.0 {
                    return None;
                }
            }
        }
        Some(CompactObs {
            prob: o.grid[..n].to_vec(),
            faces,
            coords: shared,
            image: o.image.clone(),
            pose: o.pose,
            gt_look_at: o.gt_look_at,
        })
    }
}

impl CompactObs {
    /// Appends the full grid tensor to `out`.
    pub fn expand_grid_into(&self, out: &mut Vec<f32>) {
        out.extend_from_slice(&self.prob);
        out.extend_from_slice(&self.coords);
        for bit in 0..6 {
            out.extend(self.faces.iter().map(|f| f32::from((f >> bit) & 1)));
        }
    }

    /// The full observation.
    pub fn expand(&self) -> Obs {
        let mut grid = Vec::with_capacity(self.prob.len() * 10);
        self.expand_grid_into(&mut grid);
        Obs {
            grid,
            image: self.image.clone(),
            pose: self.pose,
            gt_look_at: self.gt_look_at,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hestia_core::grid::{Face, LOGODDS_HIT};
    use hestia_core::observation::{grid_tensor_len, write_grid_tensor};
    use hestia_core::{SceneBox, VoxelGrid};

    #[test]
    fn compaction_is_lossless_on_contract_tensors() {
        let mut g = VoxelGrid::<6>::new(SceneBox::default());
        g.set([1, 2, 3], LOGODDS_HIT, Face::PosY.bit() | Face::NegZ.bit());
        g.set([5, 0, 1], -0.3, Face::PosX.bit());
        let mut grid = vec![0.0; grid_tensor_len::<6>()];
        write_grid_tensor(&g, &mut grid).unwrap();
        let o = Obs {
            grid,
            image: vec![0.25; 4],
            pose: [0.1; 6],
            gt_look_at: Some([0.5; 3]),
        };
        let mut c = Compactor::default();
        let small = c.compact(&o).unwrap();
        assert_eq!(small.expand(), o);
        let mut bad = o.clone();
        bad.grid[5 * 216] = 0.5;
        assert!(c.compact(&bad).is_none());
    }
}
