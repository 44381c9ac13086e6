//! Poses and motions (thesis ch. 3, Defs. 5 and 9; DESIGN §2).
//!
//! A pose is `[x, y, z, roll, pitch, yaw]` in the table frame O, with the rotation
//! `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, the convention of nalgebra's
//! `UnitQuaternion::from_euler_angles(roll, pitch, yaw)`. Inside we work with `Isometry3<f64>`.
//!
//! The motion o(t) of Def. 9 is the translation `p(t+1) − p(t)` (in the table frame, as the
//! thesis writes it) and the Euler angles of `R(t)ᵀ·R(t+1)` (the rotation in the object's own
//! frame at t). [`apply_motion`] inverts it exactly: `p(t+1) = p(t) + Δp`, `R(t+1) = R(t)·ΔR`.
//!
//! Euler angles are extracted by our own [`euler_from_rotation`] rather than nalgebra's
//! `euler_angles()`: that one takes `pitch = −asin(r20)`, which loses half the digits near
//! pitch = ±π/2 (asin's derivative is infinite there); we use
//! `pitch = atan2(−r20, √(r00² + r10²))`, well conditioned everywhere. At gimbal lock
//! (cos pitch ≈ 0) only roll ∓ yaw is defined; we put all of it in yaw and set roll = 0.
//! Angles come out canonical: roll, yaw ∈ (−π, π], pitch ∈ [−π/2, π/2].
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::trial::Pose;

/// Below this |cos pitch| the roll/yaw split is undefined (gimbal lock); see the module docs.
const GIMBAL_EPS: f64 = 1e-12;

/// The rotation of a pose's Euler angles.
pub fn rotation_from_euler(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// Euler angles (roll, pitch, yaw) of a rotation matrix, canonical and well conditioned.
pub fn euler_from_matrix(m: &Matrix3<f64>) -> (f64, f64, f64) {
    let cos_pitch = (m[(0, 0)] * m[(0, 0)] + m[(1, 0)] * m[(1, 0)]).sqrt();
    let pitch = (-m[(2, 0)]).atan2(cos_pitch);
    if cos_pitch > GIMBAL_EPS {
        let roll = m[(2, 1)].atan2(m[(2, 2)]);
        let yaw = m[(1, 0)].atan2(m[(0, 0)]);
        (canonical(roll), pitch, canonical(yaw))
    } else {
        // R = Rz(yaw)·Ry(±π/2)·Rx(0): r01 = −sin(yaw), r11 = cos(yaw) whatever the sign.
        let yaw = (-m[(0, 1)]).atan2(m[(1, 1)]);
        (0.0, pitch, canonical(yaw))
    }
}

/// Euler angles (roll, pitch, yaw) of a unit quaternion; see [`euler_from_matrix`].
pub fn euler_from_rotation(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    euler_from_matrix(q.to_rotation_matrix().matrix())
}

/// Maps an angle to (−π, π].
pub fn canonical(a: f64) -> f64 {
    use std::f64::consts::PI;
    if a > -PI && a <= PI {
        return a;
    }
    let r = a.rem_euclid(2.0 * PI);
    if r > PI { r - 2.0 * PI } else { r }
}

/// Signed smallest difference `b − a` of two angles, in (−π, π].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    canonical(b - a)
}

/// `to` − `from` per pose coordinate (positions, then Euler angles wrapped): what a filter or
/// an average moves a pose by, unlike [`motion`], which is in the object's frame.
pub fn pose_difference(from: &Pose, to: &Pose) -> [f64; 6] {
    std::array::from_fn(|k| {
        if k < 3 {
            to[k] - from[k]
        } else {
            angle_diff(from[k], to[k])
        }
    })
}

/// `from` moved by `share(k)` of the [`pose_difference`] `d` in each coordinate k, angles
/// wrapped.
pub fn pose_shifted(from: &Pose, d: &[f64; 6], share: impl Fn(usize) -> f64) -> Pose {
    std::array::from_fn(|k| {
        let v = from[k] + share(k) * d[k];
        if k < 3 { v } else { canonical(v) }
    })
}

pub fn pose_to_isometry(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        rotation_from_euler(p[3], p[4], p[5]),
    )
}

pub fn isometry_to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let (r, p, y) = euler_from_rotation(&iso.rotation);
    [t.x, t.y, t.z, r, p, y]
}

