//! Mapping between the policy's outputs and scene coordinates, as the reference does.
//!
//! Position action `a` in `[-1, 1]^3` maps linearly onto the scene box (x, y centred,
//! z from the floor up); look-at output `l` in `[0, 1]^3` maps linearly onto the box.
//! For the default box these are the reference's `p = (a + [0, 0, 1]) * 10` and
//! `l = (2 * xyz - 1 + [0, 0, 1]) * 10`, less the reference's 1e-3 margin, which keeps
//! points strictly inside the box.

use thiserror::Error;

use crate::scene::{SceneBox, Vec3};

/// Fraction of the half-extent the action reaches, so `a = +-1` stays inside the box.
const INSIDE: f32 = 1.0 - 1e-4;

/// Why a policy output was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ActionError {
    /// An output component is NaN or infinite.
    #[error("policy output is not finite")]
    NotFinite,
}

fn finite(v: &[f32; 3]) -> Result<(), ActionError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ActionError::NotFinite)
    }
}

/// Scene position for a position action; components are clipped to `[-1, 1]`.
pub fn action_to_position(scene: &SceneBox, a: &[f32; 3]) -> Result<Vec3, ActionError> {
    finite(a)?;
    let c = scene.centre();
    let h = scene.extent() * 0.5 * INSIDE;
    Ok(Vec3::new(
        c.x + a[0].clamp(-1.0, 1.0) * h.x,
        c.y + a[1].clamp(-1.0, 1.0) * h.y,
        c.z + a[2].clamp(-1.0, 1.0) * h.z,
    ))
}

/// The position action that maps to `p` (clipped to the box): the inverse of
/// [`action_to_position`], used for imitation targets and the auxiliary loss.
pub fn position_to_action(scene: &SceneBox, p: &Vec3) -> [f32; 3] {
    let c = scene.centre();
    let h = scene.extent() * 0.5 * INSIDE;
    core::array::from_fn(|i| ((p[i] - c[i]) / h[i]).clamp(-1.0, 1.0))
}

/// Scene point for a look-at output; components are clipped to `[0, 1]`.
pub fn lookat_to_point(scene: &SceneBox, l: &[f32; 3]) -> Result<Vec3, ActionError> {
    finite(l)?;
    let a = core::array::from_fn(|i| l[i].clamp(0.0, 1.0) * 2.0 - 1.0);
    action_to_position(scene, &a)
}

/// The look-at output that maps to `p` (clipped to the box).
pub fn point_to_lookat(scene: &SceneBox, p: &Vec3) -> [f32; 3] {
    let a = position_to_action(scene, p);
    core::array::from_fn(|i| (a[i] + 1.0) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_reference_on_default_box() {
        let s = SceneBox::default();
        let p = action_to_position(&s, &[0.5, -1.0, 0.0]).unwrap();
        assert!((p - Vec3::new(5.0, -10.0, 10.0)).norm() < 2e-3);
        let l = lookat_to_point(&s, &[0.5, 0.5, 0.0]).unwrap();
        assert!((l - Vec3::new(0.0, 0.0, 0.0)).norm() < 2e-3);
        assert!(s.contains(&action_to_position(&s, &[1.0, 1.0, 1.0]).unwrap()));
        assert_eq!(
            action_to_position(&s, &[f32::NAN, 0.0, 0.0]),
            Err(ActionError::NotFinite)
        );
    }
}
