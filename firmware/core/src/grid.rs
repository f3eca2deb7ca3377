//! The voxel-face grid: per voxel an occupancy log-odds value and six face bits.
//!
//! "A voxel is worth more than a ray": each voxel is a cube whose six faces are seen
//! separately. A voxel is *unknown* until a ray has touched it, then *free* or
//! *occupied* by thresholds on its log-odds; in between it is *uncertain* (neither
//! safe to fly through nor an obstacle to dilate).

use crate::scene::{SceneBox, Vec3, Voxel};

/// Log-odds added to a voxel a ray passes through (the reference's -0.01).
pub const LOGODDS_FREE: f32 = -0.01;
/// Log-odds added to a voxel a ray ends in (the reference's +1.0).
pub const LOGODDS_HIT: f32 = 1.0;
/// Log-odds are clamped to `[-LOGODDS_CLAMP, LOGODDS_CLAMP]`.
pub const LOGODDS_CLAMP: f32 = 10.0;
/// Occupied when the probability is at least 0.6, i.e. log-odds >= ln(0.6 / 0.4).
pub const LOGODDS_OCCUPIED: f32 = 0.405_465_1;

/// One of the six faces of a voxel, in the contract's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Face {
    /// +x (east).
    PosX = 0,
    /// -x.
    NegX = 1,
    /// +y (north).
    PosY = 2,
    /// -y.
    NegY = 3,
    /// +z (up).
    PosZ = 4,
    /// -z (down, e.g. the underside of eaves).
    NegZ = 5,
}

impl Face {
    /// All faces, in bit order.
    pub const ALL: [Face; 6] = [
        Face::PosX,
        Face::NegX,
        Face::PosY,
        Face::NegY,
        Face::PosZ,
        Face::NegZ,
    ];

    /// Bit of this face in a face mask.
    pub const fn bit(self) -> u8 {
        1 << self as u8
    }

    /// Axis (0, 1, 2) this face is normal to.
    pub const fn axis(self) -> usize {
        self as usize / 2
    }

    /// +1 for the positive faces, -1 for the negative ones.
    pub const fn sign(self) -> i32 {
        if (self as u8).is_multiple_of(2) {
            1
        } else {
            -1
        }
    }

    /// Outward unit normal.
    pub fn normal(self) -> Vec3 {
        let mut n = Vec3::zeros();
        n[self.axis()] = self.sign() as f32;
        n
    }

    /// The voxel across this face, if it is inside a `G`-grid.
    pub fn neighbour<const G: usize>(self, v: Voxel) -> Option<Voxel> {
        let mut out = v;
        let ax = self.axis();
        let c = v[ax] as i64 + self.sign() as i64;
        if c < 0 || c >= G as i64 {
            return None;
        }
        out[ax] = c as usize;
        Some(out)
    }
}

/// Mask of all six faces.
pub const ALL_FACES: u8 = 0b11_1111;

/// The faces of a voxel with centre `centre` that a camera at `camera` sees, by the
/// paper's rule: face j is seen when `(camera - centre) . n_j > 0`.
pub fn faces_seen_from(camera: &Vec3, centre: &Vec3) -> u8 {
    let d = camera - centre;
    let mut mask = 0u8;
    for ax in 0..3 {
        if d[ax] > 0.0 {
            mask |= 1 << (2 * ax);
        } else if d[ax] < 0.0 {
            mask |= 1 << (2 * ax + 1);
        }
    }
    mask
}

/// Discrete state of a voxel, from its log-odds and whether it was ever observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VoxelState {
    /// No ray has touched it.
    Unknown,
    /// Observed, probability below 0.5.
    Free,
    /// Observed, probability in [0.5, 0.6): neither free nor occupied.
    Uncertain,
    /// Probability at least 0.6.
    Occupied,
}

/// Per-voxel flags kept beside the log-odds.
pub(crate) const FLAG_OBSERVED: u8 = 1;
pub(crate) const FLAG_FRAME_CARVED: u8 = 2;
pub(crate) const FLAG_FRAME_HIT: u8 = 4;
/// Seen clear (`fusion`'s footprint test) in some frame since the voxel was last hit.
pub(crate) const FLAG_SEEN_CLEAR: u8 = 8;

