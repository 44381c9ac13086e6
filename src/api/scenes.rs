//! `POST /v1/scenes`, `GET /v1/scenes`, `GET /v1/scenes/{scene}` (DESIGN §8).
//!
//! A scene is one object and robot set-up. Its view carries the trial count, the pending
//! training work and the versions of the models published for it (empty until a learner
//! publishes one; `model_version` is then 0).
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiJson, ApiPath};
use crate::store::{NewScene, SceneRow};
use crate::training::SceneModel;

/// Body of `POST /v1/scenes`.
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewSceneBody {
    /// 1–64 characters: letters, digits, `_`, `-`, `.`; starts with a letter or digit.
    pub name: String,
    /// What is pushed, e.g. `box`, `cylinder`.
    pub object_kind: String,
    /// Free-form per-scene settings (a JSON object), kept for the learner.
    #[serde(default)]
    #[schema(value_type = Object)]
    pub settings: Option<serde_json::Value>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct ModelVersionView {
    pub region: i64,
    pub version: i64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SceneView {
    pub name: String,
    pub object_kind: String,
    #[schema(value_type = Object)]
    pub settings: serde_json::Value,
    /// Normalisation statistics fitted by the learner; null until fitted.
    #[schema(value_type = Option<Object>)]
    pub normalisation: Option<serde_json::Value>,
    pub created_ms: i64,
    /// Number of stored trials.
    pub trials: i64,
    /// Training-queue rows not yet handled.
    pub queue_pending: i64,
    /// Highest published model version over the scene's regions; 0 while none exists.
    pub model_version: i64,
    /// The published model of every region.
    pub model_versions: Vec<ModelVersionView>,
    /// Trials the published model has learnt (lags `trials` while training catches up).
    pub trials_learnt: usize,
    /// Leaf regions of the published region tree.
    pub regions: usize,
    /// States of all leaves' trajectory machines.
    pub machine_states: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SceneList {
    pub scenes: Vec<SceneView>,
}

fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    name.len() <= 64
        && chars.next().is_some_and(|c| c.is_ascii_alphanumeric())
        && chars.all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

pub(super) async fn scene_view(state: &AppState, row: SceneRow) -> Result<SceneView, ApiError> {
    let trials = state.store.trial_count(row.id).await?;
    let queue_pending = state.store.scene_queue_depth(row.id).await?;
    let models = state.models.load();
    let learner = SceneModel::of(&models, row.id).map(|m| &m.learner);
    let normalisation = match learner.and_then(|l| l.scaling()) {
        Some(s) => Some(serde_json::to_value(s).map_err(ApiError::internal)?),
        None => row.normalisation,
    };
    let versions: Vec<ModelVersionView> = models
        .versions(row.id)
        .into_iter()
        .map(|(region, version)| ModelVersionView {
            region: region.0,
            version,
        })
        .collect();
    Ok(SceneView {
        name: row.name,
        object_kind: row.object_kind,
        settings: row.settings,
        normalisation,
        created_ms: row.created_ms,
        trials,
        queue_pending,
        model_version: models.scene(row.id).map_or(0, |s| s.version),
        model_versions: versions,
        trials_learnt: learner.map_or(0, |l| l.trials_learnt()),
        regions: learner.map_or(0, |l| l.leaves().len()),
        machine_states: learner.map_or(0, |l| l.machine_states()),
    })
}

/// The scene of a path, or 404. Scene rows do not change once created, so they are cached in
/// the published snapshot: a request reads the database only for a scene it has not seen.
pub(super) async fn find_scene(state: &AppState, name: &str) -> Result<SceneRow, ApiError> {
    if let Some(row) = state.models.load().scene_row(name) {
        return Ok(SceneRow::clone(row));
    }
    let row = state
        .store
        .scene_by_name(name)
        .await?
        .ok_or_else(|| ApiError::unknown_scene(name))?;
    state.models.update(|m| m.with_scene_row(row.clone()));
    Ok(row)
}

/// `/v1/scenes` and `/v1/scenes/{scene}`.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/v1/scenes", get(list_scenes).post(create_scene))
        .route("/v1/scenes/{scene}", get(get_scene))
}

#[utoipa::path(post, path = "/v1/scenes", tag = "scenes", request_body = NewSceneBody,
    responses(
        (status = 201, description = "Created", body = SceneView),
        (status = 409, description = "Name taken", body = ErrorBody),
        (status = 422, description = "Bad body", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn create_scene(
    State(state): State<AppState>,
    ApiJson(body): ApiJson<NewSceneBody>,
) -> Result<(StatusCode, Json<SceneView>), ApiError> {
    if !valid_name(&body.name) {
        return Err(ApiError::invalid_field(
            "name",
            "scene names have 1-64 characters: letters, digits, '_', '-', '.', starting with a letter or digit",
        ));
    }
    let kind = body.object_kind.trim();
    if kind.is_empty() || kind.len() > 64 {
        return Err(ApiError::invalid_field(
            "object_kind",
            "object_kind must have 1-64 characters",
        ));
    }
    let settings = body
        .settings
        .unwrap_or_else(|| serde_json::Value::Object(Default::default()));
    if !settings.is_object() {
        return Err(ApiError::invalid_field(
            "settings",
            "settings must be a JSON object",
        ));
    }
    if let Err(message) = state.job.check_settings(&settings) {
        return Err(ApiError::invalid_field("settings", message));
    }
    let row = state
        .store
        .create_scene(&NewScene {
            name: body.name,
            object_kind: kind.to_owned(),
            settings,
        })
        .await?;
    Ok((StatusCode::CREATED, Json(scene_view(&state, row).await?)))
}

#[utoipa::path(get, path = "/v1/scenes", tag = "scenes",
    responses((status = 200, description = "Every scene", body = SceneList)),
    security(("bearer" = [])))]
pub async fn list_scenes(State(state): State<AppState>) -> Result<Json<SceneList>, ApiError> {
    let mut scenes = Vec::new();
    for row in state.store.list_scenes().await? {
        scenes.push(scene_view(&state, row).await?);
    }
    Ok(Json(SceneList { scenes }))
}

#[utoipa::path(get, path = "/v1/scenes/{scene}", tag = "scenes",
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "The scene", body = SceneView),
        (status = 404, description = "Unknown scene", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn get_scene(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
) -> Result<Json<SceneView>, ApiError> {
    let row = find_scene(&state, &scene).await?;
    Ok(Json(scene_view(&state, row).await?))
}

#[cfg(test)]
mod tests {
    use super::valid_name;

    #[test]
    fn scene_names() {
        assert!(valid_name("default"));
        assert!(valid_name("lab-2.box_a"));
        assert!(!valid_name(""));
        assert!(!valid_name("-x"));
        assert!(!valid_name("a/b"));
        assert!(!valid_name(&"a".repeat(65)));
    }
}
