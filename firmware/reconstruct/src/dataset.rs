//! A photogrammetry and neural-rendering dataset (see the crate's documentation for each
//! tool's convention):
//!
//! ```text
//! DIR/images/frame_00001.png    gray, 8-bit
//! DIR/depth/frame_00001.png     z-depth, 16-bit millimetres (0: no return)
//! DIR/colmap/cameras.txt        PINHOLE, one per distinct camera
//! DIR/colmap/images.txt         world-to-camera per image (NAME relative to DIR/images)
//! DIR/colmap/points3D.txt       the cloud, without tracks
//! DIR/transforms.json           nerfstudio (camera-to-world, OpenGL axes)
//! ```

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use hestia_core::{CameraFrame, Intrinsics};
use serde_json::json;
use thiserror::Error;

use crate::View;
use crate::cloud::Point;
use crate::conventions::{colmap_pose, nerfstudio_transform};
use crate::picture::{PngError, PngFormat, write_png};

/// Depth maps' unit: millimetres.
pub const DEPTH_UNIT_M: f64 = 0.001;

/// Why a dataset could not be written.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// A file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// A PNG could not be written.
    #[error(transparent)]
    Png(#[from] PngError),
}

fn io_at(path: &Path) -> impl FnOnce(io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    }
}

/// One image of the dataset.
#[derive(Debug, Clone)]
struct Entry {
    name: String,
    pose: CameraFrame,
    camera: usize,
}

/// The dataset being written: images as they come, the models at the end.
#[derive(Debug)]
pub struct Dataset {
    dir: PathBuf,
    cameras: Vec<Intrinsics>,
    entries: Vec<Entry>,
}

impl Dataset {
    /// Creates `dir/images`, `dir/depth` and `dir/colmap`.
    pub fn create(dir: &Path) -> Result<Self, DatasetError> {
        for sub in ["images", "depth", "colmap"] {
            let d = dir.join(sub);
            fs::create_dir_all(&d).map_err(io_at(&d))?;
        }
        Ok(Self {
            dir: dir.to_owned(),
            cameras: Vec::new(),
            entries: Vec::new(),
        })
    }

    /// Images written so far.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// None written yet.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Writes the view's gray image and depth map.
    pub fn add(&mut self, view: &View<'_>) -> Result<(), DatasetError> {
        let name = format!("frame_{:05}.png", self.entries.len() + 1);
        let (w, h) = (view.k.width, view.k.height);
        let gray: Vec<u8> = if view.gray.is_empty() {
            vec![128; view.k.pixels()]
        } else {
            view.gray.to_vec()
        };
        write_png(
            &self.dir.join("images").join(&name),
            w,
            h,
            PngFormat::Gray8,
            &gray,
        )?;
        let mut depth = Vec::with_capacity(view.k.pixels() * 2);
        for v in 0..h {
            for u in 0..w {
                let mm = view.depth_at(u, v).map_or(0, |d| {
                    (f64::from(d) / DEPTH_UNIT_M).round().min(65535.0) as u16
                });
                depth.extend_from_slice(&mm.to_be_bytes());
            }
        }
        write_png(
            &self.dir.join("depth").join(&name),
            w,
            h,
            PngFormat::Gray16,
            &depth,
        )?;
        let camera = match self.cameras.iter().position(|c| *c == view.k) {
            Some(i) => i,
            None => {
                self.cameras.push(view.k);
                self.cameras.len() - 1
            }
        };
        self.entries.push(Entry {
            name,
            pose: view.pose,
            camera,
        });
        Ok(())
    }

    /// Writes the COLMAP model (with `points` as its 3-D points) and `transforms.json`.
    pub fn finish(&self, points: &[Point]) -> Result<(), DatasetError> {
        let colmap = self.dir.join("colmap");
        let write = |name: &str, text: &str| {
            let p = colmap.join(name);
            fs::write(&p, text).map_err(io_at(&p))
        };
        write("cameras.txt", &self.cameras_txt())?;
        write("images.txt", &self.images_txt())?;
        let p = colmap.join("points3D.txt");
        points3d_txt(&p, points).map_err(io_at(&p))?;
        let p = self.dir.join("transforms.json");
        let text = serde_json::to_string_pretty(&self.transforms()).unwrap_or_default();
        fs::write(&p, text).map_err(io_at(&p))
    }

    fn cameras_txt(&self) -> String {
        let mut s = String::from(
            "# Camera list with one line of data per camera:\n\
             #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n\
             # PINHOLE params: fx, fy, cx, cy (pixel centres at +0.5, as hestia's)\n",
        );
        for (i, k) in self.cameras.iter().enumerate() {
            let _ = writeln!(
                s,
                "{} PINHOLE {} {} {} {} {} {}",
                i + 1,
                k.width,
                k.height,
                k.fx,
                k.fy,
                k.cx,
                k.cy
            );
        }
        s
    }

    fn images_txt(&self) -> String {
        let mut s = String::from(
            "# Image list with two lines of data per image:\n\
             #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
             #   POINTS2D[] as (X, Y, POINT3D_ID)\n\
             # world-to-camera; camera x right, y down, z forward; world ENU metres\n",
        );
        for (i, e) in self.entries.iter().enumerate() {
            let (q, t) = colmap_pose(&e.pose);
            let _ = writeln!(
                s,
                "{} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} {} {}\n",
                i + 1,
                q[0],
                q[1],
                q[2],
                q[3],
                t[0],
                t[1],
                t[2],
                e.camera + 1,
                e.name
            );
        }
        s
    }

    fn transforms(&self) -> serde_json::Value {
        let intrinsics = |k: &Intrinsics| {
            json!({
                "fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy,
                "w": k.width, "h": k.height,
            })
        };
        let first = self.cameras.first().copied().unwrap_or_default();
        let frames: Vec<_> = self
            .entries
            .iter()
            .map(|e| {
                let mut f = json!({
                    "file_path": format!("images/{}", e.name),
                    "depth_file_path": format!("depth/{}", e.name),
                    "transform_matrix": nerfstudio_transform(&e.pose),
                });
                // A frame from another camera (a merged flight) carries its own.
                if e.camera != 0
                    && let (Some(m), serde_json::Value::Object(k)) =
                        (f.as_object_mut(), intrinsics(&self.cameras[e.camera]))
                {
                    m.extend(k);
                }
                f
            })
            .collect();
        let mut t = intrinsics(&first);
        if let Some(m) = t.as_object_mut() {
            m.insert("camera_model".into(), "OPENCV".into());
            for d in ["k1", "k2", "p1", "p2"] {
                m.insert(d.into(), 0.0.into());
            }
            m.insert("depth_unit_scale_factor".into(), DEPTH_UNIT_M.into());
            m.insert("frames".into(), frames.into());
        }
        t
    }
}

fn points3d_txt(path: &Path, points: &[Point]) -> io::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    writeln!(
        w,
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n\
         # Number of points: {}, from hestia's fused depth (no tracks)",
        points.len()
    )?;
    for (i, p) in points.iter().enumerate() {
        let [x, y, z] = p.position;
        let g = p.gray;
        writeln!(w, "{} {x} {y} {z} {g} {g} {g} 0", i + 1)?;
    }
    w.flush()
}
