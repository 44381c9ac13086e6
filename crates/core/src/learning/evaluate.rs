//! Evaluation of a learner on validation trials (thesis §6.2.3, DESIGN §6): one-step and
//! long-term errors, the persistence and constant-velocity baselines on the same steps, and
//! the misclassification of fine (15-symbol) and coarse (behaviour) concepts.
//!
//! Steps compared:
//! - one-step: b̂(t+1) from steps 0..=t for t = 1..n−1 (the transition events of Def. 6), with
//!   the finger's next pose a(t+1) given (`step`) and without (`step_without_next`);
//! - long-term: b̂(1..=n) from b(0) and the whole finger path.
//!
//! The normalised error of a pose is taken on the state normalisation of the learner, with
//! angle differences wrapped to (−π, π] first: Euler angles jump by 2π at ±π, and such a jump is
//! no error. Persistence predicts b̂(t+1) = b(t) (long-term: b(0) throughout); constant
//! velocity predicts b̂(t+1) = b(t) composed with the last observed motion o(t−1) (long-term it
//! equals persistence, the object being at rest at the start, so it is not reported twice).
use serde::{Deserialize, Serialize};

use super::learner::Learner;
use super::params::Decoding;
use super::predict::{Anchoring, PredictError};
use super::reference::{ActionReference, StepReference};
use super::stats::{Misclassification, PoseErrors, Tail};
use crate::features::{self, FeatureScaling};
use crate::geometry::{apply_motion, motion, pose_difference};
use crate::trial::{Pose, Trial};

/// Errors of a learner and of the baselines on one set of validation trials.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// One-step with the finger's next pose a(t+1) given (as a controller knows it).
    pub step: PoseErrors,
    /// One-step without a(t+1) (the finger's last step repeated).
    #[serde(default)]
    pub step_without_next: PoseErrors,
    pub long: PoseErrors,
    pub persistence_step: PoseErrors,
    pub persistence_long: PoseErrors,
    pub velocity_step: PoseErrors,
    /// The k-NN one-step reference ([`References`]), when given.
    #[serde(default)]
    pub knn_step: PoseErrors,
    /// The nearest-action long-term references (1 and 5 neighbours), when given.
    #[serde(default)]
    pub nearest_action_long: PoseErrors,
    #[serde(default)]
    pub nearest_actions5_long: PoseErrors,
    pub fine_step: Misclassification,
    pub coarse_step: Misclassification,
    pub fine_long: Misclassification,
    pub coarse_long: Misclassification,
    /// The behaviour of each whole trial predicted from the action alone (`predict_concept`).
    #[serde(default)]
    pub behavior_trial: Misclassification,
    /// The same from the behaviour most of the 1 and 5 nearest training actions showed (the
    /// references' neighbours), when given.
    #[serde(default)]
    pub nearest_action_behavior: Misclassification,
    #[serde(default)]
    pub nearest_actions5_behavior: Misclassification,
    /// The long-term errors trial by trial against the 5 nearest actions' ([`Tail`]).
    #[serde(default)]
    pub long_tail: Tail,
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
pub const STEP_VARIANTS: [(Decoding, Anchoring); 6] = [
    (Decoding::LocalLinear, Anchoring::AfterObservedOutput),
    (Decoding::OutputPrototypes, Anchoring::AfterObservedOutput),
    (Decoding::OutputPrototypes, Anchoring::Unlabelled),
    (Decoding::OutputPrototypes, Anchoring::Filtered),
    (Decoding::StateVectors, Anchoring::AfterObservedOutput),
    (Decoding::StateVectors, Anchoring::Unlabelled),
];

/// The long-term variants measured beside the default.
pub const LONG_VARIANTS: [Decoding; 3] = [
    Decoding::LocalLinear,
    Decoding::OutputPrototypes,
    Decoding::StateVectors,
];

