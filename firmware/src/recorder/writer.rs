//! The recorder's thread: one MCAP file per mission, written with the `foxglove` crate in
//! Foxglove's well-known protobuf schemas, so Foxglove shows it without configuration.
//! Chunks are closed after each capture, so a file cut off by a power loss or `kill -9`
//! is readable up to its last view.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::Receiver;

use foxglove::bytes::Bytes;
use foxglove::messages::{Log, PoseInFrame, RawImage, Timestamp};
use foxglove::{
    Channel, ChannelBuilder, Context, McapWriter, McapWriterHandle, PartialMetadata, RawChannel,
};
use hestia_core::CameraPose;

use super::record::{Level, Record};
use super::{RecorderSettings, Stamped, Status, shared};

/// Topics (one per channel).
pub const DEPTH_TOPIC: &str = "/camera/depth";
/// The gray image of each capture.
pub const GRAY_TOPIC: &str = "/camera/gray";
/// The camera pose each capture was fused at.
pub const POSE_TOPIC: &str = "/camera/pose";
/// Each plan's exact values (JSON).
pub const PLAN_TOPIC: &str = "/planner/plan";
/// Every MAVLink datagram in and out (JSON: direction and hex bytes).
pub const MAVLINK_TOPIC: &str = "/mavlink";
/// Events, failsafes and errors.
pub const LOG_TOPIC: &str = "/log";
/// The scene frame every pose is in (ENU metres).
pub const SCENE_FRAME: &str = "scene";

/// Free disk is checked every this many records.
const DISK_CHECK_EVERY: u64 = 32;

struct MissionFile {
    _ctx: Arc<Context>,
    handle: McapWriterHandle<BufWriter<File>>,
    depth: Channel<RawImage>,
    gray: Channel<RawImage>,
    pose: Channel<PoseInFrame>,
    log: Channel<Log>,
    plan: Arc<RawChannel>,
    mavlink: Arc<RawChannel>,
    path: PathBuf,
    bytes: u64,
    records: u64,
}

impl MissionFile {
    fn create(path: &Path, metadata: &[(String, String)]) -> Result<Self, String> {
        let ctx = Context::new();
        let handle = McapWriter::new()
            .context(&ctx)
            .create_new_buffered_file(path)
            .map_err(|e| format!("creating {}: {e}", path.display()))?;
        let meta: BTreeMap<String, String> = metadata.iter().cloned().collect();
        handle
            .write_metadata("hestia", meta)
            .map_err(|e| format!("writing metadata: {e}"))?;
        let raw = |topic: &str| {
            ChannelBuilder::new(topic)
                .context(&ctx)
                .message_encoding("json")
                .build_raw()
                .map_err(|e| format!("channel {topic}: {e}"))
        };
        Ok(Self {
            depth: ChannelBuilder::new(DEPTH_TOPIC).context(&ctx).build(),
            gray: ChannelBuilder::new(GRAY_TOPIC).context(&ctx).build(),
            pose: ChannelBuilder::new(POSE_TOPIC).context(&ctx).build(),
            log: ChannelBuilder::new(LOG_TOPIC).context(&ctx).build(),
            plan: raw(PLAN_TOPIC)?,
            mavlink: raw(MAVLINK_TOPIC)?,
            handle,
            _ctx: ctx,
            path: path.to_path_buf(),
            bytes: 0,
            records: 0,
        })
    }

    fn write(&mut self, t_ns: u64, record: &Record) {
        let meta = PartialMetadata {
            log_time: Some(t_ns),
        };
        let stamp = timestamp(t_ns);
        self.records += 1;
        match record {
            Record::Capture { view, pose, frame } => {
                let depth: Vec<u8> = frame.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
                self.bytes += (depth.len() + frame.gray.len()) as u64;
                let image = |encoding: &str, step: u32, data: Vec<u8>| RawImage {
                    timestamp: Some(stamp),
                    frame_id: "camera".into(),
                    width: frame.width,
                    height: frame.height,
                    encoding: encoding.into(),
                    step,
                    data: Bytes::from(data),
                };
                self.depth
                    .log_with_meta(&image("32FC1", frame.width * 4, depth), meta);
                self.gray
                    .log_with_meta(&image("mono8", frame.width, frame.gray.clone()), meta);
                self.pose.log_with_meta(&pose_in_frame(pose, stamp), meta);
                self.event(
                    t_ns,
                    Level::Info,
                    &format!("view {view} captured (frame {})", frame.seq),
                );
                // One chunk per view: a cut-off file keeps every whole view.
                if let Err(e) = self.handle.flush() {
                    log::warn!("recorder: flushing {}: {e}", self.path.display());
                }
            }
            Record::Plan(p) => {
                let json = serde_json::to_vec(p).unwrap_or_default();
                self.bytes += json.len() as u64;
                self.plan.log_with_meta(&json, meta);
            }
            Record::Event { level, text } => self.event(t_ns, *level, text),
            Record::Mavlink { inbound, bytes } => {
                let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
                let json = serde_json::json!({ "inbound": inbound, "bytes": hex }).to_string();
                self.bytes += json.len() as u64;
                self.mavlink.log_with_meta(json.as_bytes(), meta);
            }
            Record::MissionStart { .. } | Record::MissionEnd { .. } => {}
        }
    }

