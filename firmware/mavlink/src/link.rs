//! The MAVLink connection to the flight controller: a UDP socket, MAVLink 2 frames out,
//! every datagram in framed and checked by `mavparse` (malformed input counted, never
//! fatal).
//!
//! `udpout:HOST:PORT` binds an ephemeral port and sends to HOST:PORT; `udpin:HOST:PORT`
//! binds HOST:PORT and answers whoever sent it a well-formed frame, until an autopilot's
//! heartbeat pins the link to that sender: from then on only frames of that autopilot
//! (system and component) can move the peer, so one foreign datagram cannot repoint the
//! setpoint stream. Until a peer is known nothing can be sent.
//!
//! Each link knows which side it faces ([`Via`]): the flight controller's (the default),
//! the ground's, or one shared by both (a legacy setup); every frame it admits carries
//! that, so ground traffic never becomes telemetry. A ground link answers the sender of
//! the latest frame it admitted and is never pinned to an autopilot.
//!
//! Keyed ([`Link::sign_with`]), every frame sent is signed (MAVLink 2 signing) and frames
//! received are checked: a bad signature or a replayed timestamp is refused, MAVLink 1 is
//! refused, a timestamp from the future is refused, and an unsigned frame is refused
//! unless it is flight-controller telemetry ([`passes_unsigned`]) on the flight
//! controller's own link: that link is a wire on the vehicle, and autopilots sign per
//! link, so their telemetry may come unsigned; whatever commands the companion
//! (commands, FTP, anything else) must be signed, and on a ground or shared link every
//! frame must. Each refusal is counted.
//!
//! A turn reads at most [`RECV_DATAGRAMS`] datagrams, [`RECV_BYTES`] bytes and (past the
//! datagram that reaches it) [`RECV_FRAMES`] frames, so no flood holds the loop.
//! [`Link::sign_resuming`] starts from a persisted timestamp (see [`crate::signing::persist`]);
//! [`Link::sign_from_now`] (a short-lived client) believes only frames signed after it opened.

use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage};
use mavlink::{MavHeader, MavlinkVersion, Message as _};
use serde::Serialize;
use thiserror::Error;

use crate::mavparse::{
    Auth, MalformedCounts, Received, encode_v2, encode_v2_signed, parse_authenticated,
};
pub use crate::mavparse::{ReplyTo, Via};
use crate::signing::{
    Signer, SigningCounts, SigningKey, Verifier, start_floor, timestamp_now, trusted_timestamp,
    wall_now,
};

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
    /// Receive calls that stopped at their budget with datagrams still queued (a flood).
    pub recv_budget_hits: u64,
}

/// Most datagrams one [`Link::recv`] reads: the rest wait for the next loop turn, so a
/// flood cannot hold the loop (64 worst-case junk datagrams parse in a few ms).
pub const RECV_DATAGRAMS: usize = 64;
/// Most bytes one [`Link::recv`] reads.
pub const RECV_BYTES: usize = 128 * 1024;
/// Frames after which one [`Link::recv`] reads no further datagram.
pub const RECV_FRAMES: usize = 512;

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
    /// `udpin`: the autopilot the peer is pinned to, once heard.
    pinned: Option<(u8, u8)>,
    /// Which side this link faces.
    via: Via,
    signing: Option<(Signer, Verifier)>,
    refused: SigningCounts,
    /// Copies of every datagram in (`true`) and out, while tapped (the flight recorder).
    tap: Option<Vec<(bool, Vec<u8>)>>,
}

/// Whether an unsigned frame of `m` is let through on a keyed link: the flight
/// controller's telemetry and acknowledgements, nothing that commands the companion.
pub fn passes_unsigned(m: &MavMessage) -> bool {
    matches!(
        m,
        MavMessage::HEARTBEAT(_)
            | MavMessage::LOCAL_POSITION_NED(_)
            | MavMessage::ATTITUDE(_)
            | MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(_)
            | MavMessage::EXTENDED_SYS_STATE(_)
            | MavMessage::STATUSTEXT(_)
            | MavMessage::COMMAND_ACK(_)
            | MavMessage::SYS_STATUS(_)
            | MavMessage::HOME_POSITION(_)
            | MavMessage::GPS_GLOBAL_ORIGIN(_)
            | MavMessage::AUTOPILOT_VERSION(_)
            | MavMessage::GIMBAL_MANAGER_INFORMATION(_)
            | MavMessage::GIMBAL_MANAGER_STATUS(_)
            | MavMessage::RADIO_STATUS(_)
            | MavMessage::TIMESYNC(_)
    )
}

