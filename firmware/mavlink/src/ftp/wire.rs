//! The 251-byte `payload` of MAVLink's FILE_TRANSFER_PROTOCOL message, decoded and
//! encoded: pure, no I/O, shared by the onboard server and the ground client.
//!
//! Layout (little endian, as PX4, ArduPilot, MAVSDK and pymavlink send it):
//!
//! | bytes   | field            |
//! |---------|------------------|
//! | 0..2    | `seq` (u16)      |
//! | 2       | `session`        |
//! | 3       | `opcode`         |
//! | 4       | `size`           |
//! | 5       | `req_opcode`     |
//! | 6       | `burst_complete` |
//! | 7       | padding          |
//! | 8..12   | `offset` (u32)   |
//! | 12..251 | `data` (239)     |
//!
//! `size` counts the meaningful bytes of `data`; the rest is padding, which senders fill
//! with whatever their buffer held, so decoding keeps only `data[..size]` and encoding
//! zero-fills. For ReadFile and BurstReadFile requests `size` is the number of bytes
//! asked for and `data` carries nothing; [`Payload::read_request`] builds those.

use thiserror::Error;

/// Length of the FILE_TRANSFER_PROTOCOL `payload` field.
pub const PAYLOAD_LEN: usize = 251;
/// Bytes before `data`.
pub const HEADER_LEN: usize = 12;
/// Capacity of `data`.
pub const MAX_DATA: usize = PAYLOAD_LEN - HEADER_LEN;

/// Why bytes are not a payload, or a value does not fit one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum WireError {
    /// The `size` byte claims more data than the field holds.
    #[error("size {size} exceeds the {MAX_DATA}-byte data field")]
    SizeTooLarge {
        /// The declared size.
        size: u8,
    },
    /// The opcode byte names no FTP operation.
    #[error("unknown opcode {0}")]
    UnknownOpcode(u8),
    /// A NAK's error byte names no FTP error.
    #[error("unknown NAK error code {0}")]
    UnknownNakError(u8),
    /// A NAK carries no error byte (the spec requires one, two for FailErrno).
    #[error("NAK without an error code")]
    MissingNakError,
    /// Data to send is longer than the data field.
    #[error("{len} bytes of data exceed the {MAX_DATA}-byte data field")]
    DataTooLong {
        /// The length offered.
        len: usize,
    },
    /// A slice handed to [`Payload::decode_slice`] is not 251 bytes long.
    #[error("{len} bytes are not a {PAYLOAD_LEN}-byte FTP payload")]
    WrongLength {
        /// The slice's length.
        len: usize,
    },
}

/// FTP operations (requests) and the two response kinds.
///
/// The spec's names, except `Ack`/`Nak` (Rust casing for ACK/NAK).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Opcode {
    /// Does nothing; always ACKed.
    None = 0,
    /// Closes one session.
    TerminateSession = 1,
    /// Closes every session.
    ResetSessions = 2,
    /// Lists a directory from an entry index (`offset`).
    ListDirectory = 3,
    /// Opens a file for reading; the ACK carries its size.
    OpenFileRO = 4,
    /// Reads `size` bytes at `offset` of a session's file.
    ReadFile = 5,
    /// Creates a file for writing (fails if it exists).
    CreateFile = 6,
    /// Writes `data` at `offset` of a session's file.
    WriteFile = 7,
    /// Removes a file.
    RemoveFile = 8,
    /// Creates a directory.
    CreateDirectory = 9,
    /// Removes an empty directory.
    RemoveDirectory = 10,
    /// Opens a file for writing, creating it if missing (no truncation).
    OpenFileWO = 11,
    /// Truncates (or extends) a file to `offset` bytes.
    TruncateFile = 12,
    /// Renames `data` = `from\0to`.
    Rename = 13,
    /// CRC32 of a whole file (see [`crate::ftp::crc`]).
    CalcFileCRC32 = 14,
    /// Streams a session's file from `offset` in several ACKs.
    BurstReadFile = 15,
    /// Success response.
    Ack = 128,
    /// Error response.
    Nak = 129,
}

