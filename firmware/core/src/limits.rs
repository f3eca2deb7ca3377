//! Where the vehicle may be sent: the safe box, the maximum flyable height H and the
//! floor margin. A leaf: routes search within them, snapping and the planners choose
//! within them.

use thiserror::Error;

use crate::scene::{SceneBox, Vec3};

/// Why flight limits were refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum LimitsError {
    /// A limit is NaN or infinite.
    #[error("flight limits must be finite")]
    NotFinite,
    /// The band `floor_margin ..= max_height` is empty.
    #[error("maximum flyable height is below the floor margin")]
    EmptyBand,
}

/// Where the vehicle may be sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightLimits {
    /// Hard box the vehicle never leaves (world frame).
    pub safe_box: SceneBox,
    /// Maximum flyable height H (world z, metres).
    pub max_height: f32,
    /// Minimum height (world z, metres).
    pub floor_margin: f32,
}

impl FlightLimits {
    /// Validated limits.
    pub fn new(
        safe_box: SceneBox,
        max_height: f32,
        floor_margin: f32,
    ) -> Result<Self, LimitsError> {
        if !(max_height.is_finite() && floor_margin.is_finite()) {
            return Err(LimitsError::NotFinite);
        }
        if max_height < floor_margin {
            return Err(LimitsError::EmptyBand);
        }
        Ok(Self {
            safe_box,
            max_height,
            floor_margin,
        })
    }

    /// The box flyable points lie in on a `G`-grid over `scene`: the safe box above the
    /// floor margin, up to the top of the voxel layer holding H. H bounds the voxel
    /// index, as in the reference (z index <= H): with 1 m voxels, H = 2 admits the layer
    /// [2, 3) m, the lowest one clear of the ground's dilation, so the evaluation's
    /// H = 2 stage stays flyable.
    pub fn band<const G: usize>(&self, scene: &SceneBox) -> Option<SceneBox> {
        let vz = scene.voxel_size::<G>().z;
        let layer = libm::floorf((self.max_height - scene.min.z) / vz);
        let top = scene.min.z + (layer + 1.0) * vz;
        let mut b = self.safe_box;
        b.min.z = b.min.z.max(self.floor_margin);
        b.max.z = b.max.z.min(top);
        (b.min.iter().zip(b.max.iter()).all(|(lo, hi)| lo <= hi)).then_some(b)
    }

    /// Whether `p` is finite and inside [`FlightLimits::band`].
    pub fn admits<const G: usize>(&self, scene: &SceneBox, p: &Vec3) -> bool {
        p.iter().all(|v| v.is_finite()) && self.band::<G>(scene).is_some_and(|b| b.contains(p))
    }
}
