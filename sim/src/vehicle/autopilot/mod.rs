//! The flight controller's behaviour as a companion computer sees it: modes, arming,
//! commands and their results, position targets, the geofence and the safe-box audit.
//!
//! Pure logic on a simulated clock: no sockets, no sleeping. Two flavours:
//! - ArduPilot copter: GUIDED (custom mode 4) accepts position targets once airborne
//!   (after `MAV_CMD_NAV_TAKEOFF`); the last target persists.
//! - PX4: OFFBOARD (main mode 6) is accepted only while a setpoint stream above 2 Hz is
//!   arriving; after 1 s without a setpoint the vehicle falls back to hold (AUTO_LOITER).
//!
//! Both: RTL climbs to the return altitude, flies home and lands; LAND descends in place;
//! landing disarms. A geofence breach switches to RTL.
//!
//! With a [`Collider`] ([`Autopilot::with_collider`]) every physics step's path is tested
//! against the scene's mesh; a contact is a [`Crash`]: the motors stop (disarmed, the
//! heartbeat's state `MAV_STATE_EMERGENCY`), the body stays where it first touched (the
//! point-mass dynamics has no contact with the mesh to fall onto, so it does not fall),
//! position targets are counted but no longer obeyed, and arming is refused.

use std::collections::VecDeque;
use std::sync::Arc;

use hestia_core::{SceneBox, Vec3};
use mavlink::dialects::ardupilotmega::{MavCmd, MavLandedState, MavResult};

use super::collision::Collider;
use super::dynamics::{Body, Control, Gimbal, Limits};
use super::enu_ned::{LocalFrame, yaw_enu_ned};
use super::events::{Audit, Crash, Violation};
pub use super::modes::{Flavour, Mode};

mod commands;
mod gimbal;
mod profile;

pub use profile::{GimbalControl, Profile};

/// Static configuration.
#[derive(Debug, Clone, Copy)]
pub struct AutopilotConfig {
    /// ArduPilot or PX4.
    pub flavour: Flavour,
    /// ENU <-> NED.
    pub frame: LocalFrame,
    /// Where the vehicle boots (ENU, on the ground).
    pub home_enu: Vec3,
    /// Motion limits.
    pub limits: Limits,
    /// Gimbal slew rate (rad/s).
    pub gimbal_rate: f32,
    /// Every position target received must lie in this box (ENU); others are violations.
    pub safe_box: SceneBox,
    /// Leaving this box (ENU) while flying triggers RTL.
    pub fence: SceneBox,
    /// RTL climbs to at least this height (m).
    pub rtl_height: f32,
    /// LAND descent speed (m/s).
    pub land_speed: f32,
    /// What this autopilot's build does beyond its flavour ([`Profile`]).
    pub profile: Profile,
    /// A camera on a fixed mount at this pitch (rad, positive down) instead of a gimbal:
    /// pitch commands do nothing and no gimbal reports its attitude.
    pub fixed_mount: Option<f32>,
}

/// Which of the pose streams the autopilot sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Streams {
    /// LOCAL_POSITION_NED.
    pub position: bool,
    /// ATTITUDE.
    pub attitude: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb,
    Return,
}

/// The autopilot state.
#[derive(Debug, Clone)]
pub struct Autopilot {
    cfg: AutopilotConfig,
    /// The body (true state).
    pub body: Body,
    /// The gimbal (true state).
    pub gimbal: Gimbal,
    armed: bool,
    mode: Mode,
    flying: bool,
    hold: (Vec3, f32),
    target: Option<(Vec3, f32)>,
    rtl: RtlPhase,
    home_ned: Vec3,
    setpoint_times: VecDeque<f64>,
    /// Where the body was at the last position target (NED).
    pos_at_last_setpoint: Option<Vec3>,
    now: f64,
    in_breach: bool,
    /// What happened, for the report.
    pub audit: Audit,
    /// STATUSTEXT messages to send.
    pub outbox: Vec<String>,
    /// The last finite position target received (local NED).
    pub last_setpoint: Option<Vec3>,
    /// The scene's mesh the body is tested against each step; `None`: nothing to hit.
    collider: Option<Arc<Collider>>,
    /// The crash, once the body touched the mesh.
    crash: Option<Crash>,
    /// The pose streams being sent.
    streams: Streams,
    /// The station in primary control of the gimbal manager.
    gimbal_primary: Option<(u8, u8)>,
}

