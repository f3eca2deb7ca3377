//! The flight-controller handshake: setup steps (streams, mode, arming, takeoff) and
//! what each command's outcome leads to.

use super::*;
use crate::command::CommandOutcome;

/// One step of the handshake. (Telemetry streams are asked for apart from it, from the
/// moment the autopilot is heard: `crate::streams`.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SetupStep {
    /// PX4: stream setpoints for a while before OFFBOARD.
    Prestream,
    SetMode,
    Arm,
    Takeoff,
}

/// The handshake for `autopilot`.
pub(super) fn steps(autopilot: Autopilot) -> Vec<SetupStep> {
    match autopilot {
        Autopilot::Ardupilot => vec![SetupStep::SetMode, SetupStep::Arm, SetupStep::Takeoff],
        Autopilot::Px4 => vec![SetupStep::Prestream, SetupStep::SetMode, SetupStep::Arm],
    }
}

impl Session {
    pub(super) fn start_setup_step(
        &mut self,
        step: usize,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        let Some(&s) = self.setup.get(step) else {
            // Setup done.
            let takeoff = self.takeoff_point(cfg);
            self.target = Some((takeoff, tel.yaw.unwrap_or(0.0)));
            self.state = State::Climb { since: now };
            log::info!("climbing to {:.1} m", takeoff.z);
            return;
        };
        self.state = State::Setup { step, since: now };
        let autopilot = tel.autopilot().unwrap_or(Autopilot::Ardupilot);
        let spec = match s {
            SetupStep::Prestream => {
                log::info!("PX4: streaming setpoints before OFFBOARD");
                let here = tel.position.map(|p| p.enu).unwrap_or_default();
                self.target = Some((here, tel.yaw.unwrap_or(0.0)));
                self.streaming = true;
                return;
            }
            SetupStep::SetMode => {
                let (main, name) = match autopilot {
                    Autopilot::Ardupilot => (ARDUPILOT_GUIDED, "GUIDED"),
                    Autopilot::Px4 => (PX4_OFFBOARD_MAIN, "OFFBOARD"),
                };
                log::info!("setting mode {name}");
                messages::set_mode(main, 0)
            }
            SetupStep::Arm => {
                log::info!("arming");
                messages::arm()
            }
            SetupStep::Takeoff => {
                let alt = self.frame.altitude_of(self.takeoff_point(cfg).z);
                log::info!("takeoff to {alt:.1} m");
                self.airborne = true;
                messages::takeoff(alt)
            }
        };
        if let Some(m) = self.commander.start(spec, now) {
            out.push(Output::Send(m));
        }
    }

    /// A command's outcome: the handshake's next step, the landing, or a log line.
    pub(super) fn on_command_done(
        &mut self,
        outcome: CommandOutcome,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        match self.state {
            State::Setup { step, .. } => self.on_setup_done(step, outcome, now, tel, cfg, out),
            State::Finishing { command } => self.on_finish_done(command, outcome, now, out),
            _ => match outcome {
                CommandOutcome::Accepted(c) => log::info!("{c:?} accepted"),
                CommandOutcome::Failed(c, why) => log::warn!("{c:?} failed: {why}"),
            },
        }
    }

    fn on_setup_done(
        &mut self,
        step: usize,
        outcome: CommandOutcome,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        let s = self.setup[step];
        match (&outcome, s) {
            (CommandOutcome::Accepted(_), SetupStep::SetMode) => {
                self.mode_accepted = true;
                self.start_setup_step(step + 1, now, tel, cfg, out);
            }
            (CommandOutcome::Accepted(_), SetupStep::Arm) => {
                self.airborne = self.airborne || tel.autopilot() == Some(Autopilot::Px4);
                self.start_setup_step(step + 1, now, tel, cfg, out);
            }
            (CommandOutcome::Accepted(_), _) => self.start_setup_step(step + 1, now, tel, cfg, out),
            (CommandOutcome::Failed(_, why), SetupStep::Takeoff) if self.climbing(tel) => {
                // The first takeoff took and its ACK was lost: a resend is refused by a
                // vehicle already in the air (as ArduPilot does). The climb says it flew.
                log::warn!(
                    "takeoff resend refused ({why}), but the vehicle is climbing: continuing"
                );
                self.start_setup_step(step + 1, now, tel, cfg, out);
            }
            (CommandOutcome::Failed(_, why), SetupStep::SetMode)
                if tel.fc.is_some_and(|f| f.custom_mode == control_mode(tel)) =>
            {
                // Every ACK was lost, but a try took: the autopilot's heartbeat shows
                // the mode. A lossy link is no reason to give up a mode we hold.
                log::warn!(
                    "mode change unacknowledged ({why}), but the heartbeat shows the mode: continuing"
                );
                self.mode_accepted = true;
                self.start_setup_step(step + 1, now, tel, cfg, out);
            }
            (CommandOutcome::Failed(_, why), SetupStep::Takeoff) => {
                self.finish_mission(false, format!("takeoff failed: {why}"), now, tel, cfg, out);
            }
            (CommandOutcome::Failed(_, why), SetupStep::Arm) if self.airborne => {
                self.finish_mission(false, format!("arming failed: {why}"), now, tel, cfg, out);
            }
            (CommandOutcome::Failed(_, why), _) => {
                self.streaming = false;
                self.end(false, format!("setup failed: {why}"));
            }
        }
    }

    /// Whether the vehicle is in the air or clearly above its launch point (0.5 m).
    fn climbing(&self, tel: &Telemetry) -> bool {
        use mavlink::dialects::ardupilotmega::MavLandedState as L;
        let in_air = matches!(
            tel.landed_state,
            Some(L::MAV_LANDED_STATE_IN_AIR | L::MAV_LANDED_STATE_TAKEOFF)
        );
        let above = match (tel.position, self.launch) {
            (Some(p), Some(l)) => p.enu.z - l.z > 0.5,
            _ => false,
        };
        in_air || above
    }

    /// The session's command acknowledgements.
    pub fn on_ack(
        &mut self,
        ack: &mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        if let Some(outcome) = self.commander.on_ack(ack, now) {
            self.on_command_done(outcome, now, tel, cfg, out);
        }
    }
}
