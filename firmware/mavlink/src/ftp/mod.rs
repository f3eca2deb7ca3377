//! MAVLink FTP (the "File Transfer Protocol" service, carried in FILE_TRANSFER_PROTOCOL
//! messages): the server core, the client, and the wire format they share.
//!
//! The program hands each FILE_TRANSFER_PROTOCOL `payload` addressed to it to
//! [`FtpServer::handle_from`], with its sender's (system, component), and sends back what
//! it returns, in order, to that sender; the server keeps every file under one root
//! directory, within a total quota, and never panics on what it is sent. Sessions and
//! resends are each sender's own. Uploaded files are written in place (a refused upload
//! is removed); whatever activates them checks their CRC/SHA first.
//!
//! One module per idea:
//!
//! - [`wire`]: the 251-byte payload, opcodes, NAK error codes (pure; the client uses it);
//! - [`listing`]: ListDirectory's entry format (pure; both ends);
//! - [`crc`]: the CRC32 CalcFileCRC32 answers with (PX4's and ArduPilot's, not zlib's);
//! - [`jail`]: request paths resolved under the root, escapes refused;
//! - [`server`]: sessions and resends per sender, bursts, the quota, and the file
//!   operations;
//! - [`client`]: the ground side over a [`Link`](crate::link::Link) (pipelined writes,
//!   the CRC check), what `hestia flash` uploads with; its tests run it against
//!   [`server`] on loopback.
//!
//! The companion puts the server on its MAVLink link behind its own endpoint
//! (`hestia_firmware::ftp::FtpEndpoint`: addressing, refused while flying).
//!
//! The protocol is mavlink.io's; where it leaves room, [`server`] documents what was
//! chosen to work with PX4's and ArduPilot's clients' expectations, pymavlink's mavftp
//! and MAVSDK.

pub mod client;
pub mod crc;
mod disk;
pub mod jail;
pub mod listing;
pub mod server;
pub mod wire;

#[cfg(test)]
mod tests;

pub use client::{FtpClient, FtpClientError, FtpOptions, Progress, UploadReport};
pub use crc::{FtpCrc32, ftp_crc32};
pub use jail::{Jail, JailError, Resolved};
pub use listing::{DirEntry, ListingError};
pub use server::{
    BURST_PACKETS, FtpError, FtpLimits, FtpServer, ONLY_SENDER, RESEND_SENDERS, Sender,
};
pub use wire::{
    Data, HEADER_LEN, MAX_DATA, Nak, NakError, Opcode, PAYLOAD_LEN, Payload, RawHeader, WireError,
};
