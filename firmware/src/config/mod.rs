//! The onboard program's configuration: one TOML file, checked whole at start-up.
//!
//! Parse, don't validate: [`ConfigFile`] is the file as written (unknown keys are refused
//! by serde, `deny_unknown_fields`, the message names the key and its line), and the only
//! way to a [`Config`] is [`Config::try_from`] a file, which checks every range and builds
//! the typed values the program flies with (the endpoint, the scene and safe boxes, the
//! guard's limits, the H schedule, the camera source). An error names the key
//! (`section.key`). Every geometric value is in the scene frame (ENU metres) except
//! `scene.origin_ned`, which places that frame in the flight controller's local NED frame
//! (see `frames.rs`).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use hestia_core::limits::FlightLimits;
use hestia_core::planner::Viewpoint;
use hestia_core::schedule::HSchedule;
use hestia_core::{Intrinsics, SceneBox, Vec3};
use hestia_mavlink::link::Endpoint;
use thiserror::Error;

use crate::planners::PlannerName;
use crate::safety::GuardLimits;

mod file;
mod parse;

pub use file::{
    CameraFile, CameraKind, ConfigFile, Finish, MavlinkFile, MissionFile, MountFile, PlannerFile,
    RecorderFile, SafetyFile, SceneFile, ServiceFile, SettleConfig, TimeoutsConfig, Transit,
    ViewFile,
};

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

