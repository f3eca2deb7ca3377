//! Onboard planning latency per view: fusion of a 300x300 depth frame, the candidate
//! rows (sampling + ray bundles), the policy's inference (tract, optimised plan, one
//! core) and the choice with its checks, the route search and the route to the chosen
//! view; and a whole view (the firmware's `Scan` with the
//! SITL config) with and without the flight recorder. Uses
//! `models/hestia-default.onnx` when it exists, else a random network of the default
//! widths (same cost). Run: `cargo bench -p hestia-train --bench onboard`.
//! Prints median and p99 besides criterion's report.

use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use hestia_core::camera::{CameraPose, Intrinsics};
use hestia_core::fusion::DepthImage;
use hestia_core::limits::FlightLimits;
use hestia_core::planner::{
    CandidateSampler, CandidateSet, ImageView, PlanContext, Planner, reachable_limits,
};
use hestia_core::route::Reach;
use hestia_core::{Grid20, SceneBox, Vec3};
use hestia_firmware::camera_source::DepthFrame;
use hestia_firmware::clock::SystemClock;
use hestia_firmware::config::Config;
use hestia_firmware::fallback::PlannerWithFallback;
use hestia_firmware::mount::Posed;
use hestia_firmware::planners::PlannerName;
use hestia_firmware::policy::{PolicyModel, PolicyPlanner};
use hestia_firmware::recorder::{PlanRecord, Record, Recorder, RecorderSettings};
use hestia_firmware::scan::Scan;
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

/// The planning state after fusing a frame taken from `p`.
fn ctx<'a>(
    grid: &'a Grid20,
    p: &CameraPose,
    limits: FlightLimits,
    k: Intrinsics,
    gray: &'a [f32],
    reach: &'a Reach<20>,
) -> PlanContext<'a, 20> {
    PlanContext {
        grid,
        pose: *p,
        limits,
        intrinsics: k,
        views_taken: 1,
        budget: 30,
        image: Some(ImageView {
            width: 300,
            height: 300,
            data: gray,
        }),
        reach,
    }
}

/// Prints and returns the median and p99 of `v` (ms).
fn stat(name: &str, v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let (m, p99) = (v[v.len() / 2], v[(v.len() * 99) / 100]);
    eprintln!("onboard {name}: median {m:.2} ms, p99 {p99:.2} ms");
    (m, p99)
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
    // Its voxel steps: the fusion work the Pi estimate scales.
    let fuse = |grid: &mut Grid20, p: &CameraPose, f: &[f32], stride: u32| -> f64 {
        let image = DepthImage::new(&k, f);
        f64::from(grid.fuse_depth(&k, p, &image, stride).unwrap().voxel_steps)
    };
    // Warm the grid with every frame once so that there is free space to snap to.
    for (p, f) in poses.iter().zip(&frames) {
        fuse(&mut grid, p, f, 1);
    }
    // Per stage, measured directly over many views: fusion (at stride 1 and 2), the
    // candidate rows alone, rows + the network, and a whole plan (+ choice and checks).
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let (mut fuse1, mut fuse2, mut rows, mut infer, mut plan) =
        (vec![], vec![], vec![], vec![], vec![]);
    let (mut search, mut route) = (vec![], vec![]);
    let mut reach = Box::new(Reach::<20>::new(SceneBox::default()));
    let mut steps = [vec![], vec![]];
    let mut sampler = CandidateSampler::<20>::new(1);
    let mut set = CandidateSet::default();
    for i in 0..300 {
        let (p, f) = (&poses[i % poses.len()], &frames[i % frames.len()]);
        let t = Instant::now();
        steps[0].push(fuse(&mut grid, p, f, 1));
        fuse1.push(ms(t));
        let t = Instant::now();
        steps[1].push(fuse(&mut grid, p, f, 2));
        fuse2.push(ms(t));
        let t = Instant::now();
        reach.compute(&grid, &limits, 1, &p.position);
        let round = reachable_limits(&grid, &limits, &reach);
        search.push(ms(t));
        let ctx = ctx(&grid, p, round, k, &gray, &reach);
        let t = Instant::now();
        std::hint::black_box(sampler.sample(&ctx, &mut set).ok());
        rows.push(ms(t));
        let t = Instant::now();
        std::hint::black_box(planner.infer(&ctx).ok());
        infer.push(ms(t));
        let t = Instant::now();
        let planned = std::hint::black_box(planner.plan(&ctx).ok());
        plan.push(ms(t));
        let t = Instant::now();
        if let Some(vp) = planned {
            std::hint::black_box(reach.route(&vp.position).ok());
        }
        route.push(ms(t));
    }
    // A view: fusion, the route search, the plan and the route to the chosen view.
    let per_view = |f: &[f64], p: &[f64]| -> Vec<f64> {
        (0..f.len())
            .map(|i| f[i] + search[i] + p[i] + route[i])
            .collect()
    };
    let mut view1 = per_view(&fuse1, &plan);
    let mut view2 = per_view(&fuse2, &plan);
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "onboard route search worst {:.3} ms, route worst {:.3} ms (of {} views)",
        worst(&search),
        worst(&route),
        search.len()
    );
    stat(
        "route search + the round's limits (from the capture pose)",
        &mut search,
    );
    stat("route to the chosen view (taut legs)", &mut route);
    let (fuse1_ms, _) = stat("fusion 300x300 stride 1", &mut fuse1);
    let (fuse2_ms, _) = stat("fusion 300x300 stride 2", &mut fuse2);
    let (rows_ms, _) = stat("candidate rows (96 candidates, 8x8 rays each)", &mut rows);
    let (infer_ms, _) = stat(
        "candidate rows + observation + inference (tract)",
        &mut infer,
    );
    let (plan_ms, _) = stat("plan = rows + inference + choice + checks", &mut plan);
    let (view1_ms, _) = stat(
        "per view, stride 1 (fusion + route search + plan + route)",
        &mut view1,
    );
    stat(
        "per view, stride 2 (fusion + route search + plan + route)",
        &mut view2,
    );
    let host = HostTimes {
        fuse_ms: [fuse1_ms, fuse2_ms],
        rows_ms,
        infer_ms,
        plan_ms,
        view_ms: view1_ms,
    };
    let steps = steps.map(|mut n| {
        n.sort_by(f64::total_cmp);
        n[n.len() / 2]
    });
    pi_estimate(steps, &planner, &host);

    recorder_cost(&poses, &frames);

    let mut i = 0usize;
    c.bench_function("onboard_view_fusion_inference_snap", |b| {
        b.iter(|| {
            let (p, f) = (&poses[i % poses.len()], &frames[i % frames.len()]);
            i += 1;
            fuse(&mut grid, p, f, 1);
            reach.compute(&grid, &limits, 1, &p.position);
            let round = reachable_limits(&grid, &limits, &reach);
            let vp = planner.plan(&ctx(&grid, p, round, k, &gray, &reach));
            vp.map(|vp| reach.route(&vp.position))
        })
    });
}

