//! Helpers shared by the golden tests, the export command and the trainer's checks:
//! random inputs, non-trivial batch-norm statistics, and running exported bytes in tract.

use burn::module::{Param, RunningState};
use burn::nn::BatchNorm;
use burn::prelude::*;
use burn::tensor::Distribution;
use tract_onnx::prelude::{Framework, InferenceModelExt, TValue, Tensor as TTensor, tvec};
use tract_onnx::tract_core::model::IntoRunnable as _;

use crate::model::PolicyNet;
use crate::onnx::{ExportError, floats};

/// Gives a batch-norm random affine parameters and running statistics, so folding is
/// really exercised (fresh layers have the identity statistics).
pub fn perturb_bn(bn: &mut BatchNorm, d: &Device) {
    let n = bn.gamma.val().dims()[0];
    bn.gamma = Param::from_tensor(Tensor::random([n], Distribution::Uniform(0.5, 1.5), d));
    bn.beta = Param::from_tensor(Tensor::random([n], Distribution::Normal(0.0, 0.3), d));
    bn.running_mean = RunningState::new(Tensor::random([n], Distribution::Normal(0.0, 0.3), d));
    bn.running_var = RunningState::new(Tensor::random([n], Distribution::Uniform(0.5, 2.0), d));
}

/// Perturbs every batch-norm of the network and opens the attention gate.
pub fn perturb_net(net: &mut PolicyNet, d: &Device) {
    for l in net
        .proposal
        .levels
        .iter_mut()
        .chain(net.view.levels.iter_mut())
    {
        perturb_bn(&mut l.bn, d);
    }
    for l in &mut net.image {
        perturb_bn(&mut l.bn, d);
    }
    perturb_bn(&mut net.attention.bn, d);
    net.attention.gamma = Param::from_tensor(Tensor::from_floats([0.8], d));
}

/// Uniform random tensor and its values.
pub fn random<const D: usize>(
    shape: [usize; D],
    lo: f64,
    hi: f64,
    d: &Device,
) -> (Tensor<D>, Vec<f32>) {
    let t = Tensor::<D>::random(shape, Distribution::Uniform(lo, hi), d);
    let v = values(t.clone());
    (t, v)
}

/// A random grid tensor with the contract's layout `[1, 10, g, g, g]`: occupancy uniform
/// in [-1, 1], face bits 0 or 1, the contract's positional encoding (the exporter folds
/// that constant into the first layer, so a golden input must carry it).
pub fn random_grid(g: usize, d: &Device) -> (Tensor<5>, Vec<f32>) {
    let mut v = crate::buffer::empty_grid_tensor(g).expect("the contract's grid size");
    let n = g * g * g;
    let occ = values(Tensor::<1>::random(
        [n],
        Distribution::Uniform(-1.0, 1.0),
        d,
    ));
    let bits = values(Tensor::<1>::random(
        [6 * n],
        Distribution::Uniform(0.0, 1.0),
        d,
    ));
    v[..n].copy_from_slice(&occ);
    for (dst, b) in v[4 * n..].iter_mut().zip(bits) {
        *dst = if b < 0.5 { 0.0 } else { 1.0 };
    }
    let t = Tensor::from_data(TensorData::new(v.clone(), [1, 10, g, g, g]), d);
    (t, v)
}

/// A tensor's values as f32.
pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    floats(t).unwrap_or_else(|e: ExportError| panic!("{e}"))
}

/// Runs ONNX bytes in tract (optimised plan) on `(shape, values)` inputs.
pub fn run_tract(
    bytes: &[u8],
    inputs: &[(Vec<usize>, Vec<f32>)],
) -> anyhow_like::Result<Vec<Vec<f32>>> {
    let model = tract_onnx::onnx()
        .model_for_read(&mut &bytes[..])?
        .into_optimized()?
        .into_runnable()?;
    let mut ins = tvec![];
    for (shape, v) in inputs {
        ins.push(TValue::from(TTensor::from_shape(shape, v)?));
    }
    let outs = model.run(ins)?;
    outs.iter()
        .map(|t| Ok(t.to_plain_array_view::<f32>()?.iter().copied().collect()))
        .collect()
}

/// Largest absolute difference.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// tract's error type, re-exported so callers need not name it.
pub mod anyhow_like {
    /// Result with tract's error.
    pub type Result<T> = tract_onnx::prelude::TractResult<T>;
}
