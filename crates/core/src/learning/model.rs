//! What a learner is made of, as a store keeps it: per region its [`RegionModel`] (quantizers,
//! machines, local maps, the keys of its trials, bounded histories), and the [`LearnerHead`]
//! beside them (parameters, scaling, region tree, action log). Histories are bounded by
//! [`compact`] (DESIGN §9).
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::carry::CarryStats;
use super::decode::LocalMaps;
use super::params::LearnerParams;
use super::policy::Mode;
use super::regions::{RegionId, RegionTree};
use super::rest_poses::RestPoses;
use super::start_poses::StartPoses;
use crate::features::FeatureScaling;
use crate::quantize::RobustGng;
use crate::ssm::Machine;
use crate::trial::{Action, Behavior, Pose, Trial};

/// How a trial is named: the service's trial id, or the arrival index in library use.
pub type TrialKey = u64;

/// Thins a history in place once it holds more than `cap` entries: the newest `cap / 2` stay,
/// every other older one goes. Repeated, this keeps the whole time span at a resolution that
/// halves with age, in at most `cap` entries.
pub fn compact<T>(v: &mut Vec<T>, cap: usize) {
    if cap < 2 || v.len() <= cap {
        return;
    }
    let old = v.len() - cap / 2;
    let mut k = 0;
    v.retain(|_| {
        let keep = k >= old || k % 2 == 0;
        k += 1;
        keep
    });
}

/// One point of a region's reward history.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardPoint {
    /// Number of trials learnt by the whole learner when this was recorded.
    pub iteration: usize,
    pub norm_error_l: f64,
    /// Mean of the region's kept prequential errors at that time (the dashboard's action map).
    #[serde(default)]
    pub error: Option<f64>,
    /// Its learning-progress reward at that time ([`super::progress::reward`]).
    #[serde(default)]
    pub progress: Option<f64>,
}

/// What [`super::learner::Learner::extract_machines`] makes of a region, for [`super::learner::Learner::set_machines`].
#[derive(Clone, Debug)]
pub struct RegionMachines {
    pub trajectory: Machine,
    pub concept: Machine,
    pub local_maps: Option<LocalMaps>,
    /// The motor commands of the trials the machines were extracted from.
    pub motors: Vec<Pose>,
}

/// What a region owns.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionModel {
    /// The trials the region learns from (at most `max_region_trials`; see the module docs).
    pub trials: Vec<TrialKey>,
    /// Trials ever routed to the region (a split region keeps its count).
    #[serde(default)]
    pub trial_count: usize,
    pub input_quantizer: Option<RobustGng>,
    pub output_quantizer: Option<RobustGng>,
    pub trajectory: Option<Machine>,
    pub concept: Option<Machine>,
    /// Local linear maps of the output per input node (refitted with the machines). Shared:
    /// they are most of a region's memory, and a job that copies the region to learn a trial
    /// there replaces them when it re-extracts, so the copy need not hold a second set.
    #[serde(default)]
    pub local_maps: Option<Arc<LocalMaps>>,
    /// The motor commands of the trials the machines were extracted from: where in the action
    /// space the model has data ([`super::learner::Learner::predicting_region`]).
    #[serde(default)]
    pub motors: Vec<Pose>,
    /// The machines no longer reflect the quantizers and trials.
    pub stale: bool,
    /// Bumped each time the machines are rebuilt.
    pub version: u64,
    pub rewards: Vec<RewardPoint>,
    /// The last prequential one-step errors (NRMSE of each trial predicted before it was
    /// learnt; at most 2w of them, [`super::progress`]), oldest first. Children start from
    /// their parent's.
    #[serde(default)]
    pub errors: Vec<f64>,
    /// The behaviours of the last 2w trials the region took, oldest first (a split's children
    /// take those of the parent's trials on their side): how uncertain its outcomes are
    /// ([`super::progress::impurity`]).
    #[serde(default)]
    pub behaviors: Vec<Behavior>,
    /// Trials the region took since its quantizers were last fitted (see
    /// [`super::params::LearnerParams::refit_share`]).
    #[serde(default)]
    pub unfitted: usize,
}

