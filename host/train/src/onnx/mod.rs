//! ONNX export of the hierarchical policy, written with tract-onnx's protobuf types.
//!
//! burn cannot export ONNX, so the graph is emitted by hand, layer by layer, from the
//! trained weights: batch-norm (running statistics) folded into each convolution,
//! attention as Conv/MatMul/Softmax/Transpose/Reshape, look-at feature sampling as 5-D
//! `GridSample` (trilinear, `align_corners = 1`; the look-at's (x, y, z) is reversed into
//! GridSample's (W, H, D) order so it indexes the grid's own axes). Opset 17: tract and
//! onnxruntime both run 5-D GridSample there, and `onnx.checker` accepts it.
//!
//! Inputs `grid` `[1, 10, G, G, G]`, `image` `[1, 1, h, w]`, `pose` `[1, 6]`,
//! `candidates` `[1, K, F]`; outputs `look_at` `[1, 3]` in [0, 1] (the mean) and `scores`
//! `[1, K]`, one per candidate row (contract v2).

mod fold;
mod graph;

use burn::prelude::*;
use hestia_core::observation::{
    CANDIDATE_FEATURES, CANDIDATES, CONTRACT_VERSION, GRID_CHANNELS, INPUT_CANDIDATES, INPUT_GRID,
    INPUT_IMAGE, INPUT_POSE, KEY_CONTRACT_VERSION, KEY_GRID_SIZE, KEY_IMAGE_SIZE, OUTPUT_LOOK_AT,
    OUTPUT_SCORES, POSE_LEN,
};
use prost::Message;
use thiserror::Error;
use tract_onnx::pb::ModelProto;

use crate::config::PolicyConfig;
use crate::model::PolicyNet;

use graph::attr_i;
pub use graph::{GraphBuilder, value_info};

/// The opset the exporter writes.
pub const OPSET: i64 = 17;
/// IR version matching [`OPSET`].
pub const IR_VERSION: i64 = 8;

/// Metadata keys every exported model carries besides the contract's own
/// (`hestia_core::observation::KEY_CONTRACT_VERSION`, `KEY_GRID_SIZE`, `KEY_IMAGE_SIZE`,
/// which the onboard loader checks); values are strings.
pub mod keys {
    /// Training algorithm (`rank`, `ppo`, `none`).
    pub const ALGORITHM: &str = "hestia.algorithm";
    /// Training data (scene source).
    pub const DATA: &str = "hestia.data";
    /// Training steps (environment samples).
    pub const STEPS: &str = "hestia.steps";
    /// Export date (UTC, RFC 3339).
    pub const DATE: &str = "hestia.date";
    /// The network's widths, as the JSON of `PolicyConfig`.
    pub const CONFIG: &str = "hestia.config";
}

/// How the model was made, for its metadata.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportInfo {
    /// Training algorithm.
    pub algorithm: String,
    /// Training data.
    pub data: String,
    /// Environment samples seen in training.
    pub steps: u64,
    /// Date (UTC).
    pub date: String,
}

impl ExportInfo {
    /// Info for an untrained network, dated now.
    pub fn untrained() -> Self {
        Self {
            algorithm: "none".into(),
            data: "none".into(),
            steps: 0,
            date: utc_now(),
        }
    }
}

/// Why a model could not be exported.
#[derive(Debug, Error)]
pub enum ExportError {
    /// A weight tensor could not be read back.
    #[error("reading weights: {0}")]
    Weights(String),
    /// The configuration is not usable.
    #[error("invalid policy config: {0}")]
    Config(String),
}

/// The current time as RFC 3339 UTC, to the second (no date crate needed).
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil-from-days (H. Hinnant), proleptic Gregorian.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

pub(crate) fn floats<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, ExportError> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| ExportError::Weights(format!("{e:?}")))
}

