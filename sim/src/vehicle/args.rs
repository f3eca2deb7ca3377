//! `hestia-vehicle`'s flags, and the boxes they describe.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use hestia_core::camera::Intrinsics;
use hestia_core::mount::{Mount, MountAttitude};
use hestia_core::{SceneBox, Vec3};

use super::autopilot::{AutopilotConfig, Flavour, Profile};
use super::collision::DEFAULT_BODY_RADIUS_M;
use super::dynamics::Limits;
use super::enu_ned::LocalFrame;
use super::faults::CameraFault;
use crate::dataset::SceneArgs;
use crate::profile::CameraProfile;

/// `N` comma-separated finite numbers.
fn parse_floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: {e}"))?;
    match <[f32; N]>::try_from(v) {
        Ok(a) if a.iter().all(|x| x.is_finite()) => Ok(a),
        _ => Err(format!(
            "{s:?}: expected {N} finite numbers separated by commas"
        )),
    }
}

fn parse_vec3(s: &str) -> Result<Vec3, String> {
    parse_floats::<3>(s).map(Vec3::from)
}

fn parse_vec2(s: &str) -> Result<(f32, f32), String> {
    parse_floats::<2>(s).map(|[x, y]| (x, y))
}

/// A body radius: a finite number of metres above zero.
fn parse_radius(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(r) if r.is_finite() && r > 0.0 => Ok(r),
        _ => Err(format!(
            "{s:?}: expected the body radius in metres, a finite number above 0"
        )),
    }
}

