//! From the file to the validated configuration: every range checked, every typed value
//! built once, the error naming the key.

use hestia_core::planner::Viewpoint;
use hestia_core::schedule::HSchedule;
use hestia_core::{SceneBox, Vec3};

use super::file::{
    CameraFile, CameraKind, MavlinkFile, MissionFile, MountFile, PlannerFile, SafetyFile,
};
use super::*;
use crate::mount::{Mount, MountAttitude};
use crate::safety::GuardLimits;

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

fn finite3(key: &'static str, a: [f32; 3]) -> Result<Vec3, ConfigError> {
    if a.iter().all(|v| v.is_finite()) {
        Ok(Vec3::new(a[0], a[1], a[2]))
    } else {
        Err(invalid(key, "values must be finite"))
    }
}

fn in_range<T: PartialOrd + Copy + std::fmt::Display>(
    key: &'static str,
    v: T,
    lo: T,
    hi: T,
) -> Result<(), ConfigError> {
    // `!(a <= b)` also refuses NaN.
    if !(v >= lo && v <= hi) {
        return Err(invalid(key, format!("{v} is outside [{lo}, {hi}]")));
    }
    Ok(())
}

impl TryFrom<ConfigFile> for Config {
    type Error = ConfigError;

    fn try_from(f: ConfigFile) -> Result<Self, ConfigError> {
        let mavlink = mavlink(f.mavlink)?;
        let scene = scene(&f.scene)?;
        let safety = safety(&f.safety, &scene.bounds)?;
        let mission = mission(f.mission, &safety)?;
        let camera = camera(f.camera)?;
        let planner = planner(f.planner)?;
        let service = service(f.service, planner.time_budget_s)?;
        let recorder = recorder(f.recorder, &service.state_directory, &camera, &scene)?;
        timeouts(&f.timeouts)?;
        settle(&f.settle)?;
        Ok(Self {
            mavlink,
            scene,
            safety,
            mission,
            camera,
            planner,
            timeouts: f.timeouts,
            settle: f.settle,
            service,
            recorder,
        })
    }
}

fn recorder(
    r: RecorderFile,
    state: &Path,
    camera: &Camera,
    scene: &Scene,
) -> Result<Option<crate::recorder::RecorderSettings>, ConfigError> {
    in_range("recorder.max_mb", r.max_mb, 1, 1 << 20)?;
    in_range("recorder.min_free_mb", r.min_free_mb, 0, 1 << 20)?;
    in_range("recorder.cloud_voxel_m", r.cloud_voxel_m, 0.001, 1.0)?;
    Ok(r.enabled.then(|| crate::recorder::RecorderSettings {
        directory: r.directory.unwrap_or_else(|| state.join("recordings")),
        max_bytes: r.max_mb << 20,
        min_free_bytes: r.min_free_mb << 20,
        cloud: r.cloud.then(|| {
            crate::recorder::cloud::CloudSettings::new(
                r.cloud_voxel_m,
                camera.intrinsics,
                scene.bounds,
            )
        }),
    }))
}

fn service(s: ServiceFile, time_budget_s: f64) -> Result<ServiceSettings, ConfigError> {
    in_range("service.max_upload_mb", s.max_upload_mb, 1, 1024)?;
    in_range(
        "service.max_upload_total_mb",
        s.max_upload_total_mb,
        s.max_upload_mb,
        1 << 20,
    )?;
    in_range("service.max_ftp_sessions", s.max_ftp_sessions, 1, 16)?;
    in_range("service.check_memory_mb", s.check_memory_mb, 64, 65536)?;
    in_range("service.check_timeout_s", s.check_timeout_s, 1.0, 600.0)?;
    Ok(ServiceSettings {
        state_directory: s.state_directory,
        max_upload_bytes: s.max_upload_mb << 20,
        max_upload_total_bytes: s.max_upload_total_mb << 20,
        max_ftp_sessions: s.max_ftp_sessions,
        check: super::CheckLimits {
            memory_bytes: s.check_memory_mb << 20,
            timeout: std::time::Duration::from_secs_f64(s.check_timeout_s),
            latency_budget: std::time::Duration::from_secs_f64(time_budget_s),
        },
    })
}

fn mavlink(m: MavlinkFile) -> Result<Mavlink, ConfigError> {
    let endpoint =
        Endpoint::parse(&m.endpoint).map_err(|e| invalid("mavlink.endpoint", e.to_string()))?;
    let ground = match &m.ground_endpoint {
        Some(text) => {
            let e = Endpoint::parse(text)
                .map_err(|e| invalid("mavlink.ground_endpoint", e.to_string()))?;
            if e == endpoint {
                return Err(invalid(
                    "mavlink.ground_endpoint",
                    "must differ from mavlink.endpoint (leave it out for one shared link)",
                ));
            }
            Some((e, text.clone()))
        }
        None => None,
    };
    if m.system_id == 0 {
        return Err(invalid("mavlink.system_id", "must be 1..=255"));
    }
    if m.component_id == 0 {
        return Err(invalid("mavlink.component_id", "must be 1..=255"));
    }
    in_range("mavlink.setpoint_rate_hz", m.setpoint_rate_hz, 10.0, 50.0)?;
    let signing = match &m.signing_key_file {
        Some(path) => {
            let key = hestia_mavlink::signing::SigningKey::load(path)
                .map_err(|e| invalid("mavlink.signing_key_file", e.to_string()))?;
            Some((key, m.signing_link_id))
        }
        None => None,
    };
    Ok(Mavlink {
        endpoint,
        endpoint_text: m.endpoint,
        ground,
        system_id: m.system_id,
        component_id: m.component_id,
        target_system: m.target_system,
        target_component: m.target_component,
        setpoint_rate_hz: m.setpoint_rate_hz,
        request_streams: m.request_streams,
        signing,
    })
}

