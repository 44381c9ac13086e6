//! The pushing scene's configuration: objects, materials, timing, action-space layout
//! (thesis ch. 3 and §6.2.1; DESIGN §7).
//!
//! Frames: the table frame O has z up and the table top at z = 0. Each object's body frame
//! sits on the table at rest, so its initial pose b(0) is the zero pose (the thesis keeps p0
//! fixed for all experiments). The finger approaches from +y and pushes towards −y.
//!
//! **Polyflap** (thesis Fig. 14, a sheet folded once at 90°): a *wall* plate standing in the
//! x–z plane (y ∈ [−t, 0], z ∈ [0, H]) and a *base* plate lying on the table behind it
//! (y ∈ [0, L], z ∈ [0, t]), joined at the fold, which is the body's x axis; one compound
//! collider of two cuboids. The finger starts above the base plate and pushes the wall's inner
//! face outwards (−y). Why this shape and these numbers (W = 10 cm, H = 10 cm, L = 8 cm,
//! t = 4 mm, 60 g, μ = 0.4 with the table, 0.1 with the finger):
//! - Pushed at height h with force F, the polyflap pivots on the wall's outer bottom edge when
//!   F·h exceeds m·g·c (c ≈ 2.1 cm: the centre of mass lies over the base, behind the pivot)
//!   before F reaches the sliding friction μ·m·g, i.e. when h > c/μ ≈ 5 cm. Below, it slides
//!   (start heights 0.15 and 0.35 of H: a third of the start poses).
//! - Tipped, its centre of mass passes over the pivot after ≈ 36° of rotation (the balance
//!   point). The finger (radius r = 1 cm) keeps pushing the wall until its top edge has
//!   dropped under the finger's centre, at φ = acos((h − r)/H), then rides over the edge. At
//!   0.55 and 0.75 of H that is 63° and 49°, past the balance point: the polyflap flips over
//!   onto the wall, ending 90° from where it started. At 0.95 and 1.0 of H it is 32° and 26°,
//!   short of it: the polyflap falls back onto its base (tilting).
//! - The finger moves slowly (6.5 cm/s): at 10 cm/s the wall's angular momentum carries it over
//!   the balance point even from the top, and tilting all but disappears (measured: < 2%).
//!   Its 10 cm path takes it well past the wall's top edge, so that a tilted polyflap is not
//!   left leaning on a finger that stopped too early.
//! - Measured over 500 random trials (seed 7): 33% sliding, 34% flipping, 33% tilting; the
//!   lateral offset and the angle hardly matter except at 0.95 of H, where a few oblique
//!   pushes flip.
//! - Plates 4 mm thick (stiff card) keep thin-plate contacts robust at the time step below;
//!   60 g is a sheet of that card. The mass hardly matters (the kinematic finger imposes its
//!   motion): the friction ratio and the geometry decide. A base shorter than the wall gives
//!   a lower balance point than the 45° of equal plates, so that flips happen at mid height.
//! - The fold is along the body x axis so that flipping is a roll of ±90°, far from the
//!   Euler-angle gimbal lock at pitch ±90°.
//!
//! **Box** (the thesis's tea box): 9 × 5 × 14 cm (x, y, z), 100 g, standing upright, origin at
//! the centre of its bottom face. It tips about its far bottom edge when h > (5 cm/2)/μ ≈ 6 cm,
//! so low pushes slide it and high ones tip it over onto its back (balance point ≈ 20°).
//!
//! **Timing**: a 120 Hz physics step (rapier's default 60 Hz lets a falling plate reach
//! further into the table; at 120 Hz the deepest penetration measured over 500 trials is
//! ≈ 0.15 mm); poses are recorded at 24 Hz (a tracker's frame rate, thesis ch. 3: 25–50 Hz; 24 divides
//! the physics rate) while the finger moves 10 cm at 6.5 cm/s (1.54 s, 37 steps), then until the object rests (0.1 s below
//! 5 mm/s and 0.1 rad/s) or at most 1.5 s more: trials have 40–52 steps,
//! about the ~40 a learner is sized for.
//!
//! **Variation**: [`SceneConfig::default`] is that fixed scene; [`SceneConfig::varied`] (the
//! commands' default, [`Physics`]) draws friction, mass, payload, finger speed and the start
//! pose per trial, so that pushes near the slide/flip/tilt boundaries have uncertain outcomes
//! ([`super::variation`]).
use serde::{Deserialize, Serialize};

use super::variation::Variation;
use crate::features::LabelThresholds;

/// The object on the table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectKind {
    Polyflap,
    Box,
}

