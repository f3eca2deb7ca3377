//! The vehicle process: the scene, and the loop that ties the autopilot, the MAVLink
//! link, the camera and the simulated clock together; the final JSON report.
//!
//! Simulated time advances in fixed physics steps, paced to `speedup` times real time.
//! Telemetry is scheduled on simulated time, so at `--speedup 4` the companion sees
//! 20 Hz positions four times as often in real seconds, with timestamps 50 ms apart.
//! Events go to stdout as JSON lines ([`VehicleEvent`]: `ready`, `capture`, `status`,
//! `crash`, `exit`, ...) so a supervisor (`hestia sitl`, the end-to-end tests) can follow
//! the mission. Every physics step tests the body against the scene's mesh (the one the
//! camera renders, [`Collider`]); a crash is announced on stdout and on stderr, and kept in
//! the report.

mod capture;

use std::io::{BufRead, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hestia_core::mount::Mount;
use hestia_core::{Intrinsics, Vec3};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, TIMESYNC_DATA};

use super::args::{Boxes, VehicleArgs};
use super::autopilot::Autopilot;
use super::camera_server::{CameraServer, Scorer};
use super::collision::Collider;
use super::dropout::DropoutWatch;
pub use super::events::{CoverageCounts, DropoutReport, Report, VehicleEvent};
use super::link::{self, AUTOPILOT_COMPONENT, Link};
use super::telemetry::Telemetry;
use crate::placement::Placement;
use crate::render::{DepthRenderer, Image, Renderer};
use crate::truth::{GroundTruth, TruthOptions};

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

/// The scene, the autopilot and the bound ports: everything but the clock.
struct World {
    scene_name: String,
    k: Intrinsics,
    renderer: Box<dyn DepthRenderer>,
    /// Where the camera sits on the body.
    mount: Mount,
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
        let k = a.intrinsics()?;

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
        let collider = Collider::new(&mesh, boxes.scene.min.z, a.body_radius)
            .map_err(|e| anyhow::anyhow!("--body-radius / scene {scene_name}: {e}"))?;
        let ap = Autopilot::new(boxes.autopilot(a)).with_collider(Arc::new(collider));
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
            mount: a.mount(),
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

/// How far (simulated s) the simulator may fall behind real time before its clock
/// pauses: one round's catch-up, a quarter of PX4's offboard-loss timeout.
const MAX_LAG_S: f64 = 0.25;

/// The simulated clock: real time times the speed-up, less the real time it paused.
///
/// A simulator more than [`MAX_LAG_S`] behind (its process descheduled, a slow render)
/// pauses its clock instead of fast-forwarding, as a lockstep SITL does: fast-forwarding
/// would step the physics past the setpoints still queued in its socket, and its
/// autopilot would then blame the companion for a silence that was the simulator's.
#[derive(Debug, Clone, Copy)]
struct SimClock {
    speedup: f64,
    /// Real seconds paused so far.
    paused: f64,
}

impl SimClock {
    fn new(speedup: f64) -> Self {
        Self {
            speedup,
            paused: 0.0,
        }
    }

    /// Simulated time at `real` seconds since the start.
    fn sim_time(&self, real: f64) -> f64 {
        (real - self.paused) * self.speedup
    }

    /// Real seconds since the start at simulated time `t` (the inverse of
    /// [`SimClock::sim_time`] with the pauses so far).
    fn real_time(&self, t: f64) -> f64 {
        t / self.speedup + self.paused
    }

    /// The simulated time to step to from `t` at `real` seconds since the start,
    /// pausing the clock where `t` is more than [`MAX_LAG_S`] behind.
    fn target(&mut self, real: f64, t: f64) -> f64 {
        let behind = self.sim_time(real) - t;
        if behind > MAX_LAG_S {
            self.paused += (behind - MAX_LAG_S) / self.speedup;
        }
        self.sim_time(real)
    }
}

/// What the flight itself left: path length and whether it armed or took off.
#[derive(Debug, Clone, Copy)]
struct Flight {
    last_pos: Vec3,
    distance: f32,
    took_off: bool,
    was_armed: bool,
    /// The crash was announced.
    crash_told: bool,
}

/// The `crash` event, the first time it is asked after `ap` crashed (`told` remembers).
fn crash_news(told: &mut bool, ap: &Autopilot) -> Option<VehicleEvent> {
    if *told {
        return None;
    }
    let crash = ap.crash()?;
    *told = true;
    Some(VehicleEvent::Crash(crash.clone()))
}

/// The running vehicle: the world on the simulated clock.
struct Vehicle<'a> {
    a: &'a VehicleArgs,
    w: World,
    /// The frame as rendered (scored), and as the camera measured it (sent).
    frame: Image,
    measured: Image,
    telemetry: Telemetry,
    dropout: DropoutWatch,
    flight: Flight,
    /// When the clock started (real time).
    start: Instant,
    /// Simulated time against real time since `start`.
    clock: SimClock,
    /// Simulated time (s).
    t: f64,
    /// When the flight controller last booted (simulated s): its clock reads `t - booted`.
    booted: f64,
    rebooted: bool,
    /// Physics step (s).
    dt: f64,
    /// When the camera fault began (simulated s).
    camera_fault_since: Option<f64>,
    /// CLOCK_MONOTONIC at `start`.
    start_monotonic: Duration,
}

