//! `hestia flash`: upload a model to the companion over MAVLink FTP and make it the active
//! one, or ask which is active (`--status`), or go back to the previous (`--rollback`).
//!
//! The companion has one MAVLink link, to the flight controller; a ground station reaches
//! it through the autopilot's routing (`hestia sitl --serve` prints the `--connect` URL of
//! its vehicle's ground-station port). The steps:
//!
//! 1. a heartbeat as a ground station (so the router learns where we are), then the
//!    companion's heartbeat, so a wrong URL or target fails in seconds, not after an
//!    upload's worth of retries;
//! 2. the upload as `/<file name>` ([`hestia_mavlink::ftp::client`]: pipelined writes,
//!    then the server's CRC32 compared with the local one);
//! 3. the model command ([`hestia_mavlink::ground::model_command`]), resent with
//!    a higher `confirmation` until the companion acknowledges it (IN_PROGRESS while it
//!    checks the model in a child process), then its final answer;
//! 4. the active model's SHA-256 from its two STATUSTEXT halves
//!    ([`hestia_mavlink::ground::SHA_LINE`]), compared with the local file's.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_firmware::messages;
use hestia_mavlink::ftp::{FtpClient, FtpOptions, Progress, ftp_crc32};
use hestia_mavlink::ground::{
    GCS_COMPONENT, GCS_SYSTEM, MODEL_COMMAND, ModelAction, SHA_LINE, model_command,
};
use hestia_mavlink::link::{Endpoint, Link, Via};
use hestia_mavlink::signing::SigningKey;
use mavlink::dialects::ardupilotmega::{MavMessage, MavResult, MavState};
use sha2::{Digest, Sha256};

/// How long the companion's heartbeat may take to show.
const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(15);
/// How long a model command waits for its first acknowledgement before it is resent.
const RESEND_EVERY: Duration = Duration::from_millis(1500);
/// How many times a model command is sent before giving up on an acknowledgement.
const COMMAND_TRIES: u8 = 10;
/// How long the companion may take to check and activate a model.
const FINAL_TIMEOUT: Duration = Duration::from_secs(90);
/// How long the STATUSTEXT lines after a final answer may take.
const LINES_TIMEOUT: Duration = Duration::from_secs(3);

/// Flags of `hestia flash`.
#[derive(Debug, Clone, Args)]
pub struct FlashArgs {
    /// The ONNX model to upload and activate.
    #[arg(required_unless_present_any = ["status", "rollback"])]
    pub model: Option<PathBuf>,
    /// The MAVLink connection, e.g. `udpout:127.0.0.1:14551` (what `hestia sitl --serve`
    /// prints).
    #[arg(long)]
    pub connect: String,
    /// Only report the active model.
    #[arg(long, conflicts_with_all = ["model", "rollback"])]
    pub status: bool,
    /// Make the previous model active again.
    #[arg(long, conflicts_with = "model")]
    pub rollback: bool,
    /// The companion's MAVLink system id.
    #[arg(long, default_value_t = 1)]
    pub target_system: u8,
    /// The companion's MAVLink component id.
    #[arg(long, default_value_t = 191)]
    pub target_component: u8,
    /// MAVLink 2 signing key file (64 hex digits), as the companion's
    /// `mavlink.signing_key_file`: everything sent is signed, and only frames that verify
    /// are read (an unsigned or wrongly signed answer is refused, counted and named in
    /// the error). A keyed companion ignores an unsigned `hestia flash`.
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
    /// Our signing link id.
    #[arg(long, default_value_t = 1, requires = "key")]
    pub link_id: u8,
}

/// What the companion answered a model command with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelAnswer {
    /// The action was done: the active model's name line and SHA-256 (hex).
    Accepted {
        /// `model NAME contract N`.
        model: String,
        /// The SHA-256, joined from its two halves.
        sha256: String,
    },
    /// Refused, with the companion's reason.
    Refused(String),
}

