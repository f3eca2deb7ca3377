//! The exported model on the vehicle side: a tiny exported policy loads in the firmware's
//! `policy` planner and plans collision-free views; corrupted, truncated and wrong-shape
//! models are refused at load with a clear error, and the fallback flies.

use burn::prelude::*;
use hestia_core::camera::{CameraPose, Intrinsics};
use hestia_core::limits::FlightLimits;
use hestia_core::observation::{INPUT_IMAGE, KEY_CONTRACT_VERSION, KEY_IMAGE_SIZE};
use hestia_core::planner::{PlanContext, Planner};
use hestia_core::snap::point_flyable;
use hestia_core::{Grid20, SceneBox, Vec3};
use hestia_firmware::fallback::PlannerWithFallback;
use hestia_firmware::planners::PlannerName;
use hestia_firmware::policy::{PolicyError, PolicyModel, PolicyPlanner};
use hestia_train::onnx::{ExportInfo, export_policy, policy_model};
use hestia_train::testing::perturb_net;
use hestia_train::{PolicyConfig, PolicyNet};
use prost::Message;
use tract_onnx::pb::tensor_shape_proto::dimension::Value as Dim;
use tract_onnx::pb::type_proto;

fn tiny_bytes() -> Vec<u8> {
    let cfg = PolicyConfig::tiny();
    let d = Device::flex();
    let mut net = PolicyNet::new(&cfg, &d);
    perturb_net(&mut net, &d);
    export_policy(&net, &cfg, &ExportInfo::untrained()).unwrap()
}

/// A box-shaped object at the centre, an observed-free shell around it, unknown elsewhere.
fn grid() -> Grid20 {
    let mut g = Grid20::new(SceneBox::default());
    for x in 0..20usize {
        for y in 0..20usize {
            for z in 0..12usize {
                let r = x.abs_diff(10).max(y.abs_diff(10));
                if r <= 2 && z < 6 {
                    g.set([x, y, z], 3.0, 0b10_1010);
                } else if (5..=8).contains(&r) && z >= 1 {
                    g.set([x, y, z], -1.0, 0);
                }
            }
        }
    }
    g
}

/// Where a vehicle at `pose` can fly on `g` under H = `h`.
fn reach(g: &Grid20, pose: &CameraPose, h: f32) -> Box<hestia_core::route::Reach<20>> {
    let limits = FlightLimits::new(SceneBox::default(), h, 1.0).unwrap();
    Box::new(hestia_core::route::Reach::from_grid(
        g,
        &limits,
        1,
        &pose.position,
    ))
}

fn ctx<'a>(
    g: &'a Grid20,
    pose: CameraPose,
    h: f32,
    image: Option<hestia_core::planner::ImageView<'a>>,
    reach: &'a hestia_core::route::Reach<20>,
) -> PlanContext<'a, 20> {
    PlanContext {
        grid: g,
        pose,
        limits: FlightLimits::new(SceneBox::default(), h, 1.0).unwrap(),
        intrinsics: Intrinsics::default(),
        views_taken: 1,
        budget: 30,
        image,
        reach,
    }
}

#[test]
fn tiny_model_plans_collision_free_views() {
    let model = PolicyModel::from_bytes(&tiny_bytes(), 20).expect("exported model loads");
    assert_eq!(model.info().image_size, 32);
    assert_eq!(model.info().get("hestia.algorithm"), Some("none"));
    let mut planner = PolicyPlanner::<20>::new(model).unwrap();
    let g = grid();
    let img: Vec<f32> = (0..300 * 300).map(|i| (i % 300) as f32 / 300.0).collect();
    let view = hestia_core::planner::ImageView {
        width: 300,
        height: 300,
        data: &img,
    };
    for (i, (p, h)) in [
        (Vec3::new(7.0, 0.5, 5.0), 10.0),
        (Vec3::new(-6.5, -6.5, 8.0), 6.0),
        (Vec3::new(0.5, 7.5, 2.0), 10.0),
    ]
    .into_iter()
    .enumerate()
    {
        let pose = CameraPose::look_at(p, Vec3::new(0.0, 0.0, 3.0)).unwrap();
        let r = reach(&g, &pose, h);
        let c = ctx(&g, pose, h, if i % 2 == 0 { Some(view) } else { None }, &r);
        let vp = planner.plan(&c).expect("policy plans");
        assert!(
            point_flyable(&g, &c.limits, &vp.position),
            "{vp:?} not flyable"
        );
        // H bounds the voxel layer: the band's top is the top of layer floor(H).
        let band = c.limits.band::<20>(&SceneBox::default()).unwrap();
        assert!(
            vp.position.z <= band.max.z && band.max.z <= h + 1.0,
            "{vp:?}"
        );
        assert!(SceneBox::default().contains(&vp.look_at));
    }
}