/// This machine's CLOCK_MONOTONIC (the clock a camera bridge on the companion stamps
/// frames in; the SITL camera's `--camera-clock monotonic`).
fn monotonic_now() -> Duration {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    Duration::new(
        u64::try_from(t.tv_sec).unwrap_or(0),
        u32::try_from(t.tv_nsec).unwrap_or(0),
    )
}

impl<'a> Vehicle<'a> {
    /// Starts the simulated clock at zero.
    fn new(a: &'a VehicleArgs, w: World) -> Self {
        let start = Instant::now();
        let frame = Image::new(w.k.width, w.k.height);
        let flight = Flight {
            last_pos: w.ap.body.pos,
            distance: 0.0,
            took_off: false,
            was_armed: false,
            crash_told: false,
        };
        Self {
            a,
            w,
            measured: Image::default(),
            frame,
            telemetry: Telemetry::default(),
            dropout: DropoutWatch::default(),
            flight,
            start,
            clock: SimClock::new(a.speedup),
            t: 0.0,
            booted: 0.0,
            rebooted: false,
            dt: 1.0 / a.physics_hz,
            camera_fault_since: None,
            start_monotonic: monotonic_now(),
        }
    }

    /// The flight controller's clock (s) `since_boot` simulated seconds after its boot:
    /// `--clock-offset-s` ahead, `--clock-drift-ppm` fast.
    fn fc_clock(&self, since_boot: f64) -> f64 {
        self.a.clock_offset_s + since_boot * (1.0 + self.a.clock_drift_ppm * 1e-6)
    }

    /// The flight controller's clock (s) at simulated time `t`.
    fn fc_clock_at(&self, t: f64) -> f64 {
        self.fc_clock(t - self.booted)
    }

    /// CLOCK_MONOTONIC (µs) at simulated time `t`.
    fn monotonic_us_at(&self, t: f64) -> u64 {
        let real = Duration::from_secs_f64(self.clock.real_time(t).max(0.0));
        (self.start_monotonic + real).as_micros() as u64
    }

