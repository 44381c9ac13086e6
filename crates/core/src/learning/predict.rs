//! Predictions from a trained learner, in physical units (thesis §6.2.3, Eqs. 33–39).
//!
//! - One-step: given the steps observed so far (0..=t), the object pose at t + 1. The machine is
//!   anchored on the observed state b(t) with the CVQ and fed the input
//!   i(t) = [m, a(t), b(t−1)] (Eq. 37); the next pose is decoded from the resulting
//!   distributions (see [`Decoding`]). Anchoring on the last observation rather than parsing the
//!   whole history from b(0) keeps the cost independent of the history's length and uses the
//!   best information there is about the current state.
//! - Long-term (Eq. 38): from the initial pose and the whole finger path, the machine is parsed
//!   forward and b(t−1) in each input is replaced by the prediction. For the first step the
//!   initial pose stands in for b(−1) (Eq. 39).
//! - Decoding: by default the motion comes from the local linear map of the input node
//!   ([`super::decode`], [`Decoding::LocalLinear`]), which needs no transition of the machine;
//!   the machine's output distribution is still reported, and the output-prototype (Λ_o⁻¹) and
//!   state-vector (Λ_s⁻¹) decodings remain selectable.
//! - Pooling: a one-step prediction's event correction also weighs the events of the leaves
//!   across the region's last cuts ([`super::decode::LocalMapParams::pooled_cuts`]). A long-term
//!   rollout pools no events; it is run in each of those leaves too, and the medoid of the
//!   rollouts answers, the region's own weighing three votes, two where its recent trials did
//!   not all behave alike, a neighbour of fewer than three trials their share of one
//!   ([`super::decode::LocalMapParams::rollout_cuts`]): where the outcome of a push is
//!   uncertain, a region of a handful of trials has seen few of its outcomes. On clean tracks a
//!   rollout that the training pushes' contact points explain clearly better answers instead
//!   ([`super::decode::LocalMapParams::contact_choice`], [`super::contact::implausibility`]).
//! - Rest poses: a pose of the answering rollout that no longer moves, within
//!   [`super::decode::LocalMapParams::rest_snap`] of a pose the trials came to rest in, is
//!   decoded onto it ([`super::rest_poses`]): the most likely mode of a landing, not the
//!   dead-reckoned one.
//! - Residual carry: a one-step prediction adds ρ times the local map's error on the last
//!   observed step, scaled down when the map predicts less motion than it did there, ρ chosen
//!   by the learner from its prequential errors ([`super::carry`]): on a scene whose physics
//!   vary per trial the error of a push persists from step to step, in proportion to the motion.
//! - Noisy trackers: when the scene's estimated noise turns the filters on
//!   ([`crate::features::filter`]), a one-step query's recent history is first filtered by a
//!   predictor-corrector built on the same local maps, the last pose with the pooled leaves'
//!   (see `filtered_history`).
//! - Concept: the concept machine parsed with the same inputs; the behaviour probabilities of
//!   the push are the mean, over steps, of each step's marginal behaviour probabilities.
//!
//! When the state distribution has no transition on the input (the substochastic machine never
//! saw that (q, x)), the distribution is re-anchored on the current pose among the states that
//! did see x (nearest state model vector), and the event is counted; when no state saw x the
//! object is predicted not to move.
use serde::{Deserialize, Serialize};

use super::carry::{self, StepError};
use super::contact;
use super::decode::{self, LocalMaps, REGRESSOR_DIM};
use super::learner::{CONCEPT_SYMBOLS, Learner};
use super::model::RegionModel;
use super::params::{ConceptDecoding, Decoding, RegionChoice};
use super::prepared::finger_step;
use super::regions::RegionId;
use crate::features::filter::Innovations;
use crate::features::{self, FeatureScaling, INPUT_DIM, OUTPUT_DIM, STATE_DIM, SYMBOLS};
use crate::geometry::{apply_motion, motion, pose_difference, pose_shifted};
use crate::quantize::RobustGng;
use crate::ssm::{Machine, StateDist, StepPrediction};
use crate::trial::{Behavior, Pose, Step, Trial};

/// Why a prediction could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    #[error("no model yet: the learner has not fitted its normalisation (too few trials)")]
    NoScaling,
    #[error("no model yet for region {region}")]
    NoModel { region: RegionId },
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
}

fn invalid(field: &str, message: impl Into<String>) -> PredictError {
    PredictError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// One output symbol of a predicted distribution, with its motion in physical units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutputProb {
    pub symbol: usize,
    pub motion: Pose,
    pub p: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepForecast {
    pub object: Pose,
    pub outputs: Vec<OutputProb>,
    /// Entropy (bits) of the output distribution.
    pub entropy: f64,
    pub region: RegionId,
    pub model_version: u64,
    pub reanchored: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryForecast {
    /// b̂(0..=n): the initial pose, then one prediction per finger pose after the first.
    pub objects: Vec<Pose>,
    /// Output entropy (bits) of each predicted step.
    pub entropy: Vec<f64>,
    /// The region whose rollout answered (see [`super::decode::LocalMapParams::rollout_cuts`]),
    /// and its model's version.
    pub region: RegionId,
    pub model_version: u64,
    /// Steps at which the distribution was re-anchored.
    pub reanchored: usize,
    /// Input symbols fed at each step (for the concept machine).
    #[serde(skip)]
    pub inputs: Vec<usize>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConceptForecast {
    pub behavior: Behavior,
    /// P(sliding), P(flipping), P(tilting).
    pub probabilities: [f64; 3],
    /// Most probable motion symbol (−1, 1, 0, −0.5, 0.5) per predicted step.
    pub symbols: Vec<f64>,
    /// Most probable combined symbol (0..15) per predicted step.
    pub concepts: Vec<usize>,
    pub region: RegionId,
    pub model_version: u64,
}

/// How the one-step predictor places the observed state b(t) in the machine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchoring {
    /// The nearest state by the CVQ, ignoring labels.
    Unlabelled,
    /// The nearest state among those whose label starts with the observed output y(t−1) =
    /// Λ_o(o(t−1)), the motion that led into b(t) (the default: measured better).
    #[default]
    AfterObservedOutput,
    /// Filtering: from b(1), the state distribution conditioned on every observed output of
    /// the history (Eqs. 33–34 restricted to the observed y), re-placed when it vanishes.
    /// Costs one machine step per observed step.
    Filtered,
}

/// The parts of a region needed to predict.
struct Model<'a> {
    region: RegionId,
    version: u64,
    q_in: &'a RobustGng,
    q_out: &'a RobustGng,
    trajectory: &'a Machine,
    concept: &'a Machine,
    /// Absent only in models saved before the maps existed; [`Decoding::LocalLinear`] then
    /// falls back to the output prototypes.
    maps: Option<&'a LocalMaps>,
    /// The input quantizers and maps whose events a one-step prediction's event correction
    /// weighs too ([`LocalMapParams::pooled_cuts`]); empty for long-term rollouts.
    ///
    /// [`LocalMapParams::pooled_cuts`]: super::decode::LocalMapParams::pooled_cuts
    pooled: Vec<(&'a RobustGng, &'a LocalMaps)>,
    /// The share of the region's range of displacements every clamp is widened by: 0 for a
    /// one-step prediction, [`LocalMapParams::rollout_clamp_margin`] in a rollout.
    ///
    /// [`LocalMapParams::rollout_clamp_margin`]: super::decode::LocalMapParams::rollout_clamp_margin
    widen: f64,
    /// Whether a rollout's object is moved out of the finger's way at its first contact
    /// ([`super::contact`]): in a clean rollout with [`LocalMapParams::contact_push`].
    ///
    /// [`LocalMapParams::contact_push`]: super::decode::LocalMapParams::contact_push
    contact: bool,
}

impl<'a> Model<'a> {
    /// Pools the maps of the leaves across the region's last cuts, for a one-step prediction of
    /// a push with motor command `motor`. Leaves still learning their first machines, or stale,
    /// are left out.
    fn pooled_for_one_step(mut self, l: &'a Learner, motor: &Pose) -> Model<'a> {
        let k = l.params().local_maps.pooled_cuts;
        self.pooled = l
            .tree()
            .across_cuts(self.region, motor, k)
            .into_iter()
            .filter_map(|id| {
                let r = l.region(id).filter(|r| !r.stale)?;
                Some((r.input_quantizer.as_ref()?, r.local_maps.as_deref()?))
            })
            .collect();
        self
    }

    /// The model of a rollout: its clamps widened by `share` (see [`Model::widen`]), its
    /// object moved out of the finger's way at first contact when `contact` (see
    /// [`Model::contact`]).
    fn for_rollout(self, share: f64, contact: bool) -> Model<'a> {
        Model {
            widen: share,
            contact,
            ..self
        }
    }

    /// The maps' ô(t) (normalised) for an event in node `x` of this region's input quantizer.
    fn map_output(&self, maps: &LocalMaps, x: usize, z: &[f64]) -> [f64; OUTPUT_DIM] {
        let pooled: Vec<(&LocalMaps, usize)> = self
            .pooled
            .iter()
            .map(|(q, m)| (*m, q.quantize(&z[..INPUT_DIM])))
            .collect();
        maps.predict_pooled(x, z, &pooled, self.widen)
    }
}

fn model<'a>(
    l: &'a Learner,
    motor: &Pose,
) -> Result<(Model<'a>, &'a FeatureScaling), PredictError> {
    let region = match l.params().region_choice {
        RegionChoice::Routed => l.tree().route(motor),
        RegionChoice::NearestData => l.predicting_region(motor),
    };
    region_model(l, region)
}

/// The model of `region`, when it has current machines.
fn region_model(
    l: &Learner,
    region: RegionId,
) -> Result<(Model<'_>, &FeatureScaling), PredictError> {
    let scaling = l.scaling().ok_or(PredictError::NoScaling)?;
    let m: &RegionModel = l.region(region).ok_or(PredictError::NoModel { region })?;
    // Stale machines were extracted with the quantizers as they were: their input and output
    // symbols need not mean the same (or even exist) in the refitted quantizers.
    if m.stale {
        return Err(PredictError::NoModel { region });
    }
    match (
        &m.input_quantizer,
        &m.output_quantizer,
        &m.trajectory,
        &m.concept,
    ) {
        (Some(q_in), Some(q_out), Some(trajectory), Some(concept)) => Ok((
            Model {
                region,
                version: m.version,
                q_in,
                q_out,
                trajectory,
                concept,
                maps: m.local_maps.as_deref(),
                pooled: Vec::new(),
                widen: 0.0,
                contact: false,
            },
            scaling,
        )),
        _ => Err(PredictError::NoModel { region }),
    }
}

