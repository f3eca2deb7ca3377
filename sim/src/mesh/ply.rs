//! Stanford PLY, ASCII and binary (via `ply-rs`): `vertex` elements with `x y z`, `face`
//! elements with a `vertex_indices` (or `vertex_index`) list; polygons split as fans.

use hestia_core::Vec3;
use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property};

use super::{MeshError, MeshFormat, TriMesh, checked, fan, guard_panics};

fn err(message: impl std::fmt::Display) -> MeshError {
    MeshError::parse(MeshFormat::Ply, message)
}

/// `ply-rs` unwraps the element counts it parses; refuse counts that do not fit first.
fn check_header(bytes: &[u8]) -> Result<(), MeshError> {
    if !bytes.starts_with(b"ply") {
        return Err(err("does not start with \"ply\""));
    }
    for line in bytes.split(|&b| b == b'\n').take(10_000) {
        let line = String::from_utf8_lossy(line);
        let mut t = line.split_whitespace();
        match t.next() {
            Some("end_header") => return Ok(()),
            Some("element") => {
                let count = t.nth(1).unwrap_or("");
                if count.parse::<u64>().is_err() {
                    return Err(err(format!("bad element count {count:?}")));
                }
            }
            _ => {}
        }
    }
    Err(err("no end_header"))
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v as f64,
        Property::UChar(v) => v as f64,
        Property::Short(v) => v as f64,
        Property::UShort(v) => v as f64,
        Property::Int(v) => v as f64,
        Property::UInt(v) => v as f64,
        Property::Float(v) => v as f64,
        Property::Double(v) => v,
        _ => return None,
    })
}

/// A list of vertex indices; negative entries are mapped past any valid index.
fn index_list(p: &Property) -> Option<Vec<u64>> {
    fn signed<T: Copy + Into<i64>>(v: &[T]) -> Vec<u64> {
        v.iter()
            .map(|&x| u64::try_from(x.into()).unwrap_or(u64::MAX))
            .collect()
    }
    Some(match p {
        Property::ListChar(v) => signed(v),
        Property::ListUChar(v) => v.iter().map(|&x| x as u64).collect(),
        Property::ListShort(v) => signed(v),
        Property::ListUShort(v) => v.iter().map(|&x| x as u64).collect(),
        Property::ListInt(v) => signed(v),
        Property::ListUInt(v) => v.iter().map(|&x| x as u64).collect(),
        _ => return None,
    })
}

/// Parses PLY bytes.
pub fn from_bytes(bytes: &[u8]) -> Result<TriMesh, MeshError> {
    check_header(bytes)?;
    let ply = guard_panics(MeshFormat::Ply, || {
        Parser::<DefaultElement>::new()
            .read_ply(&mut &bytes[..])
            .map_err(err)
    })?;
    let vertex_elems = ply
        .payload
        .get("vertex")
        .ok_or_else(|| err("no vertex element"))?;
    let mut vertices = Vec::with_capacity(vertex_elems.len());
    for (i, v) in vertex_elems.iter().enumerate() {
        let mut c = [0f32; 3];
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            c[k] = v
                .get(*name)
                .and_then(scalar)
                .ok_or_else(|| err(format!("vertex {i} has no scalar {name}")))?
                as f32;
        }
        vertices.push(Vec3::new(c[0], c[1], c[2]));
    }
    let mut raw = Vec::new();
    for (i, f) in ply
        .payload
        .get("face")
        .map(Vec::as_slice)
        .unwrap_or(&[])
        .iter()
        .enumerate()
    {
        let list = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(index_list)
            .ok_or_else(|| err(format!("face {i} has no integer vertex_indices list")))?;
        raw.extend(fan(&list));
    }
    checked(vertices, raw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshErrorKind;

    const ASCII: &str = "ply\nformat ascii 1.0\ncomment test\nelement vertex 4\nproperty float x\n\
        property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n\
        end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";

    fn binary(index_name: &str, truncate: usize) -> Vec<u8> {
        let mut b = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\n\
             property double y\nproperty double z\nelement face 1\n\
             property list uchar uint {index_name}\nend_header\n"
        )
        .into_bytes();
        for v in [[0.0f64, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 3.0]] {
            for c in v {
                b.extend(c.to_le_bytes());
            }
        }
        b.push(3);
        for i in [0u32, 1, 2] {
            b.extend(i.to_le_bytes());
        }
        b.truncate(b.len() - truncate);
        b
    }

    #[test]
    fn ascii_quad_is_a_fan() {
        let m = from_bytes(ASCII.as_bytes()).unwrap();
        assert_eq!(m.len(), 2);
        assert!((m.area() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn binary_double_with_either_index_name() {
        for name in ["vertex_indices", "vertex_index"] {
            let m = from_bytes(&binary(name, 0)).unwrap();
            assert_eq!(m.len(), 1);
            assert!((m.area() - 3.0).abs() < 1e-6);
        }
    }

    #[test]
    fn malformed_truncated_and_empty_are_errors() {
        assert!(from_bytes(b"").is_err());
        assert!(
            from_bytes(
                b"ply\nformat ascii 1.0\nelement vertex 99999999999999999999999\nend_header\n"
            )
            .is_err()
        );
        assert!(from_bytes(ASCII.replace("1 1 0", "1 one 0").as_bytes()).is_err());
        assert!(from_bytes(&binary("vertex_indices", 5)).is_err());
        assert!(from_bytes(ASCII.replace("4 0 1 2 3", "4 0 1 2 8").as_bytes()).is_err());
        let no_faces = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                        property float z\nend_header\n0 0 0\n";
        assert!(matches!(
            from_bytes(no_faces.as_bytes()).unwrap_err().reason,
            MeshErrorKind::NoTriangles
        ));
    }
}
