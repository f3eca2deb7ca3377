//! The vehicle process: flags, the scene, and the loop that ties the autopilot, the MAVLink
//! link, the camera and the simulated clock together; the final JSON report.
//!
//! Simulated time advances in fixed physics steps, paced to `speedup` times real time.
//! Telemetry is scheduled on simulated time, so at `--speedup 4` the companion sees
//! 20 Hz positions four times as often in real seconds, with timestamps 50 ms apart.
//! Events go to stdout as JSON lines (`ready`, `capture`, `status`, `exit`) so a
//! supervisor (`hestia sitl`, the end-to-end tests) can follow the mission.

use std::io::{BufRead, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use hestia_core::{CameraPose, Intrinsics, SceneBox, Vec3};
use serde::Serialize;
use serde_json::json;

use super::autopilot::{Audit, Autopilot, AutopilotConfig, Flavour};
use super::camera::{self, CameraServer, CameraStats, Scorer};
use super::dynamics::Limits;
use super::frames::LocalFrame;
use super::link::{self, GIMBAL_COMPONENT, Link};
use crate::dataset::SceneArgs;
use crate::placement::Placement;
use crate::render::{DepthRenderer, Frame, Renderer};
use crate::truth::{GroundTruth, TruthOptions};

const AUTOPILOT_COMPONENT: u8 = 1;

/// `N` comma-separated finite numbers.
fn parse_floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: {e}"))?;
    match <[f32; N]>::try_from(v) {
        Ok(a) if a.iter().all(|x| x.is_finite()) => Ok(a),
        _ => Err(format!(
            "{s:?}: expected {N} finite numbers separated by commas"
        )),
    }
}

fn parse_vec3(s: &str) -> Result<Vec3, String> {
    parse_floats::<3>(s).map(Vec3::from)
}

fn parse_vec2(s: &str) -> Result<(f32, f32), String> {
    parse_floats::<2>(s).map(|[x, y]| (x, y))
}

/// `hestia-vehicle`: a mock flight controller with a SITL depth camera.
#[derive(Debug, Clone, Parser)]
#[command(name = "hestia-vehicle", version, about)]
pub struct VehicleArgs {
    /// UDP address the MAVLink endpoint listens on (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:14550")]
    pub mavlink: SocketAddr,
    /// TCP address of the SITL camera (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:5770")]
    pub camera: SocketAddr,
    /// Which autopilot to imitate: ardupilot or px4.
    #[arg(long, default_value = "ardupilot")]
    pub autopilot: Flavour,
    /// MAVLink system id.
    #[arg(long, default_value_t = 1)]
    pub system_id: u8,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Physics steps per simulated second.
    #[arg(long, default_value_t = 200.0)]
    pub physics_hz: f64,
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Placement of the object's base centre, TX,TY (ENU metres).
    #[arg(long, value_parser = parse_vec2, default_value = "0,0")]
    pub place: (f32, f32),
    /// Scene box minimum (ENU).
    #[arg(long, value_parser = parse_vec3, default_value = "-10,-10,0")]
    pub scene_min: Vec3,
    /// Scene box maximum (ENU).
    #[arg(long, value_parser = parse_vec3, default_value = "10,10,20")]
    pub scene_max: Vec3,
    /// The scene origin in local NED: the firmware config's `scene.origin_ned`.
    #[arg(long, value_parser = parse_vec3, default_value = "0,0,0")]
    pub origin_ned: Vec3,
    /// Where the vehicle boots, X,Y in scene ENU (on the ground).
    #[arg(long, value_parser = parse_vec2, default_value = "0,-9")]
    pub home: (f32, f32),
    /// Safe box minimum (ENU): every position target outside it is a violation.
    #[arg(long, value_parser = parse_vec3, default_value = "-9.5,-9.5,1")]
    pub safe_min: Vec3,
    /// Safe box maximum (ENU).
    #[arg(long, value_parser = parse_vec3, default_value = "9.5,9.5,12")]
    pub safe_max: Vec3,
    /// Geofence: the scene box grown by this much sideways (m); above the scene top or
    /// outside it the vehicle returns to launch.
    #[arg(long, default_value_t = 2.0)]
    pub fence_margin: f32,
    /// Horizontal speed limit (m/s).
    #[arg(long, default_value_t = 5.0)]
    pub max_speed: f32,
    /// Gimbal pitch rate (deg/s).
    #[arg(long, default_value_t = 90.0)]
    pub gimbal_rate_deg: f32,
    /// Camera width (the paper's 82 degree camera scaled).
    #[arg(long, default_value_t = 300)]
    pub width: u32,
    /// Camera height.
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Corrupt every Nth frame sent (payload CRC fails); 0: never.
    #[arg(long, default_value_t = 0)]
    pub corrupt_every: u64,
    /// Stop position, attitude and gimbal telemetry once this many views were captured.
    #[arg(long)]
    pub telemetry_dropout_at_view: Option<u32>,
    /// How long the telemetry dropout lasts (simulated seconds).
    #[arg(long, default_value_t = 5.0)]
    pub telemetry_dropout_s: f64,
    /// Write the final JSON report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Exit when standard input closes (a supervisor's lifeline).
    #[arg(long)]
    pub stdin_lifeline: bool,
    /// Exit after this many simulated seconds.
    #[arg(long, default_value_t = 3600.0)]
    pub max_time: f64,
}

