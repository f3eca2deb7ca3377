//! The vehicle session: everything between the companion and the flight controller that
//! is not the view cycle. A typed state machine: find the flight controller, run the
//! mode / arming / takeoff handshake, climb, hand the vehicle to the view cycle, watch
//! heartbeat, mode and position staleness, then return or land and confirm the landing,
//! or stop on a signal. It streams setpoints through the guard toward the target the
//! view cycle sets, and sends our heartbeat.

mod finish;
pub mod interlock;
mod setup;

use std::time::Duration;

use hestia_core::Vec3;
use mavlink::dialects::ardupilotmega::{MavCmd, MavState};

use crate::command::{CommandPoll, Commander};
use crate::config::Config;
use crate::enu_ned::LocalFrame;
use crate::messages;
use crate::modes::{ARDUPILOT_GUIDED, PX4_AUTO_MAIN, PX4_LOITER_SUB, PX4_OFFBOARD_MAIN};
use crate::output::Output;
use crate::report::Autopilot;
use crate::safety::{GuardStats, SetpointGuard};
use crate::telemetry::Telemetry;

pub(crate) use setup::SetupStep;

/// How long PX4 gets setpoints before the OFFBOARD switch.
const PX4_PRESTREAM: Duration = Duration::from_secs(1);
/// Climb counts as done this close to the takeoff height.
const CLIMB_TOLERANCE_M: f32 = 0.5;

/// How a stop on a signal proceeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stop {
    /// Leave the vehicle holding where it is (or let its return carry on).
    Begin,
    /// PX4 was asked to switch to its hold mode; end once that command is done.
    AwaitHoldMode,
}

/// Where the session is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum State {
    /// Waiting for the flight controller's heartbeat and a fresh position.
    Connecting,
    /// Handshake step `step` of the plan, begun at `since`.
    Setup { step: usize, since: Duration },
    /// Climbing to the takeoff height.
    Climb { since: Duration },
    /// The view cycle flies the vehicle.
    Views,
    /// Return or land commanded.
    Finishing { command: MavCmd },
    /// Waiting for the landing to be confirmed.
    Landing {
        since: Duration,
        still_since: Option<Duration>,
    },
    /// Stopping on a signal.
    Stopping(Stop),
    /// Over.
    Done,
}

/// What the session asks of the mission after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Handover {
    /// Nothing.
    None,
    /// Takeoff height reached: the view cycle starts from the launch point.
    BeginViews { launch: Vec3 },
}

/// The vehicle session.
#[derive(Debug)]
pub(crate) struct Session {
    frame: LocalFrame,
    guard: SetpointGuard,
    commander: Commander,
    state: State,
    setup: Vec<SetupStep>,
    launch: Option<Vec3>,
    streaming: bool,
    airborne: bool,
    /// A heartbeat has shown the vehicle armed since the climb began.
    seen_armed: bool,
    mode_accepted: bool,
    mode_confirmed: bool,
    /// The flight controller's reboot count when supervision began.
    reboots_at_start: Option<u32>,
    holding_since: Option<Duration>,
    stop_hold: bool,
    target: Option<(Vec3, f32)>,
    /// Why the mission ended while the vehicle still has to come down.
    mission_end: Option<(bool, String)>,
    outcome: Option<(bool, String)>,
    last_heartbeat_sent: Option<Duration>,
    last_setpoint_sent: Option<Duration>,
    setpoints_sent: u64,
    /// The longest time between two setpoints sent, on the mission's clock.
    longest_setpoint_interval: Duration,
    landed: bool,
    started: Duration,
}

