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

use foxglove::messages::{Log, PoseInFrame, RawImage, SceneUpdate, VoxelGrid as FoxgloveGrid};
use foxglove::{
    Channel, ChannelBuilder, Context, McapAttachment, McapWriter, McapWriterHandle,
    PartialMetadata, RawChannel,
};
use hestia_core::Vec3;

use super::cloud::MissionCloud;
use super::record::{CaptureRecord, ExactPose, Level, Record};
use super::schema::{self, timestamp};
use super::{RecorderSettings, Stamped, Status, shared};

/// Free disk is checked every this many records.
const DISK_CHECK_EVERY: u64 = 32;

struct MissionFile {
    _ctx: Arc<Context>,
    handle: McapWriterHandle<BufWriter<File>>,
    depth: Channel<RawImage>,
    gray: Channel<RawImage>,
    pose: Channel<PoseInFrame>,
    grid: Channel<FoxgloveGrid>,
    scene: Channel<SceneUpdate>,
    setpoint: Channel<PoseInFrame>,
    vehicle: Channel<PoseInFrame>,
    log: Channel<Log>,
    capture: Arc<RawChannel>,
    plan: Arc<RawChannel>,
    mavlink: Arc<RawChannel>,
    /// The capture positions so far (drawn with each plan).
    path: Vec<Vec3>,
    file: PathBuf,
    bytes: u64,
    records: u64,
}

