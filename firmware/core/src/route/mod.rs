//! Collision-free flight between viewpoints: where the vehicle can get to, how far it is,
//! and the straight legs it flies on the way.
//!
//! A voxel is *passable* when it and every voxel within `inflation` voxels of it
//! (Chebyshev distance, the clearance rounded up to whole voxels) are seen clear
//! ([`VoxelGrid::seen_clear`]: free, and in one frame wholly in front of the depth):
//! occupied, uncertain and unknown voxels all block, and so do free voxels only carved by
//! rays passing beside something that fills part of them, so a vehicle whose centre stays
//! in passable voxels keeps at least `inflation` voxel widths from anything not seen clear.
//! Its centre must also lie in the transit box ([`transit_box`]: the safe box above the
//! floor margin). H bounds where views are taken, not the flight between them: H falls
//! during the evaluation's schedule, and a vehicle above the new H must still get down.
//!
//! [`Reach`] is one Dijkstra search from the vehicle over passable voxel centres,
//! 26-connected, without cutting corners: a diagonal move needs every voxel of the block
//! it crosses passable, so the straight move between two centres never leaves passable
//! voxels. It gives every voxel's route length from the vehicle, which the planners use
//! to refuse what cannot be reached and to cost what can; [`Reach::route`] walks the
//! search tree back from a goal and pulls the chain taut into straight legs, each checked
//! on the grid (every voxel the leg crosses passable, [`crate::dda`]).
//!
//! A vehicle that is not in a passable voxel (just after takeoff, with unseen space behind
//! it) leaves by one straight leg through observed-free voxels (its own voxel excepted: it
//! is in it) to a passable voxel at most [`ESCAPE_RADIUS`] voxels away.
//!
//! Fixed storage, no allocation: about `17 * G^3` bytes (136 kB for G = 20). Work is
//! bounded: `G^3` settles of at most 26 neighbours each, then at most `G^3` leg checks of
//! at most `3G + 1` voxel steps to pull a route taut.

use heapless::Vec as HVec;
use thiserror::Error;

use crate::dda::{index_of, traverse, voxel_of};
use crate::grid::{VoxelGrid, VoxelState};
use crate::limits::FlightLimits;
use crate::scene::{SceneBox, Vec3, Voxel, voxels};

mod follow;
pub use follow::{Follower, Route};

/// The body radius of the vehicle the defaults are for (a 450-class quadcopter with its
/// props), metres: the simulator's crash sphere and the firmware's default.
pub const DEFAULT_VEHICLE_RADIUS_M: f32 = 0.35;
/// Room kept beyond the body (tracking error, wind, the grid's own error), metres.
pub const DEFAULT_CLEARANCE_MARGIN_M: f32 = 0.3;

/// Most points a route holds (its start, its turns and its goal).
pub const MAX_ROUTE_POINTS: usize = 48;

/// How far (voxels, Chebyshev) a vehicle outside passable space may look for a way in.
pub const ESCAPE_RADIUS: usize = 3;

const NONE: u32 = u32::MAX;
/// Parent of a voxel entered straight from the start.
const FROM_START: u32 = u32::MAX - 1;
/// Heap slot of a settled voxel (its cost is final).
const SETTLED: u32 = u32::MAX - 2;

/// Why a route was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RouteError {
    /// The goal is not in a passable voxel the vehicle can reach.
    #[error("no collision-free route to the goal through known-free space")]
    Unreachable,
    /// The route needs more turns than a route can hold.
    #[error("the route to the goal has more than {MAX_ROUTE_POINTS} points")]
    TooManyTurns,
}

/// Why a clearance was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ClearanceError {
    /// The clearance is negative, NaN or infinite.
    #[error("the route clearance must be finite and at least 0 m")]
    Invalid,
}

/// Voxels of inflation for `clearance_m` metres on a grid with voxels of `voxel`
/// (the smallest edge counts): never less than 1, the flyable set's own dilation.
pub fn inflation_voxels(clearance_m: f32, voxel: &Vec3) -> Result<usize, ClearanceError> {
    if !(clearance_m.is_finite() && clearance_m >= 0.0) {
        return Err(ClearanceError::Invalid);
    }
    let edge = voxel.x.min(voxel.y).min(voxel.z);
    // A grid smaller than the clearance inflates by the whole grid: nothing is passable.
    Ok((libm::ceilf(clearance_m / edge) as usize).clamp(1, 255))
}

