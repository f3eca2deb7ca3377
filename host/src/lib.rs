//! The parts of the `hestia` command line that other crates use: the model flasher and
//! its MAVLink FTP client, which the end-to-end tests time uploads with (one client, not
//! a second copy in the tests), the replay of flight recordings, and the reconstruction
//! from them.

pub mod flash;
pub mod reconstruct;
pub mod replay;
