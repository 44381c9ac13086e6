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
use serde::{Deserialize, Serialize};

use super::decode::{self, LocalMapParams, LocalMaps};
use super::policy::{Choice, Mode, PolicyParams};
use super::regions::{RegionId, RegionTree, STEP_VECTOR_DIM, TrialSummary, best_split};
use crate::features::{
    self, FeatureScaling, FilterParams, INPUT_DIM, LabelThresholds, OUTPUT_DIM, STATE_DIM,
    TrialFeatures,
};
use crate::quantize::{self, Points, RobustGng};
use crate::ssm::{self, ExtractParams, Machine, Sequence};
use crate::trial::{Action, Behavior, Pose, Trial, TrialLimits};

/// Everything that shapes learning; the defaults are the thesis's (§6.2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LearnerParams {
    /// Trials after which a region is split (thesis: 10).
    pub phi: usize,
    /// Trials the normalisation is fitted on before anything is learnt.
    pub scaling_trials: usize,
    pub policy: PolicyParams,
    pub input_quantizer: quantize::Params,
    pub output_quantizer: quantize::Params,
    pub extract: ExtractParams,
    pub labels: LabelThresholds,
    pub limits: TrialLimits,
    /// How predicted poses are decoded from the machines.
    pub decoding: Decoding,
    /// Ridge weights of the local linear maps ([`Decoding::LocalLinear`]).
    pub local_maps: LocalMapParams,
    /// Filtering of tracked object poses, for training and for queries.
    pub filter: FilterParams,
    pub seed: u64,
}

impl Default for LearnerParams {
    fn default() -> Self {
        LearnerParams {
            phi: 10,
            scaling_trials: 10,
            policy: PolicyParams::default(),
            // The thesis's robot preset with κ = 8 instead of 1: with K counted per vector
            // (see `quantize::mdl`) κ = 1 leaves ~14 input symbols per region, too coarse to
            // tell the object's speed apart; κ = 8 measured one-step NRMSE 0.034 against 0.066
            // at 100 trials (persistence 0.094), for about twice the training time.
            input_quantizer: quantize::Params {
                kappa: 8.0,
                ..quantize::Params::robot_input()
            },
            output_quantizer: quantize::Params::robot_output(),
            extract: ExtractParams::default(),
            labels: LabelThresholds::default(),
            limits: TrialLimits::default(),
            decoding: Decoding::default(),
            local_maps: LocalMapParams::default(),
            filter: FilterParams::default(),
            seed: 0,
        }
    }
}

/// The two decodings of DESIGN §4.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decoding {
    /// Λ_s⁻¹: the expected state model vector of the predicted state distribution.
    StateVectors,
    /// Λ_o⁻¹: the current pose composed with the expected output prototype.
    OutputPrototypes,
    /// The current pose composed with the output of the input node's local linear map
    /// ([`super::decode`]); the default: measured best, see the experiment notes in README.
    #[default]
    LocalLinear,
}

/// Why the learner refused a trial or a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    #[error("invalid trial: {0}")]
    Trial(#[from] crate::trial::TrialError),
    #[error("quantizer: {0}")]
    Quantizer(#[from] quantize::Error),
    #[error("machine extraction: {0}")]
    Machine(#[from] ssm::Error),
}

/// A trial as the learner keeps it: the raw trial and its normalised features and labels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Prepared {
    pub trial: Trial,
    /// Normalised i(t) rows, one per event.
    pub inputs: Vec<f64>,
    /// Normalised s rows b(1..n).
    pub states: Vec<f64>,
    /// Normalised o rows o(0..n-1).
    pub outputs: Vec<f64>,
    /// Concept symbol per event (the symbol of o(t)).
    pub concepts: Vec<usize>,
    pub behavior: Behavior,
}

impl Prepared {
    fn new(
        trial: Trial,
        scaling: &FeatureScaling,
        labels: &LabelThresholds,
        filter: &FilterParams,
    ) -> Prepared {
        // Features come from the filtered poses when the scene's tracker is noisy; the raw
        // trial is kept as it came (it is what is stored and exported).
        let raw_features = || features::trial_features(&trial);
        let TrialFeatures {
            mut inputs,
            mut states,
            mut outputs,
        } = match scaling
            .noise
            .as_ref()
            .filter(|_| filter.active(scaling.noise.as_ref()))
        {
            Some(noise) => {
                features::trial_features(&features::filter::smooth_trial(&trial, noise, filter))
            }
            None => raw_features(),
        };
        scaling.input.apply_in_place(&mut inputs);
        scaling.state.apply_in_place(&mut states);
        scaling.output.apply_in_place(&mut outputs);
        let behavior = trial
            .behavior
            .unwrap_or_else(|| features::behavior(&trial, labels));
        let symbols = match &trial.symbols {
            Some(s) => s.clone(),
            None => features::motion_symbols(&trial, labels),
        };
        let events = inputs.len() / INPUT_DIM;
        // Event e is t = e + 1; its output o(t) carries the symbol of step t.
        let concepts = (0..events)
            .map(|e| features::concept_symbol(behavior, symbols[e + 1]))
            .collect();
        Prepared {
            trial,
            inputs,
            states,
            outputs,
            concepts,
            behavior,
        }
    }

    pub fn events(&self) -> usize {
        self.inputs.len() / INPUT_DIM
    }

    /// The [a(t) b(t)] vectors Γ measures, normalised like the inputs (finger) and states.
    fn summary(&self, scaling: &FeatureScaling) -> TrialSummary {
        let finger = |v: &[f64]| {
            (0..6)
                .map(|k| (v[k] - scaling.input.mean[6 + k]) * scaling.input.scale[6 + k])
                .collect::<Vec<_>>()
        };
        TrialSummary::new(
            self.trial.motor_command,
            self.trial.steps.iter().map(|s| {
                let mut v = [0.0; STEP_VECTOR_DIM];
                v[..6].copy_from_slice(&finger(&s.finger));
                v[6..].copy_from_slice(&scaling.state.apply(&s.object));
                v
            }),
        )
    }
}

/// One point of a region's reward history.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardPoint {
    /// Number of trials learnt by the whole learner when this was recorded.
    pub iteration: usize,
    pub norm_error_l: f64,
}

