//! Datasets: where the objects of training and evaluation come from.
//!
//! A dataset is a folder of mesh files (searched recursively), a manifest (a tab-separated
//! file with a header row and at least the columns `file`, `category` and `up`), or a
//! procedural family (`procedural:houses`, `procedural:objects`). [`MeshSource`] is one
//! object from any of them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::mesh::{MeshError, MeshFormat, TriMesh, UpAxis, load_mesh};
use crate::placement::{Placement, place};
use crate::procedural::{self, Kind};

/// Columns a manifest must have.
pub const REQUIRED_COLUMNS: [&str; 3] = ["file", "category", "up"];

/// Why a dataset or scene name was refused.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// The path could not be read.
    #[error("dataset {}: cannot read: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The manifest's header lacks a required column.
    #[error("manifest {}: the header has no {column:?} column", path.display())]
    MissingColumn {
        /// The manifest.
        path: PathBuf,
        /// The missing column.
        column: &'static str,
    },
    /// A manifest line is wrong.
    #[error("manifest {}, line {line}: {message}", path.display())]
    Line {
        /// The manifest.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Neither a folder nor a readable manifest, or nothing in it.
    #[error("dataset {}: {message}", path.display())]
    Invalid {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A `procedural:` name that does not parse.
    #[error("bad procedural name {spec:?}: expected {expected}")]
    Procedural {
        /// What was given.
        spec: String,
        /// What is accepted.
        expected: &'static str,
    },
}

/// One mesh file of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetEntry {
    /// The mesh file.
    pub path: PathBuf,
    /// Display name: the path relative to the dataset root, without extension.
    pub name: String,
    /// Category (manifest column; for folders the first sub-folder, else the root's name).
    pub category: String,
    /// The file's up axis.
    pub up: UpAxis,
    /// The manifest's other columns (empty for folders).
    pub metadata: BTreeMap<String, String>,
}

impl DatasetEntry {
    /// An entry for a lone mesh file, with its format's default up axis.
    pub fn from_file(path: &Path) -> Self {
        let up = MeshFormat::from_path(path)
            .map(MeshFormat::default_up)
            .unwrap_or_default();
        Self {
            path: path.to_path_buf(),
            name: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            category: "file".into(),
            up,
            metadata: BTreeMap::new(),
        }
    }

    /// Loads the mesh, converted to z-up (not yet normalised or placed).
    pub fn load(&self) -> Result<TriMesh, MeshError> {
        let mut m = load_mesh(&self.path)?;
        m.to_z_up(self.up);
        Ok(m)
    }
}

/// A set of mesh files.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The folder or manifest it was opened from.
    pub root: PathBuf,
    /// The entries, in folder order (sorted paths) or manifest order.
    pub entries: Vec<DatasetEntry>,
}

impl Dataset {
    /// Opens a folder (recursively, known extensions) or a manifest file.
    pub fn open(path: &Path) -> Result<Self, DatasetError> {
        let meta = std::fs::metadata(path).map_err(|source| DatasetError::Io {
            path: path.into(),
            source,
        })?;
        if meta.is_dir() {
            Self::from_folder(path)
        } else {
            Self::from_manifest(path)
        }
    }

