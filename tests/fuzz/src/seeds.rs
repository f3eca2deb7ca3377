//! Seed inputs per target: real frames made by our own encoders, the project's own
//! configuration and model files, small meshes in every format, and (for `scripts/fuzz.sh`)
//! the shared meshes when `../shared/meshes` is there. None is committed as a corpus;
//! the regression test replays the built-in ones too.

use std::path::{Path, PathBuf};

use hestia_firmware::camera_source::DepthFrame;
use hestia_mavlink::ftp::wire::{Opcode, Payload};
use hestia_mavlink::mavparse::{encode_v2, encode_v2_signed};
use hestia_mavlink::signing::{Signer, SigningKey};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

/// One seed: its target, a file name, the bytes.
#[derive(Debug, Clone)]
pub struct Seed {
    pub target: &'static str,
    pub name: String,
    pub bytes: Vec<u8>,
}

fn seed(target: &'static str, name: &str, bytes: Vec<u8>) -> Seed {
    Seed {
        target,
        name: name.into(),
        bytes,
    }
}

/// The repository root (this crate is `tests/fuzz`).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Every built-in seed (needs only the repository).
pub fn built_in() -> Vec<Seed> {
    let mut out = mavlink_seeds();
    out.extend(camera_seeds());
    out.extend(ftp_seeds());
    let root = repo_root();
    for (name, path) in [
        ("sitl.toml", "firmware/config/sitl.toml"),
        ("hestia.toml", "deploy/hestia.toml"),
    ] {
        if let Ok(b) = std::fs::read(root.join(path)) {
            out.push(seed("config", name, b));
        }
    }
    if let Ok(b) = std::fs::read(root.join("models/hestia-default.onnx")) {
        out.push(seed("policy", "hestia-default.onnx", b));
    }
    out.extend(mesh_seeds());
    out
}

fn header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    }
}

fn mavlink_seeds() -> Vec<Seed> {
    let heartbeat = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 4,
        mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: apm::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let position = MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
        time_boot_ms: 12_345,
        x: 1.5,
        y: -2.0,
        z: -4.0,
        vx: 0.1,
        vy: 0.0,
        vz: 0.0,
    });
    let ack = MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
        command: apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        result: apm::MavResult::MAV_RESULT_ACCEPTED,
        ..Default::default()
    });
    let mut signer = Signer::new(SigningKey::new(crate::FUZZ_KEY), 0);
    let hb = encode_v2(header(0), &heartbeat);
    let pos = encode_v2(header(1), &position);
    let mut two = hb.clone();
    two.extend_from_slice(&pos);
    vec![
        seed("mavlink", "heartbeat", hb),
        seed("mavlink", "local_position_ned", pos),
        seed("mavlink", "command_ack", encode_v2(header(2), &ack)),
        seed(
            "mavlink",
            "signed_heartbeat",
            encode_v2_signed(header(3), &heartbeat, &mut signer, 1_000),
        ),
        seed("mavlink", "two_frames", two),
    ]
}

fn camera_seeds() -> Vec<Seed> {
    let frame = |seq: u32, w: u32, h: u32| DepthFrame {
        seq,
        timestamp_us: 1_000_000 + u64::from(seq),
        clock: hestia_firmware::camera_source::StampClock::Vehicle,
        width: w,
        height: h,
        depth: (0..w * h).map(|i| 1.0 + i as f32 * 0.25).collect(),
        gray: (0..w * h).map(|i| i as u8).collect(),
    };
    let one = frame(1, 4, 3).encode().unwrap_or_default();
    let mut two = one.clone();
    two.extend(frame(2, 2, 2).encode().unwrap_or_default());
    vec![
        seed("camera_wire", "frame", one),
        seed("camera_wire", "two_frames", two),
    ]
}

fn ftp_seeds() -> Vec<Seed> {
    let request = |seq: u16, op: Opcode, offset: u32, data: &[u8]| {
        Payload::request(seq, 0, op, offset, data)
            .map(|p| p.encode().to_vec())
            .unwrap_or_default()
    };
    let session = [
        request(1, Opcode::CreateDirectory, 0, b"d"),
        request(2, Opcode::CreateFile, 0, b"d/f"),
        request(3, Opcode::WriteFile, 0, b"hello"),
        request(4, Opcode::TerminateSession, 0, b""),
        request(5, Opcode::OpenFileRO, 0, b"d/f"),
        request(6, Opcode::BurstReadFile, 0, b""),
        request(7, Opcode::CalcFileCRC32, 0, b"d/f"),
        request(8, Opcode::ListDirectory, 0, b"d"),
        request(9, Opcode::Rename, 0, b"d/f\0d/g"),
        request(10, Opcode::TruncateFile, 2, b"d/g"),
        request(11, Opcode::RemoveFile, 0, b"d/g"),
        request(12, Opcode::ResetSessions, 0, b""),
    ]
    .concat();
    vec![
        seed("ftp", "session", session),
        seed(
            "ftp",
            "list_root",
            request(1, Opcode::ListDirectory, 0, b"/"),
        ),
    ]
}