/// What a region owns.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionModel {
    /// Indices into the learner's trials.
    pub trials: Vec<usize>,
    pub input_quantizer: Option<RobustGng>,
    pub output_quantizer: Option<RobustGng>,
    pub trajectory: Option<Machine>,
    pub concept: Option<Machine>,
    /// Local linear maps of the output per input node (refitted with the machines).
    #[serde(default)]
    pub local_maps: Option<LocalMaps>,
    /// The machines no longer reflect the quantizers and trials.
    pub stale: bool,
    /// Bumped each time the machines are rebuilt.
    pub version: u64,
    pub rewards: Vec<RewardPoint>,
}

impl RegionModel {
    pub fn reward(&self) -> Option<f64> {
        self.rewards.last().map(|r| r.norm_error_l)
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

/// The whole learner state; serialises and reloads into an identical learner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Learner {
    pub(crate) params: LearnerParams,
    pub(crate) scaling: Option<FeatureScaling>,
    pub(crate) tree: RegionTree,
    pub(crate) regions: Vec<RegionModel>,
    pub(crate) trials: Vec<Prepared>,
    /// Raw trials waiting for the normalisation.
    pub(crate) backlog: Vec<Trial>,
    pub(crate) actions: Vec<ActionRecord>,
}

impl Learner {
    pub fn new(params: LearnerParams) -> Learner {
        Learner {
            params,
            scaling: None,
            tree: RegionTree::new(),
            regions: vec![RegionModel::default()],
            trials: Vec::new(),
            backlog: Vec::new(),
            actions: Vec::new(),
        }
    }

    /// A learner whose normalisation is given (e.g. stored with a scene), not fitted.
    pub fn with_scaling(params: LearnerParams, scaling: FeatureScaling) -> Learner {
        let mut l = Learner::new(params);
        l.scaling = Some(scaling);
        l
    }

