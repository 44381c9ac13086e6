//! Learning progress as the intrinsic reward of a region (issue 11): the decrease of the
//! region's prequential prediction error over a sliding window, as in Intelligent Adaptive
//! Curiosity (Oudeyer, Kaplan & Hafner 2007) and R-IAC (Baranes & Oudeyer 2009), plus an
//! exploration term so that no region starves.
//!
//! The thesis (§4.1.2, Def. 15) rewards a region with the normErrorL of its input quantizer,
//! an absolute error: a region whose pushes are intrinsically hard to quantize stays the most
//! rewarding forever, whether or not anything is being learnt there, and an easy region already
//! learnt looks as attractive as an uncertain one. Progress rewards what is being learnt now.
//!
//! For a region whose last 2w prequential errors (each trial's error predicted *before* the
//! trial is learnt) are e_1 … e_2w, oldest first:
//!
//!   LP = mean(e_1 … e_w) − mean(e_(w+1) … e_2w)            (the decrease, IAC's Eq. for LP)
//!   reward = max(LP, 0) / ē + c · sqrt(ln(N) · N·v·(1 + κ·G) / n)
//!
//! with ē the mean of the window (so that the progress is relative: regions with large and
//! small errors compare), N the learner's trials, n the region's, v its share of the action
//! space (the share of the policy's uniform candidates that fall in it) and G the Gini impurity
//! 1 − Σ_b p_b² of the behaviours (slide, flip, tilt) of its last 2w trials. With fewer than 2w
//! errors the window halves are whatever is there (at least one error each); a region with
//! fewer than 2 errors has no reward yet and ranks first ([`super::policy`]). The exploration
//! term is UCB1's with the visits counted against the N·v that random pushes would have put in
//! the region: UCB1 on n alone (the previous default) let the greedy choice dig into one corner of
//! the action space, splitting it again and again while the rest stayed coarse, and active
//! learning lost to random pushes on the deterministic scene at every size (README, issue 11).
//! c = 1 by default (0.1 and 0.3 were measured); without a share (the reward history) the
//! term is c · sqrt(ln(N) / n).
//!
//! The factor 1 + κ·G asks for more pushes where the outcome is uncertain (issue 11): a region
//! whose pushes slide or flip, as the physics of the trial decide, needs more of them to learn
//! both outcomes and how often each comes, while a region whose pushes all slide needs the
//! density of random pushes. The exploration term then counts the visits against N·v·(1 + κ·G)
//! instead of N·v. Splits cut the uncertain regions down to the boundaries between behaviours;
//! a leaf that holds more than φ trials is one that could not split (at `min_region_share`, or
//! no cut passes Γ): its boundary is as fine as the tree will make it, and further pushes only
//! refine how often each outcome comes, whose standard error falls as 1/√n. There the demand
//! fades as φ/n ([`outcome_demand`]), so the pushes spread out again once the boundaries are
//! cut down, instead of staying on outcomes that are uncertain by nature, the "noisy TV" that
//! a reward on uncertainty alone never leaves (session 19 measured that within 500 trials).
use serde::{Deserialize, Serialize};

use super::evaluate::add;
use super::learner::Learner;
use super::stats::PoseErrors;
use crate::trial::{Behavior, Trial};

/// Which intrinsic reward the greedy choice maximises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// Relative decrease of the prequential error, with an exploration term (this module).
    #[default]
    LearningProgress,
    /// normErrorL of the region's input quantizer (thesis Def. 15), for the thesis comparison.
    NormErrorL,
}

/// Parameters of the learning-progress reward.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProgressParams {
    /// Errors per window half (w).
    pub window: usize,
    /// Weight of the exploration term (c).
    pub exploration: f64,
    /// How many more pushes an uncertain region asks for (κ: a region whose behaviours are
    /// half slides and half flips, G = 1/2, is pushed 1 + κ/2 times as densely); 0 turns it off.
    pub uncertainty: f64,
}

impl Default for ProgressParams {
    fn default() -> Self {
        ProgressParams {
            window: 10,
            exploration: 1.0,
            uncertainty: UNCERTAINTY,
        }
    }
}

/// κ of [`ProgressParams::uncertainty`].
const UNCERTAINTY: f64 = 3.0;

/// The Gini impurity 1 − Σ_b p_b² of a region's behaviours: 0 when they are all alike (or there
/// are none), 1/2 for half slides and half flips, 2/3 at most.
pub fn impurity(behaviors: &[Behavior]) -> f64 {
    if behaviors.is_empty() {
        return 0.0;
    }
    let n = behaviors.len() as f64;
    let share = |b: Behavior| behaviors.iter().filter(|&&x| x == b).count() as f64 / n;
    1.0 - [Behavior::Sliding, Behavior::Flipping, Behavior::Tilting]
        .into_iter()
        .map(|b| share(b).powi(2))
        .sum::<f64>()
}

