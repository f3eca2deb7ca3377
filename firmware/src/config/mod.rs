//! The onboard program's configuration: one TOML file, checked whole at start-up.
//!
//! Unknown keys are refused by serde (`deny_unknown_fields`, the message names the key
//! and its line); out-of-range values are refused by [`Config::validate`], which names
//! the key (`section.key`). Every geometric value is in the scene frame (ENU metres)
//! except `scene.origin_ned`, which places that frame in the flight controller's local
//! NED frame (see `frames.rs`).

use std::path::PathBuf;

use hestia_core::Intrinsics;
use hestia_core::schedule::HStep;
use serde::Deserialize;
use thiserror::Error;

use crate::link::Endpoint;

mod load;

/// Why a configuration was refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not TOML, an unknown key, or a value of the wrong type (the message names it).
    #[error("config: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of range.
    #[error("config key `{key}`: {reason}")]
    Invalid {
        /// `section.key`.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

/// `[mavlink]`: the link to the flight controller.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkConfig {
    /// `udpout:HOST:PORT` (send to the flight controller) or `udpin:HOST:PORT` (listen).
    pub endpoint: String,
    /// Our MAVLink system id (usually the vehicle's).
    #[serde(default = "one")]
    pub system_id: u8,
    /// Our component id: 191 = `MAV_COMP_ID_ONBOARD_COMPUTER`.
    #[serde(default = "onboard_computer")]
    pub component_id: u8,
    /// The flight controller's system id; 0 = the first autopilot heard.
    #[serde(default)]
    pub target_system: u8,
    /// The flight controller's component id (1 = `MAV_COMP_ID_AUTOPILOT1`).
    #[serde(default = "one")]
    pub target_component: u8,
    /// Position setpoint stream rate, Hz (at least 10).
    #[serde(default = "twenty")]
    pub setpoint_rate_hz: f64,
    /// Ask the autopilot to stream the telemetry the mission needs (`SET_MESSAGE_INTERVAL`).
    #[serde(default = "yes")]
    pub request_streams: bool,
}

/// `[scene]`: the box the grid covers and where it is.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Lower corner (ENU metres).
    #[serde(default = "scene_min")]
    pub min: [f32; 3],
    /// Upper corner.
    #[serde(default = "scene_max")]
    pub max: [f32; 3],
    /// NED position, in the flight controller's local frame, of the scene frame's origin.
    #[serde(default)]
    pub origin_ned: [f32; 3],
}

/// `[safety]`: where setpoints may go.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Lower corner of the safe box (ENU metres); no setpoint ever leaves it.
    pub safe_min: [f32; 3],
    /// Upper corner of the safe box.
    pub safe_max: [f32; 3],
    /// Minimum height (scene z) for planned views.
    #[serde(default = "one_f32")]
    pub floor_margin_m: f32,
    /// Largest distance between the vehicle and any setpoint sent.
    #[serde(default = "three")]
    pub max_step_m: f32,
    /// Takeoff height (scene z).
    #[serde(default = "five")]
    pub takeoff_height_m: f32,
}

/// A configured view: where to capture from and what to look at.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ViewConfig {
    /// Camera position (ENU metres).
    pub position: [f32; 3],
    /// Look-at point (ENU metres).
    pub look_at: [f32; 3],
}

/// How the mission ends.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Finish {
    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    #[default]
    Rtl,
    /// `MAV_CMD_NAV_LAND` where the vehicle is.
    Land,
}