impl ObjectKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectKind::Polyflap => "polyflap",
            ObjectKind::Box => "box",
        }
    }
}

impl std::str::FromStr for ObjectKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "polyflap" => Ok(ObjectKind::Polyflap),
            "box" => Ok(ObjectKind::Box),
            other => Err(format!(
                "unknown object {other:?}: expected \"polyflap\" or \"box\""
            )),
        }
    }
}

/// Polyflap dimensions (m); see the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolyflapShape {
    /// Along the fold (x).
    pub width: f64,
    /// Standing plate's height (z).
    pub wall_height: f64,
    /// Lying plate's length (y).
    pub base_length: f64,
    /// Plate thickness.
    pub thickness: f64,
    /// kg.
    pub mass: f64,
}

/// The tea box (m, kg).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxShape {
    /// Full extents along x (facing the finger), y (push direction) and z (up).
    pub size: [f64; 3],
    pub mass: f64,
}

/// Everything the scene is made of, with the defaults explained in the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    pub polyflap: PolyflapShape,
    pub tea_box: BoxShape,
    /// Friction coefficient of object and table (their contact uses it).
    pub friction: f64,
    /// Friction between finger and object (a smooth fingertip; the smaller value wins).
    pub finger_friction: f64,
    /// Finger sphere radius (m).
    pub finger_radius: f64,
    /// Finger speed along its straight path (m/s).
    pub finger_speed: f64,
    /// Length of the finger's path from its start pose to the motor command (m).
    pub push_length: f64,
    /// Horizontal gap between the finger's surface and the object at the start (m).
    pub start_gap: f64,
    /// Start heights of the finger's centre, as fractions of the object's height.
    pub start_heights: Vec<f64>,
    /// Lateral (x) offsets of the start poses, as fractions of the object's width.
    pub start_offsets: Vec<f64>,
    /// Push angles in the table plane (degrees); 90° is straight at the object.
    pub angle_min_deg: f64,
    pub angle_max_deg: f64,
    /// Physics time step (s).
    pub dt: f64,
    /// Pose recording rate (Hz); 1/(record_hz·dt) must be a whole number of physics steps.
    pub record_hz: f64,
    /// The object rests when its speed stays below these for `rest_time` (m/s, rad/s, s).
    pub rest_speed: f64,
    pub rest_angular_speed: f64,
    pub rest_time: f64,
    /// Longest recording after the finger stopped (s), should the object never rest.
    pub max_settle_time: f64,
    /// Standard deviation (m) of a random shift of the object's start pose drawn from the
    /// trial's seed (its yaw gets 10 rad per metre of it: 1 mm with 0.57°). 0 (the default) keeps p0 fixed, as the thesis did.
    pub start_jitter: f64,
    /// Behaviour-label thresholds applied to the recorded trial.
    pub labels: LabelThresholds,
    /// Physical variation drawn per trial (see [`super::variation`]); absent (the default of
    /// this type, the thesis's scene) keeps every trial's physics at the values above.
    pub variation: Option<Variation>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            polyflap: PolyflapShape {
                width: 0.10,
                wall_height: 0.10,
                base_length: 0.08,
                thickness: 0.004,
                mass: 0.06,
            },
            tea_box: BoxShape {
                size: [0.09, 0.05, 0.14],
                mass: 0.10,
            },
            friction: 0.4,
            finger_friction: 0.1,
            finger_radius: 0.01,
            finger_speed: 0.065,
            push_length: 0.1,
            start_gap: 0.01,
            start_heights: vec![0.15, 0.35, 0.55, 0.75, 0.95, 1.0],
            start_offsets: vec![-0.2, 0.0, 0.2],
            angle_min_deg: 60.0,
            angle_max_deg: 120.0,
            dt: 1.0 / 120.0,
            record_hz: 24.0,
            rest_speed: 0.005,
            rest_angular_speed: 0.1,
            rest_time: 0.1,
            max_settle_time: 1.5,
            start_jitter: 0.0,
            labels: LabelThresholds::default(),
            variation: None,
        }
    }
}

/// Which scene the commands simulate: `varied` (the default of `sim`, `robot`, `demo` and the
/// experiments) draws friction, mass, payload, finger speed and start pose per trial; `fixed` is
/// the thesis's scene, where the start pose alone decides the behaviour.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Physics {
    #[default]
    Varied,
    Fixed,
}

impl std::str::FromStr for Physics {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "varied" => Ok(Physics::Varied),
            "fixed" => Ok(Physics::Fixed),
            other => Err(format!(
                "unknown scene {other:?}: expected \"varied\" or \"fixed\""
            )),
        }
    }
}

