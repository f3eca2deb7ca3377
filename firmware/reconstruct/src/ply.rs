//! Binary little-endian PLY: the cloud (`x y z nx ny nz` floats, `red green blue` the
//! gray intensity repeated, so every viewer shows it) and the mesh (`x y z` floats, faces
//! as `list uchar int vertex_indices`). [`read`] reads them back (and any PLY of
//! scalar and list properties, binary little-endian), for tests and tools.

use std::io::{self, BufRead, BufReader, Read, Write};

use thiserror::Error;

use crate::cloud::Point;
use crate::mesh::Mesh;

/// Why a PLY file could not be read.
#[derive(Debug, Error)]
pub enum PlyError {
    /// Reading failed.
    #[error("reading the PLY file: {0}")]
    Io(#[from] io::Error),
    /// The header is not one this reader reads.
    #[error("PLY header: {0}")]
    Header(String),
    /// The body ended early.
    #[error("the PLY body ends early, in element {0}")]
    Short(String),
}

fn header(w: &mut impl Write, elements: &[(&str, usize, &[&str])]) -> io::Result<()> {
    writeln!(w, "ply\nformat binary_little_endian 1.0")?;
    writeln!(
        w,
        "comment written by hestia-reconstruct; world frame ENU metres"
    )?;
    for (name, count, properties) in elements {
        writeln!(w, "element {name} {count}")?;
        for p in *properties {
            writeln!(w, "property {p}")?;
        }
    }
    writeln!(w, "end_header")
}

/// Writes `points` as a PLY cloud.
pub fn write_cloud(w: &mut impl Write, points: &[Point]) -> io::Result<()> {
    const PROPS: [&str; 9] = [
        "float x",
        "float y",
        "float z",
        "float nx",
        "float ny",
        "float nz",
        "uchar red",
        "uchar green",
        "uchar blue",
    ];
    header(w, &[("vertex", points.len(), &PROPS)])?;
    for p in points {
        for v in p.position.iter().chain(&p.normal) {
            w.write_all(&v.to_le_bytes())?;
        }
        w.write_all(&[p.gray; 3])?;
    }
    Ok(())
}

/// Writes `mesh` as a PLY mesh.
pub fn write_mesh(w: &mut impl Write, mesh: &Mesh) -> io::Result<()> {
    header(
        w,
        &[
            (
                "vertex",
                mesh.vertices.len(),
                &["float x", "float y", "float z"],
            ),
            (
                "face",
                mesh.triangles.len(),
                &["list uchar int vertex_indices"],
            ),
        ],
    )?;
    for v in &mesh.vertices {
        for c in v {
            w.write_all(&c.to_le_bytes())?;
        }
    }
    for t in &mesh.triangles {
        w.write_all(&[3])?;
        for i in t {
            w.write_all(&(*i as i32).to_le_bytes())?;
        }
    }
    Ok(())
}

/// A property's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    U8,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "uchar" | "uint8" => Self::U8,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn read(self, r: &mut impl Read) -> io::Result<f64> {
        let mut b = [0u8; 8];
        Ok(match self {
            Self::U8 => {
                r.read_exact(&mut b[..1])?;
                f64::from(b[0])
            }
            Self::I32 | Self::U32 | Self::F32 => {
                r.read_exact(&mut b[..4])?;
                let w = [b[0], b[1], b[2], b[3]];
                match self {
                    Self::I32 => f64::from(i32::from_le_bytes(w)),
                    Self::U32 => f64::from(u32::from_le_bytes(w)),
                    _ => f64::from(f32::from_le_bytes(w)),
                }
            }
            Self::F64 => {
                r.read_exact(&mut b)?;
                f64::from_le_bytes(b)
            }
        })
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

/// One element of a PLY file read back: per property name, its values (a list property
/// holds each row's values in turn).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Element {
    /// The element's name (`vertex`, `face`).
    pub name: String,
    /// Rows.
    pub count: usize,
    /// `(property, values)` in the header's order.
    pub columns: Vec<(String, Vec<f64>)>,
}

impl Element {
    /// The values of property `name`.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }
}