fn check_pose(field: &str, p: &Pose) -> Result<(), PredictError> {
    match p.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(invalid(&format!("{field}[{k}]"), "must be a finite number")),
        None => Ok(()),
    }
}

fn input_symbol(
    scaling: &FeatureScaling,
    q_in: &RobustGng,
    motor: &Pose,
    finger: &Pose,
    prev_object: &Pose,
) -> usize {
    q_in.quantize(&normalised_input(scaling, motor, finger, prev_object))
}

fn normalised_input(
    scaling: &FeatureScaling,
    motor: &Pose,
    finger: &Pose,
    prev_object: &Pose,
) -> [f64; INPUT_DIM] {
    let mut i = [0.0; INPUT_DIM];
    i[..6].copy_from_slice(motor);
    i[6..12].copy_from_slice(finger);
    i[12..].copy_from_slice(prev_object);
    scaling.input.apply_in_place(&mut i);
    i
}

/// What the decoders need of a step: the input symbol x(t) and the regressor
/// z(t) = [i(t), s(t), o(t−1)] of the local maps, from b(t−1), b(t) and a(t).
struct StepContext {
    x: usize,
    z: [f64; REGRESSOR_DIM],
}

fn step_context(
    scaling: &FeatureScaling,
    q_in: &RobustGng,
    motor: &Pose,
    finger: &Pose,
    next_finger: &Pose,
    prev_object: &Pose,
    object: &Pose,
) -> StepContext {
    let z = step_regressor(scaling, motor, finger, next_finger, prev_object, object);
    StepContext {
        x: q_in.quantize(&z[..INPUT_DIM]),
        z,
    }
}

/// The local maps' regressor z(t) = [i(t), s(t), o(t−1), δa(t)] of a step, normalised: the one
/// function both training (the first step of a trial, Eq. 39) and prediction build it with.
pub(crate) fn step_regressor(
    scaling: &FeatureScaling,
    motor: &Pose,
    finger: &Pose,
    next_finger: &Pose,
    prev_object: &Pose,
    object: &Pose,
) -> [f64; REGRESSOR_DIM] {
    let i = normalised_input(scaling, motor, finger, prev_object);
    let s = normalised_state(scaling, object);
    let mut o = motion(prev_object, object);
    scaling.output.apply_in_place(&mut o);
    let da = finger_step(scaling, finger, next_finger);
    decode::regressor(&i, &s, &o, &da)
}

/// a(t+1) when it is not given: the finger's last step repeated (its path is straight).
fn extrapolated_finger(steps: &[Step]) -> Pose {
    let t = steps.len() - 1;
    let (a, b) = (&steps[t].finger, &steps[t - 1].finger);
    std::array::from_fn(|k| if k < 3 { 2.0 * a[k] - b[k] } else { a[k] })
}

/// Refuses an observed history that cannot be predicted from: fewer than two steps (b(t−1)
/// and b(t) are both needed) or a number that is not finite.
fn check_history(motor: &Pose, steps: &[Step]) -> Result<(), PredictError> {
    check_pose("motor_command", motor)?;
    if steps.len() < 2 {
        return Err(invalid(
            "steps",
            format!("has {} steps, at least 2 are needed", steps.len()),
        ));
    }
    for (t, s) in steps.iter().enumerate() {
        check_pose(&format!("steps[{t}].finger"), &s.finger)?;
        check_pose(&format!("steps[{t}].object"), &s.object)?;
    }
    Ok(())
}

/// The input symbol x(t) = Λ_i([m, a(t), b(t−1)]) of the last observed step and the
/// normalised state b(t).
fn last_input(
    scaling: &FeatureScaling,
    m: &Model<'_>,
    motor: &Pose,
    steps: &[Step],
) -> (usize, [f64; STATE_DIM]) {
    let t = steps.len() - 1;
    let x = input_symbol(
        scaling,
        m.q_in,
        motor,
        &steps[t].finger,
        &steps[t - 1].object,
    );
    (x, normalised_state(scaling, &steps[t].object))
}

fn output_symbol(scaling: &FeatureScaling, q_out: &RobustGng, from: &Pose, to: &Pose) -> usize {
    let mut o = motion(from, to);
    scaling.output.apply_in_place(&mut o);
    q_out.quantize(&o)
}

fn normalised_state(scaling: &FeatureScaling, b: &Pose) -> [f64; STATE_DIM] {
    let mut s = *b;
    scaling.state.apply_in_place(&mut s);
    s
}

/// The nearest state (by model vector) among those that have a transition on `x`.
fn anchor_on_input(machine: &Machine, s: &[f64], x: usize) -> Option<StateDist> {
    let ssm = machine.ssm();
    let mut best: Option<(f64, usize)> = None;
    for q in 0..machine.n_states() {
        if ssm.group(q, x).is_none() {
            continue;
        }
        let d: f64 = machine
            .state_vector(q)
            .iter()
            .zip(s)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, q));
        }
    }
    best.map(|(_, q)| StateDist::single(q))
}

/// Feeds x from d; re-anchors on `s` among the states that know x when the mass vanishes.
/// Returns the step and whether it re-anchored; `None` when no state knows x.
fn step_or_reanchor(
    machine: &Machine,
    d: &StateDist,
    s: &[f64],
    x: usize,
) -> (Option<StepPrediction>, bool) {
    let p = machine.step(d, x);
    if !p.vanished {
        return (Some(p), false);
    }
    match anchor_on_input(machine, s, x) {
        Some(d) => (Some(machine.step(&d, x)), true),
        None => (None, true),
    }
}

/// Expected motion in physical units under an output distribution.
fn expected_motion(scaling: &FeatureScaling, q_out: &RobustGng, outputs: &[(usize, f64)]) -> Pose {
    let mut o = [0.0; OUTPUT_DIM];
    for &(y, p) in outputs {
        for (acc, v) in o.iter_mut().zip(q_out.prototype(y)) {
            *acc += p * v;
        }
    }
    let raw = scaling.output.invert(&o);
    let mut out = [0.0; 6];
    out.copy_from_slice(&raw);
    out
}

fn decode(
    decoding: Decoding,
    scaling: &FeatureScaling,
    m: &Model<'_>,
    current: &Pose,
    ctx: &StepContext,
    pred: &StepPrediction,
    carry: Option<&Carry>,
) -> Pose {
    match decoding {
        Decoding::LocalLinear if m.maps.is_some() => local_linear(scaling, m, current, ctx, carry),
        Decoding::OutputPrototypes | Decoding::LocalLinear => {
            apply_motion(current, &expected_motion(scaling, m.q_out, &pred.outputs))
        }
        Decoding::StateVectors => {
            let s = m.trajectory.expected_state(&pred.next);
            let raw = scaling.state.invert(&s);
            let mut out = [0.0; 6];
            out.copy_from_slice(&raw);
            out
        }
    }
}

/// The current pose composed with the local map's motion (the maps must exist), plus `carry`, a
/// correction of the normalised motion ([`last_residual`]) damped by the motion the map
/// predicts ([`carry::damped`]).
fn local_linear(
    scaling: &FeatureScaling,
    m: &Model<'_>,
    current: &Pose,
    ctx: &StepContext,
    carry: Option<&Carry>,
) -> Pose {
    let mut o = m
        .maps
        .map(|maps| m.map_output(maps, ctx.x, &ctx.z))
        .unwrap_or([0.0; OUTPUT_DIM]);
    if let Some(c) = carry {
        let added = carry::damped(&c.residual, &c.size, &carry::motion_size(scaling, &o));
        for (ok, ak) in o.iter_mut().zip(added) {
            *ok += ak;
        }
    }
    let raw = scaling.output.invert(&o);
    let mut motion = [0.0; 6];
    motion.copy_from_slice(&raw);
    apply_motion(current, &motion)
}

/// The local map's error o(t) − ô(t) (normalised) on step t of an observed history (t ≥ 1:
/// b(t−1), b(t) and b(t+1) are needed), and the size of ô(t).
fn map_residual(
    maps: &LocalMaps,
    m: &Model<'_>,
    scaling: &FeatureScaling,
    motor: &Pose,
    steps: &[Step],
    t: usize,
) -> StepError {
    let ctx = step_context(
        scaling,
        m.q_in,
        motor,
        &steps[t].finger,
        &steps[t + 1].finger,
        &steps[t - 1].object,
        &steps[t].object,
    );
    let predicted = m.map_output(maps, ctx.x, &ctx.z);
    let mut seen = motion(&steps[t].object, &steps[t + 1].object);
    scaling.output.apply_in_place(&mut seen);
    StepError {
        residual: std::array::from_fn(|k| seen[k] - predicted[k]),
        size: carry::motion_size(scaling, &predicted),
    }
}

/// What a one-step prediction adds to the map's motion: `residual` ρ·(o(t−1) − ô(t−1))
/// (normalised), damped by the map's motion over `size`, that of ô(t−1).
struct Carry {
    residual: [f64; OUTPUT_DIM],
    size: [f64; 2],
}

/// The carry of the local map's error on the last observed step, with the learner's ρ
/// ([`super::carry`]). `None` with fewer than three steps, without maps, or when every ρ is 0.
fn last_residual(
    l: &Learner,
    m: &Model<'_>,
    scaling: &FeatureScaling,
    motor: &Pose,
    steps: &[Step],
) -> Option<Carry> {
    let rho = l.carry.rho(l.params().local_maps.residual_carry);
    let maps = m.maps?;
    let t = steps.len().checked_sub(1).filter(|&t| t >= 2)?;
    if rho.iter().all(|&r| r == 0.0) {
        return None;
    }
    let last = map_residual(maps, m, scaling, motor, steps, t - 1);
    Some(Carry {
        residual: std::array::from_fn(|k| rho[k] * last.residual[k]),
        size: last.size,
    })
}