fn scene(s: &SceneFile) -> Result<Scene, ConfigError> {
    let min = finite3("scene.min", s.min)?;
    let max = finite3("scene.max", s.max)?;
    let origin_ned = finite3("scene.origin_ned", s.origin_ned)?;
    let bounds = SceneBox::new(min, max).map_err(|e| invalid("scene.max", e.to_string()))?;
    Ok(Scene { bounds, origin_ned })
}

fn safety(s: &SafetyFile, scene: &SceneBox) -> Result<Safety, ConfigError> {
    let bmin = finite3("safety.safe_min", s.safe_min)?;
    let bmax = finite3("safety.safe_max", s.safe_max)?;
    let safe = SceneBox::new(bmin, bmax).map_err(|e| invalid("safety.safe_max", e.to_string()))?;
    if scene.intersect(&safe).is_none() {
        return Err(invalid(
            "safety.safe_min",
            "the safe box does not overlap the scene box",
        ));
    }
    in_range("safety.floor_margin_m", s.floor_margin_m, 0.0, bmax.z)?;
    in_range("safety.max_step_m", s.max_step_m, 0.1, 100.0)?;
    in_range(
        "safety.takeoff_height_m",
        s.takeoff_height_m,
        bmin.z.max(0.5),
        bmax.z,
    )?;
    let limits = GuardLimits::new(safe, s.max_step_m)
        .map_err(|e| invalid("safety.max_step_m", e.to_string()))?;
    in_range("safety.vehicle_radius_m", s.vehicle_radius_m, 0.05, 5.0)?;
    in_range("safety.clearance_margin_m", s.clearance_margin_m, 0.0, 5.0)?;
    let route_inflation = hestia_core::route::inflation_voxels(
        s.vehicle_radius_m + s.clearance_margin_m,
        &scene.voxel_size::<{ crate::planners::G }>(),
    )
    .map_err(|e| invalid("safety.clearance_margin_m", e.to_string()))?;
    Ok(Safety {
        limits,
        floor_margin_m: s.floor_margin_m,
        takeoff_height_m: s.takeoff_height_m,
        vehicle_radius_m: s.vehicle_radius_m,
        clearance_margin_m: s.clearance_margin_m,
        route_inflation,
    })
}

fn mission(m: MissionFile, safety: &Safety) -> Result<MissionSettings, ConfigError> {
    in_range("mission.views", m.views, 1, 10_000)?;
    in_range("mission.target_coverage", m.target_coverage, 0.01, 1.0)?;
    in_range("mission.fusion_stride", m.fusion_stride, 1, 64)?;
    let safe = safety.safe_box();
    let schedule = if m.h_schedule.is_empty() {
        HSchedule::constant(safe.max.z)
    } else {
        HSchedule::new(&m.h_schedule).map_err(|e| invalid("mission.h_schedule", e.to_string()))?
    };
    for step in &m.h_schedule {
        in_range(
            "mission.h_schedule.max_height",
            step.max_height,
            safety.floor_margin_m,
            safe.max.z,
        )?;
    }
    let mut initial_views = Vec::with_capacity(m.initial_views.len());
    for v in &m.initial_views {
        let position = finite3("mission.initial_views.position", v.position)?;
        let look_at = finite3("mission.initial_views.look_at", v.look_at)?;
        if !safe.contains(&position) {
            return Err(invalid(
                "mission.initial_views.position",
                "outside the safe box",
            ));
        }
        initial_views.push(Viewpoint { position, look_at });
    }
    Ok(MissionSettings {
        views: m.views,
        target_coverage: m.target_coverage,
        schedule,
        initial_views,
        finish: m.finish,
        fusion_stride: m.fusion_stride,
        seed: m.seed,
    })
}