/// o(t) of Def. 9: translation `p(t+1) − p(t)` and the Euler angles of `R(t)ᵀ·R(t+1)`.
pub fn motion(from: &Pose, to: &Pose) -> Pose {
    let r0 = rotation_from_euler(from[3], from[4], from[5]);
    let r1 = rotation_from_euler(to[3], to[4], to[5]);
    let (r, p, y) = euler_from_rotation(&(r0.inverse() * r1));
    [to[0] - from[0], to[1] - from[1], to[2] - from[2], r, p, y]
}

/// The inverse of [`motion`]: the pose reached from `from` by the motion `o`.
pub fn apply_motion(from: &Pose, o: &Pose) -> Pose {
    let r0 = rotation_from_euler(from[3], from[4], from[5]);
    let dr = rotation_from_euler(o[3], o[4], o[5]);
    let (r, p, y) = euler_from_rotation(&(r0 * dr));
    [from[0] + o[0], from[1] + o[1], from[2] + o[2], r, p, y]
}

/// θ of thesis ch. 3: the angle between the object's up axis (its local z) and world Z, in
/// [0, π]. Computed with atan2 so that small tilts keep their precision.
pub fn tilt(p: &Pose) -> f64 {
    let up = rotation_from_euler(p[3], p[4], p[5]) * Vector3::z();
    let horizontal = (up.x * up.x + up.y * up.y).sqrt();
    horizontal.atan2(up.z)
}

/// The rotation angle (rad, in [0, π]) of the motion's rotational part: how much an object
/// turned between two poses, whatever the axis.
pub fn rotation_angle(o: &Pose) -> f64 {
    rotation_from_euler(o[3], o[4], o[5]).angle()
}

/// Component-wise distance between two poses: position error (m) and rotation angle between
/// the two orientations (rad). Used by tests and the evaluation.
pub fn pose_distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let dp = position_distance(a, b);
    let ra = rotation_from_euler(a[3], a[4], a[5]);
    let rb = rotation_from_euler(b[3], b[4], b[5]);
    (dp, ra.angle_to(&rb))
}

