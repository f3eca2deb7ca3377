//! Simulated depth cameras: the paper's ideal one and the stereo cameras the companion
//! flies with (`--camera paper|d435|d455|oak-d`).
//!
//! A stereo profile has its camera's resolution, field of view and useful range (the
//! intrinsics of `deploy/`'s example configs) and degrades the rendered depth the way
//! stereo matching does:
//!
//! - **noise**: Gaussian, with the RMS error of Intel's D400 tuning guide,
//!   `sigma(z) = z^2 * subpixel / (fx * baseline)` (subpixel 0.08, its typical figure);
//! - **holes at depth edges**: the band beside a nearer surface that the second imager
//!   cannot see (on the side away from it: the "left invalid band"), where no disparity
//!   can be matched, is no return;
//! - **no return** (0) where nothing is hit (sky, textureless distance) and nearer than
//!   the minimum range, as the cameras report it; a far surface keeps its noisy depth.
//!
//! The noise is drawn from the frame's own pose and pixels, so a frame degrades the same
//! way every time it is rendered (benchmarks and replays are repeatable).

use std::fmt;
use std::str::FromStr;

use hestia_core::camera::{CameraPose, Intrinsics};
use hestia_core::rng::SplitMix64;

use crate::render::NO_HIT;

/// A simulated camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CameraProfile {
    /// The paper's ideal camera: 300 x 300, 82 degrees square, 0.1 to 60 m, exact depth.
    #[default]
    Paper,
    /// Intel RealSense D435(i), depth at 848 x 480: 50 mm baseline, 0.3 to 4 m.
    D435,
    /// Intel RealSense D455, depth at 848 x 480: 95 mm baseline, 0.6 to 6 m.
    D455,
    /// Luxonis OAK-D, stereo depth at 640 x 400: 75 mm baseline, 0.35 to 6 m.
    OakD,
}

/// Stereo matching's errors, per camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoNoise {
    /// Distance between the two imagers (m).
    pub baseline_m: f32,
    /// RMS disparity error (pixels).
    pub subpixel: f32,
}

impl CameraProfile {
    /// Every profile, in the order the benchmark reports them.
    pub const ALL: [Self; 4] = [Self::Paper, Self::D435, Self::D455, Self::OakD];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::D435 => "d435",
            Self::D455 => "d455",
            Self::OakD => "oak-d",
        }
    }

    /// The camera's intrinsics and range (`deploy/`'s example configs for the real ones).
    pub fn intrinsics(self) -> Intrinsics {
        let k = |width, height, f, cx, cy, min_range, max_range| Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx,
            cy,
            min_range,
            max_range,
        };
        match self {
            Self::Paper => Intrinsics::default(),
            Self::D435 => k(848, 480, 424.2291, 423.9263, 235.0463, 0.3, 4.0),
            Self::D455 => k(848, 480, 431.0, 424.0, 240.0, 0.6, 6.0),
            Self::OakD => k(640, 400, 441.2515, 319.22, 201.85, 0.35, 6.0),
        }
    }

    /// Its stereo errors (`None`: exact depth).
    pub fn noise(self) -> Option<StereoNoise> {
        let n = |baseline_m| StereoNoise {
            baseline_m,
            subpixel: 0.08,
        };
        match self {
            Self::Paper => None,
            Self::D435 => Some(n(0.050)),
            Self::D455 => Some(n(0.095)),
            Self::OakD => Some(n(0.075)),
        }
    }

    /// Degrades a depth frame rendered with [`Self::intrinsics`] (row-major z-depth,
    /// [`NO_HIT`] where nothing was hit) as this camera would have measured it; `seed`
    /// picks the noise (the same seed, the same frame).
    pub fn degrade(self, depth: &mut [f32], seed: u64) {
        if let Some(noise) = self.noise() {
            noise.apply(&self.intrinsics(), depth, seed);
        }
    }
}

impl StereoNoise {
    /// RMS depth error at `z` metres for a camera of focal length `fx` pixels.
    pub fn sigma(&self, fx: f32, z: f32) -> f32 {
        z * z * self.subpixel / (fx * self.baseline_m)
    }

    /// See [`CameraProfile::degrade`].
    pub fn apply(&self, k: &Intrinsics, depth: &mut [f32], seed: u64) {
        let w = k.width as usize;
        if w == 0 || depth.len() != w * k.height as usize {
            return;
        }
        let fb = k.fx * self.baseline_m;
        let mut rng = SplitMix64::new(seed);
        for row in depth.chunks_exact_mut(w) {
            // The second imager sits `baseline` to the right: a pixel at column u with
            // disparity d lands on column u - d there, and a nearer surface to its right
            // that lands on or left of that column hides it. Walking right to left, keep
            // the leftmost landing column seen.
            let mut leftmost = f32::INFINITY;
            for (u, z) in row.iter_mut().enumerate().rev() {
                let z_m = *z;
                let hit = z_m.is_finite() && z_m > 0.0 && z_m < NO_HIT;
                let lands = if hit {
                    u as f32 - fb / z_m
                } else {
                    f32::INFINITY
                };
                let hidden = hit && leftmost <= lands;
                leftmost = leftmost.min(lands);
                *z = if !hit || hidden || z_m < k.min_range {
                    0.0
                } else {
                    (z_m + self.sigma(k.fx, z_m) * gaussian(&mut rng)).max(f32::MIN_POSITIVE)
                };
            }
        }
    }
}