    fn event(&mut self, t_ns: u64, level: Level, text: &str) {
        self.bytes += text.len() as u64;
        let level = match level {
            Level::Info => 2,
            Level::Warning => 3,
            Level::Error => 4,
        };
        let log = Log {
            timestamp: Some(timestamp(t_ns)),
            level,
            message: text.into(),
            name: "hestia-firmware".into(),
            file: String::new(),
            line: 0,
        };
        self.log.log_with_meta(
            &log,
            PartialMetadata {
                log_time: Some(t_ns),
            },
        );
    }

    fn close(self) {
        let path = self.path.clone();
        match self.handle.close() {
            Ok(_) => log::info!("recording {} closed", path.display()),
            Err(e) => log::warn!("recorder: closing {}: {e}", path.display()),
        }
    }
}

fn timestamp(t_ns: u64) -> Timestamp {
    Timestamp::new((t_ns / 1_000_000_000) as u32, (t_ns % 1_000_000_000) as u32)
}

/// The camera body pose: yaw about z, then pitch (positive down) about y.
fn pose_in_frame(p: &CameraPose, stamp: Timestamp) -> PoseInFrame {
    use foxglove::messages::{Pose, Quaternion, Vector3};
    let (sz, cz) = (f64::from(p.yaw) / 2.0).sin_cos();
    let (sp, cp) = (f64::from(p.pitch) / 2.0).sin_cos();
    PoseInFrame {
        timestamp: Some(stamp),
        frame_id: SCENE_FRAME.into(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: f64::from(p.position.x),
                y: f64::from(p.position.y),
                z: f64::from(p.position.z),
            }),
            orientation: Some(Quaternion {
                x: -sz * sp,
                y: cz * sp,
                z: sz * cp,
                w: cz * cp,
            }),
        }),
    }
}

/// Free bytes for an unprivileged writer on the file system holding `dir`.
fn free_bytes(dir: &Path) -> Option<u64> {
    let s = rustix::fs::statvfs(dir).ok()?;
    Some(s.f_bavail.saturating_mul(s.f_frsize))
}

/// The thread's body: until the sender goes away.
pub(super) fn run(rx: Receiver<Stamped>, settings: RecorderSettings, status: shared::Status) {
    let mut file: Option<MissionFile> = None;
    let mut missions = 0u32;
    for Stamped { t_ns, record } in rx {
        match record {
            Record::MissionStart { metadata } => {
                if let Some(f) = file.take() {
                    f.close();
                }
                missions += 1;
                file = open(&settings, missions, t_ns, &metadata, &status);
            }
            Record::MissionEnd { report } => {
                if let Some(mut f) = file.take() {
                    f.event(t_ns, Level::Info, &format!("HESTIA_RESULT {report}"));
                    f.close();
                }
            }
            other => {
                let Some(f) = &mut file else { continue };
                f.write(t_ns, &other);
                status.set_bytes(f.bytes);
                if let Some(why) = over_limits(f, &settings) {
                    log::warn!("recording stopped ({why}); the mission flies on");
                    f.event(t_ns, Level::Warning, &format!("recording stopped: {why}"));
                    status.set(Status::Stopped(why));
                    if let Some(f) = file.take() {
                        f.close();
                    }
                }
            }
        }
    }
    if let Some(f) = file.take() {
        f.close();
    }
}

fn open(
    settings: &RecorderSettings,
    n: u32,
    t_ns: u64,
    metadata: &[(String, String)],
    status: &shared::Status,
) -> Option<MissionFile> {
    let name = format!("mission-{}-{n}.mcap", t_ns / 1_000_000_000);
    let path = settings.directory.join(name);
    let result = std::fs::create_dir_all(&settings.directory)
        .map_err(|e| format!("creating {}: {e}", settings.directory.display()))
        .and_then(|()| match free_bytes(&settings.directory) {
            Some(free) if free < settings.min_free_bytes => Err(format!(
                "{} MiB free, under the {} MiB floor",
                free >> 20,
                settings.min_free_bytes >> 20
            )),
            _ => MissionFile::create(&path, metadata),
        });
    match result {
        Ok(f) => {
            log::info!("recording to {}", path.display());
            status.set(Status::Recording(path));
            Some(f)
        }
        Err(why) => {
            log::warn!("not recording this mission: {why}");
            status.set(Status::Stopped(why));
            None
        }
    }
}

fn over_limits(f: &MissionFile, settings: &RecorderSettings) -> Option<String> {
    if f.bytes > settings.max_bytes {
        return Some(format!("{} MiB size cap reached", settings.max_bytes >> 20));
    }
    if f.records.is_multiple_of(DISK_CHECK_EVERY)
        && let Some(free) = free_bytes(&settings.directory)
        && free < settings.min_free_bytes
    {
        return Some(format!(
            "{} MiB free, under the {} MiB floor",
            free >> 20,
            settings.min_free_bytes >> 20
        ));
    }
    None
}
