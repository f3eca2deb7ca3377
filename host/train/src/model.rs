//! The hierarchical policy in burn: proposal net (where to look), grid and image
//! encoders, fusion with the pose vector, the candidate score head and the value head.
//!
//! Layout follows the reference (notes §5) with the project's changes: per-sample
//! reparameterisation noise and the mean at inference, look-at features sampled with
//! the grid's own axis order, a pooled image head instead of flatten-to-linear, and a
//! final head that scores the flyable candidate viewpoints (contract v2) instead of
//! regressing a position: a regression averages the modes of a multimodal expert and can
//! land inside the object; a score over flyable candidates can do neither.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig, Conv3d, Conv3dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, Initializer, Linear, LinearConfig, PaddingConfig2d, PaddingConfig3d,
};
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, relu, sigmoid, softmax, tanh};

use crate::config::PolicyConfig;

/// Conv3d + batch-norm + leaky ReLU.
#[derive(Module, Debug)]
pub struct ConvBn3 {
    /// The convolution (kernel 3).
    pub conv: Conv3d,
    /// Its batch-norm.
    pub bn: BatchNorm,
    /// Leaky ReLU slope.
    pub slope: f64,
}

impl ConvBn3 {
    fn new(
        cin: usize,
        cout: usize,
        stride: usize,
        pad: usize,
        dil: usize,
        slope: f64,
        d: &Device,
    ) -> Self {
        let conv = Conv3dConfig::new([cin, cout], [3, 3, 3])
            .with_stride([stride; 3])
            .with_dilation([dil; 3])
            .with_padding(PaddingConfig3d::Explicit(pad, pad, pad))
            .init(d);
        Self {
            conv,
            bn: BatchNormConfig::new(cout).init(d),
            slope,
        }
    }

    /// Forward.
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        leaky_relu(self.bn.forward(self.conv.forward(x)), self.slope)
    }
}

/// The three-level 3-D stack shared in shape by the proposal net and the grid encoder.
#[derive(Module, Debug)]
pub struct GridStack {
    /// Levels 1..3: k3 s1 p1, k3 s2 p2 d2, k3 s2 p4 d4.
    pub levels: Vec<ConvBn3>,
}

impl GridStack {
    fn new(cfg: &PolicyConfig, d: &Device) -> Self {
        let [w1, w2, w3] = cfg.grid_widths;
        let s = cfg.leaky_slope;
        let c0 = hestia_core::observation::GRID_CHANNELS;
        Self {
            levels: vec![
                ConvBn3::new(c0, w1, 1, 1, 1, s, d),
                ConvBn3::new(w1, w2, 2, 2, 2, s, d),
                ConvBn3::new(w2, w3, 2, 4, 4, s, d),
            ],
        }
    }

    /// Every level's output.
    pub fn forward(&self, grid: Tensor<5>) -> Vec<Tensor<5>> {
        let mut out = Vec::with_capacity(3);
        let mut x = grid;
        for l in &self.levels {
            x = l.forward(x);
            out.push(x.clone());
        }
        out
    }
}

/// 3-D self-attention over the coarsest level (reference `SelfAttention3D`):
/// 1x1x1 q/k/v, `softmax(q^T k)` over positions, batch-norm, `gamma * out + x`, leaky ReLU.
#[derive(Module, Debug)]
pub struct SelfAttention3 {
    /// Query projection.
    pub q: Conv3d,
    /// Key projection.
    pub k: Conv3d,
    /// Value projection.
    pub v: Conv3d,
    /// Batch-norm of the attended values.
    pub bn: BatchNorm,
    /// Residual gate, initialised to 0.
    pub gamma: Param<Tensor<1>>,
    /// Leaky ReLU slope.
    pub slope: f64,
}

impl SelfAttention3 {
    fn new(c: usize, slope: f64, d: &Device) -> Self {
        let one = || Conv3dConfig::new([c, c], [1, 1, 1]).init(d);
        Self {
            q: one(),
            k: one(),
            v: one(),
            bn: BatchNormConfig::new(c).init(d),
            gamma: Param::from_tensor(Tensor::zeros([1], d)),
            slope,
        }
    }

