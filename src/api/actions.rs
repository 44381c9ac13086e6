//! `POST /v1/scenes/{scene}/actions/next` (DESIGN §8): the next push, chosen by the active
//! learning policy (thesis Algorithm 3 line 2) from the published snapshot.
//!
//! Readings:
//! - Before any model: a uniformly random action, region 0, no reward.
//! - A scene's action space is the simulator's for its `object_kind` (`polyflap`, `box`),
//!   shaped by `settings.scene` (a `SceneConfig` subset) if given; other kinds get 422
//!   `no_action_space` (their robot chooses its own pushes, the rest of the API still works).
use axum::extract::State;
use axum::routing::post;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, OptionalJson};
use super::predict::published;
use super::scenes::find_scene;
use crate::learning::policy::{self, Mode};
use crate::sim::{ActionSpace, ObjectKind, SceneConfig};
use crate::store::SceneRow;
use crate::trial::{Action, Pose};

/// `actions/next`.
pub fn routes() -> Router<AppState> {
    Router::new().route("/v1/scenes/{scene}/actions/next", post(next_action))
}

#[derive(Clone, Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NextActionRequest {
    /// Probability of a random action (default: the learner's, 0.3, and 1 until it has learnt
    /// `policy.warmup` trials, 100); 1 is online learning.
    pub epsilon: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct NextAction {
    #[schema(value_type = super::schemas::ActionDoc)]
    pub action: Action,
    /// The finger's target pose for the action.
    #[schema(value_type = Vec<f64>)]
    pub motor_command: Pose,
    pub region: usize,
    /// `random` (exploration, probability ε) or `greedy` (the most rewarding region).
    #[schema(value_type = String)]
    pub mode: Mode,
    /// The chosen region's reward (learning progress, or normErrorL), if it has one.
    pub reward: Option<f64>,
    pub model_version: i64,
}

/// The action space of a scene, if its object is one the simulator knows.
pub fn action_space(scene: &SceneRow) -> Result<ActionSpace, ApiError> {
    let refuse = ApiError::NoActionSpace;
    let kind: ObjectKind = scene
        .object_kind
        .parse()
        .map_err(|e: String| refuse(format!("scene {:?}: {e}", scene.name)))?;
    let cfg = match scene.settings.get("scene") {
        Some(v) => serde_json::from_value::<SceneConfig>(v.clone())
            .map_err(|e| refuse(format!("scene {:?}: settings.scene: {e}", scene.name)))?,
        None => SceneConfig::default(),
    };
    Ok(ActionSpace::new(kind, &cfg))
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/actions/next", tag = "learning",
    request_body(content = Option<NextActionRequest>, description = "Optional; `{}` or no body for the defaults"),
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "The next push to perform", body = NextAction),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 422, description = "Bad epsilon, or no action space for the scene's object", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn next_action(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    OptionalJson(body): OptionalJson<NextActionRequest>,
) -> Result<Json<NextAction>, ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let space = action_space(&scene)?;
    let models = state.models.load();
    let model = published(&models, scene.id).ok();
    let learner = model.map(|(m, _)| &m.learner);
    let defaults = learner.map(|l| l.params().policy).unwrap_or_default();
    let epsilon = body
        .epsilon
        .unwrap_or_else(|| defaults.epsilon_after(learner.map_or(0, |l| l.trials_learnt())));
    if !(0.0..=1.0).contains(&epsilon) {
        return Err(ApiError::invalid_field(
            "epsilon",
            "epsilon must be between 0 and 1",
        ));
    }
    let mut rng = rand::rng();
    let candidates: Vec<Action> = (0..defaults.candidates.max(1))
        .map(|_| space.sample(&mut rng))
        .collect();
    let motors: Vec<Pose> = candidates.iter().map(|a| space.motor_command(a)).collect();
    let regions = match learner {
        Some(l) => l.route_all(&motors),
        None => vec![0; motors.len()],
    };
    let choice = policy::choose(
        &regions,
        |r, share| learner.and_then(|l| l.reward_in_share(r, Some(share))),
        epsilon,
        &mut rng,
    )
    .ok_or_else(|| ApiError::internal("no candidate actions"))?;
    Ok(Json(NextAction {
        action: candidates[choice.candidate],
        motor_command: motors[choice.candidate],
        region: choice.region,
        mode: choice.mode,
        reward: choice.reward,
        model_version: model.map_or(0, |(_, v)| v),
    }))
}