impl Physics {
    pub fn as_str(self) -> &'static str {
        match self {
            Physics::Varied => "varied",
            Physics::Fixed => "fixed",
        }
    }

    pub fn config(self) -> SceneConfig {
        match self {
            Physics::Varied => SceneConfig::varied(),
            Physics::Fixed => SceneConfig::default(),
        }
    }
}

impl SceneConfig {
    /// The scene with physical variation per trial: [`Variation`]'s default ranges and a start
    /// pose jittered by 2 mm (and ~1° of yaw).
    pub fn varied() -> Self {
        SceneConfig {
            start_jitter: 0.002,
            variation: Some(Variation::default()),
            ..SceneConfig::default()
        }
    }
}

/// Why a scene configuration cannot be simulated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("scene configuration: {field}: {message}")]
pub struct ConfigError {
    pub field: &'static str,
    pub message: String,
}

impl SceneConfig {
    /// Checks the values a simulation relies on.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("polyflap.width", self.polyflap.width),
            ("polyflap.wall_height", self.polyflap.wall_height),
            ("polyflap.base_length", self.polyflap.base_length),
            ("polyflap.thickness", self.polyflap.thickness),
            ("polyflap.mass", self.polyflap.mass),
            ("tea_box.size[0]", self.tea_box.size[0]),
            ("tea_box.size[1]", self.tea_box.size[1]),
            ("tea_box.size[2]", self.tea_box.size[2]),
            ("tea_box.mass", self.tea_box.mass),
            ("finger_radius", self.finger_radius),
            ("finger_speed", self.finger_speed),
            ("push_length", self.push_length),
            ("dt", self.dt),
            ("record_hz", self.record_hz),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError {
                    field,
                    message: format!("must be a positive number, got {v}"),
                });
            }
        }
        let non_negative = [
            ("friction", self.friction),
            ("finger_friction", self.finger_friction),
            ("start_gap", self.start_gap),
            ("rest_speed", self.rest_speed),
            ("rest_angular_speed", self.rest_angular_speed),
            ("rest_time", self.rest_time),
            ("max_settle_time", self.max_settle_time),
            ("start_jitter", self.start_jitter),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError {
                    field,
                    message: format!("must be a non-negative number, got {v}"),
                });
            }
        }
        if self.start_heights.is_empty() || self.start_offsets.is_empty() {
            return Err(ConfigError {
                field: "start_heights",
                message: "start_heights and start_offsets need at least one value each".into(),
            });
        }
        if self
            .start_heights
            .iter()
            .chain(&self.start_offsets)
            .any(|v| !v.is_finite())
        {
            return Err(ConfigError {
                field: "start_heights",
                message: "start heights and offsets must be finite".into(),
            });
        }
        if !(self.angle_min_deg.is_finite()
            && self.angle_max_deg.is_finite()
            && self.angle_min_deg <= self.angle_max_deg)
        {
            return Err(ConfigError {
                field: "angle_min_deg",
                message: "angle_min_deg must be finite and at most angle_max_deg".into(),
            });
        }
        if let Some(v) = &self.variation {
            v.validate()?;
        }
        let ratio = 1.0 / (self.record_hz * self.dt);
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 {
            return Err(ConfigError {
                field: "record_hz",
                message: format!(
                    "1/(record_hz·dt) = {ratio} must be a whole number of physics steps"
                ),
            });
        }
        Ok(())
    }

    /// This configuration with the fields of `overrides` (a JSON object, any subset of the
    /// fields; nested objects merge field by field, `"variation": null` fixes the physics), so
    /// that a file that sets one field keeps the rest of the chosen [`Physics`].
    pub fn with_overrides(&self, overrides: serde_json::Value) -> serde_json::Result<Self> {
        fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
            match (base, over) {
                (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
                    for (k, v) in o {
                        match b.get_mut(&k) {
                            Some(slot) if !v.is_null() => merge(slot, v),
                            _ => {
                                b.insert(k, v);
                            }
                        }
                    }
                }
                (slot, v) => *slot = v,
            }
        }
        let mut value = serde_json::to_value(self)?;
        merge(&mut value, overrides);
        serde_json::from_value(value)
    }

    /// Physics steps per recorded step.
    pub fn steps_per_record(&self) -> usize {
        (1.0 / (self.record_hz * self.dt)).round().max(1.0) as usize
    }
}

/// An axis-aligned cuboid in the object's body frame (centre and half extents, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cuboid {
    pub center: [f64; 3],
    pub half: [f64; 3],
}

