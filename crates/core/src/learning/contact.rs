//! Where the finger touched the object, in the object's frame: a clean long-term rollout
//! (Eq. 38) whose object the finger reaches moves it out of the finger's way.
//!
//! The local maps know the finger and the object by their poses in the scene; whether the finger
//! has reached the object is a matter of where the finger is in the object's frame. A rollout
//! that predicts no motion on the step the truth begins to move has its finger a step deep in
//! the object from then on, ~2 mm behind the truth; the maps, fitted on pushes in contact, then
//! move it too fast and it catches up over ten steps, most of the error of its push. Every
//! training step in which the finger pushed the object (moved it along the finger's step by at
//! least [`PUSHING_SHARE`] of the step, turning it by at most [`MAX_TURN`]) leaves a point of
//! the surface the finger touches: the finger's position in the object's frame at the step's
//! end, with the push's direction in that frame ([`contact_points`]). Until a rollout's object
//! is first pushed, every predicted pose is checked against the surface through the points
//! nearest the finger across the push ([`push_out`]: a plane; through points along one line,
//! the plane containing it that faces the push most): where the finger's next position lies
//! more than [`DEPTH_FLOOR`] of its step beyond it, the object is moved along the push by the
//! depth. After the first contact the maps answer alone: a fitted plane runs on past the end of
//! a face, and where the finger slides off it (the maps slow the object) it would push on.
//!
//! The points also judge whole rollouts ([`implausibility`]): one that pushes the object with
//! the finger where no training push touched (past the end of a face), or leaves the finger
//! inside the object where pushes did touch, departs from what the trials showed. Of a push's
//! rollouts across the region's cuts, one clearly more plausible than their medoid answers
//! (`predict`'s `most_plausible`).
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::geometry::{pose_distance, rotation_matrix};
use crate::trial::Pose;

/// Numbers per contact point: the finger's position in the object's frame, then the push's
/// direction there (a unit vector).
pub const CONTACT_POINT_DIM: usize = 6;

/// A step pushes when the object moves along the finger's step by at least this share of it.
pub const PUSHING_SHARE: f64 = 0.5;

/// A step whose object turns by more than this (rad, 1°) leaves no contact point and is not
/// checked: the finger of a fall touches the object where it tips, and a fallen object shows
/// the finger another shape.
pub const MAX_TURN: f64 = 0.0175;

/// Least depth, as a share of the finger's step, that moves the object. The maps' own steps
/// leave the finger a little inside the fitted surface; moving the object by every such depth
/// made the fixed scene's clean rollouts worse (0.1565 → 0.1641 mm in an earlier version,
/// README, issue 12's nineteenth round), and 0.1–0.4 of the step did alike.
pub const DEPTH_FLOOR: f64 = 0.25;

/// Contact points of one push nearer each other than this share of the finger's step are one.
const SAME_SPOT: f64 = 0.1;

/// Points that make the local surface.
const NEAREST: usize = 8;

/// Least cosine between a point's push direction and the query's.
const SAME_DIRECTION: f64 = 0.9;

/// Least cosine between the push and the surface's normal for a depth along the push to mean
/// anything (a push that grazes the surface is left alone).
const FACING: f64 = 0.3;

/// A depth beyond this many finger steps is another part of the object, not a contact the
/// rollout missed.
const MAX_STEPS_DEEP: f64 = 2.0;

/// A pushing step whose finger ends farther than this many of its steps from every point the
/// training pushes touched in its direction pushes where no push did: past the end of a face.
/// Nearer, a step that leaves the finger inside the object misses a contact.
const OFF_CONTACT_STEPS: f64 = 1.0;

/// Contact points, of one region or gathered from many to judge rollouts ([`implausibility`]),
/// each coordinate in a column of its own: every step of every rollout judged runs over all of
/// them (4,000 points at 500 trials), and a column at a time it runs in vector registers.
pub struct ContactSet {
    columns: [Vec<f32>; CONTACT_POINT_DIM],
}

