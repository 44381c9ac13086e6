//! Immutable, versioned snapshots that request handlers read without locks (DESIGN §1:
//! "training never blocks predictions").
//!
//! `Snapshot<T>` is a thin wrapper over `arc_swap::ArcSwap`: readers take an `Arc<T>` (or a
//! cheaper guard) and keep a consistent view for as long as they hold it; the training worker
//! builds the next value off to the side and swaps it in atomically. Writers are serialised
//! by `update`'s read-copy-update loop, so two publishers never lose each other's change.
use std::any::Any;
use std::collections::BTreeMap;
use std::sync::Arc;

use arc_swap::ArcSwap;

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
    /// once if another publisher wins a race, so it must be free of side effects).
    pub fn update(&self, f: impl Fn(&T) -> T) {
        self.current.rcu(|cur| Arc::new(f(cur)));
    }
}

impl<T: Default> Default for Snapshot<T> {
    fn default() -> Self {
        Snapshot::new(T::default())
    }
}

/// The in-memory model of one region, as the learner builds it. Type-erased here so that the
/// service framework does not depend on the learner; the learner downcasts
/// (`model.downcast_ref::<ItsType>()`). When the learner lands, this alias can become its
/// concrete type without touching the worker.
pub type RegionModel = dyn Any + Send + Sync;

/// One region's published model.
#[derive(Clone)]
pub struct RegionSnapshot {
    /// The version stored in the `models` table with it.
    pub version: i64,
    pub model: Arc<RegionModel>,
}

impl std::fmt::Debug for RegionSnapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RegionSnapshot")
            .field("version", &self.version)
            .finish_non_exhaustive()
    }
}

/// Every published model, by (scene id, region id). `generation` counts publications, so a
/// reader can tell two snapshots apart cheaply.
#[derive(Clone, Debug, Default)]
pub struct Models {
    pub generation: u64,
    pub regions: BTreeMap<(i64, i64), RegionSnapshot>,
}

impl Models {
    /// A copy with one region's model replaced.
    pub fn with_region(&self, scene_id: i64, region: i64, snapshot: RegionSnapshot) -> Models {
        let mut next = self.clone();
        next.generation += 1;
        next.regions.insert((scene_id, region), snapshot);
        next
    }

    pub fn region(&self, scene_id: i64, region: i64) -> Option<&RegionSnapshot> {
        self.regions.get(&(scene_id, region))
    }

    /// (region, version) of every published model of a scene, by region.
    pub fn versions(&self, scene_id: i64) -> Vec<(i64, i64)> {
        self.regions
            .range((scene_id, i64::MIN)..=(scene_id, i64::MAX))
            .map(|(&(_, region), s)| (region, s.version))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readers_keep_their_view_while_writers_publish() {
        let holder = Snapshot::new(Models::default());
        let before = holder.load();
        holder.update(|m| {
            m.with_region(
                1,
                0,
                RegionSnapshot {
                    version: 3,
                    model: Arc::new(42u32),
                },
            )
        });
        assert!(before.regions.is_empty());
        let after = holder.load();
        assert_eq!(after.generation, 1);
        assert_eq!(after.versions(1), vec![(0, 3)]);
        assert!(after.versions(2).is_empty());
        let model = &after.region(1, 0).unwrap().model;
        assert_eq!(model.downcast_ref::<u32>(), Some(&42));
    }

    #[test]
    fn concurrent_updates_are_not_lost() {
        let holder = Arc::new(Snapshot::new(Models::default()));
        let threads: Vec<_> = (0..4)
            .map(|t| {
                let holder = holder.clone();
                std::thread::spawn(move || {
                    for r in 0..50 {
                        holder.update(|m| {
                            m.with_region(
                                t,
                                r,
                                RegionSnapshot {
                                    version: 1,
                                    model: Arc::new(()),
                                },
                            )
                        });
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        let m = holder.load();
        assert_eq!(m.regions.len(), 200);
        assert_eq!(m.generation, 200);
    }
}
