//! The learned `policy` planner: an ONNX hierarchical policy run by tract on the vehicle.
//!
//! The model is untrusted input. [`PolicyModel::from_bytes`] decodes the protobuf itself
//! (a truncated or corrupt file is a clear error), checks the metadata and the input
//! shapes against the core's observation contract, and only then lets tract build an
//! optimised plan, inside `catch_unwind` because tract can panic on a malformed
//! initializer (tract issue #2390). Each view: the core's candidate sampler draws the
//! flyable candidate viewpoints and their rows; grid tensor, pose vector, resized image and
//! candidate rows go through the core's contract into one run of the plan; the network's
//! head scores every candidate and the best one that does not repeat an earlier capture
//! wins (the guard). Non-finite outputs, inference errors and a candidate set the guard
//! refuses whole are planner errors;
//! [`PlannerWithFallback`](crate::fallback::PlannerWithFallback) turns them into a
//! `frontier` view and counts them.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::Arc;

use hestia_core::observation::{
    CANDIDATE_FEATURES, CANDIDATES, CONTRACT_VERSION, GRID_CHANNELS, INPUTS, KEY_CONTRACT_VERSION,
    KEY_GRID_SIZE, KEY_IMAGE_SIZE, OUTPUTS, ObservationBuffers, POSE_LEN, grid_tensor_len,
    write_observation,
};
use hestia_core::planner::{
    CandidateSampler, CandidateSet, PlanContext, PlanError, Planner, Viewpoint, check_viewpoint,
};
use prost::Message;
use thiserror::Error;
use tract_onnx::pb::{
    GraphProto, ModelProto, ValueInfoProto, tensor_shape_proto::dimension::Value as Dim, type_proto,
};
use tract_onnx::prelude::{
    Framework, InferenceModelExt, TValue, Tensor as TTensor, TypedRunnableModel, tvec,
};
use tract_onnx::tract_core::model::IntoRunnable as _;

mod upper_state;

/// Largest model file accepted (the Pi budget is 10 MB; leave headroom).
pub const MAX_MODEL_BYTES: usize = 64 << 20;
/// Most elements one initializer may declare: a whole largest file of f32s.
pub const MAX_TENSOR_ELEMENTS: u64 = (MAX_MODEL_BYTES / 4) as u64;

/// Why a model was refused or a run failed.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// The file could not be read.
    #[error("reading model {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is larger than [`MAX_MODEL_BYTES`].
    #[error("model is {0} bytes, more than the {MAX_MODEL_BYTES} accepted")]
    TooLarge(usize),
    /// An initializer declares more elements than [`MAX_TENSOR_ELEMENTS`] (or a negative
    /// or overflowing shape): building it would allocate past any model's size.
    #[error(
        "initializer {name:?} declares shape {dims:?}, more than {MAX_TENSOR_ELEMENTS} elements"
    )]
    TensorTooLarge {
        /// The initializer.
        name: String,
        /// Its declared shape.
        dims: Vec<i64>,
    },
    /// Not a decodable ONNX protobuf (truncated or corrupt).
    #[error("not a valid ONNX model (truncated or corrupt): {0}")]
    Decode(String),
    /// A required metadata entry is missing.
    #[error("model metadata lacks `{0}`; was it exported by `hestia export`/`hestia train`?")]
    MissingMetadata(&'static str),
    /// A metadata entry does not parse.
    #[error("model metadata `{key}` = {value:?} is not a number")]
    BadMetadata {
        /// Key.
        key: &'static str,
        /// Value found.
        value: String,
    },
    /// The model was trained on another observation contract.
    #[error("model uses observation contract v{model}, this program speaks v{expected}")]
    ContractVersion {
        /// The model's.
        model: u32,
        /// Ours.
        expected: u32,
    },
    /// The model's grid resolution differs from the planner's.
    #[error("model expects a {model}^3 grid, the planner has {expected}^3")]
    GridSize {
        /// The model's.
        model: usize,
        /// Ours.
        expected: usize,
    },
    /// An input or output is missing.
    #[error("model has no {kind} named `{name}`")]
    MissingTensor {
        /// `input` or `output`.
        kind: &'static str,
        /// Name.
        name: &'static str,
    },
    /// An input has the wrong shape or type.
    #[error("model input `{name}` is {got}, the contract needs f32 {expected:?}")]
    InputShape {
        /// Input name.
        name: &'static str,
        /// Expected shape.
        expected: Vec<usize>,
        /// What the model declares.
        got: String,
    },
    /// tract refused the model.
    #[error("tract could not build the model: {0}")]
    Tract(String),
    /// tract panicked on the model (a malformed file).
    #[error("tract panicked loading the model (malformed file): {0}")]
    Panicked(String),
    /// Inference failed.
    #[error("inference failed: {0}")]
    Inference(String),
    /// The model produced NaN or infinity.
    #[error("model output is not finite")]
    NotFinite,
}

