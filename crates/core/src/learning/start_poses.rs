//! Where the object stands when a push begins, learnt from the trials' first poses: the prior of
//! the causal filter's first estimate in a noisy scene (issue 12).
//!
//! A Kalman filter starts from an estimate x̂(0) and its variance P(0). Without one, the causal
//! filter ([`crate::features::filter`]) started from the first tracked pose, a full tracker
//! deviation off, and a rollout (Eq. 38) from a tracked start carried that offset through every
//! step of the push. Every push starts where somebody put the object: in the thesis's scene
//! (§6.2.1) at the same spot every time, on a real table within a few millimetres of it. The
//! trials' first poses say where, and how far apart: their spread is the placement's spread
//! plus the tracker's, so the placement's own variance is what is left when the tracker's is
//! taken out. Combined by precision (the product of two Gaussians), a scene that places the
//! object exactly takes it from the prior, one that scatters it takes it from the tracker.
//!
//! The last [`KEPT`] first poses are kept (a service runs for weeks); their median and
//! median absolute deviation find the tracker's outliers, and the mean and variance of the
//! other poses make the prior. Its variance is never taken below what [`KEPT`] samples can
//! tell apart from zero (a variance estimated from n poses is off by √(2/n) of itself), plus
//! the variance of the mean, so that a prior is never trusted beyond its own evidence. When
//! the spot moves (the robot's table rearranged), the median of the last [`RECENT`] first poses
//! leaves the prior's mean by more than [`DRIFT`] of its deviations, and the older poses are
//! dropped: a prior of where the object used to stand would pull every start back there.
use serde::{Deserialize, Serialize};

use crate::features::filter::NoiseLevel;
use crate::geometry::{pose_difference, pose_shifted};
use crate::trial::Pose;

/// First poses kept, the newest replacing the oldest.
pub const KEPT: usize = 256;

/// First poses needed before there is a prior.
pub const MIN_POSES: usize = 20;

/// A first pose farther from the median than this many robust deviations (in some coordinate)
/// is a tracker outlier and stays out of the mean and variance.
const OUTLIER: f64 = 4.0;

/// The newest first poses whose median tells whether the spot moved.
pub const RECENT: usize = 16;

/// Deviations of that median from the prior's mean that mean a move: by chance about once in
/// 16,000 trials and coordinates.
const DRIFT: f64 = 4.0;

/// The trials' first poses, oldest first, and the statistics drawn from them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StartPoses {
    recent: Vec<Pose>,
    prior: Option<Spread>,
}

/// Mean and variance per coordinate of the inlying first poses (tracker noise included).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Spread {
    mean: Pose,
    var: [f64; 6],
    n: usize,
}

impl StartPoses {
    /// Adds a trial's first object pose.
    pub fn add(&mut self, first: &Pose) {
        if !first.iter().all(|v| v.is_finite()) {
            return;
        }
        if self.recent.len() == KEPT {
            self.recent.remove(0);
        }
        self.recent.push(*first);
        if self.moved() {
            self.recent.drain(..self.recent.len() - RECENT);
        }
        self.prior = spread(&self.recent);
    }

    /// Whether the median of the last [`RECENT`] first poses left the prior (built before them
    /// mostly) by more than [`DRIFT`] deviations in some coordinate. The median's variance is
    /// π/2 times the mean's, and the prior's mean has its own.
    fn moved(&self) -> bool {
        let (Some(s), n) = (self.prior.as_ref(), self.recent.len()) else {
            return false;
        };
        if n < 2 * RECENT {
            return false;
        }
        let last: Vec<[f64; 6]> = self.recent[n - RECENT..]
            .iter()
            .map(|p| pose_difference(&s.mean, p))
            .collect();
        let mut column = Vec::with_capacity(RECENT);
        (0..6).any(|k| {
            column.clear();
            column.extend(last.iter().map(|d| d[k]));
            let median = *column.select_nth_unstable_by(RECENT / 2, f64::total_cmp).1;
            let var =
                std::f64::consts::FRAC_PI_2 * s.var[k] / RECENT as f64 + s.var[k] / s.n as f64;
            median.abs() > DRIFT * var.sqrt()
        })
    }

    /// The estimate of a start pose from `observed`, the mean of `m` tracked poses of it, and the
    /// prior; `None` without a prior or when `observed` lies beyond `gate` deviations of their
    /// difference from the prior's mean in some coordinate (the object was put somewhere else).
    pub fn estimate(
        &self,
        observed: &Pose,
        m: usize,
        noise: &NoiseLevel,
        gate: f64,
    ) -> Option<Pose> {
        let s = self.prior.as_ref()?;
        let floor = (2.0 / s.n as f64).sqrt();
        let d = pose_difference(&s.mean, observed);
        let mut share = [0.0; 6];
        for (k, w) in share.iter_mut().enumerate() {
            let r = if k < 3 { noise.position } else { noise.angle }
                .max(1e-9)
                .powi(2);
            let r_mean = r / m.max(1) as f64;
            let placement = (s.var[k] - r).max(floor * s.var[k]) + s.var[k] / s.n as f64;
            if d[k].abs() > gate * (placement + r_mean).sqrt() {
                return None;
            }
            *w = placement / (placement + r_mean);
        }
        // x̂ = μ + P/(P + R/m)·(ō − μ)
        Some(pose_shifted(&s.mean, &d, |k| share[k]))
    }
}

