//! Golden tests: burn's forward pass (eval mode, batch-norm running statistics) and tract
//! running the exported bytes agree within 1e-4, per layer type and for the whole network.

use burn::prelude::*;
use hestia_core::observation::{CANDIDATE_FEATURES, CANDIDATES};
use hestia_train::PolicyConfig;
use hestia_train::model::{PolicyNet, sample_trilinear};
use hestia_train::onnx::{ExportInfo, GraphBuilder, export_policy, value_info};
use hestia_train::testing::{max_abs_diff, perturb_net, random, random_grid, run_tract, values};
use prost::Message;

const TOL: f32 = 1e-4;

fn device() -> Device {
    Device::flex()
}

fn net(cfg: &PolicyConfig) -> PolicyNet {
    let d = device();
    let mut n = PolicyNet::new(cfg, &d);
    perturb_net(&mut n, &d);
    n
}

fn check(
    b: GraphBuilder,
    out: &str,
    out_shape: &[usize],
    inputs: Vec<(&str, Vec<usize>, Vec<f32>)>,
    expect: Vec<f32>,
) {
    let infos = inputs.iter().map(|(n, s, _)| value_info(n, s)).collect();
    let model = b.finish(infos, vec![value_info(out, out_shape)], vec![]);
    let ins: Vec<_> = inputs.into_iter().map(|(_, s, v)| (s, v)).collect();
    let got = run_tract(&model.encode_to_vec(), &ins).expect("tract runs the exported graph");
    let err = max_abs_diff(&got[0], &expect);
    assert!(err < TOL, "max abs error {err}");
}

#[test]
fn conv3d_bn_levels_match() {
    let cfg = PolicyConfig::tiny();
    let n = net(&cfg);
    let d = device();
    let (x, xv) = random([1, 10, 20, 20, 20], -1.0, 1.0, &d);
    let mut shape = vec![1usize, 10, 20, 20, 20];
    let mut input = (x, xv);
    for l in &n.view.levels {
        let y = l.forward(input.0.clone());
        let mut b = GraphBuilder::default();
        let out = b.conv_bn3("x", l).unwrap();
        let ys = y.dims().to_vec();
        check(
            b,
            &out,
            &ys,
            vec![("x", shape.clone(), input.1.clone())],
            values(y.clone()),
        );
        shape = ys;
        input = (y.clone(), values(y));
    }
}

#[test]
fn attention_matches() {
    let cfg = PolicyConfig::tiny();
    let n = net(&cfg);
    let d = device();
    let c = cfg.grid_widths[2];
    let (x, xv) = random([1, c, 5, 5, 5], -1.0, 1.0, &d);
    let y = n.attention.forward(x);
    let mut b = GraphBuilder::default();
    let out = b.attention("x", &n.attention, 5).unwrap();
    check(
        b,
        &out,
        &[1, c, 5, 5, 5],
        vec![("x", vec![1, c, 5, 5, 5], xv)],
        values(y),
    );
}

/// The exported attention keeps tract's softmax on the contiguous last axis. Written as
/// `v attn^T`, tract's optimiser moved it to axis 0 of a transposed energy matrix: a
/// strided path, far slower than the contiguous one. Outputs agree either way, so only
/// this test notices.
#[test]
fn attention_softmax_stays_on_the_last_axis_in_tract() {
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::nn::Softmax;
    let cfg = PolicyConfig::default();
    let n = net(&cfg);
    let c = cfg.grid_widths[2];
    let mut b = GraphBuilder::default();
    let out = b.attention("x", &n.attention, 5).unwrap();
    let model = b.finish(
        vec![value_info("x", &[1, c, 5, 5, 5])],
        vec![value_info(&out, &[1, c, 5, 5, 5])],
        vec![],
    );
    let typed = tract_onnx::onnx()
        .model_for_read(&mut &model.encode_to_vec()[..])
        .unwrap()
        .into_optimized()
        .unwrap();
    let mut softmaxes = 0;
    for node in typed.nodes() {
        if let Some(op) = node.op_as::<Softmax>() {
            softmaxes += 1;
            let rank = typed.outlet_fact(node.inputs[0]).unwrap().rank();
            assert_eq!(
                &op.axes[..],
                &[rank - 1],
                "{node}: softmax over {:?}",
                op.axes
            );
        }
    }
    assert_eq!(softmaxes, 1, "one softmax in the attention layer");
}

