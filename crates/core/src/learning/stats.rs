//! Error statistics of predictions (thesis §6.2.3, DESIGN §6): normalised RMSE over all
//! predicted steps and the six pose dimensions, position error in millimetres, orientation
//! error in degrees, misclassification rates, and the thesis's confidence intervals
//! (mean ± 1.96·s/√n over validation sets).
//!
//! The orientation error of a step is the angle of the rotation between the predicted and the
//! true orientation (geodesic on SO(3)), not a difference of Euler angles, which would jump at
//! ±π. Position error is the Euclidean distance of the positions. Both are averaged over steps.
use serde::{Deserialize, Serialize};

use crate::geometry::pose_distance;
use crate::trial::Pose;

/// Mean and the half-width of its 95% confidence interval under a normal approximation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    pub mean: f64,
    /// 1.96 · s / √n with s the sample standard deviation; 0 for fewer than two values.
    pub ci: f64,
    pub n: usize,
}

pub fn mean_ci(values: &[f64]) -> MeanCi {
    let n = values.len();
    if n == 0 {
        return MeanCi {
            mean: f64::NAN,
            ci: 0.0,
            n,
        };
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let ci = if n < 2 {
        0.0
    } else {
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        1.96 * var.sqrt() / (n as f64).sqrt()
    };
    MeanCi { mean, ci, n }
}

/// Accumulates the errors of pose predictions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    sum_sq_normalised: f64,
    steps: usize,
    sum_position_m: f64,
    sum_orientation_rad: f64,
}

impl PoseErrors {
    /// Adds one predicted step. `predicted_n` and `truth_n` are the poses in the normalised
    /// feature space (for NRMSE); `predicted` and `truth` the same poses in physical units.
    pub fn add(&mut self, predicted_n: &[f64], truth_n: &[f64], predicted: &Pose, truth: &Pose) {
        debug_assert_eq!(predicted_n.len(), truth_n.len());
        self.sum_sq_normalised += predicted_n
            .iter()
            .zip(truth_n)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>();
        self.steps += 1;
        let (dp, angle) = pose_distance(predicted, truth);
        self.sum_position_m += dp;
        self.sum_orientation_rad += angle;
    }

    pub fn merge(&mut self, other: &PoseErrors) {
        self.sum_sq_normalised += other.sum_sq_normalised;
        self.steps += other.steps;
        self.sum_position_m += other.sum_position_m;
        self.sum_orientation_rad += other.sum_orientation_rad;
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    /// RMSE over all predicted steps and the six dimensions, normalised space.
    pub fn nrmse(&self) -> f64 {
        if self.steps == 0 {
            return f64::NAN;
        }
        (self.sum_sq_normalised / (6 * self.steps) as f64).sqrt()
    }

    /// Mean position error, millimetres.
    pub fn position_mm(&self) -> f64 {
        1000.0 * self.sum_position_m / self.steps as f64
    }

    /// Mean orientation error, degrees.
    pub fn orientation_deg(&self) -> f64 {
        (self.sum_orientation_rad / self.steps as f64).to_degrees()
    }
}

/// Counts right and wrong classifications.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Misclassification {
    pub wrong: usize,
    pub total: usize,
}

impl Misclassification {
    pub fn add(&mut self, predicted: usize, truth: usize) {
        self.total += 1;
        if predicted != truth {
            self.wrong += 1;
        }
    }

    pub fn rate(&self) -> f64 {
        if self.total == 0 {
            f64::NAN
        } else {
            self.wrong as f64 / self.total as f64
        }
    }
}

/// How a predictor's long-term errors split against a reference's, trial by trial: the
/// trials on which one is more than [`Tail::FACTOR`] times the other's mean position error
/// (and more than [`Tail::FLOOR`] off), and the share of each one's summed error they hold.
/// A mean per step hides whether a gap is spread thin or sits in a few runaways.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tail {
    pub trials: usize,
    /// Trials where the predictor is the far worse one, and those whose behaviour it also got
    /// wrong.
    pub worse: usize,
    pub worse_wrong_behavior: usize,
    /// Trials where the reference is.
    pub better: usize,
    /// Summed mean position errors (m): the predictor's over all trials and over its worse
    /// ones; the reference's over all and over the trials where it is the far worse one.
    pub error: f64,
    pub worse_error: f64,
    pub reference_error: f64,
    pub better_reference_error: f64,
}

impl Tail {
    pub const FACTOR: f64 = 2.0;
    /// 1 mm: a trial both predict to within a millimetre is no tail of either.
    pub const FLOOR: f64 = 1e-3;

