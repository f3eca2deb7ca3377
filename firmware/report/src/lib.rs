//! The firmware's machine-readable summary, `HESTIA_RESULT {json}` on stdout: a contract
//! with `hestia sitl`, the end-to-end tests and anyone scripting the companion, so it
//! serialises *and* deserialises. Its keys are listed in `firmware/README.md` (a test,
//! `firmware/tests/report_fields.rs`, checks the list against this type).
//!
//! Its own crate (std, serde and serde_json only), so a reader of the line (the simulator's SITL
//! launcher) does not link the onboard program; the firmware re-exports it as
//! `hestia_firmware::report`, and each count type as well where the firmware counts it
//! ([`GuardStats`] in `safety`, [`MalformedCounts`] in `mavparse`, [`SigningCounts`] in
//! `signing`, [`IgnoredTelemetry`] in `telemetry`).
//!
//! A start-up error prints only `ok` and `reason`; read as a [`Report`], the other
//! fields take their defaults.

mod counts;

use serde::{Deserialize, Serialize};

pub use counts::{GuardStats, IgnoredTelemetry, MalformedCounts, SigningCounts};

/// Which autopilot flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// ArduPilot (ArduCopter).
    Ardupilot,
    /// PX4.
    Px4,
}

/// What starts the result line on stdout: `HESTIA_RESULT {json}`.
pub const RESULT_PREFIX: &str = "HESTIA_RESULT ";

/// The machine-readable summary (`HESTIA_RESULT {json}`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Report {
    /// Mission completed and the vehicle landed.
    pub ok: bool,
    /// Why the mission ended.
    pub reason: String,
    /// The autopilot recognised.
    pub autopilot: Option<Autopilot>,
    /// The planner that flew (after any start-up fallback).
    pub planner: String,
    /// Views captured and fused.
    pub views_taken: usize,
    /// The view budget.
    pub view_budget: usize,
    /// Times a plan fell back (planner error or over budget).
    pub fallbacks: u64,
    /// Views a stalled scan handed from the learned planner to `frontier` (not failures).
    pub stall_views: u64,
    /// Views on which the planner's repeated-view guard refused its first choice.
    pub guarded: u64,
    /// Rounds in which every planner failed and the vehicle held.
    pub holds: u64,
    /// Onboard coverage estimate: share of the grid's voxels observed.
    pub coverage_estimate: f32,
    /// Captures taken before the vehicle settled (fly timeout).
    pub unsettled_captures: u64,
    /// Malformed MAVLink input by kind (filled in by the program around the mission).
    pub malformed_mavlink: MalformedCounts,
    /// Flight-recorder records dropped because its writer fell behind.
    pub recorder_dropped: u64,
    /// Frames a keyed link refused (unsigned commands, MAVLink 1, bad signatures, replays).
    pub signing_refused: SigningCounts,
    /// Telemetry not believed: off the ground link, or from another sender than the
    /// pinned autopilot (spoofing, or a second vehicle on the network).
    #[serde(default)]
    pub telemetry_ignored: IgnoredTelemetry,
    /// Corrupt camera data and camera connection faults.
    pub malformed_camera: u64,
    /// Most bytes the camera's receive buffer ever held (filled in by the program).
    #[serde(default)]
    pub camera_buffer_peak: u64,
    /// Longest the loop was held by one input (ms): the setpoint stream waits that long
    /// (filled in by the program).
    #[serde(default)]
    pub longest_stall_ms: f64,
    /// Frames whose timestamp fell outside the pose history.
    pub unposed_frames: u64,
    /// Frames the fusion refused (size mismatch).
    pub refused_frames: u64,
    /// Frames answering an older request.
    pub stale_frames: u64,
    /// Length of the collision-free routes planned to the views, metres.
    #[serde(default)]
    pub route_m: f64,
    /// Routes planned again because the vehicle had left its route.
    #[serde(default)]
    pub route_replans: u64,
    /// Views no route reached (skipped, or planned again).
    #[serde(default)]
    pub unreachable_views: u64,
    /// Captures turned in place from where the vehicle was, because no planner gave a
    /// view (the neighbourhood was unseen: nothing was reachable).
    #[serde(default)]
    pub look_arounds: u64,
    /// Views flown toward a configured view no route reached yet
    /// (`hestia_core::planner::approach`), in place of a planned view.
    #[serde(default)]
    pub approaches: u64,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// The longest time between two setpoints sent (ms, the companion's clock): the
    /// stream as the companion kept it, before the network and the vehicle.
    #[serde(default)]
    pub longest_setpoint_interval_ms: f64,
    /// What the guard changed.
    pub guard: GuardStats,
    /// Commands that failed after their retries.
    pub commands_failed: u64,
    /// Command resends.
    pub command_resends: u64,
    /// Landing confirmed.
    pub landed: bool,
    /// Mission time, seconds.
    pub duration_s: f64,
}

impl Report {
    /// The result line (without the newline).
    pub fn to_line(&self) -> serde_json::Result<String> {
        Ok(format!("{RESULT_PREFIX}{}", serde_json::to_string(self)?))
    }
}

/// The report of one `HESTIA_RESULT {json}` line; `None` for any other line.
pub fn parse_result_line(line: &str) -> Option<Report> {
    serde_json::from_str(line.strip_prefix(RESULT_PREFIX)?).ok()
}

/// The report of the last `HESTIA_RESULT` line of the program's output (or a log that
/// holds it); `None` when there is none or it does not parse.
pub fn last_result(output: &str) -> Option<Report> {
    output
        .lines()
        .rev()
        .find(|l| l.starts_with(RESULT_PREFIX))
        .and_then(parse_result_line)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_line_reads_back() {
        let r = Report {
            ok: true,
            reason: "done".into(),
            autopilot: Some(Autopilot::Px4),
            planner: "frontier".into(),
            views_taken: 3,
            fallbacks: 1,
            coverage_estimate: 0.5,
            ..Report::default()
        };
        let line = r.to_line().unwrap();
        assert!(line.starts_with("HESTIA_RESULT {"), "{line}");
        assert_eq!(parse_result_line(&line), Some(r.clone()));
        let log = format!("[INFO] start\n{line}\nHESTIA_RESULTS no\n[INFO] bye\n");
        assert_eq!(last_result(&log), Some(r));
        assert_eq!(parse_result_line("[INFO] HESTIA_RESULT {}"), None);
    }

    #[test]
    fn a_start_up_error_reads_as_a_failed_report() {
        let r = parse_result_line(r#"HESTIA_RESULT {"ok":false,"reason":"no config"}"#).unwrap();
        assert!(!r.ok);
        assert_eq!(r.reason, "no config");
        assert_eq!(r.views_taken, 0);
    }
}
