//! Depth, grayscale and surface-id rendering of a placed object on the ground plane.
//!
//! Two renderers share one contract ([`DepthRenderer`]): a z-buffer rasteriser
//! ([`Rasteriser`], the default, aliased [`Renderer`]) and parry3d BVH ray casting
//! ([`RayCaster`]), kept for the benchmark and as a cross-check. The rasteriser is the
//! default because it is the faster of the two on the project's meshes (`benches/sim.rs`
//! compares them).
//!
//! Contract of a [`Image`]:
//! - `depth`: z-depth in metres (distance along the optical axis, what the core fuses);
//!   [`NO_HIT`] (`f32::MAX`, finite and beyond any max range) where the ray hits nothing,
//!   so the core treats it as a no-return and carves free space up to its max range.
//! - `gray`: Lambertian shading in [0, 1] with one fixed directional light plus ambient,
//!   the same everywhere; the sky is 0.
//! - `surface`: which surface each pixel shows.
//!
//! The ground is the plane `z = scene.min.z` inside the scene box's x, y range. Both
//! sides of every triangle are drawn (soups have no reliable winding).

mod raster;
mod raycast;

pub use raster::Rasteriser;
pub use raycast::RayCaster;

use hestia_core::camera::{IntrinsicsError, PoseError};
use hestia_core::{CameraFrame, CameraPose, Intrinsics, SceneBox, Vec3};
use thiserror::Error;

/// The default renderer (the faster of the two on the project's meshes).
pub type Renderer = Rasteriser;

/// Depth written where a pixel's ray hits nothing.
pub const NO_HIT: f32 = f32::MAX;

/// Unit vector toward the light (from above, slightly south-east), fixed everywhere.
pub const LIGHT_DIR: [f32; 3] = [0.267_261_24, -0.534_522_5, 0.801_783_7];
/// Ambient term of the shading.
pub const AMBIENT: f32 = 0.25;
/// Albedo of the object.
pub const OBJECT_ALBEDO: f32 = 0.9;
/// Albedo of the ground.
pub const GROUND_ALBEDO: f32 = 0.5;

/// What a pixel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Surface {
    /// Nothing (sky or beyond the ground's extent).
    #[default]
    None = 0,
    /// The object's mesh.
    Object = 1,
    /// The ground plane.
    Ground = 2,
}

/// Why a frame could not be rendered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RenderError {
    /// The intrinsics are invalid.
    #[error("invalid intrinsics: {0}")]
    Intrinsics(#[from] IntrinsicsError),
    /// The pose is not finite.
    #[error("invalid pose: {0}")]
    Pose(#[from] PoseError),
}

/// One rendered image; buffers are row-major, `width * height` long.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// z-depth in metres, [`NO_HIT`] for no hit.
    pub depth: Vec<f32>,
    /// Grayscale in [0, 1].
    pub gray: Vec<f32>,
    /// Surface per pixel.
    pub surface: Vec<Surface>,
}

impl Image {
    /// An empty (all no-hit) frame of the given size.
    pub fn new(width: u32, height: u32) -> Self {
        let mut f = Self::default();
        f.resize(width, height);
        f
    }

    /// Resizes the buffers and clears them to no-hit.
    pub fn resize(&mut self, width: u32, height: u32) {
        let n = width as usize * height as usize;
        self.width = width;
        self.height = height;
        self.depth.clear();
        self.depth.resize(n, NO_HIT);
        self.gray.clear();
        self.gray.resize(n, 0.0);
        self.surface.clear();
        self.surface.resize(n, Surface::None);
    }

    /// The core's borrowed view of the depth image, for `VoxelGrid::fuse_depth`.
    pub fn depth_image(&self) -> hestia_core::fusion::DepthImage<'_> {
        hestia_core::fusion::DepthImage {
            width: self.width,
            height: self.height,
            data: &self.depth,
        }
    }

    /// Makes this frame the centre samples of `src`, a frame taken from the same pose
    /// with a camera `factor` times finer ([`subsample_factor`]): pixel `(u, v)` is
    /// `src`'s `(factor u + (factor - 1) / 2, factor v + (factor - 1) / 2)`, whose ray is
    /// exactly this camera's pixel-centre ray. Equal to a direct render up to float
    /// rounding (the z-buffer's plane evaluation and edge tests run in the finer
    /// camera's pixel units).
    pub fn subsample_from(&mut self, src: &Image, factor: u32) {
        let f = factor.max(1);
        let (w, h) = (src.width / f, src.height / f);
        self.resize(w, h);
        let off = (f - 1) / 2;
        for v in 0..h {
            for u in 0..w {
                let i = (v * w + u) as usize;
                let j = ((f * v + off) * src.width + f * u + off) as usize;
                self.depth[i] = src.depth[j];
                self.gray[i] = src.gray[j];
                self.surface[i] = src.surface[j];
            }
        }
    }

    /// Number of pixels showing `s`.
    pub fn count(&self, s: Surface) -> usize {
        self.surface.iter().filter(|&&x| x == s).count()
    }
}

