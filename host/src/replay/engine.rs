//! Re-running a recorded mission: every recorded frame fused again at its recorded pose,
//! every planning round planned again, through the firmware's own [`Scan`].
//!
//! In a check, each fused grid and each plan must equal the recorded one bit for bit; the
//! first that does not is the divergence. In a counterfactual, another planner plans each
//! round on the same flight, and its choice is set beside the flown one.

use std::cell::Cell;
use std::fmt;
use std::time::Duration;

use hestia_core::planner::Viewpoint;
use hestia_firmware::clock::Clock;
use hestia_firmware::config::Config;
use hestia_firmware::fallback::{PRIMARY_BUSY, PlannerWithFallback};
use hestia_firmware::recorder::schema::{first_grid_difference, grid_cells};
use hestia_firmware::recorder::{ExactPose, PlanRecord, RecordedCapture, Recording, Step};
use hestia_firmware::scan::{PlanRound, Scan};

/// The first place a replay parted from the recording.
#[derive(Debug, Clone, PartialEq)]
pub enum Divergence {
    /// Fusion refused a frame the vehicle fused.
    Refused {
        /// The view.
        view: usize,
        /// Fusion's reason.
        why: String,
    },
    /// The grid after fusing this view differs.
    Grid {
        /// The view.
        view: usize,
        /// The first voxel that differs, `[x, y, z]`.
        voxel: [usize; 3],
    },
    /// A planning round gave another result.
    Plan {
        /// Views fused when it was planned.
        view: usize,
        /// The recorded round, in words.
        recorded: String,
        /// The replayed round, in words.
        replayed: String,
    },
    /// A recorded step does not follow from the one before (a view number skips).
    Sequence {
        /// What was expected and found.
        what: String,
    },
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Refused { view, why } => {
                write!(f, "view {view}: fusion refused the recorded frame: {why}")
            }
            Self::Grid { view, voxel } => write!(
                f,
                "view {view}: the fused grid differs from the recording, first at voxel {voxel:?} (the frame or its pose was altered, or fusion changed)"
            ),
            Self::Plan {
                view,
                recorded,
                replayed,
            } => write!(
                f,
                "plan for view {}: recorded {recorded}, replayed {replayed}",
                view + 1
            ),
            Self::Sequence { what } => write!(f, "recording out of sequence: {what}"),
        }
    }
}

/// A clock for replanning: still, except that it makes a planner timed on it look over
/// any budget when the recorded one overran its own (the primary, the fallback after it,
/// or both), so the fallback flies, or the round fails, in the replay as it did in flight.
#[derive(Debug)]
pub struct ReplayClock {
    /// Per planner timed in the round, in order: whether it overran.
    overran: [bool; 2],
    calls: Cell<u32>,
}

/// Far past any planner time budget.
const OVERRUN: Duration = Duration::from_secs(3600);

/// How a round went in flight, as its record tells.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Flown {
    primary_overran: bool,
    primary_sat_out: bool,
    fallback_overran: bool,
    fallback_sat_out: bool,
}

impl Flown {
    fn of(r: &PlanRecord) -> Self {
        use hestia_firmware::fallback::OVER_BUDGET;
        // A round that failed says why in `error` ("primary's reason; frontier: its
        // reason"); one the fallback flew, in `fell_back`.
        let why = r.fell_back.as_deref().or(r.error.as_deref()).unwrap_or("");
        let frontier = r
            .error
            .as_deref()
            .and_then(|e| e.split_once("; frontier: "))
            .map_or("", |(_, f)| f);
        Self {
            primary_overran: why.starts_with(OVER_BUDGET),
            primary_sat_out: why.starts_with(PRIMARY_BUSY),
            fallback_overran: frontier.starts_with(OVER_BUDGET),
            fallback_sat_out: frontier.starts_with(PRIMARY_BUSY),
        }
    }
}

impl ReplayClock {
    /// The clock for replanning `recorded`.
    pub fn for_round(recorded: &PlanRecord) -> Self {
        let f = Flown::of(recorded);
        let overran = if f.primary_sat_out {
            [f.fallback_overran, false]
        } else {
            [f.primary_overran, f.fallback_overran]
        };
        Self {
            overran,
            calls: Cell::new(0),
        }
    }
}

