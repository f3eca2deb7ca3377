//! Reading a recording back (`hestia replay`): its metadata, the attached model, and the
//! captures and planning rounds in the order they were recorded. A file cut off by a
//! power loss or `kill -9` yields every whole chunk before the cut, and says where it
//! stopped.

use std::collections::{BTreeMap, HashMap};

use foxglove::messages::{Log, RawImage, VoxelGrid as FoxgloveGrid};
use mcap::read::{LinearReader, Options};
use mcap::records::Record as McapRecord;
use prost::Message as _;
use thiserror::Error;

use super::record::{CaptureRecord, PlanRecord};
use super::schema;
use crate::camera_source::DepthFrame;

/// A recording that cannot be read at all.
#[derive(Debug, Error)]
pub enum ReadError {
    /// Not an MCAP file (or cut off before its first record).
    #[error("not an MCAP recording: {0}")]
    NotMcap(String),
    /// No `hestia` metadata: not a Hestia recording, or cut off before it.
    #[error("no `hestia` metadata record: not a Hestia flight recording")]
    NoMetadata,
    /// A message of a known topic that does not decode.
    #[error("{topic} message {index}: {why}")]
    BadMessage {
        /// Its topic.
        topic: &'static str,
        /// Its place among that topic's messages (from 0).
        index: usize,
        /// What is wrong.
        why: String,
    },
}

/// One capture as recorded: its exact fusion inputs, the frame, the grid after it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedCapture {
    /// The exact pose and the frame's identity.
    pub capture: CaptureRecord,
    /// The frame as fused.
    pub frame: DepthFrame,
    /// The grid's cells after fusing it ([`schema::grid_cells`]'s layout).
    pub grid: Vec<u8>,
}

/// One step of the mission, in recorded order.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// A frame fused.
    Capture(Box<RecordedCapture>),
    /// A planning round.
    Plan(PlanRecord),
}

/// A recording, as far as it could be read.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The `hestia` metadata record (config, contract version, planner, model SHA-256).
    pub metadata: BTreeMap<String, String>,
    /// The model the planner loaded (when attached).
    pub model: Option<Vec<u8>>,
    /// Captures and plans in the order they happened.
    pub steps: Vec<Step>,
    /// Events (`/log`), in order.
    pub events: Vec<String>,
    /// The `HESTIA_RESULT` JSON, when the mission's end was recorded.
    pub result: Option<String>,
    /// Why reading stopped before the file's end (`None`: the file is whole).
    pub truncated: Option<String>,
    /// The captures left out by [`Recording::parse_skipping`], each with why.
    pub skipped: Vec<String>,
}

impl Recording {
    /// Reads `bytes` (a whole or cut-off recording); a message that does not decode is an
    /// error.
    pub fn parse(bytes: &[u8]) -> Result<Self, ReadError> {
        Self::read(bytes, false)
    }

    /// Reads `bytes` as [`Recording::parse`] does, except that a capture with a message
    /// that does not decode is left out and said in [`Recording::skipped`] (a
    /// reconstruction uses every frame it can; a replay must not).
    pub fn parse_skipping(bytes: &[u8]) -> Result<Self, ReadError> {
        Self::read(bytes, true)
    }

    fn read(bytes: &[u8], skipping: bool) -> Result<Self, ReadError> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(ReadError::NotMcap(
                "it does not start with MCAP's magic".into(),
            ));
        }
        let options = Options::IgnoreEndMagic.into();
        let mut out = Recording::default();
        let records = LinearReader::new_with_options(bytes, options)
            .map_err(|e| ReadError::NotMcap(e.to_string()))?;
        for r in records {
            match r {
                Ok(McapRecord::Metadata(m)) if m.name == schema::METADATA_NAME => {
                    out.metadata = m.metadata;
                }
                Ok(McapRecord::Attachment { header, data, .. })
                    if header.name == schema::MODEL_ATTACHMENT =>
                {
                    out.model = Some(data.into_owned());
                }
                Ok(_) => {}
                Err(e) => {
                    out.truncated = Some(e.to_string());
                    break;
                }
            }
        }
        if out.metadata.is_empty() {
            return Err(ReadError::NoMetadata);
        }
        let messages = mcap::MessageStream::new_with_options(bytes, options)
            .map_err(|e| ReadError::NotMcap(e.to_string()))?;
        let mut pending = Pending::default();
        for m in messages {
            match m {
                Ok(m) => {
                    let topic = m.channel.topic.as_str();
                    let capture = Pending::is_capture(topic);
                    // The rest of a capture already skipped, up to its last message.
                    if skipping && pending.broken && capture {
                        if topic == schema::GRID_TOPIC {
                            pending.broken = false;
                            pending.drop_capture();
                        }
                        continue;
                    }
                    match pending.take(topic, &m.data, &mut out) {
                        Err(e) if skipping && capture => {
                            out.skipped.push(e.to_string());
                            pending.drop_capture();
                            pending.broken = topic != schema::GRID_TOPIC;
                        }
                        r => r?,
                    }
                }
                Err(e) => {
                    out.truncated.get_or_insert(e.to_string());
                    break;
                }
            }
        }
        Ok(out)
    }

    /// The captures, in order.
    pub fn captures(&self) -> impl Iterator<Item = &RecordedCapture> {
        self.steps.iter().filter_map(|s| match s {
            Step::Capture(c) => Some(c.as_ref()),
            Step::Plan(_) => None,
        })
    }

    /// The planning rounds, in order.
    pub fn plans(&self) -> impl Iterator<Item = &PlanRecord> {
        self.steps.iter().filter_map(|s| match s {
            Step::Plan(p) => Some(p),
            Step::Capture(_) => None,
        })
    }

    /// A metadata value.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }
}

