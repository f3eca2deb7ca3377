//! Splitting a received UDP datagram into MAVLink frames, counting what is malformed.
//!
//! rust-mavlink's own readers skip frames with a bad CRC silently; the onboard program
//! must count every malformed input, so it frames datagrams here and hands each frame to
//! rust-mavlink for the CRC (with the dialect's CRC_EXTRA) and the payload parse, whose
//! errors are caught and counted. Nothing here panics on any input.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};
use serde::{Deserialize, Serialize};

use crate::signing::{SignatureFault, Signer, SigningCounts, Verifier};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// Incompatibility flag: the frame carries a 13-byte signature.
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = crate::signing::SIGNATURE_LEN;

/// Counted here, reported in the `HESTIA_RESULT` line: the report crate owns the type.
pub use hestia_report::MalformedCounts;

/// A well-formed frame.
#[derive(Debug, Clone)]
pub struct Received {
    /// Sender and sequence.
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
    /// Protocol version of the frame.
    pub version: MavlinkVersion,
    /// The link it came in on ([`Via::FlightController`] until a link says otherwise).
    pub via: Via,
    /// The address it came from (`None` until a link says).
    pub from: Option<std::net::SocketAddr>,
}

impl Received {
    /// Where an answer to it goes.
    pub fn reply_to(&self) -> ReplyTo {
        ReplyTo {
            via: self.via,
            addr: self.from,
        }
    }
}

/// Where an answer goes: the link a request came in on, and the address it came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplyTo {
    /// The link.
    pub via: Via,
    /// The requester's address on it (`None`: the link's peer).
    pub addr: Option<std::net::SocketAddr>,
}

/// Which link a frame came in on, and so what it may be believed about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Via {
    /// The flight controller's link, a wire on the vehicle: telemetry comes from here
    /// (from the pinned autopilot only); keyed, its telemetry may come unsigned.
    #[default]
    FlightController,
    /// The ground link (radio, Wi-Fi: strangers on it): commands and FTP, never
    /// telemetry, whatever ids a frame claims; keyed, every frame must verify.
    Ground,
    /// One link for both (a legacy setup): telemetry comes from here, but a ground
    /// station's frames routed onto it cannot be told from the autopilot's; keyed,
    /// every frame must verify, telemetry included.
    Shared,
}

impl Via {
    /// Whether telemetry (positions, modes, acks) is taken from this link.
    pub fn carries_telemetry(self) -> bool {
        self != Via::Ground
    }

    /// Whether, keyed, an unsigned frame of flight-controller telemetry passes.
    pub fn passes_unsigned_telemetry(self) -> bool {
        self == Via::FlightController
    }
}

/// How a frame was authenticated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Auth {
    /// Not signed (or MAVLink 1).
    Unsigned,
    /// Signed, not checked (no key).
    Unchecked,
    /// Signed, and the signature and timestamp checked out.
    Verified,
}

/// Decodes every frame in `datagram`; malformed parts are counted in `counts`.
pub fn parse_datagram(datagram: &[u8], counts: &mut MalformedCounts) -> Vec<Received> {
    parse_authenticated(datagram, counts, None)
        .into_iter()
        .map(|(r, _)| r)
        .collect()
}

/// Decodes every frame in `datagram`, checking signatures with `verifier` when given:
/// a signed frame that fails is dropped and counted in its `SigningCounts`.
pub fn parse_authenticated(
    datagram: &[u8],
    counts: &mut MalformedCounts,
    mut verifier: Option<(&mut Verifier, &mut SigningCounts)>,
) -> Vec<(Received, Auth)> {
    let mut out = Vec::new();
    let mut i = 0usize;
    while i < datagram.len() {
        match parse_at(&datagram[i..], counts) {
            AtOffset::Skip(n) => i += n,
            AtOffset::Frame(n, received) => {
                if let Some(r) = received {
                    let signed = datagram[i] == STX_V2 && datagram[i + 2] & IFLAG_SIGNED != 0;
                    let auth = match (&mut verifier, signed) {
                        (_, false) => Some(Auth::Unsigned),
                        (None, true) => Some(Auth::Unchecked),
                        (Some((v, refused)), true) => {
                            let (sys, comp) = (r.header.system_id as u8, r.header.component_id);
                            match v.check(&datagram[i..i + n], sys, comp) {
                                Ok(()) => Some(Auth::Verified),
                                Err(SignatureFault::Mismatch) => {
                                    refused.bad_signature += 1;
                                    None
                                }
                                Err(SignatureFault::Replayed) => {
                                    refused.replayed += 1;
                                    None
                                }
                                Err(SignatureFault::Future) => {
                                    refused.future += 1;
                                    None
                                }
                            }
                        }
                    };
                    out.extend(auth.map(|a| (r, a)));
                }
                i += n;
            }
            AtOffset::End => break,
        }
    }
    out
}

/// What the bytes at one offset held.
// Returned once per frame and consumed at once: boxing the frame would only allocate.
#[allow(clippy::large_enum_variant)]
enum AtOffset {
    /// Not a frame here: move on by this many bytes.
    Skip(usize),
    /// A whole frame of this length (decoded, or counted and dropped).
    Frame(usize, Option<Received>),
    /// A frame cut off by the end of the datagram.
    End,
}

/// The frame header's fields: sequence, system, component, message id.
fn header_fields(version: MavlinkVersion, rest: &[u8]) -> (u8, u8, u8, u32) {
    if version == MavlinkVersion::V2 {
        (
            rest[4],
            rest[5],
            rest[6],
            u32::from_le_bytes([rest[7], rest[8], rest[9], 0]),
        )
    } else {
        (rest[2], rest[3], rest[4], u32::from(rest[5]))
    }
}

