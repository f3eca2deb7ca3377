//! Onboard planning latency per view: fusion of a 300x300 depth frame, the policy's
//! inference (tract, optimised plan, one core) and snapping. Uses
//! `models/hestia-default.onnx` when it exists, else a random network of the default
//! widths (same cost). Run: `cargo bench -p hestia-train --bench onboard`.
//! Prints median and p99 besides criterion's report.

use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use hestia_core::camera::{CameraPose, Intrinsics};
use hestia_core::fusion::DepthImage;
use hestia_core::planner::{ImageView, PlanContext, Planner};
use hestia_core::snap::FlightLimits;
use hestia_core::{Grid20, SceneBox, Vec3};
use hestia_firmware::policy::{PolicyModel, PolicyPlanner};
use hestia_train::burn::prelude::*;
use hestia_train::onnx::{ExportInfo, export_policy};
use hestia_train::testing::perturb_net;
use hestia_train::{PolicyConfig, PolicyNet};

/// Analytic depth of a scene with a ground plane and a sphere (radius 3 m at (0, 0, 3)).
fn depth_frame(k: &Intrinsics, pose: &CameraPose) -> Vec<f32> {
    let rot = pose.rotation();
    let c = Vec3::new(0.0, 0.0, 3.0);
    let mut out = vec![f32::INFINITY; k.pixels()];
    for v in 0..k.height {
        for u in 0..k.width {
            let ray_cam = k.pixel_ray(u, v);
            let dir = rot * ray_cam; // z-depth 1 along this ray
            let o = pose.position;
            let mut t = f32::INFINITY;
            if dir.z < -1e-6 {
                t = -o.z / dir.z;
            }
            let oc = o - c;
            let (a, b, cc) = (dir.dot(&dir), 2.0 * oc.dot(&dir), oc.dot(&oc) - 9.0);
            let disc = b * b - 4.0 * a * cc;
            if disc >= 0.0 {
                let ts = (-b - disc.sqrt()) / (2.0 * a);
                if ts > 0.0 {
                    t = t.min(ts);
                }
            }
            out[(v * k.width + u) as usize] = t;
        }
    }
    out
}

fn model_bytes() -> Vec<u8> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/hestia-default.onnx"
    );
    if let Ok(b) = std::fs::read(path) {
        eprintln!("bench: {path}");
        return b;
    }
    eprintln!("bench: random network with default widths");
    let cfg = PolicyConfig::default();
    let d = Device::flex();
    let mut net = PolicyNet::new(&cfg, &d);
    perturb_net(&mut net, &d);
    export_policy(&net, &cfg, &ExportInfo::untrained()).expect("export")
}

fn bench(c: &mut Criterion) {
    let model = PolicyModel::from_bytes(&model_bytes(), 20).expect("model loads");
    let mut planner = PolicyPlanner::<20>::new(model).expect("planner");
    let k = Intrinsics::default();
    let poses: Vec<CameraPose> = (0..8)
        .map(|i| {
            let a = i as f32 * 0.785;
            CameraPose::look_at(
                Vec3::new(8.0 * a.cos(), 8.0 * a.sin(), 6.0),
                Vec3::new(0.0, 0.0, 3.0),
            )
            .unwrap()
        })
        .collect();
    let frames: Vec<Vec<f32>> = poses.iter().map(|p| depth_frame(&k, p)).collect();
    let gray: Vec<f32> = (0..k.pixels()).map(|i| (i % 97) as f32 / 97.0).collect();
    let limits = FlightLimits::new(SceneBox::default(), 10.0, 1.0).unwrap();
    let mut grid = Grid20::new(SceneBox::default());
    let fuse = |grid: &mut Grid20, p: &CameraPose, f: &[f32]| {
        let image = DepthImage {
            width: k.width,
            height: k.height,
            data: f,
        };
        grid.fuse_depth(&k, p, &image, 1).unwrap();
    };
    // Warm the grid with every frame once so that there is free space to snap to.
    for (p, f) in poses.iter().zip(&frames) {
        fuse(&mut grid, p, f);
    }
    let mut i = 0usize;
    let mut one_view = |grid: &mut Grid20| {
        let p = &poses[i % poses.len()];
        let f = &frames[i % frames.len()];
        i += 1;
        fuse(grid, p, f);
        let ctx = PlanContext {
            grid,
            pose: *p,
            limits,
            intrinsics: k,
            views_taken: 1,
            budget: 30,
            image: Some(ImageView {
                width: 300,
                height: 300,
                data: &gray,
            }),
        };
        planner.plan(&ctx)
    };
    // Median and p99 over many views, measured directly.
    let mut times: Vec<f64> = (0..300)
        .map(|_| {
            let t = Instant::now();
            let r = one_view(&mut grid);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(r).ok();
            dt
        })
        .collect();
    times.sort_by(f64::total_cmp);
    eprintln!(
        "onboard planning per view (fusion 300x300 + inference + snap): median {:.2} ms, p99 {:.2} ms",
        times[times.len() / 2],
        times[(times.len() * 99) / 100]
    );
    c.bench_function("onboard_view_fusion_inference_snap", |b| {
        b.iter(|| one_view(&mut grid))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