    /// Forward on `[B, C, n, n, n]`.
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let [b, c, n1, n2, n3] = x.dims();
        let n = n1 * n2 * n3;
        let q = self.q.forward(x.clone()).reshape([b, c, n]);
        let k = self.k.forward(x.clone()).reshape([b, c, n]);
        let v = self.v.forward(x.clone()).reshape([b, c, n]);
        let attn = softmax(q.swap_dims(1, 2).matmul(k), 2); // [B, N, N]
        let out = v.matmul(attn.swap_dims(1, 2)).reshape([b, c, n1, n2, n3]);
        let out = self.bn.forward(out);
        let g = self.gamma.val().reshape([1, 1, 1, 1, 1]);
        leaky_relu(out * g + x, self.slope)
    }
}

/// Conv2d (k5 s2 p1) + batch-norm + leaky ReLU.
#[derive(Module, Debug)]
pub struct ConvBn2 {
    /// The convolution.
    pub conv: Conv2d,
    /// Its batch-norm.
    pub bn: BatchNorm,
    /// Leaky ReLU slope.
    pub slope: f64,
}

impl ConvBn2 {
    fn new(cin: usize, cout: usize, slope: f64, d: &Device) -> Self {
        let conv = Conv2dConfig::new([cin, cout], [5, 5])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(d);
        Self {
            conv,
            bn: BatchNormConfig::new(cout).init(d),
            slope,
        }
    }

    /// Forward.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        leaky_relu(self.bn.forward(self.conv.forward(x)), self.slope)
    }
}

/// A tanh MLP head: two hidden layers, then a linear output.
#[derive(Module, Debug)]
pub struct Head {
    /// Hidden layers.
    pub hidden: Vec<Linear>,
    /// Output layer.
    pub out: Linear,
}

impl Head {
    fn new(cin: usize, width: usize, cout: usize, out_std: f64, d: &Device) -> Self {
        Self {
            hidden: vec![
                LinearConfig::new(cin, width).init(d),
                LinearConfig::new(width, width).init(d),
            ],
            out: LinearConfig::new(width, cout)
                .with_initializer(Initializer::Normal {
                    mean: 0.0,
                    std: out_std,
                })
                .init(d),
        }
    }

    /// Forward.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut x = x;
        for l in &self.hidden {
            x = tanh(l.forward(x));
        }
        self.out.forward(x)
    }
}

/// Scores candidate rows against the fused state feature: per candidate,
/// `tanh(W_f f + W_c c)`, a tanh hidden layer, a linear score.
#[derive(Module, Debug)]
pub struct ScoreHead {
    /// Fused state feature -> hidden.
    pub state: Linear,
    /// Candidate row -> hidden.
    pub candidate: Linear,
    /// Hidden layer.
    pub hidden: Linear,
    /// Hidden -> score.
    pub out: Linear,
}

impl ScoreHead {
    fn new(fuse: usize, width: usize, d: &Device) -> Self {
        let f = hestia_core::observation::CANDIDATE_FEATURES;
        Self {
            state: LinearConfig::new(fuse, width).init(d),
            candidate: LinearConfig::new(f, width).init(d),
            hidden: LinearConfig::new(width, width).init(d),
            out: LinearConfig::new(width, 1)
                .with_initializer(Initializer::Normal {
                    mean: 0.0,
                    std: 0.01,
                })
                .init(d),
        }
    }

    /// Scores `[B, K]` of candidates `[B, K, F]` given the fused feature `[B, fuse]`.
    pub fn forward(&self, fused: Tensor<2>, candidates: Tensor<3>) -> Tensor<2> {
        let [b, k, f] = candidates.dims();
        let hs = self.state.forward(fused).unsqueeze_dim::<3>(1); // [B, 1, W]
        let hc = self.candidate.forward(candidates.reshape([b * k, f]));
        let w = hc.dims()[1];
        let h = tanh(hc.reshape([b, k, w]) + hs).reshape([b * k, w]);
        let h = tanh(self.hidden.forward(h));
        self.out.forward(h).reshape([b, k])
    }
}

