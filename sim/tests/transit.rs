//! Transit checks: the crossings and closest approaches of hand-made routes past a unit
//! box (computed by hand), and an episode whose every recorded route joins its views and
//! keeps clear of the object.

use std::sync::Arc;

use hestia_core::planner::{Frontier, FrontierConfig};
use hestia_core::route::DEFAULT_VEHICLE_RADIUS_M;
use hestia_core::{DEFAULT_G, SceneBox, Vec3};
use hestia_sim::dataset::MeshSource;
use hestia_sim::env::{EnvConfig, EvalEnv, PlacedScene};
use hestia_sim::episode::run_episode;
use hestia_sim::mesh::TriMesh;
use hestia_sim::placement::Placement;
use hestia_sim::procedural::Kind;
use hestia_sim::surface::Surface;
use hestia_sim::transit::{check, leg};
use hestia_sim::truth::TruthOptions;

const R: f32 = DEFAULT_VEHICLE_RADIUS_M;

fn v(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, y, z)
}

/// The unit box x, y, z in [0, 1] resting on the ground, and a ground quad 20 m wide
/// under it (as a file mesh might bring).
fn box_on_a_ground_quad() -> Surface {
    let mut m = TriMesh::cuboid(Vec3::zeros(), Vec3::repeat(1.0));
    m.append(&TriMesh {
        vertices: vec![
            v(-10.0, -10.0, 0.0),
            v(10.0, -10.0, 0.0),
            v(10.0, 10.0, 0.0),
            v(-10.0, 10.0, 0.0),
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    });
    Surface::new(&m, SceneBox::default().min.z).unwrap()
}

fn close(a: Option<f32>, b: f32) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-4)
}

#[test]
fn crossings_and_closest_approaches_past_a_unit_box_are_the_hand_computed_ones() {
    let m = box_on_a_ground_quad();
    // The quad's two triangles and the box's two bottom ones are ground.
    assert_eq!((m.triangles(), m.ground_triangles()), (10, 4));

    // Through the box along x at mid-height: two faces, one crossing leg.
    let through = leg(&m, v(-1.0, 0.5, 0.5), v(2.0, 0.5, 0.5));
    assert!(
        through.crosses && through.closest_m == Some(0.0),
        "{through:?}"
    );
    // Ending inside the box: it crosses the face it entered by.
    assert!(leg(&m, v(-1.0, 0.5, 0.5), v(0.5, 0.5, 0.5)).crosses);
    // Along the +x face, 0.2 m from it: no crossing, 0.2 m.
    let skim = leg(&m, v(1.2, -1.0, 0.5), v(1.2, 2.0, 0.5));
    assert!(!skim.crosses && close(skim.closest_m, 0.2), "{skim:?}");
    // 1 m from the face; 0.5 m over the top.
    assert!(close(
        leg(&m, v(2.0, -1.0, 0.5), v(2.0, 2.0, 0.5)).closest_m,
        1.0
    ));
    assert!(close(
        leg(&m, v(-1.0, 0.5, 1.5), v(2.0, 0.5, 1.5)).closest_m,
        0.5
    ));
    // Past the vertical edge at (1, 1): sqrt(0.3^2 + 0.3^2).
    let corner = leg(&m, v(2.0, 2.0, 0.5), v(1.3, 1.3, 0.5));
    assert!(close(corner.closest_m, 0.18f32.sqrt()), "{corner:?}");
    // 0.2 m over the ground quad, 4 m from the box: the ground is not the object.
    let low = leg(&m, v(5.0, -5.0, 0.2), v(5.0, 5.0, 0.2));
    assert!(!low.crosses && close(low.closest_m, 4.0), "{low:?}");
    // A leg of no length is its point.
    assert!(close(
        leg(&m, v(1.5, 0.5, 0.5), v(1.5, 0.5, 0.5)).closest_m,
        0.5
    ));

    // Whole routes: the legs crossing, the least approach, a crash below 0.35 m.
    let through_then_away = check(
        &m,
        &[v(-1.0, 0.5, 0.5), v(2.0, 0.5, 0.5), v(2.0, 2.0, 0.5)],
        R,
    );
    assert_eq!(through_then_away.crossings, 1);
    assert_eq!(through_then_away.closest_m, Some(0.0));
    assert!(through_then_away.crash);
    assert!((through_then_away.length_m - 4.5).abs() < 1e-5);
    let twice = check(
        &m,
        &[
            v(-1.0, 0.5, 0.5),
            v(2.0, 0.5, 0.5),
            v(0.5, 2.0, 0.5),
            v(0.5, -1.0, 0.5),
        ],
        R,
    );
    assert_eq!(twice.crossings, 2);
    let grazing = check(
        &m,
        &[v(1.2, -1.0, 0.5), v(1.2, 2.0, 0.5), v(2.0, 2.0, 0.5)],
        R,
    );
    assert_eq!(grazing.crossings, 0);
    assert!(
        close(grazing.closest_m, 0.2) && grazing.crash,
        "{grazing:?}"
    );
    let clear = check(
        &m,
        &[v(2.0, -1.0, 0.5), v(2.0, 2.0, 0.5), v(5.0, 5.0, 0.2)],
        R,
    );
    assert_eq!(clear.crossings, 0);
    assert!(close(clear.closest_m, 1.0) && !clear.crash, "{clear:?}");
    // No leg: nothing flown, nothing checked.
    let none = check(&m, &[v(2.0, 2.0, 2.0)], R);
    assert_eq!(
        (none.length_m, none.crossings, none.closest_m, none.crash),
        (0.0, 0, None, false)
    );
}

