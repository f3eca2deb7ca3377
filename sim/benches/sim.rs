//! Simulator benchmarks: 300 x 300 depth + gray frames on a 50k-triangle mesh on one
//! core (both renderers), ground-truth build time (with the evaluation grid), the
//! evaluation's per-view work on a 900 x 900 metric frame (render, derived planner
//! frame, evaluation grid + captured cloud + point coverage, Chamfer), and environment
//! steps per second on two cores.
//!
//! `CARGO_TARGET_DIR=... cargo bench -p hestia-sim --bench sim`

use std::sync::Arc;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use hestia_core::observation::{POSE_LEN, grid_tensor_len};
use hestia_core::{CameraPose, Intrinsics, SceneBox, Vec3};
use hestia_sim::env::{Action, EnvConfig, PlacedScene, SceneSource, VecEnv};
use hestia_sim::mesh::TriMesh;
use hestia_sim::metrics::EpisodeMetrics;
use hestia_sim::render::{DepthRenderer, Image, Rasteriser, RayCaster};
use hestia_sim::truth::{GroundTruth, TruthOptions};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A bumpy sphere on a plinth: `2 * rings * segments + 12` triangles (50,012 here).
fn bench_mesh() -> TriMesh {
    let (rings, segments) = (125u32, 200u32);
    let mut m = TriMesh::default();
    let c = Vec3::new(0.0, 0.0, 4.5);
    for i in 0..=rings {
        let th = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segments {
            let ph = std::f32::consts::TAU * j as f32 / segments as f32;
            let r = 3.2 + 0.15 * (5.0 * th).sin() * (7.0 * ph).cos();
            m.vertices
                .push(c + Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()) * r);
        }
    }
    for i in 0..rings {
        for j in 0..segments {
            let a = i * segments + j;
            let b = i * segments + (j + 1) % segments;
            let (a2, b2) = (a + segments, b + segments);
            m.triangles.push([a, a2, b]);
            m.triangles.push([b, a2, b2]);
        }
    }
    m.append(&TriMesh::cuboid(
        Vec3::new(-2.5, -2.5, 0.0),
        Vec3::new(2.5, 2.5, 1.5),
    ));
    m
}

