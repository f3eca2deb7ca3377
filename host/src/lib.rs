//! The parts of the `hestia` command line that other crates use: the model flasher and
//! its MAVLink FTP client, which the end-to-end tests time uploads with (one client, not
//! a second copy in the tests), and the replay of flight recordings.

pub mod flash;
pub mod replay;
