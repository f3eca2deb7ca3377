//! Many walks stepped side by side: fusion's inner loop.
//!
//! One walk's step is a chain of compares and selects whose axis the branch predictor
//! cannot guess (it missed about every other step, most of fusion's time). [`LANES`]
//! walks in lanes step with no branch but "is any lane left", and the compiler
//! vectorises the lanes. Each lane steps exactly as [`Traversal`] does (the same
//! operations on the same values), so the voxels visited are the same (tested).

use super::Traversal;

/// Walks stepped side by side (two quads of lanes).
pub const LANES: usize = 8;

/// Walks queued until there are [`LANES`] of them, then stepped together, setting a bit
/// in every voxel they visit. Fusion's rays, whose order does not matter: the bits are
/// per frame, and a voxel marked twice is marked once.
#[derive(Debug, Clone)]
pub struct Bundle<const G: usize> {
    lanes: [Quad; 2],
    /// Lanes filled; the first walk queued, to fill the rest of a part-full bundle.
    len: usize,
    first: Traversal<G>,
}

impl<const G: usize> Default for Bundle<G> {
    fn default() -> Self {
        Self {
            lanes: [Quad::EMPTY; 2],
            len: 0,
            first: Traversal::empty(),
        }
    }
}

/// Four lanes, element by element. Plain arrays with one tiny function per operation:
/// LLVM packs each into one SSE2 or NEON instruction, with no `unsafe` and no
/// per-target code.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(16))]
struct U4([u32; 4]);

impl U4 {
    const fn splat(v: u32) -> Self {
        Self([v; 4])
    }
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(u32, u32) -> u32) -> Self {
        Self(core::array::from_fn(|i| f(self.0[i], o.0[i])))
    }
    #[inline(always)]
    fn and(self, o: Self) -> Self {
        self.zip(o, |a, b| a & b)
    }
    #[inline(always)]
    fn or(self, o: Self) -> Self {
        self.zip(o, |a, b| a | b)
    }
    /// `self & !o`.
    #[inline(always)]
    fn and_not(self, o: Self) -> Self {
        self.zip(o, |a, b| a & !b)
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, u32::wrapping_add)
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, u32::wrapping_sub)
    }
    /// All ones where `self` is 0, else 0.
    #[inline(always)]
    fn is_zero(self) -> Self {
        self.zip(self, |a, _| 0u32.wrapping_sub(u32::from(a == 0)))
    }
    /// `a` where the mask `self` is all ones, `b` where it is 0.
    #[inline(always)]
    fn select(self, a: Self, b: Self) -> Self {
        a.and(self).or(b.and_not(self))
    }
    #[inline(always)]
    fn any(self) -> bool {
        (self.0[0] | self.0[1] | self.0[2] | self.0[3]) != 0
    }
}

/// Four f32 lanes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(16))]
struct F4([f32; 4]);

impl F4 {
    /// All ones where `self <= o`, else 0 (false for a NaN, as `<=` is).
    #[inline(always)]
    fn le(self, o: Self) -> U4 {
        U4(core::array::from_fn(|i| {
            0u32.wrapping_sub(u32::from(self.0[i] <= o.0[i]))
        }))
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self(core::array::from_fn(|i| self.0[i] + o.0[i]))
    }
    #[inline(always)]
    fn bits(self) -> U4 {
        U4(self.0.map(f32::to_bits))
    }
    #[inline(always)]
    fn from_bits(u: U4) -> Self {
        Self(u.0.map(f32::from_bits))
    }
}

/// Four walks' state ([`Traversal`]'s fields, lane by lane).
#[derive(Debug, Clone, Copy)]
struct Quad {
    index: U4,
    stride: [U4; 3],
    room: U4,
    t: [F4; 3],
    dt: [F4; 3],
    t_end: F4,
    /// All ones while the lane's walk goes on.
    live: U4,
    /// 1 in lanes holding a walk of their own (the others repeat one, uncounted).
    own: U4,
}

impl Quad {
    const EMPTY: Self = Self {
        index: U4::splat(0),
        stride: [U4::splat(0); 3],
        room: U4::splat(0),
        t: [F4([0.0; 4]); 3],
        dt: [F4([0.0; 4]); 3],
        t_end: F4([0.0; 4]),
        live: U4::splat(!0),
        own: U4::splat(0),
    };