impl Clock for ReplayClock {
    fn now(&self) -> Duration {
        let n = self.calls.get();
        self.calls.set(n.saturating_add(1));
        // Each planner is timed by two calls, before and after its plan.
        let planner = (n / 2) as usize;
        if n % 2 == 1 && self.overran.get(planner).copied().unwrap_or(false) {
            OVERRUN
        } else {
            Duration::ZERO
        }
    }
}

/// A round in words (the viewpoint's floats exactly, as their bits' shortest decimal).
pub fn describe(r: &PlanRecord) -> String {
    match (&r.chosen, &r.error) {
        (Some(c), _) => format!(
            "{} at ({}, {}, {}) looking at ({}, {}, {}){}{}",
            r.planner,
            c.position[0],
            c.position[1],
            c.position[2],
            c.look_at[0],
            c.look_at[1],
            c.look_at[2],
            if r.guarded { ", guarded" } else { "" },
            r.fell_back
                .as_deref()
                .map_or(String::new(), |w| format!(", fell back ({w})"))
        ),
        (None, Some(e)) => format!("{}: no viewpoint ({e})", r.planner),
        (None, None) => format!("{}: nothing", r.planner),
    }
}

/// Whether two rounds agree: bit-identical viewpoints and poses, the same guard, fallback
/// and failure (reasons compared except a time-budget overrun's timing).
fn same_round(a: &PlanRecord, b: &PlanRecord) -> bool {
    let bits = |r: &PlanRecord| r.chosen.map(|c| c.bits);
    fn reason(w: &Option<String>) -> Option<&str> {
        w.as_deref().map(|w| {
            if w.starts_with(hestia_firmware::fallback::OVER_BUDGET) {
                hestia_firmware::fallback::OVER_BUDGET
            } else {
                w
            }
        })
    }
    a.planner == b.planner
        && a.from.bits == b.from.bits
        && bits(a) == bits(b)
        && a.guarded == b.guarded
        && reason(&a.fell_back) == reason(&b.fell_back)
        && a.error.is_some() == b.error.is_some()
}

/// One view of a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayedView {
    /// The capture as recorded.
    pub view: usize,
    /// Where it was taken.
    pub pose: ExactPose,
    /// The onboard coverage estimate after it.
    pub coverage_estimate: f32,
    /// Faces seen after it.
    pub faces_seen: usize,
    /// The recorded plan that followed (`None`: the last view, or cut off).
    pub flown: Option<PlanRecord>,
    /// The replayed (or the other planner's) plan of the same round.
    pub replayed: Option<PlanRecord>,
    /// The grid's cells after it.
    pub grid: Vec<u8>,
}

/// What a replay found.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    /// Per view, in order.
    pub views: Vec<ReplayedView>,
    /// Planning rounds compared (or planned, in a counterfactual).
    pub rounds: usize,
    /// The first divergence (a check stops there).
    pub divergence: Option<Divergence>,
}

/// How a replay treats each round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Every grid and plan must equal the recorded one; stops at the first that does not.
    Check,
    /// Another planner plans each round; nothing is compared.
    Counterfactual,
}

/// Replays `rec` with `planner` (built from the recorded configuration `cfg`).
pub fn replay(rec: &Recording, cfg: &Config, planner: PlannerWithFallback, mode: Mode) -> Replay {
    let mut scan = Scan::new(cfg, planner);
    let mut out = Replay::default();
    for step in &rec.steps {
        let diverged = match step {
            Step::Capture(c) => fuse(&mut scan, cfg, c, mode, &mut out),
            Step::Plan(p) => plan(&mut scan, cfg, p, mode, &mut out),
        };
        if let Some(d) = diverged {
            out.divergence = Some(d);
            break;
        }
    }
    out
}

fn fuse(
    scan: &mut Scan,
    cfg: &Config,
    c: &RecordedCapture,
    mode: Mode,
    out: &mut Replay,
) -> Option<Divergence> {
    let view = c.capture.view;
    if view != scan.views() + 1 {
        return Some(Divergence::Sequence {
            what: format!("capture of view {view} after {} views", scan.views()),
        });
    }
    if let Err(e) = scan.fuse(cfg, &c.capture.posed(), &c.frame) {
        return Some(Divergence::Refused {
            view,
            why: e.to_string(),
        });
    }
    let grid = grid_cells(scan.grid());
    if mode == Mode::Check
        && let Some(voxel) = first_grid_difference(&grid, &c.grid)
    {
        return Some(Divergence::Grid { view, voxel });
    }
    out.views.push(ReplayedView {
        view,
        pose: c.capture.pose,
        coverage_estimate: scan.coverage_estimate(),
        faces_seen: scan.grid().faces_seen(),
        flown: None,
        replayed: None,
        grid,
    });
    None
}