/// Where the branches below the proposal net look.
#[derive(Debug, Clone)]
pub enum LookAt {
    /// The proposal's mean (inference, supervised fitting).
    Mean,
    /// A reparameterised sample with this standard-normal noise `[B, 3]` (rollouts).
    Noise(Tensor<2>),
    /// A look-at in [0, 1]^3 sampled earlier `[B, 3]`: PPO's update scores the action the
    /// rollout took, with the features it was taken with.
    Given(Tensor<2>),
}

/// Everything one forward pass gives.
#[derive(Debug, Clone)]
pub struct PolicyOutput {
    /// Pre-sigmoid mean of the look-at Gaussian `[B, 3]`.
    pub lookat_mean: Tensor<2>,
    /// Look-at in [0, 1]^3 `[B, 3]`: a reparameterised sample when noise was given, else the mean.
    pub look_at: Tensor<2>,
    /// One score per candidate `[B, K]` (logits of the candidate choice).
    pub scores: Tensor<2>,
    /// State value `[B, 1]`.
    pub value: Tensor<2>,
}

/// The whole hierarchical policy.
#[derive(Module, Debug)]
pub struct PolicyNet {
    /// Proposal net convolutions.
    pub proposal: GridStack,
    /// Proposal net attention on the coarsest level.
    pub attention: SelfAttention3,
    /// Linear head: flattened coarsest level -> look-at mean.
    pub proposal_head: Linear,
    /// Look-at Gaussian log standard deviation (state-independent, initialised to 1).
    pub lookat_log_std: Param<Tensor<1>>,
    /// Grid encoder, sampled at the look-at point.
    pub view: GridStack,
    /// Image encoder convolutions.
    pub image: Vec<ConvBn2>,
    /// Image encoder linear layer after global average pooling.
    pub image_fc: Linear,
    /// Fusion layer.
    pub fuse: Linear,
    /// The final head: one score per candidate viewpoint.
    pub score: ScoreHead,
    /// Value head.
    pub vf: Head,
    /// Leaky ReLU slope.
    pub slope: f64,
}

impl PolicyNet {
    /// A freshly initialised network.
    pub fn new(cfg: &PolicyConfig, d: &Device) -> Self {
        let [l1, l2, l3] = cfg.grid_levels();
        let _ = (l1, l2);
        let w3 = cfg.grid_widths[2];
        let [i1, i2, i3] = cfg.image_widths;
        let s = cfg.leaky_slope;
        Self {
            proposal: GridStack::new(cfg, d),
            attention: SelfAttention3::new(w3, s, d),
            proposal_head: LinearConfig::new(w3 * l3 * l3 * l3, 3)
                .with_initializer(Initializer::Normal {
                    mean: 0.0,
                    std: 0.01,
                })
                .init(d),
            lookat_log_std: Param::from_tensor(Tensor::ones([3], d)),
            view: GridStack::new(cfg, d),
            image: vec![
                ConvBn2::new(1, i1, s, d),
                ConvBn2::new(i1, i2, s, d),
                ConvBn2::new(i2, i3, s, d),
            ],
            image_fc: LinearConfig::new(i3, cfg.image_features).init(d),
            fuse: LinearConfig::new(cfg.fuse_input(), cfg.fuse).init(d),
            score: ScoreHead::new(cfg.fuse, cfg.head, d),
            vf: Head::new(cfg.fuse, cfg.head, 1, 1.0 / (cfg.head as f64).sqrt(), d),
            slope: s,
        }
    }

    /// The proposal net: pre-sigmoid look-at mean `[B, 3]`.
    pub fn propose(&self, grid: Tensor<5>) -> Tensor<2> {
        let levels = self.proposal.forward(grid);
        let x = self.attention.forward(levels[2].clone());
        self.proposal_head.forward(x.flatten::<2>(1, 4))
    }

