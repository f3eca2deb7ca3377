//! STL, binary and ASCII (via `stl_io`).
//!
//! `stl_io` decides ASCII by a leading `"solid "`; many binary exporters also start their
//! 80-byte header with "solid", and some ASCII files write a bare `solid` line. The size
//! rule of binary STL (84 + 50 bytes per triangle) settles it here before `stl_io` reads.

use std::io::Cursor;

use hestia_core::Vec3;

use super::{MeshError, MeshFormat, TriMesh, checked};

/// Whether `bytes` is laid out exactly as a binary STL.
fn is_binary(bytes: &[u8]) -> bool {
    if bytes.len() < 84 {
        return false;
    }
    let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    84 + 50 * count == bytes.len() as u64
}

/// Parses STL bytes, binary or ASCII.
pub fn from_bytes(bytes: &[u8]) -> Result<TriMesh, MeshError> {
    let looks_ascii = bytes.trim_ascii_start().starts_with(b"solid");
    let mut data = bytes.to_vec();
    if is_binary(bytes) {
        // Blank the header so `stl_io` cannot take it for ASCII.
        data[..80].fill(0);
    } else if looks_ascii {
        let start = bytes.len() - bytes.trim_ascii_start().len();
        data.drain(..start);
        if !data.starts_with(b"solid ") {
            data.splice(..5, b"solid ".iter().copied());
        }
    } else if bytes.len() < 84 {
        return Err(MeshError::parse(
            MeshFormat::Stl,
            "too short for binary STL and not ASCII STL",
        ));
    }
    let mesh = stl_io::read_stl(&mut Cursor::new(data))
        .map_err(|e| MeshError::parse(MeshFormat::Stl, e))?;
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| Vec3::new(v[0], v[1], v[2]))
        .collect();
    checked(
        vertices,
        mesh.faces.iter().map(|f| f.vertices.map(|i| i as u64)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshErrorKind;

    fn binary(header: &[u8], tris: &[[[f32; 3]; 3]]) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend((tris.len() as u32).to_le_bytes());
        for t in tris {
            b.extend([0u8; 12]);
            for v in t {
                for c in v {
                    b.extend(c.to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
        b
    }

    const TRIS: [[[f32; 3]; 3]; 2] = [
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
    ];

    #[test]
    fn binary_with_and_without_solid_header() {
        for header in [&b"exported"[..], &b"solid binary liar"[..]] {
            let m = from_bytes(&binary(header, &TRIS)).unwrap();
            assert_eq!(m.len(), 2);
            assert_eq!(m.vertices.len(), 4, "shared corners are merged");
            assert!((m.area() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn ascii_named_and_bare() {
        let body = "facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 2 0 0\n  vertex 0 2 0\n endloop\nendfacet\n";
        for head in ["solid part\n", "solid\n", "  solid x\n"] {
            let text = format!("{head}{body}endsolid\n");
            let m = from_bytes(text.as_bytes()).unwrap();
            assert_eq!(m.len(), 1);
            assert!((m.area() - 2.0).abs() < 1e-6);
        }
    }

    #[test]
    fn malformed_truncated_and_empty_are_errors() {
        assert!(from_bytes(b"solid x\nfacet normal 0 0 1\n outer loop\n vertex 0 0\n").is_err());
        let mut b = binary(b"", &TRIS);
        b.truncate(b.len() - 7);
        assert!(from_bytes(&b).is_err());
        assert!(from_bytes(b"").is_err());
        assert!(matches!(
            from_bytes(&binary(b"", &[])).unwrap_err().reason,
            MeshErrorKind::NoTriangles
        ));
        assert!(matches!(
            from_bytes(b"solid e\nendsolid e\n").unwrap_err().reason,
            MeshErrorKind::NoTriangles
        ));
    }
}
