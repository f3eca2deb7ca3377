//! Triangle meshes: the one geometry type the simulator works with.
//!
//! Loaders (one module per format) produce a [`TriMesh`] in the file's own axes; the
//! normalisation step converts to the world's z-up frame, scales and places it.

pub mod gltf;
pub mod obj;
pub mod off;
pub mod ply;
pub mod stl;

use std::fmt;
use std::path::{Path, PathBuf};

use hestia_core::Vec3;
use thiserror::Error;

/// The file label used for meshes parsed from memory.
pub const MEMORY: &str = "<memory>";

/// A mesh that could not be loaded: which file, and why.
#[derive(Debug, Error)]
#[error("mesh {}: {reason}", file.display())]
pub struct MeshError {
    /// The file (or [`MEMORY`] for in-memory data).
    pub file: PathBuf,
    /// What went wrong.
    pub reason: MeshErrorKind,
}

/// Why a mesh was refused.
#[derive(Debug, Error)]
pub enum MeshErrorKind {
    /// The file could not be read.
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    /// The extension names no format this crate reads.
    #[error("unknown mesh extension {0:?} (expected obj, gltf, glb, stl, ply or off)")]
    UnknownExtension(String),
    /// The data does not parse as the format.
    #[error("{format} does not parse: {message}")]
    Parse {
        /// The format that was tried.
        format: MeshFormat,
        /// The parser's words.
        message: String,
    },
    /// A triangle names a vertex that does not exist.
    #[error("triangle {triangle} uses vertex {index} but there are {vertices} vertices")]
    IndexOutOfRange {
        /// Triangle number (after triangulation).
        triangle: usize,
        /// The bad index.
        index: u64,
        /// Number of vertices.
        vertices: usize,
    },
    /// A vertex used by a triangle is NaN or infinite.
    #[error("vertex {0} is not finite")]
    NonFinite(usize),
    /// Nothing to draw: no (non-degenerate) triangle.
    #[error("holds no triangles")]
    NoTriangles,
}

impl MeshError {
    /// An error for in-memory data.
    pub fn memory(reason: MeshErrorKind) -> Self {
        Self {
            file: PathBuf::from(MEMORY),
            reason,
        }
    }

    /// A parse error for in-memory data.
    pub fn parse(format: MeshFormat, message: impl fmt::Display) -> Self {
        Self::memory(MeshErrorKind::Parse {
            format,
            message: message.to_string(),
        })
    }

    /// The same error, naming `file`.
    pub fn in_file(mut self, file: &Path) -> Self {
        self.file = file.to_path_buf();
        self
    }
}

/// The mesh file formats this crate reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MeshFormat {
    /// Wavefront OBJ.
    Obj,
    /// glTF 2.0, JSON (`.gltf`) or binary (`.glb`).
    Gltf,
    /// STL, binary or ASCII.
    Stl,
    /// Stanford PLY, ASCII or binary.
    Ply,
    /// Object File Format.
    Off,
}

impl fmt::Display for MeshFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Obj => "OBJ",
            Self::Gltf => "glTF",
            Self::Stl => "STL",
            Self::Ply => "PLY",
            Self::Off => "OFF",
        })
    }
}

impl MeshFormat {
    /// The format a file extension names (case-insensitive), if any.
    pub fn from_extension(ext: &str) -> Option<Self> {
        match ext.to_ascii_lowercase().as_str() {
            "obj" => Some(Self::Obj),
            "gltf" | "glb" => Some(Self::Gltf),
            "stl" => Some(Self::Stl),
            "ply" => Some(Self::Ply),
            "off" => Some(Self::Off),
            _ => None,
        }
    }

    /// The format of `path`, from its extension.
    pub fn from_path(path: &Path) -> Option<Self> {
        path.extension()
            .and_then(|e| e.to_str())
            .and_then(Self::from_extension)
    }

    /// The up axis a file of this format has when nobody says otherwise: glTF is Y-up by
    /// its specification, everything else is taken as Z-up.
    pub fn default_up(self) -> UpAxis {
        match self {
            Self::Gltf => UpAxis::Y,
            _ => UpAxis::Z,
        }
    }
}

/// Which file axis points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum UpAxis {
    /// Y up (glTF, most modelling tools).
    Y,
    /// Z up (the world frame).
    #[default]
    Z,
}

