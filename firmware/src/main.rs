//! `hestia-firmware --config FILE [--planner NAME] [--model FILE] [--log-json]`
//!
//! Runs one mission. Logs go to stderr; the last line on stdout is
//! `HESTIA_RESULT {json}` (see `mission::Report`). Exit code 0 when the mission completed
//! and the vehicle landed, 1 when the mission failed or was interrupted, 2 when it could
//! not start (bad configuration, socket).

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
use hestia_firmware::camera::{
    CameraError, DepthCamera, NoCamera, Recorder, RecordingCamera, ReplayCamera, SitlCamera,
};
use hestia_firmware::clock::{Clock, SystemClock};
use hestia_firmware::config::{CameraSource, Config, PlannerName};
use hestia_firmware::link::{Endpoint, Link};
use hestia_firmware::mission::{Input, Mission, Output, Report};
use hestia_firmware::planners;

/// Hestia's onboard program: flies the next-best-view mission over MAVLink.
#[derive(Debug, Parser)]
#[command(name = "hestia-firmware", version)]
struct Cli {
    /// The configuration file (TOML; see firmware/config/sitl.toml).
    #[arg(long)]
    config: PathBuf,
    /// Planner: frontier, orbit, random or policy (overrides planner.name).
    #[arg(long)]
    planner: Option<String>,
    /// ONNX model for the policy planner (overrides planner.model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Log as one JSON object per line.
    #[arg(long)]
    log_json: bool,
}

fn init_logging(json: bool) {
    let mut b = env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"));
    b.target(env_logger::Target::Stderr);
    if json {
        let clock = SystemClock::new();
        b.format(move |buf, record| {
            let line = serde_json::json!({
                "t": clock.now().as_secs_f64(),
                "level": record.level().as_str(),
                "target": record.target(),
                "msg": record.args().to_string(),
            });
            writeln!(buf, "{line}")
        });
    }
    b.init();
}

fn print_result(report: &Report) {
    let json = serde_json::to_string(report)
        .unwrap_or_else(|e| format!("{{\"ok\":false,\"reason\":\"{e}\"}}"));
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "HESTIA_RESULT {json}");
    let _ = out.flush();
}

fn load_config(cli: &Cli) -> anyhow::Result<Config> {
    let mut cfg = Config::load(&cli.config)?;
    if let Some(name) = &cli.planner {
        cfg.planner.name = PlannerName::parse(name).with_context(|| {
            format!("--planner {name:?}: expected frontier, orbit, random or policy")
        })?;
    }
    if let Some(model) = &cli.model {
        cfg.planner.model = Some(model.clone());
    }
    cfg.validate()?;
    Ok(cfg)
}

fn open_camera(cfg: &Config) -> anyhow::Result<Box<dyn DepthCamera>> {
    let c = &cfg.camera;
    let cam: Box<dyn DepthCamera> = match c.source {
        CameraSource::Sitl => {
            let addr = c
                .address
                .as_deref()
                .context("camera.address")?
                .parse()
                .context("camera.address")?;
            log::info!("camera: SITL at {addr}");
            Box::new(SitlCamera::new(addr))
        }
        CameraSource::Replay => {
            let dir = c.directory.as_deref().context("camera.directory")?;
            let cam = ReplayCamera::open(dir)?;
            log::info!(
                "camera: replay of {} frames from {}",
                cam.remaining(),
                dir.display()
            );
            Box::new(cam)
        }
        CameraSource::None => {
            log::warn!("camera: none (requests are never answered)");
            Box::new(NoCamera)
        }
    };
    Ok(match &c.record_directory {
        Some(dir) => {
            log::info!("recording frames to {}", dir.display());
            Box::new(RecordingCamera::new(
                cam,
                Recorder::new(dir).context("camera.record_directory")?,
            ))
        }
        None => cam,
    })
}

struct Io {
    link: Link,
    camera: Box<dyn DepthCamera>,
}

