//! What `hestia-vehicle` tells its supervisor (`hestia sitl`, the end-to-end tests): one
//! JSON object per stdout line, a [`VehicleEvent`], and the final [`Report`] (the JSON
//! file of `--report`). Both serialise and deserialise, so the vehicle and whoever reads
//! it share one definition of every key.
//!
//! A line is `{"event": "<kind>", ...fields}`: `ready` first (the bound addresses), then
//! `capture`, `status`, `armed` / `disarmed`, `dropout`, `crash` and `error` as they
//! happen, and `exit` last. Numbers the vehicle holds as `f32` are carried widened to `f64`.

use serde::{Deserialize, Serialize};

use super::camera_server::CameraStats;
use super::modes::Flavour;

/// One stdout line of the vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum VehicleEvent {
    /// The ports are bound: the first line.
    Ready {
        /// The MAVLink endpoint's UDP address.
        mavlink: String,
        /// The ground-station port's UDP address (`--gcs`); absent without one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gcs: Option<String>,
        /// The SITL camera's TCP address.
        camera: String,
        /// The autopilot imitated.
        autopilot: Flavour,
        /// The scene's name.
        scene: String,
    },
    /// A frame could not be rendered or scored (the request goes unanswered or unscored).
    Error {
        /// What failed.
        what: String,
    },
    /// A frame was sent uncorrupted and fused into the ground-truth score.
    Capture {
        /// Views scored so far, this one included.
        view: u32,
        /// The request's sequence number.
        seq: u32,
        /// Simulated time (s).
        t: f64,
        /// The flight controller's clock at the frame (µs): what its telemetry stamps
        /// that instant with (`--clock-offset-s` and `--clock-drift-ppm` applied).
        #[serde(default)]
        fc_us: u64,
        /// The true camera pose: x, y, z (scene ENU, m), yaw, pitch (rad).
        pose: [f64; 5],
        /// Face coverage ratio in [0, 1] after this view.
        face_coverage: f64,
        /// Voxel coverage ratio in [0, 1] after this view.
        voxel_coverage: f64,
    },
    /// The telemetry dropout asked for (`--telemetry-dropout-at-view`) began.
    Dropout {
        /// Simulated start time (s).
        start: f64,
        /// Simulated end time (s).
        end: f64,
    },
    /// The vehicle armed.
    Armed {
        /// Simulated time (s).
        t: f64,
        /// On the ground.
        landed: bool,
    },
    /// The vehicle disarmed.
    Disarmed {
        /// Simulated time (s).
        t: f64,
        /// On the ground.
        landed: bool,
    },
    /// The body touched the scene's mesh: the vehicle crashed (at most once a run; see
    /// [`Crash`] for what the vehicle does then).
    Crash(Crash),
    /// A STATUSTEXT the autopilot sent.
    Status {
        /// Simulated time (s).
        t: f64,
        /// The text.
        text: String,
    },
    /// The vehicle stopped: the last line, after the report was written.
    Exit {
        /// Views scored.
        views: u32,
        /// Final face coverage ratio.
        face_coverage: f64,
        /// Final voxel coverage ratio.
        voxel_coverage: f64,
        /// On the ground and disarmed.
        landed: bool,
        /// Position targets outside the safe box.
        violations: u64,
        /// It crashed into the scene (the `crash` line and the report say where).
        #[serde(default)]
        crashed: bool,
    },
}

impl VehicleEvent {
    /// The event on one stdout line, `None` for anything else.
    pub fn parse(line: &str) -> Option<Self> {
        serde_json::from_str(line).ok()
    }
}

/// A crash: the vehicle's body (a sphere of `body_radius_m` about its position) touched
/// the scene's mesh during a physics step (see `vehicle::collision`).
///
/// From then on the vehicle is wreckage: its motors are off (it reports itself disarmed,
/// with `MAV_STATE_EMERGENCY` in its heartbeat), it stays where it first touched (no
/// fall: the point-mass dynamics cannot rest on the mesh), it obeys no position target
/// and refuses to arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Crash {
    /// Simulated time of the physics step that touched (s).
    pub t_s: f64,
    /// The body's centre at first contact (scene ENU, m).
    pub position_enu: [f32; 3],
    /// The nearest point of the scene's mesh: where it hit (scene ENU, m).
    pub surface_enu: [f32; 3],
    /// Distance from the body's centre to the mesh at first contact (m): the body radius
    /// when the step came from clear air, less when it began inside it.
    pub clearance_m: f32,
    /// The body radius tested (m).
    pub body_radius_m: f32,
    /// Speed just before the contact (m/s).
    pub speed_m_s: f32,
    /// The autopilot's mode at the crash.
    pub mode: String,
}