/// `hestia-vehicle`: a mock flight controller with a SITL depth camera.
#[derive(Debug, Clone, Parser)]
#[command(name = "hestia-vehicle", version, about)]
pub struct VehicleArgs {
    /// UDP address the MAVLink endpoint listens on (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:14550")]
    pub mavlink: SocketAddr,
    /// UDP address of a second MAVLink port, for ground stations (port 0: any free
    /// port). The vehicle then routes between it and `--mavlink` as an autopilot routes
    /// between its links, so a ground station reaches the companion through it.
    #[arg(long)]
    pub gcs: Option<SocketAddr>,
    /// TCP address of the SITL camera (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:5770")]
    pub camera: SocketAddr,
    /// Which autopilot to imitate: ardupilot or px4.
    #[arg(long, value_enum, default_value_t = Flavour::ArduPilot)]
    pub autopilot: Flavour,
    /// Behaviours of a particular autopilot build to reproduce (`default`: none).
    #[arg(long, value_enum, default_value_t = Profile::Default)]
    pub profile: Profile,
    /// The camera on a fixed mount at this pitch (degrees, positive down) instead of a
    /// gimbal: pitch commands do nothing, and no GIMBAL_DEVICE_ATTITUDE_STATUS is sent.
    /// The fixed mount takes the body's whole attitude: it leans with every speed change.
    #[arg(long)]
    pub fixed_mount_pitch_deg: Option<f32>,
    /// The fixed camera's roll on the body (degrees, with `--fixed-mount-pitch-deg`).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub fixed_mount_roll_deg: f32,
    /// The camera's optical centre from the body's reported point: forward, right, down
    /// (metres); the firmware's `[camera.mount] offset_m` belongs here.
    #[arg(long, value_parser = parse_vec3, default_value = "0,0,0", allow_hyphen_values = true)]
    pub camera_offset: Vec3,
    /// MAVLink system id.
    #[arg(long, default_value_t = 1)]
    pub system_id: u8,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Physics steps per simulated second.
    #[arg(long, default_value_t = 200.0)]
    pub physics_hz: f64,
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Placement of the object's base centre, TX,TY (ENU metres).
    #[arg(long, value_parser = parse_vec2, default_value = "0,0")]
    pub place: (f32, f32),
    /// Scene box minimum (ENU).
    #[arg(long, value_parser = parse_vec3, default_value = "-10,-10,0")]
    pub scene_min: Vec3,
    /// Scene box maximum (ENU).
    #[arg(long, value_parser = parse_vec3, default_value = "10,10,20")]
    pub scene_max: Vec3,
    /// The scene origin in local NED: the firmware config's `scene.origin_ned`.
    #[arg(long, value_parser = parse_vec3, default_value = "0,0,0")]
    pub origin_ned: Vec3,
    /// Where the vehicle boots, X,Y in scene ENU (on the ground).
    #[arg(long, value_parser = parse_vec2, default_value = "0,-9")]
    pub home: (f32, f32),
    /// Safe box minimum (ENU): every position target outside it is a violation.
    #[arg(long, value_parser = parse_vec3, default_value = "-9.5,-9.5,1")]
    pub safe_min: Vec3,
    /// Safe box maximum (ENU).
    #[arg(long, value_parser = parse_vec3, default_value = "9.5,9.5,12")]
    pub safe_max: Vec3,
    /// Geofence: the scene box grown by this much sideways (m); above the scene top or
    /// outside it the vehicle returns to launch.
    #[arg(long, default_value_t = 2.0)]
    pub fence_margin: f32,
    /// Horizontal speed limit (m/s).
    #[arg(long, default_value_t = 5.0)]
    pub max_speed: f32,
    /// Radius of the vehicle's body (m), a sphere about its position: a step whose path
    /// brings it within this of the scene's mesh is a crash (the ground is not). In SITL
    /// the firmware's `safety.vehicle_radius_m` belongs here.
    #[arg(long, value_parser = parse_radius, default_value_t = DEFAULT_BODY_RADIUS_M)]
    pub body_radius: f32,
    /// Gimbal pitch rate (deg/s).
    #[arg(long, default_value_t = 90.0)]
    pub gimbal_rate_deg: f32,
    /// The camera: `paper` (the paper's ideal one, at `--width` x `--height`), or a stereo
    /// camera's resolution, field of view, range and depth errors (`d435`, `d455`,
    /// `oak-d`). The companion's `[camera.intrinsics]` must be the same camera's; the
    /// coverage this simulator reports is scored on the exact frame.
    #[arg(long, default_value_t = CameraProfile::Paper)]
    pub camera_profile: CameraProfile,
    /// Camera width (the paper's 82 degree camera scaled; `--camera paper` only).
    #[arg(long)]
    pub width: Option<u32>,
    /// Camera height (`--camera paper` only).
    #[arg(long)]
    pub height: Option<u32>,
    /// Corrupt every Nth frame sent (payload CRC fails); 0: never.
    #[arg(long, default_value_t = 0)]
    pub corrupt_every: u64,
    /// Stop position, attitude and gimbal telemetry once this many views were captured.
    #[arg(long)]
    pub telemetry_dropout_at_view: Option<u32>,
    /// How long the telemetry dropout lasts (simulated seconds).
    #[arg(long, default_value_t = 5.0)]
    pub telemetry_dropout_s: f64,
    /// Reboot the flight controller, as a companion sees one (its clock restarts from
    /// zero), once this many views were captured.
    #[arg(long)]
    pub reboot_at_view: Option<u32>,
    /// Make the camera fail from this view on (see `faults`).
    #[arg(long, value_enum)]
    pub camera_fault: Option<CameraFault>,
    /// The view after which the camera fault begins.
    #[arg(long, default_value_t = 2)]
    pub camera_fault_at_view: u32,
    /// How long a camera blackout lasts (simulated seconds).
    #[arg(long, default_value_t = 40.0)]
    pub camera_fault_s: f64,
    /// The flight controller's boot clock this far ahead (s): telemetry's `time_boot_ms`,
    /// TIMESYNC's answers and the SITL camera's vehicle-clock stamps all read it.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub clock_offset_s: f64,
    /// The flight controller's boot clock running this much fast (parts per million;
    /// negative: slow), against simulated time.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub clock_drift_ppm: f64,
    /// The clock the SITL camera stamps its frames in: `vehicle` (the flight
    /// controller's boot clock, as a camera inside it would) or `monotonic` (this
    /// machine's CLOCK_MONOTONIC, as a camera bridge on the companion does; the firmware
    /// maps it by TIMESYNC).
    #[arg(long, value_enum, default_value_t = CameraClock::Vehicle)]
    pub camera_clock: CameraClock,
    /// Write the final JSON report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Exit when standard input closes (a supervisor's lifeline).
    #[arg(long)]
    pub stdin_lifeline: bool,
    /// Exit after this many simulated seconds.
    #[arg(long, default_value_t = 3600.0)]
    pub max_time: f64,
}

/// Which clock the SITL camera stamps frames in (`--camera-clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraClock {
    /// The flight controller's boot clock.
    Vehicle,
    /// The machine's CLOCK_MONOTONIC (the companion's, in SITL on one machine).
    Monotonic,
}

