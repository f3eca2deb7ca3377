//! The FTP server on the MAVLink link: `FILE_TRANSFER_PROTOCOL` addressed to us in,
//! answers addressed to the sender out. While a mission flies every request is refused
//! (NAK `Fail`), so the flight loop never waits on the disk. Each sender (system,
//! component) holds its own sessions; one gone quiet has its sessions closed, the
//! others' are kept.

use std::collections::BTreeMap;
use std::time::Duration;

use hestia_mavlink::ftp::{FtpServer, Nak, NakError, PAYLOAD_LEN, Payload, Sender};
use hestia_mavlink::mavparse::Received;
use mavlink::dialects::ardupilotmega::{FILE_TRANSFER_PROTOCOL_DATA, MavMessage};

/// A sender's sessions are closed after this long without a request from it (ArduPilot:
/// about 20 s).
const IDLE_RESET: Duration = Duration::from_secs(20);

/// The server with its MAVLink addressing.
#[derive(Debug)]
pub struct FtpEndpoint {
    server: FtpServer,
    us: (u8, u8),
    /// When each sender heard from in the last [`IDLE_RESET`] last sent a request.
    last_request: BTreeMap<Sender, Duration>,
    refused: u64,
}

impl FtpEndpoint {
    /// Serves `server` as `us` (system, component).
    pub fn new(server: FtpServer, us: (u8, u8)) -> Self {
        Self {
            server,
            us,
            last_request: BTreeMap::new(),
            refused: 0,
        }
    }

    /// Requests refused because a mission was flying.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// `None` when `r` is not an FTP request for us; else the answers to send.
    pub fn on_message(
        &mut self,
        r: &Received,
        flying: bool,
        now: Duration,
    ) -> Option<Vec<MavMessage>> {
        let MavMessage::FILE_TRANSFER_PROTOCOL(f) = &r.message else {
            return None;
        };
        if (f.target_system, f.target_component) != self.us || f.target_network != 0 {
            return None;
        }
        // System ids are one byte on the wire.
        let sender = (r.header.system_id as u8, r.header.component_id);
        self.last_request.insert(sender, now);
        let answers = if flying {
            self.refused += 1;
            refusal(&f.payload).into_iter().collect()
        } else {
            self.server.handle_from(sender, &f.payload)
        };
        Some(answers.into_iter().map(|p| message(p, sender)).collect())
    }

    /// Closes the sessions of each sender gone quiet.
    pub fn tick(&mut self, now: Duration) {
        let server = &mut self.server;
        self.last_request.retain(|&sender, &mut t| {
            let quiet = now.saturating_sub(t) > IDLE_RESET;
            if quiet {
                server.reset_sender(sender);
            }
            !quiet
        });
    }

    /// The server.
    pub fn server(&self) -> &FtpServer {
        &self.server
    }
}

/// NAK `Fail` for a request made while flying (nothing, for a payload that is no request).
fn refusal(request: &[u8; PAYLOAD_LEN]) -> Option<[u8; PAYLOAD_LEN]> {
    let p = Payload::decode(request).ok()?;
    let opcode = p.request_opcode()?;
    let nak = Payload::nak(
        p.seq.wrapping_add(1),
        p.session,
        opcode.as_u8(),
        p.offset,
        Nak::new(NakError::Fail),
    );
    Some(nak.encode())
}

fn message(payload: [u8; PAYLOAD_LEN], (system, component): (u8, u8)) -> MavMessage {
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: system,
        target_component: component,
        payload,
    })
}

#[cfg(test)]
mod tests {
    use hestia_mavlink::ftp::{FtpLimits, Opcode};
    use mavlink::{MavHeader, MavlinkVersion};

    use super::*;

    fn request(opcode: Opcode, target: (u8, u8)) -> Received {
        request_from((255, 190), opcode, b"/", target)
    }

    fn request_from(sender: Sender, opcode: Opcode, data: &[u8], target: (u8, u8)) -> Received {
        let p = Payload::request(7, 0, opcode, 0, data).unwrap();
        Received {
            header: MavHeader {
                system_id: sender.0.into(),
                component_id: sender.1,
                sequence: 0,
            },
            message: MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: target.0,
                target_component: target.1,
                payload: p.encode(),
            }),
            version: MavlinkVersion::V2,
            via: hestia_mavlink::mavparse::Via::Ground,
            from: None,
        }
    }

    fn endpoint() -> (tempfile::TempDir, FtpEndpoint) {
        let d = tempfile::tempdir().unwrap();
        let limits = FtpLimits {
            max_file_bytes: 1 << 20,
            max_sessions: 2,
        };
        let server = FtpServer::new(d.path().join("models"), limits).unwrap();
        (d, FtpEndpoint::new(server, (1, 191)))
    }

    fn answer(m: &MavMessage) -> (Payload, (u8, u8)) {
        let MavMessage::FILE_TRANSFER_PROTOCOL(f) = m else {
            panic!("{m:?}")
        };
        (
            Payload::decode(&f.payload).unwrap(),
            (f.target_system, f.target_component),
        )
    }

    #[test]
    fn answers_go_back_to_the_sender_and_only_ours_are_served() {
        let (_d, mut e) = endpoint();
        let out = e
            .on_message(
                &request(Opcode::ListDirectory, (1, 191)),
                false,
                Duration::ZERO,
            )
            .unwrap();
        let (p, to) = answer(&out[0]);
        assert_eq!(to, (255, 190));
        assert_eq!(p.seq, 8);
        // The autopilot's FTP is not ours.
        assert!(
            e.on_message(
                &request(Opcode::ListDirectory, (1, 1)),
                false,
                Duration::ZERO
            )
            .is_none()
        );
    }

    #[test]
    fn requests_during_a_mission_are_refused() {
        let (_d, mut e) = endpoint();
        let out = e
            .on_message(&request(Opcode::CreateFile, (1, 191)), true, Duration::ZERO)
            .unwrap();
        let (p, _) = answer(&out[0]);
        assert_eq!(p.opcode, Opcode::Nak);
        assert_eq!(p.nak_info().unwrap().unwrap().error, NakError::Fail);
        assert_eq!(e.refused(), 1);
    }

    #[test]
    fn a_quiet_sender_loses_its_sessions_alone() {
        let (d, mut e) = endpoint();
        std::fs::write(d.path().join("models/f"), b"x").unwrap();
        let (a, b) = ((255, 190), (66, 190));
        let at = Duration::from_secs;
        for sender in [a, b] {
            let open = request_from(sender, Opcode::OpenFileRO, b"f", (1, 191));
            let out = e.on_message(&open, false, at(0)).unwrap();
            let (p, to) = answer(&out[0]);
            assert_eq!(p.opcode, Opcode::Ack);
            assert_eq!(to, sender, "answered to the requester");
        }
        assert_eq!(e.server().open_sessions(), 2);
        let ping = request_from(b, Opcode::None, &[], (1, 191));
        e.on_message(&ping, false, at(15)).unwrap();
        e.tick(at(21));
        assert_eq!(e.server().open_sessions_of(a), 0, "quiet for 21 s");
        assert_eq!(e.server().open_sessions_of(b), 1, "heard 6 s ago");
        e.tick(at(36));
        assert_eq!(e.server().open_sessions(), 0);
    }
}
