//! The end of a session: return or land, the landing confirmed, a stop on a signal.

use super::*;
use crate::command::CommandOutcome;
use crate::config::Finish;
use mavlink::dialects::ardupilotmega::MavLandedState;

/// Landed: this close to the launch height, this slow, for this long.
const LANDED_HEIGHT_M: f32 = 0.3;
const LANDED_SPEED_M_S: f32 = 0.3;
const LANDED_HOLD: Duration = Duration::from_secs(2);

impl Session {
    /// The mission is over (`ok`, why): bring the vehicle down if it is up, else end.
    pub fn finish_mission(
        &mut self,
        ok: bool,
        reason: String,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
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
        let cmd = match cfg.mission.finish {
            Finish::Home if self.over_takeoff_point(tel, cfg) => MavCmd::MAV_CMD_NAV_LAND,
            Finish::Home => {
                log::warn!(
                    "not over the takeoff point (no route back): the autopilot's RTL from here, which may climb above the safe box"
                );
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
            }
            Finish::Rtl => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            Finish::Land => MavCmd::MAV_CMD_NAV_LAND,
        };
        self.start_finish(cmd, now, out);
    }

    /// Whether the vehicle is over the takeoff point (within the settle tolerance of it),
    /// where a landing comes down where it went up.
    fn over_takeoff_point(&self, tel: &Telemetry, cfg: &Config) -> bool {
        let home = self.takeoff_point(cfg);
        tel.position.is_some_and(|p| {
            let off = p.enu - home;
            (off.x * off.x + off.y * off.y).sqrt() <= cfg.settle.position_m
        })
    }

    fn start_finish(&mut self, cmd: MavCmd, now: Duration, out: &mut Vec<Output>) {
        self.streaming = false;
        self.state = State::Finishing { command: cmd };
        log::info!("{cmd:?}");
        if let Some(m) = self.commander.start(messages::finish(cmd), now) {
            out.push(Output::Send(m));
        }
    }

    pub(super) fn on_finish_done(
        &mut self,
        command: MavCmd,
        outcome: CommandOutcome,
        now: Duration,
        out: &mut Vec<Output>,
    ) {
        match outcome {
            CommandOutcome::Accepted(_) => {
                log::info!("{command:?} accepted: waiting for landing");
                self.state = State::Landing {
                    since: now,
                    still_since: None,
                };
            }
            CommandOutcome::Failed(_, why) if command == MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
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
        }
    }

    pub(super) fn check_landed(
        &mut self,
        now: Duration,
        since: Duration,
        still_since: Option<Duration>,
        tel: &Telemetry,
        cfg: &Config,
    ) {
        let disarmed = tel.fc.is_some_and(|f| !f.armed);
        let on_ground = tel.landed_state == Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        let launch_z = self.launch.map_or(0.0, |l| l.z);
        let still = tel.position.is_some_and(|p| {
            (p.enu.z - launch_z).abs() < LANDED_HEIGHT_M && p.velocity.norm() < LANDED_SPEED_M_S
        });
        let still_since = if still {
            Some(still_since.unwrap_or(now))
        } else {
            None
        };
        let settled_down = still_since.is_some_and(|t| now.saturating_sub(t) >= LANDED_HOLD);
        if disarmed || on_ground || settled_down {
            self.landed = true;
            let (ok, reason) = self.mission_end.clone().unwrap_or((false, "landed".into()));
            self.end(ok, format!("{reason}; landed"));
        } else if now.saturating_sub(since).as_secs_f64() > cfg.timeouts.landing_s {
            let (_, reason) = self.mission_end.clone().unwrap_or_default();
            self.end(
                false,
                format!(
                    "{reason}; landing not confirmed within {:.0} s",
                    cfg.timeouts.landing_s
                ),
            );
        } else {
            self.state = State::Landing { since, still_since };
        }
    }

    /// A ground station's abort: hold where the vehicle is, then return (or land) as at
    /// the end of a mission. Before takeoff nothing is flying: the mission just ends.
    pub fn abort(&mut self, now: Duration, tel: &Telemetry, cfg: &Config, out: &mut Vec<Output>) {
        if matches!(
            self.state,
            State::Finishing { .. } | State::Landing { .. } | State::Stopping(_) | State::Done
        ) {
            return;
        }
        self.hold_here(tel);
        self.finish_mission(
            false,
            "aborted by ground station".into(),
            now,
            tel,
            cfg,
            out,
        );
    }

    /// SIGINT / SIGTERM: finish the command in flight, then leave the vehicle holding.
    pub fn on_shutdown(&mut self, tel: &Telemetry) {
        if matches!(self.state, State::Stopping(_) | State::Done) {
            return;
        }
        log::warn!(
            "shutdown requested: finishing the command in flight, then leaving the vehicle holding"
        );
        if !self.airborne {
            self.commander.abandon();
            self.end(false, "interrupted by signal before takeoff".into());
            return;
        }
        // Returning or landing: the flight controller carries on by itself. Otherwise the
        // vehicle is ours to leave holding.
        self.stop_hold = !matches!(self.state, State::Finishing { .. } | State::Landing { .. });
        if self.stop_hold {
            self.hold_here(tel);
        }
        self.state = State::Stopping(Stop::Begin);
    }

    pub(super) fn continue_stopping(
        &mut self,
        stop: Stop,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        if self.commander.busy() {
            // Never leave mid-command: wait for its ack or its timeout.
            return;
        }
        let reason = match &self.mission_end {
            Some((_, r)) => format!("{r}; interrupted by signal"),
            None => "interrupted by signal".into(),
        };
        match stop {
            Stop::Begin if self.stop_hold => self.leave_holding(&reason, now, tel, cfg, out),
            Stop::Begin => self.end(
                false,
                format!("{reason}; the flight controller continues its return / landing"),
            ),
            Stop::AwaitHoldMode => self.end(
                false,
                format!("{reason}; vehicle left holding (PX4 hold mode requested)"),
            ),
        }
    }

    fn leave_holding(
        &mut self,
        reason: &str,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        // One last hold setpoint where the vehicle is (ArduPilot keeps it in GUIDED).
        self.hold_here(tel);
        self.last_setpoint_sent = None;
        self.streaming = true;
        self.stream_setpoint(now, tel, cfg, out);
        self.streaming = false;
        if tel.autopilot() == Some(Autopilot::Px4) {
            // PX4 leaves OFFBOARD without a stream: switch it to hold explicitly.
            let spec = messages::set_mode(PX4_AUTO_MAIN, PX4_LOITER_SUB);
            if let Some(m) = self.commander.start(spec, now) {
                out.push(Output::Send(m));
            }
            self.state = State::Stopping(Stop::AwaitHoldMode);
        } else {
            self.end(false, format!("{reason}; vehicle left holding in GUIDED"));
        }
    }
}
