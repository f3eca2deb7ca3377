//! The fuzz targets' bodies: each takes arbitrary bytes to one parser that meets input
//! from outside the process, the way the program feeds it, and must return (an error is
//! fine) without a panic, a hang or an unbounded allocation. cargo-fuzz
//! (`tests/fuzz/fuzz`, `scripts/fuzz.sh`) drives them under libFuzzer on nightly; the
//! test command replays every kept crash and seed through them on stable
//! (`tests/regressions.rs`).

use std::path::Path;

use hestia_firmware::camera_source;
use hestia_firmware::config::Config;
use hestia_mavlink::ftp::server::{FtpLimits, FtpServer};
use hestia_mavlink::ftp::wire::PAYLOAD_LEN;
use hestia_mavlink::mavparse::{self, MalformedCounts};
use hestia_mavlink::signing::{SigningCounts, SigningKey, Verifier};
use hestia_sim::mesh;

pub mod seeds;

/// A fuzz target: its name (the cargo-fuzz target and the corpus folder) and its body.
#[derive(Debug, Clone, Copy)]
pub struct Target {
    pub name: &'static str,
    pub run: fn(&[u8]),
}

/// Every target, in the order `scripts/fuzz.sh` runs them.
pub const TARGETS: [Target; 10] = [
    Target {
        name: "mavlink",
        run: mavlink,
    },
    Target {
        name: "camera_wire",
        run: camera_wire,
    },
    Target {
        name: "ftp",
        run: ftp,
    },
    Target {
        name: "config",
        run: config,
    },
    Target {
        name: "policy",
        run: policy,
    },
    Target {
        name: "mesh_obj",
        run: mesh_obj,
    },
    Target {
        name: "mesh_gltf",
        run: mesh_gltf,
    },
    Target {
        name: "mesh_stl",
        run: mesh_stl,
    },
    Target {
        name: "mesh_ply",
        run: mesh_ply,
    },
    Target {
        name: "mesh_off",
        run: mesh_off,
    },
];

/// The signing key the signed half of the MAVLink target checks against.
pub const FUZZ_KEY: [u8; 32] = [7; 32];

/// One UDP datagram from the flight controller, parsed unsigned and then against a key.
pub fn mavlink(data: &[u8]) {
    let mut counts = MalformedCounts::default();
    let frames = mavparse::parse_datagram(data, &mut counts);
    let mut verifier = Verifier::new(SigningKey::new(FUZZ_KEY));
    let mut refused = SigningCounts::default();
    let checked =
        mavparse::parse_authenticated(data, &mut counts, Some((&mut verifier, &mut refused)));
    assert!(
        checked.len() <= frames.len(),
        "a key let more frames through"
    );
}

/// Bytes from the depth camera's TCP stream, decoded as the camera's receive buffer does:
/// every call either takes a frame, waits for more, or skips at least one byte.
pub fn camera_wire(data: &[u8]) {
    let mut start = 0;
    while start < data.len() {
        let (used, r) = camera_source::decode_next(&data[start..]);
        match r {
            Ok(None) => break,
            Ok(Some(f)) => assert_eq!(f.depth.len(), (f.width * f.height) as usize),
            Err(_) => {}
        }
        assert!((1..=data.len() - start).contains(&used), "consumed {used}");
        start += used;
    }
}

/// A sequence of FTP request payloads (251 bytes each, the last zero-padded) to a fresh
/// server over an empty root.
pub fn ftp(data: &[u8]) {
    let Ok(dir) = tempfile::tempdir() else { return };
    let root = dir.path().join("root");
    if std::fs::create_dir(&root).is_err() {
        return;
    }
    let limits = FtpLimits {
        max_file_bytes: 64 * 1024,
        max_sessions: 4,
    };
    let Ok(mut server) = FtpServer::new(root, limits) else {
        return;
    };
    for chunk in data.chunks(PAYLOAD_LEN).take(256) {
        let mut request = [0u8; PAYLOAD_LEN];
        request[..chunk.len()].copy_from_slice(chunk);
        let responses = server.handle(&request);
        assert!(
            responses.len() <= 64,
            "{} responses to one request",
            responses.len()
        );
    }
    assert!(server.open_sessions() <= limits.max_sessions);
}

/// A vehicle configuration file.
pub fn config(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Config::parse(text);
    }
}

/// A policy model file, flashed or shipped: checked and (when accepted) dry-run.
pub fn policy(data: &[u8]) {
    let _ = hestia_firmware::policy::PolicyModel::from_bytes(data, hestia_firmware::planners::G);
}

fn mesh_obj(data: &[u8]) {
    let _ = mesh::obj::from_bytes(data);
}

fn mesh_gltf(data: &[u8]) {
    // No base directory: external buffers are refused, never read from the fuzzer's disk.
    let _ = mesh::gltf::from_slice(data, None::<&Path>);
}

fn mesh_stl(data: &[u8]) {
    let _ = mesh::stl::from_bytes(data);
}

fn mesh_ply(data: &[u8]) {
    let _ = mesh::ply::from_bytes(data);
}

fn mesh_off(data: &[u8]) {
    let _ = mesh::off::from_bytes(data);
}

/// Once per fuzzing process, before any input: the default panic hook. libFuzzer's hook
/// would abort on every panic, even one a loader catches on purpose (tract and gltf-json
/// can panic on malformed files; `policy` and `mesh::gltf` turn that into an error). A
/// panic that escapes a target still aborts: libfuzzer-sys catches it at the boundary.
pub fn init() {
    let _ = std::panic::take_hook();
}

/// The target called `name`.
pub fn target(name: &str) -> Option<Target> {
    TARGETS.into_iter().find(|t| t.name == name)
}