const MAX_EXAMPLES: usize = 10;
const DISARM_MAGIC: f32 = 21196.0;

impl Autopilot {
    /// A disarmed vehicle on the ground at home, in the boot mode.
    pub fn new(cfg: AutopilotConfig) -> Self {
        let home_ned = cfg.frame.enu_to_ned(&cfg.home_enu);
        let body = Body::at_rest(home_ned, 0.0);
        let mut gimbal = Gimbal::new(cfg.gimbal_rate);
        if let Some(p) = cfg.fixed_mount {
            gimbal.pitch = p;
            gimbal.target = p;
        }
        Self {
            cfg,
            body,
            gimbal,
            armed: false,
            mode: Mode::Manual,
            flying: false,
            hold: (home_ned, 0.0),
            target: None,
            rtl: RtlPhase::Climb,
            home_ned,
            setpoint_times: VecDeque::new(),
            pos_at_last_setpoint: None,
            now: 0.0,
            in_breach: false,
            audit: Audit::default(),
            outbox: Vec::new(),
            last_setpoint: None,
            collider: None,
            crash: None,
            streams: {
                let on = !cfg.profile.silent_until_asked();
                Streams {
                    position: on,
                    attitude: on,
                }
            },
            gimbal_primary: None,
        }
    }

    /// Tests the body against `collider` (the scene's mesh, ENU) on every step from now on.
    pub fn with_collider(mut self, collider: Arc<Collider>) -> Self {
        self.collider = Some(collider);
        self
    }

    /// The collider, if the body is tested against a scene.
    pub fn collider(&self) -> Option<&Collider> {
        self.collider.as_deref()
    }

