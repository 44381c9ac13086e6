//! The poses an object comes to rest in, learnt from the trials' last poses, and the decoding
//! of a long-term rollout (Eq. 38) that comes to rest near one of them (issue 12).
//!
//! An object left on the table lies on one of its faces: its tilt (which way the table's up
//! axis points in the object's frame, whatever the yaw) and its height take a few values. A
//! dead-reckoned fall lands a few degrees off them: on the fixed scene the rollouts of flipping
//! pushes ended at 84.5–88.8° of roll, where every true flip ended at 89.99°, and those
//! offsets, held to the end of the push, were most of the gap in long-term orientation to the
//! nearest training push's trajectory (a real one, which lands on the face).
//!
//! Each trial's last pose joins the nearest class within [`MERGE`] (its running mean of the up
//! axis and of the height) or starts one. Only classes of at least [`MIN_COUNT`] trials decode:
//! a push that ended while the object still moved leaves a stray pose, not a face. A rollout's
//! pose that does not move from the step before and lies within the tolerance of a class is
//! turned, by the least rotation, onto the class's tilt and set to its height; its x, y and
//! (nearly) its yaw stay.
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::{euler_from_rotation, pose_distance, rotation_from_euler};
use crate::trial::Pose;

/// Largest angle (rad) between a last pose's up axis and a class's for the pose to join it.
pub const MERGE: f64 = 3.0 * std::f64::consts::PI / 180.0;

/// Trials a class needs before it decodes.
pub const MIN_COUNT: u32 = 3;

/// Most classes kept: beyond it a new pose replaces the smallest class of one trial, or is
/// left out.
pub const MAX_CLASSES: usize = 32;

/// One way of lying on the table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct RestClass {
    /// The table's up axis in the object's frame, averaged over the class's trials (each new one
    /// weighed against the normalised mean so far), so a little shorter than 1;
    /// [`RestClass::axis`] normalises it.
    up: [f64; 3],
    /// Mean height z of the object's frame (m).
    z: f64,
    count: u32,
}

impl RestClass {
    fn axis(&self) -> Vector3<f64> {
        Vector3::from(self.up).normalize()
    }
}

/// The rest poses seen in the trials' last poses.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RestPoses {
    classes: Vec<RestClass>,
}

/// The table's up axis in the frame of an object with pose `p`: Rᵀ·e_z, which the yaw leaves
/// alone.
fn up_axis(p: &Pose) -> Vector3<f64> {
    rotation_from_euler(p[3], p[4], p[5]).inverse() * Vector3::z()
}

impl RestPoses {
    /// Adds a trial's last object pose.
    pub fn add(&mut self, last: &Pose) {
        if !last.iter().all(|v| v.is_finite()) {
            return;
        }
        let u = up_axis(last);
        match self.nearest(&u, MERGE, 1) {
            Some(k) => {
                let c = &mut self.classes[k];
                let n = f64::from(c.count);
                let mean = c.axis();
                let joined = (mean * n + u) / (n + 1.0);
                c.up = [joined.x, joined.y, joined.z];
                c.z += (last[2] - c.z) / (n + 1.0);
                c.count += 1;
            }
            None => {
                let class = RestClass {
                    up: [u.x, u.y, u.z],
                    z: last[2],
                    count: 1,
                };
                if self.classes.len() < MAX_CLASSES {
                    self.classes.push(class);
                } else if let Some(k) = self.classes.iter().position(|c| c.count == 1) {
                    self.classes[k] = class;
                }
            }
        }
    }