fn poses() -> [(&'static str, CameraPose); 2] {
    [
        (
            "eval_start",
            CameraPose::look_at(Vec3::new(0.0, -9.0, 6.0), Vec3::new(0.0, 0.0, 0.0)).unwrap(),
        ),
        (
            "close",
            CameraPose::look_at(Vec3::new(5.5, -4.0, 4.0), Vec3::new(0.0, 0.0, 4.0)).unwrap(),
        ),
    ]
}

fn render(c: &mut Criterion) {
    let mesh = bench_mesh();
    let scene = SceneBox::default();
    let k = Intrinsics::default();
    let raster = Rasteriser::new(&mesh, &scene);
    let rays = RayCaster::new(&mesh, &scene);
    let mut g = c.benchmark_group("render_300x300_50k_tris_1core");
    g.sample_size(20)
        .measurement_time(Duration::from_secs(4))
        .throughput(Throughput::Elements(1));
    let mut frame = Image::default();
    for (name, pose) in poses() {
        g.bench_function(format!("raster/{name}"), |b| {
            b.iter(|| raster.render_into(&k, &pose, &mut frame).unwrap())
        });
        g.bench_function(format!("raycast/{name}"), |b| {
            b.iter(|| DepthRenderer::render_into(&rays, &k, &pose, &mut frame).unwrap())
        });
    }
    g.finish();
}

fn truth(c: &mut Criterion) {
    let mesh = bench_mesh();
    let scene = SceneBox::default();
    let mut g = c.benchmark_group("truth_50k_tris");
    g.sample_size(10).measurement_time(Duration::from_secs(4));
    g.bench_function("build_100k_points", |b| {
        b.iter(|| GroundTruth::<20>::build(&mesh, &scene, &TruthOptions::default()).unwrap())
    });
    g.bench_function("build_no_points", |b| {
        b.iter(|| {
            GroundTruth::<20>::build(
                &mesh,
                &scene,
                &TruthOptions {
                    points: 0,
                    ..Default::default()
                },
            )
            .unwrap()
        })
    });
    g.bench_function("renderer_new", |b| {
        b.iter(|| Rasteriser::new(&mesh, &scene))
    });
    g.finish();
}

fn evaluation(c: &mut Criterion) {
    let mesh = bench_mesh();
    let scene = SceneBox::default();
    let placed = PlacedScene::<20>::new(&mesh, &scene, &TruthOptions::default()).unwrap();
    let cfg = EnvConfig::default();
    let (k, planner) = (cfg.eval_camera, cfg.camera);
    let mut g = c.benchmark_group("evaluation_900x900_50k_tris_1core");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .throughput(Throughput::Elements(1));
    let mut frame = Image::default();
    let mut small = Image::default();
    for (name, pose) in poses() {
        g.bench_function(format!("render_metric_frame/{name}"), |b| {
            b.iter(|| {
                placed
                    .renderer()
                    .render_into(&k, &pose, &mut frame)
                    .unwrap()
            })
        });
        placed
            .renderer()
            .render_into(&k, &pose, &mut frame)
            .unwrap();
        g.bench_function(format!("derive_planner_frame/{name}"), |b| {
            b.iter(|| small.subsample_from(&frame, 3))
        });
        g.bench_function(format!("render_planner_frame_directly/{name}"), |b| {
            b.iter(|| {
                placed
                    .renderer()
                    .render_into(&planner, &pose, &mut small)
                    .unwrap()
            })
        });
        g.bench_function(format!("metrics_add_frame/{name}"), |b| {
            b.iter_batched(
                || EpisodeMetrics::new(placed.truth()),
                |mut m| m.add_frame(placed.truth(), &frame, &k, &pose),
                criterion::BatchSize::LargeInput,
            )
        });
    }
    let mut m = EpisodeMetrics::new(placed.truth());
    for (_, pose) in poses() {
        placed
            .renderer()
            .render_into(&k, &pose, &mut frame)
            .unwrap();
        m.add_frame(placed.truth(), &frame, &k, &pose);
    }
    g.bench_function("chamfer_two_views", |b| {
        b.iter(|| m.chamfer(placed.truth()))
    });
    g.finish();
}

fn env_steps(c: &mut Criterion) {
    let mesh = bench_mesh();
    let scene = SceneBox::default();
    let placed = Arc::new(PlacedScene::<20>::new(&mesh, &scene, &TruthOptions::default()).unwrap());
    let source: Arc<dyn SceneSource> = Arc::new(move |_: &mut ChaCha8Rng| placed.clone());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let n = 8;
    let mut g = c.benchmark_group("env_steps_2cores");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(6))
        .throughput(Throughput::Elements(n as u64));
    for (name, cfg) in [
        ("render300_obs300", EnvConfig::default()),
        ("render300_obs64", EnvConfig::with_sizes(300, 64)),
    ] {
        let mut envs = pool
            .install(|| VecEnv::new(cfg, n, 7, source.clone()))
            .unwrap();
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let il = cfg.image_width * cfg.image_height;
        let (mut og, mut op, mut oi) = (
            vec![0.0; n * grid_tensor_len::<20>()],
            vec![0.0; n * POSE_LEN],
            vec![0.0; n * il],
        );
        g.bench_function(format!("vec8/{name}"), |b| {
            b.iter(|| {
                let actions: Vec<Action> = (0..n)
                    .map(|_| Action {
                        lookat: [rng.random(), rng.random(), rng.random::<f32>() * 0.4],
                        position: [
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-0.9..0.0),
                        ],
                    })
                    .collect();
                pool.install(|| {
                    envs.step(&actions).unwrap();
                    envs.observe(&mut og, &mut op, &mut oi).unwrap();
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, render, truth, evaluation, env_steps);
criterion_main!(benches);
