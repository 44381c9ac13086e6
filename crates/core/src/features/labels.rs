//! Behaviour labels of thesis ch. 3: a motion symbol per step and a behaviour per trial.
//!
//! Motion symbols `O = {−1, 1, 0, −0.5, 0.5}`: θ (the object's tilt, [`crate::geometry::tilt`])
//! decreases, θ increases, not moving, backwards, forwards. Our reading of what the thesis
//! leaves open:
//! - The symbol of step t describes the motion from t to t + 1, so it lines up with o(t);
//!   the last step, which has no successor, gets 0 (trials are recorded until the object rests).
//! - The tilt test comes first: a change of θ larger than `tilt_step` in one step is ±1 even
//!   if the object also translates (falling over is what matters). Otherwise an object that
//!   moves less than `still_translation` and turns less than `still_rotation` is still (0).
//!   Otherwise it moves forwards (0.5) or backwards (−0.5) by the sign of its displacement
//!   along the push direction (the thesis says "along the X axis", which for its scene was the
//!   push direction; DESIGN §2 says the push direction). A move with no forward component
//!   (pure sideways or a spin in place) counts as forwards: it is the push that moves it.
//! - The push direction is the horizontal direction from the finger's first pose a(0) to the
//!   motor command m (the finger's straight path); when those coincide, world +x.
//!
//! Behaviours: with θ₀ the initial tilt, *flipping* when the object ends with
//! |θ(n) − θ₀| ≥ `flip_tilt` (it fell over onto another face); else *tilting* when
//! max_t |θ(t) − θ₀| ≥ `tilting_tilt` (it rose and came back); else *sliding*.
//!
//! The 15 combined symbols of the concept machines (thesis ch. 3) are
//! `behaviour index · 5 + symbol index`, with behaviours in [`Behavior::ALL`] order and symbols
//! in [`SYMBOLS`] order.
use serde::{Deserialize, Serialize};

use crate::geometry::tilt;
use crate::trial::{Behavior, Trial};

/// The motion symbols in the thesis's order; [`symbol_index`] maps to positions in it.
pub const SYMBOLS: [f64; 5] = [-1.0, 1.0, 0.0, -0.5, 0.5];

/// Thresholds of the labelling. Per-step values are per *recorded* step, so they depend on
/// the record rate (the defaults suit the simulator's 24 Hz).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LabelThresholds {
    /// Below this displacement per step (m) the object is not moving (with `still_rotation`).
    pub still_translation: f64,
    /// Below this rotation angle per step (rad) the object is not moving.
    pub still_rotation: f64,
    /// A change of θ per step above this (rad) is "θ increases / decreases".
    pub tilt_step: f64,
    /// An end tilt this far from the initial one (rad) is flipping.
    pub flip_tilt: f64,
    /// A maximum tilt this far from the initial one (rad), without flipping, is tilting.
    pub tilting_tilt: f64,
}

impl Default for LabelThresholds {
    /// 0.3 mm and 0.3° per step for stillness — under a tracker's noise and well under the
    /// 2.7 mm per step the finger pushes at; 0.5° per step of θ; 45° to flip (the polyflap and
    /// the box end at 90° when they fall over); 6° for a tilt (sliding rocks the polyflap by
    /// well under 2°).
    fn default() -> Self {
        LabelThresholds {
            still_translation: 3e-4,
            still_rotation: 0.3f64.to_radians(),
            tilt_step: 0.5f64.to_radians(),
            flip_tilt: 45f64.to_radians(),
            tilting_tilt: 6f64.to_radians(),
        }
    }
}

/// Unit horizontal direction of the push: from a(0) towards m; world +x when undefined.
pub fn push_direction(trial: &Trial) -> [f64; 2] {
    if let Some(first) = trial.steps.first() {
        let dx = trial.motor_command[0] - first.finger[0];
        let dy = trial.motor_command[1] - first.finger[1];
        let len = (dx * dx + dy * dy).sqrt();
        if len > 1e-9 {
            return [dx / len, dy / len];
        }
    }
    [1.0, 0.0]
}

/// One motion symbol per step (see the module docs), the last one 0.
pub fn motion_symbols(trial: &Trial, th: &LabelThresholds) -> Vec<f64> {
    let dir = push_direction(trial);
    let mut out = Vec::with_capacity(trial.steps.len());
    for w in trial.steps.windows(2) {
        let (a, b) = (&w[0].object, &w[1].object);
        let dtheta = tilt(b) - tilt(a);
        let symbol = if dtheta > th.tilt_step {
            1.0
        } else if dtheta < -th.tilt_step {
            -1.0
        } else {
            let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let (_, turned) = crate::geometry::pose_distance(a, b);
            if dist < th.still_translation && turned < th.still_rotation {
                0.0
            } else if d[0] * dir[0] + d[1] * dir[1] < 0.0 {
                -0.5
            } else {
                0.5
            }
        };
        out.push(symbol);
    }
    if !trial.steps.is_empty() {
        out.push(0.0);
    }
    out
}

/// The behaviour of a whole trial (see the module docs). An empty trial is sliding.
pub fn behavior(trial: &Trial, th: &LabelThresholds) -> Behavior {
    let Some(first) = trial.steps.first() else {
        return Behavior::Sliding;
    };
    let theta0 = tilt(&first.object);
    let last = trial.steps.last().map_or(theta0, |s| tilt(&s.object));
    if (last - theta0).abs() >= th.flip_tilt {
        return Behavior::Flipping;
    }
    let max = trial
        .steps
        .iter()
        .map(|s| (tilt(&s.object) - theta0).abs())
        .fold(0.0, f64::max);
    if max >= th.tilting_tilt {
        Behavior::Tilting
    } else {
        Behavior::Sliding
    }
}

