//! Checking a model before it may fly: in a child process (`hestia-firmware
//! --check-model FILE`), so a model that exhausts memory, hangs tract or crashes it takes
//! down only the child. The child caps its own address space, then loads the model
//! (contract version, shapes, a dry run: [`PolicyModel::load`]), runs it on a synthetic
//! observation and times it; the parent kills it past the time limit.

use std::io::Read as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hestia_core::observation::{CANDIDATE_FEATURES, CANDIDATES, GRID_CHANNELS, POSE_LEN};
use serde::{Deserialize, Serialize};

use crate::config::CheckLimits;
use crate::planners::G;
use crate::policy::PolicyModel;

/// What starts the child's verdict line on stdout.
pub const CHECK_PREFIX: &str = "HESTIA_CHECK ";

/// Inferences timed on the synthetic observation (the slowest counts).
const TIMED_RUNS: usize = 3;

/// A model that passed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Checked {
    /// Its observation contract version.
    pub contract_version: u32,
    /// The slowest of the timed inferences, milliseconds.
    pub latency_ms: f64,
}

/// The child's verdict line.
#[derive(Debug, Serialize, Deserialize)]
struct Verdict {
    ok: Option<Checked>,
    reason: String,
}

/// Runs the check in a child process of `exe` (this program) and waits for it.
pub fn in_child(exe: &Path, model: &Path, limits: CheckLimits) -> Result<Checked, String> {
    let mut child = Command::new(exe)
        .arg("--check-model")
        .arg(model)
        .arg("--check-memory-mb")
        .arg((limits.memory_bytes / (1 << 20)).max(1).to_string())
        .arg("--check-latency-ms")
        .arg(format!("{:.3}", limits.latency_budget.as_secs_f64() * 1e3))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start the model check: {e}"))?;
    let started = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if started.elapsed() > limits.timeout => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!(
                    "model check took over {:.0} s: killed",
                    limits.timeout.as_secs_f64()
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => return Err(format!("waiting for the model check: {e}")),
        }
    };
    let mut stdout = String::new();
    if let Some(mut s) = child.stdout.take() {
        let _ = s.read_to_string(&mut stdout);
    }
    let verdict = stdout
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix(CHECK_PREFIX))
        .and_then(|j| serde_json::from_str::<Verdict>(j).ok());
    match verdict {
        Some(Verdict { ok: Some(c), .. }) if status.success() => Ok(c),
        Some(Verdict { reason, .. }) if !reason.is_empty() => Err(reason),
        _ => Err(format!(
            "model check failed ({status}), no verdict: out of memory?"
        )),
    }
}

/// The child's side: caps memory, checks, prints the verdict line; the exit code.
pub fn run_child(model: &Path, memory_bytes: u64, latency_budget: Duration) -> i32 {
    let result = cap_memory(memory_bytes).and_then(|()| check_here(model, latency_budget));
    let verdict = match result {
        Ok(c) => Verdict {
            ok: Some(c),
            reason: String::new(),
        },
        Err(reason) => Verdict { ok: None, reason },
    };
    let ok = verdict.ok.is_some();
    println!(
        "{CHECK_PREFIX}{}",
        serde_json::to_string(&verdict).unwrap_or_else(|_| "{}".into())
    );
    if ok { 0 } else { 1 }
}

fn cap_memory(bytes: u64) -> Result<(), String> {
    use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
    // Only ever lower: a limit set from outside (ulimit, systemd) stays if it is tighter.
    let max = getrlimit(Resource::As)
        .maximum
        .map_or(bytes, |m| m.min(bytes));
    let limit = Rlimit {
        current: Some(max),
        maximum: Some(max),
    };
    setrlimit(Resource::As, limit).map_err(|e| format!("cannot cap the check's memory: {e}"))
}

/// Loads and times `model` in this process.
pub fn check_here(model: &Path, latency_budget: Duration) -> Result<Checked, String> {
    let m = PolicyModel::load(model, G).map_err(|e| e.to_string())?;
    let (grid, image, pose, candidates) = synthetic_observation(m.info().image_size);
    let mut slowest = Duration::ZERO;
    for _ in 0..TIMED_RUNS {
        let t = Instant::now();
        m.run(&grid, &image, &pose, &candidates)
            .map_err(|e| format!("dry run: {e}"))?;
        slowest = slowest.max(t.elapsed());
    }
    if slowest > latency_budget {
        return Err(format!(
            "inference {:.0} ms, over the {:.0} ms budget",
            slowest.as_secs_f64() * 1e3,
            latency_budget.as_secs_f64() * 1e3
        ));
    }
    Ok(Checked {
        contract_version: m.info().contract_version,
        latency_ms: slowest.as_secs_f64() * 1e3,
    })
}

/// A deterministic, non-trivial observation in the contract's ranges ([0, 1]): the
/// dry run at load time uses zeros, which can hide a NaN that only real values raise.
fn synthetic_observation(image: usize) -> (Vec<f32>, Vec<f32>, [f32; POSE_LEN], Vec<f32>) {
    let mut state = 0x2545_f491_u32;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        (state >> 8) as f32 / (1u32 << 24) as f32
    };
    let grid = (0..GRID_CHANNELS * G * G * G).map(|_| next()).collect();
    let img = (0..image * image).map(|_| next()).collect();
    let mut pose = [0.0; POSE_LEN];
    pose.iter_mut().for_each(|p| *p = next());
    let cands = (0..CANDIDATES * CANDIDATE_FEATURES)
        .map(|_| next())
        .collect();
    (grid, img, pose, cands)
}
