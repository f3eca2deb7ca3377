//! The views a mission has captured, and the repeated-view rule.
//!
//! A learned policy is deterministic: a view that adds nothing leaves its observation
//! almost unchanged, so it would plan the same view again. The history lets the policy
//! see how close each candidate is to an earlier capture (a contract feature) and lets
//! the onboard guard refuse repeats. [`Progress`] is the other half: what each capture
//! added to the grid, and when a scan has stalled.

use core::f32::consts::PI;

use crate::camera::CameraPose;
use crate::grid::VoxelGrid;
use crate::scene::Vec3;

/// Most captures remembered (a mission's budget is at most this).
pub const MAX_VIEWS: usize = 64;
/// Two views closer than this (m) ...
pub const REPEAT_DISTANCE_M: f32 = 0.5;
/// ... and turned less than this (rad, 10 degrees) are the same view.
pub const REPEAT_ANGLE_RAD: f32 = 10.0 * PI / 180.0;

/// Captures in a row whose new observations together decide whether a scan has stalled.
pub const STALLED_VIEWS: usize = 2;
/// Voxels a capture must newly observe on average (0.75 % of the 20^3 grid) over the last
/// [`STALLED_VIEWS`] for the scan not to have stalled: the views of the stuck missions
/// this rule was written from added 0 to 80, those of missions going well 150 and more.
/// An average, not a per-view floor: a policy stuck in a pocket of known-free space was
/// seen alternating (72, 0, 112, 0, ...), which a floor of 40 on each view never caught.
pub const STALL_MIN_OBSERVED: usize = 60;

/// What the grid held after a capture: two counts that only grow when a view adds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Seen {
    faces: usize,
    observed: usize,
}

impl Seen {
    fn of<const G: usize>(grid: &VoxelGrid<G>) -> Self {
        Self {
            faces: grid.faces_seen(),
            observed: grid.count(|s| s != crate::grid::VoxelState::Unknown),
        }
    }
}

/// What the grid held after each of the last captures, recorded once per view.
#[derive(Debug, Clone, Copy, Default)]
pub struct Progress {
    /// Oldest first; the last `len` entries are recorded.
    seen: [Seen; STALLED_VIEWS + 1],
    len: usize,
    views: usize,
}

impl Progress {
    /// Records the grid after the capture that made `views_taken` views, once per view:
    /// `false` when this view was recorded already (a planning call repeated for it).
    pub fn record<const G: usize>(&mut self, views_taken: usize, grid: &VoxelGrid<G>) -> bool {
        if views_taken <= self.views {
            return false;
        }
        self.views = views_taken;
        self.seen.rotate_left(1);
        self.seen[STALLED_VIEWS] = Seen::of(grid);
        self.len = (self.len + 1).min(STALLED_VIEWS + 1);
        true
    }

    /// Whether the last capture added neither a seen face nor an observed voxel.
    pub fn last_added_nothing(&self) -> bool {
        self.len >= 2 && self.seen[STALLED_VIEWS - 1] == self.seen[STALLED_VIEWS]
    }

    /// Whether the scan has stalled: the last [`STALLED_VIEWS`] captures together newly
    /// observed fewer than [`STALL_MIN_OBSERVED`] voxels each on average. A learned
    /// planner can settle into views that look again at what is seen (from a small pocket
    /// of reachable known-free space, say); this notices it from the grid alone.
    pub fn stalled(&self) -> bool {
        let [first, .., last] = self.seen;
        self.len > STALLED_VIEWS
            && last.observed.saturating_sub(first.observed) < STALLED_VIEWS * STALL_MIN_OBSERVED
    }

    /// Views recorded (the last `views_taken` given to [`Self::record`]).
    pub fn views(&self) -> usize {
        self.views
    }
}

/// The capture poses of one mission, oldest first.
#[derive(Debug, Clone, Default)]
pub struct ViewHistory {
    poses: heapless::Vec<CameraPose, MAX_VIEWS>,
    progress: Progress,
}

impl ViewHistory {
    /// Forgets everything (a new mission).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Records the capture that made `views_taken` views, at `pose`, once per view: a
    /// planning call repeated for the same view records nothing.
    pub fn record<const G: usize>(
        &mut self,
        pose: &CameraPose,
        views_taken: usize,
        grid: &VoxelGrid<G>,
    ) {
        if !self.progress.record(views_taken, grid) {
            return;
        }
        if self.poses.is_full() {
            self.poses.remove(0);
        }
        // Not full after the removal: cannot fail.
        let _ = self.poses.push(*pose);
    }

    /// Captures remembered.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether nothing was captured yet.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Whether the last capture added neither a seen face nor an observed voxel.
    pub fn last_added_nothing(&self) -> bool {
        self.progress.last_added_nothing()
    }

    /// The last capture's pose.
    pub fn last(&self) -> Option<&CameraPose> {
        self.poses.last()
    }

    /// Distance to the nearest earlier capture position and the angle between the two
    /// view directions (infinite distance and 0 without captures).
    pub fn nearest(&self, position: &Vec3, forward: &Vec3) -> (f32, f32) {
        let mut best = (f32::INFINITY, 0.0);
        for p in &self.poses {
            let d = (p.position - position).norm();
            if d < best.0 {
                best = (d, angle(&p.forward(), forward));
            }
        }
        best
    }