impl UpAxis {
    /// Parses `y` / `z` (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "y" => Some(Self::Y),
            "z" => Some(Self::Z),
            _ => None,
        }
    }

    /// `y` or `z`, as [`UpAxis::parse`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Y => "y",
            Self::Z => "z",
        }
    }

    /// A point of a file with this up axis, in the z-up world frame. Y-up converts as the
    /// reference does (`z = y, y = -z`), a rotation about x, so winding is kept.
    pub fn to_z_up(self, v: Vec3) -> Vec3 {
        match self {
            Self::Y => Vec3::new(v.x, -v.z, v.y),
            Self::Z => v,
        }
    }
}

impl fmt::Display for UpAxis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Y => "y",
            Self::Z => "z",
        })
    }
}

/// Loads a mesh file, choosing the format by extension (case-insensitive). The mesh is in
/// the file's own axes; see [`MeshFormat::default_up`] and [`UpAxis::to_z_up`].
pub fn load_mesh(path: &Path) -> Result<TriMesh, MeshError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let Some(format) = MeshFormat::from_extension(ext) else {
        return Err(
            MeshError::memory(MeshErrorKind::UnknownExtension(ext.to_string())).in_file(path),
        );
    };
    let bytes = std::fs::read(path).map_err(|e| MeshError::memory(e.into()).in_file(path))?;
    let mesh = match format {
        MeshFormat::Obj => obj::from_bytes(&bytes),
        MeshFormat::Gltf => gltf::from_slice(&bytes, path.parent()).map(|(m, _)| m),
        MeshFormat::Stl => stl::from_bytes(&bytes),
        MeshFormat::Ply => ply::from_bytes(&bytes),
        MeshFormat::Off => off::from_bytes(&bytes),
    };
    mesh.map_err(|e| e.in_file(path))
}

/// Runs a third-party reader of `format` over untrusted bytes, a panic inside it becoming
/// the file's parse error: gltf-json 1.4 and ply-rs 0.1 both panic on some malformed
/// files (fuzzing finds, kept in `tests/fuzz/regressions/`).
pub(crate) fn guard_panics<T>(
    format: MeshFormat,
    read: impl FnOnce() -> Result<T, MeshError>,
) -> Result<T, MeshError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "the reader panicked".into());
        Err(MeshError::parse(format, format!("malformed file ({what})")))
    })
}

/// Builds a checked mesh from raw loader output: every index in range, every used vertex
/// finite, degenerate triangles (repeated corner or zero area) dropped, at least one left.
pub(crate) fn checked(
    vertices: Vec<Vec3>,
    raw: impl IntoIterator<Item = [u64; 3]>,
) -> Result<TriMesh, MeshError> {
    let n = vertices.len();
    let mut triangles = Vec::new();
    for (t, tri) in raw.into_iter().enumerate() {
        for &index in &tri {
            if index >= n as u64 {
                return Err(MeshError::memory(MeshErrorKind::IndexOutOfRange {
                    triangle: t,
                    index,
                    vertices: n,
                }));
            }
            if !vertices[index as usize].iter().all(|c| c.is_finite()) {
                return Err(MeshError::memory(MeshErrorKind::NonFinite(index as usize)));
            }
        }
        let [a, b, c] = tri.map(|i| i as u32);
        if a == b || b == c || a == c {
            continue;
        }
        let (pa, pb, pc) = (
            vertices[a as usize],
            vertices[b as usize],
            vertices[c as usize],
        );
        if (pb - pa).cross(&(pc - pa)).norm_squared() == 0.0 {
            continue;
        }
        triangles.push([a, b, c]);
    }
    if triangles.is_empty() {
        return Err(MeshError::memory(MeshErrorKind::NoTriangles));
    }
    Ok(TriMesh {
        vertices,
        triangles,
    })
}

/// Splits a polygon into a triangle fan around its first corner.
pub(crate) fn fan(poly: &[u64]) -> impl Iterator<Item = [u64; 3]> + '_ {
    (1..poly.len().saturating_sub(1)).map(move |i| [poly[0], poly[i], poly[i + 1]])
}

