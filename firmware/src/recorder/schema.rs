//! The file's layout: its topics, and each record as a Foxglove well-known message (the
//! writer encodes with these; the reader and `hestia replay` decode with the same).

use foxglove::bytes::Bytes;
use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, LinePrimitive, Log, PackedElementField, Point3, Pose,
    PoseInFrame, Quaternion, RawImage, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp,
    Vector3, VoxelGrid as FoxgloveGrid,
};
use hestia_core::camera::CameraFrame;
use hestia_core::scene::voxels;
use hestia_core::{CameraPose, Vec3, VoxelGrid, VoxelState};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

use super::record::{Level, PlanRecord};
use crate::camera_source::DepthFrame;
use crate::planners::G;

/// Each capture's depth frame (`foxglove.RawImage`, 32FC1, metres).
pub const DEPTH_TOPIC: &str = "/camera/depth";
/// Each capture's gray image (`foxglove.RawImage`, mono8).
pub const GRAY_TOPIC: &str = "/camera/gray";
/// The camera pose each capture was fused at (`foxglove.PoseInFrame`).
pub const POSE_TOPIC: &str = "/camera/pose";
/// Each capture's exact fusion inputs (JSON [`super::record::CaptureRecord`]).
pub const CAPTURE_TOPIC: &str = "/camera/capture";
/// The fused grid after each view (`foxglove.VoxelGrid`, see [`GRID_FIELDS`]).
pub const GRID_TOPIC: &str = "/grid";
/// Each planning round's exact values (JSON [`PlanRecord`]).
pub const PLAN_TOPIC: &str = "/planner/plan";
/// Each plan drawn: the chosen viewpoint, its look-at, the candidates, the camera path
/// (`foxglove.SceneUpdate`).
pub const PLAN_SCENE_TOPIC: &str = "/planner/scene";
/// Every setpoint sent (`foxglove.PoseInFrame`).
pub const SETPOINT_TOPIC: &str = "/setpoint";
/// The vehicle's pose at each setpoint (`foxglove.PoseInFrame`).
pub const VEHICLE_TOPIC: &str = "/vehicle/pose";
/// Every MAVLink datagram in and out (JSON: direction and hex bytes).
pub const MAVLINK_TOPIC: &str = "/mavlink";
/// Events, failsafes and errors (`foxglove.Log`).
pub const LOG_TOPIC: &str = "/log";
/// The scene frame every pose is in (ENU metres).
pub const SCENE_FRAME: &str = "scene";
/// The attachment holding the model the planner loaded.
pub const MODEL_ATTACHMENT: &str = "model.onnx";
/// The metadata record's name.
pub const METADATA_NAME: &str = "hestia";

/// One grid cell's bytes: state (0 unknown, 1 free, 2 uncertain, 3 occupied), the seen
/// faces' bit mask, the log-odds (f32 little-endian), then a display colour.
pub const GRID_FIELDS: [(&str, u32, i32); 7] = [
    ("state", 0, UINT8),
    ("faces", 1, UINT8),
    ("logodds", 2, FLOAT32),
    ("red", 6, UINT8),
    ("green", 7, UINT8),
    ("blue", 8, UINT8),
    ("alpha", 9, UINT8),
];
/// Bytes per grid cell.
pub const GRID_CELL: usize = 10;
const UINT8: i32 = 1;
const FLOAT32: i32 = 7;

/// A log time (ns since the UNIX epoch) as a Foxglove timestamp.
pub fn timestamp(t_ns: u64) -> Timestamp {
    Timestamp::new((t_ns / 1_000_000_000) as u32, (t_ns % 1_000_000_000) as u32)
}

/// The frame's depth (32FC1) and gray (mono8) images.
pub fn images(frame: &DepthFrame, stamp: Timestamp) -> (RawImage, RawImage) {
    let depth: Vec<u8> = frame.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
    let image = |encoding: &str, step: u32, data: Vec<u8>| RawImage {
        timestamp: Some(stamp),
        frame_id: "camera".into(),
        width: frame.width,
        height: frame.height,
        encoding: encoding.into(),
        step,
        data: Bytes::from(data),
    };
    (
        image("32FC1", frame.width * 4, depth),
        image("mono8", frame.width, frame.gray.clone()),
    )
}