/// A variant's name for tables and JSON.
pub fn variant_name(d: Decoding, a: Option<Anchoring>) -> String {
    let d = match d {
        Decoding::LocalLinear => "local_linear",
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
    let raw = pose_difference(truth, predicted);
    std::array::from_fn(|k| raw[k] * scaling.state.scale[k])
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

/// Reference predictors fitted on a learner's training trials (yardsticks, see
/// [`super::reference`]).
pub struct References {
    /// k-NN one-step (k = 10, as in the scikit-learn run).
    pub knn: StepReference,
    pub nearest_action: ActionReference,
    pub nearest_actions5: ActionReference,
}

impl References {
    /// The references on `train`, features normalised with `scaling`.
    pub fn fit(train: &[Trial], scaling: &FeatureScaling) -> Option<References> {
        Some(References {
            knn: StepReference::new(train, scaling, 10)?,
            nearest_action: ActionReference::new(train, scaling, 1)?,
            nearest_actions5: ActionReference::new(train, scaling, 5)?,
        })
    }
}

/// How an evaluation is scored.
#[derive(Default)]
pub struct EvalOptions<'a> {
    /// The scaling of the NRMSE; the learner's own when `None`. Runs that are to be compared
    /// (modes, repeats, sizes) must share one.
    pub scaling: Option<&'a FeatureScaling>,
    pub references: Option<&'a References>,
    /// Also score every decoding/anchoring variant ([`STEP_VARIANTS`], [`LONG_VARIANTS`]).
    pub variants: bool,
}

/// Evaluates `learner` on `trials` on its own scaling, with the variants, without references.
pub fn evaluate(learner: &Learner, trials: &[Trial]) -> Result<Evaluation, PredictError> {
    evaluate_with(
        learner,
        trials,
        &EvalOptions {
            variants: true,
            ..EvalOptions::default()
        },
    )
}

/// Evaluates `learner` on `trials`.
pub fn evaluate_with(
    learner: &Learner,
    trials: &[Trial],
    opts: &EvalOptions<'_>,
) -> Result<Evaluation, PredictError> {
    let own = learner.scaling().ok_or(PredictError::NoScaling)?;
    let scaling = opts.scaling.unwrap_or(own);
    let labels = &learner.params().labels;
    let mut ev = Evaluation {
        step_variants: vec![PoseErrors::default(); STEP_VARIANTS.len()],
        long_variants: vec![PoseErrors::default(); LONG_VARIANTS.len()],
        ..Evaluation::default()
    };
    if !opts.variants {
        ev.step_variants.clear();
        ev.long_variants.clear();
    }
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
            match learner.predict_step_next(m, &steps[..=t], Some(&steps[t + 1].finger)) {
                Ok(f) => add(&mut ev.step, scaling, &f.object, truth),
                Err(PredictError::NoModel { .. }) => {
                    skipped = true;
                    break;
                }
                Err(e) => return Err(e),
            }
            let f = learner.predict_step(m, &steps[..=t])?;
            add(&mut ev.step_without_next, scaling, &f.object, truth);
            if opts.variants {
                for (k, &(d, a)) in STEP_VARIANTS.iter().enumerate() {
                    let f = learner.predict_step_with(m, &steps[..=t], None, d, a)?;
                    add(&mut ev.step_variants[k], scaling, &f.object, truth);
                }
            }
            if let Some(r) = opts.references {
                add(
                    &mut ev.knn_step,
                    scaling,
                    &r.knn.predict(m, &steps[..=t]),
                    truth,
                );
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
        let mut trial_long = PoseErrors::default();
        for (predicted, step) in traj.objects.iter().zip(steps).skip(1) {
            add(&mut ev.long, scaling, predicted, &step.object);
            add(&mut trial_long, scaling, predicted, &step.object);
            add(&mut ev.persistence_long, scaling, &initial, &step.object);
        }
        let mut trial_reference = PoseErrors::default();
        if opts.variants {
            for (k, &d) in LONG_VARIANTS.iter().enumerate() {
                let v = learner.predict_trajectory_with(m, &initial, &finger, d)?;
                for (predicted, step) in v.objects.iter().zip(steps).skip(1) {
                    add(&mut ev.long_variants[k], scaling, predicted, &step.object);
                }
            }
        }
        if let Some(r) = opts.references {
            for (acc, reference, mut this_trial) in [
                (&mut ev.nearest_action_long, &r.nearest_action, None),
                (
                    &mut ev.nearest_actions5_long,
                    &r.nearest_actions5,
                    Some(&mut trial_reference),
                ),
            ] {
                let p = reference.predict(m, &initial, &finger);
                for (predicted, step) in p.iter().zip(steps).skip(1) {
                    add(acc, scaling, predicted, &step.object);
                    if let Some(t) = this_trial.as_deref_mut() {
                        add(t, scaling, predicted, &step.object);
                    }
                }
            }
        }
        ev.reanchored += traj.reanchored;
        ev.long_steps += n;
        let concept = learner.predict_concept(m, &initial, &finger)?;
        ev.behavior_trial
            .add(concept.behavior.index(), behavior.index());
        if let Some(r) = opts.references {
            ev.long_tail.add(
                trial_long.position_mm() / 1000.0,
                trial_reference.position_mm() / 1000.0,
                concept.behavior == behavior,
            );
            for (acc, reference) in [
                (&mut ev.nearest_action_behavior, &r.nearest_action),
                (&mut ev.nearest_actions5_behavior, &r.nearest_actions5),
            ] {
                acc.add(reference.behavior(m, &finger[0]).index(), behavior.index());
            }
        }
        for (t, &c) in concept.concepts.iter().enumerate() {
            ev.fine_long
                .add(c, features::concept_symbol(behavior, symbols[t]));
            ev.coarse_long
                .add(c / features::SYMBOLS.len(), behavior.index());
        }
    }
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::params::LearnerParams;
    use crate::learning::testdata::{STEPS, sliding};

    fn trained(n: usize) -> (Learner, Vec<Trial>) {
        let mut l = Learner::new(LearnerParams {
            phi: 1000,
            ..LearnerParams::default()
        });
        let train: Vec<Trial> = (0..n).map(sliding).collect();
        for t in &train {
            l.learn(t.clone()).unwrap();
        }
        l.rebuild_stale().unwrap();
        (l, train)
    }

    #[test]
    fn baselines_and_references_by_hand() {
        let (l, train) = trained(12);
        let scaling = l.scaling().unwrap().clone();
        let refs = References::fit(&train, &scaling).unwrap();
        // Validation: trials the learner has seen, so the 1-NN action reference replays them.
        let val: Vec<Trial> = (0..3).map(sliding).collect();
        let ev = evaluate_with(
            &l,
            &val,
            &EvalOptions {
                scaling: Some(&scaling),
                references: Some(&refs),
                variants: true,
            },
        )
        .unwrap();
        // Persistence predicts b(t), constant velocity b(t) + (b(t) − b(t−1)); one-step scores
        // t = 1..n−1. The objects move along x only, so the errors are |Δx| by hand.
        let (mut persist, mut cv, mut steps) = (0.0, 0.0, 0);
        for t in &val {
            let x: Vec<f64> = t.steps.iter().map(|s| s.object[0]).collect();
            for k in 1..x.len() - 1 {
                persist += (x[k + 1] - x[k]).abs();
                cv += (x[k + 1] - 2.0 * x[k] + x[k - 1]).abs();
                steps += 1;
            }
        }
        assert_eq!(ev.persistence_step.steps(), steps);
        let mm = |v: f64| 1000.0 * v / steps as f64;
        assert!((ev.persistence_step.position_mm() - mm(persist)).abs() < 1e-9);
        assert!((ev.velocity_step.position_mm() - mm(cv)).abs() < 1e-9);
        assert!(
            mm(cv) < 0.5 * mm(persist),
            "the data must tell the two apart"
        );
        // The 1-NN action reference on training trials is exact; persistence long-term is not.
        assert!(ev.nearest_action_long.position_mm() < 1e-9);
        assert!(ev.persistence_long.position_mm() > 1.0);
        assert_eq!(ev.long.steps(), val.len() * (STEPS - 1));
        // NRMSE on the given scaling: persistence's position error over 6 dimensions.
        assert!(ev.persistence_step.nrmse() > 0.0);
        assert_eq!(ev.step_variants.len(), STEP_VARIANTS.len());
        // Concepts: all sliding, and the learner was told so.
        assert_eq!(ev.coarse_step.rate(), 0.0);
        assert_eq!(ev.behavior_trial.total, val.len());
        assert_eq!(ev.behavior_trial.rate(), 0.0);
        assert_eq!(ev.nearest_action_behavior.total, val.len());
        assert_eq!(ev.nearest_action_behavior.rate(), 0.0);
        assert_eq!(ev.nearest_actions5_behavior.total, val.len());
    }

    #[test]
    fn nrmse_of_the_baselines_on_a_fixed_scaling_by_hand() {
        let (l, _) = trained(12);
        let mut scaling = l.scaling().unwrap().clone();
        // Positions in units of 5 cm, angles in radians: a scaling chosen by hand.
        scaling.state.scale = vec![20.0, 20.0, 20.0, 1.0, 1.0, 1.0];
        let val: Vec<Trial> = (30..33).map(sliding).collect();
        let ev = evaluate_with(
            &l,
            &val,
            &EvalOptions {
                scaling: Some(&scaling),
                ..EvalOptions::default()
            },
        )
        .unwrap();
        // The objects move along x only: the squared normalised error of a step is (20·Δx)²
        // in one of six dimensions.
        let (mut persist, mut cv, mut long, mut steps, mut long_steps) = (0.0, 0.0, 0.0, 0, 0);
        for t in &val {
            let x: Vec<f64> = t.steps.iter().map(|s| s.object[0]).collect();
            for k in 1..x.len() - 1 {
                persist += (20.0 * (x[k + 1] - x[k])).powi(2);
                cv += (20.0 * (x[k + 1] - 2.0 * x[k] + x[k - 1])).powi(2);
                steps += 1;
            }
            for xk in &x[1..] {
                long += (20.0 * (xk - x[0])).powi(2);
                long_steps += 1;
            }
        }
        let nrmse = |sum: f64, n: usize| (sum / (6 * n) as f64).sqrt();
        assert!((ev.persistence_step.nrmse() - nrmse(persist, steps)).abs() < 1e-12);
        assert!((ev.velocity_step.nrmse() - nrmse(cv, steps)).abs() < 1e-12);
        assert!((ev.persistence_long.nrmse() - nrmse(long, long_steps)).abs() < 1e-12);
        // The learner, on the same scale, beats persistence on trials it has not seen.
        assert!(
            ev.step.nrmse() < 0.5 * ev.persistence_step.nrmse(),
            "{} against {}",
            ev.step.nrmse(),
            ev.persistence_step.nrmse()
        );
        assert!(ev.long.nrmse() < 0.5 * ev.persistence_long.nrmse());
    }

    #[test]
    fn one_fixed_scaling_makes_runs_comparable() {
        let (l, _) = trained(12);
        let val: Vec<Trial> = (20..22).map(sliding).collect();
        let own = evaluate(&l, &val).unwrap();
        let mut doubled = l.scaling().unwrap().clone();
        doubled.state.scale.iter_mut().for_each(|s| *s *= 2.0);
        let fixed = evaluate_with(
            &l,
            &val,
            &EvalOptions {
                scaling: Some(&doubled),
                ..EvalOptions::default()
            },
        )
        .unwrap();
        // Same predictions, errors measured on the given scale.
        assert!(
            (fixed.persistence_step.nrmse() - 2.0 * own.persistence_step.nrmse()).abs() < 1e-12
        );
        assert!((fixed.step.nrmse() - 2.0 * own.step.nrmse()).abs() < 1e-12);
        assert_eq!(fixed.step.position_mm(), own.step.position_mm());
        assert!(fixed.step_variants.is_empty());
    }
}