impl Opcode {
    /// Every opcode, in wire order.
    pub const ALL: [Opcode; 18] = [
        Opcode::None,
        Opcode::TerminateSession,
        Opcode::ResetSessions,
        Opcode::ListDirectory,
        Opcode::OpenFileRO,
        Opcode::ReadFile,
        Opcode::CreateFile,
        Opcode::WriteFile,
        Opcode::RemoveFile,
        Opcode::CreateDirectory,
        Opcode::RemoveDirectory,
        Opcode::OpenFileWO,
        Opcode::TruncateFile,
        Opcode::Rename,
        Opcode::CalcFileCRC32,
        Opcode::BurstReadFile,
        Opcode::Ack,
        Opcode::Nak,
    ];

    /// The opcode a wire byte names, if any.
    pub fn from_u8(byte: u8) -> Option<Opcode> {
        Opcode::ALL.into_iter().find(|op| *op as u8 == byte)
    }

    /// The wire byte.
    pub fn as_u8(self) -> u8 {
        self as u8
    }
}

impl TryFrom<u8> for Opcode {
    type Error = WireError;

    fn try_from(byte: u8) -> Result<Self, WireError> {
        Opcode::from_u8(byte).ok_or(WireError::UnknownOpcode(byte))
    }
}

/// The error codes a NAK carries in `data[0]`.
///
/// The spec's names, except `Eof` (Rust casing for EOF).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NakError {
    /// No error (never sent in a NAK; clients treat it as malformed).
    None = 0,
    /// Unknown failure.
    Fail = 1,
    /// Failed with the server's errno in `data[1]`.
    FailErrno = 2,
    /// The `size` field is wrong for the request.
    InvalidDataSize = 3,
    /// The session is not open.
    InvalidSession = 4,
    /// Every session is in use.
    NoSessionsAvailable = 5,
    /// Offset past the end of a file or directory listing: the normal end of a read
    /// or a listing.
    Eof = 6,
    /// Unknown opcode.
    UnknownCommand = 7,
    /// The file or directory already exists.
    FileExists = 8,
    /// The file or directory may not be written (here: outside the served root).
    FileProtected = 9,
    /// The file or directory does not exist.
    FileNotFound = 10,
}

impl NakError {
    /// Every error code, in wire order.
    pub const ALL: [NakError; 11] = [
        NakError::None,
        NakError::Fail,
        NakError::FailErrno,
        NakError::InvalidDataSize,
        NakError::InvalidSession,
        NakError::NoSessionsAvailable,
        NakError::Eof,
        NakError::UnknownCommand,
        NakError::FileExists,
        NakError::FileProtected,
        NakError::FileNotFound,
    ];

    /// The error a wire byte names, if any.
    pub fn from_u8(byte: u8) -> Option<NakError> {
        NakError::ALL.into_iter().find(|e| *e as u8 == byte)
    }

    /// The wire byte.
    pub fn as_u8(self) -> u8 {
        self as u8
    }
}

impl TryFrom<u8> for NakError {
    type Error = WireError;

    fn try_from(byte: u8) -> Result<Self, WireError> {
        NakError::from_u8(byte).ok_or(WireError::UnknownNakError(byte))
    }
}

/// What a NAK says: the error code and, for [`NakError::FailErrno`], the server's errno.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nak {
    /// The error code.
    pub error: NakError,
    /// The server's errno (only with [`NakError::FailErrno`]).
    pub errno: Option<u8>,
}

impl Nak {
    /// A NAK with an error code and no errno.
    pub fn new(error: NakError) -> Nak {
        Nak { error, errno: None }
    }

    /// A [`NakError::FailErrno`] NAK carrying `errno`.
    pub fn errno(errno: u8) -> Nak {
        Nak {
            error: NakError::FailErrno,
            errno: Some(errno),
        }
    }
}

/// The meaningful bytes of the data field: at most [`MAX_DATA`], so every value fits.
#[derive(Clone, Copy)]
pub struct Data {
    bytes: [u8; MAX_DATA],
    len: u8,
}

impl Data {
    /// Empty data.
    pub const EMPTY: Data = Data {
        bytes: [0; MAX_DATA],
        len: 0,
    };

