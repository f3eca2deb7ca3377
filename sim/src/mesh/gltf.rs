//! glTF 2.0 (`.gltf` with external or embedded buffers, `.glb`): every triangle-list
//! primitive of every node of the default scene (all scenes when none is the default;
//! the root nodes when there is no scene), with the node transforms composed.
//!
//! Only positions and indices are read; images are never decoded. Primitives that are not
//! triangle lists, or whose positions are not plain `f32` triples (quantised, Draco), are
//! skipped and counted in [`GltfReport`].

use std::path::Path;

use ::gltf::accessor::{DataType, Dimensions};
use ::gltf::mesh::Mode;
use ::gltf::{Document, Node};
use hestia_core::Vec3;
use nalgebra::{Matrix4, Point3};

use super::{MeshError, MeshFormat, TriMesh, checked, guard_panics};

/// Node hierarchies deeper than this are taken as malformed (cycles).
const MAX_DEPTH: usize = 256;

/// What a glTF load left out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GltfReport {
    /// Primitives read.
    pub primitives: usize,
    /// Primitives skipped (not triangle lists, or positions not `f32` triples).
    pub skipped_primitives: usize,
}

fn err(message: impl std::fmt::Display) -> MeshError {
    MeshError::parse(MeshFormat::Gltf, message)
}

struct Collect<'a> {
    buffers: &'a [::gltf::buffer::Data],
    vertices: Vec<Vec3>,
    raw: Vec<[u64; 3]>,
    report: GltfReport,
}

impl Collect<'_> {
    fn node(
        &mut self,
        node: Node<'_>,
        parent: &Matrix4<f32>,
        depth: usize,
    ) -> Result<(), MeshError> {
        if depth > MAX_DEPTH {
            return Err(err("node hierarchy too deep (a cycle?)"));
        }
        let world = parent * Matrix4::from(node.transform().matrix());
        if let Some(mesh) = node.mesh() {
            // A mirroring transform turns the triangles inside out: swap two corners back.
            let mirrored = world.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
            for prim in mesh.primitives() {
                let positions_ok = prim.get(&::gltf::Semantic::Positions).is_some_and(|a| {
                    a.data_type() == DataType::F32
                        && a.dimensions() == Dimensions::Vec3
                        && a.sparse().is_none()
                });
                if prim.mode() != Mode::Triangles || !positions_ok {
                    self.report.skipped_primitives += 1;
                    continue;
                }
                let reader = prim.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
                let Some(positions) = reader.read_positions() else {
                    return Err(err(format!(
                        "mesh {}: positions outside their buffer",
                        mesh.index()
                    )));
                };
                let base = self.vertices.len() as u64;
                self.vertices.extend(positions.map(|p| {
                    let q = world.transform_point(&Point3::new(p[0], p[1], p[2]));
                    Vec3::new(q.x, q.y, q.z)
                }));
                let count = self.vertices.len() as u64 - base;
                let indices: Vec<u64> = match reader.read_indices() {
                    Some(ix) => ix.into_u32().map(|i| base + i as u64).collect(),
                    None => (base..base + count).collect(),
                };
                self.raw.extend(indices.chunks_exact(3).map(|t| {
                    if mirrored {
                        [t[0], t[2], t[1]]
                    } else {
                        [t[0], t[1], t[2]]
                    }
                }));
                self.report.primitives += 1;
            }
        }
        for child in node.children() {
            self.node(child, &world, depth + 1)?;
        }
        Ok(())
    }
}

fn roots(doc: &Document) -> Vec<Node<'_>> {
    if let Some(scene) = doc.default_scene() {
        return scene.nodes().collect();
    }
    if doc.scenes().len() > 0 {
        return doc.scenes().flat_map(|s| s.nodes()).collect();
    }
    let mut is_child = vec![false; doc.nodes().len()];
    for n in doc.nodes() {
        for c in n.children() {
            is_child[c.index()] = true;
        }
    }
    doc.nodes().filter(|n| !is_child[n.index()]).collect()
}

/// Parses glTF JSON or GLB bytes. `base` is the folder external buffer files are relative
/// to (`None`: only embedded buffers and the GLB blob resolve).
pub fn from_slice(bytes: &[u8], base: Option<&Path>) -> Result<(TriMesh, GltfReport), MeshError> {
    guard_panics(MeshFormat::Gltf, || parse(bytes, base))
}

