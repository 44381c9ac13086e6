//! Schemas of the core's types for the OpenAPI description.
//!
//! `crate::trial::Trial` and its parts belong to the numeric core (another crate), which carries
//! no utoipa derive; these mirror types describe them and name themselves `Trial`, `Step`, …
//! Routes name them where a body or field is one of the core's types (`request_body = TrialDoc`,
//! `#[schema(value_type = StepDoc)]`); `openapi::tests` checks they match what serde writes.
// The mirror types exist only for their schema; their fields are never read.
#![allow(dead_code)]
use utoipa::ToSchema;

/// One push (thesis Def. 16). Extra fields are ignored.
#[derive(ToSchema)]
#[schema(as = Trial)]
pub struct TrialDoc {
    /// Motor command m: the finger's target pose [x, y, z, roll, pitch, yaw] (m, rad).
    #[schema(value_type = Vec<f64>, min_items = 6, max_items = 6)]
    pub motor_command: [f64; 6],
    pub action: Option<ActionDoc>,
    /// Steps t = 0..n (at least `trials.min_steps`, at most `trials.max_steps`).
    pub steps: Vec<StepDoc>,
    pub behavior: Option<BehaviorDoc>,
    /// Per-step motion symbols, each one of -1, 1, 0, -0.5, 0.5; one per step.
    pub symbols: Option<Vec<f64>>,
}

/// One time step: finger pose a(t) and object pose b(t).
#[derive(ToSchema)]
#[schema(as = Step)]
pub struct StepDoc {
    #[schema(value_type = Vec<f64>, min_items = 6, max_items = 6)]
    pub finger: [f64; 6],
    #[schema(value_type = Vec<f64>, min_items = 6, max_items = 6)]
    pub object: [f64; 6],
}

/// The action of the action space that produced the trial.
#[derive(ToSchema)]
#[schema(as = Action)]
pub struct ActionDoc {
    pub start_pose: usize,
    pub angle_deg: f64,
}

/// The coarse behaviour of the object over the trial.
#[derive(ToSchema)]
#[schema(as = Behavior)]
#[allow(clippy::enum_variant_names)]
pub enum BehaviorDoc {
    #[schema(rename = "sliding")]
    Sliding,
    #[schema(rename = "flipping")]
    Flipping,
    #[schema(rename = "tilting")]
    Tilting,
}