/// An indexed triangle soup. Never assumed watertight, manifold or connected.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (metres, once placed; world frame ENU, z up).
    pub vertices: Vec<Vec3>,
    /// Triangles as indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The triangles a renderer can draw: valid indices and finite vertices only.
    pub fn drawable_triangles(&self) -> Vec<[u32; 3]> {
        let nv = self.vertices.len();
        let ok =
            |i: u32| (i as usize) < nv && self.vertices[i as usize].iter().all(|c| c.is_finite());
        self.triangles
            .iter()
            .copied()
            .filter(|t| t.iter().all(|&i| ok(i)))
            .collect()
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// Whether the mesh holds no triangle.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// The three corners of triangle `i`.
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[i];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Axis-aligned bounds `(min, max)` of the vertices used by triangles, or `None` when empty.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self
            .triangles
            .iter()
            .flatten()
            .map(|&i| self.vertices[i as usize]);
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), v| (lo.inf(&v), hi.sup(&v))))
    }

    /// Appends another mesh (multi-part models, procedural unions).
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// Applies `f` to every vertex.
    pub fn map_vertices(&mut self, f: impl Fn(Vec3) -> Vec3) {
        for v in &mut self.vertices {
            *v = f(*v);
        }
    }

    /// Converts from a file's axes to the z-up world frame.
    pub fn to_z_up(&mut self, up: UpAxis) {
        self.map_vertices(|v| up.to_z_up(v));
    }

    /// Unit normal of triangle `i` (right-hand rule), or zero for a degenerate triangle.
    pub fn normal(&self, i: usize) -> Vec3 {
        let [a, b, c] = self.triangle(i);
        (b - a)
            .cross(&(c - a))
            .try_normalize(0.0)
            .unwrap_or_else(Vec3::zeros)
    }

    /// Total surface area.
    pub fn area(&self) -> f32 {
        (0..self.len())
            .map(|i| {
                let [a, b, c] = self.triangle(i);
                (b - a).cross(&(c - a)).norm() * 0.5
            })
            .sum()
    }

    /// `n` points drawn uniformly by area over the triangles (a triangle by its share of
    /// the area, then a uniform point in it), from a ChaCha8 stream seeded with `seed`:
    /// the same mesh and seed give the same points. Empty when `n` is 0 or the mesh has
    /// no area.
    pub fn sample_area(&self, n: usize, seed: u64) -> Vec<Vec3> {
        use rand::{Rng, SeedableRng};
        if n == 0 || self.is_empty() {
            return Vec::new();
        }
        let mut cdf = Vec::with_capacity(self.len());
        let mut total = 0.0f64;
        for t in 0..self.len() {
            let [a, b, c] = self.triangle(t);
            total += f64::from((b - a).cross(&(c - a)).norm() * 0.5);
            cdf.push(total);
        }
        if total <= 0.0 || !total.is_finite() {
            return Vec::new();
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let r = rng.random::<f64>() * total;
                let t = cdf.partition_point(|&c| c <= r).min(self.len() - 1);
                let [a, b, c] = self.triangle(t);
                let (mut u, mut v) = (rng.random::<f32>(), rng.random::<f32>());
                if u + v > 1.0 {
                    u = 1.0 - u;
                    v = 1.0 - v;
                }
                a + (b - a) * u + (c - a) * v
            })
            .collect()
    }

    /// An axis-aligned box `[min, max]` as 12 outward-facing triangles (tests, procedural scenes).
    pub fn cuboid(min: Vec3, max: Vec3) -> TriMesh {
        let v = |x: bool, y: bool, z: bool| {
            Vec3::new(
                if x { max.x } else { min.x },
                if y { max.y } else { min.y },
                if z { max.z } else { min.z },
            )
        };
        let vertices = vec![
            v(false, false, false),
            v(true, false, false),
            v(true, true, false),
            v(false, true, false),
            v(false, false, true),
            v(true, false, true),
            v(true, true, true),
            v(false, true, true),
        ];
        let triangles = vec![
            [0, 2, 1],
            [0, 3, 2], // bottom
            [4, 5, 6],
            [4, 6, 7], // top
            [0, 1, 5],
            [0, 5, 4], // -y
            [2, 3, 7],
            [2, 7, 6], // +y
            [1, 2, 6],
            [1, 6, 5], // +x
            [3, 0, 4],
            [3, 4, 7], // -x
        ];
        TriMesh {
            vertices,
            triangles,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_bounds_and_area() {
        let m = TriMesh::cuboid(Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(m.len(), 12);
        assert_eq!(m.bounds(), Some((Vec3::zeros(), Vec3::new(1.0, 2.0, 3.0))));
        assert!((m.area() - 22.0).abs() < 1e-5);
    }
}
