//! Commands to the flight controller: each `COMMAND_LONG` is acknowledged, or resent
//! (with the confirmation field counting up) after the ack timeout, or failed with a
//! reason. One command is in flight at a time; the mission sequences them.

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{COMMAND_ACK_DATA, MavCmd, MavMessage, MavResult};

/// How long `IN_PROGRESS` answers may keep one command pending, from its first send:
/// past it the command fails, however many more arrive.
pub const IN_PROGRESS_LIMIT: Duration = Duration::from_secs(30);

/// A command to send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandSpec {
    /// The command.
    pub command: MavCmd,
    /// param1..param7.
    pub params: [f32; 7],
}

impl CommandSpec {
    /// A command with its parameters.
    pub fn new(command: MavCmd, params: [f32; 7]) -> Self {
        Self { command, params }
    }
}

/// How a command ended.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandOutcome {
    /// `MAV_RESULT_ACCEPTED`.
    Accepted(MavCmd),
    /// Refused or never acknowledged; the reason says which.
    Failed(MavCmd, String),
}

#[derive(Debug, Clone)]
struct InFlight {
    spec: CommandSpec,
    first_sent: Duration,
    sent_at: Duration,
    attempts: u32,
}

/// What [`Commander::poll`] asks the caller to do.
// Messages are moved once, straight to the socket: boxing them buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum CommandPoll {
    /// Nothing in flight, or still waiting.
    Wait,
    /// Resend this message (the ack did not come in time).
    Resend(MavMessage),
    /// The command ended.
    Done(CommandOutcome),
}

/// The command sender.
#[derive(Debug, Clone)]
pub struct Commander {
    ack_timeout: Duration,
    retries: u32,
    target_system: u8,
    target_component: u8,
    in_flight: Option<InFlight>,
    /// Commands that failed, over the mission.
    pub failures: u64,
    /// Resends, over the mission.
    pub resends: u64,
}

impl Commander {
    /// A commander that waits `ack_timeout` per try and resends `retries` times.
    pub fn new(ack_timeout: Duration, retries: u32) -> Self {
        Self {
            ack_timeout,
            retries,
            target_system: 1,
            target_component: 1,
            in_flight: None,
            failures: 0,
            resends: 0,
        }
    }

    /// Addresses commands to this system / component.
    pub fn set_target(&mut self, system: u8, component: u8) {
        self.target_system = system;
        self.target_component = component;
    }

    /// Whether a command awaits its ack.
    pub fn busy(&self) -> bool {
        self.in_flight.is_some()
    }

    /// The command in flight.
    pub fn current(&self) -> Option<MavCmd> {
        self.in_flight.as_ref().map(|f| f.spec.command)
    }

    fn message(&self, spec: &CommandSpec, confirmation: u32) -> MavMessage {
        hestia_mavlink::ground::command_long(
            spec.command,
            spec.params,
            (self.target_system, self.target_component),
            confirmation.min(255) as u8,
        )
    }

    /// Starts `spec` (replacing nothing: returns `None` while another is in flight).
    pub fn start(&mut self, spec: CommandSpec, now: Duration) -> Option<MavMessage> {
        if self.in_flight.is_some() {
            return None;
        }
        let msg = self.message(&spec, 0);
        self.in_flight = Some(InFlight {
            spec,
            first_sent: now,
            sent_at: now,
            attempts: 1,
        });
        Some(msg)
    }

    /// Feeds a `COMMAND_ACK`; returns the outcome when it ends the command in flight.
    pub fn on_ack(&mut self, ack: &COMMAND_ACK_DATA, now: Duration) -> Option<CommandOutcome> {
        let f = self.in_flight.as_mut()?;
        if ack.command != f.spec.command {
            return None;
        }
        let cmd = f.spec.command;
        match ack.result {
            MavResult::MAV_RESULT_ACCEPTED => {
                self.in_flight = None;
                Some(CommandOutcome::Accepted(cmd))
            }
            MavResult::MAV_RESULT_IN_PROGRESS
                if now.saturating_sub(f.first_sent) < IN_PROGRESS_LIMIT =>
            {
                // Still working: wait another timeout without spending a try.
                f.sent_at = now;
                None
            }
            MavResult::MAV_RESULT_IN_PROGRESS => {
                self.in_flight = None;
                self.failures += 1;
                Some(CommandOutcome::Failed(
                    cmd,
                    format!(
                        "{cmd:?} still in progress after {} s",
                        IN_PROGRESS_LIMIT.as_secs()
                    ),
                ))
            }
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED if f.attempts <= self.retries => {
                // Worth another try after the timeout; poll resends.
                None
            }
            other => {
                self.in_flight = None;
                self.failures += 1;
                Some(CommandOutcome::Failed(
                    cmd,
                    format!("{cmd:?} refused by the flight controller: {other:?}"),
                ))
            }
        }
    }

