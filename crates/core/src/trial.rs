//! A trial: one push as the robot performed it (thesis Def. 16: a tuple of the motor command
//! and the finger and object poses at every time step).
//!
//! This is the unit of data everywhere: the simulator writes it, the learner routes and
//! learns from it, the service stores it. Its JSON form is the body of
//! `POST /v1/scenes/{scene}/trials` and one line of `pushlearn sim` output.
//!
//! Poses are 6 numbers `[x, y, z, roll, pitch, yaw]` in metres and radians in the table frame
//! (z up, table top at z = 0), Euler angles in nalgebra's `from_euler_angles` convention
//! (DESIGN §2). Validation is here, once, so that every entry point refuses the same things.
use serde::{Deserialize, Serialize};

/// A 6-D pose or motion: position (m) then Euler angles roll, pitch, yaw (rad).
pub type Pose = [f64; 6];

/// One recorded time step of a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Finger pose a(t).
    pub finger: Pose,
    /// Object pose b(t).
    pub object: Pose,
}

/// The action of the thesis's action space that produced a trial (§6.2.1): one of the start
/// poses of the finger around the object and a push angle in the table plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Action {
    /// Index of the finger's start pose (0-based).
    pub start_pose: usize,
    /// Push direction in the table plane, degrees (the thesis: 60–120).
    pub angle_deg: f64,
}

/// The coarse behaviour of the object over a whole trial (thesis ch. 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Behavior {
    Sliding,
    Flipping,
    Tilting,
}

impl Behavior {
    pub const ALL: [Behavior; 3] = [Behavior::Sliding, Behavior::Flipping, Behavior::Tilting];

    pub fn as_str(self) -> &'static str {
        match self {
            Behavior::Sliding => "sliding",
            Behavior::Flipping => "flipping",
            Behavior::Tilting => "tilting",
        }
    }

    /// Dense index 0..3, for tables and symbol alphabets.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One push. Extra fields in the JSON are ignored (the simulator adds some), so that a line of
/// `pushlearn sim` output is a valid request body as it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Motor command m: the target pose of the finger at the end of its straight path.
    pub motor_command: Pose,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
    /// Steps t = 0..n, recorded at a fixed rate.
    pub steps: Vec<Step>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub behavior: Option<Behavior>,
    /// Per-step motion symbols (−1, 1, 0, −0.5, 0.5), when the producer labelled them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symbols: Option<Vec<f64>>,
}

/// Bounds a trial must respect to be accepted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialLimits {
    /// Fewest steps: three are needed for one transition event ⟨s(t), i(t), o(t-1), o(t), s(t+1)⟩.
    pub min_steps: usize,
    /// Most steps accepted in one trial.
    pub max_steps: usize,
}

impl Default for TrialLimits {
    fn default() -> Self {
        TrialLimits {
            min_steps: 3,
            max_steps: 2000,
        }
    }
}

/// Why a trial was refused: the offending field as a JSON path, and a sentence for a person.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct TrialError {
    pub field: String,
    pub message: String,
}

impl TrialError {
    fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        TrialError {
            field: field.into(),
            message: message.into(),
        }
    }
}

fn check_pose(field: &str, pose: &Pose) -> Result<(), TrialError> {
    match pose.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(TrialError::new(
            format!("{field}[{k}]"),
            "must be a finite number",
        )),
        None => Ok(()),
    }
}

impl Trial {
    /// Number of recorded steps (n + 1).
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Checks everything serde cannot: step counts, finiteness, consistent labels.
    pub fn validate(&self, limits: &TrialLimits) -> Result<(), TrialError> {
        check_pose("motor_command", &self.motor_command)?;
        if self.steps.len() < limits.min_steps {
            return Err(TrialError::new(
                "steps",
                format!(
                    "has {} steps, at least {} are needed",
                    self.steps.len(),
                    limits.min_steps
                ),
            ));
        }
        if self.steps.len() > limits.max_steps {
            return Err(TrialError::new(
                "steps",
                format!(
                    "has {} steps, at most {} are accepted",
                    self.steps.len(),
                    limits.max_steps
                ),
            ));
        }
        for (t, step) in self.steps.iter().enumerate() {
            check_pose(&format!("steps[{t}].finger"), &step.finger)?;
            check_pose(&format!("steps[{t}].object"), &step.object)?;
        }
        if let Some(action) = &self.action
            && !action.angle_deg.is_finite()
        {
            return Err(TrialError::new(
                "action.angle_deg",
                "must be a finite number",
            ));
        }
        if let Some(symbols) = &self.symbols {
            if symbols.len() != self.steps.len() {
                return Err(TrialError::new(
                    "symbols",
                    format!(
                        "has {} entries for {} steps",
                        symbols.len(),
                        self.steps.len()
                    ),
                ));
            }
            const ALLOWED: [f64; 5] = [-1.0, 1.0, 0.0, -0.5, 0.5];
            if let Some(t) = symbols.iter().position(|s| !ALLOWED.contains(s)) {
                return Err(TrialError::new(
                    format!("symbols[{t}]"),
                    "must be one of -1, 1, 0, -0.5, 0.5",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(n: usize) -> Trial {
        Trial {
            motor_command: [0.1, 0.0, 0.05, 0.0, 0.0, 0.0],
            action: Some(Action {
                start_pose: 3,
                angle_deg: 90.0,
            }),
            steps: (0..n)
                .map(|t| Step {
                    finger: [t as f64 * 0.01, 0.0, 0.05, 0.0, 0.0, 0.0],
                    object: [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
                })
                .collect(),
            behavior: Some(Behavior::Sliding),
            symbols: None,
        }
    }

    #[test]
    fn json_round_trip_and_extra_fields_ignored() {
        let t = trial(4);
        let json = serde_json::to_string(&t).unwrap();
        assert!(json.contains("\"behavior\":\"sliding\""));
        let back: Trial = serde_json::from_str(&json).unwrap();
        assert_eq!(back, t);
        let mut value: serde_json::Value = serde_json::from_str(&json).unwrap();
        value["extra"] = serde_json::json!(42);
        let back: Trial = serde_json::from_value(value).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn wrong_pose_length_is_refused_by_serde() {
        let bad = r#"{"motor_command":[1,2,3,4,5],"steps":[]}"#;
        assert!(serde_json::from_str::<Trial>(bad).is_err());
    }

    #[test]
    fn validation_names_the_field() {
        let limits = TrialLimits::default();
        assert_eq!(trial(4).validate(&limits), Ok(()));
        let e = trial(2).validate(&limits).unwrap_err();
        assert_eq!(e.field, "steps");
        let mut t = trial(4);
        t.steps[2].object[4] = f64::NAN;
        assert_eq!(t.validate(&limits).unwrap_err().field, "steps[2].object[4]");
        let mut t = trial(4);
        t.motor_command[0] = f64::INFINITY;
        assert_eq!(t.validate(&limits).unwrap_err().field, "motor_command[0]");
        let e = trial(limits.max_steps + 1).validate(&limits).unwrap_err();
        assert!(e.message.contains("at most"));
        let mut t = trial(4);
        t.symbols = Some(vec![0.0, 0.5, 2.0, 0.0]);
        assert_eq!(t.validate(&limits).unwrap_err().field, "symbols[2]");
        t.symbols = Some(vec![0.0]);
        assert_eq!(t.validate(&limits).unwrap_err().field, "symbols");
    }
}