/// How much denser than random pushes a region asks to be pushed for the uncertainty of its
/// outcomes (G of the module docs): the Gini impurity of its last `behaviors`, faded as φ/n
/// once the region holds `region_trials` = n > `phi` trials, that is once it could not split.
pub fn outcome_demand(behaviors: &[Behavior], region_trials: usize, phi: usize) -> f64 {
    impurity(behaviors) * (phi as f64 / region_trials.max(1) as f64).min(1.0)
}

/// The relative decrease of the error over the last `2·window` values of `errors` (oldest
/// first), clamped at 0; `None` with fewer than two errors.
pub fn progress(errors: &[f64], window: usize) -> Option<f64> {
    let window = window.max(1);
    let recent = &errors[errors.len().saturating_sub(2 * window)..];
    if recent.len() < 2 {
        return None;
    }
    let (older, newer) = recent.split_at(recent.len() / 2);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let all = mean(recent);
    if !(all.is_finite() && all > 0.0) {
        // All errors zero: nothing left to learn here.
        return Some(0.0);
    }
    Some(((mean(older) - mean(newer)) / all).max(0.0))
}

/// The reward of a region with these prequential errors, `region_trials` of the learner's
/// `total_trials`.
pub fn reward(
    errors: &[f64],
    region_trials: usize,
    total_trials: usize,
    params: &ProgressParams,
) -> Option<f64> {
    reward_in_share(errors, 0.0, region_trials, total_trials, None, params)
}

/// [`reward`] for a region holding `share` of the action space (the share of the policy's
/// uniform candidates that fall in it) whose outcomes ask for `demand` = G
/// ([`outcome_demand`]): the exploration term counts the region's trials against the
/// N·share·(1 + κ·G) that random pushes, made denser where the outcome is uncertain, would have
/// put there, c·sqrt(ln N · N·share·(1 + κ·G) / n), so a region visited less densely than that
/// comes back into play whatever its size. Without a share it is UCB1's c·sqrt(ln N / n).
pub fn reward_in_share(
    errors: &[f64],
    demand: f64,
    region_trials: usize,
    total_trials: usize,
    share: Option<f64>,
    params: &ProgressParams,
) -> Option<f64> {
    let lp = progress(errors, params.window)?;
    let n = region_trials.max(1) as f64;
    let total = (total_trials.max(1) as f64).max(n);
    let visits = match share {
        Some(v) if v > 0.0 => n / (total * v * (1.0 + params.uncertainty * demand)),
        _ => n,
    };
    Some(lp + params.exploration * (total.ln() / visits).sqrt())
}

