//! The client against the server core ([`crate::ftp::server`]) on loopback, with
//! datagrams lost both ways: the pipelined upload must finish, resends and all, with the
//! right bytes.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use super::*;
use crate::ftp::{FtpLimits, FtpServer};
use crate::link::Endpoint;

/// Deterministic "random" bits: SplitMix64.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Whether the `n`th datagram of a direction is lost at `loss`.
fn lost(seed: u64, n: u64, loss: f64) -> bool {
    (mix(seed ^ mix(n)) >> 11) as f64 / (1u64 << 53) as f64 <= loss
}

/// The FTP server as component (1, 191) on a UDP port, losing `loss` of the requests it
/// receives and of the answers it sends.
struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Server {
    fn start(root: &std::path::Path, loss: f64) -> Server {
        let mut link = Link::open(Endpoint::parse("udpin:127.0.0.1:0").unwrap(), 1, 191).unwrap();
        let addr = link.local_addr().unwrap();
        let limits = FtpLimits {
            max_file_bytes: 1 << 20,
            max_sessions: 4,
        };
        let mut server = FtpServer::new(root.to_path_buf(), limits).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let halt = stop.clone();
        let thread = std::thread::spawn(move || {
            let (mut n_in, mut n_out) = (0u64, 0u64);
            while !halt.load(Ordering::SeqCst) {
                for r in link.recv(Duration::from_millis(5)) {
                    let MavMessage::FILE_TRANSFER_PROTOCOL(f) = &r.message else {
                        continue;
                    };
                    n_in += 1;
                    if lost(1, n_in, loss) {
                        continue;
                    }
                    for answer in server.handle(&f.payload) {
                        n_out += 1;
                        if lost(2, n_out, loss) {
                            continue;
                        }
                        link.send(&MavMessage::FILE_TRANSFER_PROTOCOL(
                            FILE_TRANSFER_PROTOCOL_DATA {
                                target_network: 0,
                                target_system: r.header.system_id as u8,
                                target_component: r.header.component_id,
                                payload: answer,
                            },
                        ));
                    }
                }
            }
        });
        Server {
            addr,
            stop,
            thread: Some(thread),
        }
    }

    fn client(&self) -> FtpClient {
        let link = Link::open(Endpoint::UdpOut(self.addr), 255, 190).unwrap();
        FtpClient::new(link, (255, 190), (1, 191), FtpOptions::default())
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn data(len: usize, salt: u32) -> Vec<u8> {
    (0..len as u32)
        .map(|i| (mix(u64::from(i ^ salt)) & 0xff) as u8)
        .collect()
}

#[test]
fn a_pipelined_upload_survives_loss_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), 0.2);
    let mut client = server.client();
    // Not a multiple of 239: the last write is short.
    let bytes = data(100_003, 7);
    let mut calls = 0;
    let report = client
        .upload("/m.onnx", &bytes, &mut |_| calls += 1)
        .unwrap();
    assert_eq!(std::fs::read(dir.path().join("m.onnx")).unwrap(), bytes);
    assert_eq!(report.crc32, ftp_crc32(&bytes));
    assert_eq!(report.bytes, bytes.len() as u64);
    assert!(report.retransmits > 0, "{report:?}");
    assert!(calls >= 1);

    // Again, shorter: the file exists, so it is opened and truncated, not created.
    let shorter = data(1000, 9);
    client.upload("/m.onnx", &shorter, &mut |_| {}).unwrap();
    assert_eq!(std::fs::read(dir.path().join("m.onnx")).unwrap(), shorter);
    assert_eq!(client.crc32("/m.onnx").unwrap(), ftp_crc32(&shorter));
}

#[test]
fn refusals_come_back_as_errors() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), 0.0);
    let mut client = server.client();
    let too_big = vec![0u8; (1 << 20) + 1];
    let e = client.upload("/big", &too_big, &mut |_| {}).unwrap_err();
    assert!(
        matches!(
            e,
            FtpClientError::Refused {
                op: Opcode::WriteFile,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("too large"), "{e}");
    let e = client.crc32("/missing").unwrap_err();
    assert!(
        matches!(e, FtpClientError::Refused { nak, .. } if nak.error == NakError::FileNotFound),
        "{e}"
    );
    let e = client.upload("/../escape", b"x", &mut |_| {}).unwrap_err();
    assert!(matches!(e, FtpClientError::Refused { .. }), "{e}");
}

#[test]
fn a_silent_server_is_reported_not_waited_for_forever() {
    let quiet = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let link = Link::open(Endpoint::UdpOut(quiet.local_addr().unwrap()), 255, 190).unwrap();
    let options = FtpOptions {
        timeout: Duration::from_millis(10),
        max_tries: 3,
        ..FtpOptions::default()
    };
    let mut client = FtpClient::new(link, (255, 190), (1, 191), options);
    let e = client.crc32("/x").unwrap_err();
    assert!(
        matches!(
            e,
            FtpClientError::NoAnswer {
                op: Opcode::CalcFileCRC32,
                tries: 3
            }
        ),
        "{e}"
    );
}