#[test]
fn a_captured_view_is_never_planned_again() {
    let model = PolicyModel::from_bytes(&tiny_bytes(), 20).unwrap();
    let mut planner = PolicyPlanner::<20>::new(model).unwrap();
    planner.reset(3);
    let g = grid();
    let mut pose = CameraPose::look_at(Vec3::new(7.0, 0.5, 5.0), Vec3::new(0.0, 0.0, 3.0)).unwrap();
    let mut flown: Vec<CameraPose> = vec![pose];
    // The grid never changes: a deterministic policy would pick the same view each time.
    for views in 1..=12 {
        let r = reach(&g, &pose, 10.0);
        let mut c = ctx(&g, pose, 10.0, None, &r);
        c.views_taken = views;
        let vp = planner.plan(&c).expect("plans");
        pose = vp.pose().unwrap();
        for earlier in &flown {
            let d = (earlier.position - pose.position).norm();
            let a = earlier
                .forward()
                .dot(&pose.forward())
                .clamp(-1.0, 1.0)
                .acos();
            assert!(
                d > 0.5 || a > 10f32.to_radians(),
                "view {views} repeats {earlier:?}"
            );
        }
        flown.push(pose);
    }
}

fn refused(bytes: &[u8]) -> PolicyError {
    PolicyModel::from_bytes(bytes, 20).expect_err("model must be refused")
}

#[test]
fn truncated_and_garbage_models_are_refused() {
    let bytes = tiny_bytes();
    for frac in [0.0, 0.01, 0.3, 0.5, 0.9, 0.999] {
        let cut = &bytes[..(bytes.len() as f64 * frac) as usize];
        let e = refused(cut);
        assert!(!e.to_string().is_empty());
    }
    let garbage: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    assert!(matches!(
        refused(&garbage),
        PolicyError::Decode(_) | PolicyError::MissingMetadata(_)
    ));
}

#[test]
fn corrupt_initializer_is_an_error_not_a_crash() {
    let cfg = PolicyConfig::tiny();
    let net = PolicyNet::new(&cfg, &Device::flex());
    let mut proto = policy_model(&net, &cfg, &ExportInfo::untrained()).unwrap();
    let graph = proto.graph.as_mut().unwrap();
    // Claim more weights than the initializer holds (the shape of tract issue #2390).
    graph.initializer[0].dims[0] *= 7;
    let e = refused(&proto.encode_to_vec());
    assert!(
        matches!(e, PolicyError::Tract(_) | PolicyError::Panicked(_)),
        "{e}"
    );
}

