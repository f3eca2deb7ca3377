//! MAVLink FTP on the companion's link: the server core ([`hestia_mavlink::ftp`], which
//! the client `hestia flash` uploads with is tested against) behind a thin endpoint of
//! the program's own: addressing, each sender's idle reset, refused while flying.
//!
//! - [`endpoint`]: the server on the MAVLink link.

pub mod endpoint;

pub use endpoint::FtpEndpoint;
