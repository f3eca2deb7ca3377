//! Hestia host simulator: meshes, scenes, ground truth, rendering, metrics and the NBV environment.

pub mod mesh;
pub mod truth;
