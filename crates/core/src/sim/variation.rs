//! Physical variation per trial (issue 11): a real object is not the same at every push. Its
//! friction with the table and with the finger, its mass and where that mass sits, where it
//! stands and how fast the finger moves all vary a little, and near the boundaries between
//! behaviours (slide or tip, flip or fall back) that is enough to make the outcome uncertain.
//! The thesis's scene (§6.2.1) kept all of these fixed, so that the behaviour was a function of
//! the start pose alone and active learning had nothing to discover.
//!
//! Every parameter is drawn per trial, uniformly in a range around the scene's nominal value
//! (a factor, so a `--scene-config` that changes the nominal friction moves the range with it),
//! from the trial's seed on a stream of its own: the same seed gives the same physics, and the
//! start-pose jitter and tracker noise (other streams) do not move when a range changes.
//!
//! Why these ranges (the defaults of [`Variation`]), polyflap, nominal μ = 0.4:
//! - Table friction ×0.75–1.25 (μ = 0.30–0.50): the polyflap tips rather than slides when the
//!   push height exceeds c/μ (c ≈ 2.1 cm, see [`super::scene`]), 4.2–7 cm instead of a fixed
//!   5.3 cm, so pushes at 0.55 of the wall's height (5.5 cm) now slide or flip; the lowest
//!   (1.5, 3.5 cm) still always slide. Card on a table varies by about this much with humidity
//!   and wear.
//! - Finger friction ×0.5–1.5 (0.05–0.15): how readily the fingertip slips up the wall.
//! - Mass ×0.85–1.15, plus a payload of 0–30% of the mass at a uniformly random point of the
//!   object (a clip, a smear of glue, uneven card): it moves the centre of mass by up to ~1.5 cm,
//!   and with it both c and the balance point at which a tipped polyflap goes over.
//! - Finger speed ×0.85–1.15 (5.5–7.5 cm/s): momentum decides whether a push from the top
//!   carries the wall past its balance point, so pushes at 0.95 of the height flip or fall back.
//! - The object's start pose is shifted by [`super::SceneConfig::start_jitter`] (2 mm and
//!   ~1° in the varied scene): a person putting the object back never puts it in the same spot.
//!
//! Measured behaviour mix per start pose: README, "Simulating pushes".
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::scene::{ConfigError, Cuboid};

/// Ranges of the per-trial factors (`[low, high]`, each a factor of the nominal value) and of
/// the payload (a fraction of the object's mass). `[1, 1]` (or `[0, 0]` for the payload) turns
/// one off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Variation {
    pub friction: [f64; 2],
    pub finger_friction: [f64; 2],
    pub mass: [f64; 2],
    pub payload: [f64; 2],
    pub finger_speed: [f64; 2],
}

impl Default for Variation {
    fn default() -> Self {
        Variation {
            friction: [0.75, 1.25],
            finger_friction: [0.5, 1.5],
            mass: [0.85, 1.15],
            payload: [0.0, 0.3],
            finger_speed: [0.85, 1.15],
        }
    }
}

/// One trial's physics, drawn from a [`Variation`] (or the nominal values of a fixed scene).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialPhysics {
    pub friction: f64,
    pub finger_friction: f64,
    /// The object's own mass (kg), payload excluded.
    pub mass: f64,
    /// The payload's mass (kg) and where it sits in the object's body frame (m).
    pub payload_mass: f64,
    pub payload_at: [f64; 3],
    pub finger_speed: f64,
}

/// Seed offset of the physics stream, so that it is independent of the start jitter's.
const PHYSICS_STREAM: u64 = 0x7068_7973;