impl Session {
    /// A session under `cfg`, started at `now`.
    pub fn new(cfg: &Config, now: Duration) -> Self {
        let t = &cfg.timeouts;
        Self {
            frame: LocalFrame::new(cfg.scene.origin_ned),
            guard: SetpointGuard::with_limits(cfg.safety.limits),
            commander: Commander::new(Duration::from_secs_f64(t.command_ack_s), t.command_retries),
            state: State::Connecting,
            setup: Vec::new(),
            launch: None,
            streaming: false,
            airborne: false,
            seen_armed: false,
            mode_accepted: false,
            mode_confirmed: false,
            reboots_at_start: None,
            holding_since: None,
            stop_hold: false,
            target: None,
            mission_end: None,
            outcome: None,
            last_heartbeat_sent: None,
            last_setpoint_sent: None,
            setpoints_sent: 0,
            longest_setpoint_interval: Duration::ZERO,
            landed: false,
            started: now,
        }
    }

    pub fn state(&self) -> State {
        self.state
    }

    pub fn outcome(&self) -> Option<&(bool, String)> {
        self.outcome.as_ref()
    }

    pub fn streaming(&self) -> bool {
        self.streaming
    }

    pub fn holding(&self) -> bool {
        self.holding_since.is_some()
    }

    pub fn started(&self) -> Duration {
        self.started
    }

    pub fn setpoints_sent(&self) -> u64 {
        self.setpoints_sent
    }

    /// The longest time between two setpoints the session sent: the stream as the
    /// companion kept it, apart from the network and the vehicle's reading of it.
    pub fn longest_setpoint_interval(&self) -> Duration {
        self.longest_setpoint_interval
    }

    pub fn landed(&self) -> bool {
        self.landed
    }

    pub fn guard_stats(&self) -> GuardStats {
        self.guard.stats()
    }

    /// Commands failed after their retries, and resends.
    pub fn command_counts(&self) -> (u64, u64) {
        (self.commander.failures, self.commander.resends)
    }

    /// The flight controller was found: address commands to it.
    pub fn on_found(&mut self, tel: &Telemetry) {
        let (sys, comp) = tel.fc_ids();
        self.commander.set_target(sys, comp);
    }

    /// A heartbeat of our flight controller: confirms the mode we set, once it shows.
    pub fn on_heartbeat(&mut self, custom_mode: u32, tel: &Telemetry) {
        if !self.mode_confirmed && self.mode_accepted && custom_mode == control_mode(tel) {
            self.mode_confirmed = true;
        }
    }

    /// Where the setpoint stream goes next (the view cycle's viewpoint).
    pub fn set_target(&mut self, position: Vec3, yaw: f32) {
        self.target = Some((position, yaw));
    }

    /// Aims the setpoint stream at where the vehicle is.
    pub fn hold_here(&mut self, tel: &Telemetry) {
        if let Some(here) = tel.here() {
            self.target = Some(here);
        }
    }

    /// Our heartbeat, once a second.
    pub fn send_heartbeat(&mut self, now: Duration, out: &mut Vec<Output>) {
        if self
            .last_heartbeat_sent
            .is_some_and(|t| now.saturating_sub(t) < Duration::from_secs(1))
        {
            return;
        }
        self.last_heartbeat_sent = Some(now);
        let status = match (&self.outcome, self.state) {
            (Some((false, _)), _) => MavState::MAV_STATE_CRITICAL,
            (_, State::Connecting) => MavState::MAV_STATE_STANDBY,
            _ => MavState::MAV_STATE_ACTIVE,
        };
        out.push(Output::Announce(messages::heartbeat(status)));
    }

