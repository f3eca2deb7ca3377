//! Core hot paths: fusing a 300 x 300 frame, snapping, packing the observation, the
//! route search (typical and worst case) and a route, a frontier plan and the policy's
//! candidate rows. `cargo bench -p hestia-core`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hestia_core::fusion::DepthImage;
use hestia_core::limits::FlightLimits;
use hestia_core::planner::{CandidateSampler, CandidateSet, Frontier, FrontierConfig, Planner};
use hestia_core::route::Reach;
use hestia_core::snap::nearest_collision_free;
use hestia_core::{CameraPose, Grid20, Intrinsics, SceneBox, Vec3};

fn scene() -> (Intrinsics, CameraPose, Vec<f32>) {
    let k = Intrinsics::default();
    let pose = CameraPose::look_at(Vec3::new(0.0, -9.0, 6.0), Vec3::new(0.0, 0.0, 0.0)).unwrap();
    let boxes = [
        SceneBox::new(Vec3::new(-3.0, -2.0, 0.0), Vec3::new(3.0, 2.0, 5.0)).unwrap(),
        SceneBox::new(Vec3::new(-1.0, -1.0, 5.0), Vec3::new(1.0, 1.0, 7.5)).unwrap(),
        SceneBox::new(Vec3::new(-10.0, -10.0, -1.0), Vec3::new(10.0, 10.0, 0.0)).unwrap(),
    ];
    let depth = common::box_depth(&k, &pose, &boxes);
    (k, pose, depth)
}

fn benches(c: &mut Criterion) {
    let (k, pose, depth) = scene();
    let image = DepthImage::new(&k, &depth);
    let mut grid = Box::new(Grid20::new(SceneBox::default()));
    c.bench_function("fuse 300x300 frame", |b| {
        b.iter(|| {
            grid.reset();
            black_box(grid.fuse_depth(&k, &pose, &image, 1).unwrap());
        })
    });
    grid.reset();
    grid.fuse_depth(&k, &pose, &image, 1).unwrap();
    let limits = FlightLimits::new(SceneBox::default(), 10.0, 1.0).unwrap();
    // A target inside the object: the worst case, a full pass over the grid.
    c.bench_function("snap blocked target", |b| {
        b.iter(|| {
            black_box(nearest_collision_free(
                &grid,
                &limits,
                &Vec3::new(0.0, 0.0, 2.0),
            ))
        })
    });
    let gray = vec![0.5f32; k.pixels()];
    let mut obs = common::Observation::new();
    c.bench_function("pack observation (grid + pose + 64x64 image)", |b| {
        b.iter(|| {
            obs.write(&grid, &pose, &gray);
            black_box(&obs.grid);
        })
    });
    let mut frontier = Box::new(Frontier::<20>::new(FrontierConfig::default(), 7));
    let mut reach = Box::new(Reach::<20>::new(SceneBox::default()));
    c.bench_function("route search from the first view", |b| {
        b.iter(|| reach.compute(&grid, &limits, 1, black_box(&pose.position)))
    });
    // The worst case of the search: everything observed free, every voxel settled.
    let mut open = Box::new(Grid20::new(SceneBox::default()));
    for v in hestia_core::scene::voxels::<20>() {
        open.set(v, hestia_core::grid::LOGODDS_FREE, 0);
    }
    let corner = Vec3::new(-8.5, -8.5, 1.5);
    c.bench_function("route search, all free (worst case)", |b| {
        b.iter(|| reach.compute(&open, &limits, 1, black_box(&corner)))
    });
    reach.compute(&open, &limits, 1, &corner);
    let far = Vec3::new(8.5, 8.5, 10.5);
    c.bench_function("route to the far corner, all free", |b| {
        b.iter(|| black_box(reach.route(black_box(&far)).unwrap()))
    });
    reach.compute(&grid, &limits, 1, &pose.position);
    let ctx = common::first_view(&grid, pose, limits, k, &reach);
    c.bench_function("frontier plan", |b| {
        b.iter(|| black_box(frontier.plan(&ctx).unwrap()))
    });
    let mut sampler = Box::new(CandidateSampler::<20>::new(7));
    let mut set = Box::new(CandidateSet::default());
    c.bench_function("candidate rows (96 candidates)", |b| {
        b.iter(|| {
            sampler.sample(&ctx, &mut set).unwrap();
            black_box(&set.rows);
        })
    });
}

criterion_group!(core, benches);
criterion_main!(core);