/// Where the vehicle can fly to from one position, and how far each place is.
#[derive(Clone)]
pub struct Reach<const G: usize> {
    scene: SceneBox,
    band: Option<SceneBox>,
    from: Vec3,
    /// The start is not in a passable voxel inside the band: its first leg escapes.
    escape: bool,
    passable: [[[bool; G]; G]; G],
    cost: [[[f32; G]; G]; G],
    parent: [[[u32; G]; G]; G],
    /// The search's binary heap of flat indices, and each index's slot in it.
    heap: [[[u32; G]; G]; G],
    slot: [[[u32; G]; G]; G],
}

impl<const G: usize> core::fmt::Debug for Reach<G> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let reached = self.cost().iter().filter(|c| c.is_finite()).count();
        f.debug_struct("Reach")
            .field("from", &self.from)
            .field("escape", &self.escape)
            .field("reached", &reached)
            .finish_non_exhaustive()
    }
}

/// The 26 neighbour offsets.
const OFFSETS: [[i8; 3]; 26] = {
    let mut out = [[0i8; 3]; 26];
    let mut n = 0;
    let mut x = -1;
    while x <= 1 {
        let mut y = -1;
        while y <= 1 {
            let mut z = -1;
            while z <= 1 {
                if !(x == 0 && y == 0 && z == 0) {
                    out[n] = [x, y, z];
                    n += 1;
                }
                z += 1;
            }
            y += 1;
        }
        x += 1;
    }
    out
};

impl<const G: usize> Reach<G> {
    /// Nothing reachable (call [`Self::compute`]); the storage, placed once.
    pub fn new(scene: SceneBox) -> Self {
        Self {
            scene,
            band: None,
            from: scene.centre(),
            escape: true,
            passable: [[[false; G]; G]; G],
            cost: [[[f32::INFINITY; G]; G]; G],
            parent: [[[NONE; G]; G]; G],
            heap: [[[0; G]; G]; G],
            slot: [[[NONE; G]; G]; G],
        }
    }

    /// `Self::new` then [`Self::compute`].
    pub fn from_grid(
        grid: &VoxelGrid<G>,
        limits: &FlightLimits,
        inflation: usize,
        from: &Vec3,
    ) -> Self {
        let mut r = Self::new(*grid.scene());
        r.compute(grid, limits, inflation, from);
        r
    }

    fn cost(&self) -> &[f32] {
        self.cost.as_flattened().as_flattened()
    }

    /// Where the search started (the vehicle).
    pub fn from(&self) -> Vec3 {
        self.from
    }

    /// Whether the vehicle was outside passable space (its first leg escapes).
    pub fn escaped(&self) -> bool {
        self.escape
    }

    /// Whether the centre of voxel `v` is passable.
    pub fn passable(&self, v: Voxel) -> bool {
        self.passable[v[0]][v[1]][v[2]]
    }

    /// Whether voxel `v` is passable and reachable from the vehicle.
    pub fn reaches_voxel(&self, v: Voxel) -> bool {
        self.cost[v[0]][v[1]][v[2]].is_finite()
    }

    /// Route length (metres, an upper bound of the flown one) from the vehicle to `p`, or
    /// `None` when `p` cannot be reached: outside the band, or in a voxel that is not
    /// passable or not connected to the vehicle.
    pub fn distance(&self, p: &Vec3) -> Option<f32> {
        if !self.band.is_some_and(|b| b.contains(p)) {
            return None;
        }
        let v = self.scene.voxel_of::<G>(p)?;
        let c = self.cost[v[0]][v[1]][v[2]];
        c.is_finite()
            .then(|| c + (p - self.scene.voxel_centre::<G>(v)).norm())
    }

    /// Whether `p` can be reached.
    pub fn reaches(&self, p: &Vec3) -> bool {
        self.distance(p).is_some()
    }

