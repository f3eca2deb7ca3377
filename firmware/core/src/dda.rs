//! Exact voxel traversal of a segment (Amanatides & Woo's 3-D DDA).
//!
//! Visits, in order, every voxel whose interior the segment passes through, clipped to
//! the grid. Work is bounded by `3 * G + 1` steps, whatever the input.

mod bundle;

pub use bundle::{Bundle, LANES, find_each};

use crate::scene::{SceneBox, Vec3, Voxel};

/// Iterator over the voxels a segment crosses. Build it with [`traverse`].
///
/// The state is kept the way the hot loop wants it (fusion walks ~2 million steps a
/// frame): the voxel as a flat index `(x * G + y) * G + z` with a signed stride per
/// axis, the room left on each axis packed one byte each instead of bounds checks, and
/// the boundary parameters as scalars updated by selects (indexing them by the chosen
/// axis puts a store-to-load round trip on the critical path).
#[derive(Debug, Clone, PartialEq)]
pub struct Traversal<const G: usize> {
    index: isize,
    stride: [isize; 3],
    room: u32,
    t: [f32; 3],
    dt: [f32; 3],
    t_end: f32,
    remaining: u32,
    done: bool,
}

/// The voxels of a `G`-grid over `scene` that the segment `from -> to` passes through,
/// in order from `from`. The voxel holding `to` is included when the segment reaches
/// inside it. Parts of the segment outside the grid are skipped; a non-finite input
/// yields nothing.
pub fn traverse<const G: usize>(scene: &SceneBox, from: &Vec3, to: &Vec3) -> Traversal<G> {
    traverse_grid(&scene.to_grid::<G>(from), &scene.to_grid::<G>(to))
}

/// [`traverse`] for a segment already in continuous grid coordinates
/// ([`SceneBox::to_grid`]): fusion converts the camera once per frame, not per ray.
pub fn traverse_grid<const G: usize>(a: &Vec3, b: &Vec3) -> Traversal<G> {
    if !a.iter().all(|v| v.is_finite()) {
        return Traversal::empty();
    }
    build(a, b, |start, ax, down| {
        // Floor by truncation, exact for |x| < 2^31 (`start` is inside the grid) and far
        // cheaper than libm's.
        let mut v = start[ax] as i32;
        if v as f32 > start[ax] {
            v -= 1;
        }
        if down && start[ax] == v as f32 {
            // Entering exactly on a boundary while moving down: the voxel below.
            v -= 1;
        }
        v
    })
}

/// The start of many segments, prepared once: the rays of one camera (fusion walks
/// 90,000 a frame, the planners 64 per candidate). Its walks are [`traverse_grid`]'s,
/// bit for bit; from a start inside the grid, without working out the start voxel again
/// for every ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    a: Vec3,
    /// The grid side it was prepared for.
    g: usize,
    /// From inside the grid: the start voxel per axis for a segment that moves up (or
    /// not) along the axis, and for one that moves down (one lower when `a` lies on a
    /// boundary).
    inside: Option<([i32; 3], [i32; 3])>,
}

impl Origin {
    /// Segments from `a`, in a `G`-grid's continuous coordinates ([`SceneBox::to_grid`]).
    pub fn new<const G: usize>(a: &Vec3) -> Self {
        let inside = a.iter().all(|v| (0.0..G as f32).contains(v)).then(|| {
            let (mut up, mut down) = ([0; 3], [0; 3]);
            for ax in 0..3 {
                // Inside, a walk starts at `a` itself (nothing to clip), where truncation
                // is the floor.
                let v = a[ax] as i32;
                up[ax] = v;
                down[ax] = if a[ax] == v as f32 { v - 1 } else { v };
            }
            (up, down)
        });
        Self {
            a: *a,
            g: G,
            inside,
        }
    }

    /// The start point, in grid coordinates.
    pub fn point(&self) -> Vec3 {
        self.a
    }

    /// The walk from the origin to `b` (grid coordinates).
    #[inline]
    pub fn to<const G: usize>(&self, b: &Vec3) -> Traversal<G> {
        match &self.inside {
            Some((up, down)) if self.g == G => {
                build(&self.a, b, |_, ax, d| if d { down[ax] } else { up[ax] })
            }
            _ => traverse_grid(&self.a, b),
        }
    }
}

