//! The network's shape: widths and image size. Recorded in every exported model.

use serde::{Deserialize, Serialize};

/// Widths and input sizes of the hierarchical policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    /// Grid resolution G of the grid tensor (the network's strides assume 20).
    pub grid: usize,
    /// Output channels of the three 3-D convolutions (proposal net and grid encoder alike).
    pub grid_widths: [usize; 3],
    /// Side of the square grayscale image the network reads.
    pub image_size: usize,
    /// Output channels of the three 2-D convolutions of the image encoder.
    pub image_widths: [usize; 3],
    /// Width of the pooled image feature after its linear layer.
    pub image_features: usize,
    /// Width of the fused feature (pose, image, look-at features).
    pub fuse: usize,
    /// Width of the two hidden layers of the policy and value heads.
    pub head: usize,
    /// Negative slope of every leaky ReLU.
    pub leaky_slope: f64,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            grid: hestia_core::DEFAULT_G,
            grid_widths: [8, 16, 32],
            image_size: 64,
            image_widths: [8, 16, 16],
            image_features: 32,
            fuse: 128,
            head: 64,
            leaky_slope: 0.01,
        }
    }
}

impl PolicyConfig {
    /// A very small network for tests (same layers, fewer channels, 32 px image).
    pub fn tiny() -> Self {
        Self {
            grid_widths: [4, 4, 8],
            image_size: 32,
            image_widths: [4, 4, 4],
            image_features: 8,
            fuse: 16,
            head: 16,
            ..Self::default()
        }
    }

    /// Spatial sizes of the three 3-D levels (20 -> 20, 10, 5).
    pub fn grid_levels(&self) -> [usize; 3] {
        let l1 = self.grid;
        // k3 s2 p2 d2, then k3 s2 p4 d4: the reference's sizes.
        let l2 = (l1 + 2 * 2 - 2 * 2 - 1) / 2 + 1;
        let l3 = (l2 + 2 * 4 - 4 * 2 - 1) / 2 + 1;
        [l1, l2, l3]
    }

    /// Length of the look-at feature: every level's channels.
    pub fn view_features(&self) -> usize {
        self.grid_widths.iter().sum()
    }

    /// Input width of the fusion layer: pose, image feature, view feature.
    pub fn fuse_input(&self) -> usize {
        hestia_core::observation::POSE_LEN + self.image_features + self.view_features()
    }

    /// Checks that the widths make a usable network.
    pub fn validate(&self) -> Result<(), String> {
        if self.grid < 8 {
            return Err(format!("grid {} is too small (needs >= 8)", self.grid));
        }
        if self.image_size < 16 {
            return Err(format!(
                "image size {} is too small (needs >= 16)",
                self.image_size
            ));
        }
        let widths = self.grid_widths.iter().chain(&self.image_widths);
        if widths
            .chain([&self.image_features, &self.fuse, &self.head])
            .any(|&w| w == 0)
        {
            return Err("every width must be non-zero".into());
        }
        if !(self.leaky_slope.is_finite() && self.leaky_slope >= 0.0) {
            return Err("leaky slope must be finite and >= 0".into());
        }
        Ok(())
    }
}