/// What a model says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelInfo {
    /// Observation contract version.
    pub contract_version: u32,
    /// Grid resolution.
    pub grid_size: usize,
    /// Square image side.
    pub image_size: usize,
    /// All `metadata_props`, in file order (algorithm, data, steps, date, config...).
    pub metadata: Vec<(String, String)>,
}

impl ModelInfo {
    /// A metadata value.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// A loaded, checked, optimised policy.
#[derive(Debug, Clone)]
pub struct PolicyModel {
    plan: Arc<TypedRunnableModel>,
    info: ModelInfo,
}

fn meta_usize(m: &ModelProto, key: &'static str) -> Result<usize, PolicyError> {
    let v = m
        .metadata_props
        .iter()
        .find(|e| e.key == key)
        .ok_or(PolicyError::MissingMetadata(key))?;
    v.value
        .trim()
        .parse()
        .map_err(|_| PolicyError::BadMetadata {
            key,
            value: v.value.clone(),
        })
}

fn shape_of(v: &ValueInfoProto) -> Option<(i32, Vec<Option<i64>>)> {
    match v.r#type.as_ref()?.value.as_ref()? {
        type_proto::Value::TensorType(t) => Some((
            t.elem_type,
            t.shape
                .as_ref()?
                .dim
                .iter()
                .map(|d| match d.value {
                    Some(Dim::DimValue(n)) => Some(n),
                    _ => None,
                })
                .collect(),
        )),
    }
}

fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// The largest image side a model may declare: 4 MB of f32 (the camera sends 300 px).
pub const MAX_IMAGE_SIZE: usize = 1024;

/// The model's metadata, checked against the contract and a `grid`-resolution planner.
fn read_info(proto: &ModelProto, grid: usize) -> Result<ModelInfo, PolicyError> {
    let contract_version = meta_usize(proto, KEY_CONTRACT_VERSION)? as u32;
    if contract_version != CONTRACT_VERSION {
        return Err(PolicyError::ContractVersion {
            model: contract_version,
            expected: CONTRACT_VERSION,
        });
    }
    let grid_size = meta_usize(proto, KEY_GRID_SIZE)?;
    if grid_size != grid {
        return Err(PolicyError::GridSize {
            model: grid_size,
            expected: grid,
        });
    }
    let image_size = meta_usize(proto, KEY_IMAGE_SIZE)?;
    // Checked before anything is sized from it: its square is the image tensor's length.
    if image_size == 0 || image_size > MAX_IMAGE_SIZE {
        return Err(PolicyError::BadMetadata {
            key: KEY_IMAGE_SIZE,
            value: format!("{image_size} (1 to {MAX_IMAGE_SIZE})"),
        });
    }
    let metadata = proto
        .metadata_props
        .iter()
        .map(|e| (e.key.clone(), e.value.clone()))
        .collect();
    Ok(ModelInfo {
        contract_version,
        grid_size,
        image_size,
        metadata,
    })
}