    /// Data holding `bytes`, refused if longer than the field.
    pub fn new(bytes: &[u8]) -> Result<Data, WireError> {
        if bytes.len() > MAX_DATA {
            return Err(WireError::DataTooLong { len: bytes.len() });
        }
        Ok(Data::truncated(bytes))
    }

    /// Data holding the first [`MAX_DATA`] bytes of `bytes`.
    pub fn truncated(bytes: &[u8]) -> Data {
        let n = bytes.len().min(MAX_DATA);
        let mut data = Data::EMPTY;
        data.bytes[..n].copy_from_slice(&bytes[..n]);
        // n <= 239 < 256.
        data.len = n as u8;
        data
    }

    /// `len` zero bytes (clamped to [`MAX_DATA`]): the shape of a read request, whose
    /// `size` is the count asked for.
    pub fn zeros(len: u8) -> Data {
        Data {
            bytes: [0; MAX_DATA],
            len: len.min(MAX_DATA as u8),
        }
    }

    /// The bytes.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// Their count (the wire's `size`).
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Default for Data {
    fn default() -> Self {
        Data::EMPTY
    }
}

impl PartialEq for Data {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl Eq for Data {}

impl std::fmt::Debug for Data {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Data({:?})", self.as_slice())
    }
}

/// The header fields of any 251 bytes, read without judging them: what the server needs
/// to address a NAK to a request it cannot decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawHeader {
    /// Sequence number.
    pub seq: u16,
    /// Session id.
    pub session: u8,
    /// Opcode byte, known or not.
    pub opcode: u8,
    /// Declared data size, valid or not.
    pub size: u8,
    /// Request opcode byte.
    pub req_opcode: u8,
    /// Burst-complete byte.
    pub burst_complete: u8,
    /// Offset.
    pub offset: u32,
}

impl RawHeader {
    /// Reads the header bytes.
    pub fn read(raw: &[u8; PAYLOAD_LEN]) -> RawHeader {
        RawHeader {
            seq: u16::from_le_bytes([raw[0], raw[1]]),
            session: raw[2],
            opcode: raw[3],
            size: raw[4],
            req_opcode: raw[5],
            burst_complete: raw[6],
            offset: u32::from_le_bytes([raw[8], raw[9], raw[10], raw[11]]),
        }
    }
}

/// One decoded FTP payload: a request or a response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Payload {
    /// Sequence number: requests count up; a response carries the request's plus one,
    /// and each further packet of a burst one more.
    pub seq: u16,
    /// Session id.
    pub session: u8,
    /// What this payload is (a request's operation, or [`Opcode::Ack`]/[`Opcode::Nak`]).
    pub opcode: Opcode,
    /// In a response, the opcode byte of the request answered. A raw byte: a NAK of
    /// [`NakError::UnknownCommand`] echoes an opcode no [`Opcode`] names, and requests
    /// leave it unset.
    pub req_opcode: u8,
    /// In a burst read, set on the last packet of this burst.
    pub burst_complete: bool,
    /// File offset, or the first entry index of a directory listing, or a truncation
    /// length.
    pub offset: u32,
    /// The data (its length is the wire's `size`).
    pub data: Data,
}

impl Payload {
    /// A request carrying `data` (a path, `from\0to` for Rename, bytes for WriteFile).
    pub fn request(
        seq: u16,
        session: u8,
        opcode: Opcode,
        offset: u32,
        data: &[u8],
    ) -> Result<Payload, WireError> {
        Ok(Payload {
            seq,
            session,
            opcode,
            req_opcode: 0,
            burst_complete: false,
            offset,
            data: Data::new(data)?,
        })
    }

    /// A ReadFile or BurstReadFile request for `count` bytes (at most [`MAX_DATA`]; the
    /// wire's `size` is the count, its data is empty).
    pub fn read_request(
        seq: u16,
        session: u8,
        opcode: Opcode,
        offset: u32,
        count: u8,
    ) -> Result<Payload, WireError> {
        if usize::from(count) > MAX_DATA {
            return Err(WireError::SizeTooLarge { size: count });
        }
        Ok(Payload {
            seq,
            session,
            opcode,
            req_opcode: 0,
            burst_complete: false,
            offset,
            data: Data::zeros(count),
        })
    }

