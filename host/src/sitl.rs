//! `hestia sitl`: a software-in-the-loop mission with real processes on loopback.
//!
//! Starts `hestia-vehicle` (mock flight controller + SITL camera) on free ports, writes
//! the onboard program's TOML config into a temporary folder, starts `hestia-firmware`
//! against it, follows the vehicle's JSON event lines to show progress, and scores the
//! run from the vehicle's final report (ground-truth coverage, landing, safe-box audit).
//! The binaries are looked up next to this executable (`HESTIA_VEHICLE` /
//! `HESTIA_FIRMWARE` override them).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_sim::dataset::SceneArgs;
use hestia_sim::vehicle::sitl::{firmware_toml, vehicle_flags};
use serde_json::Value;

/// Flags of `hestia sitl`.
#[derive(Debug, Clone, Args)]
pub struct SitlArgs {
    /// The scene (passed on to the vehicle).
    #[command(flatten)]
    pub scene: SceneArgs,
    /// ardupilot or px4.
    #[arg(long, default_value = "ardupilot")]
    pub autopilot: String,
    /// Planner the onboard program flies (frontier, orbit, random, policy, ...); default
    /// `policy` when a model is given or models/hestia-default.onnx exists, else `frontier`.
    #[arg(long)]
    pub planner: Option<String>,
    /// ONNX model for `--planner policy` (default: models/hestia-default.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// View budget.
    #[arg(long, default_value_t = 12)]
    pub views: usize,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 4.0)]
    pub speedup: f64,
    /// Give up after this many real seconds.
    #[arg(long, default_value_t = 600.0)]
    pub timeout: f64,
    /// Keep the config, logs and reports in this folder (default: a temporary one).
    #[arg(long)]
    pub keep: Option<PathBuf>,
    /// Extra flag for `hestia-vehicle` (repeatable), e.g. `--vehicle-arg=--corrupt-every=3`.
    #[arg(long, allow_hyphen_values = true)]
    pub vehicle_arg: Vec<String>,
    /// Extra line for the firmware's TOML config, appended after `[planner]` keys are
    /// written (repeatable), e.g. `--firmware-toml='[timeouts]' --firmware-toml='fly_s = 30'`.
    #[arg(long, allow_hyphen_values = true)]
    pub firmware_toml: Vec<String>,
    /// Fail unless the final face coverage reaches this.
    #[arg(long, default_value_t = 0.0)]
    pub min_coverage: f32,
}