    /// Every mesh file under `root` with a known extension, sorted by path. Up axis: y for
    /// glTF/GLB, z otherwise.
    pub fn from_folder(root: &Path) -> Result<Self, DatasetError> {
        let mut files = Vec::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(dir) = stack.pop() {
            let rd = std::fs::read_dir(&dir).map_err(|source| DatasetError::Io {
                path: dir.clone(),
                source,
            })?;
            for e in rd {
                let p = e
                    .map_err(|source| DatasetError::Io {
                        path: dir.clone(),
                        source,
                    })?
                    .path();
                if p.is_dir() {
                    stack.push(p);
                } else if MeshFormat::from_path(&p).is_some() {
                    files.push(p);
                }
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(DatasetError::Invalid {
                path: root.into(),
                message: "no mesh files (obj, gltf, glb, stl, ply, off)".into(),
            });
        }
        let root_name = root
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let entries = files
            .into_iter()
            .map(|path| {
                let rel = path.strip_prefix(root).unwrap_or(&path).to_path_buf();
                let category = match rel.parent().and_then(|p| p.components().next()) {
                    Some(c) => c.as_os_str().to_string_lossy().into_owned(),
                    None => root_name.clone(),
                };
                let mut entry = DatasetEntry::from_file(&path);
                entry.name = rel.with_extension("").to_string_lossy().into_owned();
                entry.category = category;
                entry
            })
            .collect();
        Ok(Self {
            root: root.into(),
            entries,
        })
    }

    /// Reads a manifest file; see [`Dataset::parse_manifest`]. Every listed file must exist.
    pub fn from_manifest(path: &Path) -> Result<Self, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
            path: path.into(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        let ds = Self::parse_manifest(&text, path, base)?;
        for (entry, line) in ds
            .entries
            .iter()
            .zip(manifest_lines(&text).skip(1).map(|(n, _)| n))
        {
            if !entry.path.is_file() {
                return Err(DatasetError::Line {
                    path: path.into(),
                    line,
                    message: format!("{} does not exist", entry.path.display()),
                });
            }
        }
        Ok(ds)
    }

    /// Parses manifest text (tab-separated, a header row, `#` comment lines and blank lines
    /// skipped). `file` is relative to `base`; `up` is `y` or `z`; other columns become
    /// metadata. `manifest` only names the file in errors. Files are not checked here.
    pub fn parse_manifest(text: &str, manifest: &Path, base: &Path) -> Result<Self, DatasetError> {
        let mut lines = manifest_lines(text);
        let Some((_, header)) = lines.next() else {
            return Err(DatasetError::Invalid {
                path: manifest.into(),
                message: "empty manifest".into(),
            });
        };
        let columns: Vec<&str> = header.split('\t').map(str::trim).collect();
        let col = |name: &'static str| {
            columns
                .iter()
                .position(|c| *c == name)
                .ok_or(DatasetError::MissingColumn {
                    path: manifest.into(),
                    column: name,
                })
        };
        let (file_col, cat_col, up_col) = (col("file")?, col("category")?, col("up")?);
        let mut entries = Vec::new();
        for (line, row) in lines {
            let bad = |message: String| DatasetError::Line {
                path: manifest.into(),
                line,
                message,
            };
            let fields: Vec<&str> = row.split('\t').collect();
            if fields.len() != columns.len() {
                return Err(bad(format!(
                    "{} fields, the header has {}",
                    fields.len(),
                    columns.len()
                )));
            }
            let file = fields[file_col].trim();
            if file.is_empty() {
                return Err(bad("empty file".into()));
            }
            let up = UpAxis::parse(fields[up_col])
                .ok_or_else(|| bad(format!("up must be y or z, not {:?}", fields[up_col])))?;
            let path = base.join(file);
            if MeshFormat::from_path(&path).is_none() {
                return Err(bad(format!("{file}: unknown mesh extension")));
            }
            let metadata = columns
                .iter()
                .zip(&fields)
                .enumerate()
                .filter(|(i, _)| ![file_col, cat_col, up_col].contains(i))
                .map(|(_, (k, v))| (k.to_string(), v.trim().to_string()))
                .collect();
            let name = Path::new(file)
                .with_extension("")
                .to_string_lossy()
                .into_owned();
            entries.push(DatasetEntry {
                path,
                name,
                category: fields[cat_col].trim().into(),
                up,
                metadata,
            });
        }
        if entries.is_empty() {
            return Err(DatasetError::Invalid {
                path: manifest.into(),
                message: "the manifest lists no file".into(),
            });
        }
        Ok(Self {
            root: manifest.into(),
            entries,
        })
    }

    /// The entries as mesh sources.
    pub fn sources(&self) -> Vec<MeshSource> {
        self.entries.iter().cloned().map(MeshSource::File).collect()
    }
}

/// Numbered (1-based) manifest lines that are neither blank nor `#` comments.
fn manifest_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
}

/// One object: a file of a dataset or a procedural scene.
#[derive(Debug, Clone, PartialEq)]
pub enum MeshSource {
    /// A mesh file.
    File(DatasetEntry),
    /// A built-in seeded scene.
    Procedural {
        /// House or object.
        kind: Kind,
        /// The seed.
        seed: u64,
    },
}

const SCENE_SYNTAX: &str = "procedural:house:SEED or procedural:object:SEED";
const DATASET_SYNTAX: &str = "procedural:houses or procedural:objects";

impl MeshSource {
    /// Parses a scene name: `procedural:house:SEED`, `procedural:object:SEED`, or a path to
    /// a mesh file (up axis: the format's default).
    pub fn parse(spec: &str) -> Result<Self, DatasetError> {
        if let Some(rest) = spec.strip_prefix("procedural:") {
            let bad = || DatasetError::Procedural {
                spec: spec.into(),
                expected: SCENE_SYNTAX,
            };
            let (kind, seed) = rest.split_once(':').ok_or_else(bad)?;
            let kind = Kind::parse(kind).ok_or_else(bad)?;
            let seed = seed.parse().map_err(|_| bad())?;
            return Ok(Self::Procedural { kind, seed });
        }
        let path = Path::new(spec);
        if MeshFormat::from_path(path).is_none() {
            return Err(DatasetError::Invalid {
                path: path.into(),
                message: "unknown mesh extension".into(),
            });
        }
        Ok(Self::File(DatasetEntry::from_file(path)))
    }

