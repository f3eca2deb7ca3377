//! The vehicle process: flags, the scene, and the loop that ties the autopilot, the MAVLink
//! link, the camera and the simulated clock together; the final JSON report.
//!
//! Simulated time advances in fixed physics steps, paced to `speedup` times real time.
//! Telemetry is scheduled on simulated time, so at `--speedup 4` the companion sees
//! 20 Hz positions four times as often in real seconds, with timestamps 50 ms apart.
//! Events go to stdout as JSON lines ([`VehicleEvent`]: `ready`, `capture`, `status`,
//! `exit`, ...) so a supervisor (`hestia sitl`, the end-to-end tests) can follow the
//! mission.

use std::io::{BufRead, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use hestia_core::{CameraPose, Intrinsics, SceneBox, Vec3};

use super::autopilot::{Autopilot, AutopilotConfig, Flavour};
use super::camera::{self, CameraServer, Scorer};
use super::dropout::DropoutWatch;
use super::dynamics::Limits;
pub use super::events::{CoverageCounts, DropoutReport, Report, VehicleEvent};
use super::faults::{self, CameraFault};
use super::frames::LocalFrame;
use super::link::{self, AUTOPILOT_COMPONENT, Link};
use super::telemetry::Telemetry;
use crate::dataset::SceneArgs;
use crate::placement::Placement;
use crate::render::{DepthRenderer, Frame, Renderer};
use crate::truth::{GroundTruth, TruthOptions};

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
    /// UDP address of a second MAVLink port, for ground stations (port 0: any free
    /// port). The vehicle then routes between it and `--mavlink` as an autopilot routes
    /// between its links, so a ground station reaches the companion through it.
    #[arg(long)]
    pub gcs: Option<SocketAddr>,
    /// TCP address of the SITL camera (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:5770")]
    pub camera: SocketAddr,
    /// Which autopilot to imitate: ardupilot or px4.
    #[arg(long, value_enum, default_value_t = Flavour::ArduPilot)]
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
    /// Reboot the flight controller, as a companion sees one (its clock restarts from
    /// zero), once this many views were captured.
    #[arg(long)]
    pub reboot_at_view: Option<u32>,
    /// Make the camera fail from this view on (see `faults`).
    #[arg(long, value_enum)]
    pub camera_fault: Option<CameraFault>,
    /// The view after which the camera fault begins.
    #[arg(long, default_value_t = 2)]
    pub camera_fault_at_view: u32,
    /// How long a camera blackout lasts (simulated seconds).
    #[arg(long, default_value_t = 40.0)]
    pub camera_fault_s: f64,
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

/// Writes one event line to stdout.
fn emit(e: &VehicleEvent) {
    let Ok(line) = serde_json::to_string(e) else {
        return;
    };
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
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

/// The scene box, the safe box and the geofence the flags describe.
struct Boxes {
    scene: SceneBox,
    safe: SceneBox,
    fence: SceneBox,
}

impl Boxes {
    fn new(a: &VehicleArgs) -> Result<Self> {
        let scene = SceneBox::new(a.scene_min, a.scene_max)
            .map_err(|e| anyhow::anyhow!("scene box: {e:?}"))?;
        let safe = SceneBox::new(a.safe_min, a.safe_max)
            .map_err(|e| anyhow::anyhow!("safe box: {e:?}"))?;
        let m = a.fence_margin.max(0.0);
        let fence = SceneBox::new(
            scene.min - Vec3::new(m, m, 1.0),
            Vec3::new(scene.max.x + m, scene.max.y + m, scene.max.z),
        )
        .map_err(|e| anyhow::anyhow!("fence: {e:?}"))?;
        Ok(Self { scene, safe, fence })
    }

    fn autopilot(self, a: &VehicleArgs) -> AutopilotConfig {
        AutopilotConfig {
            flavour: a.autopilot,
            frame: LocalFrame {
                origin_ned: a.origin_ned,
            },
            home_enu: Vec3::new(a.home.0, a.home.1, self.scene.min.z),
            limits: Limits {
                speed_h: a.max_speed,
                ..Limits::default()
            },
            gimbal_rate: a.gimbal_rate_deg.to_radians(),
            safe_box: self.safe,
            fence: self.fence,
            rtl_height: 5.0,
            land_speed: 1.0,
        }
    }
}

/// The scene, the autopilot and the bound ports: everything but the clock.
struct World {
    scene_name: String,
    k: Intrinsics,
    renderer: Box<dyn DepthRenderer>,
    scorer: Scorer,
    ap: Autopilot,
    mav: Link,
    cam: CameraServer,
}

impl World {
    /// Checks the flags, builds the scene's ground truth and binds the ports.
    fn build(a: &VehicleArgs) -> Result<Self> {
        if !(a.speedup > 0.0
            && a.speedup.is_finite()
            && a.physics_hz >= 20.0
            && a.physics_hz.is_finite())
        {
            bail!("--speedup must be > 0 and --physics-hz >= 20");
        }
        let boxes = Boxes::new(a)?;
        let k = Intrinsics::default().scaled(a.width, a.height);
        k.validate().map_err(|e| anyhow::anyhow!("camera: {e}"))?;

        let (scene_name, mesh) = load_scene(a)?;
        let truth = GroundTruth::build(
            &mesh,
            &boxes.scene,
            &TruthOptions {
                points: 20_000,
                ..TruthOptions::default()
            },
        )
        .map_err(|e| anyhow::anyhow!("ground truth of {scene_name}: {e}"))?;
        let renderer: Box<dyn DepthRenderer> = Box::new(Renderer::new(&mesh, &boxes.scene));
        let scorer = Scorer::new(truth, k);
        let ap = Autopilot::new(boxes.autopilot(a));
        let mut mav = Link::bind(a.mavlink, a.system_id).context("binding the MAVLink port")?;
        if let Some(gcs) = a.gcs {
            mav.bind_gcs(gcs)
                .context("binding the ground-station MAVLink port")?;
        }
        let cam = CameraServer::bind(a.camera).context("binding the camera port")?;
        Ok(Self {
            scene_name,
            k,
            renderer,
            scorer,
            ap,
            mav,
            cam,
        })
    }

    /// The `ready` line: the bound addresses.
    fn ready(&self, a: &VehicleArgs) -> Result<VehicleEvent> {
        Ok(VehicleEvent::Ready {
            mavlink: self.mav.local_addr()?.to_string(),
            gcs: self.mav.gcs_addr().transpose()?.map(|g| g.to_string()),
            camera: self.cam.local_addr()?.to_string(),
            autopilot: a.autopilot,
            scene: self.scene_name.clone(),
        })
    }
}

/// Set on SIGTERM, SIGINT, or (with `--stdin-lifeline`) when standard input closes.
fn stop_flag(stdin_lifeline: bool) -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    if stdin_lifeline {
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
    Ok(stop)
}

/// What the flight itself left: path length and whether it armed or took off.
#[derive(Debug, Clone, Copy)]
struct Flight {
    last_pos: Vec3,
    distance: f32,
    took_off: bool,
    was_armed: bool,
}

/// The running vehicle: the world on the simulated clock.
struct Vehicle<'a> {
    a: &'a VehicleArgs,
    w: World,
    frame: Frame,
    telemetry: Telemetry,
    dropout: DropoutWatch,
    flight: Flight,
    /// When the clock started (real time).
    start: Instant,
    /// Simulated time (s).
    t: f64,
    /// When the flight controller last booted (simulated s): its clock reads `t - booted`.
    booted: f64,
    rebooted: bool,
    /// Physics step (s).
    dt: f64,
    /// When the camera fault began (simulated s).
    camera_fault_since: Option<f64>,
}

impl<'a> Vehicle<'a> {
    /// Starts the simulated clock at zero.
    fn new(a: &'a VehicleArgs, w: World) -> Self {
        let start = Instant::now();
        let frame = Frame::new(w.k.width, w.k.height);
        let flight = Flight {
            last_pos: w.ap.body.pos,
            distance: 0.0,
            took_off: false,
            was_armed: false,
        };
        Self {
            a,
            w,
            frame,
            telemetry: Telemetry::default(),
            dropout: DropoutWatch::default(),
            flight,
            start,
            t: 0.0,
            booted: 0.0,
            rebooted: false,
            dt: 1.0 / a.physics_hz,
            camera_fault_since: None,
        }
    }

    /// One round: serve the link and the camera, step the physics up to real time, report
    /// what changed, send the telemetry due, and sleep a little.
    fn tick(&mut self) {
        self.serve_link();
        self.serve_camera();
        self.advance();
        self.watch_arming();
        let in_dropout = self.dropout.track(self.t, &self.w.ap);
        self.relay_status();
        self.telemetry.send_due(
            &mut self.w.mav,
            &self.w.ap,
            (self.t, self.t - self.booted),
            in_dropout,
        );
        self.pace();
    }

    /// Answers every MAVLink message received that is for the autopilot (the link routes
    /// the rest on).
    fn serve_link(&mut self) {
        for (_, msg) in self.w.mav.recv_all() {
            for reply in link::handle(&mut self.w.ap, &msg) {
                self.w.mav.send(AUTOPILOT_COMPONENT, &reply);
            }
        }
    }

    /// Answers every capture request; starts the dropout when its view is reached.
    fn serve_camera(&mut self) {
        let fault = self.camera_fault();
        self.w.cam.refuse = fault == Some(CameraFault::Blackout);
        for req in self.w.cam.poll() {
            match fault {
                Some(CameraFault::Stall) => continue,
                Some(CameraFault::Junk) => {
                    let junk = faults::junk(faults::JUNK_BYTES, u64::from(req.seq));
                    if self.w.cam.send_raw(&junk).is_ok() {
                        self.w.cam.stats.junk_sent += 1;
                    }
                    continue;
                }
                _ => {}
            }
            if !self.capture(req.seq) {
                continue;
            }
            let reached = self
                .a
                .telemetry_dropout_at_view
                .is_some_and(|v| self.w.scorer.views >= v);
            if reached
                && let Some((start, end)) =
                    self.dropout
                        .start(self.t, self.a.telemetry_dropout_s, &self.w.ap)
            {
                emit(&VehicleEvent::Dropout { start, end });
            }
            if !self.rebooted
                && self
                    .a
                    .reboot_at_view
                    .is_some_and(|v| self.w.scorer.views >= v)
            {
                self.rebooted = true;
                self.booted = self.t;
                emit(&VehicleEvent::Status {
                    t: self.t,
                    text: "flight controller rebooted: its clock restarts".into(),
                });
            }
        }
    }

    /// Renders at the true pose and sends the frame (corrupted every `--corrupt-every`);
    /// scores it unless corrupted. Whether it was scored.
    fn capture(&mut self, seq: u32) -> bool {
        let (pos, yaw, pitch) = self.w.ap.camera_pose_enu();
        let pose = CameraPose {
            position: pos,
            yaw,
            pitch,
        };
        if let Err(e) = self
            .w
            .renderer
            .render_par_into(&self.w.k, &pose, &mut self.frame)
        {
            emit(&VehicleEvent::Error {
                what: format!("render: {e}"),
            });
            return false;
        }
        let ts = ((self.t - self.booted) * 1e6) as u64;
        let Ok(mut bytes) = camera::encode(&self.frame, seq, ts) else {
            return false;
        };
        let cam = &mut self.w.cam;
        let n = cam.stats.frames_sent + 1;
        let corrupted = self.a.corrupt_every > 0 && n.is_multiple_of(self.a.corrupt_every);
        if corrupted {
            camera::corrupt(&mut bytes);
            cam.stats.frames_corrupted += 1;
        }
        if cam.send(&bytes).is_err() || corrupted {
            return false;
        }
        if let Err(e) = self.w.scorer.add(&pose, &self.frame) {
            emit(&VehicleEvent::Error {
                what: format!("fusion: {e}"),
            });
            return false;
        }
        let c = self.w.scorer.coverage();
        emit(&VehicleEvent::Capture {
            view: self.w.scorer.views,
            seq,
            t: self.t,
            pose: [pos.x, pos.y, pos.z, yaw, pitch].map(f64::from),
            face_coverage: f64::from(c.face_ratio()),
            voxel_coverage: f64::from(c.voxel_ratio()),
        });
        true
    }

    /// The camera fault in force now, if any (it begins once its view was captured; a
    /// blackout ends after its time).
    fn camera_fault(&mut self) -> Option<CameraFault> {
        let fault = self.a.camera_fault?;
        if self.camera_fault_since.is_none() && self.w.scorer.views >= self.a.camera_fault_at_view {
            self.camera_fault_since = Some(self.t);
            emit(&VehicleEvent::Status {
                t: self.t,
                text: format!("camera fault: {fault:?}"),
            });
        }
        let since = self.camera_fault_since?;
        match fault {
            CameraFault::Blackout if self.t > since + self.a.camera_fault_s => None,
            f => Some(f),
        }
    }

    /// Catches up with real time, at most a quarter simulated second per round so the
    /// network is served in between.
    fn advance(&mut self) {
        let (dt, ap, f) = (self.dt, &mut self.w.ap, &mut self.flight);
        let target = self.start.elapsed().as_secs_f64() * self.a.speedup;
        let mut steps = 0;
        while self.t + dt <= target && steps < (0.25 / dt) as usize {
            self.t += dt;
            ap.step(self.t, dt as f32);
            f.distance += (ap.body.pos - f.last_pos).norm();
            f.last_pos = ap.body.pos;
            steps += 1;
        }
        f.took_off |= ap.body.height() > 0.5;
    }

    /// Announces arming and disarming.
    fn watch_arming(&mut self) {
        let armed = self.w.ap.armed();
        if armed == self.flight.was_armed {
            return;
        }
        self.flight.was_armed = armed;
        let (t, landed) = (self.t, self.w.ap.landed());
        emit(&if armed {
            VehicleEvent::Armed { t, landed }
        } else {
            VehicleEvent::Disarmed { t, landed }
        });
    }

    /// Sends the autopilot's status texts, and announces them.
    fn relay_status(&mut self) {
        for text in std::mem::take(&mut self.w.ap.outbox) {
            self.w
                .mav
                .send(AUTOPILOT_COMPONENT, &link::statustext(&text));
            emit(&VehicleEvent::Status { t: self.t, text });
        }
    }

    /// Sleeps while the simulation is ahead of real time (briefly, to serve the network),
    /// else yields a moment.
    fn pace(&self) {
        let ahead = self.t - self.start.elapsed().as_secs_f64() * self.a.speedup;
        if ahead > 0.0 {
            std::thread::sleep(Duration::from_secs_f64((ahead / self.a.speedup).min(0.002)));
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// The final report.
    fn report(self) -> Report {
        let Self {
            a,
            w,
            dropout,
            flight,
            start,
            t,
            ..
        } = self;
        let dropout = dropout.finish();
        let c = w.scorer.coverage();
        let m = w.scorer.metrics();
        Report {
            autopilot: a.autopilot,
            scene: w.scene_name,
            views_captured: w.scorer.views,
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
            setpoints: w.ap.audit.setpoints,
            setpoint_violations: w.ap.audit.violations,
            fence_breaches: w.ap.audit.fence_breaches,
            landed: w.ap.landed(),
            took_off: flight.took_off,
            armed: w.ap.armed(),
            mode: format!("{:?}", w.ap.mode()),
            sim_time_s: t,
            wall_time_s: start.elapsed().as_secs_f64(),
            distance_m: flight.distance,
            camera: w.cam.stats,
            audit: w.ap.final_audit(),
            dropout,
        }
    }
}

/// Runs the vehicle until a stop condition; writes the report.
pub fn run(a: VehicleArgs) -> Result<Report> {
    let world = World::build(&a)?;
    emit(&world.ready(&a)?);
    let stop = stop_flag(a.stdin_lifeline)?;
    let mut v = Vehicle::new(&a, world);
    while !stop.load(Ordering::SeqCst) && v.t < a.max_time {
        v.tick();
    }
    let report = v.report();
    if let Some(path) = &a.report {
        write_report(path, &report)?;
    }
    emit(&VehicleEvent::Exit {
        views: report.views_captured,
        face_coverage: f64::from(report.face_coverage),
        voxel_coverage: f64::from(report.voxel_coverage),
        landed: report.landed,
        violations: report.setpoint_violations,
    });
    Ok(report)
}

fn write_report(path: &Path, r: &Report) -> Result<()> {
    let text = serde_json::to_string_pretty(r)?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
