//! The camera's mount: `hestia_core::mount`, which the simulator's camera shares, configured
//! by `[camera.mount]` (`config/parse.rs`).

pub use hestia_core::mount::{BodyAttitude, Mount, MountAttitude, Posed};
