//! What the mission asks the program to do: send a message, request a frame. The
//! session and the view cycle produce these; only the program's loop carries them out.

use mavlink::dialects::ardupilotmega::MavMessage;

/// One output.
// Messages are moved once, straight to the socket: boxing them buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Send this message to the flight controller.
    Send(MavMessage),
    /// Answer a request: on the link it came in on (the flight controller's link when
    /// there is no such link), to its sender.
    Reply(hestia_mavlink::mavparse::ReplyTo, MavMessage),
    /// Send on every link: heartbeats and status for whoever watches.
    Announce(MavMessage),
    /// Ask the camera for a frame.
    Capture {
        /// Request sequence number (the frame echoes it).
        seq: u32,
        /// The flight controller's clock now (microseconds).
        fc_time_us: u64,
    },
    /// Carry out a model action (a child process and disk writes, off the loop); the
    /// result comes back as `Input::Model`.
    Model(hestia_mavlink::ground::ModelAction),
    /// Hand this to the flight recorder (never waited on).
    Record(crate::recorder::Record),
}
