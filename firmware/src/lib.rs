//! Hestia's onboard program: it flies the next-best-view mission on a companion
//! computer, talking MAVLink 2 over UDP to the flight controller and owning a depth camera.
//!
//! - [`config`]: the one TOML file, checked at start-up;
//! - [`frames`]: the only ENU <-> NED conversion;
//! - [`link`] / [`mavparse`]: the MAVLink socket, malformed input counted;
//! - [`command`]: acknowledged, retried, or failed commands;
//! - [`safety`]: the guard every setpoint passes;
//! - [`camera`]: depth cameras (SITL over TCP, replay, recorder);
//! - [`mission`]: the pure, clock-driven state machine;
//! - [`planners`]: planners by name (the learned policy plugs in there).

pub mod camera;
pub mod clock;
pub mod command;
pub mod config;
pub mod frames;
pub mod history;
pub mod link;
pub mod mavparse;
pub mod mission;
pub mod planners;
pub mod policy;
pub mod safety;