    /// Puts walk `w` (one that visits something) in lane `l`; `own`: 1, or 0 for a lane
    /// that repeats another's walk.
    #[inline(always)]
    fn set<const G: usize>(&mut self, l: usize, w: &Traversal<G>, own: u32) {
        // Flat indices and strides of a grid of at most 128^3 fit 32 bits.
        self.index.0[l] = w.index as u32;
        for ax in 0..3 {
            self.stride[ax].0[l] = w.stride[ax] as u32;
            self.t[ax].0[l] = w.t[ax];
            self.dt[ax].0[l] = w.dt[ax];
        }
        self.room.0[l] = w.room;
        self.t_end.0[l] = w.t_end;
        self.live.0[l] = !0;
        self.own.0[l] = own;
    }

    /// Moves every live lane to its next voxel: [`Traversal::advance`] with masks for
    /// branches. `false` when no lane is left.
    #[inline(always)]
    fn step(&mut self) -> bool {
        let [tx, ty, tz] = self.t;
        let mx = tx.le(ty).and(tx.le(tz));
        let my = ty.le(tz).and_not(mx);
        let mz = U4::splat(!0).and_not(mx.or(my));
        let pick = |v: [U4; 3]| v[0].and(mx).or(v[1].and(my)).or(v[2].and(mz));
        let t = F4::from_bits(pick(self.t.map(F4::bits)));
        let dt = F4::from_bits(pick(self.dt.map(F4::bits)));
        let stride = pick(self.stride);
        // `!(t >= t_end)`, as the scalar walk tests it.
        let go = self.live.and_not(self.t_end.le(t));
        let next = t.add(dt).bits();
        let room = self.room.sub(
            mx.and(U4::splat(1))
                .or(my.and(U4::splat(1 << 8)))
                .or(mz.and(U4::splat(1 << 16))),
        );
        let moved = go.and(room.and(U4::splat(0x0080_8080)).is_zero());
        for (t, m) in self.t.iter_mut().zip([mx, my, mz]) {
            *t = F4::from_bits(go.and(m).select(next, t.bits()));
        }
        self.room = go.select(room, self.room);
        self.index = self.index.add(stride.and(moved));
        self.live = moved;
        moved.any()
    }
}

impl<const G: usize> Bundle<G> {
    /// Queues `walk`. When the bundle fills, walks everything queued, setting `bit` in
    /// `flags[i]` for every flat index `i` visited; returns the voxels visited then (as
    /// many as [`Traversal::for_each_index`] would visit), else 0.
    ///
    /// # Panics
    ///
    /// If `flags` is shorter than `G^3` (a bug: it is the grid's).
    #[inline]
    pub fn push(&mut self, walk: Traversal<G>, flags: &mut [u8], bit: u8) -> u32 {
        if walk.done {
            return 0;
        }
        if self.len == 0 {
            self.first = walk.clone();
        }
        self.lanes[self.len / 4].set(self.len % 4, &walk, 1);
        self.len += 1;
        if self.len == LANES {
            self.flush(flags, bit)
        } else {
            0
        }
    }

    /// Walks whatever is queued (see [`Bundle::push`]) and empties the queue.
    pub fn flush(&mut self, flags: &mut [u8], bit: u8) -> u32 {
        let n = core::mem::take(&mut self.len);
        if n == 0 {
            return 0;
        }
        // The empty lanes repeat the first walk: they mark voxels marked anyway.
        for lane in n..LANES {
            self.lanes[lane / 4].set(lane % 4, &self.first, 0);
        }
        let flags = &mut flags[..G * G * G];
        let mut visits = 0u32;
        walk::<G>(&mut self.lanes, |_, q| {
            for l in 0..4 {
                // A lane that has finished still holds the last voxel it visited: marked
                // again, without a branch.
                flags[q.index.0[l] as usize] |= bit;
            }
            visits += q.own.and(q.live).0.iter().sum::<u32>();
        });
        visits
    }
}

/// Steps both quads until no lane is left, calling `visit` with each quad (and its
/// number) at every voxel, before each step. Every walk is bounded by the same count of
/// visits (`Traversal::remaining`).
#[inline(always)]
fn walk<const G: usize>(quads: &mut [Quad; 2], mut visit: impl FnMut(usize, &mut Quad)) {
    for _ in 0..3 * G + 1 {
        for (q, quad) in quads.iter_mut().enumerate() {
            visit(q, quad);
        }
        let [a, b] = quads;
        if !(a.step() | b.step()) {
            break;
        }
    }
}

