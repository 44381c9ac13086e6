//! The learner: trials in, per-region quantizers and machines out (thesis Algorithm 3, §6.2).
//!
//! Each trial is routed by its motor command to a leaf of the [`RegionTree`]. The leaf's
//! input quantizer Λ_i (18-D inputs i(t)) and output quantizer Λ_o (6-D motions o(t)) are
//! warm-started with RobustGNG on the leaf's grown data set; the normErrorL of Λ_i (Def. 15) is
//! recorded as the region's intrinsic reward. A leaf that reaches φ trials is cut in two by
//! criterion Γ; each child inherits the parent's quantizers, drops the nodes that are
//! dislocated on its own data (Eq. 21) and trains on. Machines are re-extracted with CrySSMEx
//! ([`Learner::rebuild_machines`]) for regions whose data changed: a trajectory machine (outputs
//! Λ_o(o(t))) and a concept machine (outputs the 15 combined behaviour symbols).
//!
//! Readings where the thesis is silent:
//! - Normalisation (Def. 5) is fitted once on the scene's first `scaling_trials` trials and
//!   frozen: quantizers live in the normalised space, so a change would invalidate them. Trials
//!   that arrive before that are kept and learnt, in order, the moment the scaling exists.
//! - Behaviour labels are the trial's own when it carries them (the simulator labels), and are
//!   computed from the poses with the configured thresholds otherwise, so a real robot does not
//!   have to label anything.
//! - An inner region (one that was split) keeps its reward history, for the plots, but drops
//!   its quantizers and machines: only leaves predict.
//! - Every RobustGNG fit gets its own seed derived from the learner's seed, the region and the
//!   space, so the whole learner is a function of (seed, trials in order).
//!
//! Bounded state (a service runs for weeks, DESIGN §9):
//! - A region learns from at most `max_region_trials` trials: all of them until then, a uniform
//!   reservoir sample (Algorithm R, seeded) after. It names them by [`TrialKey`]; their features
//!   are *resident* (held in memory) only while needed: [`Learner::learn`] keeps them (library
//!   and experiment use), the service drops them after each batch
//!   ([`Learner::drop_resident`]) and reloads a region's trials from its store before touching
//!   the region ([`Learner::missing_trials`], [`Learner::add_resident`]).
//! - A region refits once the trials that entered it since its last fit make up
//!   `refit_share` of its trials, not for each (with the default, only regions well past φ,
//!   which may not split, put a refit off): until then they only change its keys (a history
//!   row for a store).
//! - A region splits only if both children keep at least `min_region_share` of the action
//!   space, measured on reference motor commands sampled from it
//!   ([`Learner::set_reference_motors`]); without references, only `max_leaves` bounds the
//!   tree. A region that may not split keeps learning (on its reservoir).
//! - Reward histories and the action log are compacted ([`compact`]) past `history_cap`.
//! - Regions are behind `Arc`s: cloning a learner shares every region, and changing one copies
//!   only that one; [`Learner::take_changed`] names the regions changed since the last call,
//!   and separately those whose history alone changed, so a store writes only those (and of
//!   the latter only the history).
use std::collections::{BTreeSet, HashMap};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::carry::CarryStats;
use super::contact;
use super::decode::{self, LocalMapParams, LocalMaps};
use super::model::{
    ActionRecord, LearnerHead, RegionMachines, RegionModel, RewardPoint, TrialKey, compact,
};
use super::params::{ConceptDecoding, LearnerParams, RegionChoice};
use super::policy::Choice;
use super::prepared::Prepared;
use super::progress::{self, ProgressParams, RewardKind};
use super::regions::{RegionId, RegionTree, Split, TrialSummary, best_split_where};
use super::rest_poses::RestPoses;
use super::start_poses::StartPoses;
use crate::features::{
    FeatureScaling, FilterParams, INPUT_DIM, OUTPUT_DIM, OUTPUT_POSITION_DIM, STATE_DIM,
};
use crate::quantize::{self, Points, RobustGng};
use crate::ssm::{self, Sequence};
use crate::trial::{Action, Behavior, Pose, Trial};