    /// The failsafes that end or pause the session: heartbeat loss, the autopilot
    /// leaving our mode, command outcomes, a stale position.
    pub fn supervise(
        &mut self,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        if let Some(fc) = tel.fc {
            let silent = now.saturating_sub(fc.last_heartbeat);
            if silent.as_secs_f64() > cfg.timeouts.heartbeat_s {
                self.commander.abandon();
                self.streaming = false;
                self.end(
                    false,
                    format!(
                        "flight controller heartbeat lost for {:.1} s: mission stopped, no longer commanding",
                        silent.as_secs_f64()
                    ),
                );
                return;
            }
        }
        let reboots = *self.reboots_at_start.get_or_insert(tel.reboots());
        if tel.reboots() > reboots {
            // Its mode, arming and estimator restarted under us: nothing we would send
            // still means what it meant.
            self.commander.abandon();
            self.streaming = false;
            self.end(
                false,
                "flight controller rebooted mid-mission (its clock restarted): mission stopped, no longer commanding".into(),
            );
            return;
        }
        if self.in_control()
            && self.mode_confirmed
            && let Some(fc) = tel.fc
            && fc.custom_mode != control_mode(tel)
        {
            self.streaming = false;
            self.commander.abandon();
            self.end(
                false,
                format!(
                    "flight controller left {} (custom mode {}): control is with the flight controller / pilot",
                    control_mode_name(tel),
                    fc.custom_mode
                ),
            );
            return;
        }
        let flying = matches!(self.state, State::Climb { .. } | State::Views);
        if flying && tel.fc.is_some_and(|fc| fc.armed) {
            self.seen_armed = true;
        }
        if flying
            && self.seen_armed
            && let Some(fc) = tel.fc
            && !fc.armed
        {
            // Disarmed under us in the air: a crash, a kill switch or the autopilot's own
            // failsafe. Nothing we would send still flies.
            self.streaming = false;
            self.commander.abandon();
            self.end(
                false,
                "flight controller disarmed in flight: mission stopped, no longer commanding"
                    .into(),
            );
            return;
        }
        match self.commander.poll(now) {
            CommandPoll::Wait => {}
            CommandPoll::Resend(m) => {
                log::warn!(
                    "no COMMAND_ACK yet for {:?}: resending",
                    self.commander.current()
                );
                out.push(Output::Send(m));
            }
            CommandPoll::Done(o) => self.on_command_done(o, now, tel, cfg, out),
        }
        if self.outcome.is_none() {
            self.check_staleness(now, tel, cfg, out);
        }
    }

    fn check_staleness(
        &mut self,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        let watched = self.streaming || matches!(self.state, State::Climb { .. });
        if !watched {
            self.holding_since = None;
            return;
        }
        if tel.position_age(now).as_secs_f64() <= cfg.timeouts.position_s {
            if self.holding_since.take().is_some() {
                log::info!("position fresh again: resuming");
            }
            return;
        }
        let since = *self.holding_since.get_or_insert_with(|| {
            log::warn!(
                "position older than {:.1} s: holding",
                cfg.timeouts.position_s
            );
            now
        });
        if now.saturating_sub(since).as_secs_f64() > cfg.timeouts.stale_abort_s
            && !matches!(
                self.state,
                State::Finishing { .. } | State::Landing { .. } | State::Stopping(_)
            )
        {
            self.holding_since = None;
            let why = format!(
                "position stale for over {:.0} s",
                cfg.timeouts.stale_abort_s
            );
            self.finish_mission(false, why, now, tel, cfg, out);
        }
    }

    /// Advances every state but `Views` (the view cycle's).
    pub fn advance(
        &mut self,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) -> Handover {
        match self.state {
            State::Connecting => self.connect(now, tel, cfg, out),
            State::Setup { step, since } => {
                if self.setup.get(step) == Some(&SetupStep::Prestream)
                    && now.saturating_sub(since) >= PX4_PRESTREAM
                {
                    self.start_setup_step(step + 1, now, tel, cfg, out);
                }
            }
            State::Climb { since } => {
                let reached = tel
                    .position
                    .is_some_and(|p| p.enu.z >= self.takeoff_point(cfg).z - CLIMB_TOLERANCE_M);
                if reached {
                    log::info!("takeoff height reached");
                    self.streaming = true;
                    self.state = State::Views;
                    return Handover::BeginViews {
                        launch: self.launch.unwrap_or_default(),
                    };
                } else if now.saturating_sub(since).as_secs_f64() > cfg.timeouts.takeoff_s {
                    let why = "takeoff height not reached in time".into();
                    self.finish_mission(false, why, now, tel, cfg, out);
                }
            }
            State::Landing { since, still_since } => {
                self.check_landed(now, since, still_since, tel, cfg)
            }
            State::Stopping(stop) => self.continue_stopping(stop, now, tel, cfg, out),
            State::Views | State::Finishing { .. } | State::Done => {}
        }
        Handover::None
    }