impl VehicleArgs {
    /// The camera's intrinsics the flags describe.
    pub(crate) fn intrinsics(&self) -> Result<Intrinsics> {
        let k = match self.camera_profile {
            CameraProfile::Paper => {
                Intrinsics::default().scaled(self.width.unwrap_or(300), self.height.unwrap_or(300))
            }
            _ if self.width.is_some() || self.height.is_some() => anyhow::bail!(
                "--width and --height scale the paper's camera; --camera-profile {} has its own",
                self.camera_profile
            ),
            p => p.intrinsics(),
        };
        k.validate().map_err(|e| anyhow::anyhow!("camera: {e}"))?;
        Ok(k)
    }

    /// The camera's mount the flags describe: a gimbal (its pitch commanded and
    /// reported), or with `--fixed-mount-pitch-deg` fixed to the body.
    pub(crate) fn mount(&self) -> Mount {
        match self.fixed_mount_pitch_deg {
            Some(pitch) => Mount {
                offset_frd: self.camera_offset,
                roll: self.fixed_mount_roll_deg.to_radians(),
                pitch: pitch.to_radians(),
                yaw: 0.0,
                attitude: MountAttitude::Body,
            },
            None => Mount {
                offset_frd: self.camera_offset,
                ..Mount::default()
            },
        }
    }
}

/// The scene box, the safe box and the geofence the flags describe.
pub(crate) struct Boxes {
    pub(crate) scene: SceneBox,
    pub(crate) safe: SceneBox,
    pub(crate) fence: SceneBox,
}

impl Boxes {
    pub(crate) fn new(a: &VehicleArgs) -> Result<Self> {
        let scene = SceneBox::new(a.scene_min, a.scene_max)
            .map_err(|e| anyhow::anyhow!("scene box: {e:?}"))?;
        let safe = SceneBox::new(a.safe_min, a.safe_max)
            .map_err(|e| anyhow::anyhow!("safe box: {e:?}"))?;
        let m = a.fence_margin.max(0.0);
        let fence = SceneBox::new(
            scene.min - Vec3::new(m, m, 1.0),
            Vec3::new(scene.max.x + m, scene.max.y + m, scene.max.z),
        )
        .map_err(|e| anyhow::anyhow!("fence: {e:?}"))?;
        Ok(Self { scene, safe, fence })
    }

    pub(crate) fn autopilot(self, a: &VehicleArgs) -> AutopilotConfig {
        AutopilotConfig {
            flavour: a.autopilot,
            frame: LocalFrame {
                origin_ned: a.origin_ned,
            },
            home_enu: Vec3::new(a.home.0, a.home.1, self.scene.min.z),
            limits: Limits {
                speed_h: a.max_speed,
                ..Limits::default()
            },
            gimbal_rate: a.gimbal_rate_deg.to_radians(),
            safe_box: self.safe,
            fence: self.fence,
            rtl_height: a.profile.rtl_height(),
            land_speed: 1.0,
            profile: a.profile,
            fixed_mount: a.fixed_mount_pitch_deg.map(f32::to_radians),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_flags_default_to_a_true_clock_and_take_negative_values() {
        let a = VehicleArgs::try_parse_from(["hestia-vehicle"]).unwrap();
        assert_eq!((a.clock_offset_s, a.clock_drift_ppm), (0.0, 0.0));
        assert_eq!(a.camera_clock, CameraClock::Vehicle);
        let a = VehicleArgs::try_parse_from([
            "hestia-vehicle",
            "--clock-offset-s",
            "-37",
            "--clock-drift-ppm",
            "50",
            "--camera-clock",
            "monotonic",
        ])
        .unwrap();
        assert_eq!((a.clock_offset_s, a.clock_drift_ppm), (-37.0, 50.0));
        assert_eq!(a.camera_clock, CameraClock::Monotonic);
    }

    #[test]
    fn the_body_radius_defaults_and_refuses_what_is_no_radius() {
        let a = VehicleArgs::try_parse_from(["hestia-vehicle"]).unwrap();
        assert_eq!(a.body_radius, DEFAULT_BODY_RADIUS_M);
        let a = VehicleArgs::try_parse_from(["hestia-vehicle", "--body-radius=0.5"]).unwrap();
        assert_eq!(a.body_radius, 0.5);
        for bad in ["0", "-0.2", "nan", "inf", "x"] {
            let flag = format!("--body-radius={bad}");
            let e = VehicleArgs::try_parse_from(["hestia-vehicle", flag.as_str()])
                .unwrap_err()
                .to_string();
            assert!(e.contains("body radius"), "{bad}: {e}");
        }
    }
}
