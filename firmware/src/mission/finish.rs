//! The end of a mission: return, landing, stopping and the outcome.

use super::*;

impl<C: Clock> Mission<C> {
    pub(super) fn finish_mission(&mut self, ok: bool, reason: String, now: Duration) {
        if ok {
            log::info!("mission complete: {reason}");
        } else {
            log::error!("mission ends: {reason}");
        }
        self.mission_end = Some((ok, reason.clone()));
        if !self.airborne {
            self.end(ok, reason);
            return;
        }
        self.commander.abandon();
        let cmd = match self.cfg.mission.finish {
            Finish::Rtl => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            Finish::Land => MavCmd::MAV_CMD_NAV_LAND,
        };
        let mut out = Vec::new();
        self.start_finish(cmd, now, &mut out);
        self.deferred.extend(out);
    }

    pub(super) fn start_finish(&mut self, cmd: MavCmd, now: Duration, out: &mut Vec<Output>) {
        self.streaming = false;
        self.phase = Phase::Finishing { command: cmd };
        let params = match cmd {
            MavCmd::MAV_CMD_NAV_LAND => [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0],
            _ => [0.0; 7],
        };
        log::info!("{cmd:?}");
        if let Some(m) = self.commander.start(CommandSpec::new(cmd, params), now) {
            out.push(Output::Send(m));
        }
    }

    pub(super) fn check_landed(
        &mut self,
        now: Duration,
        since: Duration,
        still_since: Option<Duration>,
    ) {
        let disarmed = self.fc.is_some_and(|f| !f.armed);
        let on_ground = self.landed_state == Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        let launch_z = self.launch.map_or(0.0, |l| l.z);
        let still = self.position.is_some_and(|p| {
            (p.enu.z - launch_z).abs() < LANDED_HEIGHT_M && p.velocity.norm() < LANDED_SPEED_M_S
        });
        let still_since = if still {
            Some(still_since.unwrap_or(now))
        } else {
            None
        };
        let settled_down = still_since.is_some_and(|t| now.saturating_sub(t) >= LANDED_HOLD);
        if disarmed || on_ground || settled_down {
            self.report.landed = true;
            let (ok, reason) = self.mission_end.clone().unwrap_or((false, "landed".into()));
            self.end(ok, format!("{reason}; landed"));
        } else if now.saturating_sub(since).as_secs_f64() > self.cfg.timeouts.landing_s {
            let (_, reason) = self.mission_end.clone().unwrap_or_default();
            self.end(
                false,
                format!(
                    "{reason}; landing not confirmed within {:.0} s",
                    self.cfg.timeouts.landing_s
                ),
            );
        } else {
            self.phase = Phase::Landing { since, still_since };
        }
    }

    pub(super) fn continue_stopping(&mut self, stage: u8, now: Duration, out: &mut Vec<Output>) {
        if self.commander.busy() {
            // Never leave mid-command: wait for its ack or its timeout.
            return;
        }
        let reason = match &self.mission_end {
            Some((_, r)) => format!("{r}; interrupted by signal"),
            None => "interrupted by signal".into(),
        };
        match stage {
            0 if self.stop_hold => {
                // One last hold setpoint where the vehicle is (ArduPilot keeps it in GUIDED).
                self.hold_here();
                self.last_setpoint_sent = None;
                self.streaming = true;
                self.stream_setpoint(now, out);
                self.streaming = false;
                if self.fc.is_some_and(|f| f.autopilot == Autopilot::Px4) {
                    // PX4 leaves OFFBOARD without a stream: switch it to hold explicitly.
                    let flag = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
                    let spec = CommandSpec::new(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [
                            flag,
                            PX4_AUTO_MAIN as f32,
                            PX4_LOITER_SUB as f32,
                            0.0,
                            0.0,
                            0.0,
                            0.0,
                        ],
                    );
                    if let Some(m) = self.commander.start(spec, now) {
                        out.push(Output::Send(m));
                    }
                    self.phase = Phase::Stopping { stage: 1 };
                } else {
                    self.end(false, format!("{reason}; vehicle left holding in GUIDED"));
                }
            }
            0 => self.end(
                false,
                format!("{reason}; the flight controller continues its return / landing"),
            ),
            _ => self.end(
                false,
                format!("{reason}; vehicle left holding (PX4 hold mode requested)"),
            ),
        }
    }

    pub(super) fn end(&mut self, ok: bool, reason: String) {
        if ok {
            log::info!("done: {reason}");
        } else {
            log::error!("done: {reason}");
        }
        self.streaming = false;
        self.phase = Phase::Done;
        self.outcome = Some((ok, reason));
    }
}
