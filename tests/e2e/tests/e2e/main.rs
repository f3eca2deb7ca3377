//! The end-to-end tests: real `hestia-vehicle`, `hestia-firmware` and `hestia` processes
//! on loopback. One test binary (linking it is most of its build), one module per theme;
//! the runs take the `serial()` lock, one at a time.

mod autopilots;
mod clock;
mod failsafe;
mod faults;
mod mission;
mod mount;
mod pi;
mod policy;
mod service;
mod stereo;
mod transit;