/// Reads a binary little-endian PLY file's elements.
pub fn read(r: impl Read) -> Result<Vec<Element>, PlyError> {
    let mut r = BufReader::new(r);
    let mut line = String::new();
    let mut next = |r: &mut BufReader<_>| -> Result<String, PlyError> {
        line.clear();
        if r.read_line(&mut line)? == 0 {
            return Err(PlyError::Header("no end_header".into()));
        }
        Ok(line.trim_end().to_string())
    };
    if next(&mut r)? != "ply" {
        return Err(PlyError::Header("not a PLY file".into()));
    }
    let mut elements: Vec<(Element, Vec<Property>)> = Vec::new();
    loop {
        let l = next(&mut r)?;
        let words: Vec<&str> = l.split_whitespace().collect();
        match words.as_slice() {
            ["format", "binary_little_endian", "1.0"] => {}
            ["format", f, ..] => return Err(PlyError::Header(format!("format {f} unsupported"))),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count
                    .parse()
                    .map_err(|_| PlyError::Header(format!("element count {count:?}")))?;
                let e = Element {
                    name: (*name).into(),
                    count,
                    columns: Vec::new(),
                };
                elements.push((e, Vec::new()));
            }
            ["property", "list", n, t, name] => {
                let (Some(n), Some(t)) = (Scalar::parse(n), Scalar::parse(t)) else {
                    return Err(PlyError::Header(format!("property {l:?}")));
                };
                let Some((_, props)) = elements.last_mut() else {
                    return Err(PlyError::Header("a property before any element".into()));
                };
                props.push(Property::List((*name).into(), n, t));
            }
            ["property", t, name] => {
                let Some(t) = Scalar::parse(t) else {
                    return Err(PlyError::Header(format!("property type {t:?}")));
                };
                let Some((_, props)) = elements.last_mut() else {
                    return Err(PlyError::Header("a property before any element".into()));
                };
                props.push(Property::Scalar((*name).into(), t));
            }
            ["end_header"] => break,
            _ => return Err(PlyError::Header(format!("line {l:?}"))),
        }
    }
    let mut out = Vec::new();
    for (mut e, props) in elements {
        e.columns = props
            .iter()
            .map(|p| match p {
                Property::Scalar(n, _) | Property::List(n, _, _) => (n.clone(), Vec::new()),
            })
            .collect();
        let short = |_| PlyError::Short(e.name.clone());
        for _ in 0..e.count {
            for (p, (_, col)) in props.iter().zip(e.columns.iter_mut()) {
                match p {
                    Property::Scalar(_, t) => col.push(t.read(&mut r).map_err(short)?),
                    Property::List(_, n, t) => {
                        let len = n.read(&mut r).map_err(short)? as usize;
                        for _ in 0..len {
                            col.push(t.read(&mut r).map_err(short)?);
                        }
                    }
                }
            }
        }
        out.push(e);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cloud_and_mesh_round_trip() {
        let points = vec![
            Point {
                position: [1.0, -2.5, 3.25],
                normal: [0.0, 0.6, 0.8],
                gray: 200,
            },
            Point {
                position: [-7.0, 0.125, 0.0],
                normal: [1.0, 0.0, 0.0],
                gray: 3,
            },
        ];
        let mut bytes = Vec::new();
        write_cloud(&mut bytes, &points).unwrap();
        let e = read(bytes.as_slice()).unwrap();
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].count, 2);
        assert_eq!(e[0].column("y").unwrap(), &[-2.5, 0.125]);
        assert_eq!(e[0].column("nz").unwrap(), &[0.800000011920929, 0.0]);
        assert_eq!(e[0].column("green").unwrap(), &[200.0, 3.0]);

        let mesh = Mesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]],
            triangles: vec![[0, 1, 2], [2, 1, 0]],
        };
        let mut bytes = Vec::new();
        write_mesh(&mut bytes, &mesh).unwrap();
        let e = read(bytes.as_slice()).unwrap();
        assert_eq!((e[0].count, e[1].count), (3, 2));
        assert_eq!(e[0].column("z").unwrap(), &[0.0, 0.0, 0.5]);
        assert_eq!(
            e[1].column("vertex_indices").unwrap(),
            &[0.0, 1.0, 2.0, 2.0, 1.0, 0.0]
        );
    }

    #[test]
    fn a_cut_file_is_an_error_not_a_panic() {
        let mut bytes = Vec::new();
        write_mesh(
            &mut bytes,
            &Mesh {
                vertices: vec![[0.0; 3]; 3],
                triangles: vec![[0, 1, 2]],
            },
        )
        .unwrap();
        for cut in [0, 5, bytes.len() - 3] {
            assert!(read(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        assert!(read(&b"ply\nformat ascii 1.0\nend_header\n"[..]).is_err());
    }
}