/// Position of a motion symbol in [`SYMBOLS`]; a value that is none of them maps to the
/// nearest one (ties to the earlier), so that this never fails.
pub fn symbol_index(symbol: f64) -> usize {
    let mut best = 2; // "not moving" for NaN
    let mut best_d = f64::INFINITY;
    for (k, s) in SYMBOLS.iter().enumerate() {
        let d = (s - symbol).abs();
        if d < best_d {
            best_d = d;
            best = k;
        }
    }
    best
}

/// The combined symbol 0..15 of the concept machines.
pub fn concept_symbol(behavior: Behavior, symbol: f64) -> usize {
    behavior.index() * SYMBOLS.len() + symbol_index(symbol)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::isometry_to_pose;
    use crate::trial::{Pose, Step};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    /// A trial whose object follows `poses`, pushed towards −y.
    fn crafted(poses: &[Pose]) -> Trial {
        Trial {
            motor_command: [0.0, -0.1, 0.02, 0.0, 0.0, 0.0],
            action: None,
            steps: poses
                .iter()
                .map(|p| Step {
                    finger: [0.0, 0.05, 0.02, 0.0, 0.0, 0.0],
                    object: *p,
                })
                .collect(),
            behavior: None,
            symbols: None,
        }
    }

    /// The polyflap turned by `angle` about the x axis through its pivot (0, −0.002, 0).
    fn rolled(angle: f64, dy: f64) -> Pose {
        let pivot = Vector3::new(0.0, -0.002 + dy, 0.0);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle);
        let iso = Isometry3::from_parts(Translation3::from(pivot), rot)
            * Isometry3::translation(0.0, 0.002, 0.0);
        isometry_to_pose(&iso)
    }

    #[test]
    fn sliding_backwards_forwards_and_still() {
        let th = LabelThresholds::default();
        // Still for 2 steps, moves along −y (forwards: the push is towards −y), then stops.
        let mut poses = vec![[0.0; 6]; 3];
        for k in 1..=5 {
            poses.push([0.0, -0.003 * k as f64, 0.0, 0.0, 0.0, 0.01 * k as f64]);
        }
        poses.push(*poses.last().unwrap());
        // One step backwards (+y).
        let mut back = *poses.last().unwrap();
        back[1] += 0.002;
        poses.push(back);
        let tr = crafted(&poses);
        let s = motion_symbols(&tr, &th);
        assert_eq!(s.len(), tr.steps.len());
        assert_eq!(s, vec![0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.0, -0.5, 0.0]);
        assert_eq!(behavior(&tr, &th), Behavior::Sliding);
    }

    #[test]
    fn flipping_over() {
        let th = LabelThresholds::default();
        // Rolls from 0 to −90° (falls over towards −y) in 10 steps, then rests.
        let mut poses: Vec<Pose> = (0..=10)
            .map(|k| rolled(-(k as f64) * 9f64.to_radians(), 0.0))
            .collect();
        poses.push(poses[10]);
        let tr = crafted(&poses);
        let s = motion_symbols(&tr, &th);
        assert!(s[..10].iter().all(|&v| v == 1.0), "{s:?}");
        assert_eq!(&s[10..], &[0.0, 0.0]);
        assert_eq!(behavior(&tr, &th), Behavior::Flipping);
    }

    #[test]
    fn tilting_and_falling_back() {
        let th = LabelThresholds::default();
        let angles = [0.0, 4.0, 8.0, 12.0, 15.0, 10.0, 5.0, 0.0, 0.0];
        let poses: Vec<Pose> = angles
            .iter()
            .map(|a: &f64| rolled(-a.to_radians(), -0.004))
            .collect();
        let tr = crafted(&poses);
        let s = motion_symbols(&tr, &th);
        assert_eq!(s, vec![1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, 0.0, 0.0]);
        assert_eq!(behavior(&tr, &th), Behavior::Tilting);
        // A rock of 3° is not a tilt.
        let small: Vec<Pose> = [0.0, 3.0, 0.0]
            .iter()
            .map(|a: &f64| rolled(-a.to_radians(), 0.0))
            .collect();
        assert_eq!(behavior(&crafted(&small), &th), Behavior::Sliding);
        // Stricter thresholds change the answer: they are configuration.
        let strict = LabelThresholds {
            tilting_tilt: 2f64.to_radians(),
            ..th
        };
        assert_eq!(behavior(&crafted(&small), &strict), Behavior::Tilting);
    }

    #[test]
    fn concept_alphabet_has_fifteen_symbols() {
        let mut seen = std::collections::BTreeSet::new();
        for b in Behavior::ALL {
            for s in SYMBOLS {
                seen.insert(concept_symbol(b, s));
            }
        }
        assert_eq!(seen.len(), 15);
        assert_eq!(*seen.iter().max().unwrap(), 14);
        assert_eq!(concept_symbol(Behavior::Sliding, -1.0), 0);
        assert_eq!(concept_symbol(Behavior::Tilting, 0.5), 14);
        assert_eq!(symbol_index(0.49), 4);
        assert_eq!(symbol_index(f64::NAN), 2);
    }

    #[test]
    fn push_direction_from_finger_to_target() {
        let tr = crafted(&[[0.0; 6]; 3]);
        let d = push_direction(&tr);
        assert!((d[0]).abs() < 1e-12 && (d[1] + 1.0).abs() < 1e-12);
    }
}
