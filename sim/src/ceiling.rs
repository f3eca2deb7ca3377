//! The per-placement ceiling: the headline CR that a dense capture reaches, so that a
//! planner's CR can be read against the headroom left on that object.
//!
//! The capture: one frame from the centre of every voxel of layers 2..=10 that lies
//! outside the ground-truth collision set, looking at the centre of the object's
//! bounds. The benchmark captures it with the planner's 300 x 300 camera, not the
//! 900 x 900 metric camera: a 0.25 m cell spans several of its pixels from anywhere in
//! the scene, thousands of viewpoints make up for the coarser pixels, and it costs a
//! ninth (the note with the benchmark figures gives the measured difference). That is
//! every flyable lattice point under the evaluation's highest H (a planner flies from
//! layer 2 up, as the floor and its neighbour layer collide), so a planner can beat
//! the ceiling only by a view between lattice points. Hundreds to thousands of frames:
//! the benchmark caches the result per placement.

use hestia_core::{CameraPose, Intrinsics};

use crate::env::PlacedScene;
use crate::evalgrid::EvalCoverage;
use crate::metrics::frame_hits;
use crate::render::{DepthRenderer as _, Image, RenderError};

/// Voxel layers the capture flies in (inclusive).
pub const LAYERS: (usize, usize) = (2, 10);

/// What the dense capture reached.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ceiling {
    /// Headline CR, percent (`None`: the object has no counted cell).
    pub cr: Option<f32>,
    /// Frames captured.
    pub views: usize,
}

/// The dense capture of `placed` with camera `k`.
pub fn ceiling<const G: usize>(
    placed: &PlacedScene<G>,
    k: &Intrinsics,
) -> Result<Ceiling, RenderError> {
    let truth = placed.truth();
    let scene = placed.scene();
    let (lo, hi) = truth.bounds();
    let target = (lo + hi) * 0.5;
    let mut cov = EvalCoverage::new(truth.eval_grid());
    let mut frame = Image::default();
    let mut views = 0;
    for v in hestia_core::scene::voxels::<G>() {
        if !(LAYERS.0..=LAYERS.1).contains(&v[2]) || truth.collides_voxel(v) {
            continue;
        }
        let Ok(pose) = CameraPose::look_at(scene.voxel_centre::<G>(v), target) else {
            continue;
        };
        placed.renderer().render_into(k, &pose, &mut frame)?;
        for (p, _) in frame_hits(&frame, k, &pose) {
            cov.hit(truth.eval_grid(), &p);
        }
        views += 1;
    }
    Ok(Ceiling {
        cr: cov.ratio().map(|r| r * 100.0),
        views,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{EnvConfig, EvalEnv};
    use crate::mesh::TriMesh;
    use crate::truth::TruthOptions;
    use hestia_core::{SceneBox, Vec3};
    use std::sync::Arc;

    #[test]
    fn the_dense_capture_bounds_an_episode() {
        let m = TriMesh::cuboid(Vec3::new(-1.6, -1.1, 0.0), Vec3::new(1.6, 1.1, 3.3));
        let opts = TruthOptions {
            points: 2000,
            ..TruthOptions::default()
        };
        let placed = Arc::new(PlacedScene::<20>::new(&m, &SceneBox::default(), &opts).unwrap());
        let k = Intrinsics::default().scaled(48, 48);
        let c = ceiling(&placed, &k).unwrap();
        assert!(c.views > 2000, "{c:?}");
        let cr = c.cr.unwrap();
        assert!(cr > 90.0 && cr <= 100.0, "{c:?}");
        // Five views of the protocol reach less.
        let mut env = EvalEnv::<20>::new(EnvConfig::with_sizes(48, 16), 5).unwrap();
        env.reset_eval(placed.clone());
        for p in [[0.0, -9.0, 6.0], [9.0, 0.0, 6.0], [0.0, 9.0, 6.0]] {
            let pose = CameraPose::look_at(Vec3::from(p), Vec3::new(0.0, 0.0, 1.5)).unwrap();
            env.capture(&pose).unwrap();
        }
        let got = env.history().last().unwrap().cr.unwrap();
        assert!(got < cr, "{got} vs ceiling {cr}");
    }
}