    /// A Rename request: `from\0to\0`, the shape MAVSDK sends (pymavlink omits the last
    /// NUL; servers accept both).
    pub fn rename_request(
        seq: u16,
        session: u8,
        from: &str,
        to: &str,
    ) -> Result<Payload, WireError> {
        let mut bytes = Vec::with_capacity(from.len() + to.len() + 2);
        bytes.extend_from_slice(from.as_bytes());
        bytes.push(0);
        bytes.extend_from_slice(to.as_bytes());
        bytes.push(0);
        Payload::request(seq, session, Opcode::Rename, 0, &bytes)
    }

    /// An ACK.
    pub fn ack(seq: u16, session: u8, req_opcode: u8, offset: u32, data: Data) -> Payload {
        Payload {
            seq,
            session,
            opcode: Opcode::Ack,
            req_opcode,
            burst_complete: false,
            offset,
            data,
        }
    }

    /// A NAK: `data` = `[error]`, or `[FailErrno, errno]`. A FailErrno without an errno
    /// goes out as [`NakError::Fail`]: clients reject a one-byte FailErrno.
    pub fn nak(seq: u16, session: u8, req_opcode: u8, offset: u32, nak: Nak) -> Payload {
        let data = match (nak.error, nak.errno) {
            (NakError::FailErrno, Some(errno)) => {
                Data::truncated(&[NakError::FailErrno as u8, errno])
            }
            (NakError::FailErrno, None) => Data::truncated(&[NakError::Fail as u8]),
            (error, _) => Data::truncated(&[error as u8]),
        };
        Payload {
            seq,
            session,
            opcode: Opcode::Nak,
            req_opcode,
            burst_complete: false,
            offset,
            data,
        }
    }

    /// The request opcode of a response, if it names one.
    pub fn request_opcode(&self) -> Option<Opcode> {
        Opcode::from_u8(self.req_opcode)
    }

    /// What a NAK says; `Ok(None)` if this is not a NAK.
    pub fn nak_info(&self) -> Result<Option<Nak>, WireError> {
        if self.opcode != Opcode::Nak {
            return Ok(None);
        }
        let data = self.data.as_slice();
        let &code = data.first().ok_or(WireError::MissingNakError)?;
        let error = NakError::try_from(code)?;
        let errno = match error {
            NakError::FailErrno => data.get(1).copied(),
            _ => None,
        };
        Ok(Some(Nak { error, errno }))
    }

    /// Decodes 251 bytes: an unknown opcode or an oversized `size` is refused.
    pub fn decode(raw: &[u8; PAYLOAD_LEN]) -> Result<Payload, WireError> {
        let header = RawHeader::read(raw);
        let size = usize::from(header.size);
        if size > MAX_DATA {
            return Err(WireError::SizeTooLarge { size: header.size });
        }
        Ok(Payload {
            seq: header.seq,
            session: header.session,
            opcode: Opcode::try_from(header.opcode)?,
            req_opcode: header.req_opcode,
            burst_complete: header.burst_complete != 0,
            offset: header.offset,
            data: Data::truncated(&raw[HEADER_LEN..HEADER_LEN + size]),
        })
    }

    /// Decodes a slice, which must be exactly 251 bytes.
    pub fn decode_slice(raw: &[u8]) -> Result<Payload, WireError> {
        let raw: &[u8; PAYLOAD_LEN] = raw
            .try_into()
            .map_err(|_| WireError::WrongLength { len: raw.len() })?;
        Payload::decode(raw)
    }

