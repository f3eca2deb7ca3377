//! The TOML file as written: sections and keys, their defaults, nothing checked yet. A
//! section whose every key has a default takes them from its `Default` (one place per
//! value, in `defaults`).
//! [`Config::try_from`](super::Config) turns a file into the validated configuration.

use std::path::{Path, PathBuf};

use hestia_core::Intrinsics;
use hestia_core::schedule::HStep;
use serde::Deserialize;

use super::ConfigError;
use crate::planners::PlannerName;

/// `[mavlink]`: the link to the flight controller (and, optionally, the ground link).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkFile {
    /// `udpout:HOST:PORT` (send to the flight controller) or `udpin:HOST:PORT` (listen).
    pub endpoint: String,
    /// The ground link's endpoint (mavlink-router's second endpoint for the companion):
    /// ground stations' commands and FTP come here and are never taken as telemetry.
    /// Absent: one link for both (a legacy setup; see docs/ground-station.md).
    #[serde(default)]
    pub ground_endpoint: Option<String>,
    /// Our MAVLink system id (usually the vehicle's).
    #[serde(default = "defaults::system_id")]
    pub system_id: u8,
    /// Our component id: 191 = `MAV_COMP_ID_ONBOARD_COMPUTER`.
    #[serde(default = "defaults::component_id")]
    pub component_id: u8,
    /// The flight controller's system id; 0 = the first autopilot heard.
    #[serde(default)]
    pub target_system: u8,
    /// The flight controller's component id (1 = `MAV_COMP_ID_AUTOPILOT1`).
    #[serde(default = "defaults::target_component")]
    pub target_component: u8,
    /// Position setpoint stream rate, Hz (at least 10).
    #[serde(default = "defaults::setpoint_rate_hz")]
    pub setpoint_rate_hz: f64,
    /// Ask the autopilot to stream the telemetry the mission needs (`SET_MESSAGE_INTERVAL`).
    #[serde(default = "defaults::request_streams")]
    pub request_streams: bool,
    /// MAVLink 2 signing key file (64 hex digits); absent = unsigned link, pinned to the
    /// first autopilot heard. Relative to the config file when relative.
    #[serde(default)]
    pub signing_key_file: Option<PathBuf>,
    /// Our signing link id.
    #[serde(default)]
    pub signing_link_id: u8,
}

/// `[scene]`: the box the grid covers and where it is.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneFile {
    /// Lower corner (ENU metres).
    pub min: [f32; 3],
    /// Upper corner.
    pub max: [f32; 3],
    /// NED position, in the flight controller's local frame, of the scene frame's origin.
    pub origin_ned: [f32; 3],
}

impl Default for SceneFile {
    fn default() -> Self {
        Self {
            min: defaults::scene_min(),
            max: defaults::scene_max(),
            origin_ned: [0.0; 3],
        }
    }
}

/// `[safety]`: where setpoints may go.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyFile {
    /// Lower corner of the safe box (ENU metres); no setpoint ever leaves it.
    pub safe_min: [f32; 3],
    /// Upper corner of the safe box.
    pub safe_max: [f32; 3],
    /// Minimum height (scene z) for planned views.
    #[serde(default = "defaults::floor_margin_m")]
    pub floor_margin_m: f32,
    /// Largest distance between the vehicle and any setpoint sent.
    #[serde(default = "defaults::max_step_m")]
    pub max_step_m: f32,
    /// Takeoff height (scene z).
    #[serde(default = "defaults::takeoff_height_m")]
    pub takeoff_height_m: f32,
    /// The vehicle's body radius (props included), metres: routes keep it, and the
    /// margin, from anything not seen free.
    #[serde(default = "defaults::vehicle_radius_m")]
    pub vehicle_radius_m: f32,
    /// Room kept beyond the body (tracking error, wind, the grid's error), metres.
    #[serde(default = "defaults::clearance_margin_m")]
    pub clearance_margin_m: f32,
}

/// How the vehicle flies between views.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Transit {
    /// Routes through known-free space with clearance.
    #[default]
    Route,
    /// Straight lines, whatever is in the way: a test switch.
    Straight,
}

/// A configured view: where to capture from and what to look at.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ViewFile {
    /// Camera position (ENU metres).
    pub position: [f32; 3],
    /// Look-at point (ENU metres).
    pub look_at: [f32; 3],
}

/// How the mission ends.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Finish {
    /// The companion's own return: the collision-free route back over the takeoff
    /// point, inside the safe box, then `MAV_CMD_NAV_LAND` there. With no route back
    /// (or not there when the return's time runs out), `MAV_CMD_NAV_RETURN_TO_LAUNCH`
    /// from where the vehicle is.
    #[default]
    Home,
    /// The same route back, then the autopilot's `MAV_CMD_NAV_RETURN_TO_LAUNCH`, which
    /// flies its own path at its own height: ArduCopter climbs to `RTL_ALT` (15 m by
    /// default), PX4 to `RTL_RETURN_ALT` (30 m seen), whatever the safe box's top.
    Rtl,
    /// `MAV_CMD_NAV_LAND` where the vehicle is (straight down: over the object, onto it).
    Land,
}

