use super::*;
use crate::mesh::TriMesh;

fn v3(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, y, z)
}

fn small_k() -> Intrinsics {
    Intrinsics::default().scaled(120, 100)
}

fn renderers(mesh: &TriMesh) -> Vec<(&'static str, Box<dyn DepthRenderer>)> {
    let s = SceneBox::default();
    vec![
        ("raster", Box::new(Rasteriser::new(mesh, &s))),
        ("raycast", Box::new(RayCaster::new(mesh, &s))),
    ]
}

/// World direction of pixel (u, v), from the core's own pose maths.
fn world_ray(k: &Intrinsics, pose: &CameraPose, u: u32, v: u32) -> Vec3 {
    pose.rotation() * k.pixel_ray(u, v)
}

#[test]
fn ground_plane_matches_analytic_depth() {
    let k = small_k();
    let pose = CameraPose::new(v3(1.0, -2.0, 5.0), 0.4, 0.6).unwrap();
    for (name, r) in renderers(&TriMesh::default()) {
        let f = r.render(&k, &pose).unwrap();
        let mut ground = 0;
        for v in 0..k.height {
            for u in 0..k.width {
                let i = (v * k.width + u) as usize;
                let d = world_ray(&k, &pose, u, v);
                if d.z < 0.0 {
                    let t = -5.0 / d.z;
                    let p = pose.position + d * t;
                    if p.x.abs() < 9.9 && p.y.abs() < 9.9 {
                        assert_eq!(f.surface[i], Surface::Ground, "{name} {u} {v}");
                        assert!(
                            (f.depth[i] - t).abs() < 1e-3 * t,
                            "{name}: {} vs {t}",
                            f.depth[i]
                        );
                        ground += 1;
                    }
                } else {
                    assert_eq!(f.surface[i], Surface::None, "{name}");
                    assert_eq!(f.depth[i], NO_HIT);
                    assert_eq!(f.gray[i], 0.0);
                }
            }
        }
        assert!(ground > 1000, "{name}: {ground}");
        assert!(f.gray.iter().all(|g| (0.0..=1.0).contains(g)));
    }
}

#[test]
fn box_front_face_matches_analytic_depth() {
    let mesh = TriMesh::cuboid(v3(-1.0, -1.0, 0.0), v3(1.0, 1.0, 2.0));
    let k = small_k();
    // Looking along +x at the box's -x face from 5 m: that face is at z-depth 5.
    let pose = CameraPose::new(v3(-6.0, 0.0, 1.0), 0.0, 0.0).unwrap();
    for (name, r) in renderers(&mesh) {
        let f = r.render(&k, &pose).unwrap();
        let mut on_face = 0;
        for v in 0..k.height {
            for u in 0..k.width {
                let i = (v * k.width + u) as usize;
                let p = pose.position + world_ray(&k, &pose, u, v) * 5.0;
                // Stay a little inside the face's edges (edge pixels may go either way).
                if p.y.abs() < 0.97 && p.z > 0.03 && p.z < 1.97 {
                    assert_eq!(f.surface[i], Surface::Object, "{name} {u} {v}");
                    assert!((f.depth[i] - 5.0).abs() < 1e-3, "{name}: {}", f.depth[i]);
                    on_face += 1;
                } else if p.y.abs() > 1.03 && p.z > 1.0 {
                    assert_ne!(f.surface[i], Surface::Object, "{name} {u} {v}");
                }
            }
        }
        assert!(on_face > 200, "{name}: {on_face}");
        assert_eq!(on_face, f.count(Surface::Object).min(on_face));
    }
}

