//! What the recorder is handed: plain values, built on the flight loop's thread, encoded
//! on the recorder's.

use std::path::PathBuf;

use hestia_core::planner::{Planner, Viewpoint};
use hestia_core::{CameraPose, Vec3, VoxelGrid};
use serde::{Deserialize, Serialize};

use crate::camera_source::DepthFrame;
use crate::fallback::{Planned, PlannerWithFallback};
use crate::planners::G;

/// Severity of an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Normal operation.
    Info,
    /// A failsafe or a refusal.
    Warning,
    /// A fault.
    Error,
}

/// A camera pose with its floats' IEEE-754 bits: replay compares and rebuilds poses bit
/// for bit (the bits are the authority; the floats are for people and Foxglove).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExactPose {
    /// ENU metres.
    pub position: [f32; 3],
    /// Radians, ENU, from +x.
    pub yaw: f32,
    /// Radians, positive looking down.
    pub pitch: f32,
    /// `position`, `yaw`, `pitch` as bits.
    pub bits: [u32; 5],
}

impl ExactPose {
    /// The exact record of `p`.
    pub fn of(p: &CameraPose) -> Self {
        let position = [p.position.x, p.position.y, p.position.z];
        let [x, y, z] = position;
        let bits = [x, y, z, p.yaw, p.pitch].map(f32::to_bits);
        Self {
            position,
            yaw: p.yaw,
            pitch: p.pitch,
            bits,
        }
    }

    /// The pose, rebuilt from the bits exactly (no look-at round trip).
    pub fn pose(&self) -> CameraPose {
        let [x, y, z, yaw, pitch] = self.bits.map(f32::from_bits);
        CameraPose {
            position: Vec3::new(x, y, z),
            yaw,
            pitch,
        }
    }
}

/// A viewpoint with its floats' bits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExactView {
    /// Where to fly (ENU metres).
    pub position: [f32; 3],
    /// What to look at.
    pub look_at: [f32; 3],
    /// `position` and `look_at` as bits.
    pub bits: [u32; 6],
}

impl ExactView {
    /// The exact record of `v`.
    pub fn of(v: &Viewpoint) -> Self {
        let position = [v.position.x, v.position.y, v.position.z];
        let look_at = [v.look_at.x, v.look_at.y, v.look_at.z];
        let ([x, y, z], [a, b, c]) = (position, look_at);
        let bits = [x, y, z, a, b, c].map(f32::to_bits);
        Self {
            position,
            look_at,
            bits,
        }
    }

    /// The viewpoint, rebuilt from the bits exactly.
    pub fn viewpoint(&self) -> Viewpoint {
        let [x, y, z, a, b, c] = self.bits.map(f32::from_bits);
        Viewpoint {
            position: Vec3::new(x, y, z),
            look_at: Vec3::new(a, b, c),
        }
    }
}

/// One planning round, with the exact values the planner returned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRecord {
    /// Views fused when it was planned (the plan is for view `view + 1`).
    pub view: usize,
    /// The planner that flies (after any start-up fallback).
    pub planner: String,
    /// The pose it planned from (the last capture's).
    pub from: ExactPose,
    /// The viewpoint chosen (`None`: no planner gave one, see `error`).
    pub chosen: Option<ExactView>,
    /// The primary's repeated-view guard refused its first choice.
    pub guarded: bool,
    /// Why the primary's plan was not flown (`None`: it was, or nothing was).
    pub fell_back: Option<String>,
    /// Why no viewpoint came at all (the vehicle holds and plans again).
    pub error: Option<String>,
    /// The candidate viewpoints the planner scored (empty for a planner that does not say).
    pub considered: Vec<ExactView>,
    /// How long planning took, seconds.
    pub latency_s: f64,
}