/// Runs `hestia flash`.
pub fn run(a: &FlashArgs) -> Result<()> {
    let target = (a.target_system, a.target_component);
    // A missing file fails at once, not after the wait for the companion.
    let file = match (&a.model, a.status || a.rollback) {
        (Some(model), false) => {
            Some(std::fs::read(model).with_context(|| format!("reading {}", model.display()))?)
        }
        _ => None,
    };
    let endpoint = Endpoint::parse(&a.connect)?;
    // The companion is reached over the ground network: keyed, nothing unsigned passes,
    // not even what looks like telemetry.
    let mut link = Link::open(endpoint, GCS_SYSTEM, GCS_COMPONENT)
        .with_context(|| format!("opening {}", a.connect))?
        .facing(Via::Ground);
    if let Some(path) = &a.key {
        link.sign_from_now(SigningKey::load(path)?, a.link_id);
    }
    wait_heartbeat(&mut link, target).with_context(|| {
        format!(
            "no heartbeat from {target:?} at {}{}",
            a.connect,
            refused_note(&link)
        )
    })?;
    let (action, upload) = match (&a.model, file, a.status, a.rollback) {
        (.., true, _) => (ModelAction::Status, None),
        (.., true) => (ModelAction::Rollback, None),
        (Some(model), Some(bytes), ..) => {
            let (link_back, crc32, sha256, rate) = upload(link, target, model, &bytes)?;
            link = link_back;
            (ModelAction::Activate { crc32 }, Some((sha256, rate)))
        }
        _ => bail!("a model to flash, --status or --rollback"),
    };
    let answer = model_action(&mut link, target, action).map_err(|e| {
        match refused_note(&link).strip_prefix("; ") {
            Some(note) => e.context(note.to_string()),
            None => e,
        }
    })?;
    match answer {
        ModelAnswer::Accepted { model, sha256 } => {
            println!("active: {model}");
            println!("sha256 {sha256}");
            if let Some((local, rate)) = upload {
                if sha256 != local {
                    bail!("the active model's SHA-256 {sha256} is not the uploaded file's {local}");
                }
                println!("sha256 matches the uploaded file");
                println!("upload rate {}", human_rate(rate));
            }
            Ok(())
        }
        ModelAnswer::Refused(why) => bail!("{action:?} refused by the companion: {why}"),
    }
}

/// Uploads `bytes`, read from `model`, as `/<file name>`; the link back, the file's
/// CRC32 (what activation names it by), its SHA-256 and the upload rate (bytes/s).
fn upload(
    link: Link,
    target: (u8, u8),
    model: &std::path::Path,
    bytes: &[u8],
) -> Result<(Link, u32, String, f64)> {
    let name = model
        .file_name()
        .and_then(|n| n.to_str())
        .with_context(|| format!("{}: no UTF-8 file name", model.display()))?;
    let remote = format!("/{name}");
    let sha256 = hex(&Sha256::digest(bytes));
    println!(
        "uploading {} ({} bytes, sha256 {sha256}) as {remote}",
        model.display(),
        bytes.len()
    );
    let mut client = FtpClient::new(
        link,
        (GCS_SYSTEM, GCS_COMPONENT),
        target,
        FtpOptions::default(),
    );
    let mut last_shown = None;
    let report = client.upload(&remote, bytes, &mut |p: &Progress| {
        // One line a second (and the last), so a log stays readable.
        let second = p.elapsed.as_secs();
        if last_shown != Some(second) || p.bytes == p.total {
            last_shown = Some(second);
            println!(
                "  {} / {} bytes ({:.0}%), {}",
                p.bytes,
                p.total,
                100.0 * p.bytes as f64 / p.total.max(1) as f64,
                human_rate(p.rate())
            );
        }
    })?;
    println!(
        "uploaded {} bytes in {:.2} s ({}), {} writes, {} resent; server CRC32 {:08x} matches",
        report.bytes,
        report.elapsed.as_secs_f64(),
        human_rate(report.rate()),
        report.writes_sent,
        report.retransmits,
        report.crc32
    );
    let crc32 = ftp_crc32(bytes);
    Ok((client.into_link(), crc32, sha256, report.rate()))
}

/// Sends a ground station's heartbeat (once a second) until the companion's arrives.
fn wait_heartbeat(link: &mut Link, target: (u8, u8)) -> Result<()> {
    let start = Instant::now();
    let mut sent: Option<Instant> = None;
    while start.elapsed() < HEARTBEAT_TIMEOUT {
        if sent.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            sent = Some(Instant::now());
            link.send(&gcs_heartbeat());
        }
        for r in link.recv(Duration::from_millis(100)) {
            if from(&r) == target && matches!(r.message, MavMessage::HEARTBEAT(_)) {
                return Ok(());
            }
        }
    }
    bail!("timed out after {} s", HEARTBEAT_TIMEOUT.as_secs())
}

/// What a keyed link refused so far, for an error message ("" when nothing was).
fn refused_note(link: &Link) -> String {
    let r = link.refused();
    if r.total() == 0 {
        return String::new();
    }
    format!(
        "; refused {} frames (unsigned {}, bad signature {}, replayed {}, future {}, MAVLink 1 {}): the companion is not keyed with this key, or someone else is answering",
        r.total(),
        r.unsigned,
        r.bad_signature,
        r.replayed,
        r.future,
        r.mavlink1
    )
}

/// A ground control station's heartbeat.
fn gcs_heartbeat() -> MavMessage {
    let mut m = messages::heartbeat(MavState::MAV_STATE_ACTIVE);
    if let MavMessage::HEARTBEAT(h) = &mut m {
        h.mavtype = mavlink::dialects::ardupilotmega::MavType::MAV_TYPE_GCS;
    }
    m
}

/// The sender of a frame.
fn from(r: &hestia_mavlink::mavparse::Received) -> (u8, u8) {
    (
        u8::try_from(r.header.system_id).unwrap_or(0),
        r.header.component_id,
    )
}

