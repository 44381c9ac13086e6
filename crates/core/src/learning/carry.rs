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
//! E_g(ρ) = Σ_t ‖r_g(t) − ρ r_g(t−1)‖,   S_g(ρ) = Σ_trials E_g(ρ) / E_g(0),
//! ```
//!
//! (g = positions, angles; normalised outputs), decayed by [`DECAY`] per trial so that the
//! errors of the first, poorer maps fade; ρ_g is the candidate of least S_g. One ρ per scene, not
//! per region: a region's few trials choose noisily, and a child that inherited its parent's
//! sums would carry the large errors of the learner's youth. Long-term rollouts observe no
//! error and are unchanged.
use serde::{Deserialize, Serialize};

use crate::features::{OUTPUT_DIM, OUTPUT_POSITION_DIM};

/// The values of ρ the learner chooses from (one per scene and group).
pub const CANDIDATES: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// Weight of the older sums per trial learnt: about the last 1 / (1 − DECAY) = 33 trials count.
pub const DECAY: f64 = 0.97;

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
    /// Adds one trial's map errors r(1..n) (normalised, in step order).
    pub fn add_trial(&mut self, residuals: &[[f64; OUTPUT_DIM]]) {
        for (g, sums) in self.errors.iter_mut().enumerate() {
            let e: [f64; CANDIDATES.len()] = std::array::from_fn(|c| {
                residuals
                    .windows(2)
                    .map(|pair| {
                        group(g)
                            .map(|k| (pair[1][k] - CANDIDATES[c] * pair[0][k]).powi(2))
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

    fn trial(r: impl Fn(usize) -> f64) -> Vec<[f64; OUTPUT_DIM]> {
        (0..10).map(|t| [r(t); OUTPUT_DIM]).collect()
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
        let r: Vec<[f64; OUTPUT_DIM]> = (0..10)
            .map(|t| {
                let alternating = if t % 2 == 0 { 0.1 } else { -0.1 };
                [0.2, 0.2, 0.2, alternating, alternating, alternating]
            })
            .collect();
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
}
