//! The planner interface and the planners that fly on the vehicle.
//!
//! A planner looks at the planning state (grid, current pose, limits, views so far)
//! and returns the next viewpoint: a position and a look-at point, hence yaw and pitch.
//! Planners here need no ground truth and no heap, so the onboard program can run them
//! (`frontier` is its fallback when no learned policy is loaded or the policy fails).
//! Planners that need ground truth (`oracle`) live in the simulator; the learned policy
//! lives with the onboard program (it needs tract).

pub mod approach;
pub mod candidates;
pub mod frontier;
pub mod history;
pub mod look_around;
pub mod orbit;
pub mod random;

use core::fmt::Write as _;

use thiserror::Error;

use crate::camera::{CameraPose, Intrinsics, PoseError};
use crate::grid::{VoxelGrid, VoxelState};
use crate::limits::FlightLimits;
use crate::route::Reach;
use crate::scene::{Vec3, voxels};

// The planners' input image lives with the camera; re-exported where planners use it.
pub use crate::camera::ImageView;
pub use approach::{ApproachScratch, approach};
pub use candidates::{CandidateSampler, CandidateSet, Choice};
pub use frontier::{Candidates, Frontier, FrontierConfig};
pub use history::{Progress, STALL_MIN_OBSERVED, STALLED_VIEWS, ViewHistory, repeats, same_view};
pub use look_around::{LOOK_AROUNDS_IN_ROW, MIN_ROOM_VOXELS, boxed_in, look_around};
pub use orbit::Orbit;
pub use random::RandomViews;

/// Everything a planner may look at.
#[derive(Debug, Clone, Copy)]
pub struct PlanContext<'a, const G: usize> {
    /// The fused grid so far.
    pub grid: &'a VoxelGrid<G>,
    /// Current camera pose.
    pub pose: CameraPose,
    /// Safe box, maximum flyable height H and floor margin for the next view.
    pub limits: FlightLimits,
    /// The depth camera (for planners that simulate what a view would see).
    pub intrinsics: Intrinsics,
    /// Views taken so far (1 after the first capture).
    pub views_taken: usize,
    /// Total views the mission will take.
    pub budget: usize,
    /// The last grayscale image, when the platform has one (the learned policy reads it).
    pub image: Option<ImageView<'a>>,
    /// Where the vehicle can fly from `pose` through known-free space, and how far:
    /// a viewpoint it cannot reach is never chosen ([`check_viewpoint`]).
    pub reach: &'a Reach<G>,
}

/// The next place to capture from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewpoint {
    /// Camera position (world, metres); flyable under the context's limits.
    pub position: Vec3,
    /// Point the camera looks at.
    pub look_at: Vec3,
}

impl Viewpoint {
    /// The camera pose of this viewpoint (yaw and pitch toward the look-at point).
    pub fn pose(&self) -> Result<CameraPose, PoseError> {
        CameraPose::look_at(self.position, self.look_at)
    }
}

/// A short, allocation-free error message.
pub type Reason = heapless::String<96>;

/// Why a planner gave no viewpoint.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum PlanError {
    /// No observed-free point satisfies the limits (e.g. nothing seen yet).
    #[error("no flyable viewpoint: no observed-free point satisfies the limits")]
    NoFlyableViewpoint,
    /// Flyable viewpoints exist, but no route through known-free space reaches one.
    #[error("no reachable viewpoint: no collision-free route reaches a flyable point")]
    Unreachable,
    /// The planner produced a non-finite value.
    #[error("planner output is not finite")]
    NotFinite,
    /// A planner-specific failure (a model error, say).
    #[error("planner failed: {0}")]
    Failed(Reason),
}

impl PlanError {
    /// A [`PlanError::Failed`] from any displayable error, truncated to fit.
    pub fn failed(e: impl core::fmt::Display) -> Self {
        let mut s = Reason::new();
        // A full buffer truncates the message; that is the intent.
        let _ = write!(Truncating(&mut s), "{e}");
        PlanError::Failed(s)
    }
}