/// Builds the whole policy graph.
pub fn policy_model(
    net: &PolicyNet,
    cfg: &PolicyConfig,
    info: &ExportInfo,
) -> Result<ModelProto, ExportError> {
    cfg.validate().map_err(ExportError::Config)?;
    let g = cfg.grid;
    let s = cfg.image_size;
    let [_, _, l3] = cfg.grid_levels();
    let mut b = GraphBuilder::default();

    // The first 3-D level of both stacks, as one convolution.
    let (first_proposal, first_view) = b.conv_bn3_shared(
        INPUT_GRID,
        &net.proposal.levels[0],
        &net.view.levels[0],
        Some(g),
    )?;

    // Proposal net -> look-at mean.
    let mut x = first_proposal;
    for l in &net.proposal.levels[1..] {
        x = b.conv_bn3(&x, l)?;
    }
    let x = b.attention(&x, &net.attention, l3)?;
    let x = b.node("Flatten", &[&x], vec![attr_i("axis", 1)], None);
    let mean = b.linear(&x, &net.proposal_head)?;
    let look_at = b.node("Sigmoid", &[&mean], vec![], Some(OUTPUT_LOOK_AT));

    // Grid encoder sampled at the look-at.
    let grid = b.sample_grid(&look_at);
    let mut x = first_view;
    let mut view = vec![b.sample(&x, &grid)];
    for l in &net.view.levels[1..] {
        x = b.conv_bn3(&x, l)?;
        view.push(b.sample(&x, &grid));
    }

    // Image encoder: convs, global average pool, linear.
    let mut y = INPUT_IMAGE.to_owned();
    for l in &net.image {
        y = b.conv_bn2(&y, l)?;
    }
    let y = b.node("GlobalAveragePool", &[&y], vec![], None);
    let y = b.node("Flatten", &[&y], vec![attr_i("axis", 1)], None);
    let y = b.linear(&y, &net.image_fc)?;
    let img = b.leaky(&y, net.slope);

    // Fusion and policy head.
    let mut parts: Vec<&str> = vec![INPUT_POSE, &img];
    parts.extend(view.iter().map(String::as_str));
    let f = b.node("Concat", &parts, vec![attr_i("axis", 1)], None);
    let f = b.linear(&f, &net.fuse)?;
    let f = b.leaky(&f, net.slope);
    b.score_head(&f, INPUT_CANDIDATES, &net.score, CANDIDATES, OUTPUT_SCORES)?;

    let config_json = serde_json::to_string(cfg).map_err(|e| ExportError::Config(e.to_string()))?;
    let metadata = vec![
        (KEY_CONTRACT_VERSION.into(), CONTRACT_VERSION.to_string()),
        (KEY_GRID_SIZE.into(), g.to_string()),
        (KEY_IMAGE_SIZE.into(), s.to_string()),
        (keys::ALGORITHM.into(), info.algorithm.clone()),
        (keys::DATA.into(), info.data.clone()),
        (keys::STEPS.into(), info.steps.to_string()),
        (keys::DATE.into(), info.date.clone()),
        (keys::CONFIG.into(), config_json),
    ];
    Ok(b.finish(
        vec![
            value_info(INPUT_GRID, &[1, GRID_CHANNELS, g, g, g]),
            value_info(INPUT_IMAGE, &[1, 1, s, s]),
            value_info(INPUT_POSE, &[1, POSE_LEN]),
            value_info(INPUT_CANDIDATES, &[1, CANDIDATES, CANDIDATE_FEATURES]),
        ],
        vec![
            value_info(OUTPUT_LOOK_AT, &[1, 3]),
            value_info(OUTPUT_SCORES, &[1, CANDIDATES]),
        ],
        metadata,
    ))
}

/// The metadata value `key` of an ONNX file's bytes (`None`: no such entry or not ONNX).
pub fn metadata(bytes: &[u8], key: &str) -> Option<String> {
    ModelProto::decode(bytes)
        .ok()?
        .metadata_props
        .into_iter()
        .find(|e| e.key == key)
        .map(|e| e.value)
}

/// The exported policy as ONNX bytes.
pub fn export_policy(
    net: &PolicyNet,
    cfg: &PolicyConfig,
    info: &ExportInfo,
) -> Result<Vec<u8>, ExportError> {
    Ok(policy_model(net, cfg, info)?.encode_to_vec())
}