/// The graph's inputs (initializers aside) are the contract's, in its order and shapes.
fn check_inputs(graph: &GraphProto, grid: usize, image_size: usize) -> Result<(), PolicyError> {
    let expected: [Vec<usize>; 4] = [
        vec![1, GRID_CHANNELS, grid, grid, grid],
        vec![1, 1, image_size, image_size],
        vec![1, POSE_LEN],
        vec![1, CANDIDATES, CANDIDATE_FEATURES],
    ];
    let initializers: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let inputs: Vec<&ValueInfoProto> = graph
        .input
        .iter()
        .filter(|v| !initializers.contains(&v.name.as_str()))
        .collect();
    if inputs.len() != INPUTS.len() {
        return Err(PolicyError::Decode(format!(
            "model has {} inputs, expected {INPUTS:?}",
            inputs.len()
        )));
    }
    for (i, (name, shape)) in INPUTS.iter().zip(&expected).enumerate() {
        let v = inputs
            .iter()
            .find(|v| v.name == *name)
            .ok_or(PolicyError::MissingTensor {
                kind: "input",
                name,
            })?;
        let want: Vec<Option<i64>> = shape.iter().map(|&d| Some(d as i64)).collect();
        let got = shape_of(v);
        // Inputs are fed in contract order; the file must list them the same way.
        let in_order = inputs[i].name == *name;
        if got.as_ref() != Some(&(1, want)) || !in_order {
            let got = match got {
                Some((t, dims)) => format!(
                    "type {t} {dims:?}{}",
                    if in_order { "" } else { " (out of order)" }
                ),
                None => "without a fixed shape".into(),
            };
            return Err(PolicyError::InputShape {
                name,
                expected: shape.clone(),
                got,
            });
        }
    }
    Ok(())
}

/// The graph's first outputs are the contract's, in its order.
fn check_outputs(graph: &GraphProto) -> Result<(), PolicyError> {
    if graph.output.len() != OUTPUTS.len() {
        return Err(PolicyError::Decode(format!(
            "model has {} outputs, expected {OUTPUTS:?}",
            graph.output.len()
        )));
    }
    for (i, name) in OUTPUTS.iter().enumerate() {
        if graph.output.get(i).map(|o| o.name.as_str()) != Some(*name) {
            return Err(PolicyError::MissingTensor {
                kind: "output",
                name,
            });
        }
    }
    Ok(())
}

/// Every initializer's declared size is sane, checked before tract allocates any (an
/// allocation failure aborts the process; no `catch_unwind` catches it).
fn check_initializers(graph: &GraphProto) -> Result<(), PolicyError> {
    for t in &graph.initializer {
        let elements = t.dims.iter().try_fold(1u64, |n, &d| {
            u64::try_from(d).ok().and_then(|d| n.checked_mul(d))
        });
        if elements.is_none_or(|n| n > MAX_TENSOR_ELEMENTS) {
            return Err(PolicyError::TensorTooLarge {
                name: t.name.clone(),
                dims: t.dims.clone(),
            });
        }
    }
    Ok(())
}

/// tract's optimised plan of a checked model, inside `catch_unwind` (tract can panic on
/// a malformed initializer).
fn build_plan(proto: &ModelProto) -> Result<Arc<TypedRunnableModel>, PolicyError> {
    let built = catch_unwind(AssertUnwindSafe(
        || -> tract_onnx::prelude::TractResult<_> {
            let model = tract_onnx::onnx().model_for_proto_model(proto)?;
            model.into_optimized()?.into_runnable()
        },
    ));
    // Optimising runs kernels too (constant folding).
    upper_state::clear();
    match built {
        Ok(Ok(plan)) => Ok(plan),
        Ok(Err(e)) => Err(PolicyError::Tract(format!("{e:#}"))),
        Err(p) => Err(PolicyError::Panicked(panic_message(p))),
    }
}

impl PolicyModel {
    /// Reads and checks a model file for a `grid`-resolution planner.
    pub fn load(path: &Path, grid: usize) -> Result<Self, PolicyError> {
        let io = |source| PolicyError::Io {
            path: path.display().to_string(),
            source,
        };
        let len = std::fs::metadata(path).map_err(io)?.len() as usize;
        if len > MAX_MODEL_BYTES {
            return Err(PolicyError::TooLarge(len));
        }
        Self::from_bytes(&std::fs::read(path).map_err(io)?, grid)
    }