/// Where a model command stands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    /// Not acknowledged yet: resent.
    Unanswered,
    /// IN_PROGRESS: the companion is at it.
    InProgress,
    /// The final answer came; its STATUSTEXT lines follow.
    Answered(MavResult),
}

/// Sends a model command and follows it to its final answer and the lines after it.
pub fn model_action(link: &mut Link, target: (u8, u8), action: ModelAction) -> Result<ModelAnswer> {
    let mut stage = Stage::Unanswered;
    let mut confirmation = 0u8;
    let mut last_send: Option<Instant> = None;
    let start = Instant::now();
    let mut answered_at = start;
    let mut lines: Vec<String> = Vec::new();
    loop {
        match stage {
            Stage::Unanswered if last_send.is_none_or(|t| t.elapsed() >= RESEND_EVERY) => {
                if confirmation >= COMMAND_TRIES {
                    bail!("{action:?}: no acknowledgement after {COMMAND_TRIES} tries");
                }
                link.send(&model_command(action, target, confirmation));
                confirmation += 1;
                last_send = Some(Instant::now());
            }
            Stage::Unanswered | Stage::InProgress => {
                if start.elapsed() > FINAL_TIMEOUT {
                    bail!(
                        "{action:?}: no final answer within {} s",
                        FINAL_TIMEOUT.as_secs()
                    );
                }
            }
            Stage::Answered(result) => {
                if let Some(answer) = answer(result, &lines) {
                    return Ok(answer);
                }
                if answered_at.elapsed() > LINES_TIMEOUT {
                    bail!(
                        "{action:?}: answered {result:?} but its status lines did not arrive: {lines:?}"
                    );
                }
            }
        }
        for r in link.recv(Duration::from_millis(50)) {
            if from(&r) != target {
                continue;
            }
            match (&r.message, stage) {
                (MavMessage::COMMAND_ACK(ack), Stage::Unanswered | Stage::InProgress)
                    if ack.command == MODEL_COMMAND && messages::ack_is_for(ack, link.ids()) =>
                {
                    if ack.result == MavResult::MAV_RESULT_IN_PROGRESS {
                        stage = Stage::InProgress;
                    } else {
                        stage = Stage::Answered(ack.result);
                        answered_at = Instant::now();
                    }
                }
                (MavMessage::STATUSTEXT(t), Stage::Answered(_)) => {
                    lines.push(t.text.to_str().unwrap_or("").to_string());
                }
                _ => {}
            }
        }
    }
}

/// The answer once the lines it needs are in: the model line and both SHA-256 halves
/// for ACCEPTED, the reason for anything else.
fn answer(result: MavResult, lines: &[String]) -> Option<ModelAnswer> {
    if result != MavResult::MAV_RESULT_ACCEPTED {
        let reason = lines.first().cloned()?;
        return Some(ModelAnswer::Refused(format!("{reason} ({result:?})")));
    }
    let half = |prefix: &str| lines.iter().find_map(|l| l.strip_prefix(prefix));
    let (a, b) = (half(SHA_LINE[0])?, half(SHA_LINE[1])?);
    let model = lines.iter().find(|l| l.starts_with("model "))?.clone();
    Some(ModelAnswer::Accepted {
        model,
        sha256: format!("{a}{b}"),
    })
}

/// Lower-case hex.
fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A rate in KiB/s or MiB/s.
fn human_rate(bytes_per_s: f64) -> String {
    if bytes_per_s >= 1024.0 * 1024.0 {
        format!("{:.2} MiB/s", bytes_per_s / (1024.0 * 1024.0))
    } else {
        format!("{:.1} KiB/s", bytes_per_s / 1024.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn answers_wait_for_their_lines() {
        let ok = MavResult::MAV_RESULT_ACCEPTED;
        let half_a = format!("{}{}", SHA_LINE[0], "ab".repeat(16));
        let half_b = format!("{}{}", SHA_LINE[1], "cd".repeat(16));
        assert_eq!(answer(ok, &lines(&["model m contract 2"])), None);
        assert_eq!(
            answer(ok, &lines(&["model m contract 2", &half_a, &half_b])),
            Some(ModelAnswer::Accepted {
                model: "model m contract 2".into(),
                sha256: format!("{}{}", "ab".repeat(16), "cd".repeat(16)),
            })
        );
        let denied = MavResult::MAV_RESULT_DENIED;
        assert_eq!(answer(denied, &[]), None);
        assert!(matches!(
            answer(denied, &lines(&["no upload with CRC32 00000001"])),
            Some(ModelAnswer::Refused(r)) if r.starts_with("no upload")
        ));
    }

    #[test]
    fn rates_read_as_people_say_them() {
        assert_eq!(human_rate(2048.0), "2.0 KiB/s");
        assert_eq!(human_rate(3.0 * 1024.0 * 1024.0), "3.00 MiB/s");
    }
}