impl Io {
    /// Carries out outputs; camera request failures come back as inputs.
    fn dispatch(&mut self, mission: &mut Mission<SystemClock>, outputs: Vec<Output>) {
        let mut queue = std::collections::VecDeque::from(outputs);
        while let Some(o) = queue.pop_front() {
            match o {
                Output::Send(m) => {
                    self.link.send(&m);
                }
                Output::Capture { seq, fc_time_us } => {
                    if let Err(e) = self.camera.request(seq, fc_time_us) {
                        queue.extend(mission.handle(Input::CameraFault(&e)));
                    }
                }
            }
        }
    }
}

fn run(cli: &Cli) -> anyhow::Result<Report> {
    let cfg = load_config(cli)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let endpoint = Endpoint::parse(&cfg.mavlink.endpoint)?;
    let link = Link::open(endpoint, cfg.mavlink.system_id, cfg.mavlink.component_id)
        .with_context(|| format!("opening {}", cfg.mavlink.endpoint))?;
    log::info!(
        "MAVLink {} (local {}), system {} component {}",
        cfg.mavlink.endpoint,
        link.local_addr().map_or("?".into(), |a| a.to_string()),
        cfg.mavlink.system_id,
        cfg.mavlink.component_id
    );
    let camera = open_camera(&cfg)?;
    let name = cfg.planner.name;
    let (planner, planner_name, startup_fallback) = match planners::build(name, &cfg) {
        Ok(p) => (p, name.as_str(), false),
        Err(e) => {
            log::error!("planner {}: {e}; flying frontier instead", name.as_str());
            let p: planners::BoxedPlanner = Box::new(planners::frontier(cfg.mission.seed));
            (p, PlannerName::Frontier.as_str(), true)
        }
    };
    log::info!("planner: {planner_name}");
    let mut mission = Mission::new(cfg, SystemClock::new(), planner, planner_name);
    let mut io = Io { link, camera };
    let mut signalled = false;
    let status_clock = SystemClock::new();
    let mut next_status = Duration::from_secs(10);
    loop {
        if stop.load(Ordering::SeqCst) && !signalled {
            signalled = true;
            let o = mission.handle(Input::Shutdown);
            io.dispatch(&mut mission, o);
        }
        for r in io.link.recv(Duration::from_millis(5)) {
            let o = mission.handle(Input::Mavlink(&r));
            io.dispatch(&mut mission, o);
        }
        // Bounded per turn so a flood of corrupt camera bytes cannot starve the link.
        for _ in 0..64 {
            match io.camera.poll() {
                Ok(None) => break,
                Ok(Some(frame)) => {
                    let o = mission.handle(Input::Frame(frame));
                    io.dispatch(&mut mission, o);
                }
                Err(e) => {
                    let disconnected = matches!(e, CameraError::Disconnected(_));
                    let o = mission.handle(Input::CameraFault(&e));
                    io.dispatch(&mut mission, o);
                    if disconnected {
                        break;
                    }
                }
            }
        }
        let o = mission.handle(Input::Tick);
        io.dispatch(&mut mission, o);
        if mission.outcome().is_some() {
            break;
        }
        if status_clock.now() >= next_status {
            next_status += Duration::from_secs(10);
            let m = io.link.malformed();
            let r = mission.report();
            log::info!(
                "status: {} views, {} setpoints, malformed MAVLink {} (bad CRC {}, truncated {}, junk bytes {}), camera faults {}",
                r.views_taken,
                r.setpoints_sent,
                m.total(),
                m.bad_crc,
                m.truncated,
                m.junk_bytes,
                r.malformed_camera
            );
        }
    }
    let mut report = mission.report();
    report.malformed_mavlink = io.link.malformed();
    if startup_fallback {
        report.fallbacks += 1;
    }
    if !report.ok && report.reason.is_empty() {
        bail!("mission ended without a reason");
    }
    Ok(report)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.log_json);
    match run(&cli) {
        Ok(report) => {
            let ok = report.ok;
            print_result(&report);
            if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            log::error!("{e:#}");
            let json = serde_json::json!({ "ok": false, "reason": format!("{e:#}") });
            println!("HESTIA_RESULT {json}");
            ExitCode::from(2)
        }
    }
}
