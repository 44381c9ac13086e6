//! Reference predictors (yardsticks only; DESIGN §6 and §9): what an off-the-shelf regressor
//! does on the same training trials, so that the gap to the machines is always visible. The
//! service never predicts with them.
//!
//! - [`StepReference`]: k-nearest-neighbour regression of the next motion o(t) on the features
//!   f(t) = [m, a(t), b(t), o(t−1)] (o(t−1) = b(t) ⊖ b(t−1), Def. 9), all normalised with one
//!   given scaling; the prediction is b(t) composed with the mean motion of the k neighbours.
//! - [`ActionReference`]: long-term by nearest actions: the k training trials whose finger start
//!   a(0) and motor command m are nearest give their trajectories, as motions from their own
//!   b(0), averaged and composed onto the query's b(0) (a trial that ended earlier holds its last
//!   pose). The same neighbours give a behaviour reference: the behaviour most of them showed
//!   (a tie goes to the nearest's), beside `predict/concept`'s behaviour from the action.
//!
//! Neighbour search is an exact k-d tree (`kiddo`'s immutable tree), built once per training set.
use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::features::{self, FeatureScaling, LabelThresholds};
use crate::geometry::{apply_motion, motion};
use crate::trial::{Behavior, Pose, Step, Trial};

/// Dimension of the one-step reference's features [m, a(t), b(t), o(t−1)].
const STEP_FEATURES: usize = 24;
/// Dimension of the action features [a(0), m].
const ACTION_FEATURES: usize = 12;

fn scaled(into: &mut [f64], v: &Pose, mean: &[f64], scale: &[f64]) {
    for k in 0..6 {
        into[k] = (v[k] - mean[k]) * scale[k];
    }
}

fn step_features(
    scaling: &FeatureScaling,
    motor: &Pose,
    finger: &Pose,
    prev: &Pose,
    object: &Pose,
) -> [f64; STEP_FEATURES] {
    let mut f = [0.0; STEP_FEATURES];
    let inp = &scaling.input;
    scaled(&mut f[..6], motor, &inp.mean[..6], &inp.scale[..6]);
    scaled(&mut f[6..12], finger, &inp.mean[6..12], &inp.scale[6..12]);
    scaled(
        &mut f[12..18],
        object,
        &scaling.state.mean,
        &scaling.state.scale,
    );
    let o = motion(prev, object);
    scaled(
        &mut f[18..],
        &o,
        &scaling.output.mean,
        &scaling.output.scale,
    );
    f
}

fn mean_motion(motions: impl Iterator<Item = Pose>) -> Pose {
    let mut acc = [0.0; 6];
    let mut n = 0.0;
    for m in motions {
        for (a, v) in acc.iter_mut().zip(m) {
            *a += v;
        }
        n += 1.0;
    }
    if n > 0.0 {
        acc.iter_mut().for_each(|a| *a /= n);
    }
    acc
}

/// k-NN one-step reference.
pub struct StepReference {
    scaling: FeatureScaling,
    k: NonZero<usize>,
    tree: ImmutableKdTree<f64, STEP_FEATURES>,
    motions: Vec<Pose>,
}

impl StepReference {
    /// `None` when the trials hold no transition event.
    pub fn new(trials: &[Trial], scaling: &FeatureScaling, k: usize) -> Option<StepReference> {
        let mut points = Vec::new();
        let mut motions = Vec::new();
        for trial in trials {
            let s = &trial.steps;
            for t in 1..s.len().saturating_sub(1) {
                points.push(step_features(
                    scaling,
                    &trial.motor_command,
                    &s[t].finger,
                    &s[t - 1].object,
                    &s[t].object,
                ));
                motions.push(motion(&s[t].object, &s[t + 1].object));
            }
        }
        if points.is_empty() {
            return None;
        }
        Some(StepReference {
            scaling: scaling.clone(),
            k: NonZero::new(k.max(1)).expect("k ≥ 1"),
            tree: ImmutableKdTree::new_from_slice(&points),
            motions,
        })
    }