impl ConfigError {
    /// The offending key (`section.key`) when a value was refused.
    pub fn key(&self) -> Option<&'static str> {
        match self {
            Self::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

/// `[mavlink]`, checked.
#[derive(Debug, Clone)]
pub struct Mavlink {
    /// Where the link talks.
    pub endpoint: Endpoint,
    /// The endpoint as configured (for logs).
    pub endpoint_text: String,
    /// The ground link's endpoint and its text, when it has its own.
    pub ground: Option<(Endpoint, String)>,
    /// Our system id, 1..=255.
    pub system_id: u8,
    /// Our component id, 1..=255.
    pub component_id: u8,
    /// The flight controller's system id; 0 = the first autopilot heard.
    pub target_system: u8,
    /// The flight controller's component id; 0 = any.
    pub target_component: u8,
    /// Setpoint stream rate, 10..=50 Hz.
    pub setpoint_rate_hz: f64,
    /// Ask the autopilot for the telemetry streams.
    pub request_streams: bool,
    /// The signing key (read and checked at start-up) and our link id; `None`: unsigned.
    pub signing: Option<(hestia_mavlink::signing::SigningKey, u8)>,
}

impl Mavlink {
    /// What the flight controller's link carries: only the flight controller's traffic
    /// when the ground has its own link, else both.
    pub fn flight_controller_via(&self) -> hestia_mavlink::mavparse::Via {
        match self.ground {
            Some(_) => hestia_mavlink::mavparse::Via::FlightController,
            None => hestia_mavlink::mavparse::Via::Shared,
        }
    }
}

/// `[scene]`, checked.
#[derive(Debug, Clone, Copy)]
pub struct Scene {
    /// The box the grid covers (non-empty, finite).
    pub bounds: SceneBox,
    /// The scene frame's origin in the flight controller's local NED frame.
    pub origin_ned: Vec3,
}

/// `[safety]`, checked.
#[derive(Debug, Clone, Copy)]
pub struct Safety {
    /// The safe box and the step limit every setpoint obeys.
    pub limits: GuardLimits,
    /// Minimum height (scene z) for planned views, inside the safe box's height.
    pub floor_margin_m: f32,
    /// Takeoff height (scene z), inside the safe box.
    pub takeoff_height_m: f32,
    /// The vehicle's body radius, metres.
    pub vehicle_radius_m: f32,
    /// Room kept beyond the body, metres.
    pub clearance_margin_m: f32,
    /// Voxels of the planner's grid routes keep clear (the radius and the margin,
    /// rounded up to whole voxels, at least one).
    pub route_inflation: usize,
}

impl Safety {
    /// The safe box.
    pub fn safe_box(&self) -> SceneBox {
        self.limits.safe_box()
    }

    /// The takeoff point above `launch`, inside the safe box.
    pub fn takeoff_point(&self, launch: Vec3) -> Vec3 {
        let p = Vec3::new(launch.x, launch.y, self.takeoff_height_m);
        self.limits.confine(&p).unwrap_or(p)
    }
}

/// `[mission]`, checked.
#[derive(Debug, Clone)]
pub struct MissionSettings {
    /// View budget, 1..=10 000.
    pub views: usize,
    /// Stop once the coverage estimate reaches this (1.0: never early).
    pub target_coverage: f32,
    /// Maximum flyable height per view (the file's schedule, or the safe box's top).
    pub schedule: HSchedule,
    /// Views flown before the planner takes over, positions inside the safe box.
    pub initial_views: Vec<Viewpoint>,
    /// How the mission ends.
    pub finish: Finish,
    /// Fuse every n-th pixel, 1..=64.
    pub fusion_stride: u32,
    /// Seed of the stochastic planners.
    pub seed: u64,
}

/// Where depth frames come from, with what each source needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSource {
    /// The SITL camera of `hestia-vehicle`, over TCP at this address.
    Sitl {
        /// `HOST:PORT`.
        address: SocketAddr,
    },
    /// Recorded frames from a directory.
    Replay {
        /// The directory.
        directory: PathBuf,
    },
    /// No camera: requests are never answered (link and interoperability checks).
    None,
}

/// `[camera]`, checked.
#[derive(Debug, Clone)]
pub struct Camera {
    /// The source.
    pub source: CameraSource,
    /// When set, every frame received is also written here.
    pub record_directory: Option<PathBuf>,
    /// The intrinsics (valid, at most 2048 x 2048).
    pub intrinsics: Intrinsics,
    /// A fixed mount's pitch (radians, positive down; within the camera's pitch range);
    /// `None`: a gimbal, whose reports give the pitch. A body mount's pitch on the body.
    pub fixed_pitch: Option<f32>,
    /// Where the camera sits and how it turns with the body.
    pub mount: crate::mount::Mount,
}

/// `[planner]`, checked.
#[derive(Debug, Clone)]
pub struct PlannerSettings {
    /// Which planner flies.
    pub name: PlannerName,
    /// The ONNX model; always set for `policy`.
    pub model: Option<PathBuf>,
    /// Longest a plan may take, seconds (0.001..=0.8).
    pub time_budget_s: f64,
    /// After every planner failed: hold this long, then plan again.
    pub retry_s: f64,
    /// Consecutive rounds of failed planning before the mission ends.
    pub max_failures: u32,
    /// How the vehicle flies between views.
    pub transit: Transit,
}

/// `[service]`, checked.
#[derive(Debug, Clone)]
pub struct ServiceSettings {
    /// The model store's directory.
    pub state_directory: PathBuf,
    /// Largest FTP upload, bytes.
    pub max_upload_bytes: u64,
    /// All the files under the FTP root together, bytes (at least `max_upload_bytes`).
    pub max_upload_total_bytes: u64,
    /// Concurrent FTP sessions, 1..=16.
    pub max_ftp_sessions: usize,
    /// The model check's limits (its latency budget is the planner's time budget).
    pub check: CheckLimits,
}

/// The limits a model check runs under (`models::check`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckLimits {
    /// Address-space cap of the child, bytes.
    pub memory_bytes: u64,
    /// Wall time before the child is killed.
    pub timeout: Duration,
    /// The slowest inference must be under this (the view's planning budget).
    pub latency_budget: Duration,
}

/// The validated configuration: only [`Config::try_from`] a [`ConfigFile`] makes one.
#[derive(Debug, Clone)]
pub struct Config {
    /// `[mavlink]`.
    pub mavlink: Mavlink,
    /// `[scene]`.
    pub scene: Scene,
    /// `[safety]`.
    pub safety: Safety,
    /// `[mission]`.
    pub mission: MissionSettings,
    /// `[camera]`.
    pub camera: Camera,
    /// `[planner]`.
    pub planner: PlannerSettings,
    /// `[timeouts]`.
    pub timeouts: TimeoutsConfig,
    /// `[settle]`.
    pub settle: SettleConfig,
    /// `[service]`.
    pub service: ServiceSettings,
    /// `[recorder]`: `None` when off.
    pub recorder: Option<crate::recorder::RecorderSettings>,
}