impl std::fmt::Display for Crash {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.position_enu;
        let [sx, sy, sz] = self.surface_enu;
        write!(
            f,
            "crashed into the scene at t = {:.2} s (simulated), at ({x:.2}, {y:.2}, {z:.2}) \
             ENU m, {:.2} m/s in {}: the {:.2} m body touched the mesh at \
             ({sx:.2}, {sy:.2}, {sz:.2})",
            self.t_s, self.speed_m_s, self.mode, self.body_radius_m
        )
    }
}

/// What happened while telemetry was withheld.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DropoutReport {
    /// Simulated start time (s).
    pub start_s: f64,
    /// Simulated end time (s).
    pub end_s: f64,
    /// Position targets received during the dropout.
    pub setpoints: u64,
    /// Largest distance (m) between the vehicle at the dropout's start and where it was
    /// during the dropout.
    pub max_drift_m: f32,
    /// Largest distance the vehicle moved during the dropout's second half (once the
    /// companion has had time to notice the stale telemetry).
    pub late_drift_m: f32,
    /// Largest distance between position targets received in the dropout's second half.
    pub late_setpoint_spread_m: f32,
    /// Distance between the vehicle and the last position target when the dropout ended:
    /// small when the companion held a fixed point and the vehicle reached it.
    pub end_offset_m: Option<f32>,
}

/// The final report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// ardupilot or px4.
    pub autopilot: Flavour,
    /// The scene's name.
    pub scene: String,
    /// Frames fused into the ground-truth score (sent uncorrupted).
    pub views_captured: u32,
    /// Face coverage ratio in [0, 1].
    pub face_coverage: f32,
    /// Voxel coverage ratio in [0, 1].
    pub voxel_coverage: f32,
    /// Headline coverage on the evaluation grid (0.25 m cells), in [0, 1]; `None`
    /// when the object has no counted cell.
    pub eval_coverage: Option<f32>,
    /// Point coverage at 0.1 m, in [0, 1].
    pub point_coverage: f32,
    /// Chamfer distance (cm), when object points were seen.
    pub chamfer_cm: Option<f32>,
    /// Mean voxel coverage over the views, percent.
    pub auc: f32,
    /// Raw coverage counts.
    pub coverage: CoverageCounts,
    /// Position targets received.
    pub setpoints: u64,
    /// Position targets outside the safe box.
    pub setpoint_violations: u64,
    /// Geofence breaches.
    pub fence_breaches: u64,
    /// On the ground and disarmed at exit.
    pub landed: bool,
    /// Whether it ever took off.
    pub took_off: bool,
    /// Armed at exit.
    pub armed: bool,
    /// Mode at exit.
    pub mode: String,
    /// Simulated seconds run.
    pub sim_time_s: f64,
    /// Real seconds run.
    pub wall_time_s: f64,
    /// Real seconds the simulated clock paused because the simulator fell behind real
    /// time (see `MAX_LAG_S`): 0 on a machine that keeps up.
    #[serde(default)]
    pub slipped_s: f64,
    /// Path length flown (m).
    pub distance_m: f32,
    /// Camera link counters.
    pub camera: CameraStats,
    /// Autopilot counters.
    pub audit: Audit,
    /// The telemetry dropout, if one was asked for and happened.
    pub dropout: Option<DropoutReport>,
    /// The body radius the crash check used (m).
    #[serde(default)]
    pub body_radius_m: f32,
    /// The crash, if the vehicle crashed into the scene.
    #[serde(default)]
    pub crash: Option<Crash>,
}

impl Report {
    /// Reads a report file written by `--report`.
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        use anyhow::Context as _;
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("no vehicle report at {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))
    }
}

/// Coverage counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoverageCounts {
    /// Faces seen.
    pub faces_seen: u32,
    /// Faces in the truth.
    pub faces_total: u32,
    /// Surface voxels covered.
    pub voxels_covered: u32,
    /// Surface voxels in the truth.
    pub voxels_total: u32,
}