    /// Answers a TIMESYNC request (`tc1 = 0`) as ArduPilot does: its boot clock (ns)
    /// in `tc1`, `ts1` echoed, addressed to the asker. The clock is read at the real
    /// instant of the answer, not at the last physics step.
    fn timesync_answer(&self, h: &MavHeader, t: &TIMESYNC_DATA) -> Option<MavMessage> {
        if t.tc1 != 0 {
            return None;
        }
        let now = self.clock.sim_time(self.start.elapsed().as_secs_f64());
        let tc1 = (self.fc_clock_at(now).max(0.0) * 1e9) as i64;
        Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1,
            ts1: t.ts1,
            target_system: h.system_id as u8,
            target_component: h.component_id,
        }))
    }

    /// One round: serve the link and the camera, step the physics up to real time, report
    /// what changed, send the telemetry due, and sleep a little.
    fn tick(&mut self) {
        self.serve_link();
        self.serve_camera();
        self.advance();
        self.watch_crash();
        self.watch_arming();
        let in_dropout = self.dropout.track(self.t, &self.w.ap);
        self.relay_status();
        let fc_t = self.fc_clock_at(self.t);
        self.telemetry
            .send_due(&mut self.w.mav, &self.w.ap, (self.t, fc_t), in_dropout);
        self.pace();
    }

    /// Answers every MAVLink message received that is for the autopilot (the link routes
    /// the rest on).
    fn serve_link(&mut self) {
        let t = self.fc_clock_at(self.t);
        for (h, msg) in self.w.mav.recv_all() {
            if let MavMessage::TIMESYNC(ts) = &msg {
                if let Some(answer) = self.timesync_answer(&h, ts) {
                    self.w.mav.send(AUTOPILOT_COMPONENT, &answer);
                }
                continue;
            }
            for reply in link::handle(&mut self.w.ap, &h, &msg, t) {
                self.w.mav.send(AUTOPILOT_COMPONENT, &reply);
            }
        }
    }

    /// Catches up with real time (see [`SimClock`]), at most a quarter simulated second
    /// per round so the network is served in between.
    fn advance(&mut self) {
        let target = self
            .clock
            .target(self.start.elapsed().as_secs_f64(), self.t);
        let (dt, ap, f) = (self.dt, &mut self.w.ap, &mut self.flight);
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

    /// Announces the crash, once: on stdout as an event, on stderr in words.
    fn watch_crash(&mut self) {
        if let Some(e) = crash_news(&mut self.flight.crash_told, &self.w.ap) {
            if let VehicleEvent::Crash(c) = &e {
                eprintln!("hestia-vehicle: CRASH: the vehicle {c}");
            }
            emit(&e);
        }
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
        let ahead = self.t - self.clock.sim_time(self.start.elapsed().as_secs_f64());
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
            clock,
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
            slipped_s: clock.paused,
            distance_m: flight.distance,
            camera: w.cam.stats,
            audit: w.ap.final_audit(),
            dropout,
            body_radius_m: a.body_radius,
            crash: w.ap.crash().cloned(),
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
        crashed: report.crash.is_some(),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The autopilot stepped as [`Vehicle::advance`] steps it, asked for news after each
    /// round as [`Vehicle::tick`] asks: ArduPilot takes off, is sent through a wall, and
    /// the `crash` line comes once, where the wall is.
    #[test]
    fn a_flight_through_a_wall_gives_one_crash_line() {
        use crate::mesh::TriMesh;
        use crate::vehicle::autopilot::tests::cfg;
        use crate::vehicle::collision::Collider;
        use crate::vehicle::modes::copter;
        use mavlink::dialects::ardupilotmega::MavCmd;

        // A wall 1 cm thick across y = 0, x in [-5, 5], 10 m high.
        let wall = TriMesh::cuboid(Vec3::new(-5.0, -0.005, 0.0), Vec3::new(5.0, 0.005, 10.0));
        let collider = Arc::new(Collider::new(&wall, 0.0, 0.35).unwrap());
        let mut ap =
            Autopilot::new(cfg(crate::vehicle::Flavour::ArduPilot)).with_collider(collider);
        ap.on_set_mode(copter::GUIDED, 0);
        ap.on_command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        ap.on_command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0],
        );
        let (dt, mut t, mut told) = (1.0 / 200.0, 0.0, false);
        let mut lines = Vec::new();
        for round in 0..4000 {
            if round == 1600 {
                let target = ap.config().frame.enu_to_ned(&Vec3::new(0.0, 5.0, 5.0));
                ap.on_setpoint(true, Some(target), Some(0.0));
            }
            t += dt;
            ap.step(t, dt as f32);
            lines.extend(crash_news(&mut told, &ap));
        }
        assert_eq!(lines.len(), 1, "{lines:?}");
        let VehicleEvent::Crash(c) = &lines[0] else {
            panic!("{lines:?}");
        };
        assert!((c.position_enu[1] + 0.355).abs() < 1e-3, "{c:?}");
        assert!(c.t_s > 8.0, "{c:?}");
        let line = serde_json::to_string(&lines[0]).unwrap();
        assert!(line.starts_with(r#"{"event":"crash","t_s":"#), "{line}");
    }

    #[test]
    fn the_sim_clock_runs_at_its_speed_up_while_the_simulator_keeps_up() {
        let mut c = SimClock::new(4.0);
        let mut t = 0.0;
        for round in 1..=100 {
            let real = f64::from(round) * 0.01;
            t = c.target(real, t);
            assert!((t - real * 4.0).abs() < 1e-9, "{round}: {t}");
        }
        assert_eq!(c.paused, 0.0);
    }

    #[test]
    fn a_stalled_simulator_pauses_its_clock_rather_than_fast_forward() {
        let mut c = SimClock::new(4.0);
        let t = c.target(1.0, 4.0);
        assert_eq!(t, 4.0);
        // Descheduled for 2 s real: 8 simulated s behind. It steps at most MAX_LAG_S on.
        let after = c.target(3.0, t);
        assert!((after - (t + MAX_LAG_S)).abs() < 1e-9, "{after}");
        assert!((c.paused - (8.0 - MAX_LAG_S) / 4.0).abs() < 1e-9);
        // From there the clock runs at its speed-up again, from where it paused.
        let next = c.target(3.05, after);
        assert!((next - (after + 0.2)).abs() < 1e-9, "{next}");
        assert!((c.sim_time(3.05) - next).abs() < 1e-9);
    }
}