    /// Checks and builds a model from its bytes for a `grid`-resolution planner.
    pub fn from_bytes(bytes: &[u8], grid: usize) -> Result<Self, PolicyError> {
        if bytes.len() > MAX_MODEL_BYTES {
            return Err(PolicyError::TooLarge(bytes.len()));
        }
        let proto = ModelProto::decode(bytes).map_err(|e| PolicyError::Decode(e.to_string()))?;
        let graph = proto
            .graph
            .as_ref()
            .ok_or_else(|| PolicyError::Decode("no graph".into()))?;
        let info = read_info(&proto, grid)?;
        check_inputs(graph, grid, info.image_size)?;
        check_outputs(graph)?;
        check_initializers(graph)?;
        let model = Self {
            plan: build_plan(&proto)?,
            info,
        };
        model.dry_run()?;
        Ok(model)
    }

    /// A dry run on a neutral observation: proves the plan runs end to end.
    fn dry_run(&self) -> Result<(), PolicyError> {
        let g = grid_tensor_len_dyn(self.info.grid_size);
        let s = self.info.image_size;
        self.run(
            &vec![0.0; g],
            &vec![0.0; s * s],
            &[0.0; POSE_LEN],
            &[0.0; CANDIDATES * CANDIDATE_FEATURES],
        )?;
        Ok(())
    }

    /// What the model says about itself.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// Multiply-adds one inference costs, as tract's optimised plan counts them (its ops'
    /// own cost model; `None` if an op's count is not a plain number): the work a
    /// slower CPU's inference time scales with.
    pub fn multiply_adds(&self) -> Option<u64> {
        use tract_onnx::tract_core::ops::Cost;
        let model = self.plan.model();
        let mut total = 0u64;
        for node in model.nodes() {
            let facts = model.node_input_facts(node.id).ok()?;
            for (cost, n) in node.op.cost(&facts).ok()? {
                if matches!(cost, Cost::FMA(_)) {
                    total += u64::try_from(n.to_i64().ok()?).ok()?;
                }
            }
        }
        Some(total)
    }

    /// One inference: the look-at in [0, 1]^3 and one score per candidate row.
    pub fn run(
        &self,
        grid: &[f32],
        image: &[f32],
        pose: &[f32; POSE_LEN],
        candidates: &[f32],
    ) -> Result<Inference, PolicyError> {
        let g = self.info.grid_size;
        let s = self.info.image_size;
        let inf = |e: tract_onnx::prelude::TractError| PolicyError::Inference(format!("{e:#}"));
        let inputs = tvec![
            TValue::from(TTensor::from_shape(&[1, GRID_CHANNELS, g, g, g], grid).map_err(inf)?),
            TValue::from(TTensor::from_shape(&[1, 1, s, s], image).map_err(inf)?),
            TValue::from(TTensor::from_shape(&[1, POSE_LEN], pose).map_err(inf)?),
            TValue::from(
                TTensor::from_shape(&[1, CANDIDATES, CANDIDATE_FEATURES], candidates)
                    .map_err(inf)?
            ),
        ];
        let out = catch_unwind(AssertUnwindSafe(|| self.plan.run(inputs)));
        upper_state::clear();
        let out = out
            .map_err(|p| PolicyError::Inference(panic_message(p)))?
            .map_err(inf)?;
        let output = |i: usize, len: usize| -> Result<Vec<f32>, PolicyError> {
            let t = out
                .get(i)
                .ok_or_else(|| PolicyError::Inference(format!("no output {i}")))?;
            let v: Vec<f32> = t
                .to_plain_array_view::<f32>()
                .map_err(inf)?
                .iter()
                .copied()
                .collect();
            if v.len() != len {
                return Err(PolicyError::Inference(format!(
                    "output {i} has {} values, expected {len}",
                    v.len()
                )));
            }
            if v.iter().all(|x| x.is_finite()) {
                Ok(v)
            } else {
                Err(PolicyError::NotFinite)
            }
        };
        let look = output(0, 3)?;
        let scores = output(1, CANDIDATES)?;
        Ok(Inference {
            look_at: [look[0], look[1], look[2]],
            scores: scores.try_into().map_err(|_| PolicyError::NotFinite)?,
        })
    }
}

