//! The reconstruction of analytic scenes: depth rendered exactly for a sphere and a plane
//! from known poses, fused, meshed, and measured against the true surface.

use hestia_core::{CameraPose, Intrinsics, SceneBox, Vec3};

use crate::synthetic::{render, ring};
use crate::{Cloud, CloudParams, Tsdf, TsdfParams, View, mesh};

fn camera() -> Intrinsics {
    Intrinsics {
        width: 120,
        height: 90,
        fx: 100.0,
        fy: 100.0,
        cx: 60.0,
        cy: 45.0,
        min_range: 0.1,
        max_range: 20.0,
    }
}

#[test]
fn a_sphere_meshes_within_a_fifth_of_a_voxel() {
    let (c, r) = (Vec3::new(0.0, 0.0, 1.5), 1.0);
    let k = camera();
    let mut tsdf = Tsdf::new(TsdfParams::default());
    let mut poses = ring(8, 4.0, 1.5, c);
    poses.extend(ring(4, 3.0, 4.5, c));
    poses.extend(ring(4, 3.0, -1.5, c));
    for pose in &poses {
        let depth = render(pose, &k, c, r, false);
        tsdf.integrate(&View::new(pose, k, &depth, &[]).unwrap());
    }
    let m = mesh::extract(&tsdf, None);
    assert!(m.triangles.len() > 5000, "{} triangles", m.triangles.len());
    let errors: Vec<f32> = m
        .vertices
        .iter()
        .map(|v| ((Vec3::from(*v) - c).norm() - r).abs())
        .collect();
    let mean = errors.iter().sum::<f32>() / errors.len() as f32;
    let worst = errors.iter().fold(0.0f32, |a, b| a.max(*b));
    assert!(mean < 0.004, "mean error {mean} m");
    assert!(worst < 0.02, "worst error {worst} m");
    // Wound outward: the signed volume is the sphere's (seen from every side, so closed).
    let volume: f32 = m
        .triangles
        .iter()
        .map(|t| {
            let [a, b, d] = t.map(|i| Vec3::from(m.vertices[i as usize]) - c);
            a.dot(&b.cross(&d)) / 6.0
        })
        .sum();
    let truth = 4.0 / 3.0 * core::f32::consts::PI * r * r * r;
    assert!(
        (volume - truth).abs() < 0.05 * truth,
        "volume {volume}, truth {truth}"
    );
    // The blocks allocated are a thin shell, not the volume around it.
    let shell = 4.0 * core::f32::consts::PI * r * r / (0.16 * 0.16);
    assert!(
        tsdf.block_count() < (6.0 * shell) as usize,
        "{} blocks",
        tsdf.block_count()
    );
}

#[test]
fn a_plane_is_flat_and_cut_to_the_box() {
    let k = camera();
    let mut tsdf = Tsdf::new(TsdfParams::default());
    let far = Vec3::new(0.0, 0.0, -100.0);
    for pose in ring(6, 2.0, 3.0, Vec3::zeros()) {
        let depth = render(&pose, &k, far, 0.5, true);
        tsdf.integrate(&View::new(&pose, k, &depth, &[]).unwrap());
    }
    let b = SceneBox::new(Vec3::new(-1.0, -1.0, -0.5), Vec3::new(1.0, 1.0, 1.0)).unwrap();
    let m = mesh::extract(&tsdf, Some(&b));
    assert!(m.triangles.len() > 2000);
    for v in &m.vertices {
        assert!(v[2].abs() < 0.005, "vertex {v:?} off the plane");
        assert!(
            v[0].abs() <= 1.0 && v[1].abs() <= 1.0,
            "vertex {v:?} outside the cut"
        );
    }
    // Faces point up, toward the cameras (the plane lies on a layer of samples, so some
    // triangles are degenerate: none points down).
    let down = m
        .triangles
        .iter()
        .filter(|t| {
            let [a, b, c] = t.map(|i| Vec3::from(m.vertices[i as usize]));
            (b - a).cross(&(c - a)).z < -1e-9
        })
        .count();
    assert_eq!(down, 0);
}