/// A position target received that fell outside the safe box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Violation {
    /// Simulated time (s).
    pub t: f64,
    /// The target in scene ENU.
    pub enu: [f32; 3],
}

/// Counters for the final report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Audit {
    /// Position targets received.
    pub setpoints: u64,
    /// Position targets outside the safe box or not finite.
    pub violations: u64,
    /// The first few violations.
    pub violation_examples: Vec<Violation>,
    /// Position targets in a frame other than `MAV_FRAME_LOCAL_NED` (ignored).
    pub unsupported_frames: u64,
    /// Geofence breaches.
    pub fence_breaches: u64,
    /// Commands received.
    pub commands: u64,
    /// Commands refused (any result but accepted).
    pub commands_refused: u64,
    /// Times OFFBOARD fell back to hold for lack of setpoints.
    pub offboard_losses: u64,
    /// When OFFBOARD was first lost (simulated s).
    #[serde(default)]
    pub offboard_lost_at: Option<f64>,
    /// When the last position target came (simulated s).
    #[serde(default)]
    pub last_setpoint_at: Option<f64>,
    /// How far the vehicle moved from where it was at the last position target to the
    /// end (m): what it did once the companion fell silent.
    #[serde(default)]
    pub drift_after_last_setpoint_m: Option<f32>,
    /// The highest the body flew (ENU z, m): compare it with the safe box's top.
    #[serde(default)]
    pub highest_m: Option<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The keys and values the supervisors read, spelled as on the wire.
    #[test]
    fn lines_keep_their_wire_names() {
        let ready = VehicleEvent::Ready {
            mavlink: "127.0.0.1:1".into(),
            gcs: None,
            camera: "127.0.0.1:2".into(),
            autopilot: Flavour::ArduPilot,
            scene: "procedural:house:0".into(),
        };
        let v: serde_json::Value = serde_json::to_value(&ready).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"event": "ready", "mavlink": "127.0.0.1:1",
                "camera": "127.0.0.1:2", "autopilot": "ardupilot", "scene": "procedural:house:0"})
        );
        let line = r#"{"event":"capture","face_coverage":0.5,"pose":[1,2,3,0.5,-0.25],"seq":7,"t":2.5,"view":3,"voxel_coverage":0.25}"#;
        let e = VehicleEvent::parse(line).unwrap();
        assert_eq!(
            e,
            VehicleEvent::Capture {
                view: 3,
                seq: 7,
                t: 2.5,
                fc_us: 0,
                pose: [1.0, 2.0, 3.0, 0.5, -0.25],
                face_coverage: 0.5,
                voxel_coverage: 0.25,
            }
        );
        let armed = serde_json::to_value(VehicleEvent::Disarmed {
            t: 1.0,
            landed: true,
        })
        .unwrap();
        assert_eq!(
            armed,
            serde_json::json!({"event": "disarmed", "t": 1.0, "landed": true})
        );
        assert_eq!(VehicleEvent::parse("not json"), None);
    }

    #[test]
    fn a_crash_line_is_flat_and_reads_back() {
        let crash = Crash {
            t_s: 12.5,
            position_enu: [1.0, 2.0, 3.0],
            surface_enu: [1.0, 2.5, 3.0],
            clearance_m: 0.5,
            body_radius_m: 0.5,
            speed_m_s: 4.0,
            mode: "Guided".into(),
        };
        let e = VehicleEvent::Crash(crash.clone());
        let v = serde_json::to_value(&e).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"event": "crash", "t_s": 12.5, "position_enu": [1.0, 2.0, 3.0],
                "surface_enu": [1.0, 2.5, 3.0], "clearance_m": 0.5, "body_radius_m": 0.5,
                "speed_m_s": 4.0, "mode": "Guided"})
        );
        assert_eq!(VehicleEvent::parse(&v.to_string()), Some(e));
        let said = crash.to_string();
        assert!(
            said.contains("t = 12.50 s") && said.contains("(1.00, 2.00, 3.00)"),
            "{said}"
        );
    }

    /// The widened `f32` prints as `json!` printed it.
    #[test]
    fn widened_numbers_print_as_before() {
        let x = 0.1f32;
        let typed = serde_json::to_string(&VehicleEvent::Status {
            t: f64::from(x),
            text: String::new(),
        })
        .unwrap();
        let old = serde_json::json!({ "t": x }).to_string();
        assert!(typed.contains(&old[1..old.len() - 1]), "{typed} vs {old}");
    }
}