/// The frame back from its two images, with `seq` and `timestamp_us` (`None`: they do
/// not describe one frame).
pub fn frame_of(
    depth: &RawImage,
    gray: &RawImage,
    seq: u32,
    timestamp_us: u64,
) -> Option<DepthFrame> {
    let n = depth.width as usize * depth.height as usize;
    let ok = depth.encoding == "32FC1"
        && gray.encoding == "mono8"
        && (depth.width, depth.height) == (gray.width, gray.height)
        && depth.data.len() == 4 * n
        && gray.data.len() == n;
    ok.then(|| DepthFrame {
        seq,
        timestamp_us,
        clock: crate::camera_source::StampClock::Vehicle,
        width: depth.width,
        height: depth.height,
        depth: depth
            .data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        gray: gray.data.to_vec(),
    })
}

/// Yaw about z, then pitch (positive down) about y.
fn orientation(yaw: f32, pitch: f32) -> Quaternion {
    let (sz, cz) = (f64::from(yaw) / 2.0).sin_cos();
    let (sp, cp) = (f64::from(pitch) / 2.0).sin_cos();
    Quaternion {
        x: -sz * sp,
        y: cz * sp,
        z: sz * cp,
        w: cz * cp,
    }
}

fn vector(p: &Vec3) -> Vector3 {
    Vector3 {
        x: f64::from(p.x),
        y: f64::from(p.y),
        z: f64::from(p.z),
    }
}

fn pose(position: &Vec3, yaw: f32, pitch: f32) -> Pose {
    Pose {
        position: Some(vector(position)),
        orientation: Some(orientation(yaw, pitch)),
    }
}

/// A pose in the scene frame.
pub fn pose_in_frame(position: &Vec3, yaw: f32, pitch: f32, stamp: Timestamp) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(stamp),
        frame_id: SCENE_FRAME.into(),
        pose: Some(pose(position, yaw, pitch)),
    }
}

/// The camera's pose in the scene frame: its full frame (a body-mounted camera's roll
/// included), drawn as Foxglove draws a pose (x forward, y left, z up).
pub fn camera_pose(f: &CameraFrame, stamp: Timestamp) -> PoseInFrame {
    let r = f.rotation.cast::<f64>();
    // The optical frame's columns are right, down, forward.
    let drawn = Matrix3::from_columns(&[r.column(2).into_owned(), -r.column(0), -r.column(1)]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(drawn));
    PoseInFrame {
        timestamp: Some(stamp),
        frame_id: SCENE_FRAME.into(),
        pose: Some(Pose {
            position: Some(vector(&f.position)),
            orientation: Some(Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            }),
        }),
    }
}

fn state_code(s: VoxelState) -> u8 {
    match s {
        VoxelState::Unknown => 0,
        VoxelState::Free => 1,
        VoxelState::Uncertain => 2,
        VoxelState::Occupied => 3,
    }
}

/// Display colour: unknown faint grey, free clear, occupied red to green as its faces
/// are seen.
fn colour(state: VoxelState, faces: u8) -> [u8; 4] {
    match state {
        VoxelState::Unknown => [128, 128, 128, 12],
        VoxelState::Free => [0, 0, 0, 0],
        VoxelState::Uncertain => [230, 200, 40, 90],
        VoxelState::Occupied => {
            let seen = faces.count_ones() as u16 * 255 / 6;
            [(255 - seen) as u8, seen as u8, 40, 255]
        }
    }
}

/// The grid's cells, Z-Y-X as Foxglove lays them out (see [`GRID_FIELDS`]).
pub fn grid_cells(grid: &VoxelGrid<G>) -> Vec<u8> {
    let mut data = vec![0u8; G * G * G * GRID_CELL];
    for v in voxels::<G>() {
        let at = ((v[2] * G + v[1]) * G + v[0]) * GRID_CELL;
        let cell = &mut data[at..at + GRID_CELL];
        let state = grid.state(v);
        cell[0] = state_code(state);
        cell[1] = grid.faces(v);
        cell[2..6].copy_from_slice(&grid.logodds(v).to_le_bytes());
        cell[6..10].copy_from_slice(&colour(state, grid.faces(v)));
    }
    data
}