    /// The class of at least `min_count` trials whose tilt is nearest `u`, within `tolerance`.
    fn nearest(&self, u: &Vector3<f64>, tolerance: f64, min_count: u32) -> Option<usize> {
        self.classes
            .iter()
            .enumerate()
            .filter(|(_, c)| c.count >= min_count)
            .map(|(k, c)| (k, c.axis().angle(u)))
            .filter(|&(_, a)| a <= tolerance)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k)
    }

    /// `p` lying on the nearest rest class within `tolerance` (rad), if there is one.
    pub fn snap(&self, p: &Pose, tolerance: f64) -> Option<Pose> {
        let u = up_axis(p);
        let c = &self.classes[self.nearest(&u, tolerance, MIN_COUNT)?];
        // R' = R·Q with Q·u_c = u: then R'ᵀ·e_z = Qᵀ·u = u_c, by the least rotation Q.
        let q = UnitQuaternion::rotation_between(&c.axis(), &u)?;
        let (roll, pitch, yaw) = euler_from_rotation(&(rotation_from_euler(p[3], p[4], p[5]) * q));
        Some([p[0], p[1], c.z, roll, pitch, yaw])
    }

    /// Decodes the poses of a rollout that rest (moved by at most `still` metres, and a turn
    /// times `radius`, since the pose before) onto their rest classes within `tolerance`; the
    /// first pose, the observed start, stays.
    pub fn snap_rollout(&self, objects: &mut [Pose], still: f64, radius: f64, tolerance: f64) {
        if tolerance <= 0.0 || self.classes.is_empty() {
            return;
        }
        let mut before = match objects.first() {
            Some(p) => *p,
            None => return,
        };
        for p in objects.iter_mut().skip(1) {
            let raw = *p;
            let (dp, angle) = pose_distance(&before, &raw);
            if dp <= still
                && angle * radius <= still
                && let Some(s) = self.snap(&raw, tolerance)
            {
                *p = s;
            }
            before = raw;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    /// Classes that decode.
    fn decoding(rest: &RestPoses) -> usize {
        rest.classes.iter().filter(|c| c.count >= MIN_COUNT).count()
    }

    fn flat(yaw: f64) -> Pose {
        [0.1, 0.0, 0.0, 0.0, 0.0, yaw]
    }

    fn flipped(roll: f64, yaw: f64) -> Pose {
        [0.0, 0.05, 0.0039, roll, 0.0, yaw]
    }

    #[test]
    fn a_rollout_at_rest_near_a_face_lands_on_it_and_a_moving_one_does_not() {
        let mut rest = RestPoses::default();
        for k in 0..5 {
            rest.add(&flat(0.3 * k as f64));
            rest.add(&flipped(
                89.99 * DEG + 0.1 * DEG * k as f64,
                -0.2 * k as f64,
            ));
        }
        // A push that ended mid-fall: one trial, no class.
        rest.add(&flipped(40.0 * DEG, 0.0));
        assert_eq!(decoding(&rest), 2);
        // Landed 5.5° short of the face, at rest: onto it, yaw and x, y kept.
        let short = [0.01, 0.02, 0.0037, 84.49 * DEG, 0.0, -0.15 * DEG];
        let s = rest.snap(&short, 6.0 * DEG).unwrap();
        let face = [0.01, 0.02, 0.0039, 90.19 * DEG, 0.0, -0.15 * DEG];
        let (dp, angle) = pose_distance(&s, &face);
        assert!(
            dp < 1e-4 && angle < 0.15 * DEG,
            "{s:?} {dp} {}",
            angle / DEG
        );
        // Far from every face (the stray 40° pose has too few trials): left alone.
        assert_eq!(rest.snap(&flipped(40.0 * DEG, 0.0), 6.0 * DEG), None);
        assert_eq!(rest.snap(&short, 5.0 * DEG), None);
        let mut objects = vec![flat(0.0), short, short];
        rest.snap_rollout(&mut objects, 1e-4, 0.1, 6.0 * DEG);
        // The start stays; the first short pose moved from flat, so it stays too; the second is
        // at rest and lands.
        assert_eq!(objects[0], flat(0.0));
        assert_eq!(objects[1], short);
        assert!(pose_distance(&objects[2], &face).1 < 0.15 * DEG);
    }

    #[test]
    fn the_tilt_is_the_yaws_alike() {
        // The same face at any yaw is one class; a pitched pose is gimbal-free.
        let mut rest = RestPoses::default();
        for k in 0..8 {
            rest.add(&[0.0, 0.0, 0.02, 0.0, 89.0 * DEG, 0.8 * k as f64]);
        }
        assert_eq!(decoding(&rest), 1);
        let s = rest
            .snap(&[0.0, 0.0, 0.021, 0.0, 86.0 * DEG, 1.0], 6.0 * DEG)
            .unwrap();
        assert!((up_axis(&s) - rest.classes[0].axis()).norm() < 1e-9);
        assert!((s[2] - 0.02).abs() < 1e-12);
    }
}