    /// Everything in the band reached in a straight line, whatever is in the way: the
    /// world of the test switch that flies straight transits (`planner.transit =
    /// "straight"`), so that the planners choose as they would with no route at all.
    /// Never for flight: its routes are single legs nothing has checked.
    pub fn compute_straight(&mut self, grid: &VoxelGrid<G>, limits: &FlightLimits, from: &Vec3) {
        self.scene = *grid.scene();
        self.band = transit_box(limits, &self.scene);
        self.from = *from;
        self.escape = false;
        for v in voxels::<G>() {
            let c = self.scene.voxel_centre::<G>(v);
            self.passable[v[0]][v[1]][v[2]] = true;
            self.cost[v[0]][v[1]][v[2]] = (c - from).norm();
            self.parent[v[0]][v[1]][v[2]] = FROM_START;
        }
    }

    /// Searches from `from` over `grid` under `limits`, keeping `inflation` voxels
    /// ([`inflation_voxels`]) between the vehicle's centre and anything not seen free.
    /// Same inputs, same result, bit for bit.
    pub fn compute(
        &mut self,
        grid: &VoxelGrid<G>,
        limits: &FlightLimits,
        inflation: usize,
        from: &Vec3,
    ) {
        self.scene = *grid.scene();
        self.band = transit_box(limits, &self.scene);
        self.from = *from;
        self.mark_passable(grid, inflation.max(1));
        self.cost = [[[f32::INFINITY; G]; G]; G];
        self.parent = [[[NONE; G]; G]; G];
        self.slot = [[[NONE; G]; G]; G];
        let mut heap_len = 0usize;
        let start = self.scene.voxel_of::<G>(from).filter(|_| {
            from.iter().all(|v| v.is_finite()) && self.band.is_some_and(|b| b.contains(from))
        });
        self.escape = !start.is_some_and(|v| self.passable(v));
        if !self.escape {
            let v = start.unwrap_or([0; 3]);
            let d = (self.scene.voxel_centre::<G>(v) - from).norm();
            self.seed(v, d, &mut heap_len);
        } else if let Some(home) = self.scene.voxel_of::<G>(from) {
            // Out by one straight leg through observed-free voxels, to a voxel near by.
            let r = ESCAPE_RADIUS;
            let lo = |c: usize| c.saturating_sub(r);
            let hi = |c: usize| (c + r).min(G - 1);
            for x in lo(home[0])..=hi(home[0]) {
                for y in lo(home[1])..=hi(home[1]) {
                    for z in lo(home[2])..=hi(home[2]) {
                        let v = [x, y, z];
                        if !self.passable(v) {
                            continue;
                        }
                        let c = self.scene.voxel_centre::<G>(v);
                        if leg_free(grid, from, &c, home) {
                            self.seed(v, (c - from).norm(), &mut heap_len);
                        }
                    }
                }
            }
        }
        self.search(&mut heap_len);
    }

    /// Marks the passable voxels: centre in the band, and everything within `k` voxels
    /// (inside the grid) observed free. Two passes of a running count per axis.
    fn mark_passable(&mut self, grid: &VoxelGrid<G>, k: usize) {
        // blocked[x][y][z]: whether a voxel within k along x is not free, then along x, y,
        // then x, y, z (a separable box dilation).
        let mut blocked = [[[false; G]; G]; G];
        for (i, b) in blocked
            .as_flattened_mut()
            .as_flattened_mut()
            .iter_mut()
            .enumerate()
        {
            *b = !grid.seen_clear_at(i);
        }
        dilate_axis::<G>(&mut blocked, k, 0);
        dilate_axis::<G>(&mut blocked, k, 1);
        dilate_axis::<G>(&mut blocked, k, 2);
        let (band, scene) = (self.band, self.scene);
        let blocked = blocked.as_flattened().as_flattened();
        for (i, p) in self
            .passable
            .as_flattened_mut()
            .as_flattened_mut()
            .iter_mut()
            .enumerate()
        {
            let c = scene.voxel_centre::<G>(voxel_of::<G>(i));
            *p = !blocked[i] && band.is_some_and(|b| b.contains(&c));
        }
    }