/// `[mission]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionFile {
    /// View budget: captures to take.
    pub views: usize,
    /// Stop early once the grid's own coverage estimate (share of scene voxels observed;
    /// there is no ground truth onboard) reaches this. 1.0 = always fly the whole budget.
    pub target_coverage: f32,
    /// H schedule; empty = the safe box's top for every view.
    pub h_schedule: Vec<HStep>,
    /// Views flown before the planner takes over; empty = one view at the takeoff point
    /// looking at the scene centre, 2 m above the scene floor.
    pub initial_views: Vec<ViewFile>,
    /// `rtl` or `land`.
    pub finish: Finish,
    /// Fuse every n-th pixel in both directions.
    pub fusion_stride: u32,
    /// Seed of the stochastic planners.
    pub seed: u64,
}

impl Default for MissionFile {
    fn default() -> Self {
        Self {
            views: defaults::views(),
            target_coverage: defaults::target_coverage(),
            h_schedule: Vec::new(),
            initial_views: Vec::new(),
            finish: Finish::default(),
            fusion_stride: defaults::fusion_stride(),
            seed: 0,
        }
    }
}

/// Where depth frames come from (the file's `camera.source`).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum CameraKind {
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
pub struct CameraFile {
    /// `sitl`, `replay` or `none`.
    pub source: CameraKind,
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
    /// A camera on a fixed mount: its pitch (degrees, positive down), used when no gimbal
    /// reports its attitude. Absent: the camera is on a gimbal whose reports are required
    /// (a frame is never fused at a pitch nobody measured).
    #[serde(default)]
    pub fixed_pitch_deg: Option<f32>,
    /// `[camera.mount]`: where the camera sits on the body and how it turns with it.
    #[serde(default)]
    pub mount: MountFile,
}

/// `[camera.mount]`, as written (see `crate::mount`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MountFile {
    /// The optical centre from the point the autopilot reports: forward, right, down
    /// (body frame), metres.
    pub offset_m: [f32; 3],
    /// The camera's roll about its optical axis on the body, degrees (`attitude = "body"`).
    pub roll_deg: f32,
    /// The camera's pitch on the body, degrees, positive down (`attitude = "body"`).
    pub pitch_deg: f32,
    /// The camera's yaw from the body's heading, degrees, positive to the right.
    pub yaw_deg: f32,
    /// `"gimbal"` (stabilised: no roll, the gimbal's pitch) or `"body"` (fixed to the
    /// body: its whole attitude).
    pub attitude: crate::mount::MountAttitude,
}

/// `[planner]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerFile {
    /// Which planner flies.
    pub name: PlannerName,
    /// The ONNX model (planner `policy`).
    pub model: Option<PathBuf>,
    /// Longest a plan may take (seconds): the deadline at which the planner's thread is
    /// abandoned and the fallback's plan flies (the loop streams setpoints meanwhile).
    pub time_budget_s: f64,
    /// After every planner failed: hold this long, then plan again.
    pub retry_s: f64,
    /// Consecutive rounds of failed planning before the mission ends.
    pub max_failures: u32,
    /// How the vehicle flies between views: `"route"` (collision-free routes through
    /// known-free space) or `"straight"`, a test switch that flies straight lines through
    /// anything (the simulator's crash tests; never on a vehicle).
    pub transit: Transit,
}

impl Default for PlannerFile {
    fn default() -> Self {
        Self {
            name: defaults::name(),
            model: None,
            time_budget_s: defaults::time_budget_s(),
            retry_s: defaults::retry_s(),
            max_failures: defaults::max_failures(),
            transit: Transit::default(),
        }
    }
}

/// `[timeouts]` (seconds).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimeoutsConfig {
    /// Flight-controller heartbeat silence that stops the mission.
    pub heartbeat_s: f64,
    /// Position older than this: hold.
    pub position_s: f64,
    /// Position stale this long: end the mission (return/land).
    pub stale_abort_s: f64,
    /// Waiting for a `COMMAND_ACK`.
    pub command_ack_s: f64,
    /// Resends of an unacknowledged command before it fails.
    pub command_retries: u32,
    /// Waiting for the first flight-controller heartbeat and position; 0 = forever.
    pub connect_s: f64,
    /// Takeoff to the takeoff height.
    pub takeoff_s: f64,
    /// Flying to a viewpoint; past it the frame is captured from where the vehicle is.
    pub fly_s: f64,
    /// Waiting for one depth frame.
    pub capture_s: f64,
    /// Capture requests per view before the mission ends.
    pub capture_retries: u32,
    /// Return and landing.
    pub landing_s: f64,
}

impl Default for TimeoutsConfig {
    fn default() -> Self {
        Self {
            heartbeat_s: defaults::heartbeat_s(),
            position_s: defaults::position_s(),
            stale_abort_s: defaults::stale_abort_s(),
            command_ack_s: defaults::command_ack_s(),
            command_retries: defaults::command_retries(),
            connect_s: defaults::connect_s(),
            takeoff_s: defaults::takeoff_s(),
            fly_s: defaults::fly_s(),
            capture_s: defaults::capture_s(),
            capture_retries: defaults::capture_retries(),
            landing_s: defaults::landing_s(),
        }
    }
}