impl Config {
    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::try_from(ConfigFile::read(path)?)
    }

    /// Parses and validates TOML text.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        Self::try_from(ConfigFile::parse(text)?)
    }

    /// Flight limits for view number `views_taken` (the H schedule applied).
    pub fn limits_for(&self, views_taken: usize) -> FlightLimits {
        FlightLimits {
            safe_box: self.safety.safe_box(),
            max_height: self.mission.schedule.max_height(views_taken),
            floor_margin: self.safety.floor_margin_m,
        }
    }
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
        assert!(matches!(c.camera.source, CameraSource::Sitl { .. }));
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
    fn a_camera_mount_is_checked_and_a_body_mount_stands_for_a_fixed_pitch() {
        let c = with("[camera.mount]\nattitude = \"body\"\noffset_m = [0.1, 0.0, 0.05]\npitch_deg = 20.0\nroll_deg = 5.0").unwrap();
        let m = c.camera.mount;
        assert_eq!(m.attitude, crate::mount::MountAttitude::Body);
        assert_eq!(m.offset_frd, Vec3::new(0.1, 0.0, 0.05));
        assert!((m.roll - 5f32.to_radians()).abs() < 1e-6);
        // Nothing to point: the gimbal logic sees a fixed mount at the mount's pitch.
        assert_eq!(c.camera.fixed_pitch, Some(20f32.to_radians()));
        assert_eq!(
            with("").unwrap().camera.mount,
            crate::mount::Mount::default()
        );
        for (bad, key) in [
            (
                "[camera.mount]\noffset_m = [3.0, 0.0, 0.0]",
                "camera.mount.offset_m",
            ),
            (
                "[camera.mount]\nattitude = \"body\"\npitch_deg = 95.0",
                "camera.mount.pitch_deg",
            ),
            ("[camera.mount]\npitch_deg = 10.0", "camera.mount"),
            ("[camera.mount]\nroll_deg = nan", "camera.mount.roll_deg"),
        ] {
            let e = with(bad).unwrap_err();
            assert!(
                matches!(e, ConfigError::Invalid { key: k, .. } if k == key),
                "{bad}: {e}"
            );
        }
        // A body mount's pitch is its own: a fixed pitch beside it is a mistake.
        let both = Config::parse(&format!(
            "{}\nfixed_pitch_deg = 20.0\n[camera.mount]\nattitude = \"body\"",
            MINIMAL.trim_end()
        ));
        assert!(
            matches!(
                both,
                Err(ConfigError::Invalid {
                    key: "camera.fixed_pitch_deg",
                    ..
                })
            ),
            "{both:?}"
        );
        assert!(with("[camera.mount]\nattitude = \"stabilised\"").is_err());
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
        assert_eq!(c.mission.schedule, HSchedule::evaluation(c.mission.views));
        for v in 0..=c.mission.views {
            assert_eq!(
                c.limits_for(v).max_height,
                HSchedule::evaluation(c.mission.views).max_height(v),
                "after {v} views"
            );
        }
    }

    #[test]
    fn the_ftp_quota_defaults_and_holds_one_capped_file() {
        let c = with("").unwrap();
        assert_eq!(c.service.max_upload_total_bytes, 256 << 20);
        let c = with("[service]\nmax_upload_mb = 8\nmax_upload_total_mb = 8").unwrap();
        assert_eq!(c.service.max_upload_total_bytes, 8 << 20);
        match with("[service]\nmax_upload_mb = 64\nmax_upload_total_mb = 32") {
            Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "service.max_upload_total_mb"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_ground_endpoint_separates_the_links() {
        use hestia_mavlink::mavparse::Via;
        let shared = with("").unwrap();
        assert!(shared.mavlink.ground.is_none());
        assert_eq!(shared.mavlink.flight_controller_via(), Via::Shared);
        let with_ground = |line: &str| {
            Config::parse(&MINIMAL.replace(
                "endpoint = \"udpout:127.0.0.1:14550\"",
                &format!("endpoint = \"udpout:127.0.0.1:14550\"\n{line}"),
            ))
        };
        let two = with_ground("ground_endpoint = \"udpin:127.0.0.1:14560\"").unwrap();
        assert_eq!(two.mavlink.flight_controller_via(), Via::FlightController);
        assert_eq!(
            two.mavlink.ground.as_ref().map(|g| g.1.as_str()),
            Some("udpin:127.0.0.1:14560")
        );
        for bad in [
            "ground_endpoint = \"tcp:127.0.0.1:1\"",
            "ground_endpoint = \"udpout:127.0.0.1:14550\"",
        ] {
            match with_ground(bad) {
                Err(ConfigError::Invalid { key, .. }) => {
                    assert_eq!(key, "mavlink.ground_endpoint", "{bad}")
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
    }
}