#[test]
fn wrong_shapes_and_metadata_are_refused() {
    let cfg = PolicyConfig::tiny();
    let net = PolicyNet::new(&cfg, &Device::flex());
    let good = policy_model(&net, &cfg, &ExportInfo::untrained()).unwrap();

    let mut m = good.clone();
    let image = &mut m.graph.as_mut().unwrap().input[1];
    if let Some(type_proto::Value::TensorType(t)) = image.r#type.as_mut().unwrap().value.as_mut() {
        t.shape.as_mut().unwrap().dim[2].value = Some(Dim::DimValue(17));
    }
    assert!(matches!(
        refused(&m.encode_to_vec()),
        PolicyError::InputShape {
            name: INPUT_IMAGE,
            ..
        }
    ));

    let mut m = good.clone();
    m.metadata_props
        .iter_mut()
        .find(|e| e.key == KEY_CONTRACT_VERSION)
        .unwrap()
        .value = "999".into();
    assert!(matches!(
        refused(&m.encode_to_vec()),
        PolicyError::ContractVersion { model: 999, .. }
    ));

    // An image side whose square would allocate gigabytes (or overflow): refused before
    // anything is sized from it.
    for huge in ["65536", "18446744073709551615"] {
        let mut m = good.clone();
        m.metadata_props
            .iter_mut()
            .find(|e| e.key == KEY_IMAGE_SIZE)
            .unwrap()
            .value = huge.into();
        let e = refused(&m.encode_to_vec());
        assert!(
            matches!(
                e,
                PolicyError::BadMetadata {
                    key: KEY_IMAGE_SIZE,
                    ..
                }
            ),
            "{huge}: {e}"
        );
    }

    // An initializer declaring 2^34 elements (no data behind them), or a negative shape:
    // refused before tract sizes anything.
    for dims in [vec![1 << 17, 1 << 17], vec![-1, 4]] {
        let mut m = good.clone();
        let g = m.graph.as_mut().unwrap();
        let mut t = g.initializer[0].clone();
        t.dims = dims.clone();
        g.initializer[0] = t;
        let e = refused(&m.encode_to_vec());
        assert!(
            matches!(e, PolicyError::TensorTooLarge { .. }),
            "{dims:?}: {e}"
        );
    }

    // An extra output: not the contract's.
    let mut m = good.clone();
    let g = m.graph.as_mut().unwrap();
    let mut extra = g.output[0].clone();
    extra.name = "extra".into();
    g.output.push(extra);
    let e = refused(&m.encode_to_vec());
    assert!(
        matches!(e, PolicyError::Decode(ref w) if w.contains("outputs")),
        "{e}"
    );

    // Weights that are all NaN: the dry run's outputs are not finite.
    let mut m = good.clone();
    for t in &mut m.graph.as_mut().unwrap().initializer {
        if !t.raw_data.is_empty() {
            t.raw_data.fill(0xff);
        }
        t.float_data.fill(f32::NAN);
    }
    let e = refused(&m.encode_to_vec());
    assert!(matches!(e, PolicyError::NotFinite), "{e}");

    let mut m = good.clone();
    m.metadata_props.retain(|e| e.key != KEY_IMAGE_SIZE);
    assert!(matches!(
        refused(&m.encode_to_vec()),
        PolicyError::MissingMetadata(KEY_IMAGE_SIZE)
    ));

    let e = PolicyModel::from_bytes(&good.encode_to_vec(), 16).unwrap_err();
    assert!(
        matches!(
            e,
            PolicyError::GridSize {
                model: 20,
                expected: 16
            }
        ),
        "{e}"
    );
}

#[test]
fn refused_model_falls_back_to_frontier() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.onnx");
    let bytes = tiny_bytes();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let mut p = PlannerWithFallback::build(PlannerName::Policy, 0, Some(&path));
    assert!(!p.has_primary());
    assert!(
        p.last_error().unwrap().contains("truncated or corrupt"),
        "{:?}",
        p.last_error()
    );
    let g = grid();
    let pose = CameraPose::look_at(Vec3::new(7.0, 0.5, 5.0), Vec3::new(0.0, 0.0, 3.0)).unwrap();
    let r = reach(&g, &pose, 10.0);
    let c = ctx(&g, pose, 10.0, None, &r);
    let vp = p.plan(&c).expect("frontier flies");
    assert!(point_flyable(&g, &c.limits, &vp.position));
    assert_eq!(p.fallbacks(), 1);

    let good = dir.path().join("good.onnx");
    std::fs::write(&good, &bytes).unwrap();
    let mut p = PlannerWithFallback::build(PlannerName::Policy, 0, Some(&good));
    assert!(p.has_primary(), "{:?}", p.last_error());
    p.plan(&c).unwrap();
    assert_eq!(p.fallbacks(), 0);
}
