//! `hestia-vehicle`: a mock flight controller with a SITL depth camera.
//!
//! No real autopilot SITL can be installed here, so this imitates what a companion
//! computer sees of ArduPilot copter or PX4 over MAVLink 2 / UDP: heartbeats, telemetry,
//! modes, arming, command results, position targets, the gimbal manager, a geofence and
//! ground contact, on a simulated clock that can run faster than real time. Its camera
//! renders depth at the true pose with [`crate::render`] and scores what it handed out
//! against [`crate::truth`], so a SITL run can be graded.
//!
//! The logic ([`autopilot`], [`dynamics`], [`collision`], [`enu_ned`], [`dropout`]) is pure and stepped by
//! the caller; [`link`], [`telemetry`], [`camera_server`] and [`run`](mod@run) add the sockets
//! and the clock; [`args`] holds the process's flags. What the vehicle process tells its supervisor is typed in [`events`];
//! the `hestia-sitl` crate pairs it with the onboard program and launches both.

pub mod args;
pub mod autopilot;
pub mod camera_server;
pub mod collision;
pub mod dropout;
pub mod dynamics;
pub mod enu_ned;
pub mod events;
pub mod faults;
pub mod info;
pub mod link;
pub mod modes;
pub mod run;
pub mod telemetry;

pub use args::VehicleArgs;
pub use autopilot::{Autopilot, AutopilotConfig, Flavour, Mode};
pub use events::{Crash, DropoutReport, Report, VehicleEvent};
pub use run::run;
