//! Reading a configuration, the values derived from it, and the range checks that name
//! the offending key.

use std::path::Path;

use hestia_core::schedule::HSchedule;
use hestia_core::snap::FlightLimits;
use hestia_core::{Intrinsics, SceneBox, Vec3};

use super::*;

fn vec3(a: [f32; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

fn finite3(key: &'static str, a: [f32; 3]) -> Result<Vec3, ConfigError> {
    if a.iter().all(|v| v.is_finite()) {
        Ok(vec3(a))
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

impl Config {
    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut c = Self::parse(&text)?;
        // A relative model path is relative to the config file, so a deployed config and
        // its model can move together.
        if let (Some(m), Some(dir)) = (&c.planner.model, path.parent())
            && m.is_relative()
        {
            c.planner.model = Some(dir.join(m));
        }
        Ok(c)
    }

    /// Parses and validates TOML text.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let c: Config = toml::from_str(text)?;
        c.validate()?;
        Ok(c)
    }

    /// The scene box.
    pub fn scene_box(&self) -> SceneBox {
        SceneBox {
            min: vec3(self.scene.min),
            max: vec3(self.scene.max),
        }
    }

    /// The safe box.
    pub fn safe_box(&self) -> SceneBox {
        SceneBox {
            min: vec3(self.safety.safe_min),
            max: vec3(self.safety.safe_max),
        }
    }

    /// The H schedule: `mission.h_schedule`, or the safe box's top for every view.
    pub fn h_schedule(&self) -> HSchedule {
        // `validate` refused a schedule `HSchedule::new` refuses.
        HSchedule::new(&self.mission.h_schedule)
            .unwrap_or_else(|_| HSchedule::constant(self.safety.safe_max[2]))
    }

    /// Flight limits for view number `views_taken` (the H schedule applied).
    pub fn limits_for(&self, views_taken: usize) -> FlightLimits {
        let h = self.h_schedule().max_height(views_taken);
        FlightLimits {
            safe_box: self.safe_box(),
            max_height: h,
            floor_margin: self.safety.floor_margin_m,
        }
    }

    /// The camera intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        self.camera.intrinsics
    }

    /// Checks every range; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let m = &self.mavlink;
        Endpoint::parse(&m.endpoint).map_err(|e| invalid("mavlink.endpoint", e.to_string()))?;
        if m.system_id == 0 {
            return Err(invalid("mavlink.system_id", "must be 1..=255"));
        }
        if m.component_id == 0 {
            return Err(invalid("mavlink.component_id", "must be 1..=255"));
        }
        in_range("mavlink.setpoint_rate_hz", m.setpoint_rate_hz, 10.0, 50.0)?;

        let smin = finite3("scene.min", self.scene.min)?;
        let smax = finite3("scene.max", self.scene.max)?;
        finite3("scene.origin_ned", self.scene.origin_ned)?;
        SceneBox::new(smin, smax).map_err(|e| invalid("scene.max", e.to_string()))?;

        let s = &self.safety;
        let bmin = finite3("safety.safe_min", s.safe_min)?;
        let bmax = finite3("safety.safe_max", s.safe_max)?;
        let safe =
            SceneBox::new(bmin, bmax).map_err(|e| invalid("safety.safe_max", e.to_string()))?;
        if SceneBox::new(smin, smax)
            .ok()
            .and_then(|b| b.intersect(&safe))
            .is_none()
        {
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

        let mi = &self.mission;
        in_range("mission.views", mi.views, 1, 10_000)?;
        in_range("mission.target_coverage", mi.target_coverage, 0.01, 1.0)?;
        in_range("mission.fusion_stride", mi.fusion_stride, 1, 64)?;
        if !mi.h_schedule.is_empty()
            && let Err(e) = HSchedule::new(&mi.h_schedule)
        {
            return Err(invalid("mission.h_schedule", e.to_string()));
        }
        for step in &mi.h_schedule {
            in_range(
                "mission.h_schedule.max_height",
                step.max_height,
                s.floor_margin_m,
                bmax.z,
            )?;
        }
        for v in &mi.initial_views {
            let p = finite3("mission.initial_views.position", v.position)?;
            finite3("mission.initial_views.look_at", v.look_at)?;
            if !safe.contains(&p) {
                return Err(invalid(
                    "mission.initial_views.position",
                    "outside the safe box",
                ));
            }
        }

        let c = &self.camera;
        match c.source {
            CameraSource::Sitl => {
                let a = c
                    .address
                    .as_deref()
                    .ok_or_else(|| invalid("camera.address", "required for source = \"sitl\""))?;
                a.parse::<std::net::SocketAddr>()
                    .map_err(|e| invalid("camera.address", format!("{a:?}: {e}")))?;
            }
            CameraSource::Replay => {
                if c.directory.is_none() {
                    return Err(invalid(
                        "camera.directory",
                        "required for source = \"replay\"",
                    ));
                }
            }
            CameraSource::None => {}
        }
        self.intrinsics()
            .validate()
            .map_err(|e| invalid("camera.intrinsics", e.to_string()))?;
        in_range("camera.intrinsics.width", c.intrinsics.width, 1, 2048)?;
        in_range("camera.intrinsics.height", c.intrinsics.height, 1, 2048)?;

        let p = &self.planner;
        if p.name == PlannerName::Policy && p.model.is_none() {
            return Err(invalid("planner.model", "required for name = \"policy\""));
        }
        in_range("planner.time_budget_s", p.time_budget_s, 0.001, 0.8)?;
        in_range("planner.retry_s", p.retry_s, 0.0, 60.0)?;
        in_range("planner.max_failures", p.max_failures, 1, 1000)?;

        let t = &self.timeouts;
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
        in_range("timeouts.landing_s", t.landing_s, 1.0, 3600.0)?;

        let st = &self.settle;
        in_range("settle.position_m", st.position_m, 0.01, 10.0)?;
        in_range("settle.yaw_deg", st.yaw_deg, 0.1, 90.0)?;
        in_range("settle.gimbal_pitch_deg", st.gimbal_pitch_deg, 0.1, 90.0)?;
        in_range("settle.speed_m_s", st.speed_m_s, 0.01, 10.0)?;
        Ok(())
    }
}
