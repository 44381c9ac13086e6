//! `POST /v1/scenes/{scene}/retrain` (DESIGN §8): queue a re-extraction of every machine, or a
//! relearning of the scene from all its stored trials, for the training worker.
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::post;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, OptionalJson};
use super::scenes::find_scene;
use crate::store::QueueReason;
use crate::store::RegionKey;

/// Retraining on request.
pub fn routes() -> Router<AppState> {
    Router::new().route("/v1/scenes/{scene}/retrain", post(retrain))
}

#[derive(Clone, Copy, Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RetrainRequest {
    /// Relearn every stored trial from scratch instead of re-extracting the machines.
    pub from_scratch: Option<bool>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RetrainQueued {
    pub queued: bool,
    /// `retrain` (re-extract every region's machines) or `rebuild` (relearn from scratch).
    pub reason: String,
    pub queue_id: i64,
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/retrain", tag = "learning",
    request_body(content = Option<RetrainRequest>, description = "Optional"),
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 202, description = "Queued for the training worker", body = RetrainQueued),
        (status = 404, description = "Unknown scene", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn retrain(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    OptionalJson(body): OptionalJson<RetrainRequest>,
) -> Result<(StatusCode, Json<RetrainQueued>), ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let reason = if body.from_scratch.unwrap_or(false) {
        QueueReason::Rebuild
    } else {
        QueueReason::Retrain
    };
    let queue_id = state
        .store
        .enqueue(scene.id, RegionKey::ROOT, reason)
        .await?;
    state.queue.notify_one();
    Ok((
        StatusCode::ACCEPTED,
        Json(RetrainQueued {
            queued: true,
            reason: reason.as_str().to_owned(),
            queue_id,
        }),
    ))
}