/// `[settle]`: when the vehicle counts as at its viewpoint.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SettleConfig {
    /// Position error, metres.
    pub position_m: f32,
    /// Yaw error, degrees.
    pub yaw_deg: f32,
    /// Gimbal pitch error, degrees.
    pub gimbal_pitch_deg: f32,
    /// Speed, metres per second.
    pub speed_m_s: f32,
}

impl Default for SettleConfig {
    fn default() -> Self {
        Self {
            position_m: defaults::position_m(),
            yaw_deg: defaults::yaw_deg(),
            gimbal_pitch_deg: defaults::gimbal_pitch_deg(),
            speed_m_s: defaults::speed_m_s(),
        }
    }
}

/// `[service]`: the long-lived service, its model store and its FTP server.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceFile {
    /// Where the model store lives (`models/` is the FTP root, `active/` the store).
    /// Relative to the config file when relative.
    pub state_directory: PathBuf,
    /// Largest file the FTP server accepts, MiB.
    pub max_upload_mb: u64,
    /// All the files under the FTP root together (those already there counted), MiB.
    pub max_upload_total_mb: u64,
    /// Concurrent FTP sessions.
    pub max_ftp_sessions: usize,
    /// Address-space cap of the model check's child process, MiB.
    pub check_memory_mb: u64,
    /// The model check is killed past this, seconds.
    pub check_timeout_s: f64,
}

impl Default for ServiceFile {
    fn default() -> Self {
        Self {
            state_directory: defaults::state_directory(),
            max_upload_mb: defaults::max_upload_mb(),
            max_upload_total_mb: defaults::max_upload_total_mb(),
            max_ftp_sessions: defaults::max_ftp_sessions(),
            check_memory_mb: defaults::check_memory_mb(),
            check_timeout_s: defaults::check_timeout_s(),
        }
    }
}

/// `[recorder]`: the flight recorder (one MCAP file per mission).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderFile {
    /// Record missions.
    pub enabled: bool,
    /// Where (relative to the config file when relative); default
    /// `<service.state_directory>/recordings`.
    pub directory: Option<PathBuf>,
    /// A file stops growing past this, MiB.
    pub max_mb: u64,
    /// Recording stops when the disk has less free than this, MiB.
    pub min_free_mb: u64,
    /// Write the fused point cloud beside each recording at mission end
    /// (`<recording>.cloud.ply`), built on the recorder's thread.
    pub cloud: bool,
    /// The cloud's voxel, metres.
    pub cloud_voxel_m: f32,
}

impl Default for RecorderFile {
    fn default() -> Self {
        Self {
            enabled: true,
            directory: None,
            max_mb: defaults::max_mb(),
            min_free_mb: defaults::min_free_mb(),
            cloud: false,
            cloud_voxel_m: defaults::cloud_voxel_m(),
        }
    }
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    /// `[mavlink]`.
    pub mavlink: MavlinkFile,
    /// `[scene]`.
    #[serde(default)]
    pub scene: SceneFile,
    /// `[safety]`.
    pub safety: SafetyFile,
    /// `[mission]`.
    #[serde(default)]
    pub mission: MissionFile,
    /// `[camera]`.
    pub camera: CameraFile,
    /// `[planner]`.
    #[serde(default)]
    pub planner: PlannerFile,
    /// `[timeouts]`.
    #[serde(default)]
    pub timeouts: TimeoutsConfig,
    /// `[settle]`.
    #[serde(default)]
    pub settle: SettleConfig,
    /// `[service]`.
    #[serde(default)]
    pub service: ServiceFile,
    /// `[recorder]`.
    #[serde(default)]
    pub recorder: RecorderFile,
}

impl ConfigFile {
    /// Parses TOML text (not yet validated; relative paths stay as written).
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        Ok(toml::from_str(text)?)
    }

    /// Reads and parses a file (not yet validated: overrides may still apply).
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut f = Self::parse(&text)?;
        // A relative model path is relative to the config file, so a deployed config and
        // its model can move together.
        if let (Some(m), Some(dir)) = (&f.planner.model, path.parent())
            && m.is_relative()
        {
            f.planner.model = Some(dir.join(m));
        }
        if let Some(dir) = path.parent() {
            if f.service.state_directory.is_relative() {
                f.service.state_directory = dir.join(&f.service.state_directory);
            }
            if let Some(r) = &f.recorder.directory
                && r.is_relative()
            {
                f.recorder.directory = Some(dir.join(r));
            }
            if let Some(k) = &f.mavlink.signing_key_file
                && k.is_relative()
            {
                f.mavlink.signing_key_file = Some(dir.join(k));
            }
        }
        Ok(f)
    }
}

/// Defaults, one function per key, named after it.
mod defaults;