    /// Display name: the entry's name, or `procedural:house:7`.
    pub fn name(&self) -> String {
        match self {
            Self::File(e) => e.name.clone(),
            Self::Procedural { kind, seed } => format!("procedural:{}:{seed}", kind.name()),
        }
    }

    /// Category: the entry's, or `house` / `object`.
    pub fn category(&self) -> &str {
        match self {
            Self::File(e) => &e.category,
            Self::Procedural { kind, .. } => kind.name(),
        }
    }

    /// The raw mesh in z-up (not normalised or placed).
    pub fn load(&self) -> Result<TriMesh, MeshError> {
        match self {
            Self::File(e) => e.load(),
            Self::Procedural { kind, seed } => Ok(procedural::generate(*kind, *seed)),
        }
    }

    /// The mesh normalised and placed (see [`place`]).
    pub fn load_placed(&self, p: &Placement) -> Result<TriMesh, MeshError> {
        Ok(place(&self.load()?, UpAxis::Z, p))
    }
}

/// The built-in default scene: procedural house, seed 0.
pub fn default_scene() -> MeshSource {
    MeshSource::Procedural {
        kind: Kind::House,
        seed: 0,
    }
}

/// The scene flags every command that flies one object shares (`hestia-vehicle`,
/// `hestia scan`, `hestia sitl`): a mesh file, or a built-in scene, or the default.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SceneArgs {
    /// A mesh file (OBJ, glTF/GLB, STL, PLY, OFF) as the scene.
    #[arg(long, conflicts_with = "scene")]
    pub mesh: Option<PathBuf>,
    /// Up axis of `--mesh`: y or z (default: the format's; glTF is always y).
    #[arg(long, requires = "mesh", value_parser = parse_up)]
    pub up: Option<UpAxis>,
    /// A built-in scene, procedural:house:SEED or procedural:object:SEED (default
    /// procedural:house:0).
    #[arg(long)]
    pub scene: Option<String>,
}

fn parse_up(s: &str) -> Result<UpAxis, String> {
    UpAxis::parse(s).ok_or_else(|| format!("{s:?}: expected y or z"))
}

impl SceneArgs {
    /// The object the flags name: the mesh, else the scene, else [`default_scene`].
    pub fn source(&self) -> Result<MeshSource, DatasetError> {
        match (&self.mesh, &self.scene) {
            (Some(path), _) => {
                let mut entry = DatasetEntry::from_file(path);
                if let Some(up) = self.up {
                    entry.up = up;
                }
                Ok(MeshSource::File(entry))
            }
            (None, Some(spec)) => MeshSource::parse(spec),
            (None, None) => Ok(default_scene()),
        }
    }

    /// The same choice as command-line flags, to pass to another program.
    pub fn to_flags(&self) -> Vec<std::ffi::OsString> {
        let mut out = Vec::new();
        if let Some(m) = &self.mesh {
            out.push("--mesh".into());
            out.push(m.into());
        }
        if let Some(up) = self.up {
            out.push(format!("--up={}", up.name()).into());
        }
        if let Some(s) = &self.scene {
            out.push(format!("--scene={s}").into());
        }
        out
    }
}

/// Opens a dataset spec: `procedural:houses` / `procedural:objects` (seeds
/// `0..procedural_count`), or a folder or manifest path (`procedural_count` unused).
pub fn open_sources(spec: &str, procedural_count: usize) -> Result<Vec<MeshSource>, DatasetError> {
    if let Some(rest) = spec.strip_prefix("procedural:") {
        let kind = match rest {
            "houses" => Kind::House,
            "objects" => Kind::Object,
            _ => {
                return Err(DatasetError::Procedural {
                    spec: spec.into(),
                    expected: DATASET_SYNTAX,
                });
            }
        };
        return Ok((0..procedural_count as u64)
            .map(|seed| MeshSource::Procedural { kind, seed })
            .collect());
    }
    Ok(Dataset::open(Path::new(spec))?.sources())
}

#[cfg(test)]
mod tests {
    use super::*;

    const OFF: &str = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";

    #[test]
    fn manifest_columns_and_metadata() {
        let text = "# comment\nfile\tcategory\tup\tlicence\na/b.obj\tbuilding\ty\tCC0\n\nc.off\tobject\tz\t\n";
        let ds = Dataset::parse_manifest(text, Path::new("m.tsv"), Path::new("/data")).unwrap();
        assert_eq!(ds.entries.len(), 2);
        let e = &ds.entries[0];
        assert_eq!(e.path, Path::new("/data/a/b.obj"));
        assert_eq!(
            (e.name.as_str(), e.category.as_str(), e.up),
            ("a/b", "building", UpAxis::Y)
        );
        assert_eq!(e.metadata.get("licence").map(String::as_str), Some("CC0"));
        assert_eq!(ds.entries[1].up, UpAxis::Z);
    }