/// The noise seed of a frame taken from `pose`: its bits, so that a view rendered again
/// degrades the same way.
pub fn frame_seed(pose: &CameraPose) -> u64 {
    let p = pose.position;
    [p.x, p.y, p.z, pose.yaw, pose.pitch]
        .iter()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
            (h ^ u64::from(v.to_bits())).wrapping_mul(0x0000_0100_0000_01b3)
        })
}

/// A standard normal draw (Box-Muller).
fn gaussian(rng: &mut SplitMix64) -> f32 {
    let u1 = rng.next_f32().max(f32::MIN_POSITIVE);
    let u2 = rng.next_f32();
    (-2.0 * u1.ln()).sqrt() * (core::f32::consts::TAU * u2).cos()
}

impl fmt::Display for CameraProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CameraProfile {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Self::ALL.iter().map(|p| p.name()).collect();
                format!("unknown camera {s:?}: one of {}", names.join(", "))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A D435 frame of one depth everywhere but `near` metres from column `edge` on.
    fn wall_and_box(far: f32, near: f32, edge: usize) -> (Intrinsics, Vec<f32>) {
        let k = CameraProfile::D435.intrinsics();
        let w = k.width as usize;
        let depth = (0..k.pixels())
            .map(|i| if i % w >= edge { near } else { far })
            .collect();
        (k, depth)
    }

    #[test]
    fn the_paper_camera_is_exact() {
        let (_, mut depth) = wall_and_box(3.0, 1.0, 400);
        let before = depth.clone();
        CameraProfile::Paper.degrade(&mut depth, 1);
        assert_eq!(depth, before);
    }

    /// Noise of the guide's RMS on a flat wall, the same for the same seed.
    #[test]
    fn a_wall_is_noisy_by_the_guides_rms() {
        let (k, mut depth) = wall_and_box(2.0, 2.0, 0);
        CameraProfile::D435.degrade(&mut depth, 7);
        let n = depth.len() as f32;
        let mean = depth.iter().sum::<f32>() / n;
        let rms = (depth.iter().map(|z| (z - mean).powi(2)).sum::<f32>() / n).sqrt();
        let want = CameraProfile::D435.noise().unwrap().sigma(k.fx, 2.0);
        assert!((want - 0.0151).abs() < 0.0005, "sigma(2 m) {want}");
        assert!((rms / want - 1.0).abs() < 0.05, "rms {rms}, want {want}");
        assert!((mean - 2.0).abs() < 0.001, "mean {mean}");
        assert!(depth.iter().all(|&z| z > 0.0), "a flat wall has no holes");
        let (_, mut again) = wall_and_box(2.0, 2.0, 0);
        CameraProfile::D435.degrade(&mut again, 7);
        assert_eq!(depth, again);
        let (_, mut other) = wall_and_box(2.0, 2.0, 0);
        CameraProfile::D435.degrade(&mut other, 8);
        assert_ne!(depth, other);
    }

    /// Beside a box's left edge the wall behind is a hole as wide as the disparity step:
    /// `fx * baseline * (1 / near - 1 / far)` pixels; the box itself and the wall farther
    /// left are measured.
    #[test]
    fn a_depth_edge_leaves_the_occluded_band_empty() {
        let (k, mut depth) = wall_and_box(3.0, 1.0, 400);
        CameraProfile::D435.degrade(&mut depth, 3);
        let band = k.fx * 0.05 * (1.0 / 1.0 - 1.0 / 3.0);
        let w = k.width as usize;
        for row in depth.chunks_exact(w) {
            let holes: Vec<usize> = (0..w).filter(|&u| row[u] == 0.0).collect();
            assert!(
                (holes.len() as f32 - band).abs() <= 1.0,
                "{} holes, band {band}",
                holes.len()
            );
            assert!(
                holes
                    .iter()
                    .all(|&u| u < 400 && u as f32 >= 400.0 - band - 1.0)
            );
        }
    }

    #[test]
    fn no_hit_and_too_near_are_no_return() {
        let (_, mut depth) = wall_and_box(NO_HIT, 0.2, 800);
        CameraProfile::D435.degrade(&mut depth, 1);
        assert!(depth.iter().all(|&z| z == 0.0));
    }

    #[test]
    fn profiles_parse_by_name() {
        for p in CameraProfile::ALL {
            assert_eq!(p.name().parse::<CameraProfile>(), Ok(p));
            p.intrinsics().validate().unwrap();
        }
        let e = "d415".parse::<CameraProfile>().unwrap_err();
        assert!(e.contains("paper, d435, d455, oak-d"), "{e}");
    }
}
