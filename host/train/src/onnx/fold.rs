//! Weight folding at export: batch-norm into convolutions, and the positional
//! encoding's constant share of the first convolution into a map.

use burn::nn::BatchNorm;
use burn::nn::conv::Conv3d;
use burn::prelude::*;
use hestia_core::observation::GRID_CHANNELS;

use super::{ExportError, floats};
use crate::model::ConvBn3;

/// Grid channels that vary between observations (occupancy and the six face bits).
pub(super) const VARYING: [usize; 7] = [0, 4, 5, 6, 7, 8, 9];

/// The folded convolution restricted to the [`VARYING`] input channels, without bias
/// (the bias is in the encoding map).
pub(super) fn varying_channels(f: &FoldedConv) -> FoldedConv {
    let (cout, cin) = (f.dims[0], f.dims[1]);
    let k: usize = f.dims[2..].iter().product();
    let mut weight = Vec::with_capacity(cout * VARYING.len() * k);
    for o in 0..cout {
        for &c in &VARYING {
            let at = (o * cin + c) * k;
            weight.extend_from_slice(&f.weight[at..at + k]);
        }
    }
    let mut dims = f.dims.clone();
    dims[1] = VARYING.len();
    FoldedConv {
        dims,
        weight,
        bias: vec![0.0; cout],
    }
}

/// Level `l` (convolution + batch-norm, before the activation) on the positional
/// encoding alone: what the constant channels and the bias add to every observation.
pub(super) fn encoding_map(l: &ConvBn3, g: usize) -> Result<Vec<f32>, ExportError> {
    // The contract tensor of an empty grid: occupancy 0 (unknown), no faces, only the
    // positional encoding, written by the core's own writer.
    let empty = crate::buffer::empty_grid_tensor(g)
        .ok_or_else(|| ExportError::Config(format!("grid {g}: the contract is built for 20")))?;
    let d = l.conv.weight.val().device();
    let t = Tensor::<5>::from_data(TensorData::new(empty, [1, GRID_CHANNELS, g, g, g]), &d);
    floats(l.bn.forward(l.conv.forward(t)))
}

/// Kernel, strides, dilations and symmetric pads of a convolution.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ConvGeometry {
    pub(super) kernel: Vec<usize>,
    pub(super) strides: Vec<usize>,
    pub(super) dilations: Vec<usize>,
    pub(super) pads: Vec<usize>,
}

pub(super) fn conv3d_geometry(c: &Conv3d) -> ConvGeometry {
    ConvGeometry {
        kernel: c.kernel_size.to_vec(),
        strides: c.stride.to_vec(),
        dilations: c.dilation.to_vec(),
        pads: conv3d_pads(c),
    }
}

/// A convolution's weights with its batch-norm folded in.
pub(super) struct FoldedConv {
    /// `[out, in, k...]`.
    pub(super) dims: Vec<usize>,
    pub(super) weight: Vec<f32>,
    pub(super) bias: Vec<f32>,
}

/// A Conv3d + BN level, folded.
pub(super) fn fold_bn3(l: &ConvBn3) -> Result<FoldedConv, ExportError> {
    fold_bn(
        l.conv.weight.val(),
        l.conv.bias.as_ref().map(|b| b.val()),
        &l.bn,
        3,
    )
}

/// Folds `bn` into the convolution (`rank` spatial dimensions; 2-D kernels arrive
/// with a unit fifth axis).
pub(super) fn fold_bn(
    weight: Tensor<5>,
    bias: Option<Tensor<1>>,
    bn: &BatchNorm,
    rank: usize,
) -> Result<FoldedConv, ExportError> {
    let dims = weight.dims();
    let (cout, per_out) = (dims[0], dims[1..].iter().product::<usize>());
    let mut w = floats(weight)?;
    let b = match bias {
        Some(b) => floats(b)?,
        None => vec![0.0; cout],
    };
    let (scale, shift) = bn_affine(bn)?;
    let mut bf = vec![0.0; cout];
    for o in 0..cout {
        w[o * per_out..(o + 1) * per_out]
            .iter_mut()
            .for_each(|v| *v *= scale[o]);
        bf[o] = b[o] * scale[o] + shift[o];
    }
    Ok(FoldedConv {
        dims: dims[..2 + rank].to_vec(),
        weight: w,
        bias: bf,
    })
}

pub(super) fn conv3d_pads(c: &Conv3d) -> Vec<usize> {
    match &c.padding {
        burn::nn::PaddingConfig3d::Explicit(a, b, d) => vec![*a, *b, *d],
        burn::nn::PaddingConfig3d::Valid => vec![0, 0, 0],
        // `Same` is never built by the model (odd kernels, stride 1): k / 2 * dilation.
        burn::nn::PaddingConfig3d::Same => c
            .kernel_size
            .iter()
            .zip(&c.dilation)
            .map(|(k, d)| k / 2 * d)
            .collect(),
    }
}

/// Per-channel `(scale, shift)` of a batch-norm in inference mode.
pub(super) fn bn_affine(bn: &BatchNorm) -> Result<(Vec<f32>, Vec<f32>), ExportError> {
    let gamma = floats(bn.gamma.val())?;
    let beta = floats(bn.beta.val())?;
    let mean = floats(bn.running_mean.value())?;
    let var = floats(bn.running_var.value())?;
    let eps = bn.epsilon;
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(g, v)| (f64::from(*g) / (f64::from(*v) + eps).sqrt()) as f32)
        .collect();
    let shift = beta
        .iter()
        .zip(&mean)
        .zip(&scale)
        .map(|((b, m), s)| b - m * s)
        .collect();
    Ok((scale, shift))
}