/// Median times on this host (ms).
struct HostTimes {
    /// Fusion at stride 1 and 2.
    fuse_ms: [f64; 2],
    rows_ms: f64,
    infer_ms: f64,
    plan_ms: f64,
    view_ms: f64,
}

/// What a Raspberry Pi would take per view, from the work counted here and this host's
/// times (docs/pi.md, "Latency on a Pi"). Work: the voxels the rays walk (`voxel_steps`) and
/// the network's multiply-adds (tract's cost model). Inference is taken to reach the
/// same fraction of the CPU's peak multiply-add rate on the Pi as here; scalar code
/// (fusion, candidate rows, choice) to take the table's factor times this host's cycles
/// per unit of work, at the Pi's clock. `steps`: the median voxel steps of the timed
/// fusions at stride 1 and 2 (they depend on the poses alone, not on what the grid holds).
fn pi_estimate(steps: [f64; 2], planner: &PolicyPlanner<20>, host: &HostTimes) {
    /// This host: the clock it reports (its turbo is unknown, so cycles are an upper
    /// bound) and its peak f32 multiply-adds per cycle (AVX-512: two 16-lane FMA ports).
    const HOST_GHZ: f64 = 2.0;
    const HOST_FMA_PER_CYCLE: f64 = 32.0;
    /// Cortex-A72 (Pi 4, 1.8 GHz since 2020; 1.5 GHz before) executes one 4-lane FMLA a
    /// cycle (both FP/ASIMD pipes); Cortex-A76 (Pi 5, 2.4 GHz) two. The last pair: their
    /// cycles for this host's one on branchy scalar code, a 3-wide against a 4-to-6-wide
    /// out-of-order core (assumed, the estimate's softest figure).
    const PIS: [(&str, f64, f64, (f64, f64)); 2] = [
        ("Pi 4 (A72, 1.8 GHz)", 1.8, 4.0, (1.5, 2.5)),
        ("Pi 5 (A76, 2.4 GHz)", 2.4, 8.0, (1.0, 1.6)),
    ];
    let Some(fmas) = planner.model().multiply_adds().map(|n| n as f64) else {
        eprintln!("onboard estimate: tract gives no multiply-add count for this model");
        return;
    };
    // The network alone: rows + observation + inference, less the rows.
    let network_ms = (host.infer_ms - host.rows_ms).max(1e-3);
    let host_eff = fmas / (network_ms * 1e-3) / (HOST_GHZ * 1e9 * HOST_FMA_PER_CYCLE);
    // Scalar planning (rows, choice, checks) and fusion at each stride.
    let planning_ms = host.rows_ms + (host.plan_ms - host.infer_ms).max(0.0);
    eprintln!(
        "onboard work per view: {:.0} voxel steps at stride 1, {:.0} at stride 2; {:.1} M multiply-adds per inference ({:.1}% of this host's peak at {HOST_GHZ} GHz)",
        steps[0],
        steps[1],
        fmas / 1e6,
        100.0 * host_eff
    );
    for (name, ghz, fma, (lo, hi)) in PIS {
        let infer = fmas / (host_eff * ghz * 1e9 * fma) * 1e3;
        for (stride, fuse_ms) in [1, 2].into_iter().zip(host.fuse_ms) {
            let scalar = |c: f64| (fuse_ms + planning_ms) * HOST_GHZ / ghz * c;
            eprintln!(
                "onboard estimate {name}: whole view at stride {stride} {:.0} to {:.0} ms (fusion and scalar planning {:.0} to {:.0} ms, inference {infer:.0} ms)",
                scalar(lo) + infer,
                scalar(hi) + infer,
                scalar(lo),
                scalar(hi),
            );
        }
    }
    eprintln!(
        "onboard host: whole view at stride 1 {:.1} ms",
        host.view_ms
    );
}