/// What one inference gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Inference {
    /// The proposal net's look-at in [0, 1]^3 over the scene box.
    pub look_at: [f32; 3],
    /// One score per candidate row (padding rows' scores mean nothing).
    pub scores: [f32; CANDIDATES],
}

fn grid_tensor_len_dyn(g: usize) -> usize {
    GRID_CHANNELS * g * g * g
}

/// The `policy` planner for a `G`-grid.
#[derive(Debug, Clone)]
pub struct PolicyPlanner<const G: usize> {
    model: PolicyModel,
    sampler: CandidateSampler<G>,
    candidates: Box<CandidateSet>,
    grid_buf: Vec<f32>,
    image_buf: Vec<f32>,
    guarded: usize,
}

impl<const G: usize> PolicyPlanner<G> {
    /// A planner around a loaded model (its grid size must be `G`).
    pub fn new(model: PolicyModel) -> Result<Self, PolicyError> {
        if model.info.grid_size != G {
            return Err(PolicyError::GridSize {
                model: model.info.grid_size,
                expected: G,
            });
        }
        let s = model.info.image_size;
        Ok(Self {
            model,
            sampler: CandidateSampler::new(0),
            candidates: Box::default(),
            grid_buf: vec![0.0; grid_tensor_len::<G>()],
            image_buf: vec![0.0; s * s],
            guarded: 0,
        })
    }

    /// Loads and checks a model file.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        Self::new(PolicyModel::load(path, G)?)
    }

    /// The model.
    pub fn model(&self) -> &PolicyModel {
        &self.model
    }

    /// Samples this state's candidates (recording the capture at `ctx.pose`) and runs the
    /// network on them; the candidates are then in [`Self::candidates`].
    pub fn infer(&mut self, ctx: &PlanContext<'_, G>) -> Result<Inference, PlanError> {
        self.sampler.sample(ctx, &mut self.candidates)?;
        let s = self.model.info.image_size;
        let mut pose = [0.0; POSE_LEN];
        let out = ObservationBuffers {
            grid: &mut self.grid_buf,
            pose: &mut pose,
            image: &mut self.image_buf,
            image_width: s,
            image_height: s,
        };
        write_observation(
            ctx.grid,
            &ctx.pose,
            ctx.limits.max_height,
            &ctx.intrinsics,
            ctx.image,
            out,
        )
        .map_err(PlanError::failed)?;
        self.model
            .run(
                &self.grid_buf,
                &self.image_buf,
                &pose,
                self.candidates.flat(),
            )
            .map_err(|e| match e {
                PolicyError::NotFinite => PlanError::NotFinite,
                e => PlanError::failed(e),
            })
    }

    /// The candidates of the last [`Self::infer`].
    pub fn candidates(&self) -> &CandidateSet {
        &self.candidates
    }
}

impl<const G: usize> Planner<G> for PolicyPlanner<G> {
    fn name(&self) -> &'static str {
        "policy"
    }

    fn guarded(&self) -> usize {
        self.guarded
    }

    fn considered(&self) -> &[Viewpoint] {
        &self.candidates.views
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let inference = self.infer(ctx)?;
        let choice = self
            .sampler
            .choose(&self.candidates, &inference.scores)
            .ok_or_else(|| PlanError::failed("every candidate repeats an earlier view"))?;
        if choice.guarded {
            self.guarded += 1;
        }
        check_viewpoint(ctx, choice.view)
    }

    fn reset(&mut self, seed: u64) {
        self.sampler.reset(seed);
    }
}

#[cfg(test)]
mod golden;