/// A unit cube, twelve triangles, in the text formats (and binary STL).
fn mesh_seeds() -> Vec<Seed> {
    const V: [[f32; 3]; 8] = [
        [0., 0., 0.],
        [1., 0., 0.],
        [1., 1., 0.],
        [0., 1., 0.],
        [0., 0., 1.],
        [1., 0., 1.],
        [1., 1., 1.],
        [0., 1., 1.],
    ];
    const Q: [[usize; 4]; 6] = [
        [0, 3, 2, 1],
        [4, 5, 6, 7],
        [0, 1, 5, 4],
        [1, 2, 6, 5],
        [2, 3, 7, 6],
        [3, 0, 4, 7],
    ];
    let verts = |f: &dyn Fn(&[f32; 3]) -> String| V.iter().map(f).collect::<String>();
    let obj = format!(
        "# cube\no cube\n{}{}",
        verts(&|v| format!("v {} {} {}\n", v[0], v[1], v[2])),
        Q.iter()
            .map(|q| format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1))
            .collect::<String>()
    );
    // OFF and ASCII PLY list the same vertex and face lines.
    let body = format!(
        "{}{}",
        verts(&|v| format!("{} {} {}\n", v[0], v[1], v[2])),
        Q.iter()
            .map(|q| format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]))
            .collect::<String>()
    );
    let off = format!("OFF\n8 6 0\n{body}");
    let ply = format!(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n{body}"
    );
    let tris: Vec<[usize; 3]> = Q
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    let stl_ascii = format!(
        "solid cube\n{}endsolid cube\n",
        tris.iter()
            .map(|t| {
                let c = t.map(|i| V[i]);
                format!(
                    "facet normal 0 0 0\nouter loop\n{}endloop\nendfacet\n",
                    c.iter()
                        .map(|v| format!("vertex {} {} {}\n", v[0], v[1], v[2]))
                        .collect::<String>()
                )
            })
            .collect::<String>()
    );
    let mut stl_binary = vec![0u8; 80];
    stl_binary.extend((tris.len() as u32).to_le_bytes());
    for t in &tris {
        stl_binary.extend([0u8; 12]);
        for &i in t {
            for c in V[i] {
                stl_binary.extend(c.to_le_bytes());
            }
        }
        stl_binary.extend([0u8; 2]);
    }
    vec![
        seed("mesh_obj", "cube.obj", obj.into_bytes()),
        seed("mesh_off", "cube.off", off.into_bytes()),
        seed("mesh_ply", "cube.ply", ply.into_bytes()),
        seed("mesh_stl", "cube_ascii.stl", stl_ascii.into_bytes()),
        seed("mesh_stl", "cube_binary.stl", stl_binary),
        seed("mesh_gltf", "triangle.gltf", gltf_triangle().into_bytes()),
    ]
}

/// One triangle, its buffer a base64 data URI (positions then u16 indices).
fn gltf_triangle() -> String {
    let mut buf = Vec::new();
    for v in [[0f32, 0., 0.], [1., 0., 0.], [0., 1., 0.]] {
        for c in v {
            buf.extend(c.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2] {
        buf.extend(i.to_le_bytes());
    }
    buf.extend([0u8; 2]);
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
"buffers":[{{"byteLength":44,"uri":"data:application/octet-stream;base64,{}"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
{{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}]}}"#,
        base64(&buf)
    )
}

fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for (k, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if k <= c.len() {
                s.push(A[(n >> shift) as usize & 63] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// Real meshes under `shared` (files under 512 KiB, a few per format) as seeds.
pub fn shared_meshes(shared: &Path) -> Vec<Seed> {
    let mut found = Vec::new();
    walk(shared, &mut found);
    found.sort();
    let mut out = Vec::new();
    for (ext, target, max) in [
        ("obj", "mesh_obj", 4),
        ("glb", "mesh_gltf", 6),
        ("stl", "mesh_stl", 2),
        ("ply", "mesh_ply", 2),
        ("off", "mesh_off", 2),
    ] {
        let mut n = 0;
        for p in &found {
            let small = std::fs::metadata(p).is_ok_and(|m| m.len() < 512 * 1024);
            if n < max
                && small
                && p.extension().is_some_and(|e| e.eq_ignore_ascii_case(ext))
                && let Ok(b) = std::fs::read(p)
            {
                {
                    let name = p
                        .file_name()
                        .map_or("mesh".into(), |n| n.to_string_lossy().into_owned());
                    out.push(seed(target, &name, b));
                    n += 1;
                }
            }
        }
    }
    out
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}
