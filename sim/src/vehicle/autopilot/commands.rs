//! What the autopilot does with what it is sent: position targets, commands (modes,
//! arming, takeoff, returns; the gimbal's are `gimbal.rs`'s) and the telemetry streams
//! asked for.

use super::*;

impl Autopilot {
    /// The pose streams being sent.
    pub fn streams(&self) -> Streams {
        self.streams
    }

    /// `REQUEST_DATA_STREAM` (ArduPilot's stream groups): `id` 0 is all, 6 POSITION
    /// (LOCAL_POSITION_NED among it), 10 EXTRA1 (ATTITUDE among it).
    pub fn on_request_data_stream(&mut self, id: u8, rate_hz: u16, start: bool) {
        let on = start && rate_hz > 0;
        if matches!(id, 0 | 6) {
            self.streams.position = on;
        }
        if matches!(id, 0 | 10) {
            self.streams.attitude = on;
        }
    }

    /// `MAV_CMD_SET_MESSAGE_INTERVAL` for message `id` every `interval_us` (-1: stop).
    fn on_message_interval(&mut self, id: f32, interval_us: f32) -> MavResult {
        let on = interval_us >= 0.0;
        match id as u32 {
            32 => self.streams.position = on,
            30 => self.streams.attitude = on,
            285 if self.cfg.profile == Profile::Ardupilot40Stock => {
                self.say("No ap_message for mavlink id (285)");
                return MavResult::MAV_RESULT_FAILED;
            }
            _ => {}
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// A `SET_POSITION_TARGET_LOCAL_NED` with the position and yaw it carries (`None`
    /// where the type mask ignores them) and whether its frame is `MAV_FRAME_LOCAL_NED`.
    pub fn on_setpoint(&mut self, local_ned: bool, pos: Option<Vec3>, yaw: Option<f32>) {
        if !local_ned {
            self.audit.unsupported_frames += 1;
            return;
        }
        self.audit.setpoints += 1;
        self.audit.last_setpoint_at = Some(self.now);
        self.pos_at_last_setpoint = Some(self.body.pos);
        self.setpoint_times.push_back(self.now);
        while self
            .setpoint_times
            .front()
            .is_some_and(|&t| t < self.now - 2.0)
        {
            self.setpoint_times.pop_front();
        }
        let Some(pos) = pos else { return };
        let enu = self.cfg.frame.ned_to_enu(&pos);
        let finite = enu.iter().all(|v| v.is_finite()) && yaw.is_none_or(f32::is_finite);
        let sb = &self.cfg.safe_box;
        let tol = 1e-3;
        let inside =
            finite && (0..3).all(|i| enu[i] >= sb.min[i] - tol && enu[i] <= sb.max[i] + tol);
        if !inside {
            self.audit.violations += 1;
            if self.audit.violation_examples.len() < MAX_EXAMPLES {
                self.audit.violation_examples.push(Violation {
                    t: self.now,
                    enu: [enu.x, enu.y, enu.z],
                });
            }
            if !finite {
                return;
            }
        }
        self.last_setpoint = Some(pos);
        if self.crash.is_some() {
            // Wreckage: received and audited, not flown.
            return;
        }
        let yaw = yaw.unwrap_or(self.target.map_or(self.body.yaw, |t| t.1));
        match (self.cfg.flavour, self.mode) {
            // ArduPilot refuses position targets until it has taken off.
            (Flavour::ArduPilot, Mode::Guided) if self.flying => self.target = Some((pos, yaw)),
            (Flavour::Px4, _) => self.target = Some((pos, yaw)),
            _ => {}
        }
    }

    /// A mode change request (`SET_MODE` or `DO_SET_MODE`).
    pub fn on_set_mode(&mut self, custom: u32, sub: u32) -> MavResult {
        let Some(mode) = Mode::from_request(self.cfg.flavour, custom, sub) else {
            self.say(format!("Unknown mode {custom}/{sub}"));
            return MavResult::MAV_RESULT_DENIED;
        };
        if mode == Mode::Offboard && !self.stream_ok() {
            self.say("Offboard: no setpoint stream");
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        self.set_mode(mode);
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// A `COMMAND_LONG` (or `COMMAND_INT`) from a sender whose ids do not matter; the
    /// result goes into its `COMMAND_ACK`.
    pub fn on_command(&mut self, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        self.on_command_from(cmd, p, (0, 0))
    }

    /// A `COMMAND_LONG` (or `COMMAND_INT`) from `from` (system, component).
    pub fn on_command_from(&mut self, cmd: MavCmd, p: [f32; 7], from: (u8, u8)) -> MavResult {
        self.audit.commands += 1;
        let r = match self.gimbal_command(cmd, p, from) {
            Some(r) => r,
            None => self.command(cmd, p),
        };
        if r != MavResult::MAV_RESULT_ACCEPTED {
            self.audit.commands_refused += 1;
        }
        r
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        use MavCmd::*;
        match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                if p[0] >= 0.5 {
                    self.arm()
                } else if !self.body.on_ground() && p[1] != DISARM_MAGIC {
                    self.say("Disarm refused: flying");
                    MavResult::MAV_RESULT_DENIED
                } else {
                    self.armed = false;
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_NAV_TAKEOFF => self.takeoff(p[6]),
            MAV_CMD_NAV_LAND => {
                self.set_mode(Mode::Land);
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.set_mode(Mode::Rtl);
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_DO_SET_MODE => self.on_set_mode(p[1] as u32, p[2] as u32),
            MAV_CMD_SET_MESSAGE_INTERVAL => self.on_message_interval(p[0], p[1]),
            MAV_CMD_REQUEST_MESSAGE => self.on_request_message(p[0]),
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    fn arm(&mut self) -> MavResult {
        if self.armed {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if self.crash.is_some() {
            self.say("Arming denied: crashed");
            return MavResult::MAV_RESULT_DENIED;
        }
        let ok = match self.cfg.flavour {
            Flavour::ArduPilot => matches!(self.mode, Mode::Manual | Mode::Guided | Mode::Hold),
            Flavour::Px4 => matches!(
                self.mode,
                Mode::Manual | Mode::Hold | Mode::Offboard | Mode::Takeoff
            ),
        };
        if !ok || !self.body.on_ground() {
            self.say(format!("Arming denied in {:?}", self.mode));
            return match self.cfg.flavour {
                Flavour::ArduPilot => MavResult::MAV_RESULT_DENIED,
                Flavour::Px4 => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            };
        }
        self.armed = true;
        self.hold = (self.body.pos, self.body.yaw);
        if self.cfg.profile.positions_from_home() {
            // ArduPilot sets home where it arms (its LOCAL_POSITION_NED is home's).
            self.home_ned = self.body.pos;
        }
        self.say("Arming motors");
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn takeoff(&mut self, height: f32) -> MavResult {
        if !(self.armed && self.body.on_ground() && height.is_finite() && height > 0.0) {
            return MavResult::MAV_RESULT_FAILED;
        }
        let mut t = self.body.pos;
        t.z = self.body.ground_down - height;
        match (self.cfg.flavour, self.mode) {
            (Flavour::ArduPilot, Mode::Guided) => {
                self.target = Some((t, self.body.yaw));
                self.flying = true;
                MavResult::MAV_RESULT_ACCEPTED
            }
            (Flavour::ArduPilot, _) => MavResult::MAV_RESULT_DENIED,
            (Flavour::Px4, _) => {
                self.set_mode(Mode::Takeoff);
                self.hold = (t, self.body.yaw);
                self.flying = true;
                MavResult::MAV_RESULT_ACCEPTED
            }
        }
    }
}
