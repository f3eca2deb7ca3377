//! Hestia's onboard program: it flies the next-best-view mission on a companion
//! computer, talking MAVLink 2 over UDP to the flight controller and owning a depth camera.
//!
//! One module per role, data flowing one way (camera -> fusion -> observation -> planner
//! -> guard -> link):
//!
//! - [`config`]: the one TOML file, parsed into validated types at start-up;
//! - the MAVLink link, parser, signing, FTP server core and the ground-command contract
//!   are the `hestia_mavlink` crate's (shared with `hestia flash` and the tests);
//! - [`camera_source`]: depth cameras (SITL over TCP, replay, recorder);
//! - [`telemetry`]: what the flight controller reports, as state, in the EKF origin's
//!   frame ([`reference`]); [`streams`] and [`gimbal`], what it is asked for and how its
//!   camera is pointed;
//! - [`session`]: the vehicle session (discovery, handshake, failsafes, landing, stop);
//! - [`views`]: the view cycle (fly, settle, capture, fuse, plan), and [`scan`], what it
//!   fuses into and plans from (the grid, the last capture, the planner), which
//!   `hestia replay` drives from a recording;
//! - [`planners`] / [`fallback`]: planners by name, and the one fallback path;
//! - [`policy`]: the learned planner (an ONNX model run by tract);
//! - [`safety`]: the guard every setpoint passes;
//! - [`messages`] / [`command`]: what is sent, and acknowledged, retried commands;
//! - [`enu_ned`]: the only ENU <-> NED conversion;
//! - [`ftp`]: the MAVLink FTP endpoint (addressing, refused while flying) over
//!   `hestia_mavlink`'s server;
//! - [`mission`]: the pure, clock-driven router between session and view cycle, and
//!   [`output`], what it asks the program to do;
//! - [`report`]: the `HESTIA_RESULT` summary, a typed contract;
//! - [`recorder`]: the flight recorder (one MCAP file per mission, Foxglove schemas) and
//!   its reader;
//! - [`service`]: the long-lived service around missions (idle, start command, start
//!   interlock, abort), and [`models`], the model store (activation, rollback).

pub mod camera_source;
pub mod clock;
pub mod command;
pub mod config;
pub mod enu_ned;
pub mod fallback;
pub mod ftp;
pub mod gimbal;
pub mod messages;
pub mod mission;
pub mod models;
pub mod modes;
pub mod mount;
pub mod output;
pub mod planners;
pub mod policy;
pub mod priority;
pub mod recorder;
pub mod reference;
pub mod report;
pub mod retry;
pub mod safety;
pub mod scan;
pub mod service;
pub mod session;
pub mod streams;
pub mod telemetry;
pub mod timeline;
pub mod timesync;
pub mod views;
