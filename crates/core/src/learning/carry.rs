//! Residual carry: a one-step prediction adds ρ times the error the local map made on the last
//! observed step of the same push (not in the thesis; DESIGN §9).
//!
//! Friction, mass and contact stay the same along a push, and a region's maps, fitted on a
//! handful of trials, see them only through the motions: on a scene whose physics vary per
//! trial the map's error on a push is mostly the same from one step to the next. On a scene of
//! fixed physics the errors are correlated too, but they come in bursts (the step the finger
//! touches, the step the object tips), and carrying a burst into the next step makes one-step
//! predictions worse: there a least-squares ρ of r(t) on r(t−1) came out near 0.9 and cost 14%
//! of the one-step error. So ρ is chosen by what it does: every trial is predicted by its
//! region's maps before it is learnt (as the prequential error of [`super::progress`] is), and
//! for each candidate ρ ∈ [`CANDIDATES`] the learner sums, over trials, the error a carry of ρ
//! would have left relative to none,
//!
//! ```text
//! E_g(ρ) = Σ_t ‖r_g(t) − ρ d_g(t) r_g(t−1)‖,   S_g(ρ) = Σ_trials E_g(ρ) / E_g(0),
//! d_g(t) = min(1, ‖ô_g(t)‖ / ‖ô_g(t−1)‖)
//! ```
//!
//! with g the group (positions, angles) of the normalised outputs and d_g ([`damping`]) the share
//! of the last error a prediction carries: in proportion to the motion the maps predict, so that
//! the error of a fall's fast steps is not carried into the step the object lands. The sums
//! decay by [`DECAY`] per trial so that the errors of the first, poorer maps fade; ρ_g is the
//! candidate of least S_g. One ρ per scene, not
//! per region: a region's few trials choose noisily, and a child that inherited its parent's
//! sums would carry the large errors of the learner's youth. Long-term rollouts observe no
//! error and are unchanged.
use serde::{Deserialize, Serialize};

use crate::features::{FeatureScaling, OUTPUT_DIM, OUTPUT_POSITION_DIM};

/// The values of ρ the learner chooses from (one per scene and group).
pub const CANDIDATES: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// Weight of the older sums per trial learnt: about the last 1 / (1 − DECAY) = 33 trials count.
pub const DECAY: f64 = 0.97;

/// One step of a push as the carry sees it: the map's error r(t) = o(t) − ô(t) (normalised)
/// and the size of the motion ô(t) the map predicted ([`motion_size`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepError {
    pub residual: [f64; OUTPUT_DIM],
    pub size: [f64; 2],
}

/// Per group (positions, angles), the length of the raw motion of a normalised output:
/// metres moved and radians turned.
pub fn motion_size(scaling: &FeatureScaling, o: &[f64; OUTPUT_DIM]) -> [f64; 2] {
    let raw = scaling.output.invert(o);
    std::array::from_fn(|g| group(g).map(|k| raw[k] * raw[k]).sum::<f64>().sqrt())
}

/// The share of the last step's error that is carried into the next, per group:
/// min(1, ‖ô_g(t)‖ / ‖ô_g(t−1)‖), 1 when the map predicted no motion at t−1.
///
/// The error a trial's own physics leaves is a share of the motion (more friction, a shorter
/// slide), so it shrinks with the motion: when the maps see the object stop (a fall's last
/// step, the push's end), the error of the fall's fast steps is not carried into it. Carried
/// whole, it was most of the varied scene's orientation error on the steps at rest: 3.29° on
/// the step an object comes to rest, 0.52° without any carry (README, "Eighth round").
pub fn damping(prev: &[f64; 2], next: &[f64; 2]) -> [f64; 2] {
    std::array::from_fn(|g| {
        if prev[g] > 0.0 {
            (next[g] / prev[g]).min(1.0)
        } else {
            1.0
        }
    })
}

/// `carried` (ρ times the last step's error) as a prediction adds it: each group scaled by its
/// [`damping`] from the last step's predicted motion `prev` to this one's, `next`.
pub fn damped(carried: &[f64; OUTPUT_DIM], prev: &[f64; 2], next: &[f64; 2]) -> [f64; OUTPUT_DIM] {
    let d = damping(prev, next);
    std::array::from_fn(|k| d[usize::from(k >= OUTPUT_POSITION_DIM)] * carried[k])
}

/// The decayed sums behind the learner's ρ: per group (positions, angles), S_g of each candidate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CarryStats {
    pub errors: [[f64; CANDIDATES.len()]; 2],
    /// Per group, the moving mean of E_g(0) over trials (weight 1 − DECAY for the newest).
    pub typical: [f64; 2],
}

/// The output dimensions of group g.
fn group(g: usize) -> std::ops::Range<usize> {
    if g == 0 {
        0..OUTPUT_POSITION_DIM
    } else {
        OUTPUT_POSITION_DIM..OUTPUT_DIM
    }
}