/// The observed history with its last `causal_window` object poses filtered when the scene's
/// tracker is noisy (see [`crate::features::filter`]); `None` when it is not, or when the region
/// has no local maps to predict with.
///
/// A predictor-corrector: from the two previous estimates and the finger, the local map
/// predicts the pose (as in a one-step prediction); the estimate is the prediction moved by the
/// gain towards the observation, or the prediction alone when the observation is an outlier
/// (farther than the gate in some coordinate). Gain and gate adapt to the push's innovations
/// and to the motion the map predicts for the step ([`Innovations`]). Two outliers in a row mean the track jumped (or the model is wrong): the
/// estimate is reset to the observation. The filter starts from the raw poses at the window's
/// start, whose errors decay as (1 − gain)^k; a history short enough to start with its push
/// starts from its first two poses' mean when it rests ([`at_rest_twice`]), weighed against
/// where the trials began ([`super::start_poses`]).
fn filtered_history(
    l: &Learner,
    m: &Model<'_>,
    scaling: &FeatureScaling,
    motor: &Pose,
    steps: &[Step],
) -> Option<Vec<Step>> {
    let filter = &l.params().filter;
    let noise = scaling.noise.as_ref()?;
    if !filter.active(Some(noise)) || m.maps.is_none() {
        return None;
    }
    let n = steps.len();
    let start = n.saturating_sub(filter.causal_window.max(3));
    let lim = crate::features::filter::limits(noise, filter);
    let mut innovations = Innovations::new(noise, filter);
    let mut out = steps.to_vec();
    if start == 0 && n >= 2 {
        // The maps' own first step, from b(0) at rest, must leave the object where it is (a
        // history cut out of a push starts moving), within two tracker deviations: within one,
        // 34 of 150 noisy fixed-scene pushes failed it, their maps turning the roll by 1.2–1.6
        // deviations on the first step (README, "Seventeenth round").
        let b0 = out[0].object;
        let ctx = step_context(
            scaling,
            m.q_in,
            motor,
            &out[0].finger,
            &out[1].finger,
            &b0,
            &b0,
        );
        let first = pose_difference(&b0, &local_linear(scaling, m, &b0, &ctx, None));
        let still = first[..3].iter().all(|d| d.abs() <= 2.0 * noise.position)
            && first[3..].iter().all(|d| d.abs() <= 2.0 * noise.angle);
        if still {
            let m = at_rest_twice(&mut out, &lim);
            if let Some(b) = l.start.estimate(&out[0].object, m, noise, filter.gate) {
                out[..m].iter_mut().for_each(|s| s.object = b);
            }
        }
    }
    let mut rejected = 0;
    // Only the last pose, the one the prediction starts from, is predicted with `m`'s pooled
    // leaves: pooled for every pose the filter took a one-step prediction from 27–47 to
    // 56–83 µs, for the last 3 to 47–68 µs (29–39 µs for the last alone, the same busy
    // machine), over the 50 µs budget. The last alone took the varied scene's noisy one-step
    // orientation from 1.970° to 1.855° (all poses: 1.851°; README, "Tenth round").
    let own = Model {
        pooled: Vec::new(),
        ..*m
    };
    for t in start + 2..n {
        let ctx = step_context(
            scaling,
            m.q_in,
            motor,
            &out[t - 1].finger,
            &out[t].finger,
            &out[t - 2].object,
            &out[t - 1].object,
        );
        let maps = if t + 1 == n { m } else { &own };
        let pred = local_linear(scaling, maps, &out[t - 1].object, &ctx, None);
        let obs = steps[t].object;
        innovations.expect_motion(&pose_difference(&out[t - 1].object, &pred));
        let d = pose_difference(&pred, &obs);
        let outlier = d
            .iter()
            .zip(&lim)
            .enumerate()
            .any(|(k, (d, l))| d.abs() > l * innovations.widening(k));
        out[t].object = if !outlier {
            innovations.update(&d);
            rejected = 0;
            pose_shifted(&pred, &d, |k| innovations.gain(k))
        } else if rejected >= 1 {
            rejected = 0;
            obs
        } else {
            rejected += 1;
            pred
        };
    }
    Some(out)
}

/// Every push starts at rest, the finger still approaching (as the training smoother assumes,
/// [`crate::features::filter`]): a history's first two poses, unless the gate tells them apart,
/// are one pose tracked twice, and both become their mean. Returns how many poses that pose
/// was tracked in (2, or 1). Raw, the filter started from two
/// independent jitters, whose difference the maps read as a first motion of √2 tracker
/// deviations; on 150 noisy pushes the one-step error before contact went from 2.40 to 2.18 mm
/// (fixed scene) and from 2.42 to 2.23 mm (varied) with the maps' first step as the condition
/// ([`filtered_history`]; 2.14 and 2.18 mm without it), and averaging the first 3 or 4 poses
/// while they passed a χ² test of rest added nothing (README, "Sixteenth round").
fn at_rest_twice(steps: &mut [Step], limits: &[f64; 6]) -> usize {
    let [first, second, ..] = steps else {
        return steps.len();
    };
    let d = pose_difference(&first.object, &second.object);
    if d.iter().zip(limits).any(|(d, l)| d.abs() > *l) {
        return 1;
    }
    let mean = pose_shifted(&first.object, &d, |_| 0.5);
    first.object = mean;
    second.object = mean;
    2
}

impl Learner {
    /// The errors of the local maps of the region that predicts `trial` on each of its steps
    /// 1..n−1 (normalised, see [`super::carry`]); `None` when it cannot predict with maps yet.
    pub(crate) fn map_residuals(&self, trial: &Trial) -> Option<Vec<StepError>> {
        let (m, scaling) = model(self, &trial.motor_command).ok()?;
        let m = m.pooled_for_one_step(self, &trial.motor_command);
        let maps = m.maps?;
        let steps = &trial.steps;
        let r = (1..steps.len().saturating_sub(1))
            .map(|t| map_residual(maps, &m, scaling, &trial.motor_command, steps, t))
            .collect();
        Some(r)
    }

    /// One-step prediction after the observed `steps` (at least two: b(t−1) and b(t)).
    /// The finger's next pose a(t+1) is taken as its last step repeated.
    pub fn predict_step(&self, motor: &Pose, steps: &[Step]) -> Result<StepForecast, PredictError> {
        self.predict_step_next(motor, steps, None)
    }

    /// [`Self::predict_step`] with the finger's next pose a(t+1) when the controller knows it
    /// (the local maps regress on the finger's step a(t+1) − a(t)).
    pub fn predict_step_next(
        &self,
        motor: &Pose,
        steps: &[Step],
        next_finger: Option<&Pose>,
    ) -> Result<StepForecast, PredictError> {
        self.predict_step_with(
            motor,
            steps,
            next_finger,
            self.params().decoding,
            Anchoring::default(),
        )
    }

    pub fn predict_step_with(
        &self,
        motor: &Pose,
        steps: &[Step],
        next_finger: Option<&Pose>,
        decoding: Decoding,
        anchoring: Anchoring,
    ) -> Result<StepForecast, PredictError> {
        check_history(motor, steps)?;
        if let Some(a) = next_finger {
            check_pose("next_finger", a)?;
        }
        let (m, scaling) = model(self, motor)?;
        let m = m.pooled_for_one_step(self, motor);
        let filtered = filtered_history(self, &m, scaling, motor, steps);
        let steps = filtered.as_deref().unwrap_or(steps);
        let t = steps.len() - 1;
        let (x, s) = last_input(scaling, &m, motor, steps);
        let current = steps[t].object;
        let next_finger = next_finger
            .copied()
            .unwrap_or_else(|| extrapolated_finger(steps));
        let ctx = step_context(
            scaling,
            m.q_in,
            motor,
            &steps[t].finger,
            &next_finger,
            &steps[t - 1].object,
            &current,
        );
        let d = match anchoring {
            Anchoring::Unlabelled => m.trajectory.start(&s),
            Anchoring::AfterObservedOutput => {
                let y = output_symbol(scaling, m.q_out, &steps[t - 1].object, &current);
                m.trajectory.start_after(&s, y)
            }
            Anchoring::Filtered => {
                // From b(1), placed after o(0), condition on every observed output since.
                let y0 = output_symbol(scaling, m.q_out, &steps[0].object, &steps[1].object);
                let mut d = m
                    .trajectory
                    .start_after(&normalised_state(scaling, &steps[1].object), y0);
                for k in 1..t {
                    let x = input_symbol(
                        scaling,
                        m.q_in,
                        motor,
                        &steps[k].finger,
                        &steps[k - 1].object,
                    );
                    let y = output_symbol(scaling, m.q_out, &steps[k].object, &steps[k + 1].object);
                    let next = m.trajectory.observe(&d, x, y);
                    d = if next.is_empty() {
                        m.trajectory
                            .start_after(&normalised_state(scaling, &steps[k + 1].object), y)
                    } else {
                        next
                    };
                }
                d
            }
        };
        let (pred, reanchored) = step_or_reanchor(m.trajectory, &d, &s, x);
        let carry = (decoding == Decoding::LocalLinear)
            .then(|| last_residual(self, &m, scaling, motor, steps))
            .flatten();
        let Some(pred) = pred else {
            // No state knows x: the local map still does (it needs no transition).
            let object = match (decoding, m.maps) {
                (Decoding::LocalLinear, Some(_)) => {
                    local_linear(scaling, &m, &current, &ctx, carry.as_ref())
                }
                _ => current,
            };
            let object = self.on_face(filtered.is_some(), object);
            return Ok(StepForecast {
                object,
                outputs: Vec::new(),
                entropy: 0.0,
                region: m.region,
                model_version: m.version,
                reanchored,
            });
        };
        let object = decode(decoding, scaling, &m, &current, &ctx, &pred, carry.as_ref());
        let object = self.on_face(filtered.is_some(), object);
        let outputs = pred
            .outputs
            .iter()
            .map(|&(y, p)| OutputProb {
                symbol: y,
                motion: expected_motion(scaling, m.q_out, &[(y, 1.0)]),
                p,
            })
            .collect();
        Ok(StepForecast {
            object,
            outputs,
            entropy: pred.output_entropy(),
            region: m.region,
            model_version: m.version,
            reanchored,
        })
    }

