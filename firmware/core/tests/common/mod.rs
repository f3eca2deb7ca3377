//! Test fixtures shared by the core's integration tests and benches: analytic depth
//! images of boxes, so no renderer is needed.

#![allow(dead_code)]

use hestia_core::limits::FlightLimits;
use hestia_core::observation::{ObservationBuffers, POSE_LEN, grid_tensor_len, write_observation};
use hestia_core::planner::{ImageView, PlanContext};
use hestia_core::route::Reach;
use hestia_core::{CameraPose, Grid20, Intrinsics, SceneBox, Vec3};

/// Ray / axis-aligned box intersection: entry distance along `dir`, if any.
pub fn ray_box(origin: &Vec3, dir: &Vec3, b: &SceneBox) -> Option<f32> {
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for a in 0..3 {
        if dir[a] == 0.0 {
            if origin[a] < b.min[a] || origin[a] > b.max[a] {
                return None;
            }
        } else {
            let inv = 1.0 / dir[a];
            let (mut lo, mut hi) = ((b.min[a] - origin[a]) * inv, (b.max[a] - origin[a]) * inv);
            if lo > hi {
                std::mem::swap(&mut lo, &mut hi);
            }
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
    }
    (t0 <= t1).then_some(t0)
}

/// Z-depth image of the union of `boxes` seen from `pose` (infinity where nothing is hit).
pub fn box_depth(k: &Intrinsics, pose: &CameraPose, boxes: &[SceneBox]) -> Vec<f32> {
    let rot = pose.rotation();
    let mut out = vec![f32::INFINITY; k.pixels()];
    for v in 0..k.height {
        for u in 0..k.width {
            let ray = k.pixel_ray(u, v);
            let dir = rot * ray;
            let best = boxes
                .iter()
                .filter_map(|b| ray_box(&pose.position, &dir, b))
                .fold(f32::INFINITY, f32::min);
            // `dir` has unit optical z, so the parameter is the z-depth.
            out[(v * k.width + u) as usize] = best;
        }
    }
    out
}

/// Observation buffers for a 20-grid and a 64 x 64 image, allocated once.
pub struct Observation {
    pub grid: Vec<f32>,
    pub pose: [f32; POSE_LEN],
    pub image: Vec<f32>,
}

impl Observation {
    pub fn new() -> Self {
        Self {
            grid: vec![0.0; grid_tensor_len::<20>()],
            pose: [0.0; POSE_LEN],
            image: vec![0.0; 64 * 64],
        }
    }

    /// Writes the observation of `grid` from `pose` (H = 10 m) with the 300 x 300
    /// camera image `gray`; allocates nothing.
    pub fn write(&mut self, grid: &Grid20, pose: &CameraPose, gray: &[f32]) {
        let gray = ImageView {
            width: 300,
            height: 300,
            data: gray,
        };
        let out = ObservationBuffers {
            grid: &mut self.grid,
            pose: &mut self.pose,
            image: &mut self.image,
            image_width: 64,
            image_height: 64,
        };
        write_observation(grid, pose, 10.0, &Intrinsics::default(), Some(gray), out).unwrap();
    }
}

/// The planning state after the first view of a 30-view mission, without an image.
pub fn first_view<'a>(
    grid: &'a Grid20,
    pose: CameraPose,
    limits: FlightLimits,
    k: Intrinsics,
    reach: &'a Reach<20>,
) -> PlanContext<'a, 20> {
    PlanContext {
        grid,
        pose,
        limits,
        intrinsics: k,
        views_taken: 1,
        budget: 30,
        image: None,
        reach,
    }
}
