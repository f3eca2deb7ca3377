//! Compact storage of observations for replay and rollout buffers.
//!
//! A grid tensor is 10 x G^3 f32 (320 KB at G = 20), but channels 1..3 are the fixed
//! positional encoding and channels 4..9 are 0/1 face bits. Storing the occupancy
//! channel and one face byte per voxel (40 KB) keeps thousands of samples in memory;
//! [`CompactObs::expand`] gives back the exact contract tensor. [`CompactObs::write`] and
//! [`CompactObs::read`] put one on disk (the replay is checkpointed, append-only).

use std::io::{self, Read, Write};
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
    /// Candidate rows.
    pub candidates: Vec<f32>,
    /// Real candidates.
    pub valid: usize,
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
            candidates: o.candidates.clone(),
            valid: o.valid,
            gt_look_at: o.gt_look_at,
        })
    }

    /// Reads one observation written by [`CompactObs::write`] with the same grid size.
    pub fn read(&mut self, r: &mut impl Read) -> io::Result<CompactObs> {
        let n = read_u32(r)? as usize;
        let prob = read_f32s(r, n)?;
        let mut faces = vec![0u8; n];
        r.read_exact(&mut faces)?;
        let image = {
            let len = read_u32(r)? as usize;
            read_f32s(r, len)?
        };
        let pose: [f32; 6] = read_f32s(r, 6)?.try_into().map_err(|_| bad("pose"))?;
        let candidates = {
            let len = read_u32(r)? as usize;
            read_f32s(r, len)?
        };
        let valid = read_u32(r)? as usize;
        let has_gt = read_u32(r)? == 1;
        let gt: [f32; 3] = read_f32s(r, 3)?.try_into().map_err(|_| bad("look-at"))?;
        let coords = self
            .coords
            .clone()
            .ok_or_else(|| bad("no positional encoding yet"))?;
        if coords.len() != 3 * n {
            return Err(bad("grid size differs from the replay's"));
        }
        Ok(CompactObs {
            prob,
            faces,
            coords,
            image,
            pose,
            candidates,
            valid,
            gt_look_at: has_gt.then_some(gt),
        })
    }

    /// A compactor that already holds the contract's positional encoding for a
    /// `g`-grid, so a resumed replay can be read before any observation arrives (for a
    /// grid the contract has no writer for, it learns the encoding from the first one).
    pub fn with_grid(g: usize) -> Self {
        let coords = empty_grid_tensor(g).map(|t| {
            let n = g * g * g;
            Arc::new(t[n..4 * n].to_vec())
        });
        Self { coords }
    }
}

/// The contract's grid tensor of an empty `g`-grid (only the positional encoding is
/// non-zero), from the core's writer; `None` unless `g` is the core's `DEFAULT_G`.
pub fn empty_grid_tensor(g: usize) -> Option<Vec<f32>> {
    use hestia_core::observation::{grid_tensor_len, write_grid_tensor};
    const G: usize = hestia_core::DEFAULT_G;
    if g != G {
        return None;
    }
    let grid = Box::new(hestia_core::VoxelGrid::<G>::new(
        hestia_core::SceneBox::default(),
    ));
    let mut out = vec![0.0; grid_tensor_len::<G>()];
    write_grid_tensor(&grid, &mut out).ok()?;
    Some(out)
}

fn bad(what: &str) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, format!("replay record: {what}"))
}

fn read_u32(r: &mut impl Read) -> io::Result<u32> {
    let mut b = [0u8; 4];
    r.read_exact(&mut b)?;
    Ok(u32::from_le_bytes(b))
}

fn read_f32s(r: &mut impl Read, n: usize) -> io::Result<Vec<f32>> {
    if n > 1 << 24 {
        return Err(bad("length out of range"));
    }
    let mut b = vec![0u8; 4 * n];
    r.read_exact(&mut b)?;
    Ok(b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn write_f32s(w: &mut impl Write, v: &[f32]) -> io::Result<()> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    w.write_all(&bytes)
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
            candidates: self.candidates.clone(),
            valid: self.valid,
            gt_look_at: self.gt_look_at,
        }
    }

    /// Writes the observation (little-endian; read back with [`Compactor::read`]).
    pub fn write(&self, w: &mut impl Write) -> io::Result<()> {
        let len = |n: usize| (n as u32).to_le_bytes();
        w.write_all(&len(self.prob.len()))?;
        write_f32s(w, &self.prob)?;
        w.write_all(&self.faces)?;
        w.write_all(&len(self.image.len()))?;
        write_f32s(w, &self.image)?;
        write_f32s(w, &self.pose)?;
        w.write_all(&len(self.candidates.len()))?;
        write_f32s(w, &self.candidates)?;
        w.write_all(&len(self.valid))?;
        w.write_all(&len(usize::from(self.gt_look_at.is_some())))?;
        write_f32s(w, &self.gt_look_at.unwrap_or([0.0; 3]))
    }
}