impl MissionFile {
    fn create(
        path: &Path,
        metadata: &[(String, String)],
        model: Option<&Path>,
    ) -> Result<Self, String> {
        let ctx = Context::new();
        let handle = McapWriter::new()
            .context(&ctx)
            .create_new_buffered_file(path)
            .map_err(|e| format!("creating {}: {e}", path.display()))?;
        let meta: BTreeMap<String, String> = metadata.iter().cloned().collect();
        handle
            .write_metadata(schema::METADATA_NAME, meta)
            .map_err(|e| format!("writing metadata: {e}"))?;
        let mut bytes = 0;
        if let Some(model) = model {
            // A model that cannot be read is not attached; replay then needs --model.
            match std::fs::read(model) {
                Ok(data) => {
                    bytes += data.len() as u64;
                    handle
                        .attach(&McapAttachment {
                            log_time: 0,
                            create_time: 0,
                            name: schema::MODEL_ATTACHMENT.into(),
                            media_type: "application/onnx".into(),
                            data: data.into(),
                        })
                        .map_err(|e| format!("attaching the model: {e}"))?;
                }
                Err(e) => log::warn!("recorder: model {} not attached: {e}", model.display()),
            }
        }
        let raw = |topic: &str| {
            ChannelBuilder::new(topic)
                .context(&ctx)
                .message_encoding("json")
                .build_raw()
                .map_err(|e| format!("channel {topic}: {e}"))
        };
        Ok(Self {
            depth: ChannelBuilder::new(schema::DEPTH_TOPIC)
                .context(&ctx)
                .build(),
            gray: ChannelBuilder::new(schema::GRAY_TOPIC)
                .context(&ctx)
                .build(),
            pose: ChannelBuilder::new(schema::POSE_TOPIC)
                .context(&ctx)
                .build(),
            grid: ChannelBuilder::new(schema::GRID_TOPIC)
                .context(&ctx)
                .build(),
            scene: ChannelBuilder::new(schema::PLAN_SCENE_TOPIC)
                .context(&ctx)
                .build(),
            setpoint: ChannelBuilder::new(schema::SETPOINT_TOPIC)
                .context(&ctx)
                .build(),
            vehicle: ChannelBuilder::new(schema::VEHICLE_TOPIC)
                .context(&ctx)
                .build(),
            log: ChannelBuilder::new(schema::LOG_TOPIC).context(&ctx).build(),
            capture: raw(schema::CAPTURE_TOPIC)?,
            plan: raw(schema::PLAN_TOPIC)?,
            mavlink: raw(schema::MAVLINK_TOPIC)?,
            handle,
            _ctx: ctx,
            path: Vec::new(),
            file: path.to_path_buf(),
            bytes,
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
            Record::Capture {
                view,
                pose,
                frame,
                grid,
            } => {
                let (depth, gray) = schema::images(frame, stamp);
                let cells = schema::voxel_grid(grid, stamp);
                let exact = CaptureRecord {
                    view: *view,
                    seq: frame.seq,
                    timestamp_us: frame.timestamp_us,
                    pose: ExactPose::of(&pose.view),
                    rotation_bits: super::record::rotation_bits(pose),
                };
                let json = serde_json::to_vec(&exact).unwrap_or_default();
                self.bytes +=
                    (depth.data.len() + gray.data.len() + cells.data.len() + json.len()) as u64;
                self.depth.log_with_meta(&depth, meta);
                self.gray.log_with_meta(&gray, meta);
                self.pose
                    .log_with_meta(&schema::camera_pose(&pose.frame, stamp), meta);
                self.capture.log_with_meta(&json, meta);
                self.grid.log_with_meta(&cells, meta);
                self.path.push(pose.view.position);
                self.event(
                    t_ns,
                    Level::Info,
                    &format!("view {view} captured (frame {})", frame.seq),
                );
                // One chunk per view: a cut-off file keeps every whole view.
                if let Err(e) = self.handle.flush() {
                    log::warn!("recorder: flushing {}: {e}", self.file.display());
                }
            }
            Record::Plan(p) => {
                let json = serde_json::to_vec(p).unwrap_or_default();
                self.bytes += json.len() as u64;
                self.plan.log_with_meta(&json, meta);
                self.scene
                    .log_with_meta(&schema::plan_scene(p, &self.path, stamp), meta);
            }
            Record::Setpoint {
                position,
                yaw,
                vehicle,
                vehicle_yaw,
            } => {
                self.bytes += 2 * 64;
                self.setpoint
                    .log_with_meta(&schema::pose_in_frame(position, *yaw, 0.0, stamp), meta);
                self.vehicle.log_with_meta(
                    &schema::pose_in_frame(vehicle, *vehicle_yaw, 0.0, stamp),
                    meta,
                );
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
        self.log.log_with_meta(
            &schema::log(t_ns, level, text),
            PartialMetadata {
                log_time: Some(t_ns),
            },
        );
    }

    fn close(self) {
        let path = self.file.clone();
        match self.handle.close() {
            Ok(_) => log::info!("recording {} closed", path.display()),
            Err(e) => log::warn!("recorder: closing {}: {e}", path.display()),
        }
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
    // The mission's cloud and the recording it goes beside (kept when the recording
    // stops at its limits: the cloud goes on).
    let mut cloud: Option<(MissionCloud, PathBuf)> = None;
    let mut missions = 0u32;
    for Stamped { t_ns, record } in rx {
        match record {
            Record::MissionStart { metadata, model } => {
                if let Some(f) = file.take() {
                    f.close();
                }
                missions += 1;
                file = open(
                    &settings,
                    missions,
                    t_ns,
                    &metadata,
                    model.as_deref(),
                    &status,
                );
                cloud = settings
                    .cloud
                    .zip(file.as_ref())
                    .map(|(c, f)| (MissionCloud::new(c), f.file.clone()));
            }
            Record::MissionEnd { report } => {
                if let Some(mut f) = file.take() {
                    let line = format!("{}{report}", crate::report::RESULT_PREFIX);
                    f.event(t_ns, Level::Info, &line);
                    f.close();
                }
                if let Some((c, path)) = cloud.take()
                    && let Err(e) = c.write(&path)
                {
                    log::warn!("cloud: {e}");
                }
            }
            other => {
                if let (Some((c, _)), Record::Capture { pose, frame, .. }) = (&mut cloud, &other) {
                    c.add(&pose.frame, frame);
                }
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
    model: Option<&Path>,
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
            _ => MissionFile::create(&path, metadata, model),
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