impl Variation {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let ranges = [
            ("variation.friction", self.friction),
            ("variation.finger_friction", self.finger_friction),
            ("variation.mass", self.mass),
            ("variation.payload", self.payload),
            ("variation.finger_speed", self.finger_speed),
        ];
        for (field, [lo, hi]) in ranges {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
                return Err(ConfigError {
                    field,
                    message: format!("must be [low, high] with 0 ≤ low ≤ high, got [{lo}, {hi}]"),
                });
            }
        }
        for (field, [lo, _]) in [
            ("variation.mass", self.mass),
            ("variation.finger_speed", self.finger_speed),
        ] {
            if lo <= 0.0 {
                return Err(ConfigError {
                    field,
                    message: "the low factor must be positive".into(),
                });
            }
        }
        Ok(())
    }

    /// The physics of the trial with this seed around the nominal values; `cuboids` is the
    /// object's shape, over which the payload's position is uniform (by volume).
    pub fn draw(&self, nominal: TrialPhysics, cuboids: &[Cuboid], seed: u64) -> TrialPhysics {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(PHYSICS_STREAM);
        let mut factor = |[lo, hi]: [f64; 2]| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        let friction = nominal.friction * factor(self.friction);
        let finger_friction = nominal.finger_friction * factor(self.finger_friction);
        let mass = nominal.mass * factor(self.mass);
        let payload_mass = nominal.mass * factor(self.payload);
        let finger_speed = nominal.finger_speed * factor(self.finger_speed);
        let payload_at = uniform_point(cuboids, &mut rng);
        TrialPhysics {
            friction,
            finger_friction,
            mass,
            payload_mass,
            payload_at,
            finger_speed,
        }
    }
}

/// A point uniformly distributed over the union of the cuboids (they do not overlap).
fn uniform_point(cuboids: &[Cuboid], rng: &mut impl Rng) -> [f64; 3] {
    let volume = |c: &Cuboid| c.half.iter().product::<f64>();
    let total: f64 = cuboids.iter().map(volume).sum();
    let mut pick = rng.random_range(0.0..1.0) * total;
    let mut chosen = cuboids.last();
    for c in cuboids {
        pick -= volume(c);
        if pick <= 0.0 {
            chosen = Some(c);
            break;
        }
    }
    let Some(c) = chosen else {
        return [0.0; 3];
    };
    std::array::from_fn(|d| c.center[d] + c.half[d] * rng.random_range(-1.0..1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> TrialPhysics {
        TrialPhysics {
            friction: 0.4,
            finger_friction: 0.1,
            mass: 0.06,
            payload_mass: 0.0,
            payload_at: [0.0; 3],
            finger_speed: 0.065,
        }
    }

    fn cube() -> Vec<Cuboid> {
        vec![Cuboid {
            center: [0.0, 0.0, 0.05],
            half: [0.05, 0.02, 0.05],
        }]
    }

    #[test]
    fn draws_stay_in_their_ranges_and_repeat_for_a_seed() {
        let v = Variation::default();
        let mut frictions = Vec::new();
        for seed in 0..500 {
            let p = v.draw(nominal(), &cube(), seed);
            assert_eq!(p, v.draw(nominal(), &cube(), seed));
            assert!((0.3..=0.5).contains(&p.friction), "{p:?}");
            assert!((0.05..=0.15).contains(&p.finger_friction), "{p:?}");
            assert!((0.051..=0.069).contains(&p.mass), "{p:?}");
            assert!((0.0..=0.018).contains(&p.payload_mass), "{p:?}");
            assert!(p.payload_at[0].abs() <= 0.05 && p.payload_at[1].abs() <= 0.02);
            assert!((0.0..=0.1).contains(&p.payload_at[2]));
            frictions.push(p.friction);
        }
        // Spread over the range, not stuck at one end.
        let mean = frictions.iter().sum::<f64>() / frictions.len() as f64;
        assert!((mean - 0.4).abs() < 0.01, "mean friction {mean}");
        assert!(frictions.iter().any(|&f| f < 0.32) && frictions.iter().any(|&f| f > 0.48));
    }

    #[test]
    fn unit_ranges_give_the_nominal_physics() {
        let v = Variation {
            friction: [1.0, 1.0],
            finger_friction: [1.0, 1.0],
            mass: [1.0, 1.0],
            payload: [0.0, 0.0],
            finger_speed: [1.0, 1.0],
        };
        let p = v.draw(nominal(), &cube(), 3);
        assert_eq!(
            (
                p.friction,
                p.finger_friction,
                p.mass,
                p.payload_mass,
                p.finger_speed
            ),
            (0.4, 0.1, 0.06, 0.0, 0.065)
        );
    }

    #[test]
    fn bad_ranges_are_refused_by_name() {
        let bad = Variation {
            friction: [1.2, 0.8],
            ..Variation::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "variation.friction");
        let bad = Variation {
            finger_speed: [0.0, 1.0],
            ..Variation::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "variation.finger_speed");
        assert_eq!(Variation::default().validate(), Ok(()));
    }
}