    /// b̂(t+1) after the observed `steps` (at least two).
    pub fn predict(&self, motor: &Pose, steps: &[Step]) -> Pose {
        let t = steps.len() - 1;
        let f = step_features(
            &self.scaling,
            motor,
            &steps[t].finger,
            &steps[t - 1].object,
            &steps[t].object,
        );
        let nn = self.tree.nearest_n::<SquaredEuclidean>(&f, self.k);
        let o = mean_motion(nn.iter().map(|n| self.motions[n.item as usize]));
        apply_motion(&steps[t].object, &o)
    }
}

/// Nearest-actions long-term reference.
pub struct ActionReference {
    scaling: FeatureScaling,
    k: NonZero<usize>,
    tree: ImmutableKdTree<f64, ACTION_FEATURES>,
    /// Per training trial, the motions b(0) ⊖ b(t), t = 0..=n.
    trajectories: Vec<Vec<Pose>>,
    /// Per training trial, its behaviour (its label, or read from its motion with the default
    /// thresholds).
    behaviors: Vec<Behavior>,
}

impl ActionReference {
    pub fn new(trials: &[Trial], scaling: &FeatureScaling, k: usize) -> Option<ActionReference> {
        let mut points = Vec::new();
        let mut trajectories = Vec::new();
        let mut behaviors = Vec::new();
        let labels = LabelThresholds::default();
        for trial in trials.iter().filter(|t| !t.steps.is_empty()) {
            behaviors.push(
                trial
                    .behavior
                    .unwrap_or_else(|| features::behavior(trial, &labels)),
            );
            points.push(Self::features(
                scaling,
                &trial.motor_command,
                &trial.steps[0].finger,
            ));
            let b0 = trial.steps[0].object;
            trajectories.push(trial.steps.iter().map(|s| motion(&b0, &s.object)).collect());
        }
        if points.is_empty() {
            return None;
        }
        Some(ActionReference {
            scaling: scaling.clone(),
            k: NonZero::new(k.max(1)).expect("k ≥ 1"),
            tree: ImmutableKdTree::new_from_slice(&points),
            trajectories,
            behaviors,
        })
    }

    fn features(scaling: &FeatureScaling, motor: &Pose, finger0: &Pose) -> [f64; ACTION_FEATURES] {
        let mut f = [0.0; ACTION_FEATURES];
        let inp = &scaling.input;
        scaled(&mut f[..6], finger0, &inp.mean[6..12], &inp.scale[6..12]);
        scaled(&mut f[6..], motor, &inp.mean[..6], &inp.scale[..6]);
        f
    }

    /// The behaviour most of the nearest trials to the action (finger start `finger0`, `motor`)
    /// showed; between behaviours shown equally often, that of the nearest trial among them.
    pub fn behavior(&self, motor: &Pose, finger0: &Pose) -> Behavior {
        let f = Self::features(&self.scaling, motor, finger0);
        let mut nn = self.tree.nearest_n::<SquaredEuclidean>(&f, self.k);
        nn.sort_by(|a, b| a.distance.total_cmp(&b.distance));
        let mut votes = [0usize; 3];
        for n in &nn {
            votes[self.behaviors[n.item as usize].index()] += 1;
        }
        let most = votes.iter().copied().max().unwrap_or(0);
        nn.iter()
            .map(|n| self.behaviors[n.item as usize])
            .find(|b| votes[b.index()] == most)
            .unwrap_or(Behavior::Sliding)
    }