/// The walk `a -> b` (`a` finite), clipped to the grid. `start_voxel(start, axis, down)`
/// is the start voxel's coordinate on `axis` (before clamping), where `start` is the
/// clipped segment's first point and `down` whether the segment moves down that axis.
#[inline(always)]
fn build<const G: usize>(
    a: &Vec3,
    b: &Vec3,
    start_voxel: impl Fn(&Vec3, usize, bool) -> i32,
) -> Traversal<G> {
    const { assert!(G <= 128, "the room left per axis is packed in a byte") };
    let mut it = Traversal::empty();
    if !b.iter().all(|v| v.is_finite()) {
        return it;
    }
    let (a, b) = (*a, *b);
    let d = b - a;
    // Clip the parameter range [0, 1] to the grid box [0, G]^3 (slab method).
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    // One division per axis, reused below (divisions were most of a ray's setup).
    let inv = d.map(|v| 1.0 / v);
    for ax in 0..3 {
        if d[ax] == 0.0 {
            if a[ax] < 0.0 || a[ax] >= G as f32 {
                return it;
            }
        } else {
            let inv = inv[ax];
            let (mut lo, mut hi) = ((0.0 - a[ax]) * inv, (G as f32 - a[ax]) * inv);
            if lo > hi {
                core::mem::swap(&mut lo, &mut hi);
            }
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
    }
    if t0 >= t1 {
        return it;
    }
    // Start in the middle of the first step's interval to stay clear of the boundary
    // the segment entered through; the voxel is then unambiguous.
    let start = a + d * t0;
    let g = G as isize;
    let unit = [g * g, g, 1];
    for ax in 0..3 {
        let v = start_voxel(&start, ax, d[ax] < 0.0).clamp(0, G as i32 - 1);
        it.index += unit[ax] * v as isize;
        let room = if d[ax] > 0.0 {
            it.stride[ax] = unit[ax];
            it.dt[ax] = inv[ax];
            it.t[ax] = (v as f32 + 1.0 - a[ax]) * inv[ax];
            G as i32 - 1 - v
        } else if d[ax] < 0.0 {
            it.stride[ax] = -unit[ax];
            it.dt[ax] = -inv[ax];
            it.t[ax] = (v as f32 - a[ax]) * inv[ax];
            v
        } else {
            0
        };
        it.room |= (room as u32) << (8 * ax);
    }
    it.t_end = t1;
    it.done = false;
    it
}

impl<const G: usize> Traversal<G> {
    /// A walk that visits nothing.
    fn empty() -> Self {
        Self {
            index: 0,
            stride: [0; 3],
            room: 0,
            t: [f32::INFINITY; 3],
            dt: [f32::INFINITY; 3],
            t_end: 1.0,
            remaining: 3 * G as u32 + 1,
            done: true,
        }
    }

    /// Moves to the next voxel; `false` when there is none (the walk is over).
    #[inline(always)]
    fn advance(&mut self) -> bool {
        let [tx, ty, tz] = self.t;
        // The axis whose boundary comes first (ties: x, then y).
        let x_first = (tx <= ty) & (tx <= tz);
        let y_first = !x_first & (ty <= tz);
        let z_first = !x_first & !y_first;
        let (t, dt, stride) = if x_first {
            (tx, self.dt[0], self.stride[0])
        } else if y_first {
            (ty, self.dt[1], self.stride[1])
        } else {
            (tz, self.dt[2], self.stride[2])
        };
        if t >= self.t_end {
            return false;
        }
        self.index += stride;
        let next = t + dt;
        self.t = [
            if x_first { next } else { tx },
            if y_first { next } else { ty },
            if z_first { next } else { tz },
        ];
        // A step past the grid's edge borrows into that axis's top bit.
        self.room = self
            .room
            .wrapping_sub(u32::from(x_first) | u32::from(y_first) << 8 | u32::from(z_first) << 16);
        self.room & 0x0080_8080 == 0
    }

    /// Calls `f` with the flat index `(x * G + y) * G + z` of every voxel the iterator
    /// would yield, in the same order: fusion's inner loop, with no voxel built.
    pub fn for_each_index(self, mut f: impl FnMut(usize)) {
        self.find_index(|i| {
            f(i);
            false
        });
    }

    /// The first flat index, in the iterator's order, for which `stop` holds (`None`:
    /// the walk ended first). The planners' rays, which stop at the first voxel that
    /// blocks them, with no voxel built per step.
    pub fn find_index(mut self, mut stop: impl FnMut(usize) -> bool) -> Option<usize> {
        if self.done {
            return None;
        }
        for _ in 0..self.remaining {
            let i = self.index as usize;
            if stop(i) {
                return Some(i);
            }
            if !self.advance() {
                return None;
            }
        }
        None
    }
}

/// The voxel of flat index `(x * G + y) * G + z`.
pub fn voxel_of<const G: usize>(i: usize) -> Voxel {
    [i / (G * G), i / G % G, i % G]
}

/// The flat index `(x * G + y) * G + z` of voxel `v` ([`voxel_of`]'s inverse).
pub fn index_of<const G: usize>(v: Voxel) -> usize {
    (v[0] * G + v[1]) * G + v[2]
}

impl<const G: usize> Iterator for Traversal<G> {
    type Item = Voxel;

    fn next(&mut self) -> Option<Voxel> {
        if self.done || self.remaining == 0 {
            return None;
        }
        self.remaining -= 1;
        let out = voxel_of::<G>(self.index as usize);
        if !self.advance() {
            self.done = true;
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_aligned_ray_visits_a_row() {
        let s = SceneBox::default();
        let v: heapless::Vec<Voxel, 64> =
            traverse::<20>(&s, &Vec3::new(-9.5, 0.5, 5.5), &Vec3::new(-5.5, 0.5, 5.5)).collect();
        assert_eq!(
            v.as_slice(),
            &[[0, 10, 5], [1, 10, 5], [2, 10, 5], [3, 10, 5], [4, 10, 5]]
        );
    }

    #[test]
    fn segment_from_outside_is_clipped() {
        let s = SceneBox::default();
        let v: heapless::Vec<Voxel, 64> =
            traverse::<20>(&s, &Vec3::new(0.5, 0.5, 30.0), &Vec3::new(0.5, 0.5, 17.5)).collect();
        assert_eq!(v.as_slice(), &[[10, 10, 19], [10, 10, 18], [10, 10, 17]]);
    }

    #[test]
    fn flat_indices_match_the_iterator() {
        let s = SceneBox::default();
        let mut rng = crate::rng::SplitMix64::new(5);
        let mut p = || {
            Vec3::new(
                rng.range(-14.0, 14.0),
                rng.range(-14.0, 14.0),
                rng.range(-4.0, 24.0),
            )
        };
        for case in 0..2000 {
            let (a, mut b) = (p(), p());
            if case % 4 == 0 {
                b.x = a.x; // axis-parallel and on-boundary segments too
            }
            if case % 8 == 0 {
                b.y = libm::floorf(b.y);
            }
            let want: heapless::Vec<usize, 128> = traverse::<20>(&s, &a, &b)
                .map(|v| (v[0] * 20 + v[1]) * 20 + v[2])
                .collect();
            let mut got: heapless::Vec<usize, 128> = heapless::Vec::new();
            traverse::<20>(&s, &a, &b).for_each_index(|i| got.push(i).unwrap());
            assert_eq!(got, want, "{a:?} -> {b:?}");
        }
    }

    #[test]
    fn walks_from_an_origin_are_traverse_grids_bit_for_bit() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let mut p =
            |lo: f32, hi: f32| Vec3::new(rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi));
        for case in 0..20_000 {
            // Inside, outside, and on voxel boundaries (whole numbers, 0 and -0).
            let mut a = if case % 5 == 0 {
                p(-6.0, 26.0)
            } else {
                p(0.0, 20.0)
            };
            if case % 3 == 0 {
                a.x = libm::floorf(a.x);
            }
            if case % 7 == 0 {
                a.y = if case % 2 == 0 { 0.0 } else { -0.0 };
            }
            let mut b = p(-10.0, 30.0);
            if case % 11 == 0 {
                b.z = a.z; // parallel to a boundary
            }
            let origin = Origin::new::<20>(&a);
            assert_eq!(
                origin.to::<20>(&b),
                traverse_grid::<20>(&a, &b),
                "{a:?} -> {b:?}"
            );
        }
        // Prepared for one grid side, asked for another: still the exact walk.
        let (a, b) = (Vec3::new(5.5, 5.5, 5.5), Vec3::new(30.0, 1.0, 2.0));
        assert_eq!(
            Origin::new::<20>(&a).to::<10>(&b),
            traverse_grid::<10>(&a, &b)
        );
        let nan = Vec3::new(f32::NAN, 1.0, 1.0);
        assert_eq!(Origin::new::<20>(&nan).to::<20>(&b).count(), 0);
        assert_eq!(Origin::new::<20>(&a).to::<20>(&nan).count(), 0);
    }

    #[test]
    fn outside_and_nan_yield_nothing() {
        let s = SceneBox::default();
        assert_eq!(
            traverse::<20>(&s, &Vec3::new(20.0, 0.0, 5.0), &Vec3::new(30.0, 0.0, 5.0)).count(),
            0
        );
        assert_eq!(
            traverse::<20>(&s, &Vec3::new(f32::NAN, 0.0, 5.0), &Vec3::zeros()).count(),
            0
        );
    }
}