impl ContactSet {
    /// The points of `slices`, [`CONTACT_POINT_DIM`] numbers each, as the regions keep them.
    pub fn new(slices: &[&[f32]]) -> ContactSet {
        let mut columns: [Vec<f32>; CONTACT_POINT_DIM] = Default::default();
        for p in slices
            .iter()
            .flat_map(|s| s.chunks_exact(CONTACT_POINT_DIM))
        {
            for (c, &v) in columns.iter_mut().zip(p) {
                c.push(v);
            }
        }
        ContactSet { columns }
    }

    pub fn is_empty(&self) -> bool {
        self.columns[0].is_empty()
    }

    /// The distance from `q` to the nearest point pushed in about `u`'s direction (cosine at
    /// least [`SAME_DIRECTION`]); `None` when no point was. In the points' own precision,
    /// squared, with eight running minima (one would chain every comparison on the last).
    fn nearest_in_direction(&self, q: &Vector3<f64>, u: &Vector3<f64>) -> Option<f64> {
        const LANES: usize = 8;
        let (q, u) = (q.cast::<f32>(), u.cast::<f32>());
        let d2 = |p: [f32; CONTACT_POINT_DIM]| {
            let facing = p[3] * u.x + p[4] * u.y + p[5] * u.z;
            let (dx, dy, dz) = (q.x - p[0], q.y - p[1], q.z - p[2]);
            let d2 = dx * dx + dy * dy + dz * dz;
            if facing >= SAME_DIRECTION as f32 {
                d2
            } else {
                f32::INFINITY
            }
        };
        let [x, y, z, ux, uy, uz] = &self.columns;
        let mut least = [f32::INFINITY; LANES];
        for (((((x, y), z), ux), uy), uz) in x
            .chunks_exact(LANES)
            .zip(y.chunks_exact(LANES))
            .zip(z.chunks_exact(LANES))
            .zip(ux.chunks_exact(LANES))
            .zip(uy.chunks_exact(LANES))
            .zip(uz.chunks_exact(LANES))
        {
            for k in 0..LANES {
                least[k] = least[k].min(d2([x[k], y[k], z[k], ux[k], uy[k], uz[k]]));
            }
        }
        for i in x.len() / LANES * LANES..x.len() {
            least[0] = least[0].min(d2([x[i], y[i], z[i], ux[i], uy[i], uz[i]]));
        }
        let least = least.into_iter().fold(f32::INFINITY, f32::min);
        least.is_finite().then(|| f64::from(least).sqrt())
    }

    /// The [`NEAREST`] points pushed in about `u`'s direction nearest `q` across it (in the
    /// plane normal to `u`), with their distances, nearest first.
    fn nearest_across(&self, q: &Vector3<f64>, u: &Vector3<f64>) -> Vec<(f64, Vector3<f64>)> {
        let mut near: Vec<(f64, Vector3<f64>)> = Vec::with_capacity(NEAREST + 1);
        let [x, y, z, ux, uy, uz] = &self.columns;
        for i in 0..x.len() {
            let d = Vector3::new(ux[i], uy[i], uz[i]).cast::<f64>();
            if d.dot(u) < SAME_DIRECTION {
                continue;
            }
            let c = Vector3::new(x[i], y[i], z[i]).cast::<f64>();
            let off = q - c;
            let across = (off - u * off.dot(u)).norm();
            if near.len() == NEAREST && across >= near[NEAREST - 1].0 {
                continue;
            }
            let at = near.partition_point(|(a, _)| *a <= across);
            near.insert(at, (across, c));
            near.truncate(NEAREST);
        }
        near
    }
}

fn position(p: &Pose) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

/// The finger's step from `finger` to `next_finger`, its length and direction; `None` for a
/// finger that stays.
fn finger_step(finger: &Pose, next_finger: &Pose) -> Option<(f64, Vector3<f64>)> {
    let step = position(next_finger) - position(finger);
    let len = step.norm();
    (len > f64::EPSILON).then(|| (len, step / len))
}