/// `[mission]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionConfig {
    /// View budget: captures to take.
    #[serde(default = "thirty")]
    pub views: usize,
    /// Stop early once the grid's own coverage estimate (share of scene voxels observed;
    /// there is no ground truth onboard) reaches this. 1.0 = always fly the whole budget.
    #[serde(default = "one_f32")]
    pub target_coverage: f32,
    /// H schedule; empty = the safe box's top for every view.
    #[serde(default)]
    pub h_schedule: Vec<HStep>,
    /// Views flown before the planner takes over; empty = one view at the takeoff point
    /// looking at the scene centre, 2 m above the scene floor.
    #[serde(default)]
    pub initial_views: Vec<ViewConfig>,
    /// `rtl` or `land`.
    #[serde(default)]
    pub finish: Finish,
    /// Fuse every n-th pixel in both directions.
    #[serde(default = "one_u32")]
    pub fusion_stride: u32,
    /// Seed of the stochastic planners.
    #[serde(default)]
    pub seed: u64,
}

/// Where depth frames come from.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum CameraSource {
    /// The SITL camera of `hestia-vehicle`, over TCP.
    Sitl,
    /// Recorded frames from a directory.
    Replay,
    /// No camera: requests are never answered (link and interoperability checks).
    None,
}

/// `[camera]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// `sitl`, `replay` or `none`.
    pub source: CameraSource,
    /// `HOST:PORT` of the SITL camera (source `sitl`).
    #[serde(default)]
    pub address: Option<String>,
    /// Directory of recorded frames (source `replay`).
    #[serde(default)]
    pub directory: Option<PathBuf>,
    /// When set, every frame received is also written here (for later replays).
    #[serde(default)]
    pub record_directory: Option<PathBuf>,
    /// `[camera.intrinsics]`: every field, or none for the paper's camera.
    #[serde(default)]
    pub intrinsics: Intrinsics,
}

/// Planner names.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PlannerName {
    /// The classical next-best-view planner (also the fallback).
    Frontier,
    /// Rings around the scene.
    Orbit,
    /// Random flyable views.
    Random,
    /// The learned policy (an ONNX model).
    Policy,
    /// A planner that always errors: the fallback path, for tests (`fail`).
    Fail,
}

impl PlannerName {
    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "frontier" => Some(Self::Frontier),
            "orbit" => Some(Self::Orbit),
            "random" => Some(Self::Random),
            "policy" => Some(Self::Policy),
            "fail" => Some(Self::Fail),
            _ => None,
        }
    }

    /// The name as the command line spells it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Frontier => "frontier",
            Self::Orbit => "orbit",
            Self::Random => "random",
            Self::Policy => "policy",
            Self::Fail => "fail",
        }
    }
}

/// `[planner]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Which planner flies.
    #[serde(default = "frontier")]
    pub name: PlannerName,
    /// The ONNX model (planner `policy`).
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Longest a plan may take (seconds); a slower plan is discarded and the fallback
    /// used. Planning runs in the main loop, so this must stay under the autopilot's
    /// setpoint-loss timeout.
    #[serde(default = "half")]
    pub time_budget_s: f64,
    /// After every planner failed: hold this long, then plan again.
    #[serde(default = "one_f64")]
    pub retry_s: f64,
    /// Consecutive rounds of failed planning before the mission ends.
    #[serde(default = "three_u32")]
    pub max_failures: u32,
}

/// `[timeouts]` (seconds).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeoutsConfig {
    /// Flight-controller heartbeat silence that stops the mission.
    #[serde(default = "three_f64")]
    pub heartbeat_s: f64,
    /// Position older than this: hold.
    #[serde(default = "one_f64")]
    pub position_s: f64,
    /// Position stale this long: end the mission (return/land).
    #[serde(default = "thirty_f64")]
    pub stale_abort_s: f64,
    /// Waiting for a `COMMAND_ACK`.
    #[serde(default = "one_f64")]
    pub command_ack_s: f64,
    /// Resends of an unacknowledged command before it fails.
    #[serde(default = "three_u32")]
    pub command_retries: u32,
    /// Waiting for the first flight-controller heartbeat and position; 0 = forever.
    #[serde(default = "thirty_f64")]
    pub connect_s: f64,
    /// Takeoff to the takeoff height.
    #[serde(default = "sixty")]
    pub takeoff_s: f64,
    /// Flying to a viewpoint; past it the frame is captured from where the vehicle is.
    #[serde(default = "sixty")]
    pub fly_s: f64,
    /// Waiting for one depth frame.
    #[serde(default = "five_f64")]
    pub capture_s: f64,
    /// Capture requests per view before the mission ends.
    #[serde(default = "three_u32")]
    pub capture_retries: u32,
    /// Return and landing.
    #[serde(default = "one_twenty")]
    pub landing_s: f64,
}

