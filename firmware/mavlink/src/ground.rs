//! Commands from a ground station to the companion: `COMMAND_LONG` addressed to our
//! system and component, each answered by a `COMMAND_ACK` (and a `STATUSTEXT` with the
//! reason when refused).
//!
//! - `MAV_CMD_MISSION_START`: fly a mission (the start interlock first).
//! - `MAV_CMD_DO_PAUSE_CONTINUE` with param1 = 0: abort (hold, then return).
//! - `MAV_CMD_USER_1` ([`MODEL_COMMAND`]): the model store; param1 is the action
//!   ([`ModelAction`]), params 2 and 3 the uploaded file's CRC32 as its high and low 16
//!   bits (a float carries 24 bits exactly, not 32). A `COMMAND_LONG` cannot carry a file
//!   name, so activation names the upload by its CRC32: exactly one file in the models
//!   directory must have it. The answer to a model command ends with the active model's
//!   SHA-256 as two STATUSTEXT lines ([`SHA_LINE`]), which `hestia flash` joins.
//!
//! A ground station speaks as [`GCS_SYSTEM`], [`GCS_COMPONENT`].

use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};

/// A ground station's MAVLink system id.
pub const GCS_SYSTEM: u8 = 255;
/// A ground station's component id (`MAV_COMP_ID_MISSIONPLANNER`).
pub const GCS_COMPONENT: u8 = 190;

/// How the two SHA-256 status lines start.
pub const SHA_LINE: [&str; 2] = ["sha256 1/2 ", "sha256 2/2 "];

/// Hestia's model command.
pub const MODEL_COMMAND: MavCmd = MavCmd::MAV_CMD_USER_1;

/// What the model command asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelAction {
    /// Check the upload with this CRC32 and make it the active model.
    Activate {
        /// The uploaded file's CRC32 as MAVLink FTP computes it ([`crate::ftp::ftp_crc32`]).
        crc32: u32,
    },
    /// Make the previous model active again.
    Rollback,
    /// Report the active model (as STATUSTEXT and the status file).
    Status,
}

impl ModelAction {
    /// param1 of each action.
    const ACTIVATE: f32 = 1.0;
    const ROLLBACK: f32 = 2.0;
    const STATUS: f32 = 3.0;

    /// The command's seven parameters.
    pub fn params(self) -> [f32; 7] {
        match self {
            Self::Activate { crc32 } => [
                Self::ACTIVATE,
                (crc32 >> 16) as f32,
                (crc32 & 0xffff) as f32,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            Self::Rollback => [Self::ROLLBACK, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Self::Status => [Self::STATUS, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    fn parse(c: &COMMAND_LONG_DATA) -> Option<Self> {
        let half = |v: f32| {
            (v.is_finite() && (0.0..=65535.0).contains(&v) && v.fract() == 0.0).then_some(v as u32)
        };
        match c.param1 {
            Self::ACTIVATE => Some(Self::Activate {
                crc32: half(c.param2)? << 16 | half(c.param3)?,
            }),
            Self::ROLLBACK => Some(Self::Rollback),
            Self::STATUS => Some(Self::Status),
            _ => None,
        }
    }
}

/// A command for us.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GroundCommand {
    /// Fly a mission.
    Start,
    /// Abort the mission: hold, then return.
    Abort,
    /// The model store.
    Model(ModelAction),
    /// Addressed to us but not one we know (or malformed parameters): refused.
    Unsupported(MavCmd),
}

/// A command addressed to us, with its sender.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Addressed {
    /// The command.
    pub command: GroundCommand,
    /// The `MavCmd` to acknowledge.
    pub id: MavCmd,
    /// A resend of an earlier try (`confirmation` > 0).
    pub resend: bool,
}

/// `Some` when `m` is a `COMMAND_LONG` for `(system, component)`.
pub fn addressed_to(m: &MavMessage, (system, component): (u8, u8)) -> Option<Addressed> {
    let MavMessage::COMMAND_LONG(c) = m else {
        return None;
    };
    if c.target_system != system || c.target_component != component {
        return None;
    }
    let command = match c.command {
        MavCmd::MAV_CMD_MISSION_START => GroundCommand::Start,
        MavCmd::MAV_CMD_DO_PAUSE_CONTINUE if c.param1 == 0.0 => GroundCommand::Abort,
        MODEL_COMMAND => ModelAction::parse(c)
            .map_or(GroundCommand::Unsupported(c.command), GroundCommand::Model),
        other => GroundCommand::Unsupported(other),
    };
    Some(Addressed {
        command,
        id: c.command,
        resend: c.confirmation > 0,
    })
}

/// The `COMMAND_LONG` a ground station sends for `action` (used by `hestia flash`).
pub fn model_command(action: ModelAction, target: (u8, u8), confirmation: u8) -> MavMessage {
    command_long(MODEL_COMMAND, action.params(), target, confirmation)
}

/// A `COMMAND_LONG` to `target`.
pub fn command_long(
    command: MavCmd,
    p: [f32; 7],
    (target_system, target_component): (u8, u8),
    confirmation: u8,
) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system,
        target_component,
        confirmation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_actions_round_trip_exactly() {
        for crc32 in [0, 1, 0xffff, 0x1_0000, 0xdead_beef, u32::MAX] {
            let a = ModelAction::Activate { crc32 };
            let m = model_command(a, (1, 191), 0);
            let got = addressed_to(&m, (1, 191)).unwrap();
            assert_eq!(got.command, GroundCommand::Model(a), "{crc32:#x}");
        }
        for a in [ModelAction::Rollback, ModelAction::Status] {
            let got = addressed_to(&model_command(a, (1, 191), 2), (1, 191)).unwrap();
            assert_eq!(got.command, GroundCommand::Model(a));
            assert!(got.resend);
        }
    }

    #[test]
    fn only_commands_for_us_are_ours() {
        let start = command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7], (1, 191), 0);
        assert_eq!(
            addressed_to(&start, (1, 191)).unwrap().command,
            GroundCommand::Start
        );
        // The autopilot's mission start, or a broadcast, is not ours.
        assert!(addressed_to(&start, (1, 1)).is_none());
        let broadcast = command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7], (1, 0), 0);
        assert!(addressed_to(&broadcast, (1, 191)).is_none());
        let resume = command_long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, [1.0; 7], (1, 191), 0);
        assert!(matches!(
            addressed_to(&resume, (1, 191)).unwrap().command,
            GroundCommand::Unsupported(_)
        ));
    }

    #[test]
    fn malformed_crc_halves_are_refused() {
        for bad in [f32::NAN, -1.0, 65536.0, 1.5] {
            let mut p = ModelAction::Activate { crc32: 7 }.params();
            p[1] = bad;
            let m = command_long(MODEL_COMMAND, p, (1, 191), 0);
            assert!(matches!(
                addressed_to(&m, (1, 191)).unwrap().command,
                GroundCommand::Unsupported(_)
            ));
        }
    }
}