/// The part of a region that a trial its full reservoir rejects changes: how many trials were
/// routed to it, its reward history and its prequential errors; and the part a trial it
/// admits without a refit changes (its trials' keys and the count of such trials, see
/// [`super::params::LearnerParams::refit_share`]). A store can keep it in a row of its own,
/// so that such a trial writes a few kilobytes instead of the region's whole model.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionHistory {
    pub trial_count: usize,
    pub rewards: Vec<RewardPoint>,
    pub errors: Vec<f64>,
    #[serde(default)]
    pub behaviors: Vec<Behavior>,
    /// `None` in rows written before admissions could go without a refit: the region row's
    /// trials stand.
    #[serde(default)]
    pub trials: Option<Vec<TrialKey>>,
    #[serde(default)]
    pub unfitted: usize,
}

impl RegionModel {
    pub fn history(&self) -> RegionHistory {
        RegionHistory {
            trial_count: self.trial_count,
            rewards: self.rewards.clone(),
            errors: self.errors.clone(),
            behaviors: self.behaviors.clone(),
            trials: Some(self.trials.clone()),
            unfitted: self.unfitted,
        }
    }

    /// Takes a newer history (see [`RegionHistory`]) than the one it was stored with.
    pub fn set_history(&mut self, h: RegionHistory) {
        self.trial_count = h.trial_count;
        self.rewards = h.rewards;
        self.errors = h.errors;
        self.behaviors = h.behaviors;
        if let Some(trials) = h.trials {
            self.trials = trials;
            self.unfitted = h.unfitted;
        }
    }

    /// Whether the region has current machines to predict with.
    pub fn predicts(&self) -> bool {
        !self.stale
            && self.input_quantizer.is_some()
            && self.output_quantizer.is_some()
            && self.trajectory.is_some()
            && self.concept.is_some()
    }

    pub fn reward(&self) -> Option<f64> {
        self.rewards.last().map(|r| r.norm_error_l)
    }

    /// Drops its quantizers' training state ([`RobustGng::strip_training`]): what a model that
    /// only predicts does not need.
    pub fn strip_training(&mut self) {
        for q in [&mut self.input_quantizer, &mut self.output_quantizer]
            .into_iter()
            .flatten()
        {
            q.strip_training();
        }
    }

    /// Whether its quantizers (if any) can be trained.
    pub fn has_training_state(&self) -> bool {
        [&self.input_quantizer, &self.output_quantizer]
            .into_iter()
            .flatten()
            .all(|q| q.has_training_state())
    }
}

/// One logged choice of the next action (Figs. 35–37).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionRecord {
    pub iteration: usize,
    pub action: Action,
    pub region: RegionId,
    pub mode: Mode,
    pub reward: Option<f64>,
}

/// The part of a learner that is not per region: what a store keeps in one row beside the
/// region rows (see [`super::learner::Learner::head`] and [`super::learner::Learner::from_parts`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerHead {
    pub params: LearnerParams,
    pub scaling: Option<FeatureScaling>,
    pub tree: RegionTree,
    pub learnt: usize,
    pub next_key: TrialKey,
    /// Raw trials waiting for the normalisation (fewer than `scaling_trials`).
    pub backlog: Vec<(TrialKey, Trial)>,
    pub actions: Vec<ActionRecord>,
    /// (position in learning order, 1-based; motor command) of the latest learnt trials,
    /// compacted like every history.
    pub motors: Vec<(usize, Pose)>,
    /// The sums behind the residual carry ([`super::carry`]).
    #[serde(default)]
    pub carry: CarryStats,
    /// The poses the trials came to rest in ([`super::rest_poses`]).
    #[serde(default)]
    pub rest: RestPoses,
    /// Where the trials began ([`super::start_poses`]).
    #[serde(default)]
    pub start: StartPoses,
}
