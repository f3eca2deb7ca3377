//! Exact voxel traversal of a segment (Amanatides & Woo's 3-D DDA).
//!
//! Visits, in order, every voxel whose interior the segment passes through, clipped to
//! the grid. Work is bounded by `3 * G + 1` steps, whatever the input.

use crate::scene::{SceneBox, Vec3, Voxel};

/// Iterator over the voxels a segment crosses. Build it with [`traverse`].
#[derive(Debug, Clone)]
pub struct Traversal<const G: usize> {
    voxel: [i32; 3],
    step: [i32; 3],
    t_max: [f32; 3],
    t_delta: [f32; 3],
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
    let (a, b) = (*a, *b);
    let mut it = Traversal {
        voxel: [0; 3],
        step: [0; 3],
        t_max: [f32::INFINITY; 3],
        t_delta: [f32::INFINITY; 3],
        t_end: 1.0,
        remaining: 3 * G as u32 + 1,
        done: true,
    };
    if !(a.iter().chain(b.iter()).all(|v| v.is_finite())) {
        return it;
    }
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
    for ax in 0..3 {
        let floor = libm::floorf(start[ax]);
        let mut v = floor as i32;
        if d[ax] < 0.0 && start[ax] == floor {
            // Entering exactly on a boundary while moving down: the voxel below.
            v -= 1;
        }
        v = v.clamp(0, G as i32 - 1);
        it.voxel[ax] = v;
        if d[ax] > 0.0 {
            it.step[ax] = 1;
            it.t_delta[ax] = inv[ax];
            it.t_max[ax] = (v as f32 + 1.0 - a[ax]) * inv[ax];
        } else if d[ax] < 0.0 {
            it.step[ax] = -1;
            it.t_delta[ax] = -inv[ax];
            it.t_max[ax] = (v as f32 - a[ax]) * inv[ax];
        }
    }
    it.t_end = t1;
    it.done = false;
    it
}

impl<const G: usize> Traversal<G> {
    /// Calls `f` with the flat index `(x * G + y) * G + z` of every voxel the iterator
    /// would yield, in the same order: fusion's inner loop. No voxel is built, bounds
    /// checks become room left on each axis, and the state stays in registers (every
    /// update is a select with a constant index: indexing by the chosen axis put a
    /// store-to-load round trip on the critical path).
    pub fn for_each_index(self, mut f: impl FnMut(usize)) {
        if self.done {
            return;
        }
        let g = G as isize;
        let v = self.voxel.map(|c| c as isize);
        let mut index = (v[0] * g + v[1]) * g + v[2];
        let mut stride = [0isize; 3];
        // Steps each axis can still take before leaving the grid; negative: it left.
        let mut room = [0isize; 3];
        for ax in 0..3 {
            stride[ax] = [g * g, g, 1][ax] * self.step[ax] as isize;
            room[ax] = match self.step[ax] {
                1 => g - 1 - v[ax],
                -1 => v[ax],
                _ => 0,
            };
        }
        let (mut t, dt, t_end) = (self.t_max, self.t_delta, self.t_end);
        for _ in 0..self.remaining {
            f(index as usize);
            // The axis whose boundary comes first (ties: x, then y), as in `next`.
            let x_first = (t[0] <= t[1]) & (t[0] <= t[2]);
            let y_first = !x_first & (t[1] <= t[2]);
            let z_first = !x_first & !y_first;
            if t[0].min(t[1]).min(t[2]) >= t_end {
                return;
            }
            let moves = [x_first, y_first, z_first];
            for ax in 0..3 {
                let m = isize::from(moves[ax]);
                index += stride[ax] * m;
                room[ax] -= m;
                t[ax] += if moves[ax] { dt[ax] } else { 0.0 };
            }
            if (room[0] | room[1] | room[2]) < 0 {
                return;
            }
        }
    }
}

impl<const G: usize> Iterator for Traversal<G> {
    type Item = Voxel;

    fn next(&mut self) -> Option<Voxel> {
        if self.done || self.remaining == 0 {
            return None;
        }
        self.remaining -= 1;
        let out = [
            self.voxel[0] as usize,
            self.voxel[1] as usize,
            self.voxel[2] as usize,
        ];
        // Advance along the axis whose boundary comes first (ties: x, then y). Every
        // field is updated by a select with a constant index, so the state stays in
        // registers: indexing by the chosen axis put a store-to-load round trip on the
        // loop's critical path (~6 ns a step).
        let t = self.t_max;
        let x_first = (t[0] <= t[1]) & (t[0] <= t[2]);
        let y_first = !x_first & (t[1] <= t[2]);
        let z_first = !x_first & !y_first;
        if t[0].min(t[1]).min(t[2]) >= self.t_end {
            self.done = true;
        } else {
            for (ax, moves) in [x_first, y_first, z_first].into_iter().enumerate() {
                if moves {
                    self.voxel[ax] += self.step[ax];
                    self.t_max[ax] += self.t_delta[ax];
                }
            }
            if self.voxel.iter().any(|&v| v < 0 || v >= G as i32) {
                self.done = true;
            }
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
