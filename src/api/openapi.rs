//! The OpenAPI 3.1 description served at `GET /openapi.json`, generated from the handlers'
//! `#[utoipa::path]` attributes and the body types' `ToSchema` derives.
//!
//! The core's types (`Trial`, `Step`, …) are described by the mirror types of `schemas`; a unit
//! test here checks the mirrors list exactly the fields serde writes, so the two cannot drift
//! apart unnoticed.
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use super::action_map::{ActionMap, MapRegion};
use super::actions::{NextAction, NextActionRequest};
use super::error::{ErrorBody, ErrorDetail};
use super::history::{ActionPoint, History, RewardSeries, RunView, ValidationView};
use super::ops::Status;
use super::predict::{
    BehaviorProbabilities, ConceptReply, OutputProbView, StepReply, StepRequest, TrajectoryReply,
    TrajectoryRequest,
};
use super::regions::{MachineView, RegionList, RegionView, SplitView, TransitionView};
use super::retrain::{RetrainQueued, RetrainRequest};
use super::scenes::{ModelVersionView, NewSceneBody, SceneList, SceneView};
use super::schemas::TrialDoc;
use super::trials::{TrialCreated, TrialPage, TrialView};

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
        super::actions::next_action,
        super::predict::predict_step,
        super::predict::predict_trajectory,
        super::predict::predict_concept,
        super::regions::regions,
        super::regions::machine,
        super::history::history,
        super::action_map::action_map,
        super::retrain::retrain,
    ),
    components(schemas(
        ErrorBody, ErrorDetail, Status, NewSceneBody, SceneView, SceneList, ModelVersionView,
        TrialDoc, TrialCreated, TrialView, TrialPage,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::{Action, Behavior, Step, Trial};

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