#[test]
fn near_plane_clipping_of_a_wall_passing_behind_the_camera() {
    // A long wall in the plane y = 2 running from behind the camera to far ahead.
    let mesh = TriMesh::cuboid(v3(-50.0, 2.0, 0.0), v3(50.0, 2.5, 9.0));
    let k = small_k();
    let pose = CameraPose::new(v3(0.0, 0.0, 5.0), 0.0, 0.0).unwrap();
    for (name, r) in renderers(&mesh) {
        let f = r.render(&k, &pose).unwrap();
        let mut checked = 0;
        for v in 0..k.height {
            for u in 0..k.width {
                let d = world_ray(&k, &pose, u, v);
                if d.y <= 0.0 {
                    continue;
                }
                let t = 2.0 / d.y;
                let p = pose.position + d * t;
                if p.z > 0.1 && p.z < 8.9 && p.x.abs() < 49.0 {
                    let i = (v * k.width + u) as usize;
                    assert_eq!(f.surface[i], Surface::Object, "{name} {u} {v}");
                    assert!(
                        (f.depth[i] - t).abs() < 2e-3 * t,
                        "{name}: {} vs {t}",
                        f.depth[i]
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000, "{name}: {checked}");
    }
}

/// Several boxes and a tilted slab: a scene with occlusions.
fn clutter() -> TriMesh {
    let mut m = TriMesh::cuboid(v3(-3.0, -2.0, 0.0), v3(1.0, 2.0, 3.0));
    m.append(&TriMesh::cuboid(v3(1.5, -1.0, 0.0), v3(2.5, 0.0, 5.0)));
    m.append(&TriMesh::cuboid(v3(-3.5, -2.5, 3.0), v3(2.0, 2.5, 3.3)));
    let mut slab = TriMesh::cuboid(v3(-1.0, -4.0, 0.0), v3(1.0, -3.0, 2.0));
    slab.map_vertices(|p| v3(p.x + 0.3 * p.z, p.y, p.z));
    m.append(&slab);
    m
}

#[test]
fn rasteriser_and_ray_caster_agree() {
    let mesh = clutter();
    let s = SceneBox::default();
    let a = Rasteriser::new(&mesh, &s);
    let b = RayCaster::new(&mesh, &s);
    let k = small_k();
    for pose in [
        CameraPose::look_at(v3(0.0, -9.0, 6.0), v3(0.0, 0.0, 0.0)).unwrap(),
        CameraPose::look_at(v3(7.0, 5.0, 2.0), v3(0.0, 0.0, 2.0)).unwrap(),
        CameraPose::look_at(v3(-2.0, 3.0, 9.0), v3(0.0, 0.0, 0.0)).unwrap(),
    ] {
        let fa = a.render(&k, &pose).unwrap();
        let fb = b.render(&k, &pose).unwrap();
        let n = fa.depth.len();
        let same_surface = fa
            .surface
            .iter()
            .zip(&fb.surface)
            .filter(|(x, y)| x == y)
            .count();
        assert!(
            same_surface as f32 > 0.99 * n as f32,
            "{same_surface} of {n}"
        );
        let mut close = 0;
        let mut both = 0;
        for i in 0..n {
            if fa.surface[i] == fb.surface[i] && fa.surface[i] != Surface::None {
                both += 1;
                if (fa.depth[i] - fb.depth[i]).abs() < 1e-3 * fa.depth[i] {
                    close += 1;
                }
            }
        }
        assert!(fa.count(Surface::Object) > 500);
        assert!(close as f32 > 0.995 * both as f32, "{close} of {both}");
        // Parallel rendering gives the same image.
        assert_eq!(a.render_par(&k, &pose).unwrap(), fa);
        assert_eq!(b.render_par(&k, &pose).unwrap(), fb);
    }
}

#[test]
fn shading_is_lambertian_and_two_sided() {
    // A horizontal square seen from above and from below lights the same on the side
    // facing the light; the sky is 0 and gray stays in [0, 1].
    let mut mesh = TriMesh::cuboid(v3(-2.0, -2.0, 3.0), v3(2.0, 2.0, 3.01));
    mesh.triangles.truncate(2); // bottom face only, wound downwards
    let k = small_k();
    let r = Rasteriser::new(&mesh, &SceneBox::default());
    let above = r
        .render(&k, &CameraPose::new(v3(0.0, 0.0, 8.0), 0.0, 1.5).unwrap())
        .unwrap();
    let c = (50 * k.width + 60) as usize;
    assert_eq!(above.surface[c], Surface::Object);
    let lit = OBJECT_ALBEDO * (AMBIENT + (1.0 - AMBIENT) * LIGHT_DIR[2]);
    assert!(
        (above.gray[c] - lit).abs() < 1e-4,
        "{} vs {lit}",
        above.gray[c]
    );
    let below = r
        .render(&k, &CameraPose::new(v3(0.0, 0.0, 1.0), 0.0, -1.0).unwrap())
        .unwrap();
    let c = (10 * k.width + 60) as usize;
    assert_eq!(below.surface[c], Surface::Object);
    assert!((below.gray[c] - OBJECT_ALBEDO * AMBIENT).abs() < 1e-4);
}

#[test]
fn bad_inputs_are_errors() {
    let r = Rasteriser::new(&TriMesh::default(), &SceneBox::default());
    let bad = Intrinsics {
        width: 0,
        ..Intrinsics::default()
    };
    let pose = CameraPose::new(v3(0.0, 0.0, 5.0), 0.0, 0.5).unwrap();
    assert!(matches!(
        r.render(&bad, &pose),
        Err(RenderError::Intrinsics(_))
    ));
    let nan = CameraPose {
        position: v3(f32::NAN, 0.0, 0.0),
        ..pose
    };
    assert!(matches!(
        r.render(&Intrinsics::default(), &nan),
        Err(RenderError::Pose(_))
    ));
    // A mesh with a dangling index still renders (the triangle is dropped).
    let mut m = TriMesh::cuboid(v3(0.0, 0.0, 0.0), v3(1.0, 1.0, 1.0));
    m.triangles[0] = [0, 1, 99];
    let rc = RayCaster::new(&m, &SceneBox::default());
    assert!(rc.render(&small_k(), &pose).is_ok());
    assert_eq!(Rasteriser::new(&m, &SceneBox::default()).triangles(), 11);
}

#[test]
fn planner_frame_derived_from_the_metric_frame_matches_a_direct_render() {
    let m = clutter();
    let r = Renderer::new(&m, &SceneBox::default());
    let coarse = Intrinsics::default().scaled(100, 100);
    let fine = Intrinsics::default().scaled(300, 300);
    assert_eq!(super::subsample_factor(&fine, &coarse), Some(3));
    assert_eq!(
        super::subsample_factor(&Intrinsics::default().scaled(200, 200), &coarse),
        None
    );
    assert_eq!(super::subsample_factor(&coarse, &coarse), Some(1));
    let pose = CameraPose::look_at(v3(-6.0, -8.0, 6.0), v3(0.0, 0.0, 1.5)).unwrap();
    let direct = r.render(&coarse, &pose).unwrap();
    let mut derived = Image::default();
    derived.subsample_from(&r.render(&fine, &pose).unwrap(), 3);
    assert_eq!((derived.width, derived.height), (100, 100));
    // Same rays: the same surface everywhere but at a few silhouette pixels, and the
    // same depth up to float rounding.
    let mut differ = 0;
    for i in 0..direct.depth.len() {
        if direct.surface[i] != derived.surface[i] {
            differ += 1;
            continue;
        }
        if direct.surface[i] != Surface::None {
            let (a, b) = (direct.depth[i], derived.depth[i]);
            assert!((a - b).abs() <= 1e-4 * a, "pixel {i}: {a} vs {b}");
            assert!((direct.gray[i] - derived.gray[i]).abs() < 1e-4);
        }
    }
    assert!(differ <= 20, "{differ} pixels differ in surface");
}

#[test]
fn a_rolled_frame_sees_the_ground_where_its_rotation_says() {
    // Level and looking east from 5 m: unrolled, the ground is in the image's lower half
    // (within the 20 m scene, its lowest rows); rolled 90 degrees (image right pointing
    // down), in its right half.
    let k = Intrinsics::default().scaled(64, 64);
    let pose = CameraPose::new(v3(0.0, 0.0, 5.0), 0.0, 0.0).unwrap();
    let rolled = CameraFrame {
        position: pose.position,
        rotation: nalgebra::Matrix3::from_columns(&[-Vec3::z(), Vec3::y(), Vec3::x()]),
    };
    for (name, r) in renderers(&TriMesh::default()) {
        let level = r.render(&k, &pose).unwrap();
        let mut f = Image::default();
        r.render_frame_par_into(&k, &rolled, &mut f).unwrap();
        for v in 0..k.height {
            for u in 0..k.width {
                let i = (v * k.width + u) as usize;
                // Above the horizon never; 56 pixels in, 40 degrees down, always.
                let (rolled, level) = (f.surface[i], level.surface[i]);
                let is_ground = |s: Surface, c: u32| match c {
                    0..31 => assert_ne!(s, Surface::Ground, "{name} ({u}, {v})"),
                    56.. => assert_eq!(s, Surface::Ground, "{name} ({u}, {v})"),
                    _ => {}
                };
                is_ground(rolled, u);
                is_ground(level, v);
            }
        }
        // A 5-DoF pose renders bit for bit as the frame made from it.
        let mut same = Image::default();
        r.render_frame_into(&k, &CameraFrame::from(&pose), &mut same)
            .unwrap();
        assert_eq!(same.depth, level.depth, "{name}");
    }
}