/// The one-step NRMSE (normalised state space, all 6 dimensions) of `trial` under the learner's
/// current model of the region it falls in, as [`crate::learning::evaluate`] scores it; `None`
/// when that region cannot predict yet (no scaling, no machines, machines being rebuilt).
pub fn prequential_error(learner: &Learner, trial: &Trial) -> Option<f64> {
    let scaling = learner.scaling()?;
    let steps = &trial.steps;
    let mut errors = PoseErrors::default();
    for t in 1..steps.len().saturating_sub(1) {
        let f = learner
            .predict_step(&trial.motor_command, &steps[..=t])
            .ok()?;
        add(&mut errors, scaling, &f.object, &steps[t + 1].object);
    }
    let e = errors.nrmse();
    (errors.steps() > 0 && e.is_finite()).then_some(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_falling_error_is_progress_and_a_flat_one_is_not() {
        let falling: Vec<f64> = (0..20).map(|k| 1.0 - 0.04 * k as f64).collect();
        let lp = progress(&falling, 10).unwrap();
        // Halves' means 0.82 and 0.42, window mean 0.62: (0.82 − 0.42) / 0.62.
        assert!((lp - 0.4 / 0.62).abs() < 1e-12, "{lp}");
        assert_eq!(progress(&[0.5; 20], 10), Some(0.0));
        // A rising error is no progress (IAC rewards the decrease only).
        let rising: Vec<f64> = falling.iter().rev().copied().collect();
        assert_eq!(progress(&rising, 10), Some(0.0));
        // Only the last 2w errors count: an old fall is forgotten.
        let mut old_fall = falling.clone();
        old_fall.extend([0.2; 20]);
        assert_eq!(progress(&old_fall, 10), Some(0.0));
    }

    #[test]
    fn progress_is_relative_to_the_error_level() {
        let big: Vec<f64> = (0..20).map(|k| 10.0 - 0.4 * k as f64).collect();
        let small: Vec<f64> = big.iter().map(|e| e / 100.0).collect();
        let (a, b) = (progress(&big, 10).unwrap(), progress(&small, 10).unwrap());
        assert!((a - b).abs() < 1e-12);
    }

    #[test]
    fn short_histories_and_exploration() {
        assert_eq!(progress(&[], 10), None);
        assert_eq!(progress(&[1.0], 10), None);
        assert_eq!(progress(&[1.0, 0.5], 10), Some(0.5 / 0.75));
        let p = ProgressParams::default();
        // Same progress: the region visited less gets the larger reward.
        let e = [1.0, 1.0, 1.0, 1.0];
        let rare = reward(&e, 5, 1000, &p).unwrap();
        let common = reward(&e, 500, 1000, &p).unwrap();
        assert!(rare > common, "{rare} {common}");
        assert!((rare - p.exploration * (1000f64.ln() / 5.0).sqrt()).abs() < 1e-12);
        assert_eq!(reward(&[1.0], 5, 10, &p), None);
    }

    #[test]
    fn exploration_counts_visits_against_the_region_share() {
        let p = ProgressParams::default();
        let e = [1.0, 1.0, 1.0, 1.0];
        // At the density random pushes give (n = N·share) the term is c·sqrt(ln N).
        let at_random = reward_in_share(&e, 0.0, 100, 1000, Some(0.1), &p).unwrap();
        assert!(
            (at_random - p.exploration * 1000f64.ln().sqrt()).abs() < 1e-12,
            "{at_random}"
        );
        // The same visits in a region twice as large: visited half as densely, more reward.
        let larger = reward_in_share(&e, 0.0, 100, 1000, Some(0.2), &p).unwrap();
        assert!((larger / at_random - 2f64.sqrt()).abs() < 1e-12);
        // No share (or an empty one): UCB1 on the visits alone, as `reward`.
        assert_eq!(
            reward_in_share(&e, 0.0, 100, 1000, None, &p),
            reward(&e, 100, 1000, &p)
        );
        assert_eq!(
            reward_in_share(&e, 0.0, 100, 1000, Some(0.0), &p),
            reward(&e, 100, 1000, &p)
        );
    }

    #[test]
    fn a_region_of_uncertain_outcomes_asks_for_denser_pushes() {
        use Behavior::{Flipping, Sliding, Tilting};
        assert_eq!(impurity(&[]), 0.0);
        assert_eq!(impurity(&[Sliding; 7]), 0.0);
        assert!((impurity(&[Sliding, Flipping, Sliding, Flipping]) - 0.5).abs() < 1e-12);
        assert!((impurity(&[Sliding, Flipping, Tilting]) - 2.0 / 3.0).abs() < 1e-12);
        let p = ProgressParams::default();
        let e = [1.0, 1.0, 1.0, 1.0];
        let sure = reward_in_share(&e, impurity(&[Sliding; 4]), 100, 1000, Some(0.1), &p).unwrap();
        let mixed = [Sliding, Flipping, Sliding, Flipping];
        let unsure = reward_in_share(&e, impurity(&mixed), 100, 1000, Some(0.1), &p).unwrap();
        // The same visits count as 1 + κ/2 times fewer against the density asked for.
        assert!(
            (unsure / sure - (1.0 + p.uncertainty / 2.0).sqrt()).abs() < 1e-12,
            "{sure} {unsure}"
        );
        // So the uncertain region is pushed until it holds 1 + κ/2 times the trials.
        let n = (100.0 * (1.0 + p.uncertainty / 2.0)) as usize;
        let caught_up = reward_in_share(&e, impurity(&mixed), n, 1000, Some(0.1), &p).unwrap();
        assert!((caught_up - sure).abs() < 1e-9, "{caught_up} {sure}");
        let off = ProgressParams {
            uncertainty: 0.0,
            ..p
        };
        assert_eq!(
            reward_in_share(&e, impurity(&mixed), 100, 1000, Some(0.1), &off),
            reward_in_share(&e, 0.0, 100, 1000, Some(0.1), &off)
        );
    }

    #[test]
    fn a_leaf_that_could_not_split_asks_for_less_as_its_trials_grow() {
        use Behavior::{Flipping, Sliding};
        let mixed = [Sliding, Flipping, Sliding, Flipping];
        // Up to φ trials the leaf may still split: the whole impurity.
        assert_eq!(outcome_demand(&mixed, 4, 10), 0.5);
        assert_eq!(outcome_demand(&mixed, 10, 10), 0.5);
        // Past φ it could not: the demand fades as φ/n, to half at 2φ.
        assert!((outcome_demand(&mixed, 20, 10) - 0.25).abs() < 1e-12);
        assert!(outcome_demand(&mixed, 40, 10) < outcome_demand(&mixed, 20, 10));
        assert_eq!(outcome_demand(&[Sliding; 4], 40, 10), 0.0);
        // So at twice the trials the settled leaf's term falls below the splittable one's
        // would at the same share and visits.
        let p = ProgressParams::default();
        let e = [1.0, 1.0, 1.0, 1.0];
        let settled = outcome_demand(&mixed, 20, 10);
        let a = reward_in_share(&e, settled, 20, 1000, Some(0.01), &p).unwrap();
        let b = reward_in_share(&e, impurity(&mixed), 20, 1000, Some(0.01), &p).unwrap();
        assert!(a < b, "{a} {b}");
    }
}
