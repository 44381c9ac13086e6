//! Evaluation of a learner on validation trials (thesis §6.2.3, DESIGN §6): one-step and
//! long-term errors, the persistence and constant-velocity baselines on the same steps, and
//! the misclassification of fine (15-symbol) and coarse (behaviour) concepts.
//!
//! Steps compared:
//! - one-step: b̂(t+1) from steps 0..=t for t = 1..n−1 (the transition events of Def. 6);
//! - long-term: b̂(1..=n) from b(0) and the whole finger path.
//!
//! The normalised error of a pose is taken on the state normalisation of the learner, with
//! angle differences wrapped to (−π, π] first: Euler angles jump by 2π at ±π, and such a jump is
//! no error. Persistence predicts b̂(t+1) = b(t) (long-term: b(0) throughout); constant
//! velocity predicts b̂(t+1) = b(t) composed with the last observed motion o(t−1) (long-term it
//! equals persistence, the object being at rest at the start, so it is not reported twice).
use serde::{Deserialize, Serialize};

use super::learner::{Decoding, Learner};
use super::predict::{Anchoring, PredictError};
use super::stats::{Misclassification, PoseErrors};
use crate::features::{self, FeatureScaling};
use crate::geometry::{angle_diff, apply_motion, motion};
use crate::trial::{Pose, Trial};

/// Errors of a learner and of the baselines on one set of validation trials.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub step: PoseErrors,
    pub long: PoseErrors,
    pub persistence_step: PoseErrors,
    pub persistence_long: PoseErrors,
    pub velocity_step: PoseErrors,
    pub fine_step: Misclassification,
    pub coarse_step: Misclassification,
    pub fine_long: Misclassification,
    pub coarse_long: Misclassification,
    /// Long-term steps at which the parser re-anchored, and steps predicted.
    pub reanchored: usize,
    pub long_steps: usize,
    /// Trials skipped because their region had no model.
    pub skipped: usize,
    /// One-step errors of every (decoding, anchoring) variant, in [`STEP_VARIANTS`] order.
    pub step_variants: Vec<PoseErrors>,
    /// Long-term errors of both decodings, in [`LONG_VARIANTS`] order.
    pub long_variants: Vec<PoseErrors>,
}

/// The one-step variants measured beside the default.
pub const STEP_VARIANTS: [(Decoding, Anchoring); 5] = [
    (Decoding::OutputPrototypes, Anchoring::AfterObservedOutput),
    (Decoding::OutputPrototypes, Anchoring::Unlabelled),
    (Decoding::OutputPrototypes, Anchoring::Filtered),
    (Decoding::StateVectors, Anchoring::AfterObservedOutput),
    (Decoding::StateVectors, Anchoring::Unlabelled),
];

/// The long-term variants measured beside the default.
pub const LONG_VARIANTS: [Decoding; 2] = [Decoding::OutputPrototypes, Decoding::StateVectors];

/// A variant's name for tables and JSON.
pub fn variant_name(d: Decoding, a: Option<Anchoring>) -> String {
    let d = match d {
        Decoding::OutputPrototypes => "output_prototypes",
        Decoding::StateVectors => "state_vectors",
    };
    match a {
        None => d.to_string(),
        Some(Anchoring::AfterObservedOutput) => format!("{d}+after_output"),
        Some(Anchoring::Unlabelled) => format!("{d}+unlabelled"),
        Some(Anchoring::Filtered) => format!("{d}+filtered"),
    }
}

/// The error of a predicted pose in the normalised space, angles wrapped.
fn normalised_error(scaling: &FeatureScaling, predicted: &Pose, truth: &Pose) -> [f64; 6] {
    let mut d = [0.0; 6];
    for k in 0..6 {
        let raw = if k < 3 {
            predicted[k] - truth[k]
        } else {
            angle_diff(truth[k], predicted[k])
        };
        d[k] = raw * scaling.state.scale[k];
    }
    d
}

pub(crate) fn add(
    errors: &mut PoseErrors,
    scaling: &FeatureScaling,
    predicted: &Pose,
    truth: &Pose,
) {
    errors.add(
        &normalised_error(scaling, predicted, truth),
        &[0.0; 6],
        predicted,
        truth,
    );
}

/// Evaluates `learner` on `trials`.
pub fn evaluate(learner: &Learner, trials: &[Trial]) -> Result<Evaluation, PredictError> {
    let scaling = learner.scaling().ok_or(PredictError::NoScaling)?;
    let labels = &learner.params().labels;
    let mut ev = Evaluation {
        step_variants: vec![PoseErrors::default(); STEP_VARIANTS.len()],
        long_variants: vec![PoseErrors::default(); LONG_VARIANTS.len()],
        ..Evaluation::default()
    };
    for trial in trials {
        let steps = &trial.steps;
        let n = steps.len().saturating_sub(1);
        if n < 2 {
            continue;
        }
        let behavior = trial
            .behavior
            .unwrap_or_else(|| features::behavior(trial, labels));
        let symbols = match &trial.symbols {
            Some(s) => s.clone(),
            None => features::motion_symbols(trial, labels),
        };
        let m = &trial.motor_command;
        // One-step.
        let mut skipped = false;
        for t in 1..n {
            let truth = &steps[t + 1].object;
            match learner.predict_step(m, &steps[..=t]) {
                Ok(f) => add(&mut ev.step, scaling, &f.object, truth),
                Err(PredictError::NoModel { .. }) => {
                    skipped = true;
                    break;
                }
                Err(e) => return Err(e),
            }
            for (k, &(d, a)) in STEP_VARIANTS.iter().enumerate() {
                let f = learner.predict_step_with(m, &steps[..=t], d, a)?;
                add(&mut ev.step_variants[k], scaling, &f.object, truth);
            }
            add(&mut ev.persistence_step, scaling, &steps[t].object, truth);
            let velocity = apply_motion(
                &steps[t].object,
                &motion(&steps[t - 1].object, &steps[t].object),
            );
            add(&mut ev.velocity_step, scaling, &velocity, truth);
            let concept = learner.predict_step_concept(m, &steps[..=t])?;
            let truth_concept = features::concept_symbol(behavior, symbols[t]);
            ev.fine_step.add(concept, truth_concept);
            ev.coarse_step
                .add(concept / features::SYMBOLS.len(), behavior.index());
        }
        if skipped {
            ev.skipped += 1;
            continue;
        }
        // Long-term.
        let finger: Vec<Pose> = steps.iter().map(|s| s.finger).collect();
        let initial = steps[0].object;
        let traj = learner.predict_trajectory(m, &initial, &finger)?;
        for (predicted, step) in traj.objects.iter().zip(steps).skip(1) {
            add(&mut ev.long, scaling, predicted, &step.object);
            add(&mut ev.persistence_long, scaling, &initial, &step.object);
        }
        for (k, &d) in LONG_VARIANTS.iter().enumerate() {
            let v = learner.predict_trajectory_with(m, &initial, &finger, d)?;
            for (predicted, step) in v.objects.iter().zip(steps).skip(1) {
                add(&mut ev.long_variants[k], scaling, predicted, &step.object);
            }
        }
        ev.reanchored += traj.reanchored;
        ev.long_steps += n;
        let concept = learner.predict_concept(m, &initial, &finger)?;
        for (t, &c) in concept.concepts.iter().enumerate() {
            ev.fine_long
                .add(c, features::concept_symbol(behavior, symbols[t]));
            ev.coarse_long
                .add(c / features::SYMBOLS.len(), behavior.index());
        }
    }
    Ok(ev)
}
