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
    let a = scene.to_grid::<G>(from);
    let b = scene.to_grid::<G>(to);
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
    for ax in 0..3 {
        if d[ax] == 0.0 {
            if a[ax] < 0.0 || a[ax] >= G as f32 {
                return it;
            }
        } else {
            let inv = 1.0 / d[ax];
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
        let mut v = libm::floorf(start[ax]) as i32;
        if d[ax] < 0.0 && start[ax] == libm::floorf(start[ax]) {
            // Entering exactly on a boundary while moving down: the voxel below.
            v -= 1;
        }
        v = v.clamp(0, G as i32 - 1);
        it.voxel[ax] = v;
        if d[ax] > 0.0 {
            it.step[ax] = 1;
            it.t_delta[ax] = 1.0 / d[ax];
            it.t_max[ax] = (v as f32 + 1.0 - a[ax]) / d[ax];
        } else if d[ax] < 0.0 {
            it.step[ax] = -1;
            it.t_delta[ax] = -1.0 / d[ax];
            it.t_max[ax] = (v as f32 - a[ax]) / d[ax];
        }
    }
    it.t_end = t1;
    it.done = false;
    it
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
        // Advance along the axis whose boundary comes first.
        let ax = if self.t_max[0] <= self.t_max[1] && self.t_max[0] <= self.t_max[2] {
            0
        } else if self.t_max[1] <= self.t_max[2] {
            1
        } else {
            2
        };
        if self.t_max[ax] >= self.t_end {
            self.done = true;
        } else {
            self.voxel[ax] += self.step[ax];
            self.t_max[ax] += self.t_delta[ax];
            if self.voxel[ax] < 0 || self.voxel[ax] >= G as i32 {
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