impl Cuboid {
    /// The 8 corners in the body frame.
    pub fn corners(&self) -> [[f64; 3]; 8] {
        let mut out = [[0.0; 3]; 8];
        for (k, c) in out.iter_mut().enumerate() {
            for (d, v) in c.iter_mut().enumerate() {
                let sign = if (k >> d) & 1 == 1 { 1.0 } else { -1.0 };
                *v = self.center[d] + sign * self.half[d];
            }
        }
        out
    }
}

/// The object's shape as cuboids in its body frame (one for the box, two for the polyflap).
pub fn object_cuboids(kind: ObjectKind, cfg: &SceneConfig) -> Vec<Cuboid> {
    match kind {
        ObjectKind::Polyflap => {
            let p = &cfg.polyflap;
            let t = p.thickness;
            vec![
                Cuboid {
                    center: [0.0, -t / 2.0, p.wall_height / 2.0],
                    half: [p.width / 2.0, t / 2.0, p.wall_height / 2.0],
                },
                Cuboid {
                    center: [0.0, p.base_length / 2.0, t / 2.0],
                    half: [p.width / 2.0, p.base_length / 2.0, t / 2.0],
                },
            ]
        }
        ObjectKind::Box => {
            let s = cfg.tea_box.size;
            vec![Cuboid {
                center: [0.0, 0.0, s[2] / 2.0],
                half: [s[0] / 2.0, s[1] / 2.0, s[2] / 2.0],
            }]
        }
    }
}

/// Mass of the object (kg).
pub fn object_mass(kind: ObjectKind, cfg: &SceneConfig) -> f64 {
    match kind {
        ObjectKind::Polyflap => cfg.polyflap.mass,
        ObjectKind::Box => cfg.tea_box.mass,
    }
}

/// Width (x), height (z) and the y of the face the finger pushes, in the body frame at rest.
pub fn object_extent(kind: ObjectKind, cfg: &SceneConfig) -> (f64, f64, f64) {
    match kind {
        ObjectKind::Polyflap => (cfg.polyflap.width, cfg.polyflap.wall_height, 0.0),
        ObjectKind::Box => (
            cfg.tea_box.size[0],
            cfg.tea_box.size[2],
            cfg.tea_box.size[1] / 2.0,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_checked() {
        let cfg = SceneConfig::default();
        assert_eq!(cfg.validate(), Ok(()));
        assert_eq!(cfg.steps_per_record(), 5);
        let bad = SceneConfig {
            record_hz: 70.0,
            ..SceneConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "record_hz");
        let bad = SceneConfig {
            dt: f64::NAN,
            ..SceneConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "dt");
        let json = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<SceneConfig>(&json).unwrap(), cfg);
        // Partial configs fill in the defaults.
        let partial: SceneConfig = serde_json::from_str(r#"{"friction": 0.3}"#).unwrap();
        assert_eq!(partial.friction, 0.3);
        assert_eq!(partial.dt, cfg.dt);
        assert!(serde_json::from_str::<SceneConfig>(r#"{"frction": 0.3}"#).is_err());
    }

    #[test]
    fn overrides_keep_the_rest_of_the_preset() {
        let varied = SceneConfig::varied();
        let c = varied
            .with_overrides(serde_json::json!({"friction": 0.3, "variation": {"mass": [1.0, 1.0]}}))
            .unwrap();
        assert_eq!(c.friction, 0.3);
        let v = c.variation.unwrap();
        assert_eq!(v.mass, [1.0, 1.0]);
        assert_eq!(v.friction, Variation::default().friction);
        assert_eq!(c.start_jitter, varied.start_jitter);
        let fixed = varied
            .with_overrides(serde_json::json!({"variation": null}))
            .unwrap();
        assert_eq!(fixed.variation, None);
        assert!(
            varied
                .with_overrides(serde_json::json!({"frction": 1}))
                .is_err()
        );
        assert_eq!(Physics::Fixed.config(), SceneConfig::default());
        assert_eq!("varied".parse::<Physics>(), Ok(Physics::Varied));
        assert!("wobbly".parse::<Physics>().is_err());
    }

    #[test]
    fn polyflap_rests_on_the_table_with_the_fold_on_x() {
        let cfg = SceneConfig::default();
        let c = object_cuboids(ObjectKind::Polyflap, &cfg);
        let min_z = c
            .iter()
            .flat_map(|c| c.corners())
            .map(|p| p[2])
            .fold(f64::INFINITY, f64::min);
        assert_eq!(min_z, 0.0);
        // Wall behind y = 0, base in front, both spanning the width.
        assert!(c[0].corners().iter().all(|p| p[1] <= 0.0));
        assert!(c[1].corners().iter().all(|p| p[1] >= 0.0));
        assert_eq!(c[0].half[0], c[1].half[0]);
    }
}
