//! The yardsticks of the service's prequential validation (issue 12): the k-NN one-step and
//! nearest-actions long-term references of [`crate::learning::reference`], fitted on the
//! scene's most recent trials, so that the dashboard's validation chart shows, beside
//! persistence and constant velocity, what an off-the-shelf regressor would do on the same data.
//!
//! Why the most recent trials and not every trial: the learner holds no trials (the trials table
//! is their only copy, DESIGN §9), and a reference over all of them would grow without bound.
//! [`RECENT_TRIALS`] trials are a few MiB and a k-d tree rebuilt in milliseconds per batch;
//! with 500 trials the references are the ones `experiment push` measures at 500.
use std::collections::VecDeque;
use std::sync::Arc;

use crate::features::FeatureScaling;
use crate::learning::evaluate::References;
use crate::trial::Trial;

/// Trials the references are fitted on (the newest ones).
pub const RECENT_TRIALS: usize = 500;

/// The newest trials of a scene and the references fitted on them. Not persisted: after a
/// start it is refilled from the store.
#[derive(Clone, Default)]
pub struct RecentReferences {
    trials: VecDeque<Trial>,
    fitted: Option<Arc<References>>,
}

impl RecentReferences {
    /// Whether it holds no trials (after a start, before it is refilled).
    pub fn is_empty(&self) -> bool {
        self.trials.is_empty()
    }

    /// The references, once fitted.
    pub fn fitted(&self) -> Option<&References> {
        self.fitted.as_deref()
    }

    /// Adds `trials` (oldest first), keeps the newest [`RECENT_TRIALS`] and refits on `scaling`.
    pub fn extend(&mut self, trials: impl IntoIterator<Item = Trial>, scaling: &FeatureScaling) {
        self.trials.extend(trials);
        while self.trials.len() > RECENT_TRIALS {
            self.trials.pop_front();
        }
        self.fitted = References::fit(self.trials.make_contiguous(), scaling).map(Arc::new);
    }
}

impl std::fmt::Debug for RecentReferences {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecentReferences")
            .field("trials", &self.trials.len())
            .field("fitted", &self.fitted.is_some())
            .finish()
    }
}