#[test]
fn conv2d_bn_matches() {
    let cfg = PolicyConfig::tiny();
    let n = net(&cfg);
    let d = device();
    let s = cfg.image_size;
    let (x, xv) = random([1, 1, s, s], 0.0, 1.0, &d);
    let l = &n.image[0];
    let y = l.forward(x);
    let mut b = GraphBuilder::default();
    let out = b.conv_bn2("x", l).unwrap();
    let ys = y.dims().to_vec();
    check(b, &out, &ys, vec![("x", vec![1, 1, s, s], xv)], values(y));
}

#[test]
fn trilinear_sampling_matches_gridsample() {
    // Distinct axis sizes catch any axis swap.
    let d = device();
    let (f, fv) = random([1, 3, 4, 5, 6], -1.0, 1.0, &d);
    for p in [[0.2f32, 0.7, 0.4], [0.0, 1.0, 0.5], [0.93, 0.05, 0.61]] {
        let pt = Tensor::<2>::from_floats([p], &d);
        let y = sample_trilinear(f.clone(), pt);
        let mut b = GraphBuilder::default();
        let g = b.sample_grid("p");
        let out = b.sample("f", &g);
        check(
            b,
            &out,
            &[1, 3],
            vec![
                ("f", vec![1, 3, 4, 5, 6], fv.clone()),
                ("p", vec![1, 3], p.to_vec()),
            ],
            values(y),
        );
    }
}

#[test]
fn linear_head_matches() {
    let cfg = PolicyConfig::tiny();
    let n = net(&cfg);
    let d = device();
    let (x, xv) = random([1, cfg.fuse], -1.0, 1.0, &d);
    let y = n.vf.forward(x);
    let mut b = GraphBuilder::default();
    let out = b.head("x", &n.vf).unwrap();
    check(
        b,
        &out,
        &[1, 1],
        vec![("x", vec![1, cfg.fuse], xv)],
        values(y),
    );
}

#[test]
fn score_head_matches() {
    let cfg = PolicyConfig::tiny();
    let n = net(&cfg);
    let d = device();
    let (k, f) = (CANDIDATES, CANDIDATE_FEATURES);
    let (x, xv) = random([1, cfg.fuse], -1.0, 1.0, &d);
    let (c, cv) = random([1, k, f], -1.0, 1.0, &d);
    let y = n.score.forward(x, c);
    let mut b = GraphBuilder::default();
    let out = b.score_head("x", "c", &n.score, k, "scores").unwrap();
    let expect = values(y);
    assert!(
        expect.iter().any(|v| (v - expect[0]).abs() > 1e-6),
        "scores depend on the rows"
    );
    check(
        b,
        &out,
        &[1, k],
        vec![("x", vec![1, cfg.fuse], xv), ("c", vec![1, k, f], cv)],
        expect,
    );
}

fn whole_network(cfg: &PolicyConfig) -> f32 {
    let n = net(cfg);
    let d = device();
    let s = cfg.image_size;
    let (g, gv) = random_grid(20, &d);
    let (i, iv) = random([1, 1, s, s], 0.0, 1.0, &d);
    let (p, pv) = random([1, 6], -1.0, 1.0, &d);
    let (k, f) = (CANDIDATES, CANDIDATE_FEATURES);
    let (c, cv) = random([1, k, f], -1.0, 1.0, &d);
    let (look, scores) = n.infer(g, i, p, c);
    let bytes = export_policy(&n, cfg, &ExportInfo::untrained()).unwrap();
    let got = run_tract(
        &bytes,
        &[
            (vec![1, 10, 20, 20, 20], gv),
            (vec![1, 1, s, s], iv),
            (vec![1, 6], pv),
            (vec![1, k, f], cv),
        ],
    )
    .unwrap();
    max_abs_diff(&got[0], &values(look)).max(max_abs_diff(&got[1], &values(scores)))
}

#[test]
fn whole_network_matches_tiny_and_default() {
    for cfg in [PolicyConfig::tiny(), PolicyConfig::default()] {
        let err = whole_network(&cfg);
        assert!(err < TOL, "{cfg:?}: max abs error {err}");
    }
}
