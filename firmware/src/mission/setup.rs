//! The flight-controller handshake: setup steps (mode, arming, takeoff) and command outcomes.

use super::*;

impl<C: Clock> Mission<C> {
    pub(super) fn setup_steps(&self, autopilot: Autopilot) -> Vec<SetupStep> {
        let mut steps = Vec::new();
        if self.cfg.mavlink.request_streams {
            // LOCAL_POSITION_NED and ATTITUDE at 20 Hz, the gimbal's attitude at 10 Hz.
            steps.push(SetupStep::Stream(32, 50_000.0));
            steps.push(SetupStep::Stream(30, 50_000.0));
            steps.push(SetupStep::Stream(285, 100_000.0));
        }
        match autopilot {
            Autopilot::Ardupilot => {
                steps.extend([SetupStep::SetMode, SetupStep::Arm, SetupStep::Takeoff])
            }
            Autopilot::Px4 => {
                steps.extend([SetupStep::Prestream, SetupStep::SetMode, SetupStep::Arm])
            }
        }
        steps
    }

    pub(super) fn control_mode(&self) -> u32 {
        match self.fc.map(|f| f.autopilot) {
            Some(Autopilot::Px4) => PX4_OFFBOARD_MAIN << 16,
            _ => ARDUPILOT_GUIDED,
        }
    }

    pub(super) fn control_mode_name(&self) -> &'static str {
        match self.fc.map(|f| f.autopilot) {
            Some(Autopilot::Px4) => "OFFBOARD",
            _ => "GUIDED",
        }
    }

    pub(super) fn in_control(&self) -> bool {
        self.mode_accepted
            && matches!(
                self.phase,
                Phase::Setup { .. }
                    | Phase::Climb { .. }
                    | Phase::Fly { .. }
                    | Phase::Capture { .. }
                    | Phase::Hold { .. }
            )
    }

    pub(super) fn takeoff_point(&self) -> Vec3 {
        let l = self.launch.unwrap_or_default();
        let p = Vec3::new(l.x, l.y, self.cfg.safety.takeoff_height_m);
        self.guard.confine(&p).unwrap_or(p)
    }

    pub(super) fn initial_views(&mut self, launch: Vec3) {
        self.pending_views.clear();
        if self.cfg.mission.initial_views.is_empty() {
            let s = self.cfg.scene_box();
            let c = s.centre();
            let takeoff = Vec3::new(launch.x, launch.y, self.cfg.safety.takeoff_height_m);
            self.pending_views.push_back(Viewpoint {
                position: self.guard.confine(&takeoff).unwrap_or(takeoff),
                look_at: Vec3::new(c.x, c.y, s.min.z + 2.0),
            });
        } else {
            for v in &self.cfg.mission.initial_views {
                self.pending_views.push_back(Viewpoint {
                    position: v.position.into(),
                    look_at: v.look_at.into(),
                });
            }
        }
    }

    pub(super) fn start_setup_step(&mut self, step: usize, now: Duration, out: &mut Vec<Output>) {
        let Some(&s) = self.setup.get(step) else {
            // Setup done.
            let takeoff = self.takeoff_point();
            self.target = Some((takeoff, self.yaw.unwrap_or(0.0)));
            self.phase = Phase::Climb { since: now };
            log::info!("climbing to {:.1} m", takeoff.z);
            return;
        };
        self.phase = Phase::Setup { step, since: now };
        let autopilot = self.fc.map_or(Autopilot::Ardupilot, |f| f.autopilot);
        let spec = match s {
            SetupStep::Stream(id, us) => CommandSpec::new(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            SetupStep::Prestream => {
                log::info!("PX4: streaming setpoints before OFFBOARD");
                let here = self.position.map(|p| p.enu).unwrap_or_default();
                self.target = Some((here, self.yaw.unwrap_or(0.0)));
                self.streaming = true;
                return;
            }
            SetupStep::SetMode => {
                let (main, name) = match autopilot {
                    Autopilot::Ardupilot => (ARDUPILOT_GUIDED, "GUIDED"),
                    Autopilot::Px4 => (PX4_OFFBOARD_MAIN, "OFFBOARD"),
                };
                log::info!("setting mode {name}");
                let flag = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
                CommandSpec::new(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [flag, main as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
            }
            SetupStep::Arm => {
                log::info!("arming");
                CommandSpec::new(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                )
            }
            SetupStep::Takeoff => {
                let alt = self.frame.altitude_of(self.takeoff_point().z);
                log::info!("takeoff to {alt:.1} m");
                self.airborne = true;
                CommandSpec::new(
                    MavCmd::MAV_CMD_NAV_TAKEOFF,
                    [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, alt],
                )
            }
        };
        if let Some(m) = self.commander.start(spec, now) {
            out.push(Output::Send(m));
        }
    }

    pub(super) fn on_command_done(
        &mut self,
        outcome: CommandOutcome,
        now: Duration,
        out: &mut Vec<Output>,
    ) {
        match self.phase {
            Phase::Setup { step, .. } => {
                let s = self.setup[step];
                match (&outcome, s) {
                    (CommandOutcome::Accepted(_), SetupStep::SetMode) => {
                        self.mode_accepted = true;
                        self.start_setup_step(step + 1, now, out);
                    }
                    (CommandOutcome::Accepted(_), SetupStep::Arm) => {
                        self.airborne =
                            self.airborne || self.fc.is_some_and(|f| f.autopilot == Autopilot::Px4);
                        self.start_setup_step(step + 1, now, out);
                    }
                    (CommandOutcome::Accepted(_), _) => self.start_setup_step(step + 1, now, out),
                    (CommandOutcome::Failed(_, why), SetupStep::Stream(id, _)) => {
                        log::warn!(
                            "stream request for message {id} not accepted ({why}): continuing"
                        );
                        self.start_setup_step(step + 1, now, out);
                    }
                    (CommandOutcome::Failed(_, why), SetupStep::Takeoff) => {
                        self.finish_mission(false, format!("takeoff failed: {why}"), now);
                    }
                    (CommandOutcome::Failed(_, why), SetupStep::Arm) if self.airborne => {
                        self.finish_mission(false, format!("arming failed: {why}"), now);
                    }
                    (CommandOutcome::Failed(_, why), _) => {
                        self.streaming = false;
                        self.end(false, format!("setup failed: {why}"));
                    }
                }
            }
            Phase::Finishing { command } => match outcome {
                CommandOutcome::Accepted(_) => {
                    log::info!("{command:?} accepted: waiting for landing");
                    self.phase = Phase::Landing {
                        since: now,
                        still_since: None,
                    };
                }
                CommandOutcome::Failed(_, why)
                    if command == MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH =>
                {
                    log::error!("return to launch failed ({why}): landing here instead");
                    self.start_finish(MavCmd::MAV_CMD_NAV_LAND, now, out);
                }
                CommandOutcome::Failed(_, why) => {
                    let (_, reason) = self.mission_end.clone().unwrap_or((false, String::new()));
                    self.end(
                        false,
                        format!("{reason}; landing command failed: {why}; vehicle left holding"),
                    );
                }
            },
            _ => match outcome {
                CommandOutcome::Accepted(c) => log::info!("{c:?} accepted"),
                CommandOutcome::Failed(c, why) => log::warn!("{c:?} failed: {why}"),
            },
        }
    }
}