    /// `object`, a one-step prediction from a filtered history or the start of a rollout in a
    /// `noisy` scene, put on the face it lies near
    /// ([`crate::features::filter::FilterParams::face_snap`]).
    fn on_face(&self, noisy: bool, object: Pose) -> Pose {
        let tolerance = self.params().filter.face_snap;
        if !noisy || tolerance <= 0.0 {
            return object;
        }
        self.rest.snap(&object, tolerance).unwrap_or(object)
    }

    /// The most probable concept symbol of the next step, one-step (see [`Self::predict_step`]).
    pub fn predict_step_concept(
        &self,
        motor: &Pose,
        steps: &[Step],
    ) -> Result<usize, PredictError> {
        check_history(motor, steps)?;
        let (m, scaling) = model(self, motor)?;
        let filtered = filtered_history(self, &m, scaling, motor, steps);
        let steps = filtered.as_deref().unwrap_or(steps);
        let (x, s) = last_input(scaling, &m, motor, steps);
        let d = m.concept.start(&s);
        let (pred, _) = step_or_reanchor(m.concept, &d, &s, x);
        Ok(pred.map_or(still_concept(), |p| argmax(&p.outputs)))
    }

    /// Long-term prediction of the object's trajectory along a finger path (Eq. 38).
    pub fn predict_trajectory(
        &self,
        motor: &Pose,
        initial_object: &Pose,
        finger: &[Pose],
    ) -> Result<TrajectoryForecast, PredictError> {
        self.predict_trajectory_with(motor, initial_object, finger, self.params().decoding)
    }

    pub fn predict_trajectory_with(
        &self,
        motor: &Pose,
        initial_object: &Pose,
        finger: &[Pose],
        decoding: Decoding,
    ) -> Result<TrajectoryForecast, PredictError> {
        check_pose("motor_command", motor)?;
        check_pose("initial_object", initial_object)?;
        if finger.is_empty() {
            return Err(invalid("finger", "needs at least one pose"));
        }
        for (t, a) in finger.iter().enumerate() {
            check_pose(&format!("finger[{t}]"), a)?;
        }
        let (m, scaling) = model(self, motor)?;
        let lm = &self.params().local_maps;
        // A noisy start lies on its face, where the trials began: every pose of a rollout
        // inherits the start's error.
        let filter = &self.params().filter;
        let noisy = filter.active(scaling.noise.as_ref());
        let placed = scaling
            .noise
            .as_ref()
            .filter(|_| noisy)
            .and_then(|noise| self.start.estimate(initial_object, 1, noise, filter.gate));
        let start = self.on_face(noisy, placed.unwrap_or(*initial_object));
        let initial_object = &start;
        // Noisy cells' ranges hold the tracker's residue already: widened, the noisy varied
        // scene's rollouts were 0.1–0.8% worse through the service (README, eighteenth round).
        let (margin, contact) = if noisy {
            (0.0, false)
        } else {
            (lm.rollout_clamp_margin, lm.contact_push)
        };
        let m = m.for_rollout(margin, contact);
        // With `rollout_cuts` = 0 there are no neighbours and the medoid is the own rollout.
        let mut rollouts = vec![rollout(
            &m,
            scaling,
            motor,
            initial_object,
            finger,
            decoding,
        )];
        for id in self.tree().across_cuts(m.region, motor, lm.rollout_cuts) {
            if let Ok((other, _)) = region_model(self, id) {
                rollouts.push(rollout(
                    &other.for_rollout(margin, contact),
                    scaling,
                    motor,
                    initial_object,
                    finger,
                    decoding,
                ));
            }
        }
        let own = self.region(m.region);
        let votes = rollout_votes(
            own.map_or(&[][..], |r| &r.behaviors),
            own.map_or(0, |r| r.trial_count),
            rollouts[1..]
                .iter()
                .map(|r| self.region(r.region).map_or(0, |x| x.trial_count)),
        );
        let mut best = medoid(&rollouts, &votes);
        if !noisy && lm.contact_choice {
            best = most_plausible(self, &rollouts, best, finger);
        }
        let mut traj = rollouts.swap_remove(best);
        self.rest.snap_rollout(
            &mut traj.objects,
            self.rest_tolerance(),
            decode::REST_RADIUS,
            lm.rest_snap,
        );
        Ok(traj)
    }

    /// Long-term concept prediction: behaviour probabilities and per-step symbols.
    pub fn predict_concept(
        &self,
        motor: &Pose,
        initial_object: &Pose,
        finger: &[Pose],
    ) -> Result<ConceptForecast, PredictError> {
        let traj = self.predict_trajectory(motor, initial_object, finger)?;
        // The concept machine that reads the rollout's input symbols is the one of the region
        // whose input quantizer gave them (with `rollout_cuts`, a neighbour's).
        let (m, scaling) = region_model(self, traj.region)?;
        let states: Vec<[f64; STATE_DIM]> = traj
            .objects
            .iter()
            .map(|b| normalised_state(scaling, b))
            .collect();
        let (behavior, probabilities, concepts) = match self.params().concept_decoding {
            ConceptDecoding::MeanMarginal => mean_marginal(m.concept, &states, &traj.inputs),
            ConceptDecoding::MostLikelyBehavior => {
                let predicted = Trial {
                    motor_command: *motor,
                    action: None,
                    steps: traj
                        .objects
                        .iter()
                        .zip(finger)
                        .map(|(&object, &finger)| Step { finger, object })
                        .collect(),
                    behavior: None,
                    symbols: None,
                };
                let motions = features::motion_symbols(&predicted, &self.params().labels);
                most_likely_behavior(m.concept, &states, &traj.inputs, &motions)
            }
        };
        Ok(ConceptForecast {
            behavior,
            probabilities,
            symbols: concepts
                .iter()
                .map(|&c| SYMBOLS[c % SYMBOLS.len()])
                .collect(),
            concepts,
            region: m.region,
            model_version: m.version,
        })
    }
}

/// A long-term rollout in one region's model (Eq. 38).
fn rollout(
    m: &Model<'_>,
    scaling: &FeatureScaling,
    motor: &Pose,
    initial_object: &Pose,
    finger: &[Pose],
    decoding: Decoding,
) -> TrajectoryForecast {
    let mut objects = Vec::with_capacity(finger.len());
    let mut entropy = Vec::with_capacity(finger.len());
    let mut inputs = Vec::with_capacity(finger.len());
    objects.push(*initial_object);
    let mut prev = *initial_object;
    let mut current = *initial_object;
    let mut d = m.trajectory.start(&normalised_state(scaling, &current));
    let mut reanchored = 0;
    let mut touched = false;
    let own_points = m
        .maps
        .filter(|_| m.contact)
        .map(|maps| contact::ContactSet::new(&[&maps.contact]));
    for (k, a) in finger[..finger.len() - 1].iter().enumerate() {
        let ctx = step_context(scaling, m.q_in, motor, a, &finger[k + 1], &prev, &current);
        let x = ctx.x;
        inputs.push(x);
        let s = normalised_state(scaling, &current);
        let (pred, re) = step_or_reanchor(m.trajectory, &d, &s, x);
        reanchored += usize::from(re);
        let next = match (&pred, decoding, m.maps) {
            (_, Decoding::LocalLinear, Some(_)) => local_linear(scaling, m, &current, &ctx, None),
            (Some(p), ..) => decode(decoding, scaling, m, &current, &ctx, p, None),
            (None, ..) => current,
        };
        let mut next = next;
        // Only up to the first contact: see `contact`'s module docs.
        if let Some(points) = own_points.as_ref().filter(|_| !touched) {
            if let Some(shift) = contact::push_out(points, a, &finger[k + 1], &current, &next) {
                for (p, d) in next.iter_mut().zip(shift.iter()) {
                    *p += d;
                }
            }
            touched = contact::pushed(a, &finger[k + 1], &current, &next);
        }
        entropy.push(pred.as_ref().map_or(0.0, |p| p.output_entropy()));
        if let Some(p) = pred {
            d = p.next;
        }
        objects.push(next);
        prev = current;
        current = next;
    }
    TrajectoryForecast {
        objects,
        entropy,
        region: m.region,
        model_version: m.version,
        reanchored,
        inputs,
    }
}

/// How many of the neighbours' votes the region's own rollout weighs in [`medoid`] when the
/// region's recent trials all behaved alike: with four neighbours, a two-outcome push follows
/// theirs only when all four agree against it. On the fixed scene, where the action alone
/// decides the outcome and a neighbour across a cut is another start pose, 1 and 2 votes made
/// the long-term error 2.1× and 1.1× worse (300 trials, seed 3: 0.296 → 0.633 and 0.326 mm),
/// 3 tied it (0.292 mm); on the varied scene 3 votes took it from 5.669 to 4.945 mm (2 votes:
/// 4.722). README, "Tenth round".
const OWN_ROLLOUT_VOTES: f64 = 3.0;

/// The own rollout's votes in a region whose recent trials showed more than one behaviour
/// (any Gini impurity, [`super::progress::impurity`]): there the region's handful of trials is
/// a small sample of the push's outcomes, and its neighbours' rollouts are more of it. README,
/// issue 12's twenty-first round: on the varied scene, through the service, 3 → 2 votes took the
/// long-term error 0.1–8% lower on each of six training sets (mean 5.11 → 4.93 mm), the fixed
/// scene's tied; 1.5 and 1 vote did better on the varied scene (4.82, 4.87 mm) and made the
/// fixed scene's 4% worse, where a mixed region sits on a boundary the action decides.
const MIXED_OWN_ROLLOUT_VOTES: f64 = 2.0;