    /// Encodes to 251 bytes, the data field zero-filled past `size`.
    pub fn encode(&self) -> [u8; PAYLOAD_LEN] {
        let mut raw = [0u8; PAYLOAD_LEN];
        raw[0..2].copy_from_slice(&self.seq.to_le_bytes());
        raw[2] = self.session;
        raw[3] = self.opcode as u8;
        raw[4] = self.data.len();
        raw[5] = self.req_opcode;
        raw[6] = u8::from(self.burst_complete);
        raw[8..12].copy_from_slice(&self.offset.to_le_bytes());
        let data = self.data.as_slice();
        raw[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
        raw
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_fields_sit_where_the_spec_puts_them() {
        let p = Payload {
            seq: 0x1234,
            session: 7,
            opcode: Opcode::WriteFile,
            req_opcode: 0,
            burst_complete: true,
            offset: 0xA1B2_C3D4,
            data: Data::new(b"hey").unwrap(),
        };
        let raw = p.encode();
        assert_eq!(
            &raw[..12],
            &[0x34, 0x12, 7, 7, 3, 0, 1, 0, 0xD4, 0xC3, 0xB2, 0xA1]
        );
        assert_eq!(&raw[12..15], b"hey");
        assert!(raw[15..].iter().all(|&b| b == 0));
        assert_eq!(Payload::decode(&raw), Ok(p));
    }

    #[test]
    fn every_opcode_and_error_round_trips_through_its_byte() {
        for op in Opcode::ALL {
            assert_eq!(Opcode::try_from(op.as_u8()), Ok(op));
        }
        for e in NakError::ALL {
            assert_eq!(NakError::try_from(e.as_u8()), Ok(e));
        }
        assert_eq!(Opcode::try_from(16), Err(WireError::UnknownOpcode(16)));
        assert_eq!(NakError::try_from(11), Err(WireError::UnknownNakError(11)));
    }

    #[test]
    fn decoding_keeps_only_the_declared_bytes_and_refuses_oversize() {
        let mut raw = [0xAAu8; PAYLOAD_LEN];
        raw[3] = Opcode::Ack as u8;
        raw[4] = 2;
        let p = Payload::decode(&raw).unwrap();
        assert_eq!(p.data.as_slice(), &[0xAA, 0xAA]);
        assert!(p.burst_complete);

        raw[4] = 240;
        assert_eq!(
            Payload::decode(&raw),
            Err(WireError::SizeTooLarge { size: 240 })
        );
        raw[4] = 239;
        assert_eq!(Payload::decode(&raw).unwrap().data.len(), 239);
        raw[3] = 200;
        assert_eq!(Payload::decode(&raw), Err(WireError::UnknownOpcode(200)));
        assert_eq!(
            Payload::decode_slice(&raw[..250]),
            Err(WireError::WrongLength { len: 250 })
        );
    }

    #[test]
    fn requests_refuse_data_that_does_not_fit() {
        assert!(Payload::request(0, 0, Opcode::WriteFile, 0, &[0; MAX_DATA]).is_ok());
        assert_eq!(
            Payload::request(0, 0, Opcode::WriteFile, 0, &[0; MAX_DATA + 1]),
            Err(WireError::DataTooLong { len: MAX_DATA + 1 })
        );
        let read = Payload::read_request(3, 1, Opcode::ReadFile, 10, 80).unwrap();
        assert_eq!(read.encode()[4], 80);
        assert!(Payload::read_request(3, 1, Opcode::ReadFile, 10, 240).is_err());
        let rename = Payload::rename_request(1, 0, "a", "bc").unwrap();
        assert_eq!(rename.data.as_slice(), b"a\0bc\0");
    }

    #[test]
    fn naks_carry_their_code_and_errno() {
        let nak = Payload::nak(5, 0, 4, 0, Nak::errno(2));
        assert_eq!(nak.data.as_slice(), &[2, 2]);
        assert_eq!(nak.nak_info(), Ok(Some(Nak::errno(2))));
        let eof = Payload::nak(5, 0, 5, 0, Nak::new(NakError::Eof));
        assert_eq!(eof.data.as_slice(), &[6]);
        let bare = Payload::nak(5, 0, 5, 0, Nak::new(NakError::FailErrno));
        assert_eq!(bare.nak_info(), Ok(Some(Nak::new(NakError::Fail))));
        let ack = Payload::ack(5, 0, 5, 0, Data::EMPTY);
        assert_eq!(ack.nak_info(), Ok(None));
    }
}