/// Whether the finger stepping from `finger` to `next_finger` pushed the object from `from` to
/// `to`: moved it along the step by at least [`PUSHING_SHARE`] of it.
pub fn pushed(finger: &Pose, next_finger: &Pose, from: &Pose, to: &Pose) -> bool {
    finger_step(finger, next_finger).is_some_and(|(len, u)| pushes(len, &u, from, to))
}

/// Whether a finger step of `len` along `u` moved the object from `from` to `to` along it by at
/// least [`PUSHING_SHARE`] of the step.
fn pushes(len: f64, u: &Vector3<f64>, from: &Pose, to: &Pose) -> bool {
    (position(to) - position(from)).dot(u) >= PUSHING_SHARE * len
}

/// The contact points of one push, [`CONTACT_POINT_DIM`] numbers each: `fingers[t]` and
/// `objects[t]` are the poses of step t.
pub fn contact_points(fingers: &[Pose], objects: &[Pose]) -> Vec<f32> {
    let mut out = Vec::new();
    let mut last: Option<Vector3<f64>> = None;
    for t in 0..fingers.len().min(objects.len()).saturating_sub(1) {
        let (a, b) = (&fingers[t + 1], &objects[t + 1]);
        let Some((len, u)) = finger_step(&fingers[t], a) else {
            continue;
        };
        if !pushes(len, &u, &objects[t], b) || pose_distance(&objects[t], b).1 > MAX_TURN {
            continue;
        }
        let r = rotation_matrix(b).inverse();
        let c = r * (position(a) - position(b));
        // A finger that pushes without sliding along the face touches one spot step after
        // step: one point of it, so that the nearest points of a query span the face.
        if last.is_some_and(|l| (c - l).norm() < SAME_SPOT * len) {
            continue;
        }
        last = Some(c);
        let d = r * u;
        out.extend(c.iter().chain(d.iter()).map(|&v| v as f32));
    }
    out
}