    pub fn params(&self) -> &LearnerParams {
        &self.params
    }
    /// Changes how queries' histories are filtered (trials already learnt keep the features
    /// they were prepared with), for experiments.
    pub fn set_filter(&mut self, filter: FilterParams) {
        self.params.filter = filter;
    }
    pub fn scaling(&self) -> Option<&FeatureScaling> {
        self.scaling.as_ref()
    }
    pub fn tree(&self) -> &RegionTree {
        &self.tree
    }
    pub fn region(&self, id: RegionId) -> Option<&RegionModel> {
        self.regions.get(id)
    }
    pub fn regions(&self) -> &[RegionModel] {
        &self.regions
    }
    /// Trials learnt (not counting the backlog).
    pub fn trials_learnt(&self) -> usize {
        self.trials.len()
    }
    pub fn trial(&self, index: usize) -> Option<&Trial> {
        self.trials.get(index).map(|p| &p.trial)
    }
    pub fn actions(&self) -> &[ActionRecord] {
        &self.actions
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

    /// Learns one trial: routing, quantizer warm start, reward, split. Machines are left stale;
    /// call [`Learner::rebuild_machines`] (the service does so in its background worker).
    pub fn learn(&mut self, trial: Trial) -> Result<Learnt, LearnError> {
        trial.validate(&self.params.limits)?;
        let region = self.tree.route(&trial.motor_command);
        if self.scaling.is_none() {
            self.backlog.push(trial);
            if self.backlog.len() < self.params.scaling_trials.max(1) {
                return Ok(Learnt {
                    index: self.trials.len() + self.backlog.len() - 1,
                    region,
                    split: None,
                    deferred: true,
                });
            }
            self.scaling = Some(FeatureScaling::fit(&self.backlog));
            let backlog = std::mem::take(&mut self.backlog);
            let mut last = None;
            for t in backlog {
                last = Some(self.learn_scaled(t)?);
            }
            return Ok(last.expect("backlog holds at least this trial"));
        }
        self.learn_scaled(trial)
    }

    fn learn_scaled(&mut self, trial: Trial) -> Result<Learnt, LearnError> {
        let scaling = self
            .scaling
            .as_ref()
            .expect("scaling fitted before learning");
        let prepared = Prepared::new(trial, scaling, &self.params.labels, &self.params.filter);
        let index = self.trials.len();
        let region = self.tree.route(&prepared.trial.motor_command);
        self.trials.push(prepared);
        self.regions[region].trials.push(index);
        self.train_quantizers(region)?;
        let mut split = None;
        if self.regions[region].trials.len() >= self.params.phi
            && let Some(children) = self.split_region(region)?
        {
            split = Some((region, children));
        }
        Ok(Learnt {
            index,
            region: self.tree.route(&self.trials[index].trial.motor_command),
            split,
            deferred: false,
        })
    }

    fn region_points(&self, region: RegionId) -> Result<(Points, Points), LearnError> {
        let trials = &self.regions[region].trials;
        let mut inputs = Vec::new();
        let mut outputs = Vec::new();
        for &i in trials {
            inputs.extend_from_slice(&self.trials[i].inputs);
            outputs.extend_from_slice(&self.trials[i].outputs);
        }
        Ok((
            Points::new(INPUT_DIM, inputs)?,
            Points::new(OUTPUT_DIM, outputs)?,
        ))
    }

    fn seed(&self, region: RegionId, space: u64) -> u64 {
        // SplitMix64-style mixing so that neighbouring regions get unrelated streams.
        let mut z = self
            .params
            .seed
            .wrapping_add((region as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .wrapping_add(space.wrapping_mul(0xBF58_476D_1CE4_E5B9));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn train_quantizers(&mut self, region: RegionId) -> Result<(), LearnError> {
        let (inputs, outputs) = self.region_points(region)?;
        let seed_in = self.seed(region, 1);
        let seed_out = self.seed(region, 2);
        let p_in = self.params.input_quantizer.clone();
        let p_out = self.params.output_quantizer.clone();
        let model = &mut self.regions[region];
        match &mut model.input_quantizer {
            Some(q) => {
                q.refit(&inputs)?;
            }
            None => model.input_quantizer = Some(RobustGng::fit(&inputs, &p_in, seed_in)?),
        }
        match &mut model.output_quantizer {
            Some(q) => {
                q.refit(&outputs)?;
            }
            None => model.output_quantizer = Some(RobustGng::fit(&outputs, &p_out, seed_out)?),
        }
        let reward = model
            .input_quantizer
            .as_ref()
            .map(|q| q.norm_error_l(&inputs))
            .unwrap_or(f64::NAN);
        model.rewards.push(RewardPoint {
            iteration: self.trials.len(),
            norm_error_l: reward,
        });
        model.stale = true;
        Ok(())
    }

    /// Criterion Γ on a full leaf; `None` when its trials cannot be cut.
    fn split_region(&mut self, region: RegionId) -> Result<Option<[RegionId; 2]>, LearnError> {
        let scaling = self
            .scaling
            .as_ref()
            .expect("scaling fitted before learning");
        let summaries: Vec<TrialSummary> = self.regions[region]
            .trials
            .iter()
            .map(|&i| self.trials[i].summary(scaling))
            .collect();
        let Some(choice) = best_split(&summaries) else {
            return Ok(None);
        };
        let Some(children) = self.tree.split(region, choice.split) else {
            return Ok(None);
        };
        let parent = std::mem::take(&mut self.regions[region]);
        self.regions
            .resize_with(self.tree.len(), RegionModel::default);
        for &i in &parent.trials {
            let side = choice.split.side(&self.trials[i].trial.motor_command);
            self.regions[children[side]].trials.push(i);
        }
        for &child in &children {
            let (inputs, outputs) = self.region_points(child)?;
            let model = &mut self.regions[child];
            model.rewards = parent.rewards.clone();
            let mut q_in = parent.input_quantizer.clone();
            let mut q_out = parent.output_quantizer.clone();
            if let Some(q) = &mut q_in {
                q.prune_dislocated(&inputs);
            }
            if let Some(q) = &mut q_out {
                q.prune_dislocated(&outputs);
            }
            model.input_quantizer = q_in;
            model.output_quantizer = q_out;
            self.train_quantizers(child)?;
        }
        // The inner region keeps only its history (see the module docs).
        self.regions[region] = RegionModel {
            trials: parent.trials,
            rewards: parent.rewards,
            version: parent.version,
            ..RegionModel::default()
        };
        Ok(Some(children))
    }

    /// Regions whose machines need rebuilding.
    pub fn stale_regions(&self) -> Vec<RegionId> {
        self.tree
            .leaves()
            .filter(|&r| self.regions[r].stale)
            .collect()
    }

    /// Re-extracts the trajectory and concept machines of `region` from its trials.
    pub fn rebuild_machines(&mut self, region: RegionId) -> Result<(), LearnError> {
        let model = &self.regions[region];
        let (Some(q_in), Some(q_out)) = (&model.input_quantizer, &model.output_quantizer) else {
            return Ok(());
        };
        let mut trajectory = Vec::with_capacity(model.trials.len());
        let mut concept = Vec::with_capacity(model.trials.len());
        for &i in &model.trials {
            let p = &self.trials[i];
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
        let maps = self.fit_local_maps(region, q_in);
        let n_in = q_in.len();
        let n_out = q_out.len();
        let extract = &self.params.extract;
        let traj = ssm::extract(&trajectory, STATE_DIM, n_in, n_out, extract)?;
        let conc = ssm::extract(&concept, STATE_DIM, n_in, CONCEPT_SYMBOLS, extract)?;
        let model = &mut self.regions[region];
        model.trajectory = Some(traj.machine);
        model.concept = Some(conc.machine);
        model.local_maps = maps;
        model.stale = false;
        model.version += 1;
        Ok(())
    }

    /// The local linear maps of `region` on its trials, cells by `q_in`.
    fn fit_local_maps(&self, region: RegionId, q_in: &RobustGng) -> Option<LocalMaps> {
        let events: Vec<([f64; decode::REGRESSOR_DIM], &[f64])> = self.regions[region]
            .trials
            .iter()
            .flat_map(|&i| {
                let p = &self.trials[i];
                (0..p.events()).map(move |e| {
                    let z = decode::regressor(
                        &p.inputs[e * INPUT_DIM..(e + 1) * INPUT_DIM],
                        &p.states[e * STATE_DIM..(e + 1) * STATE_DIM],
                        &p.outputs[e * OUTPUT_DIM..(e + 1) * OUTPUT_DIM],
                    );
                    (z, &p.outputs[(e + 1) * OUTPUT_DIM..(e + 2) * OUTPUT_DIM])
                })
            })
            .collect();
        LocalMaps::fit(
            q_in,
            events.iter().map(|(z, o)| (z.as_slice(), *o)),
            &self.params.local_maps,
        )
    }

    /// Refits every leaf's local linear maps with `params` (the machines stay as they are).
    pub fn refit_local_maps(&mut self, params: LocalMapParams) {
        self.params.local_maps = params;
        for r in self.tree.leaves().collect::<Vec<_>>() {
            let maps = self.regions[r]
                .input_quantizer
                .as_ref()
                .and_then(|q| self.fit_local_maps(r, q));
            self.regions[r].local_maps = maps;
        }
    }

    /// Marks every leaf's machines for re-extraction (a requested retrain).
    pub fn mark_all_stale(&mut self) {
        let leaves: Vec<RegionId> = self.tree.leaves().collect();
        for r in leaves {
            self.regions[r].stale = true;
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

    /// Records a choice made by [`super::policy::choose`] for the action-frequency plots.
    pub fn log_action(&mut self, action: Action, choice: &Choice) {
        self.actions.push(ActionRecord {
            iteration: self.trials.len() + self.backlog.len(),
            action,
            region: choice.region,
            mode: choice.mode,
            reward: choice.reward,
        });
    }

    /// The current reward of a leaf, for the policy.
    pub fn reward(&self, region: RegionId) -> Option<f64> {
        self.regions.get(region).and_then(|m| m.reward())
    }

    /// Routes candidate motor commands, for the policy.
    pub fn route_all(&self, motors: &[Pose]) -> Vec<RegionId> {
        motors.iter().map(|m| self.tree.route(m)).collect()
    }
}

/// Size of the concept alphabet: 3 behaviours × 5 motion symbols.
pub const CONCEPT_SYMBOLS: usize = 15;