struct Truncating<'a>(&'a mut Reason);

impl core::fmt::Write for Truncating<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for c in s.chars() {
            if self.0.push(c).is_err() {
                break;
            }
        }
        Ok(())
    }
}

/// A next-best-view planner.
pub trait Planner<const G: usize> {
    /// Short name (`orbit`, `frontier`, ...), as the command line spells it.
    fn name(&self) -> &'static str;

    /// The next viewpoint for this state.
    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError>;

    /// Starts a new mission; `seed` makes stochastic planners repeatable.
    fn reset(&mut self, seed: u64) {
        let _ = seed;
    }

    /// Views a fallback planned instead of this planner, since construction (0 for a
    /// planner without one). Read it before and after `plan` to attribute a view.
    fn fallbacks(&self) -> usize {
        0
    }

    /// Views on which a repeated-view guard refused this planner's first choice, since
    /// construction (0 for a planner without one). Read like [`Planner::fallbacks`].
    fn guarded(&self) -> usize {
        0
    }

    /// Views a stalled scan handed from this planner to its fallback, since construction
    /// (0 for a planner without the stall rule). Read like [`Planner::fallbacks`].
    fn stalls(&self) -> usize {
        0
    }

    /// The candidate viewpoints the last `plan` scored (empty for a planner that does not
    /// keep them); the flight recorder shows them beside the choice.
    fn considered(&self) -> &[Viewpoint] {
        &[]
    }
}

/// Centroid of the occupied voxels at or above `floor_layers` (the object seen so far,
/// without the ground), or `None` when nothing is occupied there.
pub fn object_centroid<const G: usize>(grid: &VoxelGrid<G>, floor_layers: usize) -> Option<Vec3> {
    let mut sum = Vec3::zeros();
    let mut n = 0u32;
    for v in voxels::<G>() {
        if v[2] >= floor_layers && grid.state(v) == VoxelState::Occupied {
            sum += grid.scene().voxel_centre::<G>(v);
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f32)
}

/// The limits a planning round runs under: `limits`, or, when no flyable point under
/// their H is reachable, the same limits with H raised to the safe box's top. H is the
/// schedule's preference for close views late in a scan, not a safety limit (the safe box
/// is); a vehicle whose pocket of known-free space lies wholly above a lowered H would
/// otherwise have nowhere to go and end the scan. Every caller (simulator, trainer,
/// companion) uses this one rule, so the planners' inputs match everywhere.
pub fn reachable_limits<const G: usize>(
    grid: &VoxelGrid<G>,
    limits: &FlightLimits,
    reach: &Reach<G>,
) -> FlightLimits {
    let fly = crate::snap::FlyableSet::new(grid, limits).reachable(reach);
    if voxels::<G>().any(|v| fly.region(v).is_some()) {
        return *limits;
    }
    FlightLimits {
        max_height: limits.max_height.max(limits.safe_box.max.z),
        ..*limits
    }
}

/// Checks a viewpoint before it leaves a planner: finite, flyable, reachable from the
/// vehicle through known-free space, with a usable pose.
pub fn check_viewpoint<const G: usize>(
    ctx: &PlanContext<'_, G>,
    vp: Viewpoint,
) -> Result<Viewpoint, PlanError> {
    if !(vp
        .position
        .iter()
        .chain(vp.look_at.iter())
        .all(|v| v.is_finite()))
    {
        return Err(PlanError::NotFinite);
    }
    if !crate::snap::point_flyable(ctx.grid, &ctx.limits, &vp.position) {
        return Err(PlanError::NoFlyableViewpoint);
    }
    if !ctx.reach.reaches(&vp.position) {
        return Err(PlanError::Unreachable);
    }
    vp.pose().map_err(|_| PlanError::NotFinite)?;
    Ok(vp)
}
