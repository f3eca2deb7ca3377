use super::*;
use crate::env::vec::env_seed;
use hestia_core::schedule::HSchedule;

fn v3(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, y, z)
}

fn placed(tx: f32) -> Arc<PlacedScene> {
    let mut m = TriMesh::cuboid(v3(tx - 1.8, -1.8, 0.0), v3(tx + 1.8, 1.8, 3.8));
    m.append(&TriMesh::cuboid(
        v3(tx - 2.8, -0.8, 3.2),
        v3(tx + 2.8, 0.8, 3.8),
    ));
    let opts = TruthOptions {
        points: 4000,
        ..TruthOptions::default()
    };
    Arc::new(PlacedScene::new(&m, &SceneBox::default(), &opts).unwrap())
}

fn cfg() -> EnvConfig {
    EnvConfig {
        fusion_stride: 2,
        ..EnvConfig::with_sizes(64, 32)
    }
}

/// A fixed, varied action sequence.
fn action(i: usize) -> Action {
    let t = i as f32 * 0.7;
    Action {
        lookat: [0.5, 0.5, 0.1],
        position: [0.6 * t.cos(), 0.6 * t.sin(), -0.5 + 0.1 * (i % 4) as f32],
    }
}

#[test]
fn same_seed_same_episode() {
    let p = placed(0.0);
    let c = EnvConfig {
        done_face_cr: 2.0,
        ..cfg()
    };
    let mut a = HestiaEnv::new(c, p.clone(), 5).unwrap();
    let mut b = HestiaEnv::new(c, p.clone(), 5).unwrap();
    assert_eq!(a.pose(), b.pose());
    assert_eq!(a.max_height(), b.max_height());
    for i in 0..6 {
        let sa = a.step(&action(i)).unwrap();
        let sb = b.step(&action(i)).unwrap();
        assert_eq!(sa, sb);
        assert_eq!(a.observation().unwrap(), b.observation().unwrap());
    }
    // Another seed gives another start somewhere in the first draws.
    let starts: Vec<_> = (0..8)
        .map(|s| *HestiaEnv::new(cfg(), p.clone(), s).unwrap().pose())
        .collect();
    assert!(starts.iter().any(|s| s != &starts[0]));
}

#[test]
fn training_start_and_height_follow_the_reference() {
    let p = placed(0.0);
    for seed in 0..20 {
        let e = HestiaEnv::new(cfg(), p.clone(), seed).unwrap();
        let s = e.pose().position;
        assert!((s - v3(0.0, 0.0, 0.0)).norm() >= 5.5);
        assert!(!e.truth().collides(&s));
        assert_eq!(s.map(|c| c.fract()), Vec3::zeros(), "integer start");
        assert!(s.z >= 1.0 && s.z <= 6.0);
        let h = e.max_height();
        assert!(h.fract() == 0.0 && h >= s.z.min(10.0) && h <= 10.0, "{h}");
        assert_eq!(e.images(), 1);
        assert!(e.coverage().faces_seen > 0, "the first image is fused");
    }
}

#[test]
fn reward_signs() {
    let p = placed(0.0);
    let mut e = HestiaEnv::new(cfg(), p.clone(), 1).unwrap();
    let start = CameraPose::look_at(v3(0.0, -8.0, 5.0), v3(0.0, 0.0, 2.0)).unwrap();
    e.reset_with(p.clone(), start, HSchedule::constant(10.0))
        .unwrap();
    // Fly to the observed free space near the start and look at the object's other side
    // from a new angle: new faces, positive reward.
    let scene = SceneBox::default();
    let target = v3(4.0, -6.0, 7.0);
    let a = Action {
        lookat: hestia_core::action::point_to_lookat(&scene, &v3(0.0, 0.0, 2.0)),
        position: hestia_core::action::position_to_action(&scene, &target),
    };
    let s = e.step(&a).unwrap();
    assert!(!s.info.collision && !s.info.snap_failed);
    assert!(s.info.face_gain > 0.0);
    if !s.info.not_free && !s.info.above_height {
        assert!((s.reward - 0.3 * s.info.face_gain).abs() < 1e-6);
    }
    assert!(s.reward > 0.0, "{s:?}");
    // The same view again (from where the first step went): no gain, penalty only.
    let a = Action {
        position: hestia_core::action::position_to_action(&scene, &s.info.position),
        ..a
    };
    let s2 = e.step(&a).unwrap();
    assert!((s2.info.position - s.info.position).norm() < 1e-3);
    assert_eq!(s2.info.face_gain, 0.0);
    assert!((s2.reward + 0.01).abs() < 1e-7, "{}", s2.reward);
    // A raw target above H is penalised even if it gains.
    let hi = Action {
        position: [0.9, 0.9, 0.9],
        ..a
    };
    let s3 = e.step(&hi).unwrap();
    assert!(s3.info.above_height);
    // H bounds the voxel layer (docs/decisions.md): with H = 10 the band's top is
    // the top of layer 10, z = 11.
    assert!(s3.info.position.z <= 11.0 + 1e-3, "{}", s3.info.position.z);
    assert!((s3.reward - (0.3 * s3.info.face_gain - 0.01)).abs() < 1e-6);
}

#[test]
fn episode_ends_at_the_image_limit() {
    let p = placed(0.0);
    let mut e = HestiaEnv::new(
        EnvConfig {
            max_images: 4,
            done_face_cr: 2.0,
            ..cfg()
        },
        p,
        3,
    )
    .unwrap();
    let mut done = Vec::new();
    for i in 0..3 {
        done.push(e.step(&action(i)).unwrap().done);
    }
    assert_eq!(done, [false, false, true]);
    assert_eq!(e.step(&action(0)).unwrap_err(), EnvError::EpisodeOver);
    assert!(matches!(
        e.step(&Action {
            position: [f32::NAN; 3],
            ..action(0)
        }),
        Err(EnvError::EpisodeOver)
    ));
}

