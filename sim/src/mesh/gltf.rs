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
    buffers: &'a [Vec<u8>],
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
                let reader = prim.reader(|b| self.buffers.get(b.index()).map(Vec::as_slice));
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
    let buffers = load_buffers(&document, base, blob)?;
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

/// The bytes of every buffer: the GLB blob, a `data:` URI (base64), or a file relative
/// to `base`. gltf's own `import_buffers` would do this too, but its `import` feature
/// brings two image decoders (a minute of every cold build) for textures never read.
fn load_buffers(
    doc: &Document,
    base: Option<&Path>,
    mut blob: Option<Vec<u8>>,
) -> Result<Vec<Vec<u8>>, MeshError> {
    doc.buffers()
        .map(|b| {
            let data = match b.source() {
                ::gltf::buffer::Source::Bin => blob
                    .take()
                    .ok_or_else(|| err(format!("buffer {}: no GLB binary chunk", b.index())))?,
                ::gltf::buffer::Source::Uri(uri) => read_uri(uri, base)
                    .map_err(|e| err(format!("buffer {} ({}): {e}", b.index(), short(uri))))?,
            };
            if data.len() < b.length() {
                return Err(err(format!(
                    "buffer {} holds {} bytes, declares {}",
                    b.index(),
                    data.len(),
                    b.length()
                )));
            }
            Ok(data)
        })
        .collect()
}

/// A URI as an error shows it: data URIs run to megabytes. Cut on a character boundary
/// (a file name may be any UTF-8).
fn short(uri: &str) -> &str {
    let mut end = uri.len().min(48);
    while !uri.is_char_boundary(end) {
        end -= 1;
    }
    &uri[..end]
}

fn read_uri(uri: &str, base: Option<&Path>) -> Result<Vec<u8>, String> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, data) = rest
            .split_once(";base64,")
            .ok_or("a data URI that is not base64")?;
        return decode_base64(data).ok_or_else(|| "bad base64".into());
    }
    let path = match uri
        .strip_prefix("file://")
        .or_else(|| uri.strip_prefix("file:"))
    {
        Some(p) => p.to_owned(),
        None if uri.contains(':') => return Err("an unsupported URI scheme".into()),
        None => percent_decode(uri).ok_or("a bad percent-encoding")?,
    };
    let base = base.ok_or("an external file, and no folder to find it in")?;
    std::fs::read(base.join(path)).map_err(|e| e.to_string())
}

/// `%XX` escapes decoded (URIs name files with spaces as `%20`); `None` when malformed
/// or not UTF-8.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// Standard base64 with optional `=` padding (RFC 4648); `None` on any other byte.
fn decode_base64(s: &str) -> Option<Vec<u8>> {
    let s = s.trim_end_matches('=').as_bytes();
    let mut out = Vec::with_capacity(s.len() / 4 * 3 + 2);
    let (mut acc, mut bits) = (0u32, 0u32);
    for &c in s {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        };
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshErrorKind;

    #[test]
    fn errors_show_the_start_of_a_uri_cut_on_a_character_boundary() {
        assert_eq!(short("mesh.bin"), "mesh.bin");
        let long = format!("data:application/octet-stream;base64,{}", "A".repeat(1000));
        assert_eq!(short(&long), &long[..48]);
        // 47 ASCII bytes, then a two-byte character across the 48-byte cut.
        let name = format!("{}é.bin", "b".repeat(47));
        assert_eq!(short(&name), "b".repeat(47));
    }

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
    fn buffer_uris_decode() {
        for data in [
            &b""[..],
            b"a",
            b"ab",
            b"abc",
            b"abcd",
            &[0, 255, 128, 7, 64],
        ] {
            assert_eq!(
                decode_base64(&base64(data)).as_deref(),
                Some(data),
                "{data:?}"
            );
        }
        assert_eq!(decode_base64("YW*j"), None);
        assert_eq!(
            percent_decode("my%20mesh.bin").as_deref(),
            Some("my mesh.bin")
        );
        for bad in ["%2", "%zz", "%ff"] {
            assert_eq!(percent_decode(bad), None, "{bad}");
        }
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("my mesh.bin"), b"xyz").unwrap();
        assert_eq!(read_uri("my%20mesh.bin", Some(dir.path())).unwrap(), b"xyz");
        assert!(read_uri("my%20mesh.bin", None).is_err(), "no base folder");
        assert!(read_uri("https://example.com/a.bin", Some(dir.path())).is_err());
        assert!(read_uri("data:application/octet-stream,abc", None).is_err());
    }

    #[test]
    fn external_buffer_file_resolves_against_the_folder() {
        let gltf = doc(4, true);
        let uri_at = gltf.find("data:").unwrap();
        let uri_end = uri_at + gltf[uri_at..].find('"').unwrap();
        let data = decode_base64(gltf[uri_at..uri_end].split_once(",").unwrap().1).unwrap();
        let external = format!("{}tri%20angle.bin{}", &gltf[..uri_at], &gltf[uri_end..]);
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("tri angle.bin"), data).unwrap();
        assert_eq!(
            from_slice(external.as_bytes(), Some(dir.path()))
                .unwrap()
                .0
                .len(),
            1
        );
        let e = from_slice(external.as_bytes(), None).unwrap_err();
        assert!(e.to_string().contains("no folder"), "{e}");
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
