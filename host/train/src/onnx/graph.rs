//! The graph builder: nodes, initializers and the layer patterns the policy is made of.

use burn::nn::conv::Conv3d;
use burn::nn::{BatchNorm, Linear};
use burn::prelude::*;
use hestia_core::observation::{CANDIDATE_FEATURES, GRID_CHANNELS};
use tract_onnx::pb::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto, attribute_proto::AttributeType,
    tensor_proto::DataType, tensor_shape_proto, type_proto,
};

use super::fold::{
    ConvGeometry, FoldedConv, VARYING, bn_affine, conv3d_geometry, encoding_map, fold_bn, fold_bn3,
    varying_channels,
};
use super::{ExportError, IR_VERSION, OPSET, floats};
use crate::model::{ConvBn2, ConvBn3, Head, ScoreHead, SelfAttention3};

pub(super) fn attr_i(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Int as i32,
        i,
        ..Default::default()
    }
}
fn attr_f(name: &str, f: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Float as i32,
        f,
        ..Default::default()
    }
}
fn attr_s(name: &str, s: &str) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::String as i32,
        s: s.as_bytes().to_vec(),
        ..Default::default()
    }
}
pub(super) fn attr_ints(name: &str, v: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Ints as i32,
        ints: v.to_vec(),
        ..Default::default()
    }
}