/// A capture's messages until its last (the grid) arrives.
#[derive(Default)]
struct Pending {
    depth: Option<RawImage>,
    gray: Option<RawImage>,
    capture: Option<CaptureRecord>,
    /// A message of the capture being assembled did not decode (when skipping).
    broken: bool,
    /// Messages seen per topic (for error messages).
    seen: HashMap<&'static str, usize>,
}

fn decoded<T>(
    topic: &'static str,
    index: usize,
    r: Result<T, impl std::fmt::Display>,
) -> Result<T, ReadError> {
    r.map_err(|e| ReadError::BadMessage {
        topic,
        index,
        why: e.to_string(),
    })
}

impl Pending {
    /// `topic` is one of a capture's.
    fn is_capture(topic: &str) -> bool {
        [
            schema::DEPTH_TOPIC,
            schema::GRAY_TOPIC,
            schema::CAPTURE_TOPIC,
            schema::GRID_TOPIC,
        ]
        .contains(&topic)
    }

    /// Forgets the capture being assembled.
    fn drop_capture(&mut self) {
        self.depth = None;
        self.gray = None;
        self.capture = None;
    }

    fn take(&mut self, topic: &str, data: &[u8], out: &mut Recording) -> Result<(), ReadError> {
        let topics = [
            schema::DEPTH_TOPIC,
            schema::GRAY_TOPIC,
            schema::CAPTURE_TOPIC,
            schema::GRID_TOPIC,
            schema::PLAN_TOPIC,
            schema::LOG_TOPIC,
        ];
        let Some(topic) = topics.into_iter().find(|t| *t == topic) else {
            return Ok(());
        };
        let index = {
            let n = self.seen.entry(topic).or_default();
            *n += 1;
            *n - 1
        };
        match topic {
            schema::DEPTH_TOPIC => {
                self.depth = Some(decoded(topic, index, RawImage::decode(data))?)
            }
            schema::GRAY_TOPIC => self.gray = Some(decoded(topic, index, RawImage::decode(data))?),
            schema::CAPTURE_TOPIC => {
                self.capture = Some(decoded(topic, index, serde_json::from_slice(data))?);
            }
            schema::GRID_TOPIC => {
                let grid = decoded(topic, index, FoxgloveGrid::decode(data))?;
                let (Some(depth), Some(gray), Some(capture)) =
                    (self.depth.take(), self.gray.take(), self.capture.take())
                else {
                    return decoded(topic, index, Err("a grid without its capture"));
                };
                let frame = schema::frame_of(&depth, &gray, capture.seq, capture.timestamp_us);
                let frame = decoded(
                    topic,
                    index,
                    frame.ok_or("the capture's depth and gray images disagree"),
                )?;
                out.steps.push(Step::Capture(Box::new(RecordedCapture {
                    capture,
                    frame,
                    grid: grid.data.to_vec(),
                })));
            }
            schema::PLAN_TOPIC => {
                out.steps.push(Step::Plan(decoded(
                    topic,
                    index,
                    serde_json::from_slice(data),
                )?));
            }
            _ => {
                let log = decoded(topic, index, Log::decode(data))?;
                match log.message.strip_prefix(crate::report::RESULT_PREFIX) {
                    Some(json) => out.result = Some(json.to_string()),
                    None => out.events.push(log.message),
                }
            }
        }
        Ok(())
    }
}
