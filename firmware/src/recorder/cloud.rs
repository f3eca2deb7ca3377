//! The end-of-mission point cloud (`recorder.cloud = true`): each capture the recorder is
//! handed is added to a voxel cloud on the recorder's thread (never the flight loop's),
//! and at mission end `<recording>.cloud.ply` is written beside the recording, so an
//! operator can look at a result in the field. Bounded in memory (at most
//! [`MAX_POINTS`] points) and in time (frames past [`BUDGET`] of work are left out,
//! and the log says how many).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hestia_core::{CameraFrame, Intrinsics, SceneBox};
use hestia_reconstruct::cloud::cut_box;
use hestia_reconstruct::{Cloud, CloudParams, View, ply};

use crate::camera_source::DepthFrame;

/// Most points kept (about 40 MiB of table).
pub const MAX_POINTS: usize = 1_000_000;
/// Most time spent adding frames, per mission.
pub const BUDGET: Duration = Duration::from_secs(20);

/// How the companion's cloud is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudSettings {
    /// The cloud's parameters (voxel, the scene box, the point bound).
    pub params: CloudParams,
    /// The camera the frames come from.
    pub intrinsics: Intrinsics,
    /// Work allowed per mission.
    pub budget: Duration,
}

impl CloudSettings {
    /// The settings for voxels of `voxel_m` from camera `intrinsics` in `bounds`.
    pub fn new(voxel_m: f32, intrinsics: Intrinsics, bounds: SceneBox) -> Self {
        Self {
            params: CloudParams {
                voxel_m,
                bounds: Some(cut_box(&bounds)),
                max_points: MAX_POINTS,
            },
            intrinsics,
            budget: BUDGET,
        }
    }
}

/// One mission's cloud.
#[derive(Debug)]
pub struct MissionCloud {
    settings: CloudSettings,
    cloud: Cloud,
    spent: Duration,
    frames: usize,
    left_out: usize,
}

impl MissionCloud {
    /// An empty cloud.
    pub fn new(settings: CloudSettings) -> Self {
        Self {
            settings,
            cloud: Cloud::new(settings.params),
            spent: Duration::ZERO,
            frames: 0,
            left_out: 0,
        }
    }

    /// Adds one capture (left out past the budget, or when it does not fit the camera).
    pub fn add(&mut self, pose: &CameraFrame, frame: &DepthFrame) {
        if self.spent >= self.settings.budget {
            self.left_out += 1;
            return;
        }
        let t = Instant::now();
        match View::new(*pose, self.settings.intrinsics, &frame.depth, &frame.gray) {
            Ok(v) => {
                self.cloud.add(&v);
                self.frames += 1;
            }
            Err(e) => {
                log::warn!("cloud: frame {} left out: {e}", frame.seq);
                self.left_out += 1;
            }
        }
        self.spent += t.elapsed();
    }

    /// Writes the cloud beside `recording`; its path.
    pub fn write(&self, recording: &Path) -> Result<PathBuf, String> {
        let path = recording.with_extension("cloud.ply");
        let t = Instant::now();
        let points = self.cloud.points();
        let write = || -> std::io::Result<()> {
            use std::io::Write as _;
            let mut w = std::io::BufWriter::new(std::fs::File::create(&path)?);
            ply::write_cloud(&mut w, &points)?;
            w.flush()
        };
        write().map_err(|e| format!("writing {}: {e}", path.display()))?;
        log::info!(
            "cloud: {} points from {} views ({} left out, {} points over the bound) in {:.1} s + {:.1} s to write: {}",
            points.len(),
            self.frames,
            self.left_out,
            self.cloud.dropped(),
            self.spent.as_secs_f64(),
            t.elapsed().as_secs_f64(),
            path.display()
        );
        Ok(path)
    }
}