/// What happened while telemetry was withheld.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DropoutReport {
    /// Simulated start time (s).
    pub start_s: f64,
    /// Simulated end time (s).
    pub end_s: f64,
    /// Position targets received during the dropout.
    pub setpoints: u64,
    /// Largest distance (m) between the vehicle at the dropout's start and where it was
    /// during the dropout.
    pub max_drift_m: f32,
    /// Largest distance the vehicle moved during the dropout's second half (once the
    /// companion has had time to notice the stale telemetry).
    pub late_drift_m: f32,
    /// Largest distance between position targets received in the dropout's second half.
    pub late_setpoint_spread_m: f32,
    /// Distance between the vehicle and the last position target when the dropout ended:
    /// small when the companion held a fixed point and the vehicle reached it.
    pub end_offset_m: Option<f32>,
}

/// The final report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// ardupilot or px4.
    pub autopilot: Flavour,
    /// The scene's name.
    pub scene: String,
    /// Frames fused into the ground-truth score (sent uncorrupted).
    pub views_captured: u32,
    /// Face coverage ratio in [0, 1].
    pub face_coverage: f32,
    /// Voxel coverage ratio in [0, 1].
    pub voxel_coverage: f32,
    /// Headline coverage on the evaluation grid (0.25 m cells), in [0, 1]; `None`
    /// when the object has no counted cell.
    pub eval_coverage: Option<f32>,
    /// Point coverage at 0.1 m, in [0, 1].
    pub point_coverage: f32,
    /// Chamfer distance (cm), when object points were seen.
    pub chamfer_cm: Option<f32>,
    /// Mean voxel coverage over the views, percent.
    pub auc: f32,
    /// Raw coverage counts.
    pub coverage: CoverageCounts,
    /// Position targets received.
    pub setpoints: u64,
    /// Position targets outside the safe box.
    pub setpoint_violations: u64,
    /// Geofence breaches.
    pub fence_breaches: u64,
    /// On the ground and disarmed at exit.
    pub landed: bool,
    /// Whether it ever took off.
    pub took_off: bool,
    /// Armed at exit.
    pub armed: bool,
    /// Mode at exit.
    pub mode: String,
    /// Simulated seconds run.
    pub sim_time_s: f64,
    /// Real seconds run.
    pub wall_time_s: f64,
    /// Path length flown (m).
    pub distance_m: f32,
    /// Camera link counters.
    pub camera: CameraStats,
    /// Autopilot counters.
    pub audit: Audit,
    /// The telemetry dropout, if one was asked for and happened.
    pub dropout: Option<DropoutReport>,
}