/// The Euclidean distance between two poses' positions (the first of [`pose_distance`]).
pub fn position_distance(a: &Pose, b: &Pose) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A rotation matrix from our Euler angles (for rendering and tests).
pub fn rotation_matrix(p: &Pose) -> Rotation3<f64> {
    rotation_from_euler(p[3], p[4], p[5]).to_rotation_matrix()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
        [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.5..0.5),
            rng.random_range(-PI..PI),
            rng.random_range(-FRAC_PI_2..FRAC_PI_2),
            rng.random_range(-PI..PI),
        ]
    }

    fn assert_same_angles(a: &Pose, b: &Pose, tol: f64) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < tol, "position {k}: {a:?} vs {b:?}");
        }
        for k in 3..6 {
            assert!(
                angle_diff(a[k], b[k]).abs() < tol,
                "angle {k}: {a:?} vs {b:?}"
            );
        }
    }

    #[test]
    fn pose_isometry_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..2000 {
            let p = random_pose(&mut rng);
            let back = isometry_to_pose(&pose_to_isometry(&p));
            assert_same_angles(&p, &back, 1e-9);
            let iso = pose_to_isometry(&p);
            let again = pose_to_isometry(&isometry_to_pose(&iso));
            assert!((iso.to_homogeneous() - again.to_homogeneous()).norm() < 1e-12);
        }
    }

    #[test]
    fn convention_matches_nalgebra() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.7, 2.5);
        let (r, p, y) = euler_from_rotation(&q);
        assert!((r - 0.3).abs() < 1e-12 && (p + 0.7).abs() < 1e-12 && (y - 2.5).abs() < 1e-12);
        let (nr, np, ny) = q.euler_angles();
        assert!((r - nr).abs() < 1e-9 && (p - np).abs() < 1e-9 && (y - ny).abs() < 1e-9);
        // Rz(yaw)·Ry(pitch)·Rx(roll)
        let m = Rotation3::from_axis_angle(&Vector3::z_axis(), 2.5)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), -0.7)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
        assert!((m.matrix() - q.to_rotation_matrix().matrix()).norm() < 1e-12);
    }

    #[test]
    fn motion_then_apply_gives_next_pose() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..2000 {
            let a = random_pose(&mut rng);
            // Small steps like a trial's and arbitrary jumps alike.
            let mut b = a;
            for v in b.iter_mut() {
                *v += rng.random_range(-0.05..0.05);
            }
            let b = isometry_to_pose(&pose_to_isometry(&b));
            for to in [b, random_pose(&mut rng)] {
                let o = motion(&a, &to);
                let back = apply_motion(&a, &o);
                assert_same_angles(&back, &to, 1e-9);
            }
        }
    }

    #[test]
    fn motion_is_expressed_in_the_object_frame() {
        // An object yawed by 90° rolls by 0.1 about its own x axis: o(t) says roll 0.1.
        let a = [0.0, 0.0, 0.0, 0.0, 0.0, FRAC_PI_2];
        let r1 = rotation_from_euler(0.0, 0.0, FRAC_PI_2) * rotation_from_euler(0.1, 0.0, 0.0);
        let (r, p, y) = euler_from_rotation(&r1);
        let b = [0.01, 0.02, 0.0, r, p, y];
        let o = motion(&a, &b);
        assert_same_angles(&o, &[0.01, 0.02, 0.0, 0.1, 0.0, 0.0], 1e-12);
        // No motion is the zero vector.
        assert_eq!(motion(&a, &a), [0.0; 6]);
    }

    #[test]
    fn euler_near_plus_minus_pi() {
        for yaw in [PI, -PI, PI - 1e-10, -PI + 1e-10, 3.0 * PI] {
            for roll in [PI - 1e-9, -PI + 1e-9, 0.2] {
                let p = [0.0, 0.0, 0.0, roll, 0.3, yaw];
                let back = isometry_to_pose(&pose_to_isometry(&p));
                assert_same_angles(&p, &back, 1e-9);
                assert!(back[5] > -PI && back[5] <= PI);
                assert!(back[3] > -PI && back[3] <= PI);
            }
        }
        // A small motion across the ±π seam is small, not 2π.
        let a = [0.0, 0.0, 0.0, 0.0, 0.0, PI - 0.01];
        let b = [0.0, 0.0, 0.0, 0.0, 0.0, -PI + 0.01];
        let o = motion(&a, &b);
        assert!((o[5] - 0.02).abs() < 1e-12, "{o:?}");
        assert_same_angles(&apply_motion(&a, &o), &b, 1e-12);
        assert_eq!(canonical(-PI), PI);
        assert_eq!(canonical(PI), PI);
    }

    #[test]
    fn euler_at_gimbal_lock() {
        for pitch in [FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2 - 1e-13, -FRAC_PI_2 + 1e-13] {
            for (roll, yaw) in [(0.0, 0.4), (0.7, -1.1), (-2.0, 3.0)] {
                let p = [0.1, 0.2, 0.3, roll, pitch, yaw];
                let iso = pose_to_isometry(&p);
                let back = isometry_to_pose(&iso);
                assert!(back.iter().all(|v| v.is_finite()));
                assert!((back[4].abs() - FRAC_PI_2).abs() < 1e-6, "{back:?}");
                // Roll and yaw are not unique here: the rotation must be.
                let (dp, dr) = pose_distance(&p, &back);
                assert!(dp < 1e-15 && dr < 1e-9, "{p:?} -> {back:?}: {dr}");
            }
        }
        // Just off the lock, pitch keeps its precision (asin would lose ~8 digits).
        let pitch = FRAC_PI_2 - 1e-7;
        let back = isometry_to_pose(&pose_to_isometry(&[0.0, 0.0, 0.0, 0.3, pitch, 0.2]));
        assert!((back[4] - pitch).abs() < 1e-12, "{}", back[4] - pitch);
        // A motion into gimbal lock still inverts.
        let a = [0.0, 0.0, 0.0, 0.2, 1.4, 0.1];
        let b = [0.0, 0.0, 0.0, 0.5, FRAC_PI_2, -0.3];
        let back = apply_motion(&a, &motion(&a, &b));
        assert!(pose_distance(&back, &b).1 < 1e-9);
    }

    #[test]
    fn tilt_of_simple_poses() {
        assert_eq!(tilt(&[0.0; 6]), 0.0);
        assert!((tilt(&[0.0, 0.0, 0.0, 0.0, 0.0, 2.0])).abs() < 1e-15); // yaw does not tilt
        assert!((tilt(&[0.0, 0.0, 0.0, 0.3, 0.0, 1.0]) - 0.3).abs() < 1e-12);
        assert!((tilt(&[0.0, 0.0, 0.0, 0.0, -0.4, 0.0]) - 0.4).abs() < 1e-12);
        assert!((tilt(&[0.0, 0.0, 0.0, PI, 0.0, 0.0]) - PI).abs() < 1e-12);
        assert!((tilt(&[0.0, 0.0, 0.0, FRAC_PI_2, 0.0, 0.0]) - FRAC_PI_2).abs() < 1e-12);
    }
}