    fn seed(&mut self, v: Voxel, d: f32, heap_len: &mut usize) {
        let i = index_of::<G>(v);
        if d < self.cost()[i] {
            self.cost.as_flattened_mut().as_flattened_mut()[i] = d;
            self.parent.as_flattened_mut().as_flattened_mut()[i] = FROM_START;
            self.push_or_decrease(i as u32, heap_len);
        }
    }

    fn search(&mut self, heap_len: &mut usize) {
        let size = self.scene.voxel_size::<G>();
        let step: [f32; 26] = core::array::from_fn(|n| {
            let o = OFFSETS[n];
            Vec3::new(
                o[0] as f32 * size.x,
                o[1] as f32 * size.y,
                o[2] as f32 * size.z,
            )
            .norm()
        });
        while *heap_len > 0 {
            let i = self.pop(heap_len) as usize;
            let here = voxel_of::<G>(i);
            let base = self.cost()[i];
            for (n, o) in OFFSETS.iter().enumerate() {
                let Some(next) = offset::<G>(here, *o) else {
                    continue;
                };
                if !self.passable(next) || !self.block_passable(here, *o) {
                    continue;
                }
                let j = index_of::<G>(next);
                let c = base + step[n];
                if c < self.cost()[j] {
                    self.cost.as_flattened_mut().as_flattened_mut()[j] = c;
                    self.parent.as_flattened_mut().as_flattened_mut()[j] = i as u32;
                    self.push_or_decrease(j as u32, heap_len);
                }
            }
        }
    }

    /// For a diagonal move, whether every voxel of the block it crosses is passable (the
    /// move's own two ends are checked by the caller): without it the straight move
    /// between the two centres would cut the corner of a blocked voxel.
    fn block_passable(&self, v: Voxel, o: [i8; 3]) -> bool {
        let moved: u8 = (0..3).filter(|&ax| o[ax] != 0).map(|ax| 1u8 << ax).sum();
        if moved.count_ones() < 2 {
            return true;
        }
        (1u8..7)
            .filter(|&m| m & !moved == 0 && m != moved)
            .all(|m| {
                let mut w = v;
                for ax in 0..3 {
                    if m & (1 << ax) != 0 {
                        // Inside the grid: the move's far end is.
                        w[ax] = (v[ax] as isize + o[ax] as isize) as usize;
                    }
                }
                self.passable(w)
            })
    }

    // The binary heap over `heap[..len]`, keyed by cost, with each index's slot kept for
    // decrease-key.

    fn key(&self, i: u32) -> f32 {
        self.cost()[i as usize]
    }

    fn push_or_decrease(&mut self, i: u32, heap_len: &mut usize) {
        let s = self.slot.as_flattened().as_flattened()[i as usize];
        if s == SETTLED {
            return;
        }
        let at = if s == NONE {
            let at = *heap_len;
            *heap_len += 1;
            self.heap.as_flattened_mut().as_flattened_mut()[at] = i;
            self.slot.as_flattened_mut().as_flattened_mut()[i as usize] = at as u32;
            at
        } else {
            s as usize
        };
        self.sift_up(at);
    }

    fn pop(&mut self, heap_len: &mut usize) -> u32 {
        let top = self.heap.as_flattened().as_flattened()[0];
        *heap_len -= 1;
        let last = self.heap.as_flattened().as_flattened()[*heap_len];
        // Settled: never pushed again (its cost cannot drop below a settled one).
        self.slot.as_flattened_mut().as_flattened_mut()[top as usize] = SETTLED;
        if *heap_len > 0 {
            self.heap.as_flattened_mut().as_flattened_mut()[0] = last;
            self.slot.as_flattened_mut().as_flattened_mut()[last as usize] = 0;
            self.sift_down(0, *heap_len);
        }
        top
    }

    fn swap(&mut self, a: usize, b: usize) {
        let h = self.heap.as_flattened_mut().as_flattened_mut();
        h.swap(a, b);
        let (ia, ib) = (h[a], h[b]);
        let s = self.slot.as_flattened_mut().as_flattened_mut();
        s[ia as usize] = a as u32;
        s[ib as usize] = b as u32;
    }