fn camera(c: CameraFile) -> Result<Camera, ConfigError> {
    let source = match c.source {
        CameraKind::Sitl => {
            let a = c
                .address
                .as_deref()
                .ok_or_else(|| invalid("camera.address", "required for source = \"sitl\""))?;
            let address = a
                .parse::<std::net::SocketAddr>()
                .map_err(|e| invalid("camera.address", format!("{a:?}: {e}")))?;
            CameraSource::Sitl { address }
        }
        CameraKind::Replay => CameraSource::Replay {
            directory: c
                .directory
                .ok_or_else(|| invalid("camera.directory", "required for source = \"replay\""))?,
        },
        CameraKind::None => CameraSource::None,
    };
    c.intrinsics
        .validate()
        .map_err(|e| invalid("camera.intrinsics", e.to_string()))?;
    in_range("camera.intrinsics.width", c.intrinsics.width, 1, 2048)?;
    in_range("camera.intrinsics.height", c.intrinsics.height, 1, 2048)?;
    if let Some(p) = c.fixed_pitch_deg {
        in_range("camera.fixed_pitch_deg", p, -60.0, 90.0)?;
    }
    let mount = mount(&c.mount)?;
    let fixed_pitch = match mount.attitude {
        MountAttitude::Gimbal => c.fixed_pitch_deg.map(f32::to_radians),
        MountAttitude::Body if c.fixed_pitch_deg.is_some() => {
            return Err(invalid(
                "camera.fixed_pitch_deg",
                "not with camera.mount.attitude = \"body\": the mount's pitch_deg is the camera's pitch on the body",
            ));
        }
        // Nothing to point and no gimbal to hear: the mount's pitch stands for both.
        MountAttitude::Body => Some(mount.pitch),
    };
    Ok(Camera {
        source,
        record_directory: c.record_directory,
        intrinsics: c.intrinsics,
        fixed_pitch,
        mount,
    })
}

/// `[camera.mount]`: a lever arm of at most 2 m on each axis, angles in range; a gimbal's
/// mount has no roll or pitch of its own (the gimbal stabilises roll and reports pitch).
fn mount(m: &MountFile) -> Result<Mount, ConfigError> {
    for v in m.offset_m {
        in_range("camera.mount.offset_m", v, -2.0, 2.0)?;
    }
    in_range("camera.mount.roll_deg", m.roll_deg, -180.0, 180.0)?;
    in_range("camera.mount.pitch_deg", m.pitch_deg, -60.0, 90.0)?;
    in_range("camera.mount.yaw_deg", m.yaw_deg, -180.0, 180.0)?;
    if m.attitude == MountAttitude::Gimbal && (m.roll_deg != 0.0 || m.pitch_deg != 0.0) {
        return Err(invalid(
            "camera.mount",
            "roll_deg and pitch_deg are for attitude = \"body\": a gimbal stabilises roll and reports its pitch (camera.fixed_pitch_deg where it reports none)",
        ));
    }
    Ok(Mount {
        offset_frd: Vec3::from(m.offset_m),
        roll: m.roll_deg.to_radians(),
        pitch: m.pitch_deg.to_radians(),
        yaw: m.yaw_deg.to_radians(),
        attitude: m.attitude,
    })
}

fn planner(p: PlannerFile) -> Result<PlannerSettings, ConfigError> {
    if p.name == PlannerName::Policy && p.model.is_none() {
        return Err(invalid("planner.model", "required for name = \"policy\""));
    }
    in_range("planner.time_budget_s", p.time_budget_s, 0.001, 0.8)?;
    in_range("planner.retry_s", p.retry_s, 0.0, 60.0)?;
    in_range("planner.max_failures", p.max_failures, 1, 1000)?;
    if p.transit == Transit::Straight {
        log::warn!(
            "planner.transit = \"straight\": the vehicle flies straight lines between views, through anything in the way (a test switch, never for a vehicle)"
        );
    }
    Ok(PlannerSettings {
        name: p.name,
        model: p.model,
        time_budget_s: p.time_budget_s,
        retry_s: p.retry_s,
        max_failures: p.max_failures,
        transit: p.transit,
    })
}

fn timeouts(t: &TimeoutsConfig) -> Result<(), ConfigError> {
    in_range("timeouts.heartbeat_s", t.heartbeat_s, 0.5, 60.0)?;
    in_range("timeouts.position_s", t.position_s, 0.1, 10.0)?;
    in_range(
        "timeouts.stale_abort_s",
        t.stale_abort_s,
        t.position_s,
        600.0,
    )?;
    in_range("timeouts.command_ack_s", t.command_ack_s, 0.05, 30.0)?;
    in_range("timeouts.command_retries", t.command_retries, 0, 20)?;
    in_range("timeouts.connect_s", t.connect_s, 0.0, 3600.0)?;
    in_range("timeouts.takeoff_s", t.takeoff_s, 1.0, 3600.0)?;
    in_range("timeouts.fly_s", t.fly_s, 1.0, 3600.0)?;
    in_range("timeouts.capture_s", t.capture_s, 0.05, 600.0)?;
    in_range("timeouts.capture_retries", t.capture_retries, 0, 100)?;
    in_range("timeouts.landing_s", t.landing_s, 1.0, 3600.0)
}

fn settle(s: &SettleConfig) -> Result<(), ConfigError> {
    in_range("settle.position_m", s.position_m, 0.01, 10.0)?;
    in_range("settle.yaw_deg", s.yaw_deg, 0.1, 90.0)?;
    in_range("settle.gimbal_pitch_deg", s.gimbal_pitch_deg, 0.1, 90.0)?;
    in_range("settle.speed_m_s", s.speed_m_s, 0.01, 10.0)
}
