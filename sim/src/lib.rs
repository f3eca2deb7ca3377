//! Hestia host simulator: meshes, scenes, ground truth (with the evaluation-only fine
//! grid), rendering, spatial indexes, metrics, the per-placement ceiling and the NBV
//! environment, plus the mock flight controller (`vehicle`).

pub mod ceiling;
pub mod dataset;
pub mod env;
pub mod episode;
pub mod evalgrid;
pub mod mesh;
pub mod metrics;
pub mod oracle;
pub mod placement;
pub mod procedural;
pub mod profile;
pub mod recon;
pub mod render;
pub mod spatial;
pub mod surface;
pub mod transit;
pub mod truth;
pub mod vehicle;