/// The fused grid as a `foxglove.VoxelGrid` over the scene box.
pub fn voxel_grid(grid: &VoxelGrid<G>, stamp: Timestamp) -> FoxgloveGrid {
    let s = grid.scene();
    let cell = s.voxel_size::<G>();
    FoxgloveGrid {
        timestamp: Some(stamp),
        frame_id: SCENE_FRAME.into(),
        pose: Some(Pose {
            position: Some(vector(&s.min)),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        row_count: G as u32,
        column_count: G as u32,
        cell_size: Some(vector(&cell)),
        slice_stride: (G * G * GRID_CELL) as u32,
        row_stride: (G * GRID_CELL) as u32,
        cell_stride: GRID_CELL as u32,
        fields: GRID_FIELDS
            .iter()
            .map(|&(name, offset, r#type)| PackedElementField {
                name: name.into(),
                offset,
                r#type,
            })
            .collect(),
        data: Bytes::from(grid_cells(grid)),
    }
}

/// The first cell where two grids' cell data differ (its voxel `[x, y, z]`), ignoring the
/// display colour; `None` when they agree (a size mismatch is cell `[0, 0, 0]`).
pub fn first_grid_difference(a: &[u8], b: &[u8]) -> Option<[usize; 3]> {
    if a.len() != b.len() {
        return Some([0, 0, 0]);
    }
    let i = a
        .chunks_exact(GRID_CELL)
        .zip(b.chunks_exact(GRID_CELL))
        .position(|(x, y)| x[..6] != y[..6])?;
    Some([i % G, (i / G) % G, i / (G * G)])
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// A plan drawn: an arrow at the chosen viewpoint looking at its look-at (a sphere), the
/// candidates considered as small cubes, and the camera path so far.
pub fn plan_scene(plan: &PlanRecord, path: &[Vec3], stamp: Timestamp) -> SceneUpdate {
    let entity = |id: &str| SceneEntity {
        timestamp: Some(stamp),
        frame_id: SCENE_FRAME.into(),
        id: id.into(),
        ..Default::default()
    };
    let mut chosen = entity("plan");
    if let Some(c) = &plan.chosen {
        let v = c.viewpoint();
        if let Ok(p) = CameraPose::look_at(v.position, v.look_at) {
            chosen.arrows.push(ArrowPrimitive {
                pose: Some(pose(&v.position, p.yaw, p.pitch)),
                shaft_length: 0.8,
                shaft_diameter: 0.08,
                head_length: 0.3,
                head_diameter: 0.2,
                color: rgba(0.1, 0.5, 1.0, 1.0),
            });
        }
        chosen.spheres.push(SpherePrimitive {
            pose: Some(pose(&v.look_at, 0.0, 0.0)),
            size: Some(Vector3 {
                x: 0.3,
                y: 0.3,
                z: 0.3,
            }),
            color: rgba(1.0, 0.3, 0.9, 1.0),
        });
    }
    for c in &plan.considered {
        chosen.cubes.push(CubePrimitive {
            pose: Some(pose(&c.viewpoint().position, 0.0, 0.0)),
            size: Some(Vector3 {
                x: 0.15,
                y: 0.15,
                z: 0.15,
            }),
            color: rgba(0.8, 0.8, 0.8, 0.5),
        });
    }
    let mut trail = entity("path");
    trail.lines.push(LinePrimitive {
        r#type: 0, // line strip
        thickness: 0.05,
        points: path
            .iter()
            .map(|p| Point3 {
                x: f64::from(p.x),
                y: f64::from(p.y),
                z: f64::from(p.z),
            })
            .collect(),
        color: rgba(1.0, 1.0, 1.0, 1.0),
        ..Default::default()
    });
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![chosen, trail],
    }
}

/// An event as a `foxglove.Log`.
pub fn log(t_ns: u64, level: Level, text: &str) -> Log {
    Log {
        timestamp: Some(timestamp(t_ns)),
        level: match level {
            Level::Info => 2,
            Level::Warning => 3,
            Level::Error => 4,
        },
        message: text.into(),
        name: "hestia-firmware".into(),
        file: String::new(),
        line: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3 as V3;

    fn drawn(q: &Quaternion) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z))
    }

    /// A level camera's pose is its yaw and pitch; a rolled one's is drawn rolled: its
    /// x axis along the optical axis, its z axis against the image's down.
    #[test]
    fn the_camera_pose_is_drawn_with_the_frames_roll() {
        let p = CameraPose::new(Vec3::new(1.0, 2.0, 3.0), 0.7, 0.4).unwrap();
        let level = camera_pose(&CameraFrame::from(&p), Timestamp::default());
        let q = drawn(&level.pose.unwrap().orientation.unwrap());
        assert!(q.angle_to(&drawn(&orientation(0.7, 0.4))) < 1e-6);

        let roll = nalgebra::Rotation3::from_axis_angle(&V3::z_axis(), 0.5);
        let f = CameraFrame {
            position: p.position,
            rotation: p.rotation() * roll.matrix(),
        };
        let rolled = camera_pose(&f, Timestamp::default());
        let q = drawn(&rolled.pose.unwrap().orientation.unwrap());
        let r = f.rotation.cast::<f64>();
        assert!((q * V3::x() - r.column(2)).norm() < 1e-6);
        assert!((q * V3::z() + r.column(1)).norm() < 1e-6);
        assert!((q * V3::z() - V3::z()).norm() > 0.1, "the roll is drawn");
    }
}
