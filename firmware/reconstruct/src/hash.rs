//! A fast hasher for integer cell keys: the cloud and the TSDF look a key up per pixel,
//! and SipHash (the default, built against flooding by untrusted keys) was most of that
//! cost. Keys here come from our own arithmetic, so flooding is not a concern.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// Multiply-rotate mixing of each written word (FxHash's scheme).
#[derive(Debug, Default, Clone, Copy)]
pub struct CellHasher(u64);

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        // A key's three i32s arrive here as one 12-byte slice.
        for c in bytes.chunks(4) {
            let mut w = [0u8; 4];
            w[..c.len()].copy_from_slice(c);
            self.write_u64(u64::from(u32::from_le_bytes(w)));
        }
    }

    fn write_i32(&mut self, i: i32) {
        self.write_u64(i as u32 as u64);
    }

    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(SEED);
    }
}

/// A map keyed by integer cells.
pub type CellMap<V> = HashMap<[i32; 3], V, BuildHasherDefault<CellHasher>>;
/// A set of integer cells.
pub type CellSet = HashSet<[i32; 3], BuildHasherDefault<CellHasher>>;

/// The cell of side `size` that holds `p`.
pub fn cell_of(p: [f32; 3], size: f32) -> [i32; 3] {
    p.map(|c| (c / size).floor() as i32)
}