/// Trials a leaf must have seen for its rollout to weigh its full votes in [`medoid`]; a leaf
/// that has seen fewer weighs their share. A leaf just split off holds one or two trials, and
/// its maps and machine are fitted on them alone. README, issue 12's twenty-first round: for the
/// neighbours, 3 took the fixed scene's clean long-term error through the service from 0.1475
/// to 0.1400 mm and the varied scene's, over six training sets, from 4.931 to 4.896 mm (2:
/// 0.1485, 4.889; 4: 0.1427, 4.916; 5: worse with `--noise` by up to 14%); the twenty-second
/// round scaled the region's own votes alike (fixed 0.1400 → 0.1384 mm, varied 4.896 → 4.788).
const FULL_VOTE_TRIALS: f64 = 3.0;

/// The votes of a push's rollouts in [`medoid`]: the region's own from the behaviours of its
/// recent trials, then one per neighbour; each scaled by the share of [`FULL_VOTE_TRIALS`] its
/// leaf has seen.
fn rollout_votes(
    own_behaviors: &[Behavior],
    own_trials: usize,
    neighbour_trials: impl IntoIterator<Item = usize>,
) -> Vec<f64> {
    let share = |n: usize| (n as f64 / FULL_VOTE_TRIALS).min(1.0);
    let own = if super::progress::impurity(own_behaviors) > 0.0 {
        MIXED_OWN_ROLLOUT_VOTES
    } else {
        OWN_ROLLOUT_VOTES
    };
    let own = own * share(own_trials);
    std::iter::once(own)
        .chain(neighbour_trials.into_iter().map(share))
        .collect()
}

/// The rollout whose summed distance to the others, each weighed by its `votes`, is the least;
/// the first one (the region's own) wins ties. Distances are summed over the steps, a turn
/// counted as the displacement of a point [`decode::REST_RADIUS`] from the centre.
fn medoid(rollouts: &[TrajectoryForecast], votes: &[f64]) -> usize {
    // Each pose's rotation once, not once per pair of rollouts: the same numbers as
    // `geometry::pose_distance`, which builds both rotations on every call.
    let rotations: Vec<Vec<_>> = rollouts
        .iter()
        .map(|r| {
            r.objects
                .iter()
                .map(|p| crate::geometry::rotation_from_euler(p[3], p[4], p[5]))
                .collect()
        })
        .collect();
    let distance = |a: usize, b: usize| -> f64 {
        let (pa, pb) = (&rollouts[a].objects, &rollouts[b].objects);
        pa.iter()
            .zip(pb)
            .zip(rotations[a].iter().zip(&rotations[b]))
            .map(|((p, q), (rp, rq))| {
                crate::geometry::position_distance(p, q) + decode::REST_RADIUS * rp.angle_to(rq)
            })
            .sum()
    };
    let n = rollouts.len();
    let mut total = vec![0.0; n];
    for i in 0..n {
        for j in i + 1..n {
            let d = distance(i, j);
            total[i] += votes[j] * d;
            total[j] += votes[i] * d;
        }
    }
    (0..n).fold(0, |b, i| if total[i] < total[b] { i } else { b })
}

/// The rollout whose pushes the training pushes' contact points explain best
/// ([`contact::implausibility`], over every region's points: a region is a part of the action
/// space, the faces the finger touches are the one object's): `medoid` unless another one is
/// more plausible by a finger's mean step ([`clearly_more_plausible`]). The medoid follows the
/// majority, and on the fixed scene the neighbours across a cut are other start poses: a push
/// whose finger slides off the end of its face went on being pushed with theirs (README, issue
/// 12's twentieth round).
fn most_plausible(
    l: &Learner,
    rollouts: &[TrajectoryForecast],
    medoid: usize,
    finger: &[Pose],
) -> usize {
    let slices: Vec<&[f32]> = l
        .tree()
        .leaves()
        .filter_map(|id| l.region(id)?.local_maps.as_deref())
        .map(|maps| maps.contact.as_slice())
        .collect();
    let points = contact::ContactSet::new(&slices);
    if points.is_empty() {
        return medoid;
    }
    let steps: Vec<f64> = finger
        .windows(2)
        .map(|w| crate::geometry::pose_distance(&w[0], &w[1]).0)
        .filter(|&d| d > 0.0)
        .collect();
    let margin = steps.iter().sum::<f64>() / steps.len().max(1) as f64;
    let score = |r: &TrajectoryForecast, stop_above: f64| {
        contact::implausibility(&points, finger, &r.objects, stop_above)
    };
    // Scores are never negative: a medoid within the margin stands, its rivals unscored; a
    // rival is scored only as far as the medoid's score less the margin.
    let own = score(&rollouts[medoid], f64::INFINITY);
    let Some(bar) = own.map(|s| s - margin).filter(|&bar| bar > 0.0) else {
        return medoid;
    };
    let scores: Vec<Option<f64>> = (0..rollouts.len())
        .map(|i| {
            if i == medoid {
                own
            } else {
                score(&rollouts[i], bar)
            }
        })
        .collect();
    clearly_more_plausible(&scores, medoid, margin)
}

/// The least implausible of `scores` when it is below the medoid's by more than `margin`, else
/// the medoid; the medoid too when it has no score (its object turns: the contact points know
/// only pushes that slide). Smaller differences are the maps' own lag at the onset and the
/// gaps between the training pushes. Fixed scene, `check predictions`' sets seeds 1 / 2 / 3,
/// 0.1543 / 0.1431 / 0.1578 mm without a choice, with the points of the rollouts' own regions:
/// on any difference 0.1450 / 0.1511 / –, at one step's margin 0.1456 / 0.1394 / 0.1528, at two
/// 0.1456 / 0.1431 / 0.1578 (every region's points, one step: 0.1477 / 0.1394 / 0.1528).
fn clearly_more_plausible(scores: &[Option<f64>], medoid: usize, margin: f64) -> usize {
    let Some(bar) = scores[medoid].map(|s| s - margin) else {
        return medoid;
    };
    scores
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.map(|s| (i, s)))
        .filter(|&(_, s)| s < bar)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(medoid, |(i, _)| i)
}

/// The behaviour whose probabilities are the largest.
fn most_probable(probabilities: &[f64; 3]) -> Behavior {
    Behavior::ALL
        .into_iter()
        .max_by(|a, b| probabilities[a.index()].total_cmp(&probabilities[b.index()]))
        .unwrap_or(Behavior::Sliding)
}

/// The mean over steps of each step's marginal behaviour probabilities, and each step's most
/// probable concept.
fn mean_marginal(
    machine: &Machine,
    states: &[[f64; STATE_DIM]],
    inputs: &[usize],
) -> (Behavior, [f64; 3], Vec<usize>) {
    let mut d = machine.start(&states[0]);
    let mut probabilities = [0.0; 3];
    let mut concepts = Vec::with_capacity(inputs.len());
    for (t, &x) in inputs.iter().enumerate() {
        let (pred, _) = step_or_reanchor(machine, &d, &states[t], x);
        match pred {
            Some(p) => {
                for &(y, py) in &p.outputs {
                    probabilities[y / SYMBOLS.len()] += py;
                }
                concepts.push(argmax(&p.outputs));
                d = p.next;
            }
            None => {
                concepts.push(still_concept());
                probabilities[Behavior::Sliding.index()] += 1.0;
            }
        }
    }
    let total: f64 = probabilities.iter().sum();
    if total > 0.0 {
        probabilities.iter_mut().for_each(|p| *p /= total);
    }
    (most_probable(&probabilities), probabilities, concepts)
}

/// Floor of a step's probability, so that one event the machine never saw does not rule a
/// behaviour out.
const MODE_FLOOR: f64 = 1e-3;

/// The behaviour of a whole push as one mode, read with the motions the trajectory predicts.
/// A trial has one behaviour B, and the motion symbol m(t) of each predicted step is known from
/// the long-term prediction (labelled as trials are, [`features::motion_symbols`]); the concept
/// machine is parsed once per behaviour, each step conditioned on having emitted the concept
/// (B, m(t)), and scores B by the per-step geometric mean of those emission probabilities
/// (floored at [`MODE_FLOOR`]): the probabilities are these, normalised. The per-step concepts
/// are (B, m(t)) of the winning behaviour, so they name the predicted motions by construction.
fn most_likely_behavior(
    machine: &Machine,
    states: &[[f64; STATE_DIM]],
    inputs: &[usize],
    motions: &[f64],
) -> (Behavior, [f64; 3], Vec<usize>) {
    let mut log_p = [0.0f64; 3];
    for b in Behavior::ALL {
        let bi = b.index();
        let mut d = machine.start(&states[0]);
        for (t, &x) in inputs.iter().enumerate() {
            let y = features::concept_symbol(b, motions.get(t).copied().unwrap_or(0.0));
            let (pred, _) = step_or_reanchor(machine, &d, &states[t], x);
            let Some(p) = pred else {
                continue;
            };
            log_p[bi] += p.output_prob(y).max(MODE_FLOOR).ln();
            let next = machine.observe(&d, x, y);
            d = if next.is_empty() { p.next } else { next };
        }
    }
    let steps = inputs.len().max(1) as f64;
    let max = log_p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut probabilities = log_p.map(|l| ((l - max) / steps).exp());
    let total: f64 = probabilities.iter().sum();
    probabilities.iter_mut().for_each(|p| *p /= total);
    let behavior = most_probable(&probabilities);
    let concepts = (0..inputs.len())
        .map(|t| features::concept_symbol(behavior, motions.get(t).copied().unwrap_or(0.0)))
        .collect();
    (behavior, probabilities, concepts)
}

fn argmax(outputs: &[(usize, f64)]) -> usize {
    outputs
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
        .map_or(still_concept(), |o| o.0)
}