fn parse(bytes: &[u8], base: Option<&Path>) -> Result<(TriMesh, GltfReport), MeshError> {
    let ::gltf::Gltf { document, blob } = ::gltf::Gltf::from_slice(bytes).map_err(err)?;
    let buffers = ::gltf::import_buffers(&document, base, blob).map_err(err)?;
    let mut c = Collect {
        buffers: &buffers,
        vertices: Vec::new(),
        raw: Vec::new(),
        report: GltfReport::default(),
    };
    for root in roots(&document) {
        c.node(root, &Matrix4::identity(), 0)?;
    }
    let Collect {
        vertices,
        raw,
        report,
        ..
    } = c;
    Ok((checked(vertices, raw)?, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshErrorKind;

    /// Standard base64 (the test writes its own data URI).
    fn base64(data: &[u8]) -> String {
        const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for ch in data.chunks(3) {
            let n = (ch[0] as u32) << 16
                | (*ch.get(1).unwrap_or(&0) as u32) << 8
                | *ch.get(2).unwrap_or(&0) as u32;
            for k in 0..4 {
                if k <= ch.len() {
                    s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
                } else {
                    s.push('=');
                }
            }
        }
        s
    }

    /// One triangle (0,0,0) (1,0,0) (0,1,0), drawn by a child node translated by (10,0,0)
    /// under a parent scaled by 2 (so the world corners are 2 * (p + (10,0,0))), plus a
    /// second scene with a point primitive.
    fn doc(mode: u32, default_scene: bool) -> String {
        let mut buf = Vec::new();
        for v in [0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
            buf.extend(v.to_le_bytes());
        }
        for i in [0u16, 1, 2] {
            buf.extend(i.to_le_bytes());
        }
        buf.extend([0u8; 2]);
        let scene = if default_scene { "\"scene\": 0," } else { "" };
        format!(
            r#"{{"asset": {{"version": "2.0"}}, {scene}
            "scenes": [{{"nodes": [0]}}, {{"nodes": [2]}}],
            "nodes": [{{"scale": [2, 2, 2], "children": [1]}}, {{"translation": [10, 0, 0], "mesh": 0}},
                      {{"mesh": 1}}],
            "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}, "indices": 1, "mode": {mode}}}]}},
                       {{"primitives": [{{"attributes": {{"POSITION": 0}}, "mode": 0}}]}}],
            "accessors": [
              {{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0,0,0], "max": [1,1,0]}},
              {{"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"}}],
            "bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 36}},
                            {{"buffer": 0, "byteOffset": 36, "byteLength": 6}}],
            "buffers": [{{"byteLength": {len}, "uri": "data:application/octet-stream;base64,{b64}"}}]}}"#,
            len = buf.len(),
            b64 = base64(&buf)
        )
    }

    #[test]
    fn node_transforms_are_composed() {
        let (m, report) = from_slice(doc(4, true).as_bytes(), None).unwrap();
        assert_eq!(m.len(), 1);
        assert_eq!(
            report,
            GltfReport {
                primitives: 1,
                skipped_primitives: 0
            }
        );
        let [a, b, c] = m.triangle(0);
        assert_eq!(a, Vec3::new(20.0, 0.0, 0.0));
        assert_eq!(b, Vec3::new(22.0, 0.0, 0.0));
        assert_eq!(c, Vec3::new(20.0, 2.0, 0.0));
        assert!(m.normal(0).z > 0.99);
    }

    #[test]
    fn all_scenes_without_default_and_other_modes_skipped() {
        let (m, report) = from_slice(doc(4, false).as_bytes(), None).unwrap();
        assert_eq!(m.len(), 1);
        assert_eq!(
            report.skipped_primitives, 1,
            "the point primitive of scene 1"
        );
        let e = from_slice(doc(1, true).as_bytes(), None).unwrap_err();
        assert!(matches!(e.reason, MeshErrorKind::NoTriangles), "{e}");
    }

    #[test]
    fn glb_container() {
        let json = doc(4, true).into_bytes();
        let pad = (4 - json.len() % 4) % 4;
        let json_len = json.len() + pad;
        let mut glb = Vec::new();
        glb.extend(b"glTF");
        glb.extend(2u32.to_le_bytes());
        glb.extend(((12 + 8 + json_len) as u32).to_le_bytes());
        glb.extend((json_len as u32).to_le_bytes());
        glb.extend(b"JSON");
        glb.extend(json);
        glb.extend(std::iter::repeat_n(b' ', pad));
        assert_eq!(from_slice(&glb, None).unwrap().0.len(), 1);
    }

    #[test]
    fn malformed_and_empty_are_errors() {
        assert!(from_slice(b"", None).is_err());
        assert!(from_slice(b"{\"asset\": ", None).is_err());
        assert!(from_slice(b"glTF\x02\x00\x00\x00garbage", None).is_err());
        let e = from_slice(br#"{"asset": {"version": "2.0"}}"#, None).unwrap_err();
        assert!(matches!(e.reason, MeshErrorKind::NoTriangles));
        // a buffer shorter than it claims
        let short = doc(4, true).replace("\"byteLength\": 44", "\"byteLength\": 4400");
        assert!(from_slice(short.as_bytes(), None).is_err());
    }
}