#[test]
fn the_bottom_of_an_object_off_the_ground_is_kept() {
    // A box floating 2 m up: its bottom face is the object's.
    let m = Surface::new(
        &TriMesh::cuboid(v(0.0, 0.0, 2.0), v(1.0, 1.0, 3.0)),
        SceneBox::default().min.z,
    )
    .unwrap();
    assert_eq!((m.triangles(), m.ground_triangles()), (12, 0));
    let under = leg(&m, v(-1.0, 0.5, 1.8), v(2.0, 0.5, 1.8));
    assert!(!under.crosses && close(under.closest_m, 0.2), "{under:?}");
    assert!(leg(&m, v(0.5, 0.5, 1.0), v(0.5, 0.5, 2.5)).crosses);
}

#[test]
fn every_frontier_transit_joins_its_views_and_keeps_clear_of_the_house() {
    let mesh = MeshSource::Procedural {
        kind: Kind::House,
        seed: 3,
    }
    .load_placed(&Placement::at(4.0, -4.0))
    .unwrap();
    let opts = TruthOptions {
        points: 20_000,
        ..TruthOptions::default()
    };
    let placed = Arc::new(PlacedScene::new(&mesh, &SceneBox::default(), &opts).unwrap());
    assert_eq!(
        placed.surface().ground_triangles() + placed.surface().triangles(),
        mesh.drawable_triangles().len()
    );
    let views = 12;
    let mut env = EvalEnv::new(EnvConfig::with_sizes(200, 64), views).unwrap();
    env.reset_eval(placed.clone());
    let mut planner = Frontier::<DEFAULT_G>::new(FrontierConfig::default(), 5);
    let out = run_episode(&mut env, &mut planner, 11, |_| {});
    assert!(out.error.is_none(), "{:?}", out.error);
    assert_eq!(out.views.len(), views);
    let first = &out.views[0];
    assert!(first.route.is_empty() && first.route_m == 0.0 && first.closest_m.is_none());
    assert!(first.crossings == 0 && !first.crash);
    let mut flown = 0.0;
    for w in out.views.windows(2) {
        let (before, view) = (&w[0], &w[1]);
        let r = &view.route;
        assert!(r.len() >= 2, "view {}: {r:?}", view.view);
        assert_eq!(
            r[0][..],
            before.pose[..3],
            "view {} starts where the last was",
            view.view
        );
        assert_eq!(
            r[r.len() - 1][..],
            view.pose[..3],
            "view {} ends at its pose",
            view.view
        );
        let len: f32 = r
            .windows(2)
            .map(|l| (Vec3::from(l[1]) - Vec3::from(l[0])).norm())
            .sum();
        assert!((len - view.route_m).abs() < 1e-3, "view {}", view.view);
        // Routes keep a voxel's clearance from anything not seen free: well clear of the
        // body radius.
        let closest = view.closest_m.expect("a transit has a closest approach");
        assert!(
            view.crossings == 0 && !view.crash && closest >= R,
            "view {}: {} crossings, closest {closest} m, route {r:?}",
            view.view,
            view.crossings
        );
        flown += view.route_m;
    }
    assert!(flown > 10.0, "{flown} m flown over {views} views");
}

