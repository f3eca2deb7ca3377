//! What the recorder is handed: plain values, built on the flight loop's thread, encoded
//! on the recorder's.

use hestia_core::CameraPose;
use hestia_core::planner::Viewpoint;
use serde::Serialize;

use crate::camera::Frame;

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

/// One plan, with the exact values the planner returned (replay compares them bit for
/// bit, so floats are kept as their bits too).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanRecord {
    /// The view the plan is for (views taken so far).
    pub view: usize,
    /// The planner that flies (after any start-up fallback).
    pub planner: String,
    /// Where to fly and what to look at.
    pub position: [f32; 3],
    /// The look-at point.
    pub look_at: [f32; 3],
    /// `position` and `look_at` as IEEE-754 bits, for a bit-exact comparison.
    pub bits: [u32; 6],
    /// The primary's repeated-view guard refused its first choice.
    pub guarded: bool,
    /// Why the primary's plan was not flown (`None`: it was).
    pub fell_back: Option<String>,
    /// How long planning took, seconds.
    pub latency_s: f64,
}

impl PlanRecord {
    /// The record of `v`, planned by `planner` for view `view` in `latency_s`.
    pub fn new(
        view: usize,
        planner: &str,
        v: &Viewpoint,
        guarded: bool,
        fell_back: Option<String>,
        latency_s: f64,
    ) -> Self {
        let position = [v.position.x, v.position.y, v.position.z];
        let look_at = [v.look_at.x, v.look_at.y, v.look_at.z];
        let mut bits = [0u32; 6];
        for (b, x) in bits.iter_mut().zip(position.iter().chain(look_at.iter())) {
            *b = x.to_bits();
        }
        Self {
            view,
            planner: planner.into(),
            position,
            look_at,
            bits,
            guarded,
            fell_back,
            latency_s,
        }
    }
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
    },
    /// A fused capture: the frame and the pose it was fused at.
    Capture {
        /// Views taken, this one included.
        view: usize,
        /// The pose the frame was fused at (interpolated at its timestamp).
        pose: CameraPose,
        /// The frame.
        frame: Frame,
    },
    /// A plan.
    Plan(PlanRecord),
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
