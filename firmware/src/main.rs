//! `hestia-firmware --config FILE [--planner NAME] [--model FILE] [--log-json]`
//!
//! Runs one mission. Logs go to stderr; the last line on stdout is
//! `HESTIA_RESULT {json}` (see `report::Report`). Exit code 0 when the mission completed
//! and the vehicle landed, 1 when the mission failed or was interrupted, 2 when it could
//! not start (bad configuration, socket).

use std::collections::VecDeque;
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
use hestia_firmware::config::{CameraSource, Config, ConfigFile};
use hestia_firmware::fallback::PlannerWithFallback;
use hestia_firmware::link::Link;
use hestia_firmware::mission::{Input, Mission, Output};
use hestia_firmware::planners::PlannerName;
use hestia_firmware::report::Report;

/// Camera reads per loop turn, so a flood of corrupt camera bytes cannot starve the link.
const CAMERA_POLLS_PER_TURN: usize = 64;
/// How long one turn waits for MAVLink input.
const LINK_WAIT: Duration = Duration::from_millis(5);
/// Interval of the status log line.
const STATUS_EVERY: Duration = Duration::from_secs(10);

/// Hestia's onboard program: flies the next-best-view mission over MAVLink.
#[derive(Debug, Parser)]
#[command(name = "hestia-firmware", version)]
struct Cli {
    /// The configuration file (TOML; see firmware/config/sitl.toml).
    #[arg(long)]
    config: PathBuf,
    /// Planner: frontier, orbit, random or policy (overrides planner.name).
    #[arg(long)]
    planner: Option<PlannerName>,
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
    let _ = writeln!(out, "{}{json}", hestia_firmware::report::RESULT_PREFIX);
    let _ = out.flush();
}

/// The file, the command line's overrides, then validation.
fn load_config(cli: &Cli) -> anyhow::Result<Config> {
    let mut file = ConfigFile::read(&cli.config)?;
    if let Some(name) = cli.planner {
        file.planner.name = name;
    }
    if let Some(model) = &cli.model {
        file.planner.model = Some(model.clone());
    }
    Ok(Config::try_from(file)?)
}

fn open_camera(cfg: &Config) -> anyhow::Result<Box<dyn DepthCamera>> {
    let c = &cfg.camera;
    let cam: Box<dyn DepthCamera> = match &c.source {
        CameraSource::Sitl { address } => {
            log::info!("camera: SITL at {address}");
            Box::new(SitlCamera::new(*address))
        }
        CameraSource::Replay { directory } => {
            let cam = ReplayCamera::open(directory)?;
            log::info!(
                "camera: replay of {} frames from {}",
                cam.remaining(),
                directory.display()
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

/// The mission with its link and camera: each loop turn takes the inputs in, hands them
/// to the mission and carries out what it returns.
struct Program {
    link: Link,
    camera: Box<dyn DepthCamera>,
    mission: Mission<SystemClock>,
    /// Capture requests the camera refused: they come back as inputs, in the loop, not
    /// from inside carrying out.
    camera_faults: VecDeque<CameraError>,
    signalled: bool,
    status_clock: SystemClock,
    next_status: Duration,
}

impl Program {
    fn feed(&mut self, input: Input<'_>) {
        let outputs = self.mission.handle(input);
        self.carry_out(outputs);
        while let Some(e) = self.camera_faults.pop_front() {
            let outputs = self.mission.handle(Input::CameraFault(&e));
            self.carry_out(outputs);
        }
    }

    fn carry_out(&mut self, outputs: Vec<Output>) {
        for o in outputs {
            match o {
                Output::Send(m) => {
                    self.link.send(&m);
                }
                Output::Capture { seq, fc_time_us } => {
                    if let Err(e) = self.camera.request(seq, fc_time_us) {
                        self.camera_faults.push_back(e);
                    }
                }
            }
        }
    }

    fn poll_camera(&mut self) {
        for _ in 0..CAMERA_POLLS_PER_TURN {
            match self.camera.poll() {
                Ok(None) => break,
                Ok(Some(frame)) => self.feed(Input::Frame(frame)),
                Err(e) => {
                    let disconnected = matches!(e, CameraError::Disconnected(_));
                    self.feed(Input::CameraFault(&e));
                    if disconnected {
                        break;
                    }
                }
            }
        }
    }

    /// One loop turn; `true` once the mission is over.
    fn turn(&mut self, stop: &AtomicBool) -> bool {
        if stop.load(Ordering::SeqCst) && !self.signalled {
            self.signalled = true;
            self.feed(Input::Shutdown);
        }
        for r in self.link.recv(LINK_WAIT) {
            self.feed(Input::Mavlink(&r));
        }
        self.poll_camera();
        self.feed(Input::Tick);
        if self.mission.outcome().is_some() {
            return true;
        }
        self.log_status();
        false
    }

    fn log_status(&mut self) {
        if self.status_clock.now() < self.next_status {
            return;
        }
        self.next_status += STATUS_EVERY;
        let m = self.link.malformed();
        let r = self.mission.report();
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

fn start(cfg: Config) -> anyhow::Result<Program> {
    let m = &cfg.mavlink;
    let link = Link::open(m.endpoint, m.system_id, m.component_id)
        .with_context(|| format!("opening {}", m.endpoint_text))?;
    log::info!(
        "MAVLink {} (local {}), system {} component {}",
        m.endpoint_text,
        link.local_addr().map_or("?".into(), |a| a.to_string()),
        m.system_id,
        m.component_id
    );
    let camera = open_camera(&cfg)?;
    let p = &cfg.planner;
    let planner = PlannerWithFallback::build(p.name, cfg.mission.seed, p.model.as_deref());
    log::info!("planner: {}", planner.flying());
    Ok(Program {
        link,
        camera,
        mission: Mission::new(cfg, SystemClock::new(), planner),
        camera_faults: VecDeque::new(),
        signalled: false,
        status_clock: SystemClock::new(),
        next_status: STATUS_EVERY,
    })
}

fn run(cli: &Cli) -> anyhow::Result<Report> {
    let cfg = load_config(cli)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let mut program = start(cfg)?;
    while !program.turn(&stop) {}
    let mut report = program.mission.report();
    report.malformed_mavlink = program.link.malformed();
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
            println!("{}{json}", hestia_firmware::report::RESULT_PREFIX);
            ExitCode::from(2)
        }
    }
}
