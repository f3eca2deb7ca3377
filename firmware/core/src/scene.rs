//! The scene box and the mapping between world points and voxels.
//!
//! World frame: ENU metres (x east, y north, z up). The scene box is divided into
//! `G x G x G` voxels; voxel `[i, j, k]` spans `min + [i, j, k] * size .. + size`.

use thiserror::Error;

/// A point or direction in the world frame (ENU, metres).
pub type Vec3 = nalgebra::Vector3<f32>;

/// Voxel index `[x, y, z]`, each in `0..G`.
pub type Voxel = [usize; 3];

/// Why a box was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SceneError {
    /// A bound was NaN or infinite.
    #[error("scene box bound is not finite")]
    NotFinite,
    /// `max <= min` on some axis.
    #[error("scene box is empty on axis {axis}")]
    Empty {
        /// 0, 1 or 2 for x, y, z.
        axis: usize,
    },
}

/// An axis-aligned box in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Default for SceneBox {
    /// The paper's scene: x, y in [-10, 10], z in [0, 20].
    fn default() -> Self {
        Self {
            min: Vec3::new(-10.0, -10.0, 0.0),
            max: Vec3::new(10.0, 10.0, 20.0),
        }
    }
}

impl SceneBox {
    /// A validated box.
    pub fn new(min: Vec3, max: Vec3) -> Result<Self, SceneError> {
        if !(min.iter().all(|v| v.is_finite()) && max.iter().all(|v| v.is_finite())) {
            return Err(SceneError::NotFinite);
        }
        for axis in 0..3 {
            if max[axis] <= min[axis] {
                return Err(SceneError::Empty { axis });
            }
        }
        Ok(Self { min, max })
    }

    /// Side lengths.
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// Centre of the box.
    pub fn centre(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }

    /// Whether `p` lies in the closed box.
    pub fn contains(&self, p: &Vec3) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }

    /// The nearest point of the closed box to `p`.
    pub fn clamp(&self, p: &Vec3) -> Vec3 {
        Vec3::new(
            p.x.clamp(self.min.x, self.max.x),
            p.y.clamp(self.min.y, self.max.y),
            p.z.clamp(self.min.z, self.max.z),
        )
    }

    /// The intersection of two boxes, if it is not empty.
    pub fn intersect(&self, other: &SceneBox) -> Option<SceneBox> {
        let min = self.min.sup(&other.min);
        let max = self.max.inf(&other.max);
        ((0..3).all(|a| min[a] <= max[a])).then_some(SceneBox { min, max })
    }

    /// Edge lengths of one voxel of a `G`-grid over this box.
    pub fn voxel_size<const G: usize>(&self) -> Vec3 {
        self.extent() / G as f32
    }

    /// Continuous grid coordinates: voxel `i` spans `[i, i + 1)` on each axis.
    pub fn to_grid<const G: usize>(&self, p: &Vec3) -> Vec3 {
        (p - self.min).component_div(&self.voxel_size::<G>())
    }

    /// World point of continuous grid coordinates.
    pub fn from_grid<const G: usize>(&self, g: &Vec3) -> Vec3 {
        self.min + g.component_mul(&self.voxel_size::<G>())
    }

    /// The voxel holding `p`, or `None` outside the grid (or for a non-finite point).
    pub fn voxel_of<const G: usize>(&self, p: &Vec3) -> Option<Voxel> {
        grid_voxel::<G>(&self.to_grid::<G>(p))
    }

    /// Centre of voxel `v`.
    pub fn voxel_centre<const G: usize>(&self, v: Voxel) -> Vec3 {
        self.from_grid::<G>(&Vec3::new(
            v[0] as f32 + 0.5,
            v[1] as f32 + 0.5,
            v[2] as f32 + 0.5,
        ))
    }

    /// World-space bounds of voxel `v`.
    pub fn voxel_bounds<const G: usize>(&self, v: Voxel) -> SceneBox {
        let size = self.voxel_size::<G>();
        let min = self.min + Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32).component_mul(&size);
        SceneBox {
            min,
            max: min + size,
        }
    }
}

/// Every voxel index of a `G`-grid, x-major (x slowest, z fastest).
pub fn voxels<const G: usize>() -> impl Iterator<Item = Voxel> {
    (0..G).flat_map(|x| (0..G).flat_map(move |y| (0..G).map(move |z| [x, y, z])))
}

/// The voxel at continuous grid coordinates `g` ([`SceneBox::to_grid`]), or `None`
/// outside the grid (or for a non-finite point).
pub fn grid_voxel<const G: usize>(g: &Vec3) -> Option<Voxel> {
    let mut out = [0usize; 3];
    for a in 0..3 {
        // NaN fails both comparisons. On [0, G) truncation is the floor (and much
        // cheaper than libm's): this runs once per fused pixel.
        if !(g[a] >= 0.0 && g[a] < G as f32) {
            return None;
        }
        out[a] = g[a] as usize;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_box_has_one_metre_voxels() {
        let s = SceneBox::default();
        assert_eq!(s.voxel_size::<20>(), Vec3::new(1.0, 1.0, 1.0));
        assert_eq!(
            s.voxel_of::<20>(&Vec3::new(-10.0, -10.0, 0.0)),
            Some([0, 0, 0])
        );
        assert_eq!(
            s.voxel_of::<20>(&Vec3::new(0.5, -0.5, 19.99)),
            Some([10, 9, 19])
        );
        assert_eq!(s.voxel_of::<20>(&Vec3::new(10.0, 0.0, 1.0)), None);
        assert_eq!(s.voxel_of::<20>(&Vec3::new(f32::NAN, 0.0, 1.0)), None);
        assert_eq!(s.voxel_centre::<20>([10, 9, 0]), Vec3::new(0.5, -0.5, 0.5));
    }

    #[test]
    fn rejects_bad_boxes() {
        assert_eq!(
            SceneBox::new(Vec3::zeros(), Vec3::new(1.0, 0.0, 1.0)),
            Err(SceneError::Empty { axis: 1 })
        );
        assert_eq!(
            SceneBox::new(Vec3::zeros(), Vec3::new(f32::NAN, 1.0, 1.0)),
            Err(SceneError::NotFinite)
        );
    }
}