    /// Whether a view at `position` looking along `forward` repeats an earlier capture:
    /// within [`REPEAT_DISTANCE_M`] and [`REPEAT_ANGLE_RAD`] of one.
    pub fn is_repeat(&self, position: &Vec3, forward: &Vec3) -> bool {
        repeats(&self.poses, position, forward)
    }
}

/// Whether a view at `position` looking along `forward` is one of the captures
/// `earlier` again ([`same_view`]).
pub fn repeats(earlier: &[CameraPose], position: &Vec3, forward: &Vec3) -> bool {
    earlier.iter().any(|p| same_view(p, position, forward))
}

/// Whether a view at `position` looking along `forward` is the capture `earlier` again:
/// within [`REPEAT_DISTANCE_M`] and [`REPEAT_ANGLE_RAD`] of it. The one rule for the
/// onboard guard and the benchmark's `repeat_views`.
pub fn same_view(earlier: &CameraPose, position: &Vec3, forward: &Vec3) -> bool {
    (earlier.position - position).norm() <= REPEAT_DISTANCE_M
        && angle(&earlier.forward(), forward) <= REPEAT_ANGLE_RAD
}

fn angle(a: &Vec3, b: &Vec3) -> f32 {
    let c = a.dot(b) / (a.norm() * b.norm()).max(f32::EPSILON);
    libm::acosf(c.clamp(-1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::SceneBox;

    fn pose(x: f32, yaw_deg: f32) -> CameraPose {
        CameraPose::new(Vec3::new(x, 0.0, 3.0), yaw_deg.to_radians(), 0.0).unwrap()
    }

    #[test]
    fn repeats_need_both_position_and_direction() {
        let g = VoxelGrid::<4>::new(SceneBox::default());
        let mut h = ViewHistory::default();
        h.record(&pose(0.0, 0.0), 1, &g);
        let f = |yaw: f32| pose(0.0, yaw).forward();
        assert!(h.is_repeat(&Vec3::new(0.4, 0.0, 3.0), &f(9.0)));
        assert!(!h.is_repeat(&Vec3::new(0.6, 0.0, 3.0), &f(0.0)), "too far");
        assert!(!h.is_repeat(&Vec3::new(0.0, 0.0, 3.0), &f(11.0)), "turned");
        let (d, a) = h.nearest(&Vec3::new(3.0, 4.0, 3.0), &f(90.0));
        assert!((d - 5.0).abs() < 1e-5 && (a - PI / 2.0).abs() < 1e-4);
    }

    #[test]
    fn records_once_per_view_and_notices_a_view_that_added_nothing() {
        let mut g = VoxelGrid::<4>::new(SceneBox::default());
        let mut h = ViewHistory::default();
        h.record(&pose(0.0, 0.0), 1, &g);
        h.record(&pose(1.0, 0.0), 1, &g);
        assert_eq!(h.len(), 1, "same view planned twice");
        assert!(
            !h.last_added_nothing(),
            "one view cannot have added nothing"
        );
        h.record(&pose(2.0, 0.0), 2, &g);
        assert!(h.last_added_nothing());
        g.set([1, 1, 1], crate::grid::LOGODDS_HIT, 1);
        h.record(&pose(3.0, 0.0), 3, &g);
        assert!(!h.last_added_nothing());
        for v in 4..=MAX_VIEWS + 10 {
            h.record(&pose(v as f32, 0.0), v, &g);
        }
        assert_eq!(h.len(), MAX_VIEWS);
        h.clear();
        assert!(h.is_empty());
    }

    /// Newly observes `n` more voxels of `g`.
    fn observe(g: &mut VoxelGrid<20>, n: usize) {
        let known = g.count(|s| s != crate::grid::VoxelState::Unknown);
        for i in known..known + n {
            g.set(
                [i % 20, (i / 20) % 20, i / 400],
                -crate::grid::LOGODDS_HIT,
                0,
            );
        }
    }

    #[test]
    fn a_scan_stalls_when_the_last_views_observe_little() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let mut p = Progress::default();
        assert!(p.record(1, &g));
        assert!(!p.record(1, &g), "once per view");
        observe(&mut g, STALL_MIN_OBSERVED - 1);
        p.record(2, &g);
        assert!(!p.stalled(), "one view of little is not a stall");
        observe(&mut g, STALL_MIN_OBSERVED - 1);
        p.record(3, &g);
        assert!(p.stalled());
        observe(&mut g, 2 * STALL_MIN_OBSERVED);
        p.record(4, &g);
        assert!(!p.stalled(), "a view that observes enough ends it");
        p.record(5, &g);
        assert!(
            !p.stalled(),
            "on average, the last two still observed enough"
        );
        assert!(p.last_added_nothing());
        p.record(6, &g);
        assert!(p.stalled());
    }

    /// The pattern of the stuck PX4 missions (issue 28's CI failure): a view that observes
    /// something, then one that observes nothing, over and over. No single view is below
    /// a floor twice in a row, but the scan is going nowhere.
    #[test]
    fn a_scan_that_alternates_a_little_and_nothing_has_stalled() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let mut p = Progress::default();
        p.record(1, &g);
        observe(&mut g, 200);
        p.record(2, &g);
        observe(&mut g, 80);
        p.record(3, &g);
        assert!(!p.stalled(), "200 then 80 is progress");
        p.record(4, &g);
        assert!(p.stalled(), "80 then nothing is a stall");
    }
}