/// Coverage counts.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CoverageCounts {
    /// Faces seen.
    pub faces_seen: u32,
    /// Faces in the truth.
    pub faces_total: u32,
    /// Surface voxels covered.
    pub voxels_covered: u32,
    /// Surface voxels in the truth.
    pub voxels_total: u32,
}

fn event(v: serde_json::Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{v}");
    let _ = out.flush();
}

/// Loads the scene's mesh, placed.
fn load_scene(a: &VehicleArgs) -> Result<(String, crate::mesh::TriMesh)> {
    let p = Placement::at(a.place.0, a.place.1);
    let source = a.scene.source()?;
    let mesh = source
        .load_placed(&p)
        .with_context(|| format!("loading scene {}", source.name()))?;
    Ok((source.name(), mesh))
}

/// Runs the vehicle until a stop condition; writes the report.
pub fn run(a: VehicleArgs) -> Result<Report> {
    if !(a.speedup > 0.0
        && a.speedup.is_finite()
        && a.physics_hz >= 20.0
        && a.physics_hz.is_finite())
    {
        bail!("--speedup must be > 0 and --physics-hz >= 20");
    }
    let scene =
        SceneBox::new(a.scene_min, a.scene_max).map_err(|e| anyhow::anyhow!("scene box: {e:?}"))?;
    let safe_box =
        SceneBox::new(a.safe_min, a.safe_max).map_err(|e| anyhow::anyhow!("safe box: {e:?}"))?;
    let m = a.fence_margin.max(0.0);
    let fence = SceneBox::new(
        scene.min - Vec3::new(m, m, 1.0),
        Vec3::new(scene.max.x + m, scene.max.y + m, scene.max.z),
    )
    .map_err(|e| anyhow::anyhow!("fence: {e:?}"))?;
    let k = Intrinsics::default().scaled(a.width, a.height);
    k.validate().map_err(|e| anyhow::anyhow!("camera: {e}"))?;

    let (scene_name, mesh) = load_scene(&a)?;
    let truth = GroundTruth::build(
        &mesh,
        &scene,
        &TruthOptions {
            points: 20_000,
            ..TruthOptions::default()
        },
    )
    .map_err(|e| anyhow::anyhow!("ground truth of {scene_name}: {e}"))?;
    let renderer: Box<dyn DepthRenderer> = Box::new(Renderer::new(&mesh, &scene));
    let mut scorer = Scorer::new(truth, k);

    let cfg = AutopilotConfig {
        flavour: a.autopilot,
        frame: LocalFrame {
            origin_ned: a.origin_ned,
        },
        home_enu: Vec3::new(a.home.0, a.home.1, scene.min.z),
        limits: Limits {
            speed_h: a.max_speed,
            ..Limits::default()
        },
        gimbal_rate: a.gimbal_rate_deg.to_radians(),
        safe_box,
        fence,
        rtl_height: 5.0,
        land_speed: 1.0,
    };
    let mut ap = Autopilot::new(cfg);
    let mut mav = Link::bind(a.mavlink, a.system_id).context("binding the MAVLink port")?;
    let mut cam = CameraServer::bind(a.camera).context("binding the camera port")?;
    event(
        json!({"event": "ready", "mavlink": mav.local_addr()?.to_string(), "camera": cam.local_addr()?.to_string(),
                 "autopilot": a.autopilot, "scene": scene_name}),
    );

    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    if a.stdin_lifeline {
        let s = stop.clone();
        std::thread::spawn(move || {
            let mut line = String::new();
            let mut stdin = std::io::stdin().lock();
            while matches!(stdin.read_line(&mut line), Ok(n) if n > 0) {
                line.clear();
            }
            s.store(true, Ordering::SeqCst);
        });
    }

    let dt = 1.0 / a.physics_hz;
    let start = Instant::now();
    let mut t = 0.0f64;
    // Next due time of each stream: heartbeat 1 Hz, position/attitude 20 Hz, gimbal 10 Hz,
    // status 1 Hz, home 0.5 Hz.
    let mut due = [0.0f64; 5];
    let periods = [1.0, 0.05, 0.1, 1.0, 2.0];
    let mut frame = Frame::new(k.width, k.height);
    let mut dropout: Option<DropoutReport> = None;
    let mut dropout_anchor = Vec3::zeros();
    let (mut dropout_sp_start, mut dropout_setpoints) = (0u64, 0u64);
    let (mut late_anchor, mut late_sp_anchor, mut late_sp_count) =
        (None::<Vec3>, None::<Vec3>, 0u64);
    let mut last_pos = ap.body.pos;
    let mut distance = 0.0f32;
    let mut took_off = false;
    let mut was_armed = false;

    while !stop.load(Ordering::SeqCst) && t < a.max_time {
        for (_, msg) in mav.recv_all() {
            for reply in link::handle(&mut ap, &msg) {
                mav.send(AUTOPILOT_COMPONENT, &reply);
            }
        }
        for req in cam.poll() {
            let (pos, yaw, pitch) = ap.camera_pose_enu();
            let pose = CameraPose {
                position: pos,
                yaw,
                pitch,
            };
            if let Err(e) = renderer.render_par_into(&k, &pose, &mut frame) {
                event(json!({"event": "error", "what": format!("render: {e}")}));
                continue;
            }
            let ts = (t * 1e6) as u64;
            let Ok(mut bytes) = camera::encode(&frame, req.seq, ts) else {
                continue;
            };
            let n = cam.stats.frames_sent + 1;
            let corrupted = a.corrupt_every > 0 && n % a.corrupt_every == 0;
            if corrupted {
                camera::corrupt(&mut bytes);
                cam.stats.frames_corrupted += 1;
            }
            if cam.send(&bytes).is_err() || corrupted {
                continue;
            }
            if let Err(e) = scorer.add(&pose, &frame) {
                event(json!({"event": "error", "what": format!("fusion: {e}")}));
                continue;
            }
            let c = scorer.coverage();
            event(
                json!({"event": "capture", "view": scorer.views, "seq": req.seq, "t": t,
                         "pose": [pos.x, pos.y, pos.z, yaw, pitch],
                         "face_coverage": c.face_ratio(), "voxel_coverage": c.voxel_ratio()}),
            );
            if dropout.is_none()
                && a.telemetry_dropout_at_view
                    .is_some_and(|v| scorer.views >= v)
            {
                dropout = Some(DropoutReport {
                    start_s: t,
                    end_s: t + a.telemetry_dropout_s,
                    setpoints: 0,
                    max_drift_m: 0.0,
                    late_drift_m: 0.0,
                    late_setpoint_spread_m: 0.0,
                    end_offset_m: None,
                });
                late_anchor = None;
                late_sp_anchor = None;
                dropout_sp_start = ap.audit.setpoints;
                dropout_anchor = ap.body.pos;
                event(json!({"event": "dropout", "start": t, "end": t + a.telemetry_dropout_s}));
            }
        }

        // Catch up with real time, at most a quarter simulated second per round so the
        // network is served in between.
        let target = start.elapsed().as_secs_f64() * a.speedup;
        let mut steps = 0;
        while t + dt <= target && steps < (0.25 / dt) as usize {
            t += dt;
            ap.step(t, dt as f32);
            distance += (ap.body.pos - last_pos).norm();
            last_pos = ap.body.pos;
            steps += 1;
        }
        took_off |= ap.body.height() > 0.5;
        if ap.armed() != was_armed {
            was_armed = ap.armed();
            event(
                json!({"event": if was_armed { "armed" } else { "disarmed" }, "t": t, "landed": ap.landed()}),
            );
        }
        let in_dropout = match dropout.as_mut() {
            Some(d) if t < d.end_s => {
                d.max_drift_m = d.max_drift_m.max((ap.body.pos - dropout_anchor).norm());
                if t >= (d.start_s + d.end_s) / 2.0 {
                    let anchor = *late_anchor.get_or_insert(ap.body.pos);
                    d.late_drift_m = d.late_drift_m.max((ap.body.pos - anchor).norm());
                    if ap.audit.setpoints != late_sp_count
                        && let Some(sp) = ap.last_setpoint
                    {
                        let anchor = *late_sp_anchor.get_or_insert(sp);
                        d.late_setpoint_spread_m =
                            d.late_setpoint_spread_m.max((sp - anchor).norm());
                    }
                }
                late_sp_count = ap.audit.setpoints;
                d.end_offset_m = ap.last_setpoint.map(|sp| (ap.body.pos - sp).norm());
                true
            }
            _ => false,
        };
        if in_dropout {
            dropout_setpoints = ap.audit.setpoints - dropout_sp_start;
        }
        for text in std::mem::take(&mut ap.outbox) {
            mav.send(AUTOPILOT_COMPONENT, &link::statustext(&text));
            event(json!({"event": "status", "t": t, "text": text}));
        }
        for (i, d) in due.iter_mut().enumerate() {
            if t < *d {
                continue;
            }
            *d = (*d + periods[i]).max(t);
            match i {
                0 => {
                    mav.send(AUTOPILOT_COMPONENT, &link::heartbeat(&ap));
                    mav.send(AUTOPILOT_COMPONENT, &link::extended_state(&ap));
                }
                1 if !in_dropout => {
                    mav.send(AUTOPILOT_COMPONENT, &link::local_position(&ap, t));
                    mav.send(AUTOPILOT_COMPONENT, &link::attitude(&ap, t));
                }
                2 if !in_dropout => mav.send(GIMBAL_COMPONENT, &link::gimbal_status(&ap, t)),
                3 => mav.send(AUTOPILOT_COMPONENT, &link::sys_status()),
                4 => mav.send(AUTOPILOT_COMPONENT, &link::home_position(&ap)),
                _ => {}
            }
        }
        let ahead = t - start.elapsed().as_secs_f64() * a.speedup;
        if ahead > 0.0 {
            std::thread::sleep(Duration::from_secs_f64((ahead / a.speedup).min(0.002)));
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    if let Some(d) = dropout.as_mut() {
        d.setpoints = dropout_setpoints;
    }
    let c = scorer.coverage();
    let m = scorer.metrics();
    let report = Report {
        autopilot: a.autopilot,
        scene: scene_name,
        views_captured: scorer.views,
        face_coverage: c.face_ratio(),
        voxel_coverage: c.voxel_ratio(),
        eval_coverage: m.figures.cr.map(|c| c / 100.0),
        point_coverage: m.figures.point_cr / 100.0,
        chamfer_cm: m.chamfer.map(|c| c.total_cm()),
        auc: m.auc_1m,
        coverage: CoverageCounts {
            faces_seen: c.faces_seen,
            faces_total: c.faces_total,
            voxels_covered: c.voxels_covered,
            voxels_total: c.voxels_total,
        },
        setpoints: ap.audit.setpoints,
        setpoint_violations: ap.audit.violations,
        fence_breaches: ap.audit.fence_breaches,
        landed: ap.landed(),
        took_off,
        armed: ap.armed(),
        mode: format!("{:?}", ap.mode()),
        sim_time_s: t,
        wall_time_s: start.elapsed().as_secs_f64(),
        distance_m: distance,
        camera: cam.stats,
        audit: ap.audit.clone(),
        dropout,
    };
    if let Some(path) = &a.report {
        write_report(path, &report)?;
    }
    event(
        json!({"event": "exit", "views": report.views_captured, "face_coverage": report.face_coverage,
                 "voxel_coverage": report.voxel_coverage, "landed": report.landed, "violations": report.setpoint_violations}),
    );
    Ok(report)
}

fn write_report(path: &Path, r: &Report) -> Result<()> {
    let text = serde_json::to_string_pretty(r)?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