    /// Adds one trial's mean position errors (m), and whether the predictor got its
    /// behaviour right.
    pub fn add(&mut self, error: f64, reference: f64, behavior_right: bool) {
        self.trials += 1;
        self.error += error;
        self.reference_error += reference;
        if error > Self::FACTOR * reference && error > Self::FLOOR {
            self.worse += 1;
            self.worse_error += error;
            self.worse_wrong_behavior += usize::from(!behavior_right);
        } else if reference > Self::FACTOR * error && reference > Self::FLOOR {
            self.better += 1;
            self.better_reference_error += reference;
        }
    }

    pub fn merge(&mut self, other: &Tail) {
        self.trials += other.trials;
        self.worse += other.worse;
        self.worse_wrong_behavior += other.worse_wrong_behavior;
        self.better += other.better;
        self.error += other.error;
        self.worse_error += other.worse_error;
        self.reference_error += other.reference_error;
        self.better_reference_error += other.better_reference_error;
    }

    fn share(part: f64, whole: f64) -> f64 {
        if whole > 0.0 { part / whole } else { f64::NAN }
    }
    /// Share of the trials on which the predictor is far worse, and of its error they hold.
    pub fn worse_share(&self) -> f64 {
        Self::share(self.worse as f64, self.trials as f64)
    }
    pub fn worse_error_share(&self) -> f64 {
        Self::share(self.worse_error, self.error)
    }
    /// Share of those trials whose behaviour the predictor got wrong.
    pub fn worse_wrong_behavior_share(&self) -> f64 {
        Self::share(self.worse_wrong_behavior as f64, self.worse as f64)
    }
    /// The same for the reference.
    pub fn better_share(&self) -> f64 {
        Self::share(self.better as f64, self.trials as f64)
    }
    pub fn better_error_share(&self) -> f64 {
        Self::share(self.better_reference_error, self.reference_error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_interval_by_hand() {
        // values 1, 2, 3: mean 2, s = 1, ci = 1.96 / √3
        let m = mean_ci(&[1.0, 2.0, 3.0]);
        assert_eq!(m.mean, 2.0);
        assert!((m.ci - 1.96 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(mean_ci(&[5.0]).ci, 0.0);
        assert!(mean_ci(&[]).mean.is_nan());
    }

    #[test]
    fn pose_errors_by_hand() {
        let mut e = PoseErrors::default();
        let truth = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let pred = [0.003, 0.004, 0.0, 0.0, 0.0, 0.1];
        e.add(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 6], &pred, &truth);
        e.add(&[0.0; 6], &[0.0; 6], &truth, &truth);
        // Σ squared = 1 over 12 components.
        assert!((e.nrmse() - (1.0f64 / 12.0).sqrt()).abs() < 1e-12);
        // 5 mm then 0 mm.
        assert!((e.position_mm() - 2.5).abs() < 1e-9);
        // A 0.1 rad yaw, then none.
        assert!((e.orientation_deg() - 0.05f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn orientation_error_has_no_wrap_around_jump() {
        let a = [0.0, 0.0, 0.0, 0.0, 0.0, std::f64::consts::PI - 0.01];
        let b = [0.0, 0.0, 0.0, 0.0, 0.0, -std::f64::consts::PI + 0.01];
        assert!((pose_distance(&a, &b).1 - 0.02).abs() < 1e-9);
    }

    #[test]
    fn a_tail_counts_the_trials_far_off_either_way() {
        let mut t = Tail::default();
        t.add(0.010, 0.004, false); // far worse, wrong behaviour
        t.add(0.004, 0.005, true); // alike
        t.add(0.002, 0.009, true); // the reference far worse
        t.add(0.0009, 0.0001, true); // both within a millimetre
        assert_eq!(
            (t.trials, t.worse, t.worse_wrong_behavior, t.better),
            (4, 1, 1, 1)
        );
        assert!((t.worse_share() - 0.25).abs() < 1e-12);
        assert_eq!(t.worse_wrong_behavior_share(), 1.0);
        assert!((t.worse_error_share() - 0.010 / 0.0169).abs() < 1e-12);
        assert!((t.better_error_share() - 0.009 / 0.0181).abs() < 1e-12);
        assert!(Tail::default().worse_error_share().is_nan());
    }

    #[test]
    fn misclassification_rate() {
        let mut m = Misclassification::default();
        m.add(1, 1);
        m.add(2, 1);
        m.add(0, 0);
        m.add(0, 3);
        assert_eq!(m.rate(), 0.5);
    }
}