/// `[settle]`: when the vehicle counts as at its viewpoint.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SettleConfig {
    /// Position error, metres.
    #[serde(default = "point_three")]
    pub position_m: f32,
    /// Yaw error, degrees.
    #[serde(default = "three")]
    pub yaw_deg: f32,
    /// Gimbal pitch error, degrees.
    #[serde(default = "three")]
    pub gimbal_pitch_deg: f32,
    /// Speed, metres per second.
    #[serde(default = "half_f32")]
    pub speed_m_s: f32,
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[mavlink]`.
    pub mavlink: MavlinkConfig,
    /// `[scene]`.
    #[serde(default = "default_scene")]
    pub scene: SceneConfig,
    /// `[safety]`.
    pub safety: SafetyConfig,
    /// `[mission]`.
    #[serde(default = "default_mission")]
    pub mission: MissionConfig,
    /// `[camera]`.
    pub camera: CameraConfig,
    /// `[planner]`.
    #[serde(default = "default_planner")]
    pub planner: PlannerConfig,
    /// `[timeouts]`.
    #[serde(default = "default_timeouts")]
    pub timeouts: TimeoutsConfig,
    /// `[settle]`.
    #[serde(default = "default_settle")]
    pub settle: SettleConfig,
}

fn one() -> u8 {
    1
}
fn onboard_computer() -> u8 {
    191
}
fn twenty() -> f64 {
    20.0
}
fn yes() -> bool {
    true
}
fn scene_min() -> [f32; 3] {
    [-10.0, -10.0, 0.0]
}
fn scene_max() -> [f32; 3] {
    [10.0, 10.0, 20.0]
}
fn one_f32() -> f32 {
    1.0
}
fn three() -> f32 {
    3.0
}
fn five() -> f32 {
    5.0
}
fn thirty() -> usize {
    30
}
fn one_u32() -> u32 {
    1
}
fn three_u32() -> u32 {
    3
}
fn frontier() -> PlannerName {
    PlannerName::Frontier
}
fn half() -> f64 {
    0.5
}
fn half_f32() -> f32 {
    0.5
}
fn one_f64() -> f64 {
    1.0
}
fn three_f64() -> f64 {
    3.0
}
fn five_f64() -> f64 {
    5.0
}
fn thirty_f64() -> f64 {
    30.0
}
fn sixty() -> f64 {
    60.0
}
fn one_twenty() -> f64 {
    120.0
}
fn point_three() -> f32 {
    0.3
}
fn default_scene() -> SceneConfig {
    SceneConfig {
        min: scene_min(),
        max: scene_max(),
        origin_ned: [0.0; 3],
    }
}
fn default_mission() -> MissionConfig {
    toml::from_str("").expect("all mission keys have defaults")
}
fn default_planner() -> PlannerConfig {
    toml::from_str("").expect("all planner keys have defaults")
}
fn default_timeouts() -> TimeoutsConfig {
    toml::from_str("").expect("all timeout keys have defaults")
}
fn default_settle() -> SettleConfig {
    toml::from_str("").expect("all settle keys have defaults")
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use hestia_core::schedule::HSchedule;

    use super::*;

    const MINIMAL: &str = r#"
[mavlink]
endpoint = "udpout:127.0.0.1:14550"
[safety]
safe_min = [-9.0, -9.0, 1.0]
safe_max = [9.0, 9.0, 12.0]
[camera]
source = "none"
"#;

    fn with(extra: &str) -> Result<Config, ConfigError> {
        Config::parse(&format!("{MINIMAL}\n{extra}"))
    }

    #[test]
    fn example_file_loads() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sitl.toml");
        let c = Config::load(&path).unwrap();
        assert_eq!(c.mavlink.component_id, 191);
        assert_eq!(c.camera.source, CameraSource::Sitl);
        // The example flies the shipped model, found relative to the config file.
        assert_eq!(c.planner.name, PlannerName::Policy);
        let model = c.planner.model.unwrap();
        assert_eq!(
            model,
            path.parent()
                .unwrap()
                .join("../../models/hestia-default.onnx")
        );
    }

    #[test]
    fn minimal_file_gets_defaults() {
        let c = with("").unwrap();
        assert_eq!(c.mavlink.component_id, 191);
        assert_eq!(c.mission.views, 30);
        assert_eq!(c.planner.name, PlannerName::Frontier);
        assert_eq!(c.timeouts.heartbeat_s, 3.0);
        assert_eq!(c.settle.position_m, 0.3);
        assert_eq!(c.limits_for(5).max_height, 12.0);
    }

    #[test]
    fn unknown_key_is_named() {
        let e = with("[mission]\nviewz = 3").unwrap_err().to_string();
        assert!(e.contains("viewz"), "{e}");
        let e = Config::parse(&MINIMAL.replace("[camera]", "[camera]\nfoo = 1"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("foo"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        for (extra, key) in [
            ("[mission]\nviews = 0", "mission.views"),
            (
                "[mission]\ntarget_coverage = 1.5",
                "mission.target_coverage",
            ),
            ("[timeouts]\nheartbeat_s = -1.0", "timeouts.heartbeat_s"),
            ("[planner]\ntime_budget_s = 5.0", "planner.time_budget_s"),
            ("[planner]\nname = \"policy\"", "planner.model"),
            ("[settle]\nposition_m = 0.0", "settle.position_m"),
            (
                "[mission]\nh_schedule = [{ from_view = 3, max_height = 5.0 }]",
                "mission.h_schedule",
            ),
            (
                "[mission]\ninitial_views = [{ position = [0.0, 0.0, 30.0], look_at = [0.0, 0.0, 0.0] }]",
                "mission.initial_views.position",
            ),
        ] {
            match with(extra) {
                Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{extra}"),
                other => panic!("{extra}: {other:?}"),
            }
        }
        let bad = MINIMAL.replace("udpout:127.0.0.1:14550", "tcp:nowhere");
        assert!(matches!(
            Config::parse(&bad),
            Err(ConfigError::Invalid {
                key: "mavlink.endpoint",
                ..
            })
        ));
        let bad = MINIMAL.replace("source = \"none\"", "source = \"sitl\"");
        assert!(matches!(
            Config::parse(&bad),
            Err(ConfigError::Invalid {
                key: "camera.address",
                ..
            })
        ));
    }

    #[test]
    fn h_schedule_applies_by_view() {
        let c = with(
            "[mission]\nh_schedule = [{ from_view = 0, max_height = 10.0 }, { from_view = 21, max_height = 5.0 }, { from_view = 26, max_height = 2.0 }]",
        )
        .unwrap();
        assert_eq!(c.limits_for(0).max_height, 10.0);
        assert_eq!(c.limits_for(20).max_height, 10.0);
        assert_eq!(c.limits_for(21).max_height, 5.0);
        assert_eq!(c.limits_for(29).max_height, 2.0);
    }

    #[test]
    fn example_config_flies_the_evaluation_schedule() {
        // The SITL example must give the planner the H the benchmark's protocol gives it.
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sitl.toml");
        let c = Config::load(&path).unwrap();
        assert_eq!(c.h_schedule(), HSchedule::evaluation(c.mission.views));
        for v in 0..=c.mission.views {
            assert_eq!(
                c.limits_for(v).max_height,
                HSchedule::evaluation(c.mission.views).max_height(v),
                "after {v} views"
            );
        }
    }
}