/// A fixed `G x G x G` voxel-face grid over a scene box. Storage is inline arrays
/// (about `6 * G^3` bytes: 48 kB for G = 20), so it lives on the stack or in a static.
#[derive(Clone, PartialEq)]
pub struct VoxelGrid<const G: usize> {
    scene: SceneBox,
    pub(crate) logodds: [[[f32; G]; G]; G],
    pub(crate) faces: [[[u8; G]; G]; G],
    pub(crate) flags: [[[u8; G]; G]; G],
}

impl<const G: usize> core::fmt::Debug for VoxelGrid<G> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("VoxelGrid")
            .field("G", &G)
            .field("scene", &self.scene)
            .field("observed", &self.count(|s| s != VoxelState::Unknown))
            .field("occupied", &self.count(|s| s == VoxelState::Occupied))
            .finish()
    }
}

impl<const G: usize> VoxelGrid<G> {
    /// An all-unknown grid over `scene`.
    pub fn new(scene: SceneBox) -> Self {
        Self {
            scene,
            logodds: [[[0.0; G]; G]; G],
            faces: [[[0; G]; G]; G],
            flags: [[[0; G]; G]; G],
        }
    }

    /// Forgets everything observed (start of a new episode).
    pub fn reset(&mut self) {
        self.logodds = [[[0.0; G]; G]; G];
        self.faces = [[[0; G]; G]; G];
        self.flags = [[[0; G]; G]; G];
    }

    /// The scene box the grid covers.
    pub fn scene(&self) -> &SceneBox {
        &self.scene
    }

    /// Log-odds of voxel `v`.
    pub fn logodds(&self, v: Voxel) -> f32 {
        self.logodds[v[0]][v[1]][v[2]]
    }

    /// Occupancy probability of voxel `v` (0.5 when unknown).
    pub fn probability(&self, v: Voxel) -> f32 {
        1.0 / (1.0 + libm::expf(-self.logodds(v)))
    }

    /// Whether any ray has touched voxel `v`.
    pub fn observed(&self, v: Voxel) -> bool {
        self.flags[v[0]][v[1]][v[2]] & FLAG_OBSERVED != 0
    }

    /// Discrete state of voxel `v`.
    pub fn state(&self, v: Voxel) -> VoxelState {
        self.state_at(crate::dda::index_of::<G>(v))
    }

    /// [`Self::state`] of the voxel of flat index `(x * G + y) * G + z` (the traversal's).
    #[inline]
    pub fn state_at(&self, i: usize) -> VoxelState {
        let l = self.logodds.as_flattened().as_flattened()[i];
        if l >= LOGODDS_OCCUPIED {
            VoxelState::Occupied
        } else if self.flags.as_flattened().as_flattened()[i] & FLAG_OBSERVED == 0 {
            VoxelState::Unknown
        } else if l < 0.0 {
            VoxelState::Free
        } else {
            VoxelState::Uncertain
        }
    }

    /// Whether voxel `v` is free and was, in one frame since it was last hit, seen
    /// *clear*: wholly in the image and in front of every depth of its footprint. Routes
    /// fly only through such voxels: a voxel that is only [`VoxelState::Free`] may have
    /// been carved by rays passing beside an object that fills part of it.
    pub fn seen_clear(&self, v: Voxel) -> bool {
        self.seen_clear_at(crate::dda::index_of::<G>(v))
    }

    /// [`Self::seen_clear`] of the voxel of flat index `i`.
    #[inline]
    pub fn seen_clear_at(&self, i: usize) -> bool {
        self.flags.as_flattened().as_flattened()[i] & FLAG_SEEN_CLEAR != 0
            && self.state_at(i) == VoxelState::Free
    }

    /// Face mask (see [`Face::bit`]) seen so far on voxel `v`.
    pub fn faces(&self, v: Voxel) -> u8 {
        self.faces[v[0]][v[1]][v[2]]
    }