/// For each of up to [`LANES`] walks, the first flat index at which `stop` holds
/// (`None`: the walk ended first), as [`Traversal::find_index`] finds it; `stop` must be
/// pure (it may be asked twice about a voxel). The planners' rays, which stop at the
/// first voxel that blocks them.
pub fn find_each<const G: usize>(
    walks: &[Traversal<G>],
    mut stop: impl FnMut(usize) -> bool,
) -> [Option<usize>; LANES] {
    let mut found = [None; LANES];
    let Some(mut quads) = quads(walks) else {
        return found;
    };
    walk::<G>(&mut quads, |q, quad| {
        for l in 0..4 {
            let i = quad.index.0[l] as usize;
            if quad.live.0[l] != 0 && stop(i) {
                quad.live.0[l] = 0;
                if quad.own.0[l] != 0 {
                    found[4 * q + l] = Some(i);
                }
            }
        }
    });
    found
}

/// The lanes of up to [`LANES`] walks, walk `l` in lane `l` (`None` when none visits
/// anything). A lane with no walk of its own repeats one that has.
fn quads<const G: usize>(walks: &[Traversal<G>]) -> Option<[Quad; 2]> {
    let walks = &walks[..walks.len().min(LANES)];
    let first = walks.iter().find(|w| !w.done)?;
    let mut quads = [Quad::EMPTY; 2];
    for lane in 0..LANES {
        let (w, own) = match walks.get(lane) {
            Some(w) if !w.done => (w, 1),
            _ => (first, 0),
        };
        quads[lane / 4].set(lane % 4, w, own);
    }
    Some(quads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dda::Origin;
    use crate::scene::Vec3;

    /// The bundle marks exactly the voxels the walks visit one by one, and counts the
    /// visits the same, whatever mix of walks it holds (empty ones, a part-filled last
    /// bundle, walks from outside the grid and along boundaries).
    #[test]
    fn a_bundle_marks_what_its_walks_visit() {
        const G: usize = 20;
        let mut rng = crate::rng::SplitMix64::new(3);
        for case in 0..400 {
            let mut a = Vec3::new(
                rng.range(-4.0, 24.0),
                rng.range(-4.0, 24.0),
                rng.range(-4.0, 24.0),
            );
            if case % 3 == 0 {
                a.x = libm::floorf(a.x);
            }
            let origin = Origin::new::<G>(&a);
            let (mut want, mut got) = ([0u8; G * G * G], [0u8; G * G * G]);
            let (mut want_visits, mut got_visits) = (0, 0);
            let mut bundle = Bundle::<G>::default();
            for ray in 0..(case % 37) {
                let mut b = Vec3::new(
                    rng.range(-30.0, 50.0),
                    rng.range(-30.0, 50.0),
                    rng.range(-30.0, 50.0),
                );
                if ray % 5 == 0 {
                    b.z = a.z;
                }
                if ray % 7 == 0 {
                    b = a; // an empty walk
                }
                origin.to::<G>(&b).for_each_index(|i| {
                    want[i] |= 4;
                    want_visits += 1;
                });
                got_visits += bundle.push(origin.to::<G>(&b), &mut got, 4);
            }
            got_visits += bundle.flush(&mut got, 4);
            assert_eq!(got_visits, want_visits, "case {case}");
            assert!(got == want, "case {case}: different voxels marked");
        }
    }

    /// Each walk of a bundle stops where it would stop alone.
    #[test]
    fn find_each_stops_each_walk_where_it_stops_alone() {
        const G: usize = 20;
        let mut rng = crate::rng::SplitMix64::new(9);
        let mut blocked = [false; G * G * G];
        for b in &mut blocked {
            *b = rng.range(0.0, 1.0) < 0.04;
        }
        let mut point =
            |lo: f32, hi: f32| Vec3::new(rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi));
        for case in 0..300 {
            let origin = Origin::new::<G>(&point(-4.0, 24.0));
            let walks: heapless::Vec<Traversal<G>, LANES> = (0..1 + case % LANES)
                .map(|_| origin.to::<G>(&point(-30.0, 50.0)))
                .collect();
            let want: [Option<usize>; LANES] = core::array::from_fn(|l| {
                walks
                    .get(l)
                    .and_then(|w| w.clone().find_index(|i| blocked[i]))
            });
            assert_eq!(find_each(&walks, |i| blocked[i]), want, "case {case}");
        }
    }
}