impl CarryStats {
    /// Adds one trial's map errors on its steps 1..n (in step order), each carried with its
    /// [`damping`] as a prediction carries it.
    pub fn add_trial(&mut self, steps: &[StepError]) {
        for (g, sums) in self.errors.iter_mut().enumerate() {
            let e: [f64; CANDIDATES.len()] = std::array::from_fn(|c| {
                steps
                    .windows(2)
                    .map(|pair| {
                        let d = damping(&pair[0].size, &pair[1].size)[g];
                        group(g)
                            .map(|k| {
                                (pair[1].residual[k] - CANDIDATES[c] * d * pair[0].residual[k])
                                    .powi(2)
                            })
                            .sum::<f64>()
                            .sqrt()
                    })
                    .sum()
            });
            // A push the maps got entirely wrong (a slide taken for a flip) is corrected by any
            // carry, and its error can be 50 times a typical one: two such trials in 100 chose
            // ρ = 1 on the fixed scene, where it costs 20% on most pushes. So a trial counts in
            // units of the typical error, and one above it as one typical trial.
            if !(e[0] > 0.0 && e.iter().all(|v| v.is_finite())) {
                continue;
            }
            let typical = &mut self.typical[g];
            *typical = if *typical > 0.0 {
                DECAY * *typical + (1.0 - DECAY) * e[0]
            } else {
                e[0]
            };
            let unit = e[0].max(*typical);
            for (sum, ec) in sums.iter_mut().zip(e) {
                *sum = *sum * DECAY + ec / unit;
            }
        }
    }

    /// ρ per output dimension: its group's candidate of least error among those ≤ `max`
    /// (the first on a tie, so 0 before any error was seen).
    pub fn rho(&self, max: f64) -> [f64; OUTPUT_DIM] {
        let mut out = [0.0; OUTPUT_DIM];
        for (g, sums) in self.errors.iter().enumerate() {
            let mut best = (f64::INFINITY, 0.0);
            for (&e, rho) in sums.iter().zip(CANDIDATES) {
                if rho <= max && e < best.0 {
                    best = (e, rho);
                }
            }
            for k in group(g) {
                out[k] = best.1;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A push whose maps predict the same motion on every step.
    fn steady(residuals: impl IntoIterator<Item = [f64; OUTPUT_DIM]>) -> Vec<StepError> {
        residuals
            .into_iter()
            .map(|residual| StepError {
                residual,
                size: [1.0; 2],
            })
            .collect()
    }

    fn trial(r: impl Fn(usize) -> f64) -> Vec<StepError> {
        steady((0..10).map(|t| [r(t); OUTPUT_DIM]))
    }

    #[test]
    fn a_persistent_error_is_carried_and_a_burst_is_not() {
        let mut persistent = CarryStats::default();
        // Each trial's error is constant along it, a different constant per trial.
        for c in [0.3, -0.2, 0.5] {
            persistent.add_trial(&trial(|_| c));
        }
        assert_eq!(persistent.rho(1.0), [1.0; OUTPUT_DIM]);
        assert_eq!(persistent.rho(0.6), [0.5; OUTPUT_DIM]);
        assert_eq!(persistent.rho(0.0), [0.0; OUTPUT_DIM]);
        // One large error at the contact, small ones around it: carrying the burst costs
        // more than the small correlated errors gain.
        let mut bursts = CarryStats::default();
        bursts.add_trial(&trial(|t| if t == 4 { 1.0 } else { 0.01 }));
        assert_eq!(bursts.rho(1.0), [0.0; OUTPUT_DIM]);
        assert_eq!(CarryStats::default().rho(1.0), [0.0; OUTPUT_DIM]);
    }

    #[test]
    fn positions_and_angles_choose_apart() {
        let mut s = CarryStats::default();
        let r = steady((0..10).map(|t| {
            let alternating = if t % 2 == 0 { 0.1 } else { -0.1 };
            [0.2, 0.2, 0.2, alternating, alternating, alternating]
        }));
        s.add_trial(&r);
        assert_eq!(s.rho(1.0), [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn one_push_the_maps_got_entirely_wrong_does_not_outvote_the_rest() {
        let mut s = CarryStats::default();
        for k in 0..20 {
            // Small errors that alternate: any carry makes them worse.
            s.add_trial(&trial(|t| if t % 2 == 0 { 0.01 } else { -0.01 }));
            if k == 10 {
                // Fifty times larger and persistent: a carry of 1 would remove it.
                s.add_trial(&trial(|_| 0.5));
            }
        }
        assert_eq!(s.rho(1.0), [0.0; OUTPUT_DIM]);
    }

    #[test]
    fn old_trials_fade() {
        let mut s = CarryStats::default();
        s.add_trial(&trial(|_| 1.0));
        for _ in 0..30 {
            s.add_trial(&trial(|t| if t % 2 == 0 { 1.0 } else { -1.0 }));
        }
        assert_eq!(s.rho(1.0), [0.0; OUTPUT_DIM]);
    }

    #[test]
    fn an_error_is_carried_in_proportion_to_the_motion_the_maps_predict_next() {
        assert_eq!(damping(&[2.0, 0.5], &[1.0, 0.0]), [0.5, 0.0]);
        assert_eq!(damping(&[2.0, 0.0], &[4.0, 0.3]), [1.0, 1.0]);
        // A push whose error is 10% of its motion, on a motion that halves every step: the
        // damped carry of ρ = 1 removes it, where carried whole ρ = 1 would overshoot by half.
        let mut s = CarryStats::default();
        let steps: Vec<StepError> = (0..10)
            .map(|t| {
                let size = 0.5f64.powi(t);
                StepError {
                    residual: [0.1 * size; OUTPUT_DIM],
                    size: [size; 2],
                }
            })
            .collect();
        s.add_trial(&steps);
        assert_eq!(s.rho(1.0), [1.0; OUTPUT_DIM]);
        assert!(s.errors[0][4] < 1e-12, "{:?}", s.errors[0]);
    }
}