/// One view with the recorder, as the view cycle records it; its time on the loop (ms).
/// The copies kept aside in `kept`, for the writer's own timing, are left out of it.
fn recorded_view(
    s: &mut Scan,
    cfg: &Config,
    pose: &CameraPose,
    f: DepthFrame,
    rec: &Recorder,
    kept: &mut Vec<Record>,
) -> f64 {
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let posed = Posed::from(pose);
    s.fuse(cfg, &posed, &f).expect("fused");
    let capture = Record::Capture {
        view: s.views(),
        pose: posed,
        frame: f,
        grid: Box::new(s.grid().clone()),
    };
    let mut took = ms(t);
    kept.push(capture.clone());
    let t = Instant::now();
    rec.record(capture);
    let round = s.plan(cfg, None, &SystemClock::new());
    let plan = round.from.as_ref().map(|from| {
        Record::Plan(PlanRecord::new(
            s.views(),
            s.planner(),
            from,
            &round.result,
            0.0,
        ))
    });
    took += ms(t);
    if let Some(r) = plan {
        kept.push(r.clone());
        let t = Instant::now();
        rec.record(r);
        took += ms(t);
    }
    took
}

/// A whole view as the firmware flies it (`Scan::fuse` + `Scan::plan`, the SITL config,
/// the shipped model) without and with the recorder: on the loop, the records built (the
/// grid copied, the plan's record) and queued; off it, the writer's encoding and writing,
/// timed alone (the same records queued at once, until the file is closed).
fn recorder_cost(poses: &[CameraPose], frames: &[Vec<f32>]) {
    const VIEWS: usize = 120;
    let config = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../firmware/config/sitl.toml"
    );
    let cfg = Config::load(std::path::Path::new(config)).expect("the SITL config");
    let model = cfg.planner.model.clone();
    let scan = || {
        let p = PlannerWithFallback::build(PlannerName::Policy, 1, model.as_deref());
        assert!(p.has_primary(), "the shipped model loads");
        Scan::new(&cfg, p)
    };
    let frame = |i: usize| DepthFrame {
        seq: i as u32,
        timestamp_us: i as u64,
        clock: hestia_firmware::camera_source::StampClock::Vehicle,
        width: 300,
        height: 300,
        depth: frames[i % frames.len()].clone(),
        gray: (0..300 * 300).map(|j| ((i + j) % 251) as u8).collect(),
    };
    let clock = SystemClock::new();
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let mut without = Vec::new();
    let mut s = scan();
    for i in 0..VIEWS {
        let (p, f) = (&poses[i % poses.len()], frame(i));
        let t = Instant::now();
        s.fuse(&cfg, &Posed::from(p), &f).expect("fused");
        std::hint::black_box(s.plan(&cfg, None, &clock));
        without.push(ms(t));
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let start = |records: &mut Vec<Record>| {
        let rec = Recorder::start(RecorderSettings {
            directory: dir.path().to_path_buf(),
            max_bytes: u64::MAX,
            min_free_bytes: 0,
            cloud: None,
        });
        rec.record(Record::MissionStart {
            metadata: vec![("config".into(), std::fs::read_to_string(config).unwrap())],
            model: model.clone(),
        });
        for r in records.drain(..) {
            rec.record(r);
        }
        rec
    };
    let rec = start(&mut Vec::new());
    let mut with = Vec::new();
    let mut kept = Vec::new();
    let mut s = scan();
    for i in 0..VIEWS {
        let (p, f) = (&poses[i % poses.len()], frame(i));
        with.push(recorded_view(&mut s, &cfg, p, f, &rec, &mut kept));
    }
    let dropped = rec.dropped();
    drop(rec);
    let bytes: u64 = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.metadata().map_or(0, |m| m.len()))
        .sum();
    let t = Instant::now();
    drop(start(&mut kept));
    let writer = ms(t) / VIEWS as f64;
    let (m0, _) = stat(
        "view without the recorder (fusion + plan, SITL config)",
        &mut without,
    );
    let (m1, _) = stat("view with the recorder (loop thread)", &mut with);
    eprintln!(
        "onboard recorder: {:+.2} ms per view on the loop ({:+.1}%), writer thread {writer:.2} ms per view, {:.0} kB per view, {dropped} records dropped",
        m1 - m0,
        100.0 * (m1 - m0) / m0,
        bytes as f64 / 1e3 / VIEWS as f64
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