    #[test]
    fn manifest_errors_name_the_line() {
        let m = Path::new("m.tsv");
        let b = Path::new("");
        let e = Dataset::parse_manifest("file\tup\nx.obj\tz\n", m, b).unwrap_err();
        assert!(
            matches!(
                e,
                DatasetError::MissingColumn {
                    column: "category",
                    ..
                }
            ),
            "{e}"
        );
        let e = Dataset::parse_manifest("file\tcategory\tup\nx.obj\ta\tz\ny.obj\ta\tx\n", m, b)
            .unwrap_err();
        assert!(matches!(e, DatasetError::Line { line: 3, .. }), "{e}");
        assert!(e.to_string().contains("line 3") && e.to_string().contains("m.tsv"));
        let e = Dataset::parse_manifest("file\tcategory\tup\nx.obj\ta\n", m, b).unwrap_err();
        assert!(matches!(e, DatasetError::Line { line: 2, .. }), "{e}");
        let e = Dataset::parse_manifest("file\tcategory\tup\nx.txt\ta\tz\n", m, b).unwrap_err();
        assert!(matches!(e, DatasetError::Line { line: 2, .. }), "{e}");
        assert!(Dataset::parse_manifest("", m, b).is_err());
        assert!(Dataset::parse_manifest("file\tcategory\tup\n", m, b).is_err());
    }

    #[test]
    fn folder_and_manifest_on_disk() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("chairs/sub")).unwrap();
        std::fs::write(dir.path().join("chairs/sub/b.OFF"), OFF).unwrap();
        std::fs::write(dir.path().join("a.off"), OFF).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let ds = Dataset::open(dir.path()).unwrap();
        let names: Vec<_> = ds
            .entries
            .iter()
            .map(|e| (e.name.as_str(), e.category.as_str()))
            .collect();
        let root = dir.path().file_name().unwrap().to_str().unwrap();
        assert_eq!(names, [("a", root), ("chairs/sub/b", "chairs")]);
        for s in ds.sources() {
            assert_eq!(s.load().unwrap().len(), 1);
        }

        let manifest = dir.path().join("m.tsv");
        std::fs::write(
            &manifest,
            "file\tcategory\tup\nchairs/sub/b.OFF\tchair\ty\n",
        )
        .unwrap();
        let ds = Dataset::open(&manifest).unwrap();
        // y-up: the triangle in the file's xy plane ends up in the world's xz plane.
        let m = ds.entries[0].load().unwrap();
        assert!(m.vertices.iter().all(|v| v.y == 0.0) && m.vertices.iter().any(|v| v.z == 1.0));
        std::fs::write(&manifest, "file\tcategory\tup\nmissing.obj\tchair\ty\n").unwrap();
        assert!(matches!(
            Dataset::open(&manifest).unwrap_err(),
            DatasetError::Line { line: 2, .. }
        ));
        assert!(Dataset::open(&dir.path().join("nope")).is_err());
        let empty = tempfile::tempdir().unwrap();
        assert!(Dataset::open(empty.path()).is_err());
    }

    #[test]
    fn procedural_names() {
        assert_eq!(
            MeshSource::parse("procedural:house:12").unwrap(),
            MeshSource::Procedural {
                kind: Kind::House,
                seed: 12
            }
        );
        let o = MeshSource::parse("procedural:object:3").unwrap();
        assert_eq!(
            (o.name().as_str(), o.category()),
            ("procedural:object:3", "object")
        );
        for bad in [
            "procedural:house",
            "procedural:tree:1",
            "procedural:house:-1",
            "thing.xyz",
        ] {
            assert!(MeshSource::parse(bad).is_err(), "{bad}");
        }
        assert!(matches!(
            MeshSource::parse("x/y.glb").unwrap(),
            MeshSource::File(DatasetEntry { up: UpAxis::Y, .. })
        ));
        let houses = open_sources("procedural:houses", 3).unwrap();
        assert_eq!(houses.len(), 3);
        assert_eq!(
            houses[2],
            MeshSource::Procedural {
                kind: Kind::House,
                seed: 2
            }
        );
        assert!(open_sources("procedural:trees", 3).is_err());
        assert_eq!(
            default_scene(),
            MeshSource::Procedural {
                kind: Kind::House,
                seed: 0
            }
        );
        let placed = default_scene()
            .load_placed(&Placement::at(4.0, 4.0))
            .unwrap();
        let (lo, hi) = placed.bounds().unwrap();
        assert!(((hi - lo).max() - 8.0).abs() < 1e-3 && lo.z.abs() < 1e-5);
    }
}
