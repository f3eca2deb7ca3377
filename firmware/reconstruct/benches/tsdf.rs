//! The reconstruction's cost per frame of the SITL camera (300 x 300, 82 degrees): TSDF
//! integration (2 cm voxels, 8 cm truncation) and the cloud (1 cm), on a 1 m sphere
//! standing on the ground seen from an orbit at 8 m and 5 m up, as `hestia sitl` flies
//! it; then meshing. Before the timings it prints the field's blocks and bytes after 30
//! views (its peak: it only grows) and the process's peak resident memory. The
//! `_object_only` cases fuse as `hestia bench` does, blocks only around the returns in
//! the object's box (`Tsdf::integrate_in`).
//!
//! `cargo bench -p hestia-reconstruct --bench tsdf` (one core: `taskset -c 0 cargo bench ...`).

use criterion::{Criterion, criterion_group, criterion_main};
use hestia_core::{Intrinsics, SceneBox, Vec3};
use hestia_reconstruct::synthetic::{render, ring};
use hestia_reconstruct::{Cloud, CloudParams, Tsdf, TsdfParams, View, mesh, peak_rss_bytes};

const VIEWS: usize = 30;

fn frames() -> (Intrinsics, Vec<(hestia_core::CameraPose, Vec<f32>)>) {
    let k = Intrinsics::default();
    let c = Vec3::new(0.0, 0.0, 1.0);
    let frames = ring(VIEWS, 8.0, 5.0, c)
        .into_iter()
        .map(|p| {
            let d = render(&p, &k, c, 1.0, true);
            (p, d)
        })
        .collect();
    (k, frames)
}

fn bench(c: &mut Criterion) {
    let (k, frames) = frames();
    let views: Vec<View<'_>> = frames
        .iter()
        .map(|(p, d)| View::new(p, k, d, &[]).expect("a valid view"))
        .collect();
    let mut full = Tsdf::new(TsdfParams::default());
    for v in &views {
        full.integrate(v);
    }
    let m = mesh::extract(&full, None);
    let one = full.clone().integrate(&views[0]);
    eprintln!(
        "one frame into it: {} blocks touched, {} voxels updated",
        one.blocks_touched, one.voxels_updated
    );
    eprintln!(
        "tsdf after {VIEWS} views: {} blocks, {:.1} MiB; mesh {} vertices, {} triangles; peak RSS {:.1} MiB",
        full.block_count(),
        full.bytes() as f64 / (1 << 20) as f64,
        m.vertices.len(),
        m.triangles.len(),
        peak_rss_bytes().unwrap_or(0) as f64 / (1 << 20) as f64
    );
    let mut g = c.benchmark_group("reconstruct");
    g.sample_size(20);
    // Steady state: each frame into a field that has seen the orbit.
    let mut i = 0;
    g.bench_function("tsdf_integrate_frame_300x300", |b| {
        b.iter(|| {
            i = (i + 1) % views.len();
            full.integrate(&views[i])
        })
    });
    // The benchmark's way (`hestia bench`'s F-scores): blocks only around the returns in
    // the object's box above the ground (here from 0.5 m), the ground's left out.
    let region =
        SceneBox::new(Vec3::new(-1.3, -1.3, 0.5), Vec3::new(1.3, 1.3, 2.3)).expect("a valid box");
    let mut object = Tsdf::new(TsdfParams::default());
    for v in &views {
        object.integrate_in(v, Some(&region));
    }
    let one = object.clone().integrate_in(&views[0], Some(&region));
    eprintln!(
        "object only: {} blocks, {:.1} MiB after {VIEWS} views; one frame: {} blocks touched, {} voxels updated",
        object.block_count(),
        object.bytes() as f64 / (1 << 20) as f64,
        one.blocks_touched,
        one.voxels_updated
    );
    g.bench_function("tsdf_integrate_frame_300x300_object_only", |b| {
        b.iter(|| {
            i = (i + 1) % views.len();
            object.integrate_in(&views[i], Some(&region))
        })
    });
    g.bench_function("mesh_30_views_object_only", |b| {
        b.iter(|| mesh::extract(&object, Some(&region)))
    });
    let mut cloud = Cloud::new(CloudParams::default());
    g.bench_function("cloud_add_frame_300x300", |b| {
        b.iter(|| {
            i = (i + 1) % views.len();
            cloud.add(&views[i])
        })
    });
    g.bench_function("mesh_30_views", |b| b.iter(|| mesh::extract(&full, None)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