/// Why the learner refused a trial or a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    #[error("invalid trial: {0}")]
    Trial(#[from] crate::trial::TrialError),
    #[error("quantizer: {0}")]
    Quantizer(#[from] quantize::Error),
    #[error("machine extraction: {0}")]
    Machine(#[from] ssm::Error),
    #[error(transparent)]
    NotResident(#[from] NotResident),
    /// The region's quantizers were stripped of their training state
    /// ([`Learner::strip_training`]); nothing was changed.
    #[error("region {region}'s training state is not loaded; restore it before learning there")]
    NoTrainingState { region: RegionId },
}

/// What happened to a learnt trial.
#[derive(Clone, Debug, PartialEq)]
pub struct Learnt {
    pub index: usize,
    pub region: RegionId,
    /// Set when the trial made its region split.
    pub split: Option<(RegionId, [RegionId; 2])>,
    /// The trial waits for the normalisation (fewer than `scaling_trials` so far).
    pub deferred: bool,
}

/// The whole learner state. Serialises and reloads into an identical learner, except for the
/// resident trial features and the reference motor commands, which the owner supplies again
/// (equality ignores them, and the set of regions changed since the last store).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Learner {
    pub(crate) params: LearnerParams,
    pub(crate) scaling: Option<FeatureScaling>,
    pub(crate) tree: RegionTree,
    pub(crate) regions: Vec<Arc<RegionModel>>,
    /// Trials learnt (not counting the backlog).
    pub(crate) learnt: usize,
    pub(crate) next_key: TrialKey,
    /// Raw trials waiting for the normalisation.
    pub(crate) backlog: Vec<(TrialKey, Trial)>,
    pub(crate) actions: Vec<ActionRecord>,
    pub(crate) motors: Vec<(usize, Pose)>,
    /// The sums behind the residual carry ρ ([`super::carry`]).
    #[serde(default)]
    pub(crate) carry: CarryStats,
    /// The poses the trials came to rest in ([`super::rest_poses`]).
    #[serde(default)]
    pub(crate) rest: RestPoses,
    /// Where the trials began ([`super::start_poses`]).
    #[serde(default)]
    pub(crate) start: StartPoses,
    /// Features of the trials the reservoirs name, while they are in memory.
    #[serde(skip)]
    pub(crate) resident: HashMap<TrialKey, Arc<Prepared>>,
    /// Motor commands sampled from the action space, for the minimum region share.
    #[serde(skip)]
    pub(crate) references: Arc<Vec<Pose>>,
    /// Regions changed since the last [`Learner::take_changed`].
    #[serde(skip)]
    pub(crate) changed: BTreeSet<RegionId>,
    /// Regions whose history changed since then ([`RegionHistory`](super::model::RegionHistory)).
    #[serde(skip)]
    history_changed: BTreeSet<RegionId>,
    /// Quantizer fits put off by [`Learner::learn_deferred`], in the order they fell due.
    #[serde(skip)]
    deferred: Vec<DeferredFit>,
}

impl PartialEq for Learner {
    fn eq(&self, other: &Learner) -> bool {
        self.params == other.params
            && self.scaling == other.scaling
            && self.tree == other.tree
            && self.regions == other.regions
            && self.learnt == other.learnt
            && self.next_key == other.next_key
            && self.backlog == other.backlog
            && self.actions == other.actions
            && self.motors == other.motors
            && self.carry == other.carry
            && self.rest == other.rest
            && self.start == other.start
    }
}

/// What [`Learner::take_changed`] names for a store to write.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Changes {
    /// Regions whose model changed (the history with it).
    pub regions: BTreeSet<RegionId>,
    /// Other regions whose [`RegionHistory`](super::model::RegionHistory) changed.
    pub histories: BTreeSet<RegionId>,
}

impl Changes {
    pub fn is_empty(&self) -> bool {
        self.regions.is_empty() && self.histories.is_empty()
    }
}

/// A region's trials are not resident: the caller must supply them first.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("region {region}: {} of its trials are not in memory", missing.len())]
pub struct NotResident {
    pub region: RegionId,
    pub missing: Vec<TrialKey>,
}

impl Learner {
    pub fn new(params: LearnerParams) -> Learner {
        Learner {
            params,
            scaling: None,
            tree: RegionTree::new(),
            regions: vec![Arc::new(RegionModel::default())],
            learnt: 0,
            next_key: 0,
            backlog: Vec::new(),
            actions: Vec::new(),
            motors: Vec::new(),
            carry: CarryStats::default(),
            rest: RestPoses::default(),
            start: StartPoses::default(),
            resident: HashMap::new(),
            references: Arc::new(Vec::new()),
            changed: BTreeSet::from([0]),
            history_changed: BTreeSet::new(),
            deferred: Vec::new(),
        }
    }

    /// A learner whose normalisation is given (e.g. stored with a scene), not fitted.
    pub fn with_scaling(params: LearnerParams, scaling: FeatureScaling) -> Learner {
        let mut l = Learner::new(params);
        l.scaling = Some(scaling);
        l
    }

    /// Everything but the regions, for a store.
    pub fn head(&self) -> LearnerHead {
        LearnerHead {
            params: self.params.clone(),
            scaling: self.scaling.clone(),
            tree: self.tree.clone(),
            learnt: self.learnt,
            next_key: self.next_key,
            backlog: self.backlog.clone(),
            actions: self.actions.clone(),
            motors: self.motors.clone(),
            carry: self.carry,
            rest: self.rest.clone(),
            start: self.start.clone(),
        }
    }

    /// Reassembles a learner from its head and one model per region of the head's tree
    /// (regions missing from `regions` start empty).
    pub fn from_parts(
        head: LearnerHead,
        regions: impl IntoIterator<Item = (RegionId, Arc<RegionModel>)>,
    ) -> Learner {
        let mut models: Vec<Arc<RegionModel>> = (0..head.tree.len())
            .map(|_| Arc::new(RegionModel::default()))
            .collect();
        for (id, m) in regions {
            if let Some(slot) = models.get_mut(id) {
                *slot = m;
            }
        }
        Learner {
            params: head.params,
            scaling: head.scaling,
            tree: head.tree,
            regions: models,
            learnt: head.learnt,
            next_key: head.next_key,
            backlog: head.backlog,
            actions: head.actions,
            motors: head.motors,
            carry: head.carry,
            rest: head.rest,
            start: head.start,
            resident: HashMap::new(),
            references: Arc::new(Vec::new()),
            changed: BTreeSet::new(),
            history_changed: BTreeSet::new(),
            deferred: Vec::new(),
        }
    }

    /// The region models as shared handles (a store encodes them one by one).
    pub fn region_handles(&self) -> &[Arc<RegionModel>] {
        &self.regions
    }

    /// Regions changed since the last call: learnt, split or re-extracted, and apart from
    /// those, regions of which only the history changed (trials their reservoirs rejected).
    pub fn take_changed(&mut self) -> Changes {
        debug_assert!(self.deferred.is_empty(), "fits still deferred");
        let regions = std::mem::take(&mut self.changed);
        let histories = std::mem::take(&mut self.history_changed)
            .difference(&regions)
            .copied()
            .collect();
        Changes { regions, histories }
    }

    /// Motor commands sampled uniformly from the action space: a region's share of the action
    /// space is the share of these it holds.
    pub fn set_reference_motors(&mut self, motors: Vec<Pose>) {
        self.references = Arc::new(motors);
    }

    pub fn has_reference_motors(&self) -> bool {
        !self.references.is_empty()
    }

    pub fn params(&self) -> &LearnerParams {
        &self.params
    }
    /// Changes how queries' histories are filtered (trials already learnt keep the features
    /// they were prepared with), for experiments.
    pub fn set_filter(&mut self, filter: FilterParams) {
        self.params.filter = filter;
    }
    /// Changes how behaviours are decoded, for experiments.
    pub fn set_concept_decoding(&mut self, c: ConceptDecoding) {
        self.params.concept_decoding = c;
    }
    /// Changes which leaf answers predictions, for experiments.
    pub fn set_region_choice(&mut self, choice: RegionChoice) {
        self.params.region_choice = choice;
    }
    pub fn scaling(&self) -> Option<&FeatureScaling> {
        self.scaling.as_ref()
    }
    pub fn tree(&self) -> &RegionTree {
        &self.tree
    }
    pub fn region(&self, id: RegionId) -> Option<&RegionModel> {
        self.regions.get(id).map(|r| r.as_ref())
    }
    pub fn regions(&self) -> &[Arc<RegionModel>] {
        &self.regions
    }
    /// Trials learnt (not counting the backlog).
    pub fn trials_learnt(&self) -> usize {
        self.learnt
    }
    /// Trials waiting for the normalisation.
    pub fn backlog_len(&self) -> usize {
        self.backlog.len()
    }
    pub fn actions(&self) -> &[ActionRecord] {
        &self.actions
    }
    /// (position in learning order, motor command) of the latest learnt trials (compacted).
    pub fn motor_log(&self) -> &[(usize, Pose)] {
        &self.motors
    }
    /// Total states of the leaves' trajectory machines.
    pub fn machine_states(&self) -> usize {
        self.tree
            .leaves()
            .filter_map(|r| self.regions[r].trajectory.as_ref())
            .map(|m| m.n_states())
            .sum()
    }
    pub fn leaves(&self) -> Vec<RegionId> {
        self.tree.leaves().collect()
    }

    /// Keys of the trials the leaf of motor command `m` learns from that are not resident:
    /// what a caller that dropped them must [`Learner::add_resident`] before learning a trial
    /// with that motor command.
    pub fn missing_trials(&self, m: &Pose) -> Vec<TrialKey> {
        if self.scaling.is_none() {
            return Vec::new();
        }
        self.missing_of(self.tree.route(m))
    }

    /// Keys of a region's trials that are not resident.
    pub fn missing_of(&self, region: RegionId) -> Vec<TrialKey> {
        self.regions.get(region).map_or_else(Vec::new, |r| {
            r.trials
                .iter()
                .copied()
                .filter(|k| !self.resident.contains_key(k))
                .collect()
        })
    }

    /// Makes a trial's features resident again (it must be the trial learnt under `key`).
    pub fn add_resident(&mut self, key: TrialKey, trial: &Trial) {
        if let Some(scaling) = &self.scaling {
            let p = Prepared::new(
                trial.clone(),
                scaling,
                &self.params.labels,
                &self.params.filter,
            );
            self.resident.insert(key, Arc::new(p));
        }
    }

    /// Drops every resident trial's features (the learner stays valid; regions touched later
    /// need their trials again).
    pub fn drop_resident(&mut self) {
        self.resident = HashMap::new();
    }

    /// Trials whose features are in memory.
    pub fn resident_len(&self) -> usize {
        self.resident.len()
    }

    /// Learns one trial: routing, quantizer warm start, reward, split. Machines are left stale;
    /// call [`Learner::rebuild_machines`] (the service does so in its background worker).
    pub fn learn(&mut self, trial: Trial) -> Result<Learnt, LearnError> {
        let key = self.next_key;
        self.learn_keyed(key, trial)
    }

    /// [`Learner::learn`] under a caller's key (the service's trial id); keys must grow.
    pub fn learn_keyed(&mut self, key: TrialKey, trial: Trial) -> Result<Learnt, LearnError> {
        let learnt = self.learn_deferred(key, trial, 0);
        let fitted = self.fit_deferred(0);
        let learnt = learnt?;
        fitted?;
        Ok(learnt)
    }

    /// [`Learner::learn_keyed`], except that the quantizer fits the trial calls for may be put
    /// off until [`Learner::fit_deferred`], which runs the fits of many regions side by side.
    /// The result is the same: a fit is put off with everything it reads, and its region
    /// neither predicts meanwhile (nor would it with the fit done: its machines are stale) nor
    /// learns (a trial routed there first runs the deferred fits, on `threads` threads).
    /// Until `fit_deferred`, ask the learner only for what the next trial needs
    /// ([`Learner::missing_trials`], [`Learner::cold_region`] and their counterparts).
    pub fn learn_deferred(
        &mut self,
        key: TrialKey,
        trial: Trial,
        threads: usize,
    ) -> Result<Learnt, LearnError> {
        trial.validate(&self.params.limits)?;
        let region = self.tree.route(&trial.motor_command);
        if self.scaling.is_some() {
            self.check_learnable(region)?;
        }
        self.next_key = self.next_key.max(key + 1);
        if self.scaling.is_none() {
            self.backlog.push((key, trial));
            if self.backlog.len() < self.params.scaling_trials.max(1) {
                return Ok(Learnt {
                    index: self.learnt + self.backlog.len() - 1,
                    region,
                    split: None,
                    deferred: true,
                });
            }
            let trials: Vec<Trial> = self.backlog.iter().map(|(_, t)| t.clone()).collect();
            self.scaling = Some(FeatureScaling::fit(&trials));
            let backlog = std::mem::take(&mut self.backlog);
            let mut last = None;
            for (k, t) in backlog {
                last = Some(self.learn_scaled(k, t, threads)?);
            }
            return Ok(last.expect("backlog holds at least this trial"));
        }
        self.learn_scaled(key, trial, threads)
    }

    /// Runs the fits [`Learner::learn_deferred`] put off, on up to `threads` threads (0: one per
    /// quantizer), and records their regions' rewards as each fit would have when it fell due.
    /// The first error is returned once every fit ran.
    pub fn fit_deferred(&mut self, threads: usize) -> Result<(), LearnError> {
        if self.deferred.is_empty() {
            return Ok(());
        }
        let mut fits = std::mem::take(&mut self.deferred);
        // Two tasks per fit: a region's input and output quantizers are independent.
        let tasks: Vec<(usize, bool, Option<RobustGng>)> = fits
            .iter_mut()
            .enumerate()
            .flat_map(|(k, f)| [(k, true, f.input.take()), (k, false, f.output.take())])
            .collect();
        let fits = &fits;
        let fitted = crate::parallel::map_pulled(tasks, threads, |(k, is_input, mut q)| {
            let f = &fits[k];
            let (data, p, seed) = if is_input {
                (&f.inputs, &f.job.p_in, f.job.seed_in)
            } else {
                (&f.outputs, &f.job.p_out, f.job.seed_out)
            };
            let result = FitJob::fit(&mut q, data, p, seed);
            // The reward is normErrorL of the input quantizer on the region's inputs.
            let reward = match (&q, is_input && result.is_ok()) {
                (Some(q), true) => q.norm_error_l(data),
                _ => f64::NAN,
            };
            (q, result, reward)
        });
        let mut fitted = fitted.into_iter();
        let mut first_error = None;
        for f in fits {
            let (Some((q_in, r_in, reward)), Some((q_out, r_out, _))) =
                (fitted.next(), fitted.next())
            else {
                unreachable!("two results per fit");
            };
            let model = Arc::make_mut(&mut self.regions[f.region]);
            model.input_quantizer = q_in;
            model.output_quantizer = q_out;
            match r_in.and(r_out) {
                Ok(()) => f.job.record(model, reward),
                Err(e) => {
                    first_error.get_or_insert(LearnError::from(e));
                }
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    fn learn_scaled(
        &mut self,
        key: TrialKey,
        trial: Trial,
        threads: usize,
    ) -> Result<Learnt, LearnError> {
        let region = self.tree.route(&trial.motor_command);
        if self.deferred.iter().any(|f| f.region == region) {
            self.fit_deferred(threads)?;
        }
        self.check_learnable(region)?;
        // Predicted before it is learnt: the error this region's current model makes on it.
        if let Some(e) = progress::prequential_error(self, &trial) {
            let keep = self.progress_window();
            let errors = &mut Arc::make_mut(&mut self.regions[region]).errors;
            errors.push(e);
            keep_last(errors, keep);
            self.history_changed.insert(region);
        }
        if let Some(residuals) = self.map_residuals(&trial) {
            self.carry.add_trial(&residuals);
        }
        if let Some(last) = trial.steps.last() {
            self.rest.add(&last.object);
        }
        if let Some(first) = trial.steps.first() {
            self.start.add(&first.object);
        }
        let scaling = self
            .scaling
            .as_ref()
            .expect("scaling fitted before learning");
        let prepared = Prepared::new(trial, scaling, &self.params.labels, &self.params.filter);
        let motor = prepared.motor;
        let keep = self.progress_window();
        let behaviors = &mut Arc::make_mut(&mut self.regions[region]).behaviors;
        behaviors.push(prepared.behavior);
        keep_last(behaviors, keep);
        self.history_changed.insert(region);
        let index = self.learnt;
        self.learnt += 1;
        self.motors.push((self.learnt, motor));
        compact(&mut self.motors, self.params.history_cap);
        self.resident.insert(key, Arc::new(prepared));
        if self.admit(region, key) && !self.put_off_refit(region) {
            let points = self.region_points(region)?;
            self.defer_fit(region, points);
        } else {
            // The reservoir kept its trials, or took one without a refit yet: the quantizers,
            // machines and maps stay as they are. Only the reward history takes the new error.
            self.record_reward(region);
        }
        let mut split = None;
        let model = &self.regions[region];
        if model.trials.len() >= self.params.phi
            && model.trial_count >= self.params.phi
            && let Some(children) = self.split_region(region, threads)?
        {
            split = Some((region, children));
        }
        Ok(Learnt {
            index,
            region: self.tree.route(&motor),
            split,
            deferred: false,
        })
    }

    /// Drops every region's training state ([`RegionModel::strip_training`]) to keep only what
    /// predictions need in memory. Learning in a region needs its state back first
    /// ([`Learner::cold_region`], [`Learner::restore_training`]); the service reads it from the
    /// region's stored row. Regions shared with another learner are copied only if they still
    /// held their state.
    pub fn strip_training(&mut self) {
        for r in &mut self.regions {
            if !r.has_training_state() {
                continue;
            }
            Arc::make_mut(r).strip_training();
        }
    }

    /// The leaf a trial with motor command `m` would be learnt in, if its training state was
    /// stripped.
    pub fn cold_region(&self, m: &Pose) -> Option<RegionId> {
        let region = self.tree.route(m);
        (!self.regions[region].has_training_state()).then_some(region)
    }

    /// Gives `region` its training state back from `input` and `output`, its quantizers as
    /// they were stored before they were stripped. Refused, changing nothing, when they are
    /// other quantizers (a row of another version, say).
    pub fn restore_training(
        &mut self,
        region: RegionId,
        input: Option<RobustGng>,
        output: Option<RobustGng>,
    ) -> Result<(), LearnError> {
        let model = self
            .regions
            .get(region)
            .ok_or(LearnError::NoTrainingState { region })?;
        let restore = |mine: &Option<RobustGng>, theirs: Option<RobustGng>| match (mine, theirs) {
            (None, None) => Ok(None),
            (Some(q), _) if q.has_training_state() => Ok(Some(q.clone())),
            (Some(q), Some(full)) => {
                let mut q = q.clone();
                q.restore_training(full).map(|()| Some(q))
            }
            _ => Err(quantize::Error::NotTheSame),
        };
        let q_in = restore(&model.input_quantizer, input)?;
        let q_out = restore(&model.output_quantizer, output)?;
        let model = Arc::make_mut(&mut self.regions[region]);
        model.input_quantizer = q_in;
        model.output_quantizer = q_out;
        Ok(())
    }

    /// Whether a trial can be learnt in `region` now: its trials resident, its training state
    /// there.
    fn check_learnable(&self, region: RegionId) -> Result<(), LearnError> {
        let missing = self.missing_of(region);
        if !missing.is_empty() {
            return Err(NotResident { region, missing }.into());
        }
        if !self.regions[region].has_training_state() {
            return Err(LearnError::NoTrainingState { region });
        }
        Ok(())
    }

    /// Adds a trial to a region's trials: all of them up to `max_region_trials`, then a seeded
    /// reservoir sample (Algorithm R): the n-th trial replaces a random kept one with
    /// probability max/n. Whether the region's trials changed.
    fn admit(&mut self, region: RegionId, key: TrialKey) -> bool {
        let cap = self.reservoir_cap();
        let seed = self.seed(region, 3);
        let model = Arc::make_mut(&mut self.regions[region]);
        model.trial_count += 1;
        self.history_changed.insert(region);
        if model.trials.len() < cap {
            model.trials.push(key);
            return true;
        }
        let n = model.trial_count as u64;
        let j = (mix64(seed ^ n.wrapping_mul(0x9E37_79B9_7F4A_7C15)) % n) as usize;
        if j < cap {
            let evicted = std::mem::replace(&mut model.trials[j], key);
            self.resident.remove(&evicted);
            true
        } else {
            self.resident.remove(&key);
            false
        }
    }

    /// How many new trials a region of `trials` trials takes before it refits
    /// ([`LearnerParams::refit_share`]; at least one).
    fn refit_due(&self, trials: usize) -> usize {
        let share = self.params.refit_share.max(0.0);
        ((share * trials as f64).floor() as usize).max(1)
    }

    fn reservoir_cap(&self) -> usize {
        self.params.max_region_trials.max(self.params.phi).max(1)
    }

    /// Counts a trial `region` just took; whether its refit waits for more
    /// ([`LearnerParams::refit_share`]). The keys changed, so the store writes them, with the
    /// count, in the history row.
    fn put_off_refit(&mut self, region: RegionId) -> bool {
        let due = self.refit_due(self.regions[region].trials.len());
        let model = Arc::make_mut(&mut self.regions[region]);
        model.unfitted += 1;
        if model.unfitted < due {
            return true;
        }
        model.unfitted = 0;
        false
    }

    /// A reward point for a trial that did not change the region's data, or whose refit is put
    /// off: normErrorL as at the last fit (the same quantizer, on the points it was fitted on),
    /// error and progress from the new errors.
    fn record_reward(&mut self, region: RegionId) {
        let job = self.fit_job(region);
        let model = Arc::make_mut(&mut self.regions[region]);
        let norm_error_l = model.rewards.last().map_or(f64::NAN, |r| r.norm_error_l);
        job.record(model, norm_error_l);
        self.history_changed.insert(region);
    }

    fn region_points(&self, region: RegionId) -> Result<(Points, Points), LearnError> {
        let trials = &self.regions[region].trials;
        let mut inputs = Vec::new();
        let mut outputs = Vec::new();
        for k in trials {
            let p = self.prepared(region, *k)?;
            inputs.extend_from_slice(&p.inputs);
            outputs.extend_from_slice(&p.outputs);
        }
        Ok((
            Points::new(INPUT_DIM, inputs)?,
            Points::new(OUTPUT_DIM, outputs)?,
        ))
    }

    /// How many of a region's last prequential errors and behaviours it keeps: 2w
    /// ([`super::progress`]).
    fn progress_window(&self) -> usize {
        2 * self.params.policy.progress.window.max(1)
    }

    fn prepared(&self, region: RegionId, key: TrialKey) -> Result<&Prepared, LearnError> {
        self.resident.get(&key).map(|p| p.as_ref()).ok_or_else(|| {
            NotResident {
                region,
                missing: self.missing_of(region),
            }
            .into()
        })
    }

    fn seed(&self, region: RegionId, space: u64) -> u64 {
        // SplitMix64-style mixing so that neighbouring regions get unrelated streams.
        let z = self
            .params
            .seed
            .wrapping_add((region as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .wrapping_add(space.wrapping_mul(0xBF58_476D_1CE4_E5B9));
        mix64(z)
    }

    /// Puts off the fit of `region`'s quantizers on `points` (see [`Learner::learn_deferred`]).
    /// The quantizers wait in the fit, so the region does not predict until it ran.
    fn defer_fit(&mut self, region: RegionId, (inputs, outputs): (Points, Points)) {
        let job = self.fit_job(region);
        self.changed.insert(region);
        let model = Arc::make_mut(&mut self.regions[region]);
        model.stale = true;
        model.unfitted = 0;
        self.deferred.push(DeferredFit {
            region,
            job,
            inputs,
            outputs,
            input: model.input_quantizer.take(),
            output: model.output_quantizer.take(),
        });
    }

    /// What fitting a region's quantizers needs besides its model and points.
    fn fit_job(&self, region: RegionId) -> FitJob {
        FitJob {
            seed_in: self.seed(region, 1),
            seed_out: self.seed(region, 2),
            p_in: self.params.input_quantizer.clone(),
            p_out: self.params.output_quantizer.clone(),
            cap: self.params.history_cap,
            iteration: self.learnt,
            progress: self.params.policy.progress,
        }
    }

    /// The cuts of `region` that leave both children their minimum share of the references
    /// (every cut without references).
    fn cut_filter(&self, region: RegionId) -> impl Fn(&Split) -> bool + '_ {
        let min = (self.params.min_region_share * self.references.len() as f64).ceil() as usize;
        let inside: Vec<&Pose> = if self.params.min_region_share > 0.0 {
            self.references
                .iter()
                .filter(|m| self.tree.route(m) == region)
                .collect()
        } else {
            Vec::new()
        };
        move |split: &Split| {
            if self.references.is_empty() || self.params.min_region_share <= 0.0 {
                return true;
            }
            let upper = inside.iter().filter(|m| split.side(m) == 1).count();
            upper >= min.max(1) && inside.len() - upper >= min.max(1)
        }
    }

    /// Criterion Γ on a full leaf; `None` when its trials cannot be cut (or the tree may not
    /// grow: see the module docs).
    fn split_region(
        &mut self,
        region: RegionId,
        threads: usize,
    ) -> Result<Option<[RegionId; 2]>, LearnError> {
        if self.tree.leaves().count() >= self.params.max_leaves.max(1) {
            return Ok(None);
        }
        let summaries: Vec<TrialSummary> = self.regions[region]
            .trials
            .iter()
            .map(|&k| self.prepared(region, k).map(|p| p.summary.clone()))
            .collect::<Result<_, _>>()?;
        let Some(choice) = best_split_where(&summaries, self.cut_filter(region)) else {
            return Ok(None);
        };
        // The children start from the parent's quantizers: its own fit must have run.
        if self.deferred.iter().any(|f| f.region == region) {
            self.fit_deferred(threads)?;
        }
        let Some(children) = self.tree.split(region, choice.split) else {
            return Ok(None);
        };
        let parent = std::mem::take(Arc::make_mut(&mut self.regions[region]));
        self.regions
            .resize_with(self.tree.len(), || Arc::new(RegionModel::default()));
        for &k in &parent.trials {
            let p = self.prepared(region, k)?;
            let (side, behavior) = (choice.split.side(&p.motor), p.behavior);
            let child = Arc::make_mut(&mut self.regions[children[side]]);
            child.trials.push(k);
            child.trial_count += 1;
            child.behaviors.push(behavior);
        }
        // The children's fits are deferred like any other (and so run in parallel).
        let keep = self.progress_window();
        for &child in &children {
            let points = self.region_points(child)?;
            let model = Arc::make_mut(&mut self.regions[child]);
            model.rewards = parent.rewards.clone();
            model.errors = parent.errors.clone();
            keep_last(&mut model.behaviors, keep);
            model.input_quantizer = parent.input_quantizer.clone();
            model.output_quantizer = parent.output_quantizer.clone();
            if let Some(q) = &mut model.input_quantizer {
                q.prune_dislocated(&points.0);
            }
            if let Some(q) = &mut model.output_quantizer {
                q.prune_dislocated(&points.1);
            }
            self.defer_fit(child, points);
        }
        // The inner region keeps only its history and its count (see the module docs).
        self.regions[region] = Arc::new(RegionModel {
            trial_count: parent.trial_count,
            rewards: parent.rewards,
            version: parent.version,
            ..RegionModel::default()
        });
        self.changed.insert(region);
        Ok(Some(children))
    }

    /// Regions whose machines need rebuilding.
    pub fn stale_regions(&self) -> Vec<RegionId> {
        self.tree
            .leaves()
            .filter(|&r| self.regions[r].stale)
            .collect()
    }

    /// Extracts the trajectory and concept machines of `region` from its trials, without
    /// changing the learner (so that regions can be extracted in parallel); `None` when the
    /// region has no quantizers yet.
    pub fn extract_machines(&self, region: RegionId) -> Result<Option<RegionMachines>, LearnError> {
        let model = &self.regions[region];
        let (Some(q_in), Some(q_out)) = (&model.input_quantizer, &model.output_quantizer) else {
            return Ok(None);
        };
        let mut trajectory = Vec::with_capacity(model.trials.len());
        let mut concept = Vec::with_capacity(model.trials.len());
        let mut motors = Vec::with_capacity(model.trials.len());
        for &k in &model.trials {
            let p = self.prepared(region, k)?;
            motors.push(p.motor);
            let events = p.events();
            if events == 0 {
                continue;
            }
            let inputs: Vec<usize> = (0..events)
                .map(|e| q_in.quantize(&p.inputs[e * INPUT_DIM..(e + 1) * INPUT_DIM]))
                .collect();
            let outputs: Vec<usize> = (0..events)
                .map(|e| q_out.quantize(&p.outputs[(e + 1) * OUTPUT_DIM..(e + 2) * OUTPUT_DIM]))
                .collect();
            // States s(1..=n): events e = 0..E use rows e and e + 1.
            let states = p.states[..(events + 1) * STATE_DIM].to_vec();
            trajectory.push(Sequence {
                states: states.clone(),
                inputs: inputs.clone(),
                outputs,
            });
            concept.push(Sequence {
                states,
                inputs,
                outputs: p.concepts.clone(),
            });
        }
        let maps = self.fit_local_maps(region, q_in)?;
        let n_in = q_in.len();
        let n_out = q_out.len();
        let extract = &self.params.extract;
        let traj = ssm::extract(&trajectory, STATE_DIM, n_in, n_out, extract)?;
        let conc = ssm::extract(&concept, STATE_DIM, n_in, CONCEPT_SYMBOLS, extract)?;
        Ok(Some(RegionMachines {
            trajectory: traj.machine,
            concept: conc.machine,
            local_maps: maps,
            motors,
        }))
    }

    /// Installs machines made by [`Learner::extract_machines`].
    pub fn set_machines(&mut self, region: RegionId, machines: Option<RegionMachines>) {
        let Some(m) = machines else {
            return;
        };
        self.changed.insert(region);
        let model = Arc::make_mut(&mut self.regions[region]);
        model.trajectory = Some(m.trajectory);
        model.concept = Some(m.concept);
        model.local_maps = m.local_maps.map(Arc::new);
        model.motors = m.motors;
        model.stale = false;
        model.version += 1;
    }

    /// Re-extracts the trajectory and concept machines of `region` from its trials.
    pub fn rebuild_machines(&mut self, region: RegionId) -> Result<(), LearnError> {
        let machines = self.extract_machines(region)?;
        self.set_machines(region, machines);
        Ok(())
    }

    /// The local linear maps of `region` on its trials, cells by `q_in`.
    fn fit_local_maps(
        &self,
        region: RegionId,
        q_in: &RobustGng,
    ) -> Result<Option<LocalMaps>, LearnError> {
        let prepared = self.regions[region]
            .trials
            .iter()
            .map(|&k| self.prepared(region, k))
            .collect::<Result<Vec<_>, _>>()?;
        // Every event t = 1..n−1, and the first step t = 0 as a long-term prediction poses it.
        let firsts = prepared.iter().filter_map(|p| {
            let z: [f64; decode::REGRESSOR_DIM] = p.first_regressor.as_slice().try_into().ok()?;
            Some((z, &p.outputs[..OUTPUT_DIM]))
        });
        let events: Vec<([f64; decode::REGRESSOR_DIM], &[f64])> = prepared
            .iter()
            .flat_map(|p| {
                (0..p.events()).map(move |e| {
                    let z = decode::regressor(
                        &p.inputs[e * INPUT_DIM..(e + 1) * INPUT_DIM],
                        &p.states[e * STATE_DIM..(e + 1) * STATE_DIM],
                        &p.outputs[e * OUTPUT_DIM..(e + 1) * OUTPUT_DIM],
                        &p.finger_steps.get(e).copied().unwrap_or([0.0; 3]),
                    );
                    (z, &p.outputs[(e + 1) * OUTPUT_DIM..(e + 2) * OUTPUT_DIM])
                })
            })
            .chain(
                if self.params.local_maps.first_steps {
                    Some(firsts)
                } else {
                    None
                }
                .into_iter()
                .flatten(),
            )
            .collect();
        let rest = self.rest_events();
        let mut maps = LocalMaps::fit_with_rest(
            q_in,
            events.iter().map(|(z, o)| (z.as_slice(), *o)),
            &self.params.local_maps,
            rest.as_ref(),
        );
        // Filtered tracks place the finger a tracker's error from where it touched. Where
        // some of a region's pushes flip or tilt, the finger may tip the object instead of
        // pushing it along: with every region's points the varied scene's clean rollouts were
        // 2.8% worse (3.739 → 3.843 mm), its flips 11% (README, issue 12's nineteenth round).
        if let (Some(maps), Some(scaling)) = (maps.as_mut(), self.scaling.as_ref())
            && self.params.local_maps.contact_push
            && !self.params.filter.active(scaling.noise.as_ref())
            && prepared.iter().all(|p| p.behavior == Behavior::Sliding)
        {
            maps.contact = prepared
                .iter()
                .flat_map(|p| {
                    let (fingers, objects) = p.poses(scaling);
                    contact::contact_points(&fingers, &objects)
                })
                .collect();
        }
        Ok(maps)
    }

    /// The largest motion per step (m) of an object at rest: [`LocalMapParams::rest_tolerance`],
    /// and in a scene whose poses are filtered at least [`LocalMapParams::rest_noise`] tracker
    /// deviations.
    pub fn rest_tolerance(&self) -> f64 {
        let lm = &self.params.local_maps;
        match self.scaling.as_ref().and_then(|s| s.noise.as_ref()) {
            Some(noise) if lm.rest_tolerance > 0.0 && self.params.filter.active(Some(noise)) => {
                lm.rest_tolerance.max(lm.rest_noise * noise.position)
            }
            _ => lm.rest_tolerance,
        }
    }

    /// The rest events' definition in normalised outputs ([`decode::LocalMaps::at_rest_of`]):
    /// the normalised no-motion and [`LocalMapParams::rest_tolerance`] scaled; `None` when
    /// the tolerance is 0 or there is no scaling yet.
    fn rest_events(&self) -> Option<decode::Rest> {
        let tol = self.rest_tolerance();
        let scaling = self.scaling.as_ref().filter(|_| tol > 0.0)?;
        let mut output = [0.0; OUTPUT_DIM];
        scaling.output.apply_in_place(&mut output);
        // Positions first, then angles (a rotation θ moves a point at REST_RADIUS by ~θ·r).
        let tolerance = std::array::from_fn(|k| {
            let raw = if k < OUTPUT_POSITION_DIM {
                tol
            } else {
                tol / decode::REST_RADIUS
            };
            raw * scaling.output.scale[k].abs()
        });
        Some(decode::Rest { output, tolerance })
    }

    /// Refits every leaf's local linear maps with `params` (the machines stay as they are);
    /// the leaves' trials must be resident.
    pub fn refit_local_maps(&mut self, params: LocalMapParams) -> Result<(), LearnError> {
        self.params.local_maps = params;
        for r in self.tree.leaves().collect::<Vec<_>>() {
            let maps = match &self.regions[r].input_quantizer {
                Some(q) => self.fit_local_maps(r, q)?,
                None => None,
            };
            let motors = self.regions[r]
                .trials
                .iter()
                .map(|&k| self.prepared(r, k).map(|p| p.motor))
                .collect::<Result<Vec<_>, _>>()?;
            let model = Arc::make_mut(&mut self.regions[r]);
            model.local_maps = maps.map(Arc::new);
            model.motors = motors;
            self.changed.insert(r);
        }
        Ok(())
    }

    /// Marks every leaf's machines for re-extraction (a requested retrain).
    pub fn mark_all_stale(&mut self) {
        let leaves: Vec<RegionId> = self.tree.leaves().collect();
        for r in leaves {
            Arc::make_mut(&mut self.regions[r]).stale = true;
            self.changed.insert(r);
        }
    }

    /// Rebuilds every stale leaf; returns how many were rebuilt.
    pub fn rebuild_stale(&mut self) -> Result<usize, LearnError> {
        let stale = self.stale_regions();
        for &r in &stale {
            self.rebuild_machines(r)?;
        }
        Ok(stale.len())
    }

    /// Rebuilds the given regions on up to `threads` threads (the extraction of one region
    /// does not depend on another's, so the result is the sequential one).
    pub fn rebuild_parallel(
        &mut self,
        regions: &[RegionId],
        threads: usize,
    ) -> Result<usize, LearnError> {
        let this = &*self;
        let extracted = crate::parallel::map_pulled(regions.to_vec(), threads.max(1), |r| {
            this.extract_machines(r)
        });
        for (&r, result) in regions.iter().zip(extracted) {
            self.set_machines(r, result?);
        }
        Ok(regions.len())
    }

    /// Records a choice made by [`super::policy::choose`] for the action-frequency plots.
    pub fn log_action(&mut self, action: Action, choice: &Choice) {
        self.actions.push(ActionRecord {
            iteration: self.learnt + self.backlog.len(),
            action,
            region: choice.region,
            mode: choice.mode,
            reward: choice.reward,
        });
        compact(&mut self.actions, self.params.history_cap);
    }

    /// The current reward of a leaf, for the policy: its learning progress (the default) or
    /// the normErrorL of its input quantizer (thesis), as `params.policy.reward` says.
    pub fn reward(&self, region: RegionId) -> Option<f64> {
        self.reward_in_share(region, None)
    }

    /// [`Self::reward`] for a leaf holding `share` of the action space (see
    /// [`progress::reward_in_share`]; normErrorL ignores it).
    pub fn reward_in_share(&self, region: RegionId, share: Option<f64>) -> Option<f64> {
        let model = self.regions.get(region)?;
        let policy = &self.params.policy;
        match policy.reward {
            RewardKind::NormErrorL => model.reward(),
            RewardKind::LearningProgress => progress::reward_in_share(
                &model.errors,
                progress::outcome_demand(&model.behaviors, model.trial_count, self.params.phi),
                model.trial_count,
                self.learnt,
                share,
                &policy.progress,
            ),
        }
    }

    /// The leaf whose model predicts for motor command `m`: among the leaves with current
    /// machines, the one that learnt from the trial whose motor command is nearest to `m` (in
    /// the normalised input space the quantizers see), found with the region tree as a k-d tree
    /// (its cuts are axis-aligned). The leaf `m` routes to can hold no trial near `m` — its box
    /// of the motor space reaches beyond its trials, e.g. over a start pose it never saw — and
    /// its quantizers then place the query among unrelated events. When no leaf has a model
    /// (or the models predate the stored motor commands) this is the routed leaf.
    pub fn predicting_region(&self, m: &Pose) -> RegionId {
        let routed = self.tree.route(m);
        let Some(scaling) = &self.scaling else {
            return routed;
        };
        let scale = &scaling.input.scale[..6];
        let mut best = (f64::INFINITY, routed);
        self.nearest_data(0, m, scale, &mut best);
        best.1
    }

    fn nearest_data(&self, id: RegionId, m: &Pose, scale: &[f64], best: &mut (f64, RegionId)) {
        let Some(region) = self.tree.region(id) else {
            return;
        };
        match &region.split {
            None => {
                let model = &self.regions[id];
                if !model.predicts() {
                    return;
                }
                for q in &model.motors {
                    let d: f64 = (0..6).map(|k| ((q[k] - m[k]) * scale[k]).powi(2)).sum();
                    if d < best.0 {
                        *best = (d, id);
                    }
                }
            }
            Some((split, children)) => {
                let side = split.side(m);
                self.nearest_data(children[side], m, scale, best);
                let gap = (m[split.component] - split.value) * scale[split.component];
                if gap * gap < best.0 {
                    self.nearest_data(children[1 - side], m, scale, best);
                }
            }
        }
    }

    /// Routes candidate motor commands, for the policy.
    pub fn route_all(&self, motors: &[Pose]) -> Vec<RegionId> {
        motors.iter().map(|m| self.tree.route(m)).collect()
    }
}

/// What fitting one region's two quantizers needs besides its model and data, and the
/// recording of its reward (normErrorL, Def. 15, and the learning progress) once they are fitted.
#[derive(Clone, Debug)]
struct FitJob {
    seed_in: u64,
    seed_out: u64,
    p_in: quantize::Params,
    p_out: quantize::Params,
    cap: usize,
    iteration: usize,
    progress: ProgressParams,
}

/// A region's quantizer fit put off by [`Learner::learn_deferred`], holding everything it reads
/// as it was when the fit fell due (the quantizers too), so that running it later gives the
/// same fit.
#[derive(Clone, Debug)]
struct DeferredFit {
    region: RegionId,
    job: FitJob,
    inputs: Points,
    outputs: Points,
    input: Option<RobustGng>,
    output: Option<RobustGng>,
}

impl FitJob {
    /// Fits `q` on `data`: a warm start when it exists (Algorithm 3), a new quantizer otherwise.
    fn fit(
        q: &mut Option<RobustGng>,
        data: &Points,
        p: &quantize::Params,
        seed: u64,
    ) -> Result<(), quantize::Error> {
        match q {
            Some(q) => {
                // A model trained under other parameters (an older default, a changed
                // configuration) continues under the current ones where it can: θ and τ
                // size its histories, so a quantizer with others keeps its own.
                if q.params() != p && q.params().theta == p.theta && q.params().tau == p.tau {
                    q.set_params(p.clone())?;
                }
                q.refit(data).map(|_| ())
            }
            None => RobustGng::fit(data, p, seed).map(|g| *q = Some(g)),
        }
    }

    /// Appends the region's reward point for this trial.
    fn record(&self, model: &mut RegionModel, reward: f64) {
        let errors = &model.errors;
        let error = (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64);
        let progress = progress::reward(errors, model.trial_count, self.iteration, &self.progress);
        model.rewards.push(RewardPoint {
            iteration: self.iteration,
            norm_error_l: reward,
            error,
            progress,
        });
        compact(&mut model.rewards, self.cap);
    }
}

/// Drops the oldest entries of `v` beyond its last `n`.
fn keep_last<T>(v: &mut Vec<T>, n: usize) {
    let excess = v.len().saturating_sub(n);
    v.drain(..excess);
}

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Size of the concept alphabet: 3 behaviours × 5 motion symbols.
pub const CONCEPT_SYMBOLS: usize = 15;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::params::{Decoding, WARM_T_M};
    use crate::learning::predict::Anchoring;
    use crate::learning::testdata::{STEPS, sliding};

    #[test]
    fn a_noisy_tracker_widens_the_rest_tolerance_to_its_jitter() {
        use crate::features::filter::NoiseLevel;
        let trials: Vec<Trial> = (0..4).map(sliding).collect();
        let clean = FeatureScaling::fit(&trials);
        let params = LearnerParams::default();
        let tol = params.local_maps.rest_tolerance;
        let rest_noise = params.local_maps.rest_noise;
        assert_eq!(
            Learner::with_scaling(params.clone(), clean.clone()).rest_tolerance(),
            tol
        );
        let noisy = FeatureScaling {
            noise: Some(NoiseLevel {
                position: 0.001,
                angle: 0.01,
            }),
            ..clean
        };
        let l = Learner::with_scaling(params.clone(), noisy.clone());
        assert!((l.rest_tolerance() - rest_noise * 0.001).abs() < 1e-12);
        // Rest events off stay off; a filter forced off keeps the clean tolerance.
        let mut off = params.clone();
        off.local_maps.rest_tolerance = 0.0;
        assert_eq!(
            Learner::with_scaling(off, noisy.clone()).rest_tolerance(),
            0.0
        );
        let mut unfiltered = params;
        unfiltered.filter.enabled = Some(false);
        assert_eq!(
            Learner::with_scaling(unfiltered, noisy).rest_tolerance(),
            tol
        );
    }

    fn learnt(params: LearnerParams, trials: impl Iterator<Item = usize>) -> Learner {
        let mut l = Learner::new(params);
        for k in trials {
            l.learn(sliding(k)).unwrap();
        }
        l.rebuild_stale().unwrap();
        l
    }

    /// Mean one-step position error (m) of a decoding on unseen trials, and persistence's, over
    /// the steps at which the object is being pushed.
    fn one_step_errors(l: &Learner, decoding: Decoding) -> (f64, f64, usize) {
        let (mut model, mut persist, mut n) = (0.0, 0.0, 0);
        for k in 40..46 {
            let t = sliding(k);
            for s in 2..STEPS - 1 {
                let truth = t.steps[s + 1].object;
                if truth[0] <= 0.0 {
                    continue;
                }
                let f = l
                    .predict_step_with(
                        &t.motor_command,
                        &t.steps[..=s],
                        None,
                        decoding,
                        Anchoring::AfterObservedOutput,
                    )
                    .unwrap();
                model += (f.object[0] - truth[0]).abs();
                persist += (t.steps[s].object[0] - truth[0]).abs();
                n += 1;
            }
        }
        (model / n as f64, persist / n as f64, n)
    }

    #[test]
    fn the_machines_of_a_handful_of_trials_predict_better_than_persistence() {
        let l = learnt(
            LearnerParams {
                phi: 1000,
                ..LearnerParams::default()
            },
            0..15,
        );
        assert_eq!(l.leaves().len(), 1);
        let region = l.region(l.leaves()[0]).unwrap();
        let traj = region.trajectory.as_ref().expect("a trajectory machine");
        assert!(traj.n_states() >= 1);
        // The machine's own decoding (output prototypes of the predicted symbols), not only the
        // local maps: the machine must know that a pushed object keeps moving.
        for decoding in [Decoding::OutputPrototypes, Decoding::LocalLinear] {
            let (model, persist, n) = one_step_errors(&l, decoding);
            assert!(n > 50, "{n} pushed steps");
            // Persistence is off by the finger's speed, 4–6 mm per step.
            assert!(persist > 0.004, "{persist}");
            assert!(
                model < 0.25 * persist,
                "{decoding:?}: {:.3} mm against persistence {:.3} mm",
                1000.0 * model,
                1000.0 * persist
            );
        }
        // The concept machine knows the behaviour from the action alone.
        let t = sliding(41);
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let c = l
            .predict_concept(&t.motor_command, &t.steps[0].object, &finger)
            .unwrap();
        assert_eq!(c.behavior, Behavior::Sliding);
    }

    #[test]
    fn a_trial_the_full_reservoir_rejects_changes_only_the_reward_history() {
        // One region (it may not split) that keeps 3 trials: from the 4th on, trial n replaces
        // a kept one with probability 3/n; a rejected one must leave the models as they were.
        let params = LearnerParams {
            phi: 3,
            max_region_trials: 3,
            refit_share: 0.0,
            max_leaves: 1,
            scaling_trials: 3,
            ..LearnerParams::default()
        };
        let mut l = learnt(params, 0..3);
        l.take_changed();
        let (mut rejected, mut admitted) = (0, 0);
        for k in 3..14 {
            let before = l.region(0).unwrap().clone();
            l.learn(sliding(k)).unwrap();
            let after = l.region(0).unwrap().clone();
            assert_eq!(after.trial_count, before.trial_count + 1);
            assert_eq!(after.rewards.len(), before.rewards.len() + 1);
            let changes = l.take_changed();
            if after.trials == before.trials {
                rejected += 1;
                assert!(!after.stale, "trial {k}: nothing to re-extract");
                // Only its history is for the store to write.
                assert_eq!(changes.regions, BTreeSet::new(), "trial {k}");
                assert_eq!(changes.histories, BTreeSet::from([0]), "trial {k}");
                let mut back = before.clone();
                back.set_history(after.history());
                assert_eq!(back, after, "trial {k}: the history is all that changed");
                assert_eq!(after.input_quantizer, before.input_quantizer);
                assert_eq!(after.output_quantizer, before.output_quantizer);
                assert_eq!(after.local_maps, before.local_maps);
                assert_eq!(
                    after.rewards.last().unwrap().norm_error_l,
                    before.rewards.last().unwrap().norm_error_l
                );
            } else {
                admitted += 1;
                assert!(after.stale, "trial {k}: new data, machines to rebuild");
                assert_eq!(changes.regions, BTreeSet::from([0]), "trial {k}");
                assert!(changes.histories.is_empty(), "trial {k}");
                l.rebuild_stale().unwrap();
                l.take_changed();
            }
        }
        assert!(
            rejected >= 2 && admitted >= 1,
            "{rejected} rejected, {admitted} admitted"
        );
    }

    #[test]
    fn a_full_reservoir_refits_once_refit_share_of_its_trials_entered_it() {
        // One region of 3 trials that refits every 3rd trial it takes, beside one that refits
        // on each: the same reservoir, and between refits only the keys and history change.
        let params = |refit_share| LearnerParams {
            phi: 3,
            max_region_trials: 3,
            refit_share,
            max_leaves: 1,
            scaling_trials: 3,
            ..LearnerParams::default()
        };
        let mut every = learnt(params(0.0), 0..3);
        let mut third = learnt(params(1.0), 0..3);
        third.take_changed();
        let (mut put_off, mut refits) = (0, 0);
        for k in 3..30 {
            let before = third.region(0).unwrap().clone();
            every.learn(sliding(k)).unwrap();
            third.learn(sliding(k)).unwrap();
            let after = third.region(0).unwrap().clone();
            assert_eq!(after.trials, every.region(0).unwrap().trials, "trial {k}");
            let changes = third.take_changed();
            if after.trials == before.trials {
                continue;
            }
            if before.unfitted + 1 < 3 {
                put_off += 1;
                assert_eq!(after.unfitted, before.unfitted + 1, "trial {k}");
                assert!(
                    !after.stale,
                    "trial {k}: the machines stand until the refit"
                );
                assert_eq!(changes.regions, BTreeSet::new(), "trial {k}");
                assert_eq!(changes.histories, BTreeSet::from([0]), "trial {k}");
                let mut back = before.clone();
                back.set_history(after.history());
                assert_eq!(
                    back, after,
                    "trial {k}: keys and history are all that changed"
                );
            } else {
                refits += 1;
                assert_eq!(after.unfitted, 0, "trial {k}");
                assert!(after.stale, "trial {k}: refitted, machines to rebuild");
                assert_ne!(after.input_quantizer, before.input_quantizer, "trial {k}");
                assert_eq!(changes.regions, BTreeSet::from([0]), "trial {k}");
                third.rebuild_stale().unwrap();
                third.take_changed();
            }
        }
        assert!(
            put_off >= 2 && refits >= 1,
            "{put_off} put off, {refits} refits"
        );
    }

    #[test]
    fn every_warm_start_stops_after_warm_t_m_epochs_and_a_cold_fit_after_t_m() {
        // The first fit of a region's quantizers is cold and waits the thesis's T_m epochs
        // without a lower MDL; every later fit warm-starts from the previous minimum and waits
        // warm_t_m, whether the region refits on every trial (below 12 trials) or on a share.
        let params = |warm_t_m| {
            let mut p = LearnerParams {
                max_leaves: 1,
                ..LearnerParams::default()
            };
            p.input_quantizer.warm_t_m = warm_t_m;
            p.output_quantizer.warm_t_m = warm_t_m;
            p
        };
        let epochs = |l: &Learner| {
            let r = l.region(0).unwrap();
            let q = |q: &Option<RobustGng>| q.as_ref().unwrap().epochs();
            (q(&r.input_quantizer), q(&r.output_quantizer))
        };
        let p = params(Some(WARM_T_M));
        let first = learnt(
            LearnerParams {
                scaling_trials: 1,
                ..p.clone()
            },
            0..1,
        );
        let cold = epochs(&first);
        assert!(cold.0 >= 100 && cold.1 >= 100, "cold fit: {cold:?}");
        for n in [11, 13] {
            let (short, long) = (learnt(p.clone(), 0..n), learnt(params(None), 0..n));
            assert_eq!(short.fit_job(0).p_in.warm_t_m, Some(WARM_T_M), "{n} trials");
            let (s, l) = (epochs(&short), epochs(&long));
            assert!(
                s.0 < l.0 && s.1 < l.1,
                "{n} trials: epochs {s:?} against {l:?}"
            );
            assert!(s.0 >= WARM_T_M && s.1 >= WARM_T_M, "{n} trials: {s:?}");
            assert!(l.0 >= 100, "{n} trials: T_m is at least 100 epochs: {l:?}");
        }
    }

    #[test]
    fn a_region_splits_at_phi_and_every_trial_lands_in_one_leaf() {
        let n = 17;
        let l = learnt(
            LearnerParams {
                phi: 6,
                ..LearnerParams::default()
            },
            0..n,
        );
        let leaves = l.leaves();
        assert!(leaves.len() >= 2, "φ = 6 must split 17 trials");
        let mut seen = vec![0; n];
        for &r in &leaves {
            let m = l.region(r).unwrap();
            assert!(m.trials.len() <= l.params().max_region_trials);
            assert!(!m.stale && m.trajectory.is_some(), "leaf {r} has machines");
            for &k in &m.trials {
                seen[k as usize] += 1;
                // A trial is learnt by the leaf its motor command routes to.
                assert_eq!(l.tree().route(&sliding(k as usize).motor_command), r);
            }
        }
        assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
        assert_eq!(l.trials_learnt(), n);
        // Inner regions dropped their models: only leaves predict.
        for (id, m) in l.regions().iter().enumerate() {
            if !leaves.contains(&id) {
                assert!(m.trajectory.is_none() && m.input_quantizer.is_none());
            }
        }
    }

    #[test]
    fn a_leaf_knows_the_behaviours_of_its_trials_and_the_mixed_ones_ask_for_more_pushes() {
        let label = |k: usize| match k % 3 {
            0 => Behavior::Flipping,
            _ => Behavior::Sliding,
        };
        let mut l = Learner::new(LearnerParams {
            phi: 6,
            ..LearnerParams::default()
        });
        for k in 0..17 {
            let mut t = sliding(k);
            t.behavior = Some(label(k));
            l.learn(t).unwrap();
        }
        let leaves = l.leaves();
        assert!(leaves.len() >= 2);
        for &r in &leaves {
            let m = l.region(r).unwrap();
            // Fewer than 2w trials, none replaced: the behaviours are those of the leaf's own
            // trials, whatever the parent held.
            let mut own: Vec<Behavior> = m.trials.iter().map(|&k| label(k as usize)).collect();
            let mut seen = m.behaviors.clone();
            own.sort();
            seen.sort();
            assert_eq!(seen, own, "leaf {r}");
            assert_eq!(
                super::progress::impurity(&m.behaviors) > 0.0,
                own.iter().any(|&b| b != own[0])
            );
        }
        // The same errors, trials and share: the leaf of mixed behaviours ranks higher.
        let mixed = leaves
            .iter()
            .find(|&&r| super::progress::impurity(&l.region(r).unwrap().behaviors) > 0.0)
            .copied()
            .expect("a leaf of mixed behaviours");
        Arc::make_mut(&mut l.regions[mixed]).errors = vec![1.0; 4];
        let mut sure = l.clone();
        Arc::make_mut(&mut sure.regions[mixed]).behaviors = vec![Behavior::Sliding; 4];
        let (a, b) = (
            l.reward_in_share(mixed, Some(0.25)).unwrap(),
            sure.reward_in_share(mixed, Some(0.25)).unwrap(),
        );
        assert!(a > b, "{a} {b}");
    }

    #[test]
    fn a_stripped_learner_predicts_alike_and_learns_alike_once_restored() {
        let p = LearnerParams {
            phi: 6,
            ..LearnerParams::default()
        };
        let mut full = learnt(p, 0..12);
        // What a store holds: every region with its training state.
        let stored: Vec<RegionModel> = full.regions().iter().map(|r| (**r).clone()).collect();
        let mut cold = full.clone();
        cold.strip_training();
        let probe = sliding(40);
        let finger: Vec<Pose> = probe.steps.iter().map(|s| s.finger).collect();
        assert_eq!(
            cold.predict_trajectory(&probe.motor_command, &probe.steps[0].object, &finger)
                .unwrap(),
            full.predict_trajectory(&probe.motor_command, &probe.steps[0].object, &finger)
                .unwrap()
        );
        let mut refused = 0;
        for k in 12..20 {
            let t = sliding(k);
            let Some(region) = cold.cold_region(&t.motor_command) else {
                // Learnt in before: its state is back.
                cold.learn(t.clone()).unwrap();
                full.learn(t).unwrap();
                continue;
            };
            refused += 1;
            let before = cold.clone();
            let e = cold.learn(t.clone()).unwrap_err();
            assert!(matches!(e, LearnError::NoTrainingState { region: r } if r == region));
            assert!(cold == before, "a refused trial changes nothing");
            // Another region's row is refused; its own is taken back.
            let other = (0..stored.len())
                .find(|&o| o != region && stored[o].input_quantizer.is_some())
                .unwrap();
            assert!(
                cold.restore_training(
                    region,
                    stored[other].input_quantizer.clone(),
                    stored[other].output_quantizer.clone()
                )
                .is_err()
            );
            let own = &full.regions()[region];
            cold.restore_training(
                region,
                own.input_quantizer.clone(),
                own.output_quantizer.clone(),
            )
            .unwrap();
            // The copy made to learn there shares the maps that its re-extraction replaces.
            let maps = |l: &Learner| l.regions()[region].local_maps.clone().expect("maps");
            assert!(
                Arc::ptr_eq(&maps(&before), &maps(&cold)),
                "restoring the state copied the region's maps"
            );
            assert_eq!(cold.cold_region(&t.motor_command), None);
            cold.learn(t.clone()).unwrap();
            full.learn(t).unwrap();
        }
        assert!(refused >= 1);
        cold.rebuild_stale().unwrap();
        full.rebuild_stale().unwrap();
        // The regions learnt in hold the same state; the others differ only by what was
        // stripped.
        let mut unstripped = cold.clone();
        for (r, m) in unstripped.regions.iter_mut().enumerate() {
            if !m.has_training_state() {
                *m = Arc::new(stored[r].clone());
            }
        }
        assert!(
            unstripped == full,
            "restored, the learner learns as if never stripped"
        );
    }

    #[test]
    fn learning_is_a_function_of_the_seed_and_the_trials() {
        let p = LearnerParams {
            phi: 6,
            ..LearnerParams::default()
        };
        let a = learnt(p.clone(), 0..12);
        let b = learnt(p.clone(), 0..12);
        assert!(a == b, "same seed and trials, same learner");
        let c = learnt(LearnerParams { seed: 9, ..p }, 0..12);
        assert!(a != c, "the seed reaches the quantizers");
    }

    #[test]
    fn deferred_fits_run_side_by_side_learn_what_fits_in_line_learn() {
        // Small regions and reservoirs, so that batches split regions, reject trials and send
        // several trials to one region (each of which runs the pending fits first).
        let p = LearnerParams {
            phi: 6,
            max_region_trials: 8,
            ..LearnerParams::default()
        };
        let mut inline = Learner::new(p.clone());
        let mut deferred = Learner::new(p);
        let (mut splits, mut pending) = (0, 0);
        for batch in (0..90).collect::<Vec<usize>>().chunks(7) {
            for &k in batch {
                let a = inline.learn_keyed(k as u64, sliding(k)).unwrap();
                let b = deferred.learn_deferred(k as u64, sliding(k), 2).unwrap();
                assert_eq!(a, b, "trial {k}");
                splits += usize::from(a.split.is_some());
            }
            pending = pending.max(deferred.deferred.len());
            deferred.fit_deferred(2).unwrap();
            assert_eq!(inline.take_changed(), deferred.take_changed());
            inline.rebuild_stale().unwrap();
            deferred
                .rebuild_parallel(&deferred.stale_regions(), 2)
                .unwrap();
            assert!(
                inline == deferred,
                "after the batch ending with trial {batch:?}"
            );
        }
        assert!(
            splits >= 4 && pending >= 3,
            "{splits} splits, {pending} fits pending at most"
        );
        assert!(
            inline
                .regions
                .iter()
                .any(|r| r.trial_count > r.trials.len())
        );
    }
}
