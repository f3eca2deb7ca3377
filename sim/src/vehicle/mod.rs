//! `hestia-vehicle`: a mock flight controller with a SITL depth camera.
//!
//! No real autopilot SITL can be installed here, so this imitates what a companion
//! computer sees of ArduPilot copter or PX4 over MAVLink 2 / UDP: heartbeats, telemetry,
//! modes, arming, command results, position targets, the gimbal manager, a geofence and
//! ground contact, on a simulated clock that can run faster than real time. Its camera
//! renders depth at the true pose with [`crate::render`] and scores what it handed out
//! against [`crate::truth`], so a SITL run can be graded.
//!
//! The logic ([`autopilot`], [`dynamics`], [`frames`]) is pure and stepped by the caller;
//! [`link`], [`camera`] and [`run`] add the sockets and the clock.

pub mod autopilot;
pub mod camera;
pub mod dynamics;
pub mod frames;
pub mod link;
pub mod run;
pub mod sitl;

pub use autopilot::{Autopilot, AutopilotConfig, Flavour, Mode};
pub use run::{Report, VehicleArgs, run};