    /// The image feature `[B, image_features]`.
    pub fn image_feature(&self, image: Tensor<4>) -> Tensor<2> {
        let mut x = image;
        for l in &self.image {
            x = l.forward(x);
        }
        let pooled = x.mean_dim(3).mean_dim(2).flatten::<2>(1, 3);
        leaky_relu(self.image_fc.forward(pooled), self.slope)
    }

    /// The view feature `[B, sum(grid_widths)]`: every grid-encoder level sampled at `look_at`.
    pub fn view_feature(&self, grid: Tensor<5>, look_at: Tensor<2>) -> Tensor<2> {
        let levels = self.view.forward(grid);
        Tensor::cat(
            levels
                .into_iter()
                .map(|f| sample_trilinear(f, look_at.clone()))
                .collect(),
            1,
        )
    }

    /// The full forward pass over `candidates` `[B, K, F]`. The branches below the
    /// look-at see it detached.
    pub fn forward(
        &self,
        grid: Tensor<5>,
        image: Tensor<4>,
        pose: Tensor<2>,
        candidates: Tensor<3>,
        look: LookAt,
    ) -> PolicyOutput {
        let lookat_mean = self.propose(grid.clone());
        let look_at = match look {
            LookAt::Mean => sigmoid(lookat_mean.clone()),
            LookAt::Noise(eps) => {
                let std = self.lookat_log_std.val().exp().unsqueeze_dim::<2>(0);
                sigmoid(lookat_mean.clone() + eps * std)
            }
            LookAt::Given(l) => l,
        };
        let view = self.view_feature(grid, look_at.clone().detach());
        let img = self.image_feature(image);
        let f = leaky_relu(
            self.fuse.forward(Tensor::cat(vec![pose, img, view], 1)),
            self.slope,
        );
        PolicyOutput {
            lookat_mean,
            look_at,
            scores: self.score.forward(f.clone(), candidates),
            value: self.vf.forward(f),
        }
    }

    /// What the exported model computes: the look-at mean in [0, 1]^3 and the scores.
    pub fn infer(
        &self,
        grid: Tensor<5>,
        image: Tensor<4>,
        pose: Tensor<2>,
        candidates: Tensor<3>,
    ) -> (Tensor<2>, Tensor<2>) {
        let out = self.forward(grid, image, pose, candidates, LookAt::Mean);
        (out.look_at, out.scores)
    }
}

/// Trilinear interpolation of `feat` `[B, C, X, Y, Z]` at `p` `[B, 3]` in [0, 1]^3
/// (0 and 1 are the centres of the first and last voxels, like `align_corners = true`),
/// in the grid's own axis order. Written as a product of hat functions so the gradient
/// reaches the features without a gather: exact trilinear weights for points inside.
pub fn sample_trilinear(feat: Tensor<5>, p: Tensor<2>) -> Tensor<2> {
    let [b, c, nx, ny, nz] = feat.dims();
    let device = feat.device();
    let p = p.clamp(0.0, 1.0);
    let hat = |axis: usize, n: usize| -> Tensor<2> {
        let idx = Tensor::<1, Int>::arange(0..n as i64, &device)
            .float()
            .unsqueeze_dim(0); // [1, n]
        let q = p.clone().slice([0..b, axis..axis + 1]) * ((n - 1) as f64); // [B, 1]
        relu((idx - q).abs().neg() + 1.0)
    };
    let wx = hat(0, nx).reshape([b, nx, 1, 1]);
    let wy = hat(1, ny).reshape([b, 1, ny, 1]);
    let wz = hat(2, nz).reshape([b, 1, 1, nz]);
    let w = (wx * wy * wz).reshape([b, nx * ny * nz, 1]);
    feat.reshape([b, c, nx * ny * nz]).matmul(w).reshape([b, c])
}
