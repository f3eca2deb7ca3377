//! The MAVLink connection to the flight controller: a UDP socket, MAVLink 2 frames out,
//! every datagram in framed and checked by `mavparse` (malformed input counted, never
//! fatal).
//!
//! `udpout:HOST:PORT` binds an ephemeral port and sends to HOST:PORT; `udpin:HOST:PORT`
//! binds HOST:PORT and answers whoever last sent it a well-formed frame (noise from
//! another address cannot take the link over). Until then nothing can be sent.

use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use serde::Serialize;
use thiserror::Error;

use crate::mavparse::{MalformedCounts, Received, encode_v2, parse_datagram};

/// Why the link could not be opened.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The endpoint string is not `udpin:HOST:PORT` or `udpout:HOST:PORT`.
    #[error("endpoint {0:?}: expected udpin:HOST:PORT or udpout:HOST:PORT")]
    BadEndpoint(String),
    /// The host did not resolve.
    #[error("endpoint {0:?}: cannot resolve address")]
    Resolve(String),
    /// The socket could not be set up.
    #[error("socket: {0}")]
    Io(#[from] std::io::Error),
}

/// Where the link talks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to this address from an ephemeral port.
    UdpOut(SocketAddr),
    /// Listen on this address; reply to the sender.
    UdpIn(SocketAddr),
}

impl Endpoint {
    /// Parses `udpout:HOST:PORT` or `udpin:HOST:PORT`.
    pub fn parse(s: &str) -> Result<Self, LinkError> {
        let (kind, addr) = s
            .split_once(':')
            .ok_or_else(|| LinkError::BadEndpoint(s.into()))?;
        if !matches!(kind, "udpin" | "udpout") || !addr.contains(':') {
            return Err(LinkError::BadEndpoint(s.into()));
        }
        let sa = addr
            .to_socket_addrs()
            .map_err(|_| LinkError::Resolve(s.into()))?
            .next()
            .ok_or_else(|| LinkError::Resolve(s.into()))?;
        Ok(if kind == "udpin" {
            Endpoint::UdpIn(sa)
        } else {
            Endpoint::UdpOut(sa)
        })
    }
}

/// Traffic counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Datagrams received.
    pub datagrams_in: u64,
    /// Well-formed frames received.
    pub frames_in: u64,
    /// Frames sent.
    pub frames_out: u64,
    /// Frames that could not be sent (no peer yet, or a socket error).
    pub send_failures: u64,
}

/// The MAVLink link.
#[derive(Debug)]
pub struct Link {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    fixed_peer: bool,
    system_id: u8,
    component_id: u8,
    sequence: u8,
    malformed: MalformedCounts,
    stats: LinkStats,
    buf: Vec<u8>,
}

impl Link {
    /// Opens the socket for `endpoint`, sending as `system_id` / `component_id`.
    pub fn open(endpoint: Endpoint, system_id: u8, component_id: u8) -> Result<Self, LinkError> {
        let (socket, peer, fixed_peer) = match endpoint {
            Endpoint::UdpOut(to) => {
                let bind: SocketAddr = if to.is_ipv4() {
                    "0.0.0.0:0".parse()
                } else {
                    "[::]:0".parse()
                }
                .expect("literal address");
                (UdpSocket::bind(bind)?, Some(to), true)
            }
            Endpoint::UdpIn(at) => (UdpSocket::bind(at)?, None, false),
        };
        Ok(Self {
            socket,
            peer,
            fixed_peer,
            system_id,
            component_id,
            sequence: 0,
            malformed: MalformedCounts::default(),
            stats: LinkStats::default(),
            buf: vec![0u8; 65_536],
        })
    }

    /// The local address (tests connect to it).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The address frames go to, once known.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Malformed input so far.
    pub fn malformed(&self) -> MalformedCounts {
        self.malformed
    }

    /// Traffic so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Sends one message as a MAVLink 2 frame; `false` when it could not go out (no
    /// peer yet, or a socket error: counted and logged, never fatal).
    pub fn send(&mut self, message: &MavMessage) -> bool {
        let Some(peer) = self.peer else {
            self.stats.send_failures += 1;
            return false;
        };
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let bytes = encode_v2(header, message);
        match self.socket.send_to(&bytes, peer) {
            Ok(_) => {
                self.stats.frames_out += 1;
                true
            }
            Err(e) => {
                self.stats.send_failures += 1;
                log::debug!("send to {peer} failed: {e}");
                false
            }
        }
    }

    /// Waits up to `wait` for a datagram, then drains whatever else is queued; returns
    /// the well-formed frames.
    pub fn recv(&mut self, wait: Duration) -> Vec<Received> {
        let mut out = Vec::new();
        let mut first = true;
        loop {
            let r = if first {
                first = false;
                let wait = wait.max(Duration::from_micros(100));
                if self.socket.set_nonblocking(false).is_err()
                    || self.socket.set_read_timeout(Some(wait)).is_err()
                {
                    return out;
                }
                self.socket.recv_from(&mut self.buf)
            } else {
                if self.socket.set_nonblocking(true).is_err() {
                    return out;
                }
                self.socket.recv_from(&mut self.buf)
            };
            match r {
                Ok((n, from)) => {
                    self.stats.datagrams_in += 1;
                    let frames = parse_datagram(&self.buf[..n], &mut self.malformed);
                    if !frames.is_empty() && !self.fixed_peer {
                        self.peer = Some(from);
                    }
                    self.stats.frames_in += frames.len() as u64;
                    out.extend(frames);
                    if out.len() > 1000 {
                        return out;
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return out;
                }
                Err(e) => {
                    // ICMP port-unreachable and the like: the peer may come back.
                    log::debug!("recv: {e}");
                    return out;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType,
    };

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    #[test]
    fn endpoints_parse() {
        assert!(matches!(
            Endpoint::parse("udpout:127.0.0.1:14550"),
            Ok(Endpoint::UdpOut(_))
        ));
        assert!(matches!(
            Endpoint::parse("udpin:0.0.0.0:14551"),
            Ok(Endpoint::UdpIn(_))
        ));
        assert!(Endpoint::parse("tcp:127.0.0.1:1").is_err());
        assert!(Endpoint::parse("udpin:nohost").is_err());
    }

    #[test]
    fn udpin_learns_its_peer_only_from_valid_frames() {
        let mut server = Link::open(Endpoint::parse("udpin:127.0.0.1:0").unwrap(), 1, 191).unwrap();
        let at = server.local_addr().unwrap();
        assert!(!server.send(&hb()), "no peer yet");
        let noise = UdpSocket::bind("127.0.0.1:0").unwrap();
        noise.send_to(b"\xfd\x09garbage", at).unwrap();
        assert!(server.recv(Duration::from_millis(500)).is_empty());
        assert_eq!(server.peer(), None);
        assert!(server.malformed().total() > 0);

        let mut client = Link::open(Endpoint::UdpOut(at), 1, 1).unwrap();
        assert!(client.send(&hb()));
        let got = server.recv(Duration::from_millis(500));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.component_id, 1);
        assert_eq!(
            server.peer(),
            Some(client.local_addr().unwrap())
                .map(|a| SocketAddr::new("127.0.0.1".parse().unwrap(), a.port()))
        );
        assert!(server.send(&hb()));
        let back = client.recv(Duration::from_millis(500));
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].header.component_id, 191);
    }
}
