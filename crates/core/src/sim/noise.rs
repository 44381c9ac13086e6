//! Tracker noise: a stand-in for the thesis's real scenario, where object poses came from a
//! particle-filter tracker (thesis ch. 3) rather than from the simulator.
//!
//! Only the object poses b(t) are perturbed: the finger pose comes from the arm's own joint
//! encoders, which are far more accurate than a camera tracker. Each pose gets Gaussian noise
//! on its position and a random rotation with Gaussian axis-angle components (composed with
//! the true rotation, so the result is a valid, canonical pose even near ±π or gimbal lock,
//! which adding noise to Euler angles would not guarantee). With probability `outlier_prob` a
//! pose is an outlier instead: a much larger uniform error, like a tracker briefly locking on
//! the wrong edge. The behaviour labels and motion symbols are left as the simulator computed
//! them from the true motion: they are ground truth, as a human annotator would give.
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::geometry::{isometry_to_pose, pose_to_isometry};
use crate::trial::Trial;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerNoise {
    /// Standard deviation of each position coordinate (m).
    pub position_std: f64,
    /// Standard deviation of each axis-angle component of the rotation error (rad).
    pub angle_std: f64,
    /// Probability that one pose is an outlier.
    pub outlier_prob: f64,
    /// Outliers: position error uniform in ±this per coordinate (m)…
    pub outlier_position: f64,
    /// …and rotation error uniform in ±this per axis-angle component (rad).
    pub outlier_angle: f64,
}

impl Default for TrackerNoise {
    /// 1 mm and 0.6° of jitter, 1% outliers of up to 2 cm and 11°: a good camera tracker.
    fn default() -> Self {
        TrackerNoise {
            position_std: 0.001,
            angle_std: 0.01,
            outlier_prob: 0.01,
            outlier_position: 0.02,
            outlier_angle: 0.2,
        }
    }
}

impl TrackerNoise {
    /// Perturbs every object pose of `trial` in place.
    pub fn apply(&self, trial: &mut Trial, rng: &mut impl Rng) {
        for step in &mut trial.steps {
            let (dp, dr) = if rng.random::<f64>() < self.outlier_prob {
                let u = |rng: &mut dyn rand::RngCore, a: f64| a * (2.0 * rng.random::<f64>() - 1.0);
                (
                    Vector3::new(
                        u(rng, self.outlier_position),
                        u(rng, self.outlier_position),
                        u(rng, self.outlier_position),
                    ),
                    Vector3::new(
                        u(rng, self.outlier_angle),
                        u(rng, self.outlier_angle),
                        u(rng, self.outlier_angle),
                    ),
                )
            } else {
                let mut g = || -> f64 { StandardNormal.sample(rng) };
                (
                    Vector3::new(g(), g(), g()) * self.position_std,
                    Vector3::new(g(), g(), g()) * self.angle_std,
                )
            };
            let mut iso = pose_to_isometry(&step.object);
            iso.translation.vector += dp;
            iso.rotation = UnitQuaternion::from_scaled_axis(dr) * iso.rotation;
            step.object = isometry_to_pose(&iso);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose_distance;
    use crate::trial::Step;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn still_trial(n: usize) -> Trial {
        Trial {
            motor_command: [0.0; 6],
            action: None,
            steps: vec![
                Step {
                    finger: [0.1, 0.0, 0.02, 0.0, 0.0, 0.0],
                    object: [0.0, 0.0, 0.0, 0.0, 0.0, 3.1],
                };
                n
            ],
            behavior: None,
            symbols: None,
        }
    }

    #[test]
    fn noise_has_the_configured_size_and_outliers() {
        let noise = TrackerNoise {
            outlier_prob: 0.05,
            ..TrackerNoise::default()
        };
        let clean = still_trial(4000);
        let mut t = clean.clone();
        noise.apply(&mut t, &mut ChaCha8Rng::seed_from_u64(3));
        let mut sq = 0.0;
        let mut inliers = 0;
        let mut outliers = 0;
        for (a, b) in clean.steps.iter().zip(&t.steps) {
            assert_eq!(a.finger, b.finger);
            assert!(b.object.iter().all(|v| v.is_finite()));
            let (dp, _) = pose_distance(&a.object, &b.object);
            if dp > 0.006 {
                outliers += 1;
            } else {
                inliers += 1;
                sq += (b.object[0] - a.object[0]).powi(2);
            }
        }
        let std = (sq / inliers as f64).sqrt();
        assert!((std - 0.001).abs() < 0.0001, "std {std}");
        // ~5% of 4000, minus the outliers that happen to be small.
        assert!((120..=220).contains(&outliers), "{outliers}");
        // Same seed, same noise.
        let mut again = clean.clone();
        noise.apply(&mut again, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(again, t);
    }
}