    /// Checks the ack timeout.
    pub fn poll(&mut self, now: Duration) -> CommandPoll {
        let Some(f) = self.in_flight.as_mut() else {
            return CommandPoll::Wait;
        };
        if now.saturating_sub(f.sent_at) < self.ack_timeout {
            return CommandPoll::Wait;
        }
        if f.attempts > self.retries {
            let cmd = f.spec.command;
            let tries = f.attempts;
            self.in_flight = None;
            self.failures += 1;
            return CommandPoll::Done(CommandOutcome::Failed(
                cmd,
                format!("{cmd:?}: no COMMAND_ACK after {tries} tries"),
            ));
        }
        f.attempts += 1;
        f.sent_at = now;
        let (spec, confirmation) = (f.spec, f.attempts - 1);
        self.resends += 1;
        CommandPoll::Resend(self.message(&spec, confirmation))
    }

    /// Drops the command in flight without an outcome (the link is gone).
    pub fn abandon(&mut self) {
        self.in_flight = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ack(command: MavCmd, result: MavResult) -> COMMAND_ACK_DATA {
        COMMAND_ACK_DATA {
            command,
            result,
            ..Default::default()
        }
    }

    const ARM: MavCmd = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;

    #[test]
    fn accepted_on_ack() {
        let mut c = Commander::new(Duration::from_secs(1), 2);
        let m = c
            .start(
                CommandSpec::new(ARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
                Duration::ZERO,
            )
            .unwrap();
        assert!(
            matches!(m, MavMessage::COMMAND_LONG(ref d) if d.param1 == 1.0 && d.confirmation == 0)
        );
        assert!(
            c.start(CommandSpec::new(ARM, [0.0; 7]), Duration::ZERO)
                .is_none(),
            "one at a time"
        );
        assert_eq!(
            c.on_ack(
                &ack(MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED),
                Duration::ZERO
            ),
            None
        );
        assert_eq!(
            c.on_ack(&ack(ARM, MavResult::MAV_RESULT_ACCEPTED), Duration::ZERO),
            Some(CommandOutcome::Accepted(ARM))
        );
        assert!(!c.busy());
    }

    #[test]
    fn resent_then_failed_on_timeout() {
        let mut c = Commander::new(Duration::from_secs(1), 2);
        c.start(CommandSpec::new(ARM, [1.0; 7]), Duration::ZERO);
        assert_eq!(c.poll(Duration::from_millis(999)), CommandPoll::Wait);
        let CommandPoll::Resend(MavMessage::COMMAND_LONG(d)) = c.poll(Duration::from_millis(1000))
        else {
            panic!()
        };
        assert_eq!(d.confirmation, 1);
        assert!(matches!(
            c.poll(Duration::from_millis(2000)),
            CommandPoll::Resend(_)
        ));
        match c.poll(Duration::from_millis(3000)) {
            CommandPoll::Done(CommandOutcome::Failed(cmd, why)) => {
                assert_eq!(cmd, ARM);
                assert!(why.contains("no COMMAND_ACK after 3 tries"), "{why}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!((c.failures, c.resends), (1, 2));
    }

    #[test]
    fn refusal_fails_with_reason_and_in_progress_extends() {
        let mut c = Commander::new(Duration::from_secs(1), 0);
        c.start(CommandSpec::new(ARM, [1.0; 7]), Duration::ZERO);
        assert_eq!(
            c.on_ack(
                &ack(ARM, MavResult::MAV_RESULT_IN_PROGRESS),
                Duration::from_millis(900)
            ),
            None
        );
        assert_eq!(c.poll(Duration::from_millis(1500)), CommandPoll::Wait);
        match c.on_ack(
            &ack(ARM, MavResult::MAV_RESULT_DENIED),
            Duration::from_millis(1600),
        ) {
            Some(CommandOutcome::Failed(_, why)) => assert!(why.contains("DENIED"), "{why}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn in_progress_answers_cannot_keep_a_command_pending_for_ever() {
        let mut c = Commander::new(Duration::from_secs(1), 0);
        c.start(CommandSpec::new(ARM, [1.0; 7]), Duration::ZERO);
        let mut t = Duration::ZERO;
        let mut outcome = None;
        // One IN_PROGRESS every half second, for ever: the command must still end.
        while outcome.is_none() && t < IN_PROGRESS_LIMIT * 2 {
            t += Duration::from_millis(500);
            outcome = c.on_ack(&ack(ARM, MavResult::MAV_RESULT_IN_PROGRESS), t);
            assert_eq!(c.poll(t), CommandPoll::Wait);
        }
        match outcome {
            Some(CommandOutcome::Failed(cmd, why)) => {
                assert_eq!(cmd, ARM);
                assert!(why.contains("still in progress"), "{why}");
            }
            other => panic!("{other:?} after {t:?}"),
        }
        assert!(t >= IN_PROGRESS_LIMIT && t <= IN_PROGRESS_LIMIT + Duration::from_secs(1));
        assert!(!c.busy());
        assert_eq!(c.failures, 1);
    }
}