fn autopilot_heartbeat(r: &Received) -> bool {
    matches!(&r.message, MavMessage::HEARTBEAT(h) if matches!(
        h.autopilot,
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA | MavAutopilot::MAV_AUTOPILOT_PX4
    ))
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
            pinned: None,
            via: Via::FlightController,
            signing: None,
            refused: SigningCounts::default(),
            tap: None,
        })
    }

    /// Who this end sends as: (system, component).
    pub fn ids(&self) -> (u8, u8) {
        (self.system_id, self.component_id)
    }

    /// Says which side the link faces (the flight controller's until set).
    pub fn facing(mut self, via: Via) -> Self {
        self.via = via;
        self
    }

    /// Which side the link faces.
    pub fn via(&self) -> Via {
        self.via
    }

    /// Keys the link: signs everything sent as `link_id`, checks everything received
    /// (no floor: a short-lived client with nothing persisted).
    pub fn sign_with(&mut self, key: SigningKey, link_id: u8) {
        self.signing = Some((Signer::new(key.clone(), link_id), Verifier::new(key)));
    }

    /// Keys a short-lived client (`hestia flash`): it believes only frames signed after it
    /// opened. Every answer to it is: the companion signs at or above the newest timestamp
    /// it accepted, and the client's first frame carries the client's clock. So answers
    /// recorded in an earlier session (however recent) are replays, where
    /// [`sign_with`](Self::sign_with) would believe them.
    pub fn sign_from_now(&mut self, key: SigningKey, link_id: u8) {
        let now = timestamp_now();
        self.signing = Some((
            Signer::resume(key.clone(), link_id, now),
            Verifier::resume(key, now),
        ));
    }

    /// Keys the link as [`sign_with`](Self::sign_with) does, resuming from `persisted`
    /// (the timestamp a previous run saved): every stream's floor is that or the wall
    /// clock less a minute, whichever is higher, and our timestamps continue above it.
    pub fn sign_resuming(&mut self, key: SigningKey, link_id: u8, persisted: Option<u64>) {
        let floor = start_floor(persisted, wall_now());
        self.signing = Some((
            Signer::resume(key.clone(), link_id, floor),
            Verifier::resume(key, floor),
        ));
    }

    /// The timestamp to persist: the newest signed or accepted (`None` unkeyed).
    pub fn signing_timestamp(&self) -> Option<u64> {
        self.signing.as_ref().map(|(s, v)| s.last().max(v.newest()))
    }

    /// Whether the link is keyed.
    pub fn signed(&self) -> bool {
        self.signing.is_some()
    }

    /// Keeps copies of every datagram in and out (`true`), or stops (`false`).
    pub fn set_tap(&mut self, on: bool) {
        self.tap = on.then(Vec::new);
    }

    /// The datagrams tapped since the last call: (inbound, bytes).
    pub fn take_tapped(&mut self) -> Vec<(bool, Vec<u8>)> {
        self.tap.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// Frames refused by signing so far.
    pub fn refused(&self) -> SigningCounts {
        self.refused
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
        self.send_to(self.peer, message)
    }

    /// Sends one message to `to` (the peer when `None`), as [`Self::send`] does.
    pub fn send_to(&mut self, to: Option<SocketAddr>, message: &MavMessage) -> bool {
        let Some(peer) = to.or(self.peer) else {
            self.stats.send_failures += 1;
            return false;
        };
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let bytes = match &mut self.signing {
            // At least the newest accepted: a board whose clock is not set yet still
            // signs at the ground station's time, so its frames are not taken as old.
            Some((signer, verifier)) => {
                let now = timestamp_now().max(verifier.newest());
                encode_v2_signed(header, message, signer, now)
            }
            None => encode_v2(header, message),
        };
        match self.socket.send_to(&bytes, peer) {
            Ok(_) => {
                self.stats.frames_out += 1;
                if let Some(t) = &mut self.tap {
                    t.push((false, bytes));
                }
                true
            }
            Err(e) => {
                self.stats.send_failures += 1;
                log::debug!("send to {peer} failed: {e}");
                false
            }
        }
    }

    /// Waits up to `wait` for a datagram (zero: does not wait), then reads what else is
    /// queued, up to [`RECV_DATAGRAMS`] datagrams, [`RECV_BYTES`] bytes or
    /// [`RECV_FRAMES`] frames; returns the well-formed frames, each marked with the
    /// link's [`Via`].
    pub fn recv(&mut self, wait: Duration) -> Vec<Received> {
        let mut out = Vec::new();
        let mut first = true;
        let (mut datagrams, mut bytes) = (0usize, 0usize);
        if let Some((_, verifier)) = &mut self.signing {
            // Read once per call: the future bound needs no finer time than this.
            verifier.set_wall(trusted_timestamp(wall_now()));
        }
        loop {
            if datagrams >= RECV_DATAGRAMS || bytes >= RECV_BYTES || out.len() >= RECV_FRAMES {
                self.stats.recv_budget_hits += 1;
                return out;
            }
            let r = if first && !wait.is_zero() {
                first = false;
                let wait = wait.max(Duration::from_micros(100));
                if self.socket.set_nonblocking(false).is_err()
                    || self.socket.set_read_timeout(Some(wait)).is_err()
                {
                    return out;
                }
                self.socket.recv_from(&mut self.buf)
            } else {
                first = false;
                if self.socket.set_nonblocking(true).is_err() {
                    return out;
                }
                self.socket.recv_from(&mut self.buf)
            };
            match r {
                Ok((n, from)) => {
                    datagrams += 1;
                    bytes += n;
                    self.stats.datagrams_in += 1;
                    if let Some(t) = &mut self.tap {
                        t.push((true, self.buf[..n].to_vec()));
                    }
                    let frames = self.admit(n, from);
                    self.learn_peer(&frames, from);
                    self.stats.frames_in += frames.len() as u64;
                    out.extend(frames);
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

impl Link {
    /// The datagram's frames this link accepts (signing rules applied when keyed).
    fn admit(&mut self, n: usize, from: SocketAddr) -> Vec<Received> {
        let datagram = &self.buf[..n];
        let (via, from) = (self.via, Some(from));
        let Some((_, verifier)) = &mut self.signing else {
            return parse_authenticated(datagram, &mut self.malformed, None)
                .into_iter()
                .map(|(r, _)| Received { via, from, ..r })
                .collect();
        };
        let refused = &mut self.refused;
        let frames = parse_authenticated(datagram, &mut self.malformed, Some((verifier, refused)));
        let mut out = Vec::with_capacity(frames.len());
        for (r, auth) in frames {
            if r.version == MavlinkVersion::V1 {
                self.refused.mavlink1 += 1;
            } else if auth != Auth::Verified
                && !(via.passes_unsigned_telemetry() && passes_unsigned(&r.message))
            {
                self.refused.unsigned += 1;
                log::debug!("unsigned {} refused", r.message.message_name());
            } else {
                out.push(Received { via, from, ..r });
            }
        }
        out
    }

    /// `udpin`: answer the sender, until an autopilot pins the link to itself.
    fn learn_peer(&mut self, frames: &[Received], from: SocketAddr) {
        if self.fixed_peer || frames.is_empty() {
            return;
        }
        if self.via == Via::Ground {
            // No autopilot is on this side: whoever a ground station's heartbeat claims.
            self.peer = Some(from);
            return;
        }
        match self.pinned {
            None => {
                self.peer = Some(from);
                if let Some(r) = frames.iter().find(|r| autopilot_heartbeat(r)) {
                    let ids = (r.header.system_id as u8, r.header.component_id);
                    log::info!("link pinned to the autopilot {ids:?} at {from}");
                    self.pinned = Some(ids);
                }
            }
            Some((sys, comp)) => {
                let ours = frames
                    .iter()
                    .any(|r| (r.header.system_id as u8, r.header.component_id) == (sys, comp));
                if ours {
                    self.peer = Some(from);
                }
            }
        }
    }
}

/// The companion's links: the flight controller's, and the ground's when it has its own.
/// Frames come in marked with the link's [`Via`]; answers go back on the link a request
/// came in on; announcements (heartbeats) go on both.
#[derive(Debug)]
pub struct Links {
    /// The flight controller's link ([`Via::FlightController`], or [`Via::Shared`] when
    /// there is no ground link).
    pub fc: Link,
    /// The ground link ([`Via::Ground`]).
    pub ground: Option<Link>,
}

impl Links {
    /// The flight controller's link alone: it carries the ground's traffic too.
    pub fn shared(fc: Link) -> Self {
        Self {
            fc: fc.facing(Via::Shared),
            ground: None,
        }
    }

    /// Two links, never confused.
    pub fn separate(fc: Link, ground: Link) -> Self {
        Self {
            fc: fc.facing(Via::FlightController),
            ground: Some(ground.facing(Via::Ground)),
        }
    }

    /// Frames from both: the flight controller's link waits up to `wait`, the ground's
    /// only takes what is queued. Each is bounded as [`Link::recv`] is.
    pub fn recv(&mut self, wait: Duration) -> Vec<Received> {
        let mut frames = self.fc.recv(wait);
        if let Some(g) = &mut self.ground {
            frames.extend(g.recv(Duration::ZERO));
        }
        frames
    }

    /// Sends to the flight controller.
    pub fn send(&mut self, m: &MavMessage) -> bool {
        self.fc.send(m)
    }

    /// Answers a request: on the ground link, to the address it came from (two stations
    /// there each get their own answers); else on the flight controller's link, to its
    /// peer.
    pub fn reply(&mut self, to: ReplyTo, m: &MavMessage) -> bool {
        match (&mut self.ground, to.via) {
            (Some(g), Via::Ground) => g.send_to(to.addr, m),
            _ => self.fc.send(m),
        }
    }

    /// Sends on every link.
    pub fn announce(&mut self, m: &MavMessage) {
        self.fc.send(m);
        if let Some(g) = &mut self.ground {
            g.send(m);
        }
    }

    /// Malformed input, both links together.
    pub fn malformed(&self) -> MalformedCounts {
        self.each(Link::malformed)
            .fold(MalformedCounts::default(), |a, b| a + b)
    }

    /// Signing refusals, both links together.
    pub fn refused(&self) -> SigningCounts {
        self.each(Link::refused)
            .fold(SigningCounts::default(), |a, b| a + b)
    }

    /// The timestamp to persist: the newest of either link (`None` unkeyed).
    pub fn signing_timestamp(&self) -> Option<u64> {
        self.each(Link::signing_timestamp).flatten().max()
    }

    fn each<'a, T>(&'a self, f: impl Fn(&Link) -> T + 'a) -> impl Iterator<Item = T> + 'a {
        std::iter::once(&self.fc).chain(self.ground.as_ref()).map(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavModeFlag, MavState, MavType};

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

    #[test]
    fn a_junk_flood_is_read_a_budget_at_a_time_and_frames_still_come_through() {
        let (mut server, mut client) = pair();
        let flood = UdpSocket::bind("127.0.0.1:0").unwrap();
        let at = server.local_addr().unwrap();
        assert!(client.send(&hb()));
        // Junk that looks like frame starts all the way through: the parser's worst case.
        // (Fewer than the kernel's receive buffer holds, so none is dropped before us.)
        let junk: Vec<u8> = (0..512)
            .map(|i| if i % 2 == 0 { 0xfd } else { 0x10 })
            .collect();
        for _ in 0..RECV_DATAGRAMS + 20 {
            flood.send_to(&junk, at).unwrap();
        }
        std::thread::sleep(Duration::from_millis(50));
        let (mut frames, mut calls) = (0, 0);
        loop {
            let before = server.stats().datagrams_in;
            frames += server.recv(Duration::from_millis(50)).len();
            let read = (server.stats().datagrams_in - before) as usize;
            assert!(read <= RECV_DATAGRAMS, "one call read {read} datagrams");
            calls += 1;
            if read == 0 || calls > 10 {
                break;
            }
        }
        assert!(calls >= 3, "the flood was read in {calls} calls");
        assert!(server.stats().recv_budget_hits >= 1, "{:?}", server.stats());
        assert_eq!(frames, 1, "the heartbeat before the flood");
        assert!(server.malformed().total() > RECV_DATAGRAMS as u64);
    }

    fn autopilot_hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn start_command() -> MavMessage {
        crate::ground::command_long(
            mavlink::dialects::ardupilotmega::MavCmd::MAV_CMD_MISSION_START,
            [0.0; 7],
            (1, 191),
            0,
        )
    }

    fn pair() -> (Link, Link) {
        let server = Link::open(Endpoint::parse("udpin:127.0.0.1:0").unwrap(), 1, 191).unwrap();
        let client = Link::open(Endpoint::UdpOut(server.local_addr().unwrap()), 255, 190).unwrap();
        (server, client)
    }

    #[test]
    fn a_keyed_link_takes_signed_commands_and_refuses_the_rest() {
        let key = SigningKey::from_passphrase("hestia");
        let (mut server, mut gcs) = pair();
        server.sign_with(key.clone(), 0);
        gcs.sign_with(key.clone(), 4);
        assert!(gcs.send(&start_command()));
        let got = server.recv(Duration::from_millis(500));
        assert_eq!(got.len(), 1, "a signed command passes");
        // The same command unsigned, or signed with another key: refused and counted.
        let mut plain =
            Link::open(Endpoint::UdpOut(server.local_addr().unwrap()), 255, 190).unwrap();
        assert!(plain.send(&start_command()));
        assert!(plain.send(&hb()), "heartbeats may come unsigned");
        let got = server.recv(Duration::from_millis(500));
        assert_eq!(got.len(), 1);
        assert!(matches!(got[0].message, MavMessage::HEARTBEAT(_)));
        let mut wrong =
            Link::open(Endpoint::UdpOut(server.local_addr().unwrap()), 255, 190).unwrap();
        wrong.sign_with(SigningKey::from_passphrase("not hestia"), 4);
        assert!(wrong.send(&start_command()));
        assert!(server.recv(Duration::from_millis(500)).is_empty());
        let refused = server.refused();
        assert_eq!((refused.unsigned, refused.bad_signature), (1, 1));
        // What the server sends is signed: the keyed client reads it back.
        assert!(gcs.send(&start_command()));
        assert_eq!(server.recv(Duration::from_millis(500)).len(), 1);
        assert!(server.send(&hb()));
        assert_eq!(gcs.recv(Duration::from_millis(500)).len(), 1);
    }

    #[test]
    fn a_replayed_signed_datagram_is_refused() {
        let key = SigningKey::from_passphrase("hestia");
        let (mut server, _) = pair();
        server.sign_with(key.clone(), 0);
        let mut signer = Signer::new(key, 2);
        let frame = crate::mavparse::encode_v2_signed(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 0,
            },
            &start_command(),
            &mut signer,
            timestamp_now(),
        );
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        let at = server.local_addr().unwrap();
        raw.send_to(&frame, at).unwrap();
        assert_eq!(server.recv(Duration::from_millis(500)).len(), 1);
        raw.send_to(&frame, at).unwrap();
        assert!(server.recv(Duration::from_millis(500)).is_empty());
        assert_eq!(server.refused().replayed, 1);
    }

    #[test]
    fn a_command_accepted_before_a_restart_is_refused_after_it() {
        use crate::signing::persist::TimestampFile;
        let key = SigningKey::from_passphrase("hestia");
        let d = tempfile::tempdir().unwrap();
        let file = TimestampFile::in_dir(d.path());
        let (mut server, _) = pair();
        server.sign_resuming(key.clone(), 0, file.load().unwrap());
        // A ground station's start, recorded by an attacker as it went by.
        let frame = crate::mavparse::encode_v2_signed(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 0,
            },
            &start_command(),
            &mut Signer::new(key.clone(), 2),
            timestamp_now(),
        );
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        raw.send_to(&frame, server.local_addr().unwrap()).unwrap();
        assert_eq!(server.recv(Duration::from_millis(500)).len(), 1);
        let saved = server.signing_timestamp().unwrap();
        file.save(saved).unwrap();
        drop(server);
        // The companion restarts (seconds later: the wall clock alone would pass it).
        let (mut server, mut gcs) = pair();
        server.sign_resuming(key.clone(), 0, file.load().unwrap());
        raw.send_to(&frame, server.local_addr().unwrap()).unwrap();
        assert!(server.recv(Duration::from_millis(500)).is_empty());
        assert_eq!(server.refused().replayed, 1);
        // Fresh commands pass, and what the restarted side signs is newer than before.
        gcs.sign_with(key, 4);
        assert!(gcs.send(&start_command()));
        assert_eq!(server.recv(Duration::from_millis(500)).len(), 1);
        assert!(server.send(&hb()));
        assert!(server.signing_timestamp().unwrap() > saved);
    }

    #[test]
    fn a_client_keyed_from_now_refuses_answers_signed_before_it_opened() {
        let key = SigningKey::from_passphrase("hestia");
        // The companion's answer from an earlier session, recorded 10 s ago (within the
        // minute a wall-clock floor allows).
        let answer = |ts| {
            crate::mavparse::encode_v2_signed(
                MavHeader {
                    system_id: 1,
                    component_id: 191,
                    sequence: 0,
                },
                &hb(),
                &mut Signer::new(key.clone(), 0),
                ts,
            )
        };
        let recorded = answer(timestamp_now() - 1_000_000);
        let (_, mut client) = pair();
        client.sign_from_now(key.clone(), 4);
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        let at = client.local_addr().unwrap();
        assert!(client.send(&start_command()));
        raw.send_to(&recorded, at).unwrap();
        assert!(client.recv(Duration::from_millis(300)).is_empty());
        assert_eq!(client.refused().replayed, 1);
        // A fresh answer, signed after the client's first frame, is believed; the same
        // recording passes a client keyed with no floor.
        raw.send_to(&answer(timestamp_now() + 1), at).unwrap();
        assert_eq!(client.recv(Duration::from_millis(300)).len(), 1);
        let (_, mut floorless) = pair();
        floorless.sign_with(key, 4);
        raw.send_to(&recorded, floorless.local_addr().unwrap())
            .unwrap();
        assert_eq!(floorless.recv(Duration::from_millis(300)).len(), 1);
    }

    #[test]
    fn mavlink1_is_refused_once_keyed() {
        let (mut server, _) = pair();
        server.sign_with(SigningKey::from_passphrase("k"), 0);
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(
            &mut v1,
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            &autopilot_hb(),
        )
        .unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        raw.send_to(&v1, server.local_addr().unwrap()).unwrap();
        assert!(server.recv(Duration::from_millis(500)).is_empty());
        assert_eq!(server.refused().mavlink1, 1);
    }

    #[test]
    fn once_an_autopilot_is_heard_a_foreign_sender_cannot_repoint_the_link() {
        let (mut server, mut autopilot) = pair();
        autopilot.system_id = 1;
        autopilot.component_id = 1;
        assert!(autopilot.send(&autopilot_hb()));
        server.recv(Duration::from_millis(500));
        let ap_addr = server.peer().unwrap();
        let mut foreign = Link::open(Endpoint::UdpOut(server.local_addr().unwrap()), 7, 1).unwrap();
        assert!(foreign.send(&autopilot_hb()));
        assert_eq!(
            server.recv(Duration::from_millis(500)).len(),
            1,
            "still heard"
        );
        assert_eq!(
            server.peer(),
            Some(ap_addr),
            "but the setpoints stay with the autopilot"
        );
    }

    #[test]
    fn keyed_only_the_flight_controllers_own_link_passes_unsigned_telemetry() {
        let key = SigningKey::from_passphrase("hestia");
        for (via, passes) in [
            (Via::FlightController, true),
            (Via::Shared, false),
            (Via::Ground, false),
        ] {
            let (server, mut autopilot) = pair();
            let mut server = server.facing(via);
            server.sign_with(key.clone(), 0);
            autopilot.system_id = 1;
            autopilot.component_id = 1;
            assert!(autopilot.send(&autopilot_hb()));
            let got = server.recv(Duration::from_millis(500));
            assert_eq!(got.len(), usize::from(passes), "{via:?}");
            assert!(
                got.iter().all(|r| r.via == via),
                "{via:?}: frames carry the link's side"
            );
            assert_eq!(server.refused().unsigned, u64::from(!passes), "{via:?}");
            // Signed, the same heartbeat passes everywhere.
            autopilot.sign_with(key.clone(), 3);
            assert!(autopilot.send(&autopilot_hb()));
            assert_eq!(server.recv(Duration::from_millis(500)).len(), 1, "{via:?}");
        }
    }

    #[test]
    fn a_ground_link_is_never_pinned_to_an_autopilot() {
        let (server, mut spoofer) = pair();
        let mut server = server.facing(Via::Ground);
        spoofer.system_id = 1;
        spoofer.component_id = 1;
        assert!(spoofer.send(&autopilot_hb()));
        assert_eq!(server.recv(Duration::from_millis(500)).len(), 1);
        let mut gcs = Link::open(Endpoint::UdpOut(server.local_addr().unwrap()), 255, 190).unwrap();
        assert!(gcs.send(&hb()));
        server.recv(Duration::from_millis(500));
        let gcs_addr = SocketAddr::new(
            "127.0.0.1".parse().unwrap(),
            gcs.local_addr().unwrap().port(),
        );
        assert_eq!(
            server.peer(),
            Some(gcs_addr),
            "answers go to the latest ground sender"
        );
    }

    #[test]
    fn one_turn_reads_a_bounded_number_of_frames() {
        let (mut server, _client) = pair();
        let at = server.local_addr().unwrap();
        let flood = UdpSocket::bind("127.0.0.1:0").unwrap();
        // 40 datagrams of 50 heartbeats: 2,000 frames queued.
        let frame = encode_v2(
            MavHeader {
                system_id: 9,
                component_id: 9,
                sequence: 0,
            },
            &hb(),
        );
        let datagram: Vec<u8> = frame
            .iter()
            .copied()
            .cycle()
            .take(frame.len() * 50)
            .collect();
        for _ in 0..40 {
            flood.send_to(&datagram, at).unwrap();
        }
        std::thread::sleep(Duration::from_millis(100));
        let first = server.recv(Duration::from_millis(100)).len();
        assert!(
            (RECV_FRAMES..RECV_FRAMES + 50).contains(&first),
            "{first} frames in one turn"
        );
        let mut total = first;
        while total < 2000 {
            let n = server.recv(Duration::from_millis(100)).len();
            assert!(n > 0, "the rest comes on later turns ({total} so far)");
            total += n;
        }
        assert_eq!(total, 2000);
    }

    #[test]
    fn on_the_ground_link_each_answer_goes_to_its_requester() {
        let open = || Link::open(Endpoint::parse("udpin:127.0.0.1:0").unwrap(), 1, 191).unwrap();
        let ground = open();
        let at = ground.local_addr().unwrap();
        let mut links = Links::separate(open(), ground);
        let mut a = Link::open(Endpoint::UdpOut(at), 255, 190).unwrap();
        let mut b = Link::open(Endpoint::UdpOut(at), 254, 190).unwrap();
        let mut heard = |from: &mut Link| {
            assert!(from.send(&start_command()));
            std::thread::sleep(Duration::from_millis(50));
            let got = links.recv(Duration::from_millis(10));
            assert_eq!(got.len(), 1);
            assert_eq!(got[0].via, Via::Ground);
            got[0].reply_to()
        };
        let to_a = heard(&mut a);
        let to_b = heard(&mut b);
        assert_ne!(to_a, to_b);
        // b spoke last, so b is the link's peer; a's answer still goes to a.
        assert!(links.reply(to_a, &hb()));
        assert_eq!(a.recv(Duration::from_millis(300)).len(), 1);
        assert!(b.recv(Duration::from_millis(100)).is_empty());
        assert!(links.reply(to_b, &hb()));
        assert_eq!(b.recv(Duration::from_millis(300)).len(), 1);
    }
}