#[test]
fn bad_actions_and_configs_are_errors() {
    let p = placed(0.0);
    let mut e = HestiaEnv::new(cfg(), p.clone(), 3).unwrap();
    assert!(matches!(
        e.step(&Action {
            position: [f32::NAN, 0.0, 0.0],
            ..action(0)
        }),
        Err(EnvError::Action(_))
    ));
    assert!(matches!(
        HestiaEnv::new(
            EnvConfig {
                fusion_stride: 0,
                ..cfg()
            },
            p,
            0
        ),
        Err(EnvError::Config(_))
    ));
    let o = e.observation().unwrap();
    assert_eq!(o.grid.len(), 10 * 20 * 20 * 20);
    assert_eq!(o.image.len(), 32 * 32);
    let mut short = vec![0.0; 5];
    assert!(
        e.observe(&mut short, &mut [0.0; 6], &mut vec![0.0; 32 * 32])
            .is_err()
    );
}

#[test]
fn vec_env_equals_sequential_envs() {
    let scenes = [placed(-2.0), placed(2.0)];
    let src = {
        let scenes = scenes.clone();
        move |rng: &mut ChaCha8Rng| scenes[rng.random_range(0..2)].clone()
    };
    let source: Arc<dyn SceneSource> = Arc::new(src);
    let c = EnvConfig {
        max_images: 3,
        ..cfg()
    };
    let n = 3;
    let mut v = VecEnv::new(c, n, 11, source.clone()).unwrap();
    let mut seq: Vec<HestiaEnv> = (0..n)
        .map(|i| HestiaEnv::new_from_source(c, &*source, env_seed(11, i)).unwrap())
        .collect();
    for t in 0..5 {
        let actions: Vec<Action> = (0..n).map(|i| action(t * n + i)).collect();
        let vs = v.step(&actions).unwrap();
        for (i, env) in seq.iter_mut().enumerate() {
            let s = env.step(&actions[i]).unwrap();
            if s.done {
                let next = source.draw(env.rng());
                env.reset(next).unwrap();
            }
            assert_eq!(s, vs[i], "env {i} step {t}");
        }
        let gl = grid_tensor_len::<20>();
        let (mut g, mut p, mut im) = (vec![0.0; n * gl], vec![0.0; n * 6], vec![0.0; n * 32 * 32]);
        v.observe(&mut g, &mut p, &mut im).unwrap();
        for (i, env) in seq.iter().enumerate() {
            let o = env.observation().unwrap();
            assert_eq!(&g[i * gl..(i + 1) * gl], &o.grid[..]);
            assert_eq!(&p[i * 6..(i + 1) * 6], &o.pose[..]);
            assert_eq!(&im[i * 1024..(i + 1) * 1024], &o.image[..]);
        }
    }
}

#[test]
fn eval_env_captures_and_measures() {
    let p = placed(4.0);
    assert!(EvalEnv::<20>::new(EnvConfig::with_sizes(96, 32), 61).is_err());
    let mut e = EvalEnv::<20>::new(EnvConfig::with_sizes(96, 32), 30).unwrap();
    assert!(
        e.capture(&eval_start_pose(&Vec3::zeros()).unwrap())
            .is_err(),
        "reset first"
    );
    e.reset_eval(p.clone());
    let start = e.start_pose().unwrap();
    assert_eq!(start.position, v3(0.0, -9.0, 6.0));
    let f = e.capture(&start).unwrap();
    assert_eq!(f.view, 1);
    let g = f.figures;
    assert!(g.cr.unwrap() > 0.0 && g.cr_1m > 0.0 && g.face_cr > 0.0 && !f.collided);
    let other = CameraPose::look_at(v3(9.0, 8.0, 8.0), v3(4.0, 0.0, 1.0)).unwrap();
    let f2 = e.capture(&other).unwrap();
    assert!(f2.figures.face_cr > g.face_cr && f2.figures.cr > g.cr);
    assert_eq!(e.history().len(), 2);
    assert!(f2.figures.point_cr > 0.0 && f2.figures.point_cr <= 100.0);
    let cd = e.chamfer().unwrap();
    assert!(cd.accuracy_cm > 0.0 && cd.completeness_cm > 0.0);
    assert_eq!(e.limits().unwrap().max_height, 10.0);
    let mut obs = (
        vec![0.0; grid_tensor_len::<20>()],
        [0.0; POSE_LEN],
        vec![0.0; 32 * 32],
    );
    e.observe(&mut obs.0, &mut obs.1, &mut obs.2).unwrap();
    assert!(obs.2.iter().any(|&x| x > 0.0));
}

#[test]
fn vec_env_is_independent_of_thread_count() {
    let scenes = [placed(-2.0), placed(2.0)];
    let source: Arc<dyn SceneSource> =
        Arc::new(move |rng: &mut ChaCha8Rng| scenes[rng.random_range(0..2)].clone());
    let c = EnvConfig {
        max_images: 3,
        ..cfg()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut v = VecEnv::new(c, 4, 99, source.clone()).unwrap();
            (0..4)
                .map(|t| {
                    v.step(&(0..4).map(|i| action(t * 4 + i)).collect::<Vec<_>>())
                        .unwrap()
                })
                .collect::<Vec<_>>()
        })
    };
    assert_eq!(run(1), run(3));
}
