//! A bounded cache of placed scenes keyed by (mesh id, placement), shared by parallel
//! environments, so a placement drawn again reuses its renderer and ground truth.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use hestia_core::DEFAULT_G;

use super::PlacedScene;
use crate::truth::TruthError;

/// Cache key: the caller's mesh id and the placement's exact bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SceneKey {
    /// Caller-chosen id of the unplaced mesh (e.g. its index in a dataset).
    pub mesh: u64,
    tx: u32,
    ty: u32,
    yaw: u32,
}

impl SceneKey {
    /// The key of mesh `mesh` placed at `(tx, ty)` with `yaw` (a `placement::Placement`'s fields).
    pub fn new(mesh: u64, tx: f32, ty: f32, yaw: f32) -> Self {
        Self {
            mesh,
            tx: tx.to_bits(),
            ty: ty.to_bits(),
            yaw: yaw.to_bits(),
        }
    }
}

#[derive(Debug, Default)]
struct Inner<const G: usize> {
    map: HashMap<SceneKey, Arc<PlacedScene<G>>>,
    order: VecDeque<SceneKey>,
}

/// Up to `capacity` placed scenes; the oldest entry is evicted first.
#[derive(Debug)]
pub struct SceneCache<const G: usize = DEFAULT_G> {
    capacity: usize,
    inner: Mutex<Inner<G>>,
}

impl<const G: usize> SceneCache<G> {
    /// An empty cache holding at most `capacity` scenes (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            inner: Mutex::new(Inner {
                map: HashMap::new(),
                order: VecDeque::new(),
            }),
        }
    }

    /// The scene for `key`, built by `build` on a miss. The lock is not held while
    /// building, so two threads may build the same key once each; one result is kept.
    pub fn get_or_build(
        &self,
        key: SceneKey,
        build: impl FnOnce() -> Result<PlacedScene<G>, TruthError>,
    ) -> Result<Arc<PlacedScene<G>>, TruthError> {
        if let Some(s) = self.lock().map.get(&key) {
            return Ok(s.clone());
        }
        let built = Arc::new(build()?);
        let mut inner = self.lock();
        if let Some(s) = inner.map.get(&key) {
            return Ok(s.clone());
        }
        while inner.map.len() >= self.capacity {
            match inner.order.pop_front() {
                Some(old) => {
                    inner.map.remove(&old);
                }
                None => break,
            }
        }
        inner.map.insert(key, built.clone());
        inner.order.push_back(key);
        Ok(built)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner<G>> {
        // A panic while holding the lock cannot leave the map inconsistent (single
        // inserts/removes), so a poisoned lock is still usable.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TriMesh;
    use crate::truth::TruthOptions;
    use hestia_core::{SceneBox, Vec3};

    #[test]
    fn hits_misses_and_eviction() {
        let cache = SceneCache::<20>::new(2);
        let mut builds = 0;
        let get = |id: u64, tx: f32, builds: &mut i32| {
            cache
                .get_or_build(SceneKey::new(id, tx, 0.0, 0.0), || {
                    *builds += 1;
                    let m = TriMesh::cuboid(
                        Vec3::new(tx - 1.0, -1.0, 0.0),
                        Vec3::new(tx + 1.0, 1.0, 2.0),
                    );
                    PlacedScene::new(
                        &m,
                        &SceneBox::default(),
                        &TruthOptions {
                            points: 100,
                            ..Default::default()
                        },
                    )
                })
                .unwrap()
        };
        let a = get(1, 0.0, &mut builds);
        let a2 = get(1, 0.0, &mut builds);
        assert!(Arc::ptr_eq(&a, &a2));
        assert_eq!(builds, 1);
        get(1, 2.0, &mut builds);
        get(2, 0.0, &mut builds);
        assert_eq!(builds, 3);
        // (1, 0.0) was evicted.
        get(1, 0.0, &mut builds);
        assert_eq!(builds, 4);
        let err = cache.get_or_build(SceneKey::new(9, 0.0, 0.0, 0.0), || {
            PlacedScene::new(
                &TriMesh::default(),
                &SceneBox::default(),
                &TruthOptions::default(),
            )
        });
        assert_eq!(err.unwrap_err(), TruthError::EmptyMesh);
    }
}