fn plan(
    scan: &mut Scan,
    cfg: &Config,
    p: &PlanRecord,
    mode: Mode,
    out: &mut Replay,
) -> Option<Divergence> {
    if p.view != scan.views() {
        return Some(Divergence::Sequence {
            what: format!(
                "a plan after view {} with {} views fused",
                p.view,
                scan.views()
            ),
        });
    }
    let clock = ReplayClock::for_round(p);
    // A planner that sat a round out in flight (still busy with an abandoned plan on its
    // thread) sits it out here too: its state must not move.
    let flown = Flown::of(p);
    let from = Some(p.from.pose());
    let PlanRound { from, result } = match (flown.primary_sat_out, flown.fallback_sat_out) {
        (_, true) => PlanRound {
            from,
            result: Err(p.error.clone().unwrap_or_default()),
        },
        (true, false) => scan.plan_without_primary(cfg, from, &clock, PRIMARY_BUSY),
        (false, false) => scan.plan(cfg, from, &clock),
    };
    let from = from.unwrap_or_else(|| p.from.pose());
    let replayed = PlanRecord::new(p.view, scan.planner(), &from, &result, 0.0);
    out.rounds += 1;
    let diverged = (mode == Mode::Check && !same_round(p, &replayed)).then(|| Divergence::Plan {
        view: p.view,
        recorded: describe(p),
        replayed: describe(&replayed),
    });
    // A round that failed is planned again after a hold: the view keeps its last round.
    if let Some(v) = out.views.last_mut() {
        v.flown = Some(p.clone());
        v.replayed = Some(replayed);
    }
    diverged
}

/// Distance between two viewpoints' positions (m) and between their viewing directions
/// (degrees).
pub fn separation(a: &Viewpoint, b: &Viewpoint) -> (f32, f32) {
    let dir = |v: &Viewpoint| (v.look_at - v.position).try_normalize(1e-6);
    let angle = match (dir(a), dir(b)) {
        (Some(x), Some(y)) => x.dot(&y).clamp(-1.0, 1.0).acos().to_degrees(),
        _ => f32::NAN,
    };
    ((a.position - b.position).norm(), angle)
}

#[cfg(test)]
mod tests {
    use hestia_core::{CameraPose, Vec3};
    use hestia_firmware::camera_source::DepthFrame;
    use hestia_firmware::fallback::OVER_BUDGET;
    use hestia_firmware::planners::PlannerName;
    use hestia_firmware::recorder::CaptureRecord;

    use super::*;

    fn config() -> Config {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../firmware/config/sitl.toml");
        Config::load(std::path::Path::new(path)).unwrap()
    }

    /// A flat wall 8 m ahead of a camera at the scene's edge.
    fn capture(cfg: &Config, view: usize) -> RecordedCapture {
        let k = cfg.camera.intrinsics;
        let pose =
            CameraPose::look_at(Vec3::new(-9.0, 0.5 * view as f32, 4.0), Vec3::zeros()).unwrap();
        let frame = DepthFrame {
            seq: view as u32,
            timestamp_us: 0,
            clock: hestia_firmware::camera_source::StampClock::Vehicle,
            width: k.width,
            height: k.height,
            depth: vec![8.0; k.pixels()],
            gray: vec![128; k.pixels()],
        };
        RecordedCapture {
            capture: CaptureRecord {
                view,
                seq: view as u32,
                timestamp_us: 0,
                pose: ExactPose::of(&pose),
                rotation_bits: None,
            },
            frame,
            grid: Vec::new(),
        }
    }