fn parse_at(rest: &[u8], counts: &mut MalformedCounts) -> AtOffset {
    let version = match rest[0] {
        STX_V2 => MavlinkVersion::V2,
        STX_V1 => MavlinkVersion::V1,
        _ => {
            counts.junk_bytes += 1;
            return AtOffset::Skip(1);
        }
    };
    // Header length including the start byte.
    let header_len = if version == MavlinkVersion::V2 { 10 } else { 6 };
    if rest.len() < header_len {
        counts.truncated += 1;
        return AtOffset::End;
    }
    let payload_len = rest[1] as usize;
    let mut signature = 0;
    if version == MavlinkVersion::V2 {
        let incompat = rest[2];
        if incompat & !IFLAG_SIGNED != 0 {
            counts.bad_header += 1;
            return AtOffset::Skip(1);
        }
        if incompat & IFLAG_SIGNED != 0 {
            signature = SIGNATURE_LEN;
        }
    }
    let crc_at = header_len + payload_len;
    let frame_len = crc_at + 2 + signature;
    if rest.len() < frame_len {
        counts.truncated += 1;
        return AtOffset::End;
    }
    let (seq, sys, comp, msg_id) = header_fields(version, rest);
    if MavMessage::default_message_from_id(msg_id).is_none() {
        // Routers forward unknown messages whole; we drop them whole.
        counts.unknown_message += 1;
        return AtOffset::Frame(frame_len, None);
    }
    let crc = mavlink::calculate_crc(&rest[1..crc_at], MavMessage::extra_crc(msg_id));
    if crc != u16::from_le_bytes([rest[crc_at], rest[crc_at + 1]]) {
        // Resynchronise from the next byte: a real frame may start inside this one.
        counts.bad_crc += 1;
        return AtOffset::Skip(1);
    }
    match MavMessage::parse(version, msg_id, &rest[header_len..crc_at]) {
        Ok(message) => AtOffset::Frame(
            frame_len,
            Some(Received {
                header: MavHeader {
                    system_id: sys.into(),
                    component_id: comp,
                    sequence: seq,
                },
                message,
                via: Via::FlightController,
                from: None,
                version,
            }),
        ),
        Err(e) => {
            log::debug!("MAVLink payload of message {msg_id} refused: {e}");
            counts.parse_errors += 1;
            AtOffset::Frame(frame_len, None)
        }
    }
}

/// Encodes one MAVLink 2 frame.
pub fn encode_v2(header: MavHeader, message: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::with_capacity(280);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg(&mut buf, header, message);
    buf
}

/// Encodes one signed MAVLink 2 frame: the "signed" flag set, the CRC over it, then the
/// signature block (timestamp `now`, in signing units).
pub fn encode_v2_signed(
    header: MavHeader,
    message: &MavMessage,
    signer: &mut Signer,
    now: u64,
) -> Vec<u8> {
    let mut buf = encode_v2(header, message);
    if buf.len() < 12 {
        return buf;
    }
    buf[2] |= IFLAG_SIGNED;
    let crc_at = buf.len() - 2;
    let crc = mavlink::calculate_crc(&buf[1..crc_at], MavMessage::extra_crc(message.message_id()));
    buf[crc_at..].copy_from_slice(&crc.to_le_bytes());
    signer.sign(&mut buf, now);
    buf
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType,
    };

    fn heartbeat() -> Vec<u8> {
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        encode_v2(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 9,
            },
            &msg,
        )
    }

    #[test]
    fn good_frames_decode() {
        let mut d = heartbeat();
        d.extend(heartbeat());
        let mut c = MalformedCounts::default();
        let got = parse_datagram(&d, &mut c);
        assert_eq!(got.len(), 2);
        assert_eq!(c.total(), 0);
        assert_eq!(got[0].header.sequence, 9);
        assert!(matches!(got[0].message, MavMessage::HEARTBEAT(ref h) if h.custom_mode == 4));
    }

    #[test]
    fn malformed_parts_are_counted_and_good_ones_kept() {
        let good = heartbeat();
        let mut bad_crc = heartbeat();
        let n = bad_crc.len();
        bad_crc[n - 1] ^= 0x55;
        let mut d = b"noise".to_vec();
        d.extend(&bad_crc);
        d.extend(&good);
        d.extend(&good[..good.len() - 3]);
        let mut c = MalformedCounts::default();
        let got = parse_datagram(&d, &mut c);
        assert_eq!(got.len(), 1);
        assert_eq!(c.junk_bytes as usize, 5 + bad_crc.len() - 1);
        assert_eq!(c.bad_crc, 1);
        assert_eq!(c.truncated, 1);
    }

    #[test]
    fn unknown_ids_and_bad_flags_are_counted() {
        let mut unknown = heartbeat();
        unknown[7] = 0xFF;
        unknown[8] = 0xFF;
        let mut flags = heartbeat();
        flags[2] = 0x80;
        let mut c = MalformedCounts::default();
        assert!(parse_datagram(&unknown, &mut c).is_empty());
        assert_eq!(c.unknown_message, 1);
        parse_datagram(&flags, &mut c);
        assert_eq!(c.bad_header, 1);
    }

    #[test]
    fn random_bytes_never_panic() {
        let mut rng = hestia_core::rng::SplitMix64::new(3);
        let mut c = MalformedCounts::default();
        for _ in 0..2000 {
            let len = rng.below(300) as usize;
            let mut d: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            if len > 2 && rng.below(2) == 0 {
                d[0] = STX_V2;
            }
            parse_datagram(&d, &mut c);
        }
        assert!(c.total() > 0);
    }
}