/// A float tensor's value info with a fixed shape.
pub fn value_info(name: &str, dims: &[usize]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|&d| tensor_shape_proto::Dimension {
            value: Some(tensor_shape_proto::dimension::Value::DimValue(d as i64)),
            ..Default::default()
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::Float as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// Accumulates nodes and initializers; every value gets a fresh unique name.
#[derive(Debug, Default)]
pub struct GraphBuilder {
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    next: usize,
}

impl GraphBuilder {
    fn fresh(&mut self, hint: &str) -> String {
        self.next += 1;
        format!("{hint}_{}", self.next)
    }

    /// A float initializer.
    pub fn constant(&mut self, hint: &str, dims: &[usize], data: Vec<f32>) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let name = self.fresh(hint);
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: DataType::Float as i32,
            float_data: data,
            ..Default::default()
        });
        name
    }

    /// An int64 initializer (shapes).
    pub fn constant_i64(&mut self, hint: &str, data: &[i64]) -> String {
        let name = self.fresh(hint);
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: vec![data.len() as i64],
            data_type: DataType::Int64 as i32,
            int64_data: data.to_vec(),
            ..Default::default()
        });
        name
    }

    /// One node with one output; returns the output name (`out` when given).
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        attribute: Vec<AttributeProto>,
        out: Option<&str>,
    ) -> String {
        let output = out.map_or_else(|| self.fresh(&op.to_lowercase()), str::to_owned);
        let name = self.fresh(op);
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| (*s).to_owned()).collect(),
            output: vec![output.clone()],
            name,
            op_type: op.into(),
            attribute,
            ..Default::default()
        });
        output
    }

    /// `[B, M, N] -> [B, N, M]`.
    fn swap_last_two(&mut self, x: &str) -> String {
        self.node("Transpose", &[x], vec![attr_ints("perm", &[0, 2, 1])], None)
    }

    pub(super) fn leaky(&mut self, x: &str, slope: f64) -> String {
        self.node("LeakyRelu", &[x], vec![attr_f("alpha", slope as f32)], None)
    }

    /// Conv (any rank) with batch-norm folded in: `w' = w * s`, `b' = (b - mean) * s + beta`,
    /// `s = gamma / sqrt(var + eps)`.
    fn conv_bn(
        &mut self,
        x: &str,
        weight: Tensor<5>,
        bias: Option<Tensor<1>>,
        bn: &BatchNorm,
        geometry: ConvGeometry,
    ) -> Result<String, ExportError> {
        let folded = fold_bn(weight, bias, bn, geometry.kernel.len())?;
        Ok(self.conv(x, folded, &geometry))
    }

    /// A Conv node with the given (folded) weights.
    fn conv(&mut self, x: &str, f: FoldedConv, geometry: &ConvGeometry) -> String {
        let wn = self.constant("w", &f.dims, f.weight);
        let bn_ = self.constant("b", &[f.dims[0]], f.bias);
        let ints = |v: &[usize]| v.iter().map(|&k| k as i64).collect::<Vec<_>>();
        let pads: Vec<i64> = ints(&geometry.pads).repeat(2);
        let attrs = vec![
            attr_ints("kernel_shape", &ints(&geometry.kernel)),
            attr_ints("strides", &ints(&geometry.strides)),
            attr_ints("dilations", &ints(&geometry.dilations)),
            attr_ints("pads", &pads),
        ];
        self.node("Conv", &[x, &wn, &bn_], attrs, None)
    }

    /// Two Conv3d + BN + leaky ReLU layers that read the same input with the same
    /// geometry, emitted as one convolution whose output channels are split after the
    /// activation: the proposal net's and the grid encoder's first levels. Both read
    /// the 20^3 grid, so tract builds one im2col of it instead of two.
    ///
    /// `grid`: `x` is the contract's grid tensor, whose channels 1..3 (the positional
    /// encoding) are the same for every observation. Their contribution, bias included,
    /// is then computed here once (a constant map) and the convolution reads only the 7
    /// channels that vary: 30 % less work in the network's most expensive layer.
    pub fn conv_bn3_shared(
        &mut self,
        x: &str,
        a: &ConvBn3,
        b: &ConvBn3,
        grid: Option<usize>,
    ) -> Result<(String, String), ExportError> {
        let (ga, gb) = (conv3d_geometry(&a.conv), conv3d_geometry(&b.conv));
        if ga != gb || a.slope != b.slope {
            return Ok((self.conv_bn3(x, a)?, self.conv_bn3(x, b)?));
        }
        let (fa, fb) = (fold_bn3(a)?, fold_bn3(b)?);
        let (ca, cb) = (fa.dims[0], fb.dims[0]);
        let mut dims = fa.dims.clone();
        dims[0] = ca + cb;
        let both = FoldedConv {
            dims,
            weight: [fa.weight, fb.weight].concat(),
            bias: [fa.bias, fb.bias].concat(),
        };
        let y = match grid {
            Some(g) if both.dims[1] == GRID_CHANNELS => {
                let constant = [encoding_map(a, g)?, encoding_map(b, g)?].concat();
                let out: Vec<usize> = vec![1, ca + cb, g, g, g];
                if constant.len() != out.iter().product::<usize>() {
                    return Err(ExportError::Config(
                        "the first level changes the grid size".into(),
                    ));
                }
                let kept = varying_channels(&both);
                let idx = self.constant_i64("idx", &VARYING.map(|c| c as i64));
                let xv = self.node("Gather", &[x, &idx], vec![attr_i("axis", 1)], None);
                let y = self.conv(&xv, kept, &ga);
                let c = self.constant("enc", &out, constant);
                self.node("Add", &[&y, &c], vec![], None)
            }
            _ => self.conv(x, both, &ga),
        };
        let y = self.leaky(&y, a.slope);
        let axis = self.constant_i64("axes", &[1]);
        let slice = |lo: usize, hi: usize, b: &mut Self| {
            let (lo, hi) = (
                b.constant_i64("lo", &[lo as i64]),
                b.constant_i64("hi", &[hi as i64]),
            );
            b.node("Slice", &[&y, &lo, &hi, &axis], vec![], None)
        };
        let ya = slice(0, ca, self);
        let yb = slice(ca, ca + cb, self);
        Ok((ya, yb))
    }

    /// Conv3d + BN + leaky ReLU.
    pub fn conv_bn3(&mut self, x: &str, l: &ConvBn3) -> Result<String, ExportError> {
        let y = self.conv(x, fold_bn3(l)?, &conv3d_geometry(&l.conv));
        Ok(self.leaky(&y, l.slope))
    }

    /// Conv2d + BN + leaky ReLU.
    pub fn conv_bn2(&mut self, x: &str, l: &ConvBn2) -> Result<String, ExportError> {
        let pads = match &l.conv.padding {
            burn::nn::PaddingConfig2d::Explicit(t, lft, b, r) if t == b && lft == r => {
                vec![*t, *lft]
            }
            other => {
                return Err(ExportError::Config(format!(
                    "unsupported 2-D padding {other:?}"
                )));
            }
        };
        let g = ConvGeometry {
            kernel: l.conv.kernel_size.to_vec(),
            strides: l.conv.stride.to_vec(),
            dilations: l.conv.dilation.to_vec(),
            pads,
        };
        let w = l.conv.weight.val().unsqueeze_dim::<5>(4);
        let y = self.conv_bn(x, w, l.conv.bias.as_ref().map(|b| b.val()), &l.bn, g)?;
        Ok(self.leaky(&y, l.slope))
    }

    /// The 3-D self-attention layer on `[1, C, n, n, n]` (spatial size `n`).
    pub fn attention(
        &mut self,
        x: &str,
        a: &SelfAttention3,
        n: usize,
    ) -> Result<String, ExportError> {
        let c = a.q.weight.val().dims()[0];
        let flat = self.constant_i64("shape", &[0, c as i64, (n * n * n) as i64]);
        let cube = self.constant_i64("shape", &[0, c as i64, n as i64, n as i64, n as i64]);
        let proj = |conv: &Conv3d, b: &mut Self| -> Result<String, ExportError> {
            let w = b.constant("w", &[c, c, 1, 1, 1], floats(conv.weight.val())?);
            let bias = match &conv.bias {
                Some(p) => floats(p.val())?,
                None => vec![0.0; c],
            };
            let bb = b.constant("b", &[c], bias);
            let y = b.node(
                "Conv",
                &[x, &w, &bb],
                vec![attr_ints("kernel_shape", &[1, 1, 1])],
                None,
            );
            Ok(b.node("Reshape", &[&y, &flat], vec![], None))
        };
        let q = proj(&a.q, self)?;
        let k = proj(&a.k, self)?;
        let v = proj(&a.v, self)?;
        let qt = self.swap_last_two(&q);
        let energy = self.node("MatMul", &[&qt, &k], vec![], None);
        let attn = self.node("Softmax", &[&energy], vec![attr_i("axis", 2)], None);
        // out = v attn^T, computed as (attn v^T)^T: the attention matrix then feeds the
        // second product untransposed, and tract keeps the softmax on the contiguous last
        // axis (its vectorised path). With `v attn^T` it moved the softmax to axis 0 of
        // the transposed energy, a strided, unvectorised path.
        let vt = self.swap_last_two(&v);
        let out_t = self.node("MatMul", &[&attn, &vt], vec![], None);
        let out = self.swap_last_two(&out_t);
        let out = self.node("Reshape", &[&out, &cube], vec![], None);
        // gamma * BN(out) folded into one per-channel affine.
        let gamma = floats(a.gamma.val())?[0];
        let (scale, shift) = bn_affine(&a.bn)?;
        let s = self.constant(
            "s",
            &[1, c, 1, 1, 1],
            scale.iter().map(|v| v * gamma).collect(),
        );
        let t = self.constant(
            "t",
            &[1, c, 1, 1, 1],
            shift.iter().map(|v| v * gamma).collect(),
        );
        let y = self.node("Mul", &[&out, &s], vec![], None);
        let y = self.node("Add", &[&y, &t], vec![], None);
        let y = self.node("Add", &[&y, x], vec![], None);
        Ok(self.leaky(&y, a.slope))
    }

    /// A linear layer as Gemm (burn stores `[in, out]`, so no transpose).
    pub fn linear(&mut self, x: &str, l: &Linear) -> Result<String, ExportError> {
        let [din, dout] = l.weight.val().dims();
        let w = self.constant("w", &[din, dout], floats(l.weight.val())?);
        let b = match &l.bias {
            Some(b) => floats(b.val())?,
            None => vec![0.0; dout],
        };
        let b = self.constant("b", &[dout], b);
        Ok(self.node("Gemm", &[x, &w, &b], vec![], None))
    }

    /// A tanh MLP head.
    pub fn head(&mut self, x: &str, h: &Head) -> Result<String, ExportError> {
        let mut y = x.to_owned();
        for l in &h.hidden {
            let z = self.linear(&y, l)?;
            y = self.node("Tanh", &[&z], vec![], None);
        }
        self.linear(&y, &h.out)
    }

    /// The candidate score head on `fused` `[1, fuse]` and `candidates` `[1, K, F]`:
    /// scores `[1, K]`, named `name`.
    pub fn score_head(
        &mut self,
        fused: &str,
        candidates: &str,
        h: &ScoreHead,
        k: usize,
        name: &str,
    ) -> Result<String, ExportError> {
        let rows = self.constant_i64("shape", &[k as i64, CANDIDATE_FEATURES as i64]);
        let c = self.node("Reshape", &[candidates, &rows], vec![], None);
        let hc = self.linear(&c, &h.candidate)?; // [K, W]
        let hs = self.linear(fused, &h.state)?; // [1, W], broadcast over the rows
        let x = self.node("Add", &[&hc, &hs], vec![], None);
        let x = self.node("Tanh", &[&x], vec![], None);
        let x = self.linear(&x, &h.hidden)?;
        let x = self.node("Tanh", &[&x], vec![], None);
        let x = self.linear(&x, &h.out)?; // [K, 1]
        let shape = self.constant_i64("shape", &[1, k as i64]);
        Ok(self.node("Reshape", &[&x, &shape], vec![], Some(name)))
    }

    /// The GridSample grid for a look-at `[1, 3]` in [0, 1]: `(z, y, x) * 2 - 1` as `[1, 1, 1, 1, 3]`.
    pub fn sample_grid(&mut self, look_at: &str) -> String {
        let reverse = self.constant("rev", &[3, 3], vec![0., 0., 1., 0., 1., 0., 1., 0., 0.]);
        let two = self.constant("two", &[], vec![2.0]);
        let one = self.constant("one", &[], vec![1.0]);
        let zyx = self.node("MatMul", &[look_at, &reverse], vec![], None);
        let g = self.node("Mul", &[&zyx, &two], vec![], None);
        let g = self.node("Sub", &[&g, &one], vec![], None);
        let shape = self.constant_i64("shape", &[0, 1, 1, 1, 3]);
        self.node("Reshape", &[&g, &shape], vec![], None)
    }

    /// Trilinear sampling of `feat` `[1, C, X, Y, Z]` at a sample grid: `[1, C]`.
    pub fn sample(&mut self, feat: &str, grid: &str) -> String {
        let attrs = vec![
            attr_i("align_corners", 1),
            attr_s("mode", "bilinear"),
            attr_s("padding_mode", "border"),
        ];
        let y = self.node("GridSample", &[feat, grid], attrs, None);
        self.node("Flatten", &[&y], vec![attr_i("axis", 1)], None)
    }

    /// Wraps the graph into a model.
    pub fn finish(
        self,
        inputs: Vec<ValueInfoProto>,
        outputs: Vec<ValueInfoProto>,
        metadata: Vec<(String, String)>,
    ) -> ModelProto {
        ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "hestia-train".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            graph: Some(GraphProto {
                node: self.nodes,
                name: "hestia_policy".into(),
                initializer: self.inits,
                input: inputs,
                output: outputs,
                ..Default::default()
            }),
            metadata_props: metadata
                .into_iter()
                .map(|(key, value)| StringStringEntryProto { key, value })
                .collect(),
            ..Default::default()
        }
    }
}
