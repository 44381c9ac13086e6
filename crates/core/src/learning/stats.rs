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
    fn misclassification_rate() {
        let mut m = Misclassification::default();
        m.add(1, 1);
        m.add(2, 1);
        m.add(0, 0);
        m.add(0, 3);
        assert_eq!(m.rate(), 0.5);
    }
}