/// The displacement (world frame) that moves `object`, predicted from `current`, out of the way
/// of the finger stepping from `finger` to `next_finger`: the depth, along the push, of the
/// finger's next position beyond the surface of the `points` nearest it across the push, when
/// it exceeds [`DEPTH_FLOOR`] of the step. `None` when the finger is not that deep, the object
/// turns, or no surface faces the push.
pub fn push_out(
    points: &ContactSet,
    finger: &Pose,
    next_finger: &Pose,
    current: &Pose,
    object: &Pose,
) -> Option<Vector3<f64>> {
    if pose_distance(current, object).1 > MAX_TURN {
        return None;
    }
    let (len, u) = finger_step(finger, next_finger)?;
    let r = rotation_matrix(object).inverse();
    let q = r * (position(next_finger) - position(object));
    let uq = r * u;
    let near = points.nearest_across(&q, &uq);
    if near.is_empty() {
        return None;
    }
    let n = near.len() as f64;
    let mean = near.iter().map(|(_, c)| c).sum::<Vector3<f64>>() / n;
    let cov = near
        .iter()
        .map(|(_, c)| (c - mean) * (c - mean).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let axis = |k: usize| -> Vector3<f64> { eig.eigenvectors.column(order[k]).into() };
    let spread = |k: usize| eig.eigenvalues[order[k]].max(0.0).sqrt();
    // Points spread in two directions span a plane; along one line, the plane containing it
    // that faces the push; a single point (spread by less than a hundredth of the finger's
    // step: rounding), the plane across the push.
    let point = 0.01 * len;
    let normal = if spread(1) > point.max(0.1 * spread(0)) {
        axis(2)
    } else if spread(0) > point {
        uq - axis(0) * axis(0).dot(&uq)
    } else {
        uq
    };
    let normal = normal.try_normalize(f64::EPSILON)?;
    let facing = normal.dot(&uq);
    if facing.abs() < FACING {
        return None;
    }
    let depth = (q - mean).dot(&normal) / facing;
    (depth > DEPTH_FLOOR * len && depth <= MAX_STEPS_DEEP * len).then(|| u * depth)
}

/// How far a rollout's pushes depart from the training pushes (metres, summed over its steps),
/// `None` when its object turns on some step (a fall: its contacts are not on the points'
/// surface). Where the finger ends a step more than [`OFF_CONTACT_STEPS`] from every point
/// touched in its direction, a step that pushes counts that distance beyond it; where it ends
/// within it, a step that leaves the object where the finger steps into it counts the depth
/// ([`push_out`]). Beyond the points a fitted surface runs on past the end of a face: the
/// finger that slides off it passes the object by. `fingers[t]` and `objects[t]` are the poses
/// of step t. Once the sum exceeds `stop_above` it is returned as it stands (a rival that cannot
/// win need not be scored to the end).
pub fn implausibility(
    points: &ContactSet,
    fingers: &[Pose],
    objects: &[Pose],
    stop_above: f64,
) -> Option<f64> {
    let mut sum = 0.0;
    for t in 0..fingers.len().min(objects.len()).saturating_sub(1) {
        if sum > stop_above {
            break;
        }
        let (current, next) = (&objects[t], &objects[t + 1]);
        if pose_distance(current, next).1 > MAX_TURN {
            return None;
        }
        let Some((len, u)) = finger_step(&fingers[t], &fingers[t + 1]) else {
            continue;
        };
        let r = rotation_matrix(next).inverse();
        let q = r * (position(&fingers[t + 1]) - position(next));
        let uq = r * u;
        let Some(nearest) = points.nearest_in_direction(&q, &uq) else {
            continue;
        };
        let beyond = nearest - OFF_CONTACT_STEPS * len;
        sum += if pushes(len, &u, current, next) {
            beyond.max(0.0)
        } else if beyond <= 0.0 {
            push_out(points, &fingers[t], &fingers[t + 1], current, next).map_or(0.0, |d| d.norm())
        } else {
            0.0
        };
    }
    Some(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A block whose face x = 0 (its frame; the block lies at x > 0) the finger pushes along
    /// +x: the object starts at `start` turned by `yaw`, the finger 3 steps of `v` short of it
    /// at `y` across, both then moving together.
    fn push(y: f64, yaw: f64, v: f64) -> (Vec<Pose>, Vec<Pose>) {
        let (c, s) = (yaw.cos(), yaw.sin());
        let world = |x: f64, y: f64| (c * x - s * y, s * x + c * y);
        let mut fingers = Vec::new();
        let mut objects = Vec::new();
        for t in 0..10 {
            let fx = v * (t as f64 - 3.0);
            let (ox, oy) = world(fx.max(0.0), 0.0);
            let (ax, ay) = world(fx, y);
            objects.push([0.1 + ox, 0.2 + oy, 0.01, 0.0, 0.0, yaw]);
            fingers.push([0.1 + ax, 0.2 + ay, 0.01, 0.0, 0.0, 0.0]);
        }
        (fingers, objects)
    }

    /// The face x = 0 as three pushes along +x touched it, 6 mm apart across: one point each,
    /// on one line.
    fn face() -> ContactSet {
        let points: Vec<f32> = [-0.006, 0.0, 0.006]
            .into_iter()
            .flat_map(|y| {
                let (f, o) = push(y, 0.5, 0.002);
                contact_points(&f, &o)
            })
            .collect();
        ContactSet::new(&[&points])
    }

    #[test]
    fn a_push_leaves_the_points_where_its_finger_touched_in_the_object_s_frame() {
        let (fingers, objects) = push(0.004, 0.5, 0.002);
        let points = contact_points(&fingers, &objects);
        // Steps 3→4 .. 8→9 push (the object at rest until step 3), the finger on one spot.
        assert_eq!(points.len(), CONTACT_POINT_DIM);
        for p in points.chunks_exact(CONTACT_POINT_DIM) {
            // On the face x = 0, 4 mm across, pushed along the object's own +x.
            assert!(p[0].abs() < 1e-6 && (p[1] - 0.004).abs() < 1e-6 && p[2].abs() < 1e-6);
            assert!((p[3] - 1.0).abs() < 1e-6 && p[4].abs() < 1e-6);
        }
    }

    #[test]
    fn an_object_the_finger_steps_into_is_moved_out_by_the_depth_and_one_short_of_it_is_not() {
        let face = face();
        let object: Pose = [0.1, 0.2, 0.01, 0.0, 0.0, 0.5];
        let (c, s) = (0.5f64.cos(), 0.5f64.sin());
        // The finger 3 mm across, from 1 mm short of the face to 1.5 mm into it.
        let at = |x: f64| -> Pose {
            [
                0.1 + c * x - s * 0.003,
                0.2 + s * x + c * 0.003,
                0.01,
                0.0,
                0.0,
                0.0,
            ]
        };
        let shift = push_out(&face, &at(-0.001), &at(0.0015), &object, &object).unwrap();
        assert!((shift.norm() - 0.0015).abs() < 1e-6, "{shift:?}");
        assert!((shift.x - c * 0.0015).abs() < 1e-6 && (shift.y - s * 0.0015).abs() < 1e-6);
        // 0.4 mm in, less than a quarter of the 2.5 mm step: left to the maps.
        assert!(push_out(&face, &at(-0.0021), &at(0.0004), &object, &object).is_none());
        // Short of the face, or the object turning on this step: nothing to push.
        assert!(push_out(&face, &at(-0.004), &at(-0.0015), &object, &object).is_none());
        let mut turned = object;
        turned[5] += 0.05;
        assert!(push_out(&face, &at(-0.001), &at(0.0015), &turned, &object).is_none());
        // A push along the face, not into it: no point pushed in that direction.
        let along = |y: f64| -> Pose { [0.1 - s * y, 0.2 + c * y, 0.01, 0.0, 0.0, 0.0] };
        assert!(push_out(&face, &along(0.0), &along(0.003), &object, &object).is_none());
    }

    #[test]
    fn a_rollout_that_pushes_where_no_push_touched_or_steps_into_the_object_is_implausible() {
        let face = face();
        let score = |fingers: &[Pose], objects: &[Pose]| {
            implausibility(&face, fingers, objects, f64::INFINITY).unwrap()
        };
        // On the face and pushed along, as the training pushes were: nothing to count.
        let (fingers, objects) = push(0.0, 0.5, 0.002);
        assert!(score(&fingers, &objects) < 1e-9);
        // The first pushed step moves the object by 0.3 of the finger's 2 mm: the finger ends
        // it 1.4 mm into the object, where the pushes touched; pushed along from there on.
        let behind: Vec<Pose> = objects
            .iter()
            .enumerate()
            .map(|(t, o)| {
                let lag = if t >= 4 { 0.0014 } else { 0.0 };
                [
                    o[0] - lag * 0.5f64.cos(),
                    o[1] - lag * 0.5f64.sin(),
                    o[2],
                    o[3],
                    o[4],
                    o[5],
                ]
            })
            .collect();
        let lagging = score(&fingers, &behind);
        assert!((lagging - 0.0014).abs() < 1e-6, "{lagging}");
        // 20 mm across, past the face's end: pushed along, the object is pushed where no push
        // touched, 14 mm from the nearest point less one step, each of its six pushed steps.
        let (fingers, objects) = push(0.02, 0.5, 0.002);
        let pushed_past = score(&fingers, &objects);
        assert!((pushed_past - 6.0 * 0.012).abs() < 1e-4, "{pushed_past}");
        // Left where it is, the finger passes it by: plausible.
        let resting = vec![objects[0]; objects.len()];
        assert!(score(&fingers, &resting) < 1e-9);
        // An object that turns is not judged.
        let mut turned = objects.clone();
        turned[5][5] += 0.05;
        assert_eq!(
            implausibility(&face, &fingers, &turned, f64::INFINITY),
            None
        );
    }
}
