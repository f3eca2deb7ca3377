//! The evaluation's check of each transit: the route the vehicle flies from one view to
//! the next, leg by leg, against the placed object's [`Surface`] (the ground-truth
//! triangles, ground left out; the same surface the SITL vehicle crashes into).
//!
//! For each straight leg `a -> b` of a route:
//!
//! - it *crosses* the object when the segment meets a triangle. A leg through a closed
//!   object meets two faces and counts once: crossings count legs;
//! - its *closest approach* is the segment's distance to the surface: 0 for a crossing leg.
//!
//! A transit's closest approach is its legs' least; it is a *crash* when that is below
//! the vehicle's body radius (`EnvConfig::vehicle_radius_m`): the body, swept along the
//! route, would touch the object, exactly the SITL vehicle's test
//! ([`crate::vehicle::collision`]). A leg wholly inside a closed object neither crosses
//! nor comes close; it cannot be flown into without a crossing leg before it.
//!
//! Cost: the BVH is built once per placed scene ([`crate::env::PlacedScene::new`]); per
//! transit, one ray cast and one distance query per leg (a route has at most
//! `hestia_core::route::MAX_ROUTE_POINTS - 1` legs).

use hestia_core::Vec3;

use crate::surface::Surface;

/// One leg's check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegCheck {
    /// The segment meets a triangle.
    pub crosses: bool,
    /// Its distance to the surface (m), 0 when it crosses; `None` with no surface.
    pub closest_m: Option<f32>,
}

/// One transit's check.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TransitCheck {
    /// Route length (m).
    pub length_m: f32,
    /// Legs crossing the object's surface.
    pub crossings: u32,
    /// Closest approach of any leg to the surface (m); `None` with no leg or no surface.
    pub closest_m: Option<f32>,
    /// The closest approach is below the body radius.
    pub crash: bool,
    /// The straight line from the route's start to its end crosses the surface: what a
    /// vehicle flying straight to the view would have flown into (measured, never flown).
    pub straight_crosses: bool,
}

/// Whether the leg `a -> b` meets `surface`, and its distance to it.
pub fn leg(surface: &Surface, a: Vec3, b: Vec3) -> LegCheck {
    if surface.segment_meets(a, b) {
        return LegCheck {
            crosses: true,
            closest_m: Some(0.0),
        };
    }
    LegCheck {
        crosses: false,
        closest_m: surface.segment_distance(a, b),
    }
}

/// Checks the route through `points` (start first) for a body of `radius_m`: its length,
/// the legs crossing the surface, its closest approach, and whether that is a crash.
/// Fewer than two points: no leg, nothing flown.
pub fn check(surface: &Surface, points: &[Vec3], radius_m: f32) -> TransitCheck {
    let mut out = TransitCheck::default();
    for w in points.windows(2) {
        out.length_m += (w[1] - w[0]).norm();
        let leg = leg(surface, w[0], w[1]);
        out.crossings += u32::from(leg.crosses);
        if let Some(d) = leg.closest_m {
            out.closest_m = Some(out.closest_m.map_or(d, |c| c.min(d)));
        }
    }
    out.crash = out.crossings > 0 || out.closest_m.is_some_and(|d| d < radius_m);
    if let [start, .., end] = points {
        out.straight_crosses = surface.segment_meets(*start, *end);
    }
    out
}
