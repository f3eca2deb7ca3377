//! Hestia's planning core.
//!
//! Everything the planner computes about the world lives here, once: the voxel-face
//! grid, depth fusion, the nearest collision-free point, the action mapping, the
//! planners that fly on the vehicle and the observation contract the learned policy
//! reads (with the ONNX metadata keys and tensor names a model carries). The simulator,
//! the trainer and the onboard program all link this crate, so the observation a policy
//! sees in training is byte-for-byte the one it sees in flight. The depth camera's
//! transport is not planning: it is its own crate, `hestia-wire`.
//!
//! The crate is `#![no_std]` without `alloc`: no I/O, no clock, no heap. All storage is
//! fixed-size arrays sized by the grid resolution `G` (a const generic); callers
//! provide output buffers.

#![no_std]

pub mod action;
pub mod camera;
pub mod coverage;
pub mod dda;
pub mod fusion;
pub mod grid;
pub mod limits;
pub mod mount;
pub mod observation;
pub mod planner;
pub mod rng;
pub mod route;
pub mod scene;
pub mod schedule;
pub mod snap;

pub use camera::{CameraFrame, CameraPose, Intrinsics};
pub use grid::{Face, VoxelGrid, VoxelState};
pub use scene::{SceneBox, Vec3, Voxel};

/// The paper's grid resolution: 20 x 20 x 20 voxels of 1 m over the default scene.
pub const DEFAULT_G: usize = 20;

/// The grid the paper (and the default model) uses.
pub type Grid20 = VoxelGrid<DEFAULT_G>;
