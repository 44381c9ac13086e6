//! `POST /v1/scenes/{scene}/predict/{step,trajectory,concept}` (DESIGN §8): thin wrappers over
//! the learner's predictions (thesis Eqs. 33–38), read from the published snapshot without a
//! lock or a database round trip, so training never blocks them.
//!
//! Refusals: 503 `no_model` while the scene has no model or the motor command's region has no
//! machine yet (with `Retry-After`); 422 `invalid_field` for bodies the learner refuses
//! (non-finite numbers, too few steps), naming the field.
//!
//! `next_finger`, a(t+1), feeds the finger's step a(t+1) − a(t) to the local maps; without it
//! the finger's last step is repeated.
use std::sync::Arc;

use axum::extract::State;
use axum::routing::post;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiJson, ApiPath};
use super::scenes::find_scene;
use crate::store::SceneId;
use crate::training::{Models, SceneModel};

use crate::trial::{Behavior, Pose, Step};

#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    #[schema(value_type = Vec<f64>, min_items = 6, max_items = 6)]
    pub motor_command: Pose,
    /// The observed steps 0..=t (at least two).
    #[schema(value_type = Vec<super::schemas::StepDoc>)]
    pub steps: Vec<Step>,
    /// The finger pose at t+1, if the controller knows it (else its last step is repeated).
    #[schema(value_type = Option<Vec<f64>>)]
    pub next_finger: Option<Pose>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct OutputProbView {
    pub symbol: usize,
    /// The symbol's motion o (physical units).
    #[schema(value_type = Vec<f64>)]
    pub motion: Pose,
    pub p: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct StepReply {
    /// Predicted object pose b̂(t+1).
    #[schema(value_type = Vec<f64>)]
    pub object: Pose,
    pub output_distribution: Vec<OutputProbView>,
    /// Entropy (bits) of the output distribution.
    pub entropy: f64,
    pub region: usize,
    pub model_version: i64,
    /// The machine's state distribution vanished and was re-placed by the nearest state.
    pub reanchored: bool,
}

#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryRequest {
    #[schema(value_type = Vec<f64>, min_items = 6, max_items = 6)]
    pub motor_command: Pose,
    /// Object pose b(0).
    #[schema(value_type = Vec<f64>, min_items = 6, max_items = 6)]
    pub initial_object: Pose,
    /// Finger poses a(0..=n).
    #[schema(value_type = Vec<Vec<f64>>)]
    pub finger: Vec<Pose>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct TrajectoryReply {
    /// b̂(0..=n): the initial pose, then one prediction per finger pose after the first (a pose
    /// at rest near one the trials came to rest in lies on it: `local_maps.rest_snap`).
    #[schema(value_type = Vec<Vec<f64>>)]
    pub objects: Vec<Pose>,
    pub entropy: Vec<f64>,
    /// The region whose rollout answered: the command's own, or a leaf across one of its last
    /// cuts when the neighbours' rollouts outvoted it (`local_maps.rollout_cuts`).
    pub region: usize,
    pub model_version: i64,
    /// Steps at which the prediction was re-anchored.
    pub reanchored: usize,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct BehaviorProbabilities {
    pub sliding: f64,
    pub flipping: f64,
    pub tilting: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ConceptReply {
    #[schema(value_type = super::schemas::BehaviorDoc)]
    pub behavior: Behavior,
    pub probabilities: BehaviorProbabilities,
    /// Most probable motion symbol per predicted step (−1, 1, 0, −0.5, 0.5).
    pub symbols: Vec<f64>,
    /// Most probable combined symbol (0..15: behaviour × motion) per predicted step.
    pub concepts: Vec<usize>,
    pub region: usize,
    pub model_version: i64,
}

/// The scene's published model and its version, or 503.
pub(super) fn published(
    models: &Arc<Models>,
    scene_id: SceneId,
) -> Result<(&SceneModel, i64), ApiError> {
    match models.scene(scene_id) {
        Some(s) => Ok((s.model.as_ref(), s.version)),
        None => Err(ApiError::NoModel(
            "the scene has no model yet: post trials and wait for training".into(),
        )),
    }
}

/// `/v1/scenes/{scene}/predict/{step,trajectory,concept}`.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/v1/scenes/{scene}/predict/step", post(predict_step))
        .route(
            "/v1/scenes/{scene}/predict/trajectory",
            post(predict_trajectory),
        )
        .route("/v1/scenes/{scene}/predict/concept", post(predict_concept))
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/predict/step", tag = "predict",
    request_body = StepRequest,
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "The object pose one step after the last observed one", body = StepReply),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 422, description = "Invalid body", body = ErrorBody),
        (status = 503, description = "No model yet for this scene or region", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn predict_step(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    ApiJson(body): ApiJson<StepRequest>,
) -> Result<Json<StepReply>, ApiError> {
    check_length(&state, body.steps.len(), "steps")?;
    let scene = find_scene(&state, &scene).await?;
    let models = state.models.load();
    let (model, version) = published(&models, scene.id)?;
    let f = model.learner.predict_step_next(
        &body.motor_command,
        &body.steps,
        body.next_finger.as_ref(),
    )?;
    Ok(Json(StepReply {
        object: f.object,
        output_distribution: f
            .outputs
            .into_iter()
            .map(|o| OutputProbView {
                symbol: o.symbol,
                motion: o.motion,
                p: o.p,
            })
            .collect(),
        entropy: f.entropy,
        region: f.region,
        model_version: version,
        reanchored: f.reanchored,
    }))
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/predict/trajectory", tag = "predict",
    request_body = TrajectoryRequest,
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "The object's trajectory along the finger path (Eq. 38)", body = TrajectoryReply),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 422, description = "Invalid body", body = ErrorBody),
        (status = 503, description = "No model yet for this scene or region", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn predict_trajectory(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    ApiJson(body): ApiJson<TrajectoryRequest>,
) -> Result<Json<TrajectoryReply>, ApiError> {
    check_length(&state, body.finger.len(), "finger")?;
    let scene = find_scene(&state, &scene).await?;
    let models = state.models.load();
    let (model, version) = published(&models, scene.id)?;
    let f = model.learner.predict_trajectory(
        &body.motor_command,
        &body.initial_object,
        &body.finger,
    )?;
    Ok(Json(TrajectoryReply {
        objects: f.objects,
        entropy: f.entropy,
        region: f.region,
        model_version: version,
        reanchored: f.reanchored,
    }))
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/predict/concept", tag = "predict",
    request_body = TrajectoryRequest,
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "Behaviour probabilities and per-step symbols", body = ConceptReply),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 422, description = "Invalid body", body = ErrorBody),
        (status = 503, description = "No model yet for this scene or region", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn predict_concept(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    ApiJson(body): ApiJson<TrajectoryRequest>,
) -> Result<Json<ConceptReply>, ApiError> {
    check_length(&state, body.finger.len(), "finger")?;
    let scene = find_scene(&state, &scene).await?;
    let models = state.models.load();
    let (model, version) = published(&models, scene.id)?;
    let f =
        model
            .learner
            .predict_concept(&body.motor_command, &body.initial_object, &body.finger)?;
    let [sliding, flipping, tilting] = f.probabilities;
    Ok(Json(ConceptReply {
        behavior: f.behavior,
        probabilities: BehaviorProbabilities {
            sliding,
            flipping,
            tilting,
        },
        symbols: f.symbols,
        concepts: f.concepts,
        region: f.region,
        model_version: version,
    }))
}

/// Histories and finger paths are bounded like a trial, so one request cannot hold a
/// runtime thread for long.
fn check_length(state: &AppState, n: usize, field: &str) -> Result<(), ApiError> {
    let max = state.config.trials.limits().max_steps;
    if n < 2 || n > max {
        return Err(ApiError::invalid_field(
            field,
            format!("{field} must hold 2 to {max} entries, got {n}"),
        ));
    }
    Ok(())
}