/// A binary next to the running one.
pub fn sibling(name: &str, env: &str) -> Result<PathBuf> {
    if let Some(p) = std::env::var_os(env) {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe().context("locating this executable")?;
    let dir = exe.parent().context("executable has no folder")?;
    for d in [dir, dir.parent().unwrap_or(dir)] {
        let p = d.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "{name} not found next to {} (build it, or set {env})",
        exe.display()
    )
}

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// Runs a SITL mission; `Ok(false)` when the mission failed.
pub fn run(a: &SitlArgs) -> Result<bool> {
    let vehicle_bin = sibling("hestia-vehicle", "HESTIA_VEHICLE")?;
    let firmware_bin = sibling("hestia-firmware", "HESTIA_FIRMWARE")?;
    // The shipped model flies by default; the firmware itself falls back to `frontier`
    // (logged) if the model it is given is refused.
    let model = a
        .model
        .clone()
        .or_else(crate::planners::default_model)
        .map(|m| std::path::absolute(&m).unwrap_or(m));
    let planner = match (&a.planner, &model) {
        (Some(p), _) => p.clone(),
        (None, Some(_)) => "policy".to_string(),
        (None, None) => "frontier".to_string(),
    };
    let model = model.filter(|_| planner == "policy");
    if planner == "policy" && model.is_none() {
        bail!(
            "--planner policy needs --model FILE ({} was not found)",
            crate::planners::DEFAULT_MODEL
        );
    }
    let tmp;
    let dir: &Path = match &a.keep {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            d
        }
        None => {
            tmp = tempfile::tempdir()?;
            tmp.path()
        }
    };
    let report_path = dir.join("vehicle-report.json");
    let mut vcmd = Command::new(&vehicle_bin);
    vcmd.args([
        "--mavlink=127.0.0.1:0",
        "--camera=127.0.0.1:0",
        "--stdin-lifeline",
    ])
    .arg(format!("--autopilot={}", a.autopilot))
    .arg(format!("--speedup={}", a.speedup))
    .arg("--report")
    .arg(&report_path)
    .args(vehicle_flags());
    vcmd.args(a.scene.to_flags());
    vcmd.args(&a.vehicle_arg);
    let vlog = std::fs::File::create(dir.join("vehicle.log"))?;
    let mut vehicle = Kill(
        vcmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(vlog)
            .spawn()
            .with_context(|| format!("starting {}", vehicle_bin.display()))?,
    );
    let lifeline: Option<ChildStdin> = vehicle.0.stdin.take();
    let (tx, rx) = mpsc::channel::<Value>();
    let out = vehicle.0.stdout.take().context("vehicle stdout")?;
    let events_log = dir.join("vehicle-events.jsonl");
    std::thread::spawn(move || {
        let mut log = std::fs::File::create(events_log).ok();
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(f) = log.as_mut() {
                let _ = writeln!(f, "{line}");
            }
            if let Ok(v) = serde_json::from_str::<Value>(&line)
                && tx.send(v).is_err()
            {
                break;
            }
        }
    });
    let ready = rx
        .recv_timeout(Duration::from_secs(60))
        .context("the vehicle did not start (see vehicle.log)")?;
    let (Some(mav), Some(cam)) = (ready["mavlink"].as_str(), ready["camera"].as_str()) else {
        bail!("unexpected first vehicle event: {ready}");
    };
    let config = dir.join("firmware.toml");
    std::fs::write(
        &config,
        firmware_toml(
            mav,
            cam,
            &planner,
            model.as_deref(),
            a.views,
            &a.firmware_toml,
        ),
    )?;
    let flog = std::fs::File::create(dir.join("firmware.log"))?;
    let mut firmware = Kill(
        Command::new(&firmware_bin)
            .arg("--config")
            .arg(&config)
            .stdout(flog.try_clone()?)
            .stderr(flog)
            .spawn()
            .with_context(|| format!("starting {}", firmware_bin.display()))?,
    );
    println!(
        "sitl: {} ({}), planner {}, {} views, speedup {}; logs in {}",
        ready["scene"],
        a.autopilot,
        planner,
        a.views,
        a.speedup,
        dir.display()
    );

    let start = Instant::now();
    let status = loop {
        while let Ok(e) = rx.try_recv() {
            match e["event"].as_str() {
                Some("capture") => println!(
                    "view {} of {}: face coverage {:.1}%, voxel coverage {:.1}%",
                    e["view"],
                    a.views,
                    e["face_coverage"].as_f64().unwrap_or(0.0) * 100.0,
                    e["voxel_coverage"].as_f64().unwrap_or(0.0) * 100.0
                ),
                Some("status") => println!("vehicle: {}", e["text"].as_str().unwrap_or("")),
                _ => {}
            }
        }
        if let Some(s) = firmware.0.try_wait()? {
            break Some(s);
        }
        if start.elapsed().as_secs_f64() > a.timeout {
            println!("sitl: timed out after {:.0} s", a.timeout);
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // Let the vehicle settle (landing disarm) before it reports.
    std::thread::sleep(Duration::from_millis(300));
    drop(lifeline);
    let t0 = Instant::now();
    while vehicle.0.try_wait()?.is_none() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(&report_path)
            .with_context(|| format!("no vehicle report at {}", report_path.display()))?,
    )?;
    let wall = start.elapsed().as_secs_f64();
    let face = report["face_coverage"].as_f64().unwrap_or(0.0);
    println!("--- sitl metrics ---");
    println!("views captured     {}", report["views_captured"]);
    println!("face coverage      {:.1}%", face * 100.0);
    println!(
        "voxel coverage     {:.1}%",
        report["voxel_coverage"].as_f64().unwrap_or(0.0) * 100.0
    );
    println!("landed             {}", report["landed"]);
    println!(
        "setpoints          {} ({} outside the safe box)",
        report["setpoints"], report["setpoint_violations"]
    );
    println!("fence breaches     {}", report["fence_breaches"]);
    println!(
        "corrupt frames     {}",
        report["camera"]["frames_corrupted"]
    );
    println!(
        "distance flown     {:.1} m",
        report["distance_m"].as_f64().unwrap_or(0.0)
    );
    println!(
        "simulated time     {:.1} s, wall time {:.1} s",
        report["sim_time_s"].as_f64().unwrap_or(0.0),
        wall
    );
    let flog = std::fs::read_to_string(dir.join("firmware.log")).unwrap_or_default();
    let fw: Option<Value> = flog
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("HESTIA_RESULT "))
        .and_then(|j| serde_json::from_str(j).ok());
    if let Some(fw) = &fw {
        println!(
            "firmware           {} ({}), fallbacks {}, corrupt camera input {}, onboard coverage {:.1}%",
            if fw["ok"] == Value::Bool(true) {
                "ok"
            } else {
                "failed"
            },
            fw["reason"].as_str().unwrap_or(""),
            fw["fallbacks"],
            fw["malformed_camera"],
            fw["coverage_estimate"].as_f64().unwrap_or(0.0) * 100.0
        );
    }
    let mut failures = Vec::new();
    match status {
        Some(s) if s.success() => {}
        Some(s) => failures.push(format!(
            "hestia-firmware exited with {s} (see firmware.log)"
        )),
        None => failures.push("timed out".into()),
    }
    if report["landed"] != Value::Bool(true) {
        failures.push("the vehicle did not land".into());
    }
    if report["setpoint_violations"].as_u64() != Some(0) {
        failures.push("setpoints outside the safe box".into());
    }
    if (face as f32) < a.min_coverage {
        failures.push(format!(
            "face coverage {:.3} below {}",
            face, a.min_coverage
        ));
    }
    for f in &failures {
        println!("FAILED: {f}");
    }
    if failures.is_empty() {
        println!("mission completed");
    }
    drop(firmware);
    Ok(failures.is_empty())
}
