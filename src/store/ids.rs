//! Typed keys of the store's rows, so a scene id cannot be passed where a trial or queue id is
//! meant (all are SQLite integers), and the one conversion between the learner's region ids
//! (indices into its tree) and the store's region column lives here.
use serde::{Deserialize, Serialize};

use crate::learning::regions::RegionId;

/// A scene's row id.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, sqlx::Type,
)]
#[sqlx(transparent)]
#[serde(transparent)]
pub struct SceneId(pub i64);

impl std::fmt::Display for SceneId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// The `region` column of trials, queue, run and model rows: a region of the scene's tree
/// (≥ 0), or a part of a model that a training job names itself (the learner's head row is
/// [`RegionKey::HEAD`], a region's history row [`RegionKey::history_of`] it).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, sqlx::Type,
)]
#[sqlx(transparent)]
#[serde(transparent)]
pub struct RegionKey(pub i64);

impl RegionKey {
    /// The root region, under which the training queue of a scene is kept.
    pub const ROOT: RegionKey = RegionKey(0);
    /// The row of a scene's model that is not one region's (the learner's head).
    pub const HEAD: RegionKey = RegionKey(-1);

    /// The tree region this key names; `None` for [`RegionKey::HEAD`] and history rows.
    pub fn region(self) -> Option<RegionId> {
        RegionId::try_from(self.0).ok()
    }

    /// The row of region `r`'s history alone (−2 − r: below the head, so that a scene's rows
    /// in key order give the histories, then the head, then the regions).
    pub fn history_of(r: RegionId) -> RegionKey {
        RegionKey(-2 - r as i64)
    }

    /// The region whose history row this key names, if it names one.
    pub fn history_region(self) -> Option<RegionId> {
        (-2i64)
            .checked_sub(self.0)
            .and_then(|r| RegionId::try_from(r).ok())
    }
}

impl std::fmt::Display for RegionKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl From<RegionId> for RegionKey {
    fn from(r: RegionId) -> RegionKey {
        // A tree has at most `max_leaves` (≤ 2^31) regions: the cast cannot wrap.
        RegionKey(r as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn region_keys_name_tree_regions_or_the_head() {
        assert_eq!(RegionKey::from(7).region(), Some(7));
        assert_eq!(RegionKey::HEAD.region(), None);
        assert_eq!(RegionKey::HEAD.history_region(), None);
        assert_eq!(RegionKey::ROOT.history_region(), None);
        for r in [0, 1, 511] {
            let h = RegionKey::history_of(r);
            assert_eq!((h.region(), h.history_region()), (None, Some(r)));
            assert!(h < RegionKey::HEAD);
        }
        assert_eq!(RegionKey::ROOT.region(), Some(0));
        assert_eq!(serde_json::to_string(&SceneId(3)).unwrap(), "3");
    }
}
