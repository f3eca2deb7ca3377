//! `hestia replay FILE.mcap`: re-runs a recorded mission through the firmware's fusion and
//! planner and checks every grid and plan is bit-identical to the flight's (exit 1 at the
//! first divergence, named); `--planner NAME [--model FILE]` instead shows what another
//! planner would have chosen at each view of the same flight; `--png DIR` draws each view
//! and the coverage per view.

pub mod engine;
pub mod png;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_firmware::config::{Config, ConfigFile};
use hestia_firmware::fallback::PlannerWithFallback;
use hestia_firmware::models::store::sha256_of;
use hestia_firmware::planners::PlannerName;
use hestia_firmware::recorder::Recording;

use engine::{Mode, Replay, describe, separation};

/// Flags of `hestia replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The recording (`<state>/recordings/mission-*.mcap`, or `hestia sitl --record`'s).
    pub file: PathBuf,
    /// Plan each view with this planner instead and show its choice beside the flown one
    /// (a counterfactual: nothing is checked).
    #[arg(long)]
    pub planner: Option<PlannerName>,
    /// The ONNX model: for `--planner policy`, or in place of a recording without its
    /// model attached.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Write one picture per view and a coverage plot into this folder.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

/// The model to replan with: `--model`, else the recording's attachment (written to a
/// file in `dir`, its SHA-256 checked against the metadata).
fn model_file(a: &ReplayArgs, rec: &Recording, dir: &Path) -> Result<Option<PathBuf>> {
    if let Some(m) = &a.model {
        return Ok(Some(m.clone()));
    }
    let Some(bytes) = &rec.model else {
        return Ok(None);
    };
    let path = dir.join("model.onnx");
    std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    let sha = sha256_of(&path)?;
    let recorded = rec
        .meta("model_sha256")
        .or_else(|| rec.meta("configured_model_sha256"));
    if let Some(want) = recorded
        && want != sha
    {
        bail!("the attached model's SHA-256 is {sha}, the metadata says {want}");
    }
    Ok(Some(path))
}

/// The flight's configuration, with `planner` and `model` in place of the recorded ones.
pub fn recorded_config(
    rec: &Recording,
    planner: PlannerName,
    model: Option<&Path>,
) -> Result<Config> {
    let text = rec
        .meta("config")
        .context("the recording's metadata holds no config")?;
    let mut file = ConfigFile::parse(text).context("the recorded config")?;
    file.planner.name = planner;
    file.planner.model = model.map(Path::to_path_buf);
    // Replanning reads no key: signing only concerns the link.
    file.mavlink.signing_key_file = None;
    Config::try_from(file).context("the recorded config")
}

/// The planner the flight flew, by the metadata.
fn recorded_planner(rec: &Recording) -> Result<PlannerName> {
    let name = rec
        .meta("planner")
        .context("the recording's metadata names no planner")?;
    name.parse()
        .with_context(|| format!("the recording's planner {name:?}"))
}

/// Runs `hestia replay`; `Ok(false)` when a check diverged.
pub fn run(a: &ReplayArgs) -> Result<bool> {
    let bytes = std::fs::read(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let rec = Recording::parse(&bytes).with_context(|| a.file.display().to_string())?;
    let tmp = tempfile::tempdir()?;
    let flown = recorded_planner(&rec)?;
    let (name, mode) = match a.planner {
        Some(p) => (p, Mode::Counterfactual),
        None => (flown, Mode::Check),
    };
    let model = if name == PlannerName::Policy {
        let m = model_file(a, &rec, tmp.path())?;
        if m.is_none() {
            bail!("--planner policy needs --model FILE: the recording has no model attached");
        }
        m
    } else {
        None
    };
    let cfg = recorded_config(&rec, name, model.as_deref())?;
    let planner = PlannerWithFallback::build(name, cfg.mission.seed, model.as_deref());
    let captures = rec.captures().count();
    println!(
        "replay: {}: {} views, {} planning rounds, flown by {flown}{}",
        a.file.display(),
        captures,
        rec.plans().count(),
        rec.meta("model_sha256")
            .or_else(|| rec.meta("configured_model_sha256"))
            .map_or(String::new(), |s| format!(
                " (model sha256 {}, {})",
                &s[..s.len().min(16)],
                if rec.model.is_some() {
                    "attached"
                } else {
                    "not attached"
                }
            ))
    );
    if let Some(why) = &rec.truncated {
        println!(
            "replay: the recording is cut off after view {captures} ({why}); replaying the {} whole steps it holds",
            rec.steps.len()
        );
    }
    let result = engine::replay(&rec, &cfg, planner, mode);
    match mode {
        Mode::Check => print_check(&result),
        Mode::Counterfactual => print_counterfactual(&result, name),
    }
    if let Some(dir) = &a.png {
        png::write(&result, &cfg, &a.file, dir)?;
        println!(
            "replay: {} pictures in {}",
            result.views.len() + 1,
            dir.display()
        );
    }
    Ok(result.divergence.is_none())
}

fn print_check(r: &Replay) {
    for v in &r.views {
        println!("view {}: grid identical", v.view);
        if let Some(p) = &v.flown {
            println!("plan for view {}: identical: {}", v.view + 1, describe(p));
        }
    }
    match &r.divergence {
        None => println!(
            "replay: bit-identical: {} grids and {} plans",
            r.views.len(),
            r.rounds
        ),
        Some(d) => println!("replay: DIVERGED: {d}"),
    }
}

fn print_counterfactual(r: &Replay, name: PlannerName) {
    println!(
        "{:>4}  {:<44}  {:<44}  {:>7}  {:>6}",
        "view", "flown", name, "moved", "turned"
    );
    let at = |p: &Option<hestia_firmware::recorder::PlanRecord>| match p {
        Some(p) => match &p.chosen {
            Some(c) => format!(
                "({:.2}, {:.2}, {:.2}) -> ({:.2}, {:.2}, {:.2})",
                c.position[0],
                c.position[1],
                c.position[2],
                c.look_at[0],
                c.look_at[1],
                c.look_at[2]
            ),
            None => "no viewpoint".into(),
        },
        None => "-".into(),
    };
    for v in r
        .views
        .iter()
        .filter(|v| v.flown.is_some() || v.replayed.is_some())
    {
        let (moved, turned) = match (&v.flown, &v.replayed) {
            (Some(f), Some(o)) => match (&f.chosen, &o.chosen) {
                (Some(a), Some(b)) => {
                    let (d, t) = separation(&a.viewpoint(), &b.viewpoint());
                    (format!("{d:.2} m"), format!("{t:.1}°"))
                }
                _ => ("-".into(), "-".into()),
            },
            _ => ("-".into(), "-".into()),
        };
        println!(
            "{:>4}  {:<44}  {:<44}  {:>7}  {:>6}",
            v.view + 1,
            at(&v.flown),
            at(&v.replayed),
            moved,
            turned
        );
    }
    println!(
        "replay: {} rounds planned by {name} on the recorded flight",
        r.rounds
    );
}
