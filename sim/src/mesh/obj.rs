//! Wavefront OBJ: every object and group merged into one mesh, polygons triangulated.
//!
//! Materials are never read: the simulator shades every surface the same, and a missing
//! `.mtl` file is common in downloaded models.

use std::io::BufRead;

use hestia_core::Vec3;

use super::{MeshError, MeshFormat, TriMesh, checked};

/// Parses OBJ text.
pub fn from_reader(mut reader: impl BufRead) -> Result<TriMesh, MeshError> {
    let options = tobj::LoadOptions {
        single_index: false,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| MeshError::parse(MeshFormat::Obj, e))?;
    let mut vertices = Vec::new();
    let mut raw = Vec::new();
    for model in &models {
        let m = &model.mesh;
        let base = vertices.len() as u64;
        vertices.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0], p[1], p[2])),
        );
        raw.extend(
            m.indices
                .chunks_exact(3)
                .map(|t| [base + t[0] as u64, base + t[1] as u64, base + t[2] as u64]),
        );
    }
    checked(vertices, raw)
}

/// Parses OBJ bytes.
pub fn from_bytes(bytes: &[u8]) -> Result<TriMesh, MeshError> {
    from_reader(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshErrorKind;

    #[test]
    fn merges_objects_and_triangulates_quads() {
        let text = "mtllib missing.mtl\no a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n\
                    g b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 5 6 7\nf -3 -2 -1\n";
        let m = from_bytes(text.as_bytes()).unwrap();
        // quad -> 2, triangle -> 1, the repeated triangle (relative indices) -> 1
        assert_eq!(m.len(), 4);
        let (lo, hi) = m.bounds().unwrap();
        assert_eq!(lo, Vec3::zeros());
        assert_eq!(hi, Vec3::new(1.0, 1.0, 1.0));
        assert!((m.area() - 2.0).abs() < 1e-6);
    }

    #[test]
    fn malformed_empty_and_bad_index_are_errors() {
        assert!(matches!(
            from_bytes(b"v 0 0 zero\nf 1 2 3\n").unwrap_err().reason,
            MeshErrorKind::Parse { .. }
        ));
        assert!(matches!(
            from_bytes(b"").unwrap_err().reason,
            MeshErrorKind::NoTriangles
        ));
        assert!(from_bytes(b"v 0 0 0\nv 1 0 0\nf 1 2 9\n").is_err());
        assert!(matches!(
            from_bytes(b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
                .unwrap_err()
                .reason,
            MeshErrorKind::NonFinite(2) | MeshErrorKind::Parse { .. }
        ));
    }
}