    /// What the vehicle would have recorded: the frames through a `Scan`, the round after
    /// view `overrun_at` over its time budget, the one after view `busy_at` sat out by
    /// the primary.
    fn flown(
        cfg: &Config,
        name: PlannerName,
        overrun_at: Option<usize>,
        busy_at: Option<usize>,
    ) -> Recording {
        let mut scan = Scan::new(cfg, build(name));
        let mut rec = Recording::default();
        for view in 1..=3 {
            let mut c = capture(cfg, view);
            scan.fuse(cfg, &c.capture.posed(), &c.frame).unwrap();
            c.grid = grid_cells(scan.grid());
            rec.steps.push(Step::Capture(Box::new(c)));
            // A planner that overran in flight: the budget checked against a slow clock.
            let slow = ReplayClock {
                overran: [overrun_at == Some(view), false],
                calls: Cell::new(0),
            };
            let PlanRound { from, result } = if busy_at == Some(view) {
                // The primary still away with the overrun plan: it sat this one out.
                scan.plan_without_primary(cfg, None, &slow, PRIMARY_BUSY)
            } else {
                scan.plan(cfg, None, &slow)
            };
            let r = PlanRecord::new(view, scan.planner(), &from.unwrap(), &result, 0.0);
            rec.steps.push(Step::Plan(r));
        }
        rec
    }

    /// The flights here and their replays both seed 3.
    fn build(name: PlannerName) -> PlannerWithFallback {
        PlannerWithFallback::build(name, 3, None)
    }

    #[test]
    fn a_faithful_recording_replays_bit_identically() {
        let cfg = config();
        let rec = flown(&cfg, PlannerName::Random, None, None);
        let r = replay(&rec, &cfg, build(PlannerName::Random), Mode::Check);
        assert_eq!(r.divergence, None);
        assert_eq!((r.views.len(), r.rounds), (3, 3));
    }

    #[test]
    fn an_overrun_in_flight_falls_back_in_the_replay_too() {
        let cfg = config();
        let rec = flown(&cfg, PlannerName::Random, Some(2), None);
        let fell_back: Vec<_> = rec.plans().map(|p| p.fell_back.clone()).collect();
        assert!(
            fell_back[0].is_none() && fell_back[2].is_none(),
            "{fell_back:?}"
        );
        assert!(
            fell_back[1]
                .as_deref()
                .is_some_and(|w| w.starts_with(OVER_BUDGET)),
            "{fell_back:?}"
        );
        let r = replay(&rec, &cfg, build(PlannerName::Random), Mode::Check);
        assert_eq!(r.divergence, None);
    }

    #[test]
    fn another_planner_or_an_altered_pose_diverges_and_is_named() {
        let cfg = config();
        let rec = flown(&cfg, PlannerName::Random, None, None);
        let r = replay(&rec, &cfg, build(PlannerName::Frontier), Mode::Check);
        assert!(
            matches!(r.divergence, Some(Divergence::Plan { view: 1, .. })),
            "{:?}",
            r.divergence
        );
        let mut moved = rec.clone();
        if let Step::Capture(c) = &mut moved.steps[2] {
            c.capture.pose.bits[0] = (c.capture.pose.position[0] + 0.5).to_bits();
        }
        let r = replay(&moved, &cfg, build(PlannerName::Random), Mode::Check);
        assert!(
            matches!(r.divergence, Some(Divergence::Grid { view: 2, .. })),
            "{:?}",
            r.divergence
        );
        // A counterfactual compares nothing and plans every round.
        let r = replay(
            &rec,
            &cfg,
            build(PlannerName::Frontier),
            Mode::Counterfactual,
        );
        assert_eq!((r.divergence, r.rounds), (None, 3));
    }

    #[test]
    fn a_round_the_primary_sat_out_in_flight_is_sat_out_in_the_replay() {
        let cfg = config();
        let rec = flown(&cfg, PlannerName::Random, Some(1), Some(2));
        let fell_back: Vec<_> = rec.plans().map(|p| p.fell_back.clone()).collect();
        assert_eq!(fell_back[1].as_deref(), Some(PRIMARY_BUSY), "{fell_back:?}");
        let r = replay(&rec, &cfg, build(PlannerName::Random), Mode::Check);
        assert_eq!(r.divergence, None);
        // Had the primary planned it, its random stream would have moved: view 3 differs.
        let mut planned = rec.clone();
        for s in &mut planned.steps {
            if let Step::Plan(p) = s
                && p.view == 2
            {
                p.fell_back = None;
            }
        }
        let r = replay(&planned, &cfg, build(PlannerName::Random), Mode::Check);
        assert!(
            matches!(r.divergence, Some(Divergence::Plan { view: 2, .. })),
            "{:?}",
            r.divergence
        );
    }
}