#[test]
fn the_cloud_is_on_the_surface_with_outward_normals_one_point_per_voxel() {
    let (c, r) = (Vec3::new(0.0, 0.0, 1.5), 1.0);
    let k = camera();
    let mut cloud = Cloud::new(CloudParams::default());
    let gray = vec![77; k.pixels()];
    for pose in ring(4, 4.0, 1.5, c) {
        let depth = render(&pose, &k, c, r, false);
        cloud.add(&View::new(&pose, k, &depth, &gray).unwrap());
    }
    let points = cloud.points();
    assert!(points.len() > 5_000, "{} points", points.len());
    for p in &points {
        let d = Vec3::from(p.position) - c;
        assert!(
            (d.norm() - r).abs() < 1e-3,
            "{:?} off the sphere",
            p.position
        );
        assert!(
            Vec3::from(p.normal).dot(&d.normalize()) > 0.9,
            "normal {:?}",
            p.normal
        );
        assert_eq!(p.gray, 77);
    }
    // A coarser grid merges them.
    let mut coarse = Cloud::new(CloudParams {
        voxel_m: 0.1,
        ..CloudParams::default()
    });
    let pose = ring(1, 4.0, 1.5, c)[0];
    let depth = render(&pose, &k, c, r, false);
    coarse.add(&View::new(&pose, k, &depth, &gray).unwrap());
    assert!(coarse.len() < 600, "{} points at 10 cm", coarse.len());
    // Bounded.
    let mut small = Cloud::new(CloudParams {
        max_points: 100,
        ..CloudParams::default()
    });
    small.add(&View::new(&pose, k, &depth, &gray).unwrap());
    assert_eq!(small.len(), 100);
    assert!(small.dropped() > 0);
}

#[test]
fn a_view_of_the_wrong_size_or_pose_is_refused() {
    let k = camera();
    let pose = CameraPose::new(Vec3::zeros(), 0.0, 0.0).unwrap();
    assert!(View::new(&pose, k, &[1.0; 10], &[]).is_err());
    let depth = vec![1.0; k.pixels()];
    assert!(View::new(&pose, k, &depth, &[0; 3]).is_err());
    let bad = CameraPose {
        position: Vec3::new(f32::NAN, 0.0, 0.0),
        ..pose
    };
    assert!(View::new(&bad, k, &depth, &[]).is_err());
}

#[test]
fn a_region_leaves_the_ground_out_and_keeps_the_object() {
    // A sphere standing on the ground, fused twice: everywhere, and with blocks only
    // around returns above 0.8 m (the benchmark's cut of the ground).
    let (c, r) = (Vec3::new(0.0, 0.0, 1.5), 1.0);
    let k = camera();
    let region = SceneBox::new(Vec3::new(-3.0, -3.0, 0.8), Vec3::new(3.0, 3.0, 3.0)).unwrap();
    let mut all = Tsdf::new(TsdfParams::default());
    let mut cut = Tsdf::new(TsdfParams::default());
    for pose in ring(8, 4.0, 3.0, c) {
        let depth = render(&pose, &k, c, r, true);
        let view = View::new(&pose, k, &depth, &[]).unwrap();
        all.integrate(&view);
        let done = cut.integrate_in(&view, Some(&region));
        assert!(done.blocks_touched > 0);
    }
    assert!(
        cut.block_count() * 2 < all.block_count(),
        "{} of {} blocks",
        cut.block_count(),
        all.block_count()
    );
    // The sphere above the region's floor is meshed on the sphere (8 views from one
    // ring: a few grazing ones put a vertex 2 cm off).
    let m = mesh::extract(&cut, Some(&region));
    assert!(m.triangles.len() > 1000, "{} triangles", m.triangles.len());
    let mut sum = 0.0;
    for v in &m.vertices {
        let v = Vec3::from(*v);
        let e = ((v - c).norm() - r).abs();
        assert!(v.z >= 0.8 && e < 0.03, "{v:?}");
        sum += e;
    }
    let mean = sum / m.vertices.len() as f32;
    assert!(mean < 0.005, "mean error {mean} m");
}