    fn connect(&mut self, now: Duration, tel: &Telemetry, cfg: &Config, out: &mut Vec<Output>) {
        let fresh = tel.position_age(now).as_secs_f64() <= cfg.timeouts.position_s;
        if let (Some(fc), true) = (tel.fc, fresh) {
            // The last look before the first command: the vehicle may have been armed
            // or switched since the start was accepted.
            if let Err(refusal) = interlock::check(tel) {
                self.end(false, format!("start refused: {refusal}"));
                return;
            }
            let launch = tel.position.map(|p| p.enu).unwrap_or_default();
            self.launch = Some(launch);
            log::info!(
                "launch position ({:.2}, {:.2}, {:.2})",
                launch.x,
                launch.y,
                launch.z
            );
            self.setup = setup::steps(fc.autopilot);
            self.start_setup_step(0, now, tel, cfg, out);
        } else if cfg.timeouts.connect_s > 0.0
            && now.saturating_sub(self.started).as_secs_f64() > cfg.timeouts.connect_s
        {
            let what = if tel.fc.is_none() {
                "flight controller heartbeat"
            } else {
                "LOCAL_POSITION_NED"
            };
            self.end(
                false,
                format!("no {what} within {:.0} s", cfg.timeouts.connect_s),
            );
        }
    }

    /// One setpoint toward the target (the vehicle's own position while holding), at the
    /// configured rate, always through the guard.
    pub fn stream_setpoint(
        &mut self,
        now: Duration,
        tel: &Telemetry,
        cfg: &Config,
        out: &mut Vec<Output>,
    ) {
        if !self.streaming {
            return;
        }
        let period = Duration::from_secs_f64(1.0 / cfg.mavlink.setpoint_rate_hz);
        if self
            .last_setpoint_sent
            .is_some_and(|t| now.saturating_sub(t) < period)
        {
            return;
        }
        let Some(here) = tel.here() else {
            return;
        };
        let (target, target_yaw) = if self.holding_since.is_some() {
            here
        } else {
            self.target.unwrap_or(here)
        };
        match self.guard.setpoint(target, target_yaw, here.0, here.1) {
            Ok(sp) => {
                if let Some(last) = self.last_setpoint_sent {
                    let interval = now.saturating_sub(last);
                    self.longest_setpoint_interval = self.longest_setpoint_interval.max(interval);
                }
                self.last_setpoint_sent = Some(now);
                self.setpoints_sent += 1;
                let m = messages::setpoint(&self.frame, &sp, now, tel.fc_ids());
                out.push(Output::Send(m));
                out.push(Output::Record(crate::recorder::Record::Setpoint {
                    position: sp.position(),
                    yaw: sp.yaw(),
                    vehicle: here.0,
                    vehicle_yaw: here.1,
                }));
            }
            Err(e) => log::warn!("no setpoint sent: {e}"),
        }
    }

    fn in_control(&self) -> bool {
        self.mode_accepted
            && matches!(
                self.state,
                State::Setup { .. } | State::Climb { .. } | State::Views
            )
    }

    fn takeoff_point(&self, cfg: &Config) -> Vec3 {
        cfg.safety.takeoff_point(self.launch.unwrap_or_default())
    }

    /// Ends the session with an outcome.
    fn end(&mut self, ok: bool, reason: String) {
        if ok {
            log::info!("done: {reason}");
        } else {
            log::error!("done: {reason}");
        }
        self.streaming = false;
        self.state = State::Done;
        self.outcome = Some((ok, reason));
    }
}

/// The custom mode the companion flies in (the autopilot's offboard mode).
pub(crate) fn control_mode(tel: &Telemetry) -> u32 {
    crate::modes::control_mode(tel.autopilot())
}

fn control_mode_name(tel: &Telemetry) -> &'static str {
    crate::modes::control_mode_name(tel.autopilot())
}