/// "Sliding, not moving": what is predicted when the machine knows nothing.
fn still_concept() -> usize {
    debug_assert!(CONCEPT_SYMBOLS == 3 * SYMBOLS.len());
    Behavior::Sliding.index() * SYMBOLS.len() + 2
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::filter::FilterParams;
    use crate::geometry::pose_distance;
    use crate::learning::carry::CarryStats;
    use crate::learning::decode::LocalMapParams;
    use crate::learning::params::LearnerParams;
    use crate::learning::testdata::{STEPS, sliding, speed};

    fn trained(n: usize) -> Learner {
        let mut l = Learner::new(LearnerParams {
            // One region: the tests are about decoding, not about splitting.
            phi: 1000,
            ..LearnerParams::default()
        });
        for k in 0..n {
            l.learn(sliding(k)).unwrap();
        }
        l.rebuild_stale().unwrap();
        l
    }

    fn history(poses: &[Pose], finger: &[Pose]) -> Vec<Step> {
        poses
            .iter()
            .zip(finger)
            .map(|(&object, &finger)| Step { finger, object })
            .collect()
    }

    /// `l`'s rest poses replaced by `faces`, each seen in three trials (enough to decode).
    fn rest_on(l: &mut Learner, faces: &[Pose]) {
        l.rest = crate::learning::rest_poses::RestPoses::default();
        for _ in 0..3 {
            faces.iter().for_each(|f| l.rest.add(f));
        }
    }

    /// A rollout of region `region` whose object moves `speed` along x per step, 10 steps.
    fn moving(region: RegionId, speed: f64) -> TrajectoryForecast {
        moving_along(region, speed, 0.0)
    }

    /// A rollout of region `region` whose object moves (`vx`, `vy`) per step, 10 steps.
    fn moving_along(region: RegionId, vx: f64, vy: f64) -> TrajectoryForecast {
        TrajectoryForecast {
            objects: (0..10)
                .map(|t| [vx * t as f64, vy * t as f64, 0.0, 0.0, 0.0, 0.0])
                .collect(),
            entropy: Vec::new(),
            region,
            model_version: 0,
            reanchored: 0,
            inputs: Vec::new(),
        }
    }

    #[test]
    fn a_rollout_follows_its_neighbours_only_when_they_outvote_its_own_votes() {
        let slide = 0.002;
        let grown = [10, 10, 10, 10];
        let sure = rollout_votes(&[Behavior::Sliding; 20], 10, grown);
        assert_eq!(sure, [OWN_ROLLOUT_VOTES, 1.0, 1.0, 1.0, 1.0]);
        // Three of four neighbours see the object stay, the fourth slide another way: the
        // region's own slide still answers.
        let three_stay = [
            moving(0, slide),
            moving(1, 0.0),
            moving(2, 0.0),
            moving(3, 0.0),
            moving_along(4, slide, slide),
        ];
        assert_eq!(medoid(&three_stay, &sure), 0);
        // All four do: the first of them answers.
        let four_stay = [
            moving(0, slide),
            moving(1, 0.0),
            moving(2, 0.0),
            moving(3, 0.0),
            moving(4, 0.0),
        ];
        assert_eq!(medoid(&four_stay, &sure), 1);
        // Unless they are leaves just split off, of a trial each.
        let young = rollout_votes(&[Behavior::Sliding; 20], 10, [1, 1, 1, 1]);
        assert_eq!(young[1], 1.0 / FULL_VOTE_TRIALS);
        assert_eq!(medoid(&four_stay, &young), 0);
        // A region just split off itself, of a trial, weighs a third of its votes: three
        // grown neighbours that agree against it answer.
        let split_off = rollout_votes(&[Behavior::Sliding; 20], 1, grown);
        assert_eq!(split_off[0], OWN_ROLLOUT_VOTES / FULL_VOTE_TRIALS);
        assert_eq!(medoid(&three_stay, &split_off), 1);
        // In a region whose trials slid and flipped, the three neighbours outvote it.
        let mut behaviors = vec![Behavior::Sliding; 19];
        behaviors.push(Behavior::Flipping);
        let mixed = rollout_votes(&behaviors, 10, grown);
        assert_eq!(mixed[0], MIXED_OWN_ROLLOUT_VOTES);
        assert_eq!(medoid(&three_stay, &mixed), 1);
        // A runaway neighbour is never the answer.
        let r = medoid(
            &[
                moving(0, 0.0025),
                moving(1, 0.002),
                moving(2, 0.0021),
                moving(3, 0.0019),
                moving(4, 0.05),
            ],
            &mixed,
        );
        assert!(r != 4);
        // One neighbour: the own rollout, whatever it says.
        assert_eq!(medoid(&[moving(0, slide), moving(1, 0.0)], &mixed[..2]), 0);
    }

    #[test]
    fn a_rollout_replaces_the_medoid_only_when_clearly_more_plausible() {
        let scores = [Some(0.010), Some(0.004), Some(0.001), None];
        // Both others beat the medoid by more than the margin: the least answers.
        assert_eq!(clearly_more_plausible(&scores, 0, 0.005), 2);
        // Only the least does.
        assert_eq!(clearly_more_plausible(&scores, 0, 0.007), 2);
        // None does: the medoid.
        assert_eq!(clearly_more_plausible(&scores, 0, 0.01), 0);
        // A medoid no rollout beats, and one whose object turns (no score), answer themselves.
        assert_eq!(clearly_more_plausible(&scores, 2, 0.0), 2);
        assert_eq!(clearly_more_plausible(&scores, 3, 0.0), 3);
    }

    #[test]
    fn long_term_feeds_its_own_predictions_back_eq_38() {
        let mut l = trained(20);
        // A rollout's clamps are wider than a one-step prediction's; the same, the two agree.
        l.params.local_maps.rollout_clamp_margin = 0.0;
        let t = sliding(23);
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let b0 = t.steps[0].object;
        let traj = l
            .predict_trajectory(&t.motor_command, &b0, &finger)
            .unwrap();
        assert_eq!(traj.objects.len(), STEPS);
        assert_eq!(traj.objects[0], b0);
        // Eq. 39: the first step takes b(0) for b(−1); it is the one-step prediction from the
        // history [b(0), b(0)] with the finger at a(0) and its next pose a(1).
        let first = l
            .predict_step_next(
                &t.motor_command,
                &history(&[b0, b0], &[finger[0], finger[0]]),
                Some(&finger[1]),
            )
            .unwrap();
        assert_eq!(traj.objects[1], first.object);
        // Eq. 38: every later step is the one-step prediction from the *predicted* poses.
        for k in 1..STEPS - 1 {
            let steps = history(&traj.objects[k - 1..=k], &finger[k - 1..=k]);
            let p = l
                .predict_step_next(&t.motor_command, &steps, Some(&finger[k + 1]))
                .unwrap();
            assert_eq!(traj.objects[k + 1], p.object, "step {k}");
        }
        // And it tracks the truth: the object ends where the push took it.
        let end = traj.objects[STEPS - 1][0];
        let truth = t.steps[STEPS - 1].object[0];
        assert!((end - truth).abs() < 0.1 * truth, "{end} vs {truth}");
    }

    #[test]
    fn a_rollout_at_rest_lands_on_the_rest_pose_of_the_trials_and_a_moving_one_does_not() {
        let mut l = trained(20);
        let t = sliding(23);
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let b0 = t.steps[0].object;
        l.params.local_maps.rest_snap = 0.0;
        let plain = l
            .predict_trajectory(&t.motor_command, &b0, &finger)
            .unwrap();
        l.params.local_maps.rest_snap = LocalMapParams::default().rest_snap;
        // The trials ended flat on the table; say instead they rested 2° tilted and 1 mm up.
        rest_on(&mut l, &[[0.0, 0.0, 0.001, 2f64.to_radians(), 0.0, 0.0]]);
        let snapped = l
            .predict_trajectory(&t.motor_command, &b0, &finger)
            .unwrap();
        assert_eq!(snapped.objects[0], b0);
        let (mut still, mut moving) = (0, 0);
        for k in 1..STEPS {
            let (p, s) = (&plain.objects[k], &snapped.objects[k]);
            let (dp, turn) = pose_distance(&plain.objects[k - 1], p);
            if dp <= 1e-4 && turn * decode::REST_RADIUS <= 1e-4 {
                still += 1;
                assert!((s[3].to_degrees() - 2.0).abs() < 1e-6, "step {k}: {s:?}");
                assert!((s[2] - 0.001).abs() < 1e-12 && s[0] == p[0] && s[1] == p[1]);
            } else {
                moving += 1;
                assert_eq!(s, p, "step {k}");
            }
        }
        assert!(still >= 2 && moving >= 2, "{still} still, {moving} moving");
    }

    #[test]
    fn a_filtered_one_step_prediction_lies_on_the_face_it_is_near_and_a_raw_one_does_not() {
        let mut l = trained(20);
        // The trials rested 2° tilted and 1 mm up, and on a 6° face.
        rest_on(
            &mut l,
            &[
                [0.0, 0.0, 0.001, 2f64.to_radians(), 0.0, 0.0],
                [0.0, 0.0, 0.003, 0.0, 6f64.to_radians(), 0.0],
            ],
        );
        let t = sliding(23);
        let steps = &t.steps[..8];
        let predict = |l: &Learner| l.predict_step(&t.motor_command, steps).unwrap().object;
        l.params.filter.enabled = Some(true);
        l.params.filter.face_snap = 0.0;
        let free = predict(&l);
        l.params.filter.face_snap = FilterParams::default().face_snap;
        let on_face = predict(&l);
        assert!((on_face[3].to_degrees() - 2.0).abs() < 1e-6, "{on_face:?}");
        assert!((on_face[2] - 0.001).abs() < 1e-12, "{on_face:?}");
        assert_eq!((on_face[0], on_face[1]), (free[0], free[1]));
        assert!(
            (on_face[5] - free[5]).abs() < 1e-3,
            "{on_face:?} against {free:?}"
        );
        // Only the near face: within 1°, its tilt, not the 6° face's.
        l.params.filter.face_snap = 1f64.to_radians();
        assert_eq!(predict(&l), free);
        // A clean track is not filtered, and not snapped.
        l.params.filter.enabled = Some(false);
        l.params.filter.face_snap = FilterParams::default().face_snap;
        let raw = predict(&l);
        let truth = t.steps[8].object;
        assert!(
            (raw[2] - truth[2]).abs() < 1e-6 && raw[3].abs() < 1e-9,
            "{raw:?} against {truth:?}"
        );
    }

    #[test]
    fn a_noisy_rollout_starts_on_its_face_and_a_clean_one_where_it_is_told() {
        let mut l = trained(20);
        rest_on(&mut l, &[[0.0, 0.0, 0.001, 2f64.to_radians(), 0.0, 0.0]]);
        // Where the trials began is `a_noisy_push_begins_where_the_trials_began`'s.
        l.start = Default::default();
        let t = sliding(23);
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let b0 = t.steps[0].object;
        let start = |l: &Learner| {
            l.predict_trajectory(&t.motor_command, &b0, &finger)
                .unwrap()
                .objects[0]
        };
        l.params.filter.enabled = Some(true);
        let noisy = start(&l);
        assert!((noisy[3].to_degrees() - 2.0).abs() < 1e-6, "{noisy:?}");
        assert!((noisy[2] - 0.001).abs() < 1e-12, "{noisy:?}");
        assert_eq!((noisy[0], noisy[1]), (b0[0], b0[1]));
        l.params.filter.enabled = Some(false);
        assert_eq!(start(&l), b0);
    }

    #[test]
    fn a_noisy_push_begins_where_the_trials_began() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut l = trained(20);
        l.params.filter.enabled = Some(true);
        let noise = crate::features::filter::NoiseLevel {
            position: 0.001,
            angle: 0.01,
        };
        l.scaling.as_mut().unwrap().noise = Some(noise);
        let t = sliding(23);
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let at = t.steps[0].object;
        // 200 trials began at `at`, tracked with a 1 mm tracker.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut tracked = |p: &Pose| -> Pose {
            std::array::from_fn(|k| {
                let sd = if k < 3 { noise.position } else { noise.angle };
                p[k] + sd * unit.sample(&mut rng)
            })
        };
        for _ in 0..200 {
            let p = tracked(&at);
            l.start.add(&p);
        }
        // This push's start tracked 1.5 mm and 1 mm off, twice alike.
        let b0 = [at[0] + 0.0015, at[1] - 0.001, at[2], 0.0, 0.0, 0.0];
        let rollout_start = |l: &Learner| {
            l.predict_trajectory(&t.motor_command, &b0, &finger)
                .unwrap()
                .objects[0]
        };
        let one_step = |l: &Learner, first: &Pose| {
            let h = history(&[*first, *first], &finger[..2]);
            l.predict_step_next(&t.motor_command, &h, Some(&finger[2]))
                .unwrap()
                .object
        };
        let from_truth = one_step(&l, &at);
        let started = rollout_start(&l);
        assert!(pose_distance(&started, &at).0 < 0.3e-3, "{started:?}");
        // Tracked twice, the start weighs more against the prior: within a quarter of its
        // offset (1.8 mm).
        let predicted = one_step(&l, &b0);
        assert!(
            pose_distance(&predicted, &from_truth).0 < 0.45e-3,
            "{predicted:?} against {from_truth:?}"
        );
        // Without the trials' starts, or in a clean scene, the tracked start stands.
        let mut unplaced = l.clone();
        unplaced.start = Default::default();
        assert_eq!(rollout_start(&unplaced), b0);
        assert!(pose_distance(&one_step(&unplaced, &b0), &from_truth).0 > 1.5e-3);
        l.params.filter.enabled = Some(false);
        assert_eq!(rollout_start(&l), b0);
    }

    #[test]
    fn the_first_two_poses_are_one_rest_pose_unless_the_gate_tells_them_apart() {
        let step = |x: f64, yaw: f64| Step {
            finger: [0.0; 6],
            object: [x, 0.0, 0.01, 0.0, 0.0, yaw],
        };
        let limits = [0.006, 0.006, 0.006, 0.06, 0.06, 0.06];
        // Jitter within the gate, across the ±π cut: one pose, the mean of both.
        let pi = std::f64::consts::PI;
        let mut steps = vec![
            step(0.001, pi - 0.01),
            step(-0.001, -pi + 0.03),
            step(0.003, 0.0),
        ];
        assert_eq!(at_rest_twice(&mut steps, &limits), 2);
        assert_eq!(steps[0].object, steps[1].object);
        assert!(steps[0].object[0].abs() < 1e-15, "{:?}", steps[0].object);
        assert!(
            (steps[0].object[5] - (-pi + 0.01)).abs() < 1e-12,
            "{:?}",
            steps[0].object
        );
        assert_eq!(steps[2].object, step(0.003, 0.0).object);
        // 7 mm apart: a motion, left alone.
        let mut moving = vec![step(0.0, 0.0), step(0.007, 0.0)];
        assert_eq!(at_rest_twice(&mut moving, &limits), 1);
        assert_eq!(moving[1].object[0], 0.007);
        // One pose: nothing to average.
        let mut one = vec![step(0.001, 0.0)];
        assert_eq!(at_rest_twice(&mut one, &limits), 1);
        assert_eq!(one[0].object[0], 0.001);
    }

    #[test]
    fn local_maps_beat_the_prototypes_and_persistence_one_step() {
        let l = trained(20);
        let (mut err_ll, mut err_proto, mut err_persist) = (0.0, 0.0, 0.0);
        for k in 20..26 {
            let t = sliding(k);
            for end in 2..STEPS {
                let steps = &t.steps[..end];
                let truth = t.steps[end].object[0];
                for (d, acc) in [
                    (Decoding::LocalLinear, &mut err_ll),
                    (Decoding::OutputPrototypes, &mut err_proto),
                ] {
                    let f = l
                        .predict_step_with(&t.motor_command, steps, None, d, Anchoring::default())
                        .unwrap();
                    *acc += (f.object[0] - truth).abs();
                }
                err_persist += (steps[end - 1].object[0] - truth).abs();
            }
        }
        assert!(err_ll < 0.8 * err_proto, "{err_ll} vs {err_proto}");
        assert!(err_ll < 0.2 * err_persist, "{err_ll} vs {err_persist}");
    }

    #[test]
    fn both_machine_decodings_follow_their_definitions() {
        let l = trained(12);
        let t = sliding(3);
        let (m, scaling) = model(&l, &t.motor_command).unwrap();
        let current = t.steps[10].object;
        let ctx = step_context(
            scaling,
            m.q_in,
            &t.motor_command,
            &t.steps[10].finger,
            &t.steps[11].finger,
            &t.steps[9].object,
            &current,
        );
        // Λ_o⁻¹: the current pose composed with the mixture of two output prototypes.
        let ys = [0, m.q_out.len() - 1];
        let pred = StepPrediction {
            outputs: vec![(ys[0], 0.25), (ys[1], 0.75)],
            next: StateDist::single(0),
            mass: 1.0,
            vanished: false,
        };
        let got = decode(
            Decoding::OutputPrototypes,
            scaling,
            &m,
            &current,
            &ctx,
            &pred,
            None,
        );
        let mut o = [0.0; OUTPUT_DIM];
        for (y, p) in [(ys[0], 0.25), (ys[1], 0.75)] {
            for (acc, v) in o.iter_mut().zip(m.q_out.prototype(y)) {
                *acc += p * v;
            }
        }
        let raw = scaling.output.invert(&o);
        let want = apply_motion(&current, &raw.try_into().unwrap());
        for k in 0..6 {
            assert!((got[k] - want[k]).abs() < 1e-12);
        }
        // Λ_s⁻¹: the model vector of the predicted state, back in physical units, whatever the
        // current pose.
        let q = m.trajectory.n_states() - 1;
        let pred = StepPrediction {
            next: StateDist::single(q),
            ..pred
        };
        let got = decode(
            Decoding::StateVectors,
            scaling,
            &m,
            &[9.0; 6],
            &ctx,
            &pred,
            None,
        );
        let want = scaling.state.invert(m.trajectory.state_vector(q));
        for k in 0..6 {
            assert!((got[k] - want[k]).abs() < 1e-12);
        }
        // The object moves at its own speed: the local map, fed the observed velocity, knows it.
        let got = local_linear(scaling, &m, &current, &ctx, None);
        let truth = t.steps[11].object[0];
        assert!(
            (got[0] - truth).abs() < 0.05 * speed(3),
            "{} vs {truth}",
            got[0]
        );
    }

    /// A learner of `n` trials made by `make`, with the given local-map parameters.
    fn trained_with(n: usize, make: fn(usize) -> Trial, maps: LocalMapParams) -> Learner {
        let mut l = Learner::new(LearnerParams {
            phi: 1000,
            local_maps: maps,
            ..LearnerParams::default()
        });
        for k in 0..n {
            l.learn(make(k)).unwrap();
        }
        l.rebuild_stale().unwrap();
        l
    }

    /// A push whose object slips under the finger: it moves at 50–100% of the finger's speed
    /// once touched, the share set by the trial.
    fn slipping(k: usize) -> Trial {
        let mut t = sliding(k);
        let share = 0.5 + 0.1 * ((k * 7) % 6) as f64;
        for s in &mut t.steps {
            s.object[0] *= share;
        }
        t
    }

    #[test]
    fn a_rollout_s_object_is_moved_out_of_the_finger_s_way_at_first_contact() {
        // Trained on objects resting at x = 0 until the finger reaches them, asked about one 1 cm
        // nearer the finger: maps of the scene's poses expect it to move where the others did, two
        // steps late, while the finger is in it.
        let mut t = sliding(13);
        for s in &mut t.steps {
            s.finger[0] -= 0.01;
            s.object[0] -= 0.01;
        }
        t.motor_command[0] -= 0.01;
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let touch = t.steps.iter().position(|s| s.finger[0] > -0.01).unwrap();
        let at_contact = |contact_push: bool| {
            let l = trained_with(
                12,
                sliding,
                LocalMapParams {
                    contact_push,
                    ..LocalMapParams::default()
                },
            );
            let region = l.tree().route(&t.motor_command);
            let points = l
                .region(region)
                .unwrap()
                .local_maps
                .as_ref()
                .unwrap()
                .contact
                .len();
            let traj = l
                .predict_trajectory(&t.motor_command, &t.steps[0].object, &finger)
                .unwrap();
            // Where the rollout's object is on the step the finger first reached it.
            (points, traj.objects[touch][0] - t.steps[touch].object[0])
        };
        let (points, moved_out) = at_contact(true);
        let (none, left_behind) = at_contact(false);
        assert!(points > 0 && none == 0, "{points} {none}");
        assert!(moved_out.abs() < 1e-6, "{moved_out}");
        assert!(left_behind < -0.5 * speed(13), "{left_behind}");
    }

    #[test]
    fn a_one_step_prediction_adds_the_chosen_share_of_the_last_steps_error() {
        let mut l = trained_with(15, sliding, LocalMapParams::default());
        // Trained on objects that move with the finger, asked about one that slips: the maps
        // are off on its pushed steps.
        let t = slipping(41);
        let s = 12;
        let predict = |l: &Learner, upto: usize| {
            l.predict_step_next(
                &t.motor_command,
                &t.steps[..=upto],
                Some(&t.steps[upto + 1].finger),
            )
            .unwrap()
            .object
        };
        l.carry = CarryStats::default();
        assert_eq!(l.carry.rho(1.0), [0.0; OUTPUT_DIM]);
        let plain = predict(&l, s);
        let last_error = t.steps[s].object[0] - predict(&l, s - 1)[0];
        assert!(last_error.abs() > 1e-6, "{last_error}");
        // The share of it carried: the map's motion at s over its motion at s − 1.
        let (m, scaling) = model(&l, &t.motor_command).unwrap();
        let sizes = [s - 1, s].map(|k| {
            map_residual(m.maps.unwrap(), &m, scaling, &t.motor_command, &t.steps, k).size
        });
        let share = carry::damping(&sizes[0], &sizes[1])[0];
        assert!(share > 0.5 && share <= 1.0, "{share}");
        // Errors that persisted along earlier pushes choose ρ = 1 for the positions, 0.5 at most.
        let persistent = StepError {
            residual: [0.3; OUTPUT_DIM],
            size: [1.0; 2],
        };
        for _ in 0..5 {
            l.carry.add_trial(&[persistent; 10]);
        }
        assert_eq!(l.carry.rho(1.0), [1.0; OUTPUT_DIM]);
        let carried = predict(&l, s);
        assert!(
            (carried[0] - plain[0] - share * last_error).abs() < 1e-10,
            "{carried:?} {plain:?}"
        );
        l.params.local_maps.residual_carry = 0.5;
        let half = predict(&l, s);
        assert!((half[0] - plain[0] - 0.5 * share * last_error).abs() < 1e-10);
        // Long-term predictions observe no error: unchanged.
        let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
        let rollout = l
            .predict_trajectory(&t.motor_command, &t.steps[0].object, &finger)
            .unwrap();
        l.carry = CarryStats::default();
        let plain_rollout = l
            .predict_trajectory(&t.motor_command, &t.steps[0].object, &finger)
            .unwrap();
        assert_eq!(rollout.objects, plain_rollout.objects);
    }

    /// A push whose object first settles: it sinks 0.5 mm between b(0) and b(1) (as a
    /// simulated object settles on the table), then behaves as in [`sliding`].
    fn settling(k: usize) -> Trial {
        let mut t = sliding(k);
        t.steps[0].object[2] += 5e-4;
        t
    }

    #[test]
    fn the_first_step_of_a_rollout_is_learnt_as_eq_39_poses_it() {
        // The first long-term step has no observed b(−1): b(0) stands in, so o(−1) reads 0.
        // Events of Def. 6 (t ≥ 1, o(t−1) observed) never show the settling with o(t−1) = 0;
        // fitting the maps on the first steps as well is what makes the rollout start right.
        let err = |first_steps: bool| {
            let l = trained_with(
                20,
                settling,
                LocalMapParams {
                    first_steps,
                    // A rollout that misses the settling stays put, and at rest it would land
                    // on the trials' rest height: this test is about the maps alone.
                    rest_snap: 0.0,
                    ..LocalMapParams::default()
                },
            );
            let mut e = 0.0;
            // Pushes like trials 0..6 (the 140th trial repeats the first): each has its twin
            // among the training trials, so only the first step's event can be missing.
            for k in 140..146 {
                let t = settling(k);
                let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
                let traj = l
                    .predict_trajectory(&t.motor_command, &t.steps[0].object, &finger)
                    .unwrap();
                e += (traj.objects[1][2] - t.steps[1].object[2]).abs();
            }
            e / 6.0
        };
        let (with, without) = (err(true), err(false));
        assert!(
            without > 2e-4,
            "{without} m: the settling is missed without them"
        );
        assert!(with < 0.1 * without, "{with} vs {without} m");
    }

    #[test]
    fn the_predicting_region_holds_the_nearest_trial() {
        // Several regions (φ = 4), then queries anywhere: the answering leaf is the one whose
        // trials hold the motor command nearest to the query (brute force over all leaves, in
        // the normalised input metric), not merely the leaf the query routes to.
        let mut l = Learner::new(LearnerParams {
            phi: 4,
            ..LearnerParams::default()
        });
        for k in 0..24 {
            l.learn(sliding(k)).unwrap();
            l.rebuild_stale().unwrap();
        }
        assert!(l.leaves().len() >= 3, "{} leaves", l.leaves().len());
        let scale = l.scaling().unwrap().input.scale[..6].to_vec();
        let dist = |a: &Pose, b: &Pose| -> f64 {
            (0..6).map(|k| ((a[k] - b[k]) * scale[k]).powi(2)).sum()
        };
        let mut differs = 0;
        for q in 0..200 {
            let f = q as f64 / 200.0;
            let m: Pose = [
                -0.03 + 0.25 * f,
                0.07 * ((q * 7) % 13) as f64 / 13.0,
                0.01,
                0.0,
                0.0,
                0.0,
            ];
            let best = l
                .leaves()
                .into_iter()
                .filter(|&r| l.region(r).unwrap().predicts())
                .flat_map(|r| l.region(r).unwrap().motors.iter().map(move |p| (r, p)))
                .min_by(|a, b| dist(a.1, &m).total_cmp(&dist(b.1, &m)))
                .unwrap();
            let chosen = l.predicting_region(&m);
            let nearest_in_chosen = l
                .region(chosen)
                .unwrap()
                .motors
                .iter()
                .map(|p| dist(p, &m))
                .fold(f64::INFINITY, f64::min);
            assert!(
                (nearest_in_chosen - dist(best.1, &m)).abs() < 1e-12,
                "query {q}: leaf {chosen} against {}",
                best.0
            );
            differs += usize::from(chosen != l.tree().route(&m));
        }
        // Boxes of the motor space reach beyond their trials: some queries are answered elsewhere.
        assert!(differs > 0);
        // A trial's own motor command is answered by the leaf that learnt it.
        for k in 0..24 {
            let m = sliding(k).motor_command;
            let r = l.predicting_region(&m);
            assert!(l.region(r).unwrap().motors.contains(&m), "trial {k}");
        }
    }

    #[test]
    fn one_step_beats_both_baselines_most_where_the_object_starts_moving() {
        // Persistence predicts b(t), constant velocity b(t) ⊕ o(t−1). At the contact the object
        // starts to move: persistence and constant velocity both miss the whole first motion;
        // the local maps know from the finger's pose (and its next step) when it comes. (On
        // these pushes, at constant speed once moving, constant velocity is exact elsewhere.)
        let l = trained(20);
        let (mut ours, mut persist) = (0.0, 0.0);
        let (mut ours_onset, mut velocity_onset) = (0.0, 0.0);
        for k in 20..26 {
            let t = sliding(k);
            let x: Vec<f64> = t.steps.iter().map(|s| s.object[0]).collect();
            for end in 2..STEPS {
                let steps = &t.steps[..end];
                let truth = x[end];
                let f = l
                    .predict_step_next(&t.motor_command, steps, Some(&t.steps[end].finger))
                    .unwrap();
                let e = (f.object[0] - truth).abs();
                let cv = (2.0 * x[end - 1] - x[end - 2] - truth).abs();
                ours += e;
                persist += (x[end - 1] - truth).abs();
                // The onset: at rest before, moving after.
                if x[end - 1] == x[end - 2] && truth > x[end - 1] {
                    ours_onset += e;
                    velocity_onset += cv;
                }
            }
        }
        assert!(velocity_onset > 0.0, "the validation pushes have an onset");
        assert!(ours < 0.2 * persist, "{ours} vs persistence {persist}");
        assert!(
            ours_onset < 0.5 * velocity_onset,
            "{ours_onset} vs {velocity_onset}"
        );
    }

    #[test]
    fn concepts_line_up_with_the_motions_they_name() {
        // predict_concept's symbol t names the motion from b(t) to b(t+1) (as the labels do):
        // "not moving" while the finger approaches, "forwards" once it pushes; the behaviour is
        // the trials' (sliding). Pushes with one onset (same start and speed, other lateral
        // offsets).
        let same = |k: usize| sliding(20 * k);
        let mut l = Learner::new(LearnerParams {
            phi: 1000,
            ..LearnerParams::default()
        });
        for k in 0..14 {
            l.learn(same(k)).unwrap();
        }
        l.rebuild_stale().unwrap();
        let labels = l.params().labels.clone();
        for decoding in [
            ConceptDecoding::MeanMarginal,
            ConceptDecoding::MostLikelyBehavior,
        ] {
            l.set_concept_decoding(decoding);
            let mut wrong = 0;
            for k in 14..20 {
                let t = same(k);
                let finger: Vec<Pose> = t.steps.iter().map(|s| s.finger).collect();
                let c = l
                    .predict_concept(&t.motor_command, &t.steps[0].object, &finger)
                    .unwrap();
                assert_eq!(c.behavior, Behavior::Sliding, "{decoding:?}");
                assert!(c.probabilities[Behavior::Sliding.index()] > 0.9);
                assert_eq!(c.concepts.len(), STEPS - 1);
                assert_eq!(c.symbols.len(), STEPS - 1);
                let truth = features::motion_symbols(&t, &labels);
                let w = c.symbols.iter().zip(&truth).filter(|(a, b)| a != b).count();
                if decoding == ConceptDecoding::MostLikelyBehavior {
                    // Read off the predicted trajectory: right but for the onset step.
                    assert!(w <= 2, "trial {k}: {:?} vs {:?}", c.symbols, truth);
                }
                wrong += w;
            }
            // The machine's own symbols: its input nodes are coarser than a step near the
            // contact, so the onset may be off by a few steps, not the rest.
            assert!(
                wrong <= 6 * 4,
                "{decoding:?}: {wrong} of {} wrong",
                6 * (STEPS - 1)
            );
        }
    }
}
