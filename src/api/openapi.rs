//! The OpenAPI 3.1 description served at `GET /openapi.json`, generated from the handlers'
//! `#[utoipa::path]` attributes and the body types' `ToSchema` derives.
//!
//! `crate::trial::Trial` belongs to the numeric side and carries no utoipa derive; its schema
//! is described here by mirror types (`TrialDoc`, `StepDoc`, …) that `Trial` delegates to. A
//! unit test checks the mirror lists exactly the fields serde writes, so the two cannot drift
//! apart unnoticed.
use std::borrow::Cow;

use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{RefOr, schema::Schema};
use utoipa::{Modify, OpenApi, PartialSchema, ToSchema};

use super::action_map::{ActionMap, MapRegion};
use super::error::{ErrorBody, ErrorDetail};
use super::learning::{
    ActionPoint, History, MachineView, NextAction, NextActionRequest, RegionList, RegionView,
    RetrainQueued, RetrainRequest, RewardSeries, RunView, SplitView, TransitionView,
    ValidationView,
};
use super::ops::Status;
use super::predict::{
    BehaviorProbabilities, ConceptReply, OutputProbView, StepReply, StepRequest, TrajectoryReply,
    TrajectoryRequest,
};
use super::scenes::{ModelVersionView, NewSceneBody, SceneList, SceneView};
use super::trials::{TrialCreated, TrialPage, TrialView};
use crate::trial::Trial;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "pushlearn",
        description = "Learning service for robots that learn how pushed objects behave. \
            Errors are {\"error\": {\"code\", \"message\", \"field\"}}. With configured tokens \
            every route but /healthz and /readyz needs `Authorization: Bearer TOKEN`; read \
            tokens may use GET routes only."
    ),
    paths(
        super::ops::healthz,
        super::ops::readyz,
        super::ops::metrics,
        super::ops::openapi,
        super::dashboard::index,
        super::scenes::create_scene,
        super::scenes::list_scenes,
        super::scenes::get_scene,
        super::trials::post_trial,
        super::trials::list_trials,
        super::trials::get_trial,
        super::learning::next_action,
        super::predict::predict_step,
        super::predict::predict_trajectory,
        super::predict::predict_concept,
        super::learning::regions,
        super::learning::machine,
        super::learning::history,
        super::action_map::action_map,
        super::learning::retrain,
    ),
    components(schemas(
        ErrorBody, ErrorDetail, Status, NewSceneBody, SceneView, SceneList, ModelVersionView,
        Trial, TrialCreated, TrialView, TrialPage,
        NextActionRequest, NextAction, RegionList, RegionView, SplitView, MachineView,
        TransitionView, History, RewardSeries, ActionPoint, ValidationView, RunView,
        RetrainRequest, RetrainQueued, ActionMap, MapRegion,
        StepRequest, StepReply, OutputProbView, TrajectoryRequest, TrajectoryReply,
        ConceptReply, BehaviorProbabilities,
    )),
    modifiers(&BearerAuth),
)]
pub struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

// The mirror types exist only for their schema; their fields are never read.
#[allow(dead_code)]
pub(super) mod doc {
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
}

impl PartialSchema for Trial {
    fn schema() -> RefOr<Schema> {
        doc::TrialDoc::schema()
    }
}

impl ToSchema for Trial {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("Trial")
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        <doc::TrialDoc as ToSchema>::schemas(schemas);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::{Action, Behavior, Step};

    fn properties(schema: &serde_json::Value) -> Vec<String> {
        let mut keys: Vec<String> = schema["properties"]
            .as_object()
            .expect("an object schema")
            .keys()
            .cloned()
            .collect();
        keys.sort();
        keys
    }

    #[test]
    fn trial_mirror_matches_serde() {
        let trial = Trial {
            motor_command: [0.0; 6],
            action: Some(Action {
                start_pose: 1,
                angle_deg: 90.0,
            }),
            steps: vec![Step {
                finger: [0.0; 6],
                object: [0.0; 6],
            }],
            behavior: Some(Behavior::Tilting),
            symbols: Some(vec![0.0]),
        };
        let json = serde_json::to_value(&trial).unwrap();
        let mut serde_keys: Vec<String> = json.as_object().unwrap().keys().cloned().collect();
        serde_keys.sort();
        let doc = ApiDoc::openapi();
        let schemas = serde_json::to_value(&doc.components.as_ref().unwrap().schemas).unwrap();
        assert_eq!(properties(&schemas["Trial"]), serde_keys);
        let step_keys: Vec<String> = {
            let mut k: Vec<String> = json["steps"][0]
                .as_object()
                .unwrap()
                .keys()
                .cloned()
                .collect();
            k.sort();
            k
        };
        assert_eq!(properties(&schemas["Step"]), step_keys);
        let behaviours = serde_json::to_string(&schemas["Behavior"]).unwrap();
        for b in Behavior::ALL {
            assert!(
                behaviours.contains(&format!("\"{}\"", b.as_str())),
                "{behaviours}"
            );
        }
    }
}