    /// Whether any of the 26 neighbours of `v` (or `v` itself) is occupied.
    pub fn near_occupied(&self, v: Voxel) -> bool {
        let lo = |c: usize| c.saturating_sub(1);
        let hi = |c: usize| (c + 1).min(G - 1);
        for x in lo(v[0])..=hi(v[0]) {
            for y in lo(v[1])..=hi(v[1]) {
                for z in lo(v[2])..=hi(v[2]) {
                    if self.logodds[x][y][z] >= LOGODDS_OCCUPIED {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// Whether `v` and all its 26 neighbours inside the grid are observed free.
    pub fn clear_around(&self, v: Voxel) -> bool {
        let lo = |c: usize| c.saturating_sub(1);
        let hi = |c: usize| (c + 1).min(G - 1);
        (lo(v[0])..=hi(v[0])).all(|x| {
            (lo(v[1])..=hi(v[1]))
                .all(|y| (lo(v[2])..=hi(v[2])).all(|z| self.state([x, y, z]) == VoxelState::Free))
        })
    }

    /// Number of voxels whose state satisfies `pred`.
    pub fn count(&self, pred: impl Fn(VoxelState) -> bool) -> usize {
        crate::scene::voxels::<G>()
            .filter(|&v| pred(self.state(v)))
            .count()
    }

    /// Total number of face bits set.
    pub fn faces_seen(&self) -> usize {
        self.faces
            .iter()
            .flatten()
            .flatten()
            .map(|m| m.count_ones() as usize)
            .sum()
    }

    /// Sets a voxel directly: tests and simulators use it to build known grids. A voxel
    /// set free is known free, so it is seen clear too.
    pub fn set(&mut self, v: Voxel, logodds: f32, faces: u8) {
        self.logodds[v[0]][v[1]][v[2]] = logodds.clamp(-LOGODDS_CLAMP, LOGODDS_CLAMP);
        self.faces[v[0]][v[1]][v[2]] = faces & ALL_FACES;
        let clear = if logodds < 0.0 { FLAG_SEEN_CLEAR } else { 0 };
        let f = &mut self.flags[v[0]][v[1]][v[2]];
        *f = (*f & !FLAG_SEEN_CLEAR) | FLAG_OBSERVED | clear;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_rule_matches_paper() {
        let c = Vec3::new(0.5, 0.5, 0.5);
        assert_eq!(
            faces_seen_from(&Vec3::new(5.0, 0.5, 0.5), &c),
            Face::PosX.bit()
        );
        assert_eq!(
            faces_seen_from(&Vec3::new(-5.0, 3.0, -1.0), &c),
            Face::NegX.bit() | Face::PosY.bit() | Face::NegZ.bit()
        );
    }

    #[test]
    fn states_follow_thresholds() {
        let mut g = VoxelGrid::<4>::new(SceneBox::default());
        assert_eq!(g.state([0, 0, 0]), VoxelState::Unknown);
        assert!((g.probability([0, 0, 0]) - 0.5).abs() < 1e-7);
        g.set([0, 0, 0], LOGODDS_FREE, 0);
        assert_eq!(g.state([0, 0, 0]), VoxelState::Free);
        g.set([1, 0, 0], LOGODDS_HIT, 0);
        assert_eq!(g.state([1, 0, 0]), VoxelState::Occupied);
        g.set([2, 0, 0], 0.2, 0);
        assert_eq!(g.state([2, 0, 0]), VoxelState::Uncertain);
        assert!(g.near_occupied([0, 1, 1]));
        assert!(!g.near_occupied([3, 3, 3]));
    }

    #[test]
    fn neighbours_respect_bounds() {
        assert_eq!(Face::NegX.neighbour::<4>([0, 1, 1]), None);
        assert_eq!(Face::PosZ.neighbour::<4>([0, 1, 1]), Some([0, 1, 2]));
        assert_eq!(Face::PosZ.neighbour::<4>([0, 1, 3]), None);
    }
}
