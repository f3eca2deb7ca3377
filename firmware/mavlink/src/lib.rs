//! Hestia's MAVLink edge, shared by the companion (`hestia-firmware`), the ground side
//! (`hestia flash`) and the tests: what goes over the wire and how, and nothing of what
//! the companion does with it (no inference, no config, no clock, no mission).
//!
//! - [`link`]: the UDP link (`udpin:` / `udpout:`), its framing counts, pinning to the
//!   autopilot, which unsigned messages pass;
//! - [`mavparse`]: datagrams split into frames, malformed input counted, never fatal;
//! - [`signing`]: MAVLink 2 signing, and its timestamp across restarts
//!   ([`signing::persist`]);
//! - [`ftp`]: MAVLink FTP: the wire format, the CRC, the jail, the listing format, the
//!   server core (sessions, resends, quota, file operations) and the client, tested
//!   together; the companion serves it behind a thin endpoint of its own (addressing,
//!   refused while flying);
//! - [`ground`]: the ground-command contract (the start, abort and model commands, the
//!   model actions, the SHA lines, a ground station's ids).

pub mod ftp;
pub mod ground;
pub mod link;
pub mod mavparse;
pub mod signing;