/// The odd factor `f` such that `fine` is `coarse` with every pixel split `f x f` (same
/// field of view and optical centre), so [`Image::subsample_from`] derives the coarse
/// frame exactly; `None` when there is no such factor.
pub fn subsample_factor(fine: &Intrinsics, coarse: &Intrinsics) -> Option<u32> {
    if coarse.width == 0 || coarse.height == 0 {
        return None;
    }
    let f = fine.width / coarse.width;
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-4 * b.abs().max(1.0);
    (f >= 1
        && f % 2 == 1
        && fine.width == f * coarse.width
        && fine.height == f * coarse.height
        && close(fine.fx, f as f32 * coarse.fx)
        && close(fine.fy, f as f32 * coarse.fy)
        && close(fine.cx, f as f32 * coarse.cx)
        && close(fine.cy, f as f32 * coarse.cy))
    .then_some(f)
}

/// A renderer of one placed mesh. Shared by parallel episodes, hence `Send + Sync`.
pub trait DepthRenderer: Send + Sync {
    /// Renders into `frame` from a full camera frame (roll included), reusing its
    /// buffers, on the calling thread.
    fn render_frame_into(
        &self,
        k: &Intrinsics,
        pose: &CameraFrame,
        frame: &mut Image,
    ) -> Result<(), RenderError>;

    /// Like [`DepthRenderer::render_frame_into`], parallel across rows with rayon.
    fn render_frame_par_into(
        &self,
        k: &Intrinsics,
        pose: &CameraFrame,
        frame: &mut Image,
    ) -> Result<(), RenderError>;

    /// Renders into `frame` from a 5-DoF pose, reusing its buffers, on the calling
    /// thread.
    fn render_into(
        &self,
        k: &Intrinsics,
        pose: &CameraPose,
        frame: &mut Image,
    ) -> Result<(), RenderError> {
        self.render_frame_into(k, &CameraFrame::from(pose), frame)
    }

    /// Like [`DepthRenderer::render_into`], parallel across rows with rayon.
    fn render_par_into(
        &self,
        k: &Intrinsics,
        pose: &CameraPose,
        frame: &mut Image,
    ) -> Result<(), RenderError> {
        self.render_frame_par_into(k, &CameraFrame::from(pose), frame)
    }

    /// Renders a new frame on the calling thread.
    fn render(&self, k: &Intrinsics, pose: &CameraPose) -> Result<Image, RenderError> {
        let mut f = Image::default();
        self.render_into(k, pose, &mut f)?;
        Ok(f)
    }

    /// Renders a new frame in parallel.
    fn render_par(&self, k: &Intrinsics, pose: &CameraPose) -> Result<Image, RenderError> {
        let mut f = Image::default();
        self.render_par_into(k, pose, &mut f)?;
        Ok(f)
    }
}

/// What every render starts with: checks the inputs, sizes `frame`, and gives the
/// camera frame of `pose`.
fn begin(k: &Intrinsics, pose: &CameraFrame, frame: &mut Image) -> Result<CameraAxes, RenderError> {
    k.validate()?;
    if !pose.is_finite() {
        return Err(RenderError::Pose(PoseError::NotFinite));
    }
    frame.resize(k.width, k.height);
    Ok(CameraAxes::new(pose))
}

/// Shading of a surface with unit normal `n` seen along `view` (camera to point): the
/// normal is turned toward the camera first, so both sides of a triangle are lit alike.
fn shade(n: &Vec3, view: &Vec3, albedo: f32) -> f32 {
    let n = if n.dot(view) > 0.0 { -n } else { *n };
    let l = Vec3::new(LIGHT_DIR[0], LIGHT_DIR[1], LIGHT_DIR[2]);
    (albedo * (AMBIENT + (1.0 - AMBIENT) * n.dot(&l).max(0.0))).clamp(0.0, 1.0)
}

/// The ground plane as both renderers see it.
#[derive(Debug, Clone, Copy)]
struct Ground {
    scene: SceneBox,
}

impl Ground {
    /// z-depth of the ground along world ray `cam + t * dir` (dir has optical z = 1, so
    /// `t` is the z-depth), or `None`.
    fn hit(&self, cam: &Vec3, dir: &Vec3) -> Option<f32> {
        let z0 = self.scene.min.z;
        if dir.z == 0.0 {
            return None;
        }
        let t = (z0 - cam.z) / dir.z;
        if !(t > 0.0 && t.is_finite()) {
            return None;
        }
        let p = cam + dir * t;
        let s = &self.scene;
        (p.x >= s.min.x && p.x <= s.max.x && p.y >= s.min.y && p.y <= s.max.y).then_some(t)
    }
}

/// A camera's frame, precomputed once per image: optical axes in the world frame.
#[derive(Debug, Clone, Copy)]
struct CameraAxes {
    pos: Vec3,
    right: Vec3,
    down: Vec3,
    forward: Vec3,
}

impl CameraAxes {
    fn new(pose: &CameraFrame) -> Self {
        let r = pose.rotation;
        Self {
            pos: pose.position,
            right: r.column(0).into_owned(),
            down: r.column(1).into_owned(),
            forward: r.column(2).into_owned(),
        }
    }

    /// World direction of pixel `(u, v)` with optical z = 1 (so ray `t` is z-depth).
    fn ray(&self, k: &Intrinsics, u: u32, v: u32) -> Vec3 {
        let p = k.pixel_ray(u, v);
        self.right * p.x + self.down * p.y + self.forward
    }

    /// World point in the optical frame.
    fn world_to_cam(&self, p: &Vec3) -> Vec3 {
        let d = p - self.pos;
        Vec3::new(d.dot(&self.right), d.dot(&self.down), d.dot(&self.forward))
    }
}

#[cfg(test)]
mod tests;
