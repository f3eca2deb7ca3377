//! Built-in seeded scenes, no files needed: houses like Houses3K and everyday objects.
//! They are the training distribution and the default scene. Same seed, same mesh (the
//! generators draw from `ChaCha8Rng`, whose stream is fixed across platforms and versions).
//! Output is z-up with the base near z = 0, at any scale: placement normalises it.

mod house;
mod object;
pub mod primitives;

use crate::mesh::TriMesh;

pub use house::house;
pub use object::object;

/// Which family a procedural scene comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// A house (storeys, footprints, roofs with eaves, porches, chimneys, balconies).
    House,
    /// An everyday object (unions of boxes, cylinders, spheres and tori).
    Object,
}

impl Kind {
    /// `house` or `object`.
    pub fn name(self) -> &'static str {
        match self {
            Self::House => "house",
            Self::Object => "object",
        }
    }

    /// Parses `house` / `object`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "house" => Some(Self::House),
            "object" => Some(Self::Object),
            _ => None,
        }
    }
}

/// The scene of `kind` for `seed`.
pub fn generate(kind: Kind, seed: u64) -> TriMesh {
    match kind {
        Kind::House => house(seed),
        Kind::Object => object(seed),
    }
}
