//! A tiny real training run in the simulator (seconds): the ranking loss falls on the
//! labelled replay, the run directory has its config, curves, checkpoint (replay
//! included) and model, the checkpoint resumes with its replay, PPO over the candidate
//! choice runs, and the exported model loads onboard and plans flyable views.

use hestia_core::camera::{CameraPose, Intrinsics};
use hestia_core::limits::FlightLimits;
use hestia_core::planner::{PlanContext, Planner};
use hestia_core::snap::point_flyable;
use hestia_core::{Grid20, SceneBox, Vec3};
use hestia_firmware::policy::{PolicyModel, PolicyPlanner};
use hestia_sim::env::EnvConfig;
use hestia_train::env::VecEnv;
use hestia_train::sim_env::{EpisodeMix, SimTrainEnv, procedural_sources};
use hestia_train::{Algo, PolicyConfig, RunDir, TrainConfig, Trainer, train};

fn env(n: usize) -> SimTrainEnv {
    let mut cfg = EnvConfig::with_sizes(48, PolicyConfig::tiny().image_size);
    cfg.max_images = 4;
    let mix = EpisodeMix {
        budget: 4,
        label_size: 24,
        ..EpisodeMix::default()
    };
    SimTrainEnv::new(cfg, mix, n, &procedural_sources(2, 5), "test scenes".into())
        .expect("scenes load")
}

fn tiny(algo: Algo) -> TrainConfig {
    TrainConfig {
        policy: PolicyConfig::tiny(),
        total_steps: 8,
        rollout: 2,
        epochs: 1,
        batch: 4,
        reuse: 2.0,
        checkpoint_every: 1,
        ..TrainConfig::for_algo(algo)
    }
}

fn plans_flyable(bytes: &[u8]) {
    let model = PolicyModel::from_bytes(bytes, 20).expect("trained model loads onboard");
    assert_eq!(model.info().get("hestia.algorithm"), Some("rank"));
    let mut p = PolicyPlanner::<20>::new(model).unwrap();
    let mut g = Grid20::new(SceneBox::default());
    for x in 0..20usize {
        for y in 0..20usize {
            for z in 1..10 {
                let r = x.abs_diff(10).max(y.abs_diff(10));
                if r <= 2 && z < 5 {
                    g.set([x, y, z], 3.0, 0);
                } else if r >= 5 {
                    g.set([x, y, z], -1.0, 0);
                }
            }
        }
    }
    let pose = CameraPose::look_at(Vec3::new(7.5, 0.5, 4.5), Vec3::new(0.0, 0.0, 2.0)).unwrap();
    let limits = FlightLimits::new(SceneBox::default(), 9.0, 1.0).unwrap();
    let reach = Box::new(hestia_core::route::Reach::from_grid(
        &g,
        &limits,
        1,
        &pose.position,
    ));
    let ctx = PlanContext {
        grid: &g,
        pose,
        limits,
        intrinsics: Intrinsics::default(),
        views_taken: 1,
        budget: 30,
        image: None,
        reach: &reach,
    };
    let vp = p.plan(&ctx).expect("plans");
    assert!(point_flyable(&g, &limits, &vp.position));
}

#[test]
fn labels_are_true_gains_of_real_candidates() {
    let mut e = env(2);
    let obs = e.reset(1).unwrap();
    let labels = e.labels().unwrap();
    for (o, l) in obs.iter().zip(&labels) {
        assert!(o.valid > 0 && o.valid <= 96);
        assert_eq!(l.gains.len(), o.valid);
        assert!(l.gains.iter().all(|g| *g >= 0.0 && g.is_finite()));
        assert!(
            l.gains.iter().any(|g| *g > 0.0),
            "after one view, some candidate adds cells"
        );
    }
    // Flying the best candidate gains coverage.
    let best: Vec<usize> = labels
        .iter()
        .map(|l| {
            (0..l.gains.len())
                .max_by(|&a, &b| l.gains[a].total_cmp(&l.gains[b]))
                .unwrap()
        })
        .collect();
    let steps = e.step(&best).unwrap();
    assert!(
        steps.iter().all(|s| s.reward > 0.0),
        "{:?}",
        steps.iter().map(|s| s.reward).collect::<Vec<_>>()
    );
    assert!(
        e.step(&[500, 0]).is_err(),
        "an index past the candidates is refused"
    );
}

#[test]
fn rank_loss_falls_and_model_flies() {
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path()).unwrap();
    let mut e = env(2);
    let cfg = TrainConfig {
        lr: 5e-3,
        ..tiny(Algo::Rank)
    };
    let mut tr = Trainer::new(cfg, run.clone(), false).unwrap();
    let mut obs = e.reset(1).unwrap();
    let row = tr.iterate(&mut e, &mut obs).unwrap();
    assert_eq!(row.samples, 4);
    assert_eq!(tr.replay_len(), 4);
    let before = tr.replay_loss();
    tr.fit_replay(150);
    let after = tr.replay_loss();
    // Cross-entropy against soft targets: its floor is their entropy, not 0.
    assert!(after < before - 0.5, "replay loss {before} -> {after}");
    plans_flyable(&tr.export("test").unwrap());
}

#[test]
fn run_directory_checkpoints_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path()).unwrap();
    let mut e = env(2);
    let s = train(tiny(Algo::Rank), &mut e, run.clone(), false, false, None).unwrap();
    assert_eq!(s.state.samples, 8);
    assert!(s.state.replay_bytes > 0);
    for f in [
        "config.json",
        "curves.csv",
        "curves.png",
        "model.onnx",
        "checkpoint/model.bpk",
        "checkpoint/state.json",
        "checkpoint/replay.bin",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    assert_eq!(run.read_curves().unwrap().len(), 2);
    // The replay comes back whole with the checkpoint.
    let resumed = Trainer::new(tiny(Algo::Rank), run.clone(), true).unwrap();
    assert_eq!(resumed.replay_len(), 8);
    drop(resumed);
    // Resume and train further: the counters continue from the checkpoint.
    let more = TrainConfig {
        total_steps: 12,
        ..tiny(Algo::Rank)
    };
    let s2 = train(more, &mut e, run.clone(), true, false, None).unwrap();
    assert_eq!(s2.state.samples, 12);
    assert_eq!(s2.state.iteration, 3);
    assert_eq!(run.read_curves().unwrap().len(), 3);
    plans_flyable(&std::fs::read(dir.path().join("model.onnx")).unwrap());
}

#[test]
fn ppo_iteration_runs() {
    let dir = tempfile::tempdir().unwrap();
    let run = RunDir::create(dir.path()).unwrap();
    let mut e = env(2);
    let mut tr = Trainer::new(tiny(Algo::Ppo), run, false).unwrap();
    let mut obs = e.reset(3).unwrap();
    let row = tr.iterate(&mut e, &mut obs).unwrap();
    assert!(row.loss.is_finite());
    assert_eq!(row.samples, 4);
}