    fn sift_up(&mut self, mut at: usize) {
        while at > 0 {
            let up = (at - 1) / 2;
            let h = self.heap.as_flattened().as_flattened();
            if self.key(h[at]) < self.key(h[up]) {
                self.swap(at, up);
                at = up;
            } else {
                break;
            }
        }
    }

    fn sift_down(&mut self, mut at: usize, len: usize) {
        loop {
            let (l, r) = (2 * at + 1, 2 * at + 2);
            let h = self.heap.as_flattened().as_flattened();
            let mut best = at;
            if l < len && self.key(h[l]) < self.key(h[best]) {
                best = l;
            }
            if r < len && self.key(h[r]) < self.key(h[best]) {
                best = r;
            }
            if best == at {
                break;
            }
            self.swap(at, best);
            at = best;
        }
    }

    /// Whether the leg `a -> b` (both in the band) crosses only passable voxels.
    pub fn leg_clear(&self, a: &Vec3, b: &Vec3) -> bool {
        let Some(band) = self.band else { return false };
        if !(band.contains(a) && band.contains(b)) {
            return false;
        }
        let pass = self.passable.as_flattened().as_flattened();
        let mut any = false;
        let blocked = traverse::<G>(&self.scene, a, b).find_index(|i| {
            any = true;
            !pass[i]
        });
        any && blocked.is_none()
    }

    /// The route from the vehicle to `goal`: straight legs, each crossing passable voxels
    /// only (but an escape's first leg, which crosses observed-free ones).
    pub fn route(&self, goal: &Vec3) -> Result<Route, RouteError> {
        self.distance(goal).ok_or(RouteError::Unreachable)?;
        let v = self
            .scene
            .voxel_of::<G>(goal)
            .ok_or(RouteError::Unreachable)?;
        // Pull the chain goal -> goal's centre -> parents ... taut, from the goal back:
        // the anchor keeps the farthest point it still sees straight.
        let mut rev: HVec<Vec3, MAX_ROUTE_POINTS> = HVec::new();
        rev.push(*goal).map_err(|_| RouteError::TooManyTurns)?;
        let mut anchor = *goal;
        let mut last_seen = *goal;
        let mut cur = index_of::<G>(v) as u32;
        loop {
            let p = self.scene.voxel_centre::<G>(voxel_of::<G>(cur as usize));
            if !self.leg_clear(&anchor, &p) {
                rev.push(last_seen).map_err(|_| RouteError::TooManyTurns)?;
                anchor = last_seen;
                // Consecutive centres of the search tree always see each other; kept
                // as an error, never a leg flown unchecked.
                if !self.leg_clear(&anchor, &p) {
                    return Err(RouteError::Unreachable);
                }
            }
            last_seen = p;
            let up = self.parent.as_flattened().as_flattened()[cur as usize];
            if up == FROM_START {
                break;
            }
            if up == NONE {
                // A reached voxel always has a parent; kept as an error, never a panic.
                return Err(RouteError::Unreachable);
            }
            cur = up;
        }
        // `last_seen` is the first voxel's centre. Without an escape the start is in it,
        // inside the band: the last leg may be pulled taut too.
        if (self.escape || !self.leg_clear(&anchor, &self.from)) && last_seen != anchor {
            rev.push(last_seen).map_err(|_| RouteError::TooManyTurns)?;
        }
        // Always the start, even when it is the goal: a route has at least one leg.
        rev.push(self.from).map_err(|_| RouteError::TooManyTurns)?;
        rev.reverse();
        Ok(Route { points: rev })
    }
}

/// Where routes may go: the safe box above the floor margin, inside the scene (whatever
/// H is).
pub fn transit_box(limits: &FlightLimits, scene: &SceneBox) -> Option<SceneBox> {
    let mut b = limits.safe_box.intersect(scene)?;
    b.min.z = b.min.z.max(limits.floor_margin);
    (b.min.z <= b.max.z).then_some(b)
}

/// Whether the straight leg `from -> to` crosses only observed-free voxels, `home` (the
/// voxel the vehicle is in) excepted.
fn leg_free<const G: usize>(grid: &VoxelGrid<G>, from: &Vec3, to: &Vec3, home: Voxel) -> bool {
    let home = index_of::<G>(home);
    traverse::<G>(grid.scene(), from, to)
        .find_index(|i| i != home && grid.state_at(i) != VoxelState::Free)
        .is_none()
}