    /// b̂(0..n) (n + 1 = `finger.len()` poses) from the initial pose and the finger path.
    pub fn predict(&self, motor: &Pose, initial: &Pose, finger: &[Pose]) -> Vec<Pose> {
        let Some(a0) = finger.first() else {
            return Vec::new();
        };
        let f = Self::features(&self.scaling, motor, a0);
        let nn = self.tree.nearest_n::<SquaredEuclidean>(&f, self.k);
        (0..finger.len())
            .map(|t| {
                let o = mean_motion(nn.iter().map(|n| {
                    let tr = &self.trajectories[n.item as usize];
                    tr[t.min(tr.len() - 1)]
                }));
                apply_motion(initial, &o)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Normalizer;

    fn identity_scaling() -> FeatureScaling {
        FeatureScaling {
            input: Normalizer::identity(18),
            state: Normalizer::identity(6),
            output: Normalizer::identity(6),
            noise: None,
        }
    }

    /// An object sliding along x at `speed` per step, pushed from a finger at `start`.
    fn sliding(start: f64, speed: f64, n: usize) -> Trial {
        Trial {
            motor_command: [start + 0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
            action: None,
            steps: (0..n)
                .map(|t| Step {
                    finger: [start + 0.01 * t as f64, 0.0, 0.0, 0.0, 0.0, 0.0],
                    object: [speed * t as f64, 0.0, 0.0, 0.0, 0.0, 0.0],
                })
                .collect(),
            behavior: None,
            symbols: None,
        }
    }

    #[test]
    fn knn_step_reference_predicts_the_neighbours_motion() {
        let train = vec![sliding(0.0, 0.001, 10), sliding(1.0, 0.005, 10)];
        let r = StepReference::new(&train, &identity_scaling(), 1).unwrap();
        // A query like the second trial: its next motion is 5 mm, not 1 mm.
        let q = sliding(1.0, 0.005, 4);
        let p = r.predict(&q.motor_command, &q.steps[..3]);
        assert!((p[0] - 0.015).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn nearest_actions_reference_replays_the_nearest_trajectory_from_the_query_start() {
        let train = vec![sliding(0.0, 0.001, 10), sliding(1.0, 0.005, 6)];
        let r = ActionReference::new(&train, &identity_scaling(), 1).unwrap();
        let finger: Vec<Pose> = (0..8)
            .map(|t| [1.0 + 0.01 * t as f64, 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let initial = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
        let p = r.predict(&[1.1, 0.0, 0.0, 0.0, 0.0, 0.0], &initial, &finger);
        assert_eq!(p.len(), 8);
        assert!((p[3][0] - (0.5 + 0.015)).abs() < 1e-12);
        // The neighbour stopped after 6 poses: its last pose is held.
        assert!((p[7][0] - (0.5 + 0.025)).abs() < 1e-12);
        // Two neighbours average their motions.
        let r2 = ActionReference::new(&train, &identity_scaling(), 2).unwrap();
        let p2 = r2.predict(&[1.1, 0.0, 0.0, 0.0, 0.0, 0.0], &initial, &finger);
        assert!((p2[2][0] - (0.5 + 0.006)).abs() < 1e-12);
    }

    #[test]
    fn the_behaviour_reference_is_the_nearest_trials_majority_and_a_tie_goes_to_the_nearest() {
        let labelled = |start: f64, b: Behavior| Trial {
            behavior: Some(b),
            ..sliding(start, 0.001, 5)
        };
        let train = vec![
            labelled(0.0, Behavior::Flipping),
            labelled(0.1, Behavior::Tilting),
            labelled(0.2, Behavior::Tilting),
            labelled(5.0, Behavior::Sliding),
        ];
        let q = |start: f64| {
            (
                [start + 0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
                [start, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
        };
        let r3 = ActionReference::new(&train, &identity_scaling(), 3).unwrap();
        // Nearest first: flipping; but two of the three tilt.
        let (m, a0) = q(0.0);
        assert_eq!(r3.behavior(&m, &a0), Behavior::Tilting);
        let r1 = ActionReference::new(&train, &identity_scaling(), 1).unwrap();
        assert_eq!(r1.behavior(&m, &a0), Behavior::Flipping);
        // One tilting and one flipping neighbour: the nearer one (tilting at 0.1) wins.
        let r2 = ActionReference::new(&train, &identity_scaling(), 2).unwrap();
        let (m, a0) = q(0.09);
        assert_eq!(r2.behavior(&m, &a0), Behavior::Tilting);
        let (m, a0) = q(4.9);
        assert_eq!(r1.behavior(&m, &a0), Behavior::Sliding);
    }
}