impl PlanRecord {
    /// The record of one round for view `view`, planned from `from` in `latency_s`.
    pub fn new(
        view: usize,
        planner: &PlannerWithFallback,
        from: &CameraPose,
        result: &Result<Planned, String>,
        latency_s: f64,
    ) -> Self {
        let (chosen, guarded, fell_back, error) = match result {
            Ok(p) => (
                Some(ExactView::of(&p.viewpoint)),
                p.guarded,
                p.fell_back.clone(),
                None,
            ),
            Err(why) => (None, false, None, Some(why.clone())),
        };
        Self {
            view,
            planner: planner.flying().into(),
            from: ExactPose::of(from),
            chosen,
            guarded,
            fell_back,
            error,
            considered: planner.considered().iter().map(ExactView::of).collect(),
            latency_s,
        }
    }
}

/// What a capture's exact inputs to fusion were, beside its images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureRecord {
    /// Views fused, this one included.
    pub view: usize,
    /// The request it answered.
    pub seq: u32,
    /// Capture time on the flight controller's clock, microseconds.
    pub timestamp_us: u64,
    /// The pose it was fused at (its 5-DoF view).
    pub pose: ExactPose,
    /// The rotation it was fused at (optical to world, column-major, as bits), when it is
    /// not the view's: a camera on a body mount rolls. Absent: the view's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_bits: Option<[u32; 9]>,
}

impl CaptureRecord {
    /// The full frame it was fused at, rebuilt from the bits exactly.
    pub fn frame(&self) -> hestia_core::CameraFrame {
        let view = self.pose.pose();
        let mut frame = hestia_core::CameraFrame::from(&view);
        if let Some(bits) = self.rotation_bits {
            frame.rotation = nalgebra::Matrix3::from_column_slice(&bits.map(f32::from_bits));
        }
        frame
    }

    /// The frame and the view, as the capture fused them.
    pub fn posed(&self) -> crate::mount::Posed {
        crate::mount::Posed {
            frame: self.frame(),
            view: self.pose.pose(),
        }
    }
}

/// `posed`'s rotation as bits when it is not its view's (see
/// [`CaptureRecord::rotation_bits`]).
pub fn rotation_bits(posed: &crate::mount::Posed) -> Option<[u32; 9]> {
    let own = hestia_core::CameraFrame::from(&posed.view);
    (posed.frame.rotation != own.rotation).then(|| {
        let mut bits = [0u32; 9];
        for (b, v) in bits.iter_mut().zip(posed.frame.rotation.iter()) {
            *b = v.to_bits();
        }
        bits
    })
}

/// One thing to record.
// A capture owns its frame (moved, never copied): boxing it would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A mission begins: open its file, with this metadata.
    MissionStart {
        /// Key-value pairs for the file's `hestia` metadata record.
        metadata: Vec<(String, String)>,
        /// The model the planner loaded: attached to the file, so a replay needs nothing
        /// else (read on the writer's thread).
        model: Option<PathBuf>,
    },
    /// A fused capture: the frame, the pose it was fused at, the grid after it.
    Capture {
        /// Views taken, this one included.
        view: usize,
        /// The pose the frame was fused at (interpolated at its timestamp, on the mount).
        pose: crate::mount::Posed,
        /// The frame.
        frame: DepthFrame,
        /// The grid with this frame fused.
        grid: Box<VoxelGrid<G>>,
    },
    /// A planning round.
    Plan(PlanRecord),
    /// A setpoint sent, and where the vehicle was (the pose stream, at the setpoint rate).
    Setpoint {
        /// The setpoint (ENU metres).
        position: Vec3,
        /// Its yaw (ENU radians).
        yaw: f32,
        /// The vehicle's position then.
        vehicle: Vec3,
        /// The vehicle's yaw then.
        vehicle_yaw: f32,
    },
    /// An event, failsafe or error.
    Event {
        /// Severity.
        level: Level,
        /// What happened.
        text: String,
    },
    /// A MAVLink frame as it went over the wire.
    Mavlink {
        /// Received (`true`) or sent.
        inbound: bool,
        /// The datagram's bytes.
        bytes: Vec<u8>,
    },
    /// The mission is over: close its file (the report goes in as the last event).
    MissionEnd {
        /// The `HESTIA_RESULT` JSON.
        report: String,
    },
}
