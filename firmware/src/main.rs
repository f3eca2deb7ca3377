//! `hestia-firmware --config FILE [--start] [--planner NAME] [--model FILE] [--state-dir DIR]`
//! `hestia-firmware --check-config FILE`
//!
//! A long-lived service: idle until a ground station's `MAV_CMD_MISSION_START` (or at
//! once with `--start`, exiting after that mission). Logs go to stderr; each mission's
//! end prints `HESTIA_RESULT {json}` on stdout (see `report::Report`). Exit code: 0 for a
//! clean stop (with `--start`: the mission completed and the vehicle landed), 1 when the
//! `--start` mission failed or was interrupted, 2 when the service could not start (bad
//! configuration, socket).

use std::collections::VecDeque;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
use hestia_firmware::camera_source::{
    CameraError, DepthCamera, NoCamera, Recorder, RecordingCamera, ReplayCamera, SitlCamera,
};
use hestia_firmware::clock::{Clock, SystemClock};
use hestia_firmware::config::{CameraSource, Config, ConfigError, ConfigFile};
use hestia_firmware::fallback::PlannerWithFallback;
use hestia_firmware::ftp::FtpEndpoint;
use hestia_firmware::mission::{Input, Output};
use hestia_firmware::models::check;
use hestia_firmware::models::worker::ModelWorker;
use hestia_firmware::planners::PlannerName;
use hestia_firmware::recorder::{Record, Recorder as FlightRecorder};
use hestia_firmware::report::Report;
use hestia_firmware::service::{Service, StartPolicy};
use hestia_mavlink::ftp::{FtpLimits, FtpServer};
use hestia_mavlink::link::{Link, Links};
use hestia_mavlink::signing::persist::{TimestampFile, TimestampSaver};
use hestia_mavlink::signing::wall_now;

/// Camera reads per loop turn, so a flood of corrupt camera bytes cannot starve the link.
const CAMERA_POLLS_PER_TURN: usize = 64;
/// How long one turn waits for MAVLink input.
const LINK_WAIT: Duration = Duration::from_millis(5);
/// Handling one input longer than this is logged: the setpoint stream (20 Hz) waits on it.
const STALL_WARNING: Duration = Duration::from_millis(50);
/// Interval of the status log line.
const STATUS_EVERY: Duration = Duration::from_secs(10);