    /// The crash, if the body touched the scene's mesh.
    pub fn crash(&self) -> Option<&Crash> {
        self.crash.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &AutopilotConfig {
        &self.cfg
    }

    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Home in local NED (the EKF origin's frame).
    pub fn home_ned(&self) -> Vec3 {
        self.home_ned
    }

    /// The position LOCAL_POSITION_NED reports: the EKF origin's (the local frame's), or
    /// home's where the profile reports from home (ArduPilot 4.0).
    pub fn reported_position(&self) -> Vec3 {
        if self.cfg.profile.positions_from_home() {
            self.body.pos - self.home_ned
        } else {
            self.body.pos
        }
    }

    /// Landed state for EXTENDED_SYS_STATE.
    pub fn landed_state(&self) -> MavLandedState {
        if self.body.on_ground() {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        } else if self.mode == Mode::Land {
            MavLandedState::MAV_LANDED_STATE_LANDING
        } else {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        }
    }

    /// Whether the vehicle is on the ground, disarmed.
    pub fn landed(&self) -> bool {
        !self.armed && self.body.on_ground()
    }

    /// The true camera pose in scene ENU: body position, heading and gimbal pitch.
    pub fn camera_pose_enu(&self) -> (Vec3, f32, f32) {
        let p = self.cfg.frame.ned_to_enu(&self.body.pos);
        (p, yaw_enu_ned(self.body.yaw), self.gimbal.pitch)
    }

    fn set_mode(&mut self, mode: Mode) {
        if mode != self.mode {
            self.hold = (self.body.pos, self.body.yaw);
            if mode == Mode::Rtl {
                self.rtl = RtlPhase::Climb;
            }
            self.mode = mode;
        }
    }

    /// The audit at the end of the run (with the drift since the last position target).
    pub fn final_audit(&self) -> Audit {
        let mut a = self.audit.clone();
        a.drift_after_last_setpoint_m = self
            .pos_at_last_setpoint
            .map(|p| (self.body.pos - p).norm());
        a
    }

    fn say(&mut self, s: impl Into<String>) {
        self.outbox.push(s.into());
    }

    fn stream_ok(&self) -> bool {
        let recent = self
            .setpoint_times
            .iter()
            .filter(|&&t| t > self.now - 1.0)
            .count();
        recent > 2
            && self
                .setpoint_times
                .back()
                .is_some_and(|&t| self.now - t < 0.5)
    }

    /// Advances the simulation to `now` by `dt` seconds; with a collider, tests the body's
    /// path over the step against the scene (a contact is a crash: see the module's doc).
    /// A crashed vehicle does not move.
    pub fn step(&mut self, now: f64, dt: f32) {
        self.now = now;
        if self.crash.is_some() {
            return;
        }
        if self.mode == Mode::Offboard && self.setpoint_times.back().is_none_or(|&t| now - t > 1.0)
        {
            self.audit.offboard_losses += 1;
            self.audit.offboard_lost_at.get_or_insert(now);
            self.say("Offboard lost: holding");
            self.set_mode(Mode::Hold);
        }
        let hold = Control::Position {
            target: self.hold.0,
            yaw: self.hold.1,
        };
        let control = if !self.armed {
            Control::Off
        } else {
            match self.mode {
                Mode::Guided => match self.target {
                    Some((t, y)) if self.flying => Control::Position { target: t, yaw: y },
                    _ => hold,
                },
                Mode::Offboard => match self.target {
                    Some((t, y)) => Control::Position { target: t, yaw: y },
                    None => hold,
                },
                Mode::Manual | Mode::Hold => hold,
                Mode::Takeoff => {
                    if (self.body.pos - self.hold.0).norm() < 0.3 {
                        self.set_mode(Mode::Hold);
                    }
                    hold
                }
                Mode::Rtl => self.rtl_control(),
                Mode::Land => Control::Descend {
                    target: self.hold.0,
                    speed: self.cfg.land_speed,
                },
            }
        };
        let before = self.body.pos;
        self.body.step(dt, &control, &self.cfg.limits);
        if self.check_contact(before) {
            return;
        }
        self.gimbal.step(dt);
        if self.armed && self.body.height() > 0.2 {
            self.flying = true;
        }
        if self.flying {
            let z = self.cfg.frame.ned_to_enu(&self.body.pos).z;
            self.audit.highest_m = Some(self.audit.highest_m.map_or(z, |h| h.max(z)));
        }
        if self.armed
            && matches!(self.mode, Mode::Land | Mode::Rtl)
            && self.body.on_ground()
            && self.flying
        {
            self.armed = false;
            self.flying = false;
            self.target = None;
            self.say("Landed: disarming");
        }
        self.check_fence();
    }

    /// Tests the body's path from `before` to where it is now (local NED) against the
    /// scene; on a contact, crashes there. Whether it crashed.
    fn check_contact(&mut self, before: Vec3) -> bool {
        let Some(c) = self.collider.as_deref() else {
            return false;
        };
        let f = self.cfg.frame;
        let Some(hit) = c.sweep(f.ned_to_enu(&before), f.ned_to_enu(&self.body.pos)) else {
            return false;
        };
        let speed = self.body.vel.norm();
        self.body.pos = f.enu_to_ned(&hit.centre);
        self.body.vel = Vec3::zeros();
        self.body.yaw_rate = 0.0;
        self.armed = false;
        self.flying = false;
        self.target = None;
        self.crash = Some(Crash {
            t_s: self.now,
            position_enu: hit.centre.into(),
            surface_enu: hit.surface.into(),
            clearance_m: hit.clearance,
            body_radius_m: c.radius(),
            speed_m_s: speed,
            mode: format!("{:?}", self.mode),
        });
        self.say("Crash: Disarming");
        true
    }

    fn rtl_control(&mut self) -> Control {
        let alt = self
            .body
            .pos
            .z
            .min(self.body.ground_down - self.cfg.rtl_height);
        let yaw = self.body.yaw;
        match self.rtl {
            RtlPhase::Climb => {
                if (self.body.pos.z - alt).abs() < 0.3 {
                    self.rtl = RtlPhase::Return;
                }
                Control::Position {
                    target: Vec3::new(self.hold.0.x, self.hold.0.y, alt),
                    yaw,
                }
            }
            RtlPhase::Return => {
                let t = Vec3::new(self.home_ned.x, self.home_ned.y, alt.min(self.hold.0.z));
                let d = self.body.pos - t;
                if (d.x * d.x + d.y * d.y).sqrt() < 0.5 && self.body.vel.norm() < 0.5 {
                    self.set_mode(Mode::Land);
                }
                Control::Position { target: t, yaw }
            }
        }
    }

    fn check_fence(&mut self) {
        let enu = self.cfg.frame.ned_to_enu(&self.body.pos);
        let outside = !self.cfg.fence.contains(&enu);
        if outside && self.armed && self.flying && !self.in_breach {
            self.in_breach = true;
            self.audit.fence_breaches += 1;
            self.say("Fence breach: RTL");
            if !matches!(self.mode, Mode::Rtl | Mode::Land) {
                self.set_mode(Mode::Rtl);
            }
        } else if !outside {
            self.in_breach = false;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::vehicle::modes::*;

    /// The SITL vehicle's configuration (as `sitl::vehicle_flags` sets it), for tests.
    pub(crate) fn cfg(flavour: Flavour) -> AutopilotConfig {
        let scene = SceneBox::default();
        AutopilotConfig {
            flavour,
            frame: LocalFrame {
                origin_ned: Vec3::zeros(),
            },
            home_enu: Vec3::new(0.0, -9.0, 0.0),
            limits: Limits::default(),
            gimbal_rate: 1.0,
            safe_box: SceneBox::new(Vec3::new(-9.5, -9.5, 1.0), Vec3::new(9.5, 9.5, 12.0)).unwrap(),
            fence: SceneBox::new(
                scene.min - Vec3::new(2.0, 2.0, 1.0),
                scene.max + Vec3::new(2.0, 2.0, 0.0),
            )
            .unwrap(),
            rtl_height: 5.0,
            land_speed: 1.0,
            profile: Profile::Default,
            fixed_mount: None,
        }
    }

    struct Sim {
        ap: Autopilot,
        t: f64,
    }

    impl Sim {
        fn new(f: Flavour) -> Self {
            Self {
                ap: Autopilot::new(cfg(f)),
                t: 0.0,
            }
        }
        /// Runs `secs`, streaming `sp` (ENU) at 10 Hz when given.
        fn run(&mut self, secs: f64, sp: Option<Vec3>) {
            let dt = 0.01;
            let mut k = 0;
            while k as f64 * dt < secs {
                if let Some(p) = sp
                    && k % 10 == 0
                {
                    let n = self.ap.config().frame.enu_to_ned(&p);
                    self.ap.on_setpoint(true, Some(n), Some(0.3));
                }
                self.t += dt;
                self.ap.step(self.t, dt as f32);
                k += 1;
            }
        }
        fn enu(&self) -> Vec3 {
            self.ap.camera_pose_enu().0
        }
    }

    #[test]
    fn ardupilot_guided_takeoff_targets_persist_then_rtl_lands() {
        let mut s = Sim::new(Flavour::ArduPilot);
        let p = [0.0; 7];
        // Arming in RTL is refused; in GUIDED it is accepted.
        assert_eq!(
            s.ap.on_set_mode(copter::RTL, 0),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            s.ap.on_command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(
            s.ap.on_set_mode(copter::GUIDED, 0),
            MavResult::MAV_RESULT_ACCEPTED
        );
        // Takeoff before arming fails.
        assert_eq!(
            s.ap.on_command(
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0]
            ),
            MavResult::MAV_RESULT_FAILED
        );
        assert_eq!(
            s.ap.on_command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            MavResult::MAV_RESULT_ACCEPTED
        );
        // A target before takeoff is ignored.
        s.run(1.0, Some(Vec3::new(5.0, 0.0, 5.0)));
        assert!(s.ap.body.on_ground());
        assert_eq!(
            s.ap.on_command(
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0]
            ),
            MavResult::MAV_RESULT_ACCEPTED
        );
        s.run(6.0, None);
        assert!((s.enu().z - 5.0).abs() < 0.1, "{:?}", s.enu());
        s.ap.on_setpoint(
            true,
            Some(s.ap.config().frame.enu_to_ned(&Vec3::new(3.0, -5.0, 6.0))),
            Some(0.0),
        );
        // No more setpoints: the target persists.
        s.run(8.0, None);
        assert!(
            (s.enu() - Vec3::new(3.0, -5.0, 6.0)).norm() < 0.05,
            "{:?}",
            s.enu()
        );
        assert_eq!(
            s.ap.on_command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, p),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(
            s.ap.on_command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, p),
            MavResult::MAV_RESULT_ACCEPTED
        );
        s.run(30.0, None);
        assert!(s.ap.landed());
        assert!(
            (s.enu() - Vec3::new(0.0, -9.0, 0.0)).norm() < 0.6,
            "{:?}",
            s.enu()
        );
        assert_eq!(s.ap.audit.violations, 0);
        assert_eq!(
            s.ap.on_command(MavCmd::MAV_CMD_DO_SET_SERVO, p),
            MavResult::MAV_RESULT_UNSUPPORTED
        );
    }

    #[test]
    fn px4_offboard_needs_stream_and_falls_back_to_hold() {
        let mut s = Sim::new(Flavour::Px4);
        let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(
            s.ap.on_set_mode(PX4_MAIN_OFFBOARD, 0),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        assert_eq!(
            s.ap.on_set_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            s.ap.on_command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        let sp = Vec3::new(0.0, -9.0, 4.0);
        s.run(1.0, Some(sp));
        assert_eq!(
            s.ap.on_set_mode(PX4_MAIN_OFFBOARD, 0),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            s.ap.on_command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
            MavResult::MAV_RESULT_ACCEPTED
        );
        s.run(6.0, Some(sp));
        assert!((s.enu() - sp).norm() < 0.05, "{:?}", s.enu());
        assert_eq!(s.ap.mode(), Mode::Offboard);
        s.run(1.5, None);
        assert_eq!(s.ap.mode(), Mode::Hold);
        assert_eq!(s.ap.audit.offboard_losses, 1);
        assert!((s.enu() - sp).norm() < 0.1);
        assert_eq!(
            s.ap.on_command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]),
            MavResult::MAV_RESULT_ACCEPTED
        );
        s.run(8.0, None);
        assert!(s.ap.landed());
    }

    #[test]
    fn violations_counted_and_fence_triggers_rtl() {
        let mut s = Sim::new(Flavour::Px4);
        s.run(1.0, Some(Vec3::new(0.0, -9.0, 3.0)));
        assert_eq!(s.ap.audit.violations, 0);
        s.ap.on_set_mode(PX4_MAIN_OFFBOARD, 0);
        s.ap.on_command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        // Far outside the safe box and the fence: each setpoint is a violation.
        s.run(10.0, Some(Vec3::new(0.0, -20.0, 3.0)));
        assert_eq!(s.ap.audit.violations, s.ap.audit.setpoints - 10);
        assert_eq!(s.ap.audit.violation_examples.len(), MAX_EXAMPLES);
        assert_eq!(s.ap.audit.fence_breaches, 1);
        assert!(matches!(s.ap.mode(), Mode::Rtl | Mode::Land));
        s.ap.on_setpoint(true, Some(Vec3::new(f32::NAN, 0.0, 0.0)), None);
        assert_eq!(s.ap.audit.violations, s.ap.audit.setpoints - 10);
        s.ap.on_setpoint(false, Some(Vec3::zeros()), None);
        assert_eq!(s.ap.audit.unsupported_frames, 1);
    }

    /// A PX4 vehicle whose scene origin is off the local origin (so ENU and NED differ
    /// by more than their axes), with a box of `min`..`max` (ENU) to hit, armed in
    /// OFFBOARD on the ground at home (0, -9).
    fn boxed(min: Vec3, max: Vec3) -> Sim {
        let mut c = cfg(Flavour::Px4);
        c.frame.origin_ned = Vec3::new(3.0, -2.0, 0.0);
        let mesh = crate::mesh::TriMesh::cuboid(min, max);
        let collider = Collider::new(&mesh, 0.0, 0.35).unwrap();
        let mut s = Sim {
            ap: Autopilot::new(c).with_collider(Arc::new(collider)),
            t: 0.0,
        };
        s.run(1.0, Some(Vec3::new(0.0, -9.0, 4.0)));
        s.ap.on_set_mode(PX4_MAIN_OFFBOARD, 0);
        s.ap.on_command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert!(s.ap.armed());
        s
    }

    #[test]
    fn flying_straight_into_a_box_is_a_crash_and_the_wreck_stays_put() {
        // A box across the path from home (0, -9) to (0, 3), 4 m up: its near face y = -3.
        let mut s = boxed(Vec3::new(-1.0, -3.0, 0.0), Vec3::new(1.0, -1.0, 8.0));
        s.run(6.0, Some(Vec3::new(0.0, -9.0, 4.0)));
        assert_eq!(s.ap.crash(), None, "climbing clear of the box");
        s.run(10.0, Some(Vec3::new(0.0, 3.0, 4.0)));
        let crash = s.ap.crash().cloned().expect("it flew into the box");
        let [x, y, z] = crash.position_enu;
        assert!((y + 3.35).abs() < 1e-3 && x.abs() < 1e-3, "{crash:?}");
        assert!((z - 4.0).abs() < 0.1, "{crash:?}");
        assert!((crash.surface_enu[1] + 3.0).abs() < 1e-3, "{crash:?}");
        assert!(crash.speed_m_s > 1.0, "{crash:?}");
        assert_eq!(crash.mode, "Offboard");
        assert!(s.ap.outbox.iter().any(|t| t == "Crash: Disarming"));
        // Motors off, no longer obeying, where it touched; it will not arm again.
        assert!(!s.ap.armed());
        assert!(
            (s.enu() - Vec3::new(x, y, z)).norm() < 1e-5,
            "{:?}",
            s.enu()
        );
        let setpoints = s.ap.audit.setpoints;
        s.run(5.0, Some(Vec3::new(0.0, -9.0, 4.0)));
        assert!(s.ap.audit.setpoints > setpoints);
        assert!(
            (s.enu() - Vec3::new(x, y, z)).norm() < 1e-5,
            "{:?}",
            s.enu()
        );
        assert_eq!(
            s.ap.on_command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(s.ap.crash(), Some(&crash), "one crash, kept as it was");
    }

    #[test]
    fn flying_past_a_box_by_more_than_the_radius_is_no_crash() {
        // The same flight along x = 0, the box's face at x = 0.36: 1 cm clear.
        let mut s = boxed(Vec3::new(0.36, -3.0, 0.0), Vec3::new(2.0, -1.0, 8.0));
        s.run(6.0, Some(Vec3::new(0.0, -9.0, 4.0)));
        s.run(10.0, Some(Vec3::new(0.0, 3.0, 4.0)));
        assert_eq!(s.ap.crash(), None);
        assert!(
            (s.enu() - Vec3::new(0.0, 3.0, 4.0)).norm() < 0.05,
            "{:?}",
            s.enu()
        );
        // And landing there, on the ground, is no crash either.
        s.ap.on_command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
        s.run(8.0, None);
        assert!(s.ap.landed());
        assert_eq!(s.ap.crash(), None);
    }

    #[test]
    fn gimbal_command_uses_mavlink_sign() {
        let mut s = Sim::new(Flavour::ArduPilot);
        assert_eq!(
            s.ap.on_command(
                MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                [-30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            MavResult::MAV_RESULT_ACCEPTED
        );
        s.run(2.0, None);
        assert!((s.ap.camera_pose_enu().2 - 30f32.to_radians()).abs() < 1e-4);
    }
}
