//! Immutable, versioned snapshots that request handlers read without locks (DESIGN §1:
//! "training never blocks predictions").
//!
//! `Snapshot<T>` is a thin wrapper over `arc_swap::ArcSwap`: readers take an `Arc<T>` (or a
//! cheaper guard) and keep a consistent view for as long as they hold it; the training worker
//! builds the next value off to the side and swaps it in atomically. Writers are serialised
//! by `update`'s read-copy-update loop, so two publishers never lose each other's change.
use std::collections::BTreeMap;
use std::sync::Arc;

use arc_swap::ArcSwap;

use super::learner_job::SceneModel;
use crate::store::{RegionKey, SceneId, SceneRow};

/// A value published atomically and read lock-free.
pub struct Snapshot<T> {
    current: ArcSwap<T>,
}

impl<T> Snapshot<T> {
    pub fn new(value: T) -> Snapshot<T> {
        Snapshot {
            current: ArcSwap::from_pointee(value),
        }
    }

    /// The current value; cheap, lock-free, and stable while held.
    pub fn load(&self) -> Arc<T> {
        self.current.load_full()
    }

    /// Replaces the value.
    pub fn publish(&self, value: T) {
        self.current.store(Arc::new(value));
    }

    /// Derives the next value from the current one (read-copy-update; `f` may run more than
    /// once if another publisher wins a race, so it must be free of side effects). Returns the
    /// value it replaced, so that the caller chooses the thread that frees it.
    pub fn update(&self, f: impl Fn(&T) -> T) -> Arc<T> {
        self.current.rcu(|cur| Arc::new(f(cur)))
    }
}

impl<T: Default> Default for Snapshot<T> {
    fn default() -> Self {
        Snapshot::new(T::default())
    }
}

/// One scene's published model: the learner (its regions behind shared handles) and what the
/// service keeps beside it.
#[derive(Clone)]
pub struct SceneSnapshot {
    /// The scene model's version: the version of its head row in the `models` table, bumped
    /// by every training run that produced a model.
    pub version: i64,
    pub model: Arc<SceneModel>,
}

impl std::fmt::Debug for SceneSnapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneSnapshot")
            .field("version", &self.version)
            .finish_non_exhaustive()
    }
}

/// Everything published: each scene's model by scene id, and the scene rows by name (so that
/// a request resolves its scene without a database round trip; scene rows do not change once
/// created). `generation` counts publications, so a reader can tell two snapshots apart
/// cheaply.
#[derive(Clone, Debug, Default)]
pub struct Models {
    pub generation: u64,
    pub scenes: BTreeMap<SceneId, SceneSnapshot>,
    pub scene_rows: BTreeMap<String, Arc<SceneRow>>,
}

impl Models {
    /// A copy with one scene's model replaced.
    pub fn with_scene(&self, scene_id: SceneId, snapshot: SceneSnapshot) -> Models {
        let mut next = self.clone();
        next.generation += 1;
        next.scenes.insert(scene_id, snapshot);
        next
    }

    /// A copy that caches a scene row.
    pub fn with_scene_row(&self, row: SceneRow) -> Models {
        let mut next = self.clone();
        next.scene_rows.insert(row.name.clone(), Arc::new(row));
        next
    }

    pub fn scene(&self, scene_id: SceneId) -> Option<&SceneSnapshot> {
        self.scenes.get(&scene_id)
    }

    pub fn scene_row(&self, name: &str) -> Option<&Arc<SceneRow>> {
        self.scene_rows.get(name)
    }

    /// (region, version) of every stored region model of a scene, by region.
    pub fn versions(&self, scene_id: SceneId) -> Vec<(RegionKey, i64)> {
        self.scenes.get(&scene_id).map_or_else(Vec::new, |s| {
            s.model
                .region_versions
                .iter()
                .map(|(&r, &v)| (RegionKey::from(r), v))
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::params::LearnerParams;

    fn snapshot(version: i64) -> SceneSnapshot {
        let mut model = SceneModel::new(LearnerParams::default());
        model.region_versions.insert(0, version);
        SceneSnapshot {
            version,
            model: Arc::new(model),
        }
    }

    #[test]
    fn readers_keep_their_view_while_writers_publish() {
        let holder = Snapshot::new(Models::default());
        let before = holder.load();
        holder.update(|m| m.with_scene(SceneId(1), snapshot(3)));
        assert!(before.scenes.is_empty());
        let after = holder.load();
        assert_eq!(after.generation, 1);
        assert_eq!(after.versions(SceneId(1)), vec![(RegionKey::ROOT, 3)]);
        assert!(after.versions(SceneId(2)).is_empty());
        assert_eq!(after.scene(SceneId(1)).unwrap().version, 3);
    }

    #[test]
    fn concurrent_updates_are_not_lost() {
        let holder = Arc::new(Snapshot::new(Models::default()));
        let threads: Vec<_> = (0..4)
            .map(|t| {
                let holder = holder.clone();
                std::thread::spawn(move || {
                    for r in 0..50 {
                        holder.update(|m| m.with_scene(SceneId(t * 100 + r), snapshot(1)));
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        let m = holder.load();
        assert_eq!(m.scenes.len(), 200);
        assert_eq!(m.generation, 200);
    }
}