/// Hestia's onboard program: a companion service that flies next-best-view missions over
/// MAVLink when a ground station starts one.
#[derive(Debug, Parser)]
#[command(name = "hestia-firmware", version)]
struct Cli {
    /// The configuration file (TOML; see firmware/config/sitl.toml).
    #[arg(long, required_unless_present_any = ["check_config", "check_model"])]
    config: Option<PathBuf>,
    /// Start a mission at once (scripted runs) and exit after it; without it the service
    /// waits idle for a ground station's MAV_CMD_MISSION_START.
    #[arg(long)]
    start: bool,
    /// Planner: frontier, orbit, random or policy (overrides planner.name).
    #[arg(long)]
    planner: Option<PlannerName>,
    /// ONNX model for the policy planner (overrides planner.model; an activated model
    /// in the store still comes first).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The model store's directory (overrides service.state_directory).
    #[arg(long)]
    state_dir: Option<PathBuf>,
    /// Check a configuration file and exit: 0 when it is valid, else 1 and the key.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["config", "start"])]
    check_config: Option<PathBuf>,
    /// Internal: check a model in this (child) process and print the verdict.
    #[arg(long, value_name = "FILE", hide = true)]
    check_model: Option<PathBuf>,
    /// Internal: the model check's address-space cap, MiB.
    #[arg(long, hide = true, default_value_t = 2048)]
    check_memory_mb: u64,
    /// Internal: the model check's latency budget, milliseconds.
    #[arg(long, hide = true, default_value_t = 500.0)]
    check_latency_ms: f64,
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
fn load_config(cli: &Cli, path: &Path) -> anyhow::Result<Config> {
    let mut file = ConfigFile::read(path)?;
    if let Some(name) = cli.planner {
        file.planner.name = name;
    }
    if let Some(model) = &cli.model {
        file.planner.model = Some(model.clone());
    }
    if let Some(dir) = &cli.state_dir {
        file.service.state_directory = dir.clone();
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

/// The service with its link, camera and model store: each loop turn takes the inputs
/// in, hands them to the service and carries out what it returns.
struct Program {
    links: Links,
    camera: Box<dyn DepthCamera>,
    service: Service<SystemClock>,
    models: ModelWorker,
    /// MAVLink FTP into the store's uploads directory (`None`: the store is unavailable).
    ftp: Option<FtpEndpoint>,
    /// The flight recorder (`None`: `recorder.enabled = false`), and what goes in each
    /// file's metadata.
    recorder: Option<FlightRecorder>,
    metadata: Vec<(String, String)>,
    recording: bool,
    /// Capture requests the camera refused: they come back as inputs, in the loop, not
    /// from inside carrying out.
    camera_faults: VecDeque<CameraError>,
    /// The reports of finished missions (each printed as it ends).
    reports: Vec<Report>,
    signalled: bool,
    status_clock: SystemClock,
    next_status: Duration,
    /// The longest one input held the loop since the last mission report.
    longest_stall: Duration,
    /// Keeps the signing timestamp across restarts (`None`: unkeyed).
    stamps: Option<TimestampSaver>,
}

impl Program {
    fn feed(&mut self, input: Input<'_>) {
        let started = self.status_clock.now();
        let kind = input.kind();
        let outputs = self.service.handle(input);
        self.carry_out(outputs);
        let held = self.status_clock.now().saturating_sub(started);
        if held > self.longest_stall {
            self.longest_stall = held;
        }
        if held > STALL_WARNING {
            log::warn!(
                "the loop was held {:.0} ms by {kind}",
                held.as_secs_f64() * 1e3
            );
        }
        while let Some(e) = self.camera_faults.pop_front() {
            let outputs = self.service.handle(Input::CameraFault(&e));
            self.carry_out(outputs);
        }
        self.record_mission_edges();
        for mut report in self.service.take_finished() {
            report.malformed_mavlink = self.links.malformed();
            report.signing_refused = self.links.refused();
            report.camera_buffer_peak = self.camera.buffer_peak() as u64;
            report.longest_stall_ms = self.longest_stall.as_secs_f64() * 1e3;
            self.longest_stall = Duration::ZERO;
            if let Some(r) = &self.recorder {
                report.recorder_dropped = r.dropped();
                r.record(Record::MissionEnd {
                    report: serde_json::to_string(&report).unwrap_or_default(),
                });
            }
            print_result(&report);
            self.reports.push(report);
        }
    }

    /// Opens a recording when a mission starts; taps the link while one flies.
    fn record_mission_edges(&mut self) {
        let Some(rec) = &self.recorder else { return };
        let flying = self.service.flying();
        if flying && !self.recording {
            let mut metadata = self.metadata.clone();
            if let Some(m) = self.service.active_model() {
                metadata.push(("model_sha256".into(), m.sha256.clone()));
                metadata.push(("model_name".into(), m.name.clone()));
            }
            let model = self.service.model_path().map(Path::to_path_buf);
            rec.record(Record::MissionStart { metadata, model });
        }
        if flying != self.recording {
            self.links.fc.set_tap(flying);
            self.recording = flying;
        }
        for (inbound, bytes) in self.links.fc.take_tapped() {
            rec.record(Record::Mavlink { inbound, bytes });
        }
    }

    fn carry_out(&mut self, outputs: Vec<Output>) {
        for o in outputs {
            match o {
                Output::Send(m) => {
                    self.links.send(&m);
                }
                Output::Reply(to, m) => {
                    self.links.reply(to, &m);
                }
                Output::Announce(m) => self.links.announce(&m),
                Output::Capture { seq, fc_time_us } => {
                    if let Err(e) = self.camera.request(seq, fc_time_us) {
                        self.camera_faults.push_back(e);
                    }
                }
                Output::Model(action) => self.models.start(action),
                Output::Record(r) => {
                    if let Some(rec) = &self.recorder {
                        rec.record(r);
                    }
                }
            }
        }
    }

    fn poll_camera(&mut self) {
        for _ in 0..CAMERA_POLLS_PER_TURN {
            match self.camera.poll() {
                Ok(None) => break,
                Ok(Some(frame)) => self.feed(Input::DepthFrame(frame)),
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

    /// One loop turn; `true` once the service is over.
    fn turn(&mut self, stop: &AtomicBool) -> bool {
        if stop.load(Ordering::SeqCst) && !self.signalled {
            self.signalled = true;
            self.feed(Input::Shutdown);
        }
        let now = self.status_clock.now();
        for r in self.links.recv(LINK_WAIT) {
            let served = self
                .ftp
                .as_mut()
                .and_then(|f| f.on_message(&r, self.service.flying(), now));
            match served {
                Some(answers) => answers.iter().for_each(|m| {
                    self.links.reply(r.reply_to(), m);
                }),
                None => self.feed(Input::Mavlink(&r)),
            }
        }
        if let Some(f) = &mut self.ftp {
            f.tick(now);
        }
        if let (Some(s), Some(t)) = (&mut self.stamps, self.links.signing_timestamp()) {
            s.tick(now, t);
        }
        if let Some(done) = self.models.poll() {
            self.feed(Input::Model(&done));
        }
        self.poll_camera();
        self.feed(Input::Tick);
        if self.service.ended().is_some() {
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
        let m = self.links.malformed();
        let refused = self.links.refused();
        let ignored = self.service.telemetry_ignored();
        let (views, setpoints, camera) = self.service.mission_report().map_or((0, 0, 0), |r| {
            (r.views_taken, r.setpoints_sent, r.malformed_camera)
        });
        log::info!(
            "status: {}, {views} views, {setpoints} setpoints, malformed MAVLink {} (bad CRC {}, truncated {}, junk bytes {}), signing refused {} (unsigned {}, MAVLink 1 {}, bad signature {}, replayed {}, future {}), telemetry ignored: from the ground link {}, from other senders {}, camera faults {camera}",
            if self.service.flying() {
                "flying"
            } else {
                "idle"
            },
            m.total(),
            m.bad_crc,
            m.truncated,
            m.junk_bytes,
            refused.total(),
            refused.unsigned,
            refused.mavlink1,
            refused.bad_signature,
            refused.replayed,
            refused.future,
            ignored.from_ground,
            ignored.foreign,
        );
    }
}

/// What every recording's metadata says: the config as written, the contract, the
/// planner and its configured model's SHA-256 (an activated model adds its own).
fn recording_metadata(cfg: &Config, config_text: String) -> Vec<(String, String)> {
    let mut m = vec![
        ("config".to_string(), config_text),
        (
            "contract_version".to_string(),
            hestia_core::observation::CONTRACT_VERSION.to_string(),
        ),
        ("planner".to_string(), cfg.planner.name.to_string()),
        (
            "firmware_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
        (
            "firmware_arch".to_string(),
            std::env::consts::ARCH.to_string(),
        ),
    ];
    if let Some(path) = &cfg.planner.model
        && let Ok(sha) = hestia_firmware::models::store::sha256_of(path)
    {
        m.push(("configured_model".to_string(), path.display().to_string()));
        m.push(("configured_model_sha256".to_string(), sha));
    }
    m
}

fn start(cfg: Config, policy: StartPolicy, config_text: String) -> anyhow::Result<Program> {
    log::info!(
        "hestia-firmware {} on {} ({} CPUs)",
        env!("CARGO_PKG_VERSION"),
        std::env::consts::ARCH,
        std::thread::available_parallelism().map_or(0, usize::from)
    );
    let m = &cfg.mavlink;
    let open = |endpoint, text: &str| {
        Link::open(endpoint, m.system_id, m.component_id).with_context(|| format!("opening {text}"))
    };
    let fc = open(m.endpoint, &m.endpoint_text)?;
    let mut links = match &m.ground {
        Some((endpoint, text)) => Links::separate(fc, open(*endpoint, text)?),
        None => Links::shared(fc),
    };
    let mut stamps = None;
    if let Some((key, link_id)) = &m.signing {
        // The wall clock is read here, at the edge; the floor logic takes it as input.
        let file = TimestampFile::in_dir(&cfg.service.state_directory);
        let persisted = file.load_logged(wall_now());
        links.fc.sign_resuming(key.clone(), *link_id, persisted);
        if let Some(g) = &mut links.ground {
            g.sign_resuming(key.clone(), *link_id, persisted);
        }
        stamps = Some(TimestampSaver::new(file));
        log::info!("MAVLink signing on (link id {link_id}): unsigned commands and FTP refused");
    }
    let local = |l: &Link| l.local_addr().map_or("?".into(), |a| a.to_string());
    log::info!(
        "MAVLink to the flight controller {} (local {}), system {} component {}",
        m.endpoint_text,
        local(&links.fc),
        m.system_id,
        m.component_id
    );
    match (&links.ground, &m.ground) {
        (Some(g), Some((_, text))) => log::info!(
            "ground link {text} (local {}): commands and FTP; never telemetry",
            local(g)
        ),
        _ if m.signing.is_some() => log::warn!(
            "one link for the flight controller and the ground (no mavlink.ground_endpoint): every frame must be signed, the autopilot's telemetry too"
        ),
        _ => log::warn!(
            "one link for the flight controller and the ground (no mavlink.ground_endpoint), unsigned: a ground station's frames claiming the autopilot's ids cannot be told from the autopilot's"
        ),
    }
    let camera = open_camera(&cfg)?;
    let models = ModelWorker::open(&cfg);
    let ftp = models.uploads().and_then(|root| {
        let limits = FtpLimits {
            max_file_bytes: cfg.service.max_upload_bytes,
            max_sessions: cfg.service.max_ftp_sessions,
        };
        FtpServer::new(root, limits)
            .map(|s| s.with_max_total_bytes(cfg.service.max_upload_total_bytes))
            .map_err(|e| log::error!("MAVLink FTP unavailable: {e}"))
            .ok()
            .map(|s| FtpEndpoint::new(s, (m.system_id, m.component_id)))
    });
    let active = models.active();
    if let Some(a) = &active {
        log::info!(
            "active model {} sha256 {} (contract v{})",
            a.name,
            a.sha256,
            a.contract_version
        );
    }
    let recorder = cfg.recorder.clone().map(FlightRecorder::start);
    let metadata = recording_metadata(&cfg, config_text);
    let planners = Box::new(|cfg: &Config, model: Option<&Path>| {
        let p = &cfg.planner;
        // On the vehicle the primary is built (a model loaded and optimised) and plans on
        // its own thread: the loop never waits on it.
        let planner = PlannerWithFallback::build_on_worker(p.name, cfg.mission.seed, model);
        log::info!("planner: {}", planner.flying());
        planner
    });
    if policy == StartPolicy::OnCommand {
        log::info!(
            "idle: waiting for MAV_CMD_MISSION_START to component {}",
            m.component_id
        );
    }
    Ok(Program {
        links,
        camera,
        service: Service::new(cfg, SystemClock::new(), policy, active, planners),
        models,
        ftp,
        recorder,
        metadata,
        recording: false,
        camera_faults: VecDeque::new(),
        reports: Vec::new(),
        signalled: false,
        status_clock: SystemClock::new(),
        next_status: STATUS_EVERY,
        longest_stall: Duration::ZERO,
        stamps,
    })
}

/// Runs the service; `Ok(ok)` once it is over (the last mission's outcome with `--start`,
/// `true` for a clean stop while idle).
fn run(cli: &Cli, config: &Path) -> anyhow::Result<bool> {
    let cfg = load_config(cli, config)?;
    // Before any thread starts: they inherit it.
    hestia_firmware::priority::raise_loop();
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let policy = if cli.start {
        StartPolicy::AtOnce
    } else {
        StartPolicy::OnCommand
    };
    let config_text = std::fs::read_to_string(config).unwrap_or_default();
    let mut program = start(cfg, policy, config_text)?;
    while !program.turn(&stop) {}
    if let (Some(s), Some(t)) = (&mut program.stamps, program.links.signing_timestamp()) {
        match s.finish(t) {
            Ok(()) => log::info!("signing timestamp {t} saved"),
            Err(e) => log::error!("{e}: frames recorded before now may pass after a restart"),
        }
    }
    let (m, r) = (program.links.malformed(), program.links.refused());
    let ignored = program.service.telemetry_ignored();
    log::info!(
        "stopped: malformed MAVLink {}; signing refused: unsigned {}, MAVLink 1 {}, bad signature {}, replayed {}, future {}; telemetry ignored: from the ground link {}, from other senders {}",
        m.total(),
        r.unsigned,
        r.mavlink1,
        r.bad_signature,
        r.replayed,
        r.future,
        ignored.from_ground,
        ignored.foreign
    );
    if let Some(r) = program.reports.last()
        && !r.ok
        && r.reason.is_empty()
    {
        bail!("mission ended without a reason");
    }
    Ok(program.service.ended().unwrap_or(false))
}

/// `--check-config FILE`: exit 0, or 1 with the key that is wrong.
fn check_config(cli: &Cli, path: &Path) -> ExitCode {
    match load_config(cli, path) {
        Ok(_) => {
            println!("{}: ok", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            let key = e
                .downcast_ref::<ConfigError>()
                .and_then(ConfigError::key)
                .unwrap_or("(file)");
            println!("{key}");
            eprintln!("{}: {e:#}", path.display());
            ExitCode::from(1)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(model) = &cli.check_model {
        let budget = Duration::from_secs_f64(cli.check_latency_ms.max(0.0) / 1e3);
        let code = check::run_child(model, cli.check_memory_mb << 20, budget);
        return ExitCode::from(code as u8);
    }
    init_logging(cli.log_json);
    if let Some(path) = &cli.check_config {
        return check_config(&cli, path);
    }
    let Some(config) = &cli.config else {
        // clap requires --config unless a check was asked for.
        unreachable!("clap enforces --config");
    };
    match run(&cli, config) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            log::error!("{e:#}");
            let json = serde_json::json!({ "ok": false, "reason": format!("{e:#}") });
            println!("{}{json}", hestia_firmware::report::RESULT_PREFIX);
            ExitCode::from(2)
        }
    }
}