fn spread(poses: &[Pose]) -> Option<Spread> {
    if poses.len() < MIN_POSES {
        return None;
    }
    // Angles are taken relative to the first pose's, so that a yaw near ±π does not split.
    let origin = poses[0];
    let rel: Vec<[f64; 6]> = poses.iter().map(|p| pose_difference(&origin, p)).collect();
    let mut median = [0.0; 6];
    let mut deviation = [0.0; 6];
    let mut column = Vec::with_capacity(rel.len());
    for k in 0..6 {
        column.clear();
        column.extend(rel.iter().map(|r| r[k]));
        let mid = column.len() / 2;
        median[k] = *column.select_nth_unstable_by(mid, f64::total_cmp).1;
        column.iter_mut().for_each(|v| *v = (*v - median[k]).abs());
        deviation[k] = 1.4826 * *column.select_nth_unstable_by(mid, f64::total_cmp).1;
    }
    let inliers: Vec<&[f64; 6]> = rel
        .iter()
        .filter(|r| (0..6).all(|k| (r[k] - median[k]).abs() <= OUTLIER * deviation[k]))
        .collect();
    let n = inliers.len();
    if n < MIN_POSES {
        return None;
    }
    let mut mu = [0.0; 6];
    let mut var = [0.0; 6];
    for k in 0..6 {
        mu[k] = inliers.iter().map(|r| r[k]).sum::<f64>() / n as f64;
        var[k] = inliers.iter().map(|r| (r[k] - mu[k]).powi(2)).sum::<f64>() / (n - 1) as f64;
    }
    Some(Spread {
        mean: pose_shifted(&origin, &mu, |_| 1.0),
        var,
        n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::angle_diff;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const NOISE: NoiseLevel = NoiseLevel {
        position: 0.001,
        angle: 0.01,
    };

    /// `n` first poses placed around `at` with deviation `placed` (m), tracked with `NOISE`,
    /// every 50th an outlier of 2 cm.
    fn learnt(at: Pose, placed: f64, n: usize) -> StartPoses {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let place = Normal::new(0.0, placed.max(1e-12)).unwrap();
        let track = Normal::new(0.0, 1.0).unwrap();
        let mut s = StartPoses::default();
        for i in 0..n {
            let mut p = at;
            for (k, v) in p.iter_mut().enumerate() {
                let sd = if k < 3 { NOISE.position } else { NOISE.angle };
                *v += track.sample(&mut rng) * sd;
                if k < 2 {
                    *v += place.sample(&mut rng);
                }
            }
            if i % 50 == 0 {
                p[0] += 0.02;
            }
            s.add(&p);
        }
        s
    }

    #[test]
    fn an_object_put_in_one_spot_is_found_there_and_a_scattered_one_where_it_is_tracked() {
        let at = [0.1, -0.05, 0.02, 0.0, 0.0, 3.139];
        let seen = [0.1012, -0.0509, 0.0203, 0.004, -0.002, -3.138];
        // One spot: the prior outweighs a tracked pose many times over, the 2 cm outliers
        // notwithstanding.
        let fixed = learnt(at, 0.0, 400);
        let e = fixed.estimate(&seen, 1, &NOISE, 6.0).unwrap();
        assert!((e[0] - at[0]).abs() < 0.25e-3, "{e:?}");
        assert!((e[1] - at[1]).abs() < 0.25e-3, "{e:?}");
        // Yaw near ±π is averaged across the wrap.
        assert!(angle_diff(e[5], at[5]).abs() < 0.006, "{e:?}");
        // Scattered by 4 mm: the tracker's 1 mm is worth ~16 times the prior.
        let scattered = learnt(at, 0.004, 400);
        let e = scattered.estimate(&seen, 1, &NOISE, 6.0).unwrap();
        let share = (e[0] - at[0]) / (seen[0] - at[0]);
        assert!((share - 16.0 / 17.0).abs() < 0.05, "{share}");
        // Two poses of it count twice.
        let e2 = scattered.estimate(&seen, 2, &NOISE, 6.0).unwrap();
        assert!((e2[0] - at[0]).abs() > (e[0] - at[0]).abs());
        // Put somewhere else: no prior.
        let elsewhere = [0.13, -0.05, 0.02, 0.0, 0.0, 3.1];
        assert_eq!(fixed.estimate(&elsewhere, 1, &NOISE, 6.0), None);
    }

    #[test]
    fn a_spot_that_moves_is_followed_within_a_few_trials() {
        let at = [0.0; 6];
        let mut s = learnt(at, 0.0, 300);
        // Put 3 mm further along x from now on, tracked as before.
        let moved = [0.003, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let track = Normal::new(0.0, NOISE.position).unwrap();
        for _ in 0..MIN_POSES + RECENT {
            let mut p = moved;
            p[0] += track.sample(&mut rng);
            p[1] += track.sample(&mut rng);
            s.add(&p);
        }
        let seen = [0.0038, 0.0005, 0.0, 0.0, 0.0, 0.0];
        let e = s.estimate(&seen, 1, &NOISE, 6.0).unwrap();
        assert!((e[0] - 0.003).abs() < 0.5e-3, "{e:?}");
        // No move: the prior keeps its poses.
        assert_eq!(learnt(at, 0.0, 300).recent.len(), KEPT);
    }

    #[test]
    fn a_prior_needs_its_poses_and_keeps_only_the_latest() {
        let at = [0.0; 6];
        assert_eq!(
            learnt(at, 0.0, MIN_POSES - 1).estimate(&at, 1, &NOISE, 6.0),
            None
        );
        let mut s = learnt(at, 0.0, KEPT);
        // The object moves 5 cm: after KEPT trials the prior is there.
        let moved = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0];
        for _ in 0..KEPT {
            s.add(&moved);
        }
        assert_eq!(s.recent.len(), KEPT);
        let e = s
            .estimate(&[0.0502, 0.0, 0.0, 0.0, 0.0, 0.0], 1, &NOISE, 6.0)
            .unwrap();
        assert!((e[0] - 0.05).abs() < 1e-4, "{e:?}");
        assert_eq!(s.estimate(&at, 1, &NOISE, 6.0), None);
    }
}
