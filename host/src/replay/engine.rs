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
use hestia_firmware::fallback::PlannerWithFallback;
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

/// A clock for replanning: still, except that it makes the first plan timed on it look
/// over any budget when the recorded primary overran its own (so the fallback flies in
/// the replay as it did in flight), and never again.
#[derive(Debug)]
pub struct ReplayClock {
    overran: bool,
    calls: Cell<u32>,
}

/// Far past any planner time budget.
const OVERRUN: Duration = Duration::from_secs(3600);

impl ReplayClock {
    /// The clock for replanning `recorded`.
    pub fn for_round(recorded: &PlanRecord) -> Self {
        Self {
            overran: recorded
                .fell_back
                .as_deref()
                .is_some_and(|why| why.starts_with(hestia_firmware::fallback::OVER_BUDGET)),
            calls: Cell::new(0),
        }
    }
}

impl Clock for ReplayClock {
    fn now(&self) -> Duration {
        let n = self.calls.get();
        self.calls.set(n.saturating_add(1));
        // Calls 0 and 1 time the primary's plan.
        if self.overran && n >= 1 {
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
    if let Err(e) = scan.fuse(cfg, &c.capture.pose.pose(), &c.frame) {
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
    let PlanRound { from, result } = scan.plan(cfg, Some(p.from.pose()), &clock);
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
