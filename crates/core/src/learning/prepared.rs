//! A trial as the learner keeps it while it needs it: its normalised features (Def. 5) i(t),
//! s(t), o(t) (Def. 6), its concept symbols and behaviour labels, and what criterion Γ measures
//! of it. Built from the filtered poses when the scene's tracker is noisy.
use serde::{Deserialize, Serialize};

use super::regions::{STEP_VECTOR_DIM, TrialSummary};
use crate::features::{
    self, FeatureScaling, FilterParams, INPUT_DIM, LabelThresholds, STATE_DIM, TrialFeatures,
};
use crate::trial::{Behavior, Pose, Trial};

/// A trial as the learner keeps it: the raw trial and its normalised features and labels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Prepared {
    pub motor: Pose,
    /// What criterion Γ needs of the trial.
    pub summary: TrialSummary,
    /// Normalised i(t) rows, one per event.
    pub inputs: Vec<f64>,
    /// Normalised s rows b(1..n).
    pub states: Vec<f64>,
    /// Normalised o rows o(0..n-1).
    pub outputs: Vec<f64>,
    /// Concept symbol per event (the symbol of o(t)).
    pub concepts: Vec<usize>,
    /// Per event, the finger's step δa(t) = a(t+1) − a(t) (positions, in the output's
    /// normalised units), a regressor of the local maps.
    #[serde(default)]
    pub finger_steps: Vec<[f64; 3]>,
    /// The regressor z(0) of the first step, with b(0) standing in for b(−1) as in a long-term
    /// prediction's first step (Eq. 39); its output is o(0). Empty for a trial without events.
    #[serde(default)]
    pub first_regressor: Vec<f64>,
    pub behavior: Behavior,
}

impl Prepared {
    pub(crate) fn new(
        trial: Trial,
        scaling: &FeatureScaling,
        labels: &LabelThresholds,
        filter: &FilterParams,
    ) -> Prepared {
        // Features come from the filtered poses when the scene's tracker is noisy; the raw
        // trial is kept as it came (it is what is stored and exported).
        let smoothed = scaling
            .noise
            .as_ref()
            .filter(|_| filter.active(scaling.noise.as_ref()))
            .map(|noise| features::filter::smooth_trial(&trial, noise, filter));
        let source = smoothed.as_ref().unwrap_or(&trial);
        let TrialFeatures {
            mut inputs,
            mut states,
            mut outputs,
        } = features::trial_features(source);
        let first_regressor = if inputs.is_empty() {
            Vec::new()
        } else {
            let (a0, b0) = (&source.steps[0].finger, &source.steps[0].object);
            let a1 = &source.steps[1].finger;
            super::predict::step_regressor(scaling, &trial.motor_command, a0, a1, b0, b0).to_vec()
        };
        // Event e is t = e + 1.
        let finger_steps = (0..inputs.len() / INPUT_DIM)
            .map(|e| {
                finger_step(
                    scaling,
                    &trial.steps[e + 1].finger,
                    &trial.steps[e + 2].finger,
                )
            })
            .collect();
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
            motor: trial.motor_command,
            summary: summary(&trial, scaling),
            inputs,
            states,
            outputs,
            concepts,
            finger_steps,
            first_regressor,
            behavior,
        }
    }

    pub fn events(&self) -> usize {
        self.inputs.len() / INPUT_DIM
    }

    /// The finger's and the object's poses a(0..n), b(0..n) the features were made from (the
    /// filtered ones in a noisy scene), undone from their normalisation; empty for a trial
    /// without events.
    pub fn poses(&self, scaling: &FeatureScaling) -> (Vec<Pose>, Vec<Pose>) {
        let events = self.events();
        if events == 0 || self.first_regressor.len() < INPUT_DIM + STATE_DIM {
            return (Vec::new(), Vec::new());
        }
        let pose = |v: &[f64]| -> Pose { std::array::from_fn(|k| v[k]) };
        let first = &self.first_regressor;
        let mut objects = vec![pose(
            &scaling
                .state
                .invert(&first[INPUT_DIM..INPUT_DIM + STATE_DIM]),
        )];
        objects.extend(
            self.states
                .chunks_exact(STATE_DIM)
                .map(|s| pose(&scaling.state.invert(s))),
        );
        let finger = |i: &[f64]| pose(&scaling.input.invert(i)[6..12]);
        let mut fingers = vec![finger(&first[..INPUT_DIM])];
        fingers.extend(self.inputs.chunks_exact(INPUT_DIM).map(finger));
        // a(n) = a(n−1) + δa(n−1).
        let last = fingers[events];
        let step = self
            .finger_steps
            .get(events - 1)
            .copied()
            .unwrap_or([0.0; 3]);
        fingers.push(std::array::from_fn(|k| {
            if k < 3 {
                last[k] + step[k] / scaling.output.scale[k]
            } else {
                last[k]
            }
        }));
        (fingers, objects)
    }
}

/// δa(t) = a(t+1) − a(t) of the positions, scaled like the output's positions (the finger's
/// own step; no mean removed).
pub(crate) fn finger_step(scaling: &FeatureScaling, a: &Pose, next: &Pose) -> [f64; 3] {
    std::array::from_fn(|k| (next[k] - a[k]) * scaling.output.scale[k])
}

/// The [a(t) b(t)] vectors Γ measures, normalised like the inputs (finger) and states.
fn summary(trial: &Trial, scaling: &FeatureScaling) -> TrialSummary {
    let finger = |v: &[f64]| {
        (0..6)
            .map(|k| (v[k] - scaling.input.mean[6 + k]) * scaling.input.scale[6 + k])
            .collect::<Vec<_>>()
    };
    TrialSummary::new(
        trial.motor_command,
        trial.steps.iter().map(|s| {
            let mut v = [0.0; STEP_VECTOR_DIM];
            v[..6].copy_from_slice(&finger(&s.finger));
            v[6..].copy_from_slice(&scaling.state.apply(&s.object));
            v
        }),
    )
}
