//! What the vehicle flies: a [`Route`] (its start, turns and goal) and the [`Follower`]
//! that turns it into setpoints, one leg at a time.

use heapless::Vec as HVec;

use super::MAX_ROUTE_POINTS;
use crate::scene::Vec3;

/// A collision-free route: the vehicle's position, its turns, the goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    pub(super) points: HVec<Vec3, MAX_ROUTE_POINTS>,
}

impl Route {
    /// The same legs flown the other way (a leg clear one way is clear the other).
    pub fn reversed(&self) -> Self {
        let mut points = self.points.clone();
        points.reverse();
        Self { points }
    }

    /// A route of one leg, `from -> to` (for callers that checked it themselves).
    pub fn direct(from: Vec3, to: Vec3) -> Self {
        let mut points = HVec::new();
        // Capacity is MAX_ROUTE_POINTS >= 2.
        let _ = points.push(from);
        let _ = points.push(to);
        Self { points }
    }

    /// The points, start first, goal last (at least two).
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// Where it ends.
    pub fn goal(&self) -> Vec3 {
        self.points[self.points.len() - 1]
    }

    /// Legs: one fewer than the points.
    pub fn legs(&self) -> usize {
        self.points.len() - 1
    }

    /// Total length, metres.
    pub fn length(&self) -> f32 {
        self.points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    /// Distance from `p` to leg `leg` (clamped to the last), and where along it (0..1)
    /// `p` projects.
    pub fn off_leg(&self, leg: usize, p: &Vec3) -> (f32, f32) {
        let leg = leg.min(self.legs() - 1);
        let (a, b) = (self.points[leg], self.points[leg + 1]);
        let d = b - a;
        let len2 = d.norm_squared();
        let t = if len2 > 0.0 {
            ((p - a).dot(&d) / len2).clamp(0.0, 1.0)
        } else {
            1.0
        };
        ((a + d * t - p).norm(), t)
    }
}

/// Follows a [`Route`] one leg at a time: the setpoint is a point on the current leg a
/// little ahead of the vehicle, never past the leg's end, so the vehicle flies the legs
/// and does not cut the turns between them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Follower {
    leg: usize,
}

impl Follower {
    /// The leg being flown.
    pub fn leg(&self) -> usize {
        self.leg
    }

    /// The next setpoint for a vehicle at `here`: on the current leg, `lookahead` metres
    /// past `here`'s projection (at most its end). A leg is done once the vehicle is
    /// within `reached_m` of its end (the last leg never is: its end is the goal).
    pub fn carrot(&mut self, route: &Route, here: &Vec3, lookahead: f32, reached_m: f32) -> Vec3 {
        let last = route.legs() - 1;
        while self.leg < last && (route.points[self.leg + 1] - here).norm() <= reached_m {
            self.leg += 1;
        }
        let leg = self.leg.min(last);
        let (a, b) = (route.points[leg], route.points[leg + 1]);
        let d = b - a;
        let len = d.norm();
        if len <= 0.0 {
            return b;
        }
        let (_, t) = route.off_leg(leg, here);
        let s = (t * len + lookahead.max(0.0)).min(len);
        a + d * (s / len)
    }

    /// How far `here` is from the leg being flown.
    pub fn off_route(&self, route: &Route, here: &Vec3) -> f32 {
        route.off_leg(self.leg, here).0
    }
}
