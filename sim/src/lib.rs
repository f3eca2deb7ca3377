//! Hestia host simulator: meshes, scenes, ground truth, rendering, metrics and the NBV environment.

pub mod dataset;
pub mod env;
pub mod episode;
pub mod mesh;
pub mod metrics;
pub mod oracle;
pub mod placement;
pub mod procedural;
pub mod render;
pub mod truth;
pub mod vehicle;