fn offset<const G: usize>(v: Voxel, o: [i8; 3]) -> Option<Voxel> {
    let mut out = v;
    for ax in 0..3 {
        let c = v[ax] as isize + o[ax] as isize;
        if c < 0 || c >= G as isize {
            return None;
        }
        out[ax] = c as usize;
    }
    Some(out)
}

/// `b[v] |= b[w]` for every `w` within `k` of `v` along `axis` (inside the grid).
fn dilate_axis<const G: usize>(b: &mut [[[bool; G]; G]; G], k: usize, axis: usize) {
    let at = |b: &[[[bool; G]; G]; G], line: (usize, usize), c: usize| match axis {
        0 => b[c][line.0][line.1],
        1 => b[line.0][c][line.1],
        _ => b[line.0][line.1][c],
    };
    for p in 0..G {
        for q in 0..G {
            let mut line = [false; G];
            for (c, out) in line.iter_mut().enumerate() {
                let lo = c.saturating_sub(k);
                let hi = (c + k).min(G - 1);
                *out = (lo..=hi).any(|w| at(b, (p, q), w));
            }
            for (c, &v) in line.iter().enumerate() {
                match axis {
                    0 => b[c][p][q] = v,
                    1 => b[p][c][q] = v,
                    _ => b[p][q][c] = v,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{LOGODDS_FREE, LOGODDS_HIT};
    use crate::scene::voxels;

    fn limits() -> FlightLimits {
        FlightLimits::new(SceneBox::default(), 10.0, 1.0).unwrap()
    }

    /// Everything observed free, with a wall at y = 10 (voxels) across x in `wall_x`,
    /// z below 9.
    fn walled(wall_x: core::ops::Range<usize>) -> VoxelGrid<20> {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            let wall = v[1] == 10 && wall_x.contains(&v[0]) && v[2] < 9;
            g.set(v, if wall { LOGODDS_HIT } else { LOGODDS_FREE }, 0);
        }
        g
    }

    #[test]
    fn inflation_rounds_up_and_is_at_least_one() {
        let one = Vec3::repeat(1.0);
        assert_eq!(inflation_voxels(0.0, &one), Ok(1));
        assert_eq!(inflation_voxels(0.65, &one), Ok(1));
        assert_eq!(inflation_voxels(1.2, &one), Ok(2));
        assert_eq!(inflation_voxels(0.6, &Vec3::repeat(0.25)), Ok(3));
        assert!(inflation_voxels(f32::NAN, &one).is_err());
        assert!(inflation_voxels(-1.0, &one).is_err());
    }

    #[test]
    fn a_route_goes_round_a_wall_and_every_leg_is_clear() {
        let g = walled(2..18);
        let from = Vec3::new(0.5, -4.5, 4.5);
        let goal = Vec3::new(0.5, 4.5, 4.5);
        let reach = Reach::<20>::from_grid(&g, &limits(), 1, &from);
        assert!(!reach.escaped());
        let r = reach.route(&goal).unwrap();
        assert_eq!(r.points()[0], from);
        assert_eq!(r.goal(), goal);
        assert!(r.legs() >= 2, "{r:?}");
        for w in r.points().windows(2) {
            assert!(reach.leg_clear(&w[0], &w[1]), "{w:?}");
        }
        // Round the wall (over it, or past its ends), so longer than the straight line.
        assert!(r.length() > (goal - from).norm() + 1.0);
        assert!(r.length() <= reach.distance(&goal).unwrap() + 1e-4);
    }

    #[test]
    fn a_sealed_goal_is_unreachable() {
        let mut g = walled(0..20);
        // Close the top as well: no way over.
        for x in 0..20 {
            for z in 0..20 {
                g.set([x, 10, z], LOGODDS_HIT, 0);
            }
        }
        let reach = Reach::<20>::from_grid(&g, &limits(), 1, &Vec3::new(0.5, -4.5, 4.5));
        assert_eq!(
            reach.route(&Vec3::new(0.5, 4.5, 4.5)),
            Err(RouteError::Unreachable)
        );
        assert!(!reach.reaches(&Vec3::new(0.5, 4.5, 4.5)));
        assert!(reach.reaches(&Vec3::new(3.5, -5.5, 4.5)));
    }

    /// Observed free everywhere but the voxels `keep_unknown` picks.
    fn free_but(keep_unknown: impl Fn(Voxel) -> bool) -> VoxelGrid<20> {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            if !keep_unknown(v) {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        g
    }

    #[test]
    fn unknown_space_blocks_like_an_obstacle() {
        let from = Vec3::new(0.5, -4.5, 4.5);
        let goal = Vec3::new(0.5, 4.5, 4.5);
        let g = free_but(|v| v[1] == 10);
        let reach = Reach::<20>::from_grid(&g, &limits(), 1, &from);
        assert!(!reach.reaches(&goal));
        // An opening of 3 x 3 voxels (one passable voxel with its dilation) lets it
        // through, and the route goes through the opening.
        let g = free_but(|v| v[1] == 10 && !((4..7).contains(&v[0]) && (3..6).contains(&v[2])));
        let reach = Reach::<20>::from_grid(&g, &limits(), 1, &from);
        let r = reach.route(&goal).unwrap();
        let crossing = r.points().windows(2).find(|w| w[0].y < 0.0 && w[1].y > 1.0);
        let w = crossing.expect("a leg crosses the wall's plane");
        let t = (0.5 - w[0].y) / (w[1].y - w[0].y);
        let at = w[0] + (w[1] - w[0]) * t;
        assert!(
            (-5.0..-4.0).contains(&at.x) && (4.0..5.0).contains(&at.z),
            "{at:?}"
        );
        // Two voxels of inflation: the opening is too narrow.
        let reach = Reach::<20>::from_grid(&g, &limits(), 2, &from);
        assert!(!reach.reaches(&goal));
    }

    #[test]
    fn a_vehicle_outside_passable_space_escapes_through_free_voxels() {
        // Unknown behind the vehicle, as after the first capture.
        let g = free_but(|v| v[1] < 5);
        let from = Vec3::new(0.5, -4.5, 4.5); // voxel y = 5, next to unknown y = 4
        let reach = Reach::<20>::from_grid(&g, &limits(), 1, &from);
        assert!(reach.escaped());
        let r = reach.route(&Vec3::new(0.5, 4.5, 4.5)).unwrap();
        assert_eq!(r.points()[0], from);
        for w in r.points()[1..].windows(2) {
            assert!(reach.leg_clear(&w[0], &w[1]), "{w:?}");
        }
        // Nothing free near it: no way out.
        let g = free_but(|v| v[1] < 8);
        let reach = Reach::<20>::from_grid(&g, &limits(), 1, &from);
        assert!(!reach.reaches(&Vec3::new(0.5, 4.5, 4.5)));
    }

    #[test]
    fn the_follower_stays_on_its_leg_until_the_turn() {
        let mut pts: HVec<Vec3, MAX_ROUTE_POINTS> = HVec::new();
        for p in [
            Vec3::new(0.0, 0.0, 3.0),
            Vec3::new(4.0, 0.0, 3.0),
            Vec3::new(4.0, 4.0, 3.0),
        ] {
            pts.push(p).unwrap();
        }
        let route = Route { points: pts };
        let mut f = Follower::default();
        let c = f.carrot(&route, &Vec3::new(1.0, 0.2, 3.0), 2.0, 0.5);
        assert!((c - Vec3::new(3.0, 0.0, 3.0)).norm() < 1e-5, "{c:?}");
        // Near the corner: the carrot stops at it, not past it.
        let c = f.carrot(&route, &Vec3::new(3.2, 0.0, 3.0), 2.0, 0.5);
        assert_eq!(c, Vec3::new(4.0, 0.0, 3.0));
        assert_eq!(f.leg(), 0);
        let c = f.carrot(&route, &Vec3::new(3.8, 0.1, 3.0), 2.0, 0.5);
        assert_eq!(f.leg(), 1);
        assert!((c - Vec3::new(4.0, 2.1, 3.0)).norm() < 1e-5, "{c:?}");
        assert!((route.length() - 8.0).abs() < 1e-5);
    }
}