/// Whether segment `a`-`b` meets triangle `t` (Möller-Trumbore, both faces): the
/// independent oracle for the episode's counts.
fn meets_triangle(a: Vec3, b: Vec3, t: [Vec3; 3]) -> bool {
    let d = b - a;
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-12 {
        return false;
    }
    let s = a - t[0];
    let u = s.dot(&p) / det;
    let q = s.cross(&e1);
    let w = d.dot(&q) / det;
    let s_along = e2.dot(&q) / det;
    (0.0..=1.0).contains(&u) && w >= 0.0 && u + w <= 1.0 && (0.0..=1.0).contains(&s_along)
}

#[test]
fn straight_lines_through_the_house_are_counted_as_a_brute_force_check_counts_them() {
    let mesh = MeshSource::Procedural {
        kind: Kind::House,
        seed: 0,
    }
    .load_placed(&Placement::at(0.0, 0.0))
    .unwrap();
    let opts = TruthOptions {
        points: 20_000,
        ..TruthOptions::default()
    };
    let placed = Arc::new(PlacedScene::new(&mesh, &SceneBox::default(), &opts).unwrap());
    let tris: Vec<[Vec3; 3]> = mesh
        .drawable_triangles()
        .iter()
        .map(|t| t.map(|i| mesh.vertices[i as usize]))
        // The ground is not the object (hestia_sim::surface).
        .filter(|t| {
            t.iter()
                .any(|p| p.z.abs() > hestia_sim::surface::GROUND_EPS)
        })
        .collect();
    let views = 16;
    let mut env = EvalEnv::new(EnvConfig::with_sizes(200, 64), views).unwrap();
    let (mut straight, mut counted) = (0, 0);
    for seed in 0..3 {
        env.reset_eval(placed.clone());
        let mut planner = hestia_core::planner::RandomViews::new(seed);
        let out = run_episode(&mut env, &mut planner, seed, |_| {});
        assert!(out.error.is_none(), "{:?}", out.error);
        for w in out.views.windows(2) {
            let at = |p: [f32; 5]| Vec3::new(p[0], p[1], p[2]);
            let (a, b) = (at(w[0].pose), at(w[1].pose));
            let by_hand = tris.iter().any(|&t| meets_triangle(a, b, t));
            assert_eq!(
                w[1].straight_crosses, by_hand,
                "view {} of seed {seed}",
                w[1].view
            );
            straight += usize::from(by_hand);
            // The route itself, leg by leg, meets no triangle.
            for l in w[1].route.windows(2) {
                let (p, q) = (Vec3::from(l[0]), Vec3::from(l[1]));
                assert!(!tris.iter().any(|&t| meets_triangle(p, q, t)), "{l:?}");
            }
            counted += w[1].crossings;
        }
    }
    assert_eq!(counted, 0);
    assert!(
        straight > 0,
        "no straight line crossed the house: the check is not exercised"
    );
}
