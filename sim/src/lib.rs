//! Hestia host simulator: meshes, scenes, ground truth, rendering, metrics and the NBV environment.

pub mod dataset;
pub mod mesh;
pub mod placement;
pub mod procedural;
pub mod render;
pub mod truth;
pub mod vehicle;
