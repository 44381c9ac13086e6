//! Where, within a region, the outcome of a push is least known (issue 11): the greedy choice
//! picks a region by its learning progress ([`super::progress`]) and then, instead of a
//! uniform candidate of that region, the candidate whose outcome its nearest learnt pushes
//! predict worst.
//!
//! For a candidate (start pose s, angle θ), its neighbours are the k learnt pushes from the
//! same start pose nearest in angle, sorted by angle: θ_1 ≤ … ≤ θ_k with outcomes o_i (the
//! object's displacement over the push, mm and degrees). The score is a first-order estimate
//! of the error of predicting the candidate from its nearest learnt push:
//!
//!   roughness = Σ ‖o_(i+1) − o_i‖ / max(θ_k − θ_1, δ)        (outcome change per degree)
//!   score     = roughness · (min_i |θ − θ_i| + δ)
//!
//! with δ = 1°. Where the outcome changes fast with the angle (the boundaries between
//! sliding, flipping and tilting) or scatters between close pushes (outcomes that are
//! uncertain under the varied physics), the roughness is large; far from every learnt push
//! the distance is. A start pose with fewer than two learnt pushes scores +∞: nothing is
//! known there. This is the local-variation idea of active learning for regression (sample
//! where the fitted function changes most and data are sparse), not a thesis equation.
use crate::trial::{Action, Trial};

/// The angle scale δ (degrees): the resolution below which distances and spans do not count.
const DELTA_DEG: f64 = 1.0;

/// The learnt pushes per start pose, as (angle, outcome), sorted by angle.
#[derive(Clone, Debug, Default)]
pub struct OutcomeMemory {
    per_start: Vec<Vec<(f64, [f64; 6])>>,
}

/// The object's displacement over a trial: position change in mm, orientation change in
/// degrees (wrapped to ±180°), so that a millimetre and a degree weigh alike.
pub fn outcome(trial: &Trial) -> Option<[f64; 6]> {
    let first = trial.steps.first()?.object;
    let last = trial.steps.last()?.object;
    let mut o = [0.0; 6];
    for k in 0..3 {
        o[k] = (last[k] - first[k]) * 1000.0;
    }
    for k in 3..6 {
        let d = last[k] - first[k];
        o[k] = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        o[k] = o[k].to_degrees();
    }
    o.iter().all(|v| v.is_finite()).then_some(o)
}

impl OutcomeMemory {
    pub fn new() -> OutcomeMemory {
        OutcomeMemory::default()
    }

    /// Remembers a learnt push (ignored without an action or with a non-finite outcome).
    pub fn add(&mut self, action: &Action, trial: &Trial) {
        let Some(o) = outcome(trial) else { return };
        if !action.angle_deg.is_finite() {
            return;
        }
        if self.per_start.len() <= action.start_pose {
            self.per_start.resize(action.start_pose + 1, Vec::new());
        }
        let list = &mut self.per_start[action.start_pose];
        let at = list.partition_point(|(a, _)| *a < action.angle_deg);
        list.insert(at, (action.angle_deg, o));
    }

    /// Pushes remembered.
    pub fn len(&self) -> usize {
        self.per_start.iter().map(Vec::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The candidate's score with `k` neighbours (see the module doc); larger is less known.
    pub fn score(&self, action: &Action, k: usize) -> f64 {
        let list = match self.per_start.get(action.start_pose) {
            Some(l) if l.len() >= 2 => l,
            _ => return f64::INFINITY,
        };
        let k = k.clamp(2, list.len());
        // The k nearest in angle form a contiguous run of the sorted list around θ.
        let theta = action.angle_deg;
        let mut hi = list.partition_point(|(a, _)| *a < theta);
        let mut lo = hi;
        while hi - lo < k {
            let take_left =
                lo > 0 && (hi == list.len() || (theta - list[lo - 1].0) <= (list[hi].0 - theta));
            if take_left {
                lo -= 1;
            } else {
                hi += 1;
            }
        }
        let run = &list[lo..hi];
        let nearest = run
            .iter()
            .map(|(a, _)| (a - theta).abs())
            .fold(f64::INFINITY, f64::min);
        let change: f64 = run
            .windows(2)
            .map(|w| {
                w[0].1
                    .iter()
                    .zip(&w[1].1)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum();
        let span = (run[run.len() - 1].0 - run[0].0).max(DELTA_DEG);
        change / span * (nearest + DELTA_DEG)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::Step;

    fn trial(dx_mm: f64) -> Trial {
        let step = |x: f64| Step {
            finger: [0.0; 6],
            object: [x, 0.0, 0.0, 0.0, 0.0, 0.0],
        };
        Trial {
            motor_command: [0.0; 6],
            action: None,
            steps: vec![step(0.0), step(dx_mm / 1000.0)],
            behavior: None,
            symbols: None,
        }
    }

    fn push(start_pose: usize, angle_deg: f64) -> Action {
        Action {
            start_pose,
            angle_deg,
        }
    }

    #[test]
    fn unknown_start_poses_come_first() {
        let mut m = OutcomeMemory::new();
        assert_eq!(m.score(&push(0, 90.0), 5), f64::INFINITY);
        m.add(&push(0, 70.0), &trial(1.0));
        assert_eq!(
            m.score(&push(0, 90.0), 5),
            f64::INFINITY,
            "one push is not enough"
        );
        m.add(&push(0, 110.0), &trial(1.0));
        assert_eq!(m.len(), 2);
        // A flat outcome: nothing changes with the angle, nothing to learn there.
        assert_eq!(m.score(&push(0, 90.0), 5), 0.0);
        assert_eq!(m.score(&push(3, 90.0), 5), f64::INFINITY);
    }

    #[test]
    fn a_jump_in_the_outcome_draws_the_choice_to_it() {
        let mut m = OutcomeMemory::new();
        // Start pose 0: the object slides 5 mm below 90° and 25 mm above (a boundary at 90°),
        // pushes every 4°.
        for k in 0..16 {
            let a = 60.0 + 4.0 * k as f64;
            m.add(&push(0, a), &trial(if a < 90.0 { 5.0 } else { 25.0 }));
        }
        let near = m.score(&push(0, 90.0), 4);
        let far = m.score(&push(0, 66.0), 4);
        assert!(near > 2.0 * far, "boundary {near} against flat {far}");
        assert!(far < 1e-9, "{far}");
        // With the same roughness, the candidate farther from every push scores higher.
        let mut m = OutcomeMemory::new();
        for (a, x) in [(60.0, 0.0), (70.0, 10.0), (100.0, 40.0), (120.0, 60.0)] {
            m.add(&push(1, a), &trial(x));
        }
        assert!(m.score(&push(1, 85.0), 2) > m.score(&push(1, 72.0), 2));
    }

    #[test]
    fn orientation_changes_wrap() {
        let mut t = trial(0.0);
        t.steps[0].object[5] = 3.1;
        t.steps[1].object[5] = -3.1;
        let o = outcome(&t).unwrap();
        assert!(
            (o[5] - (2.0 * std::f64::consts::PI - 6.2).to_degrees()).abs() < 1e-9,
            "{o:?}"
        );
    }
}
