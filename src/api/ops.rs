//! Operational routes: `GET /healthz` (the process answers), `GET /readyz` (migrations ran
//! and the training worker started), `GET /metrics` (Prometheus text) and `GET /openapi.json`.
use std::sync::atomic::Ordering;

use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{OpenApi, ToSchema};

use super::AppState;
use super::error::{ApiError, ErrorBody};
use crate::metrics;

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct Status {
    pub status: String,
}

/// The probes, never behind auth or rate limits.
pub fn probes() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
}

/// Prometheus metrics and the OpenAPI description.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
}

#[utoipa::path(get, path = "/healthz", tag = "ops",
    responses((status = 200, description = "The process is up", body = Status)))]
pub async fn healthz() -> Json<Status> {
    Json(Status {
        status: "ok".into(),
    })
}

#[utoipa::path(get, path = "/readyz", tag = "ops",
    responses(
        (status = 200, description = "Ready for traffic", body = Status),
        (status = 503, description = "Still starting or shutting down", body = ErrorBody),
    ))]
pub async fn readyz(State(state): State<AppState>) -> Result<Json<Status>, ApiError> {
    if state.ready.load(Ordering::Acquire) {
        Ok(Json(Status {
            status: "ready".into(),
        }))
    } else {
        Err(ApiError::NotReady)
    }
}

#[utoipa::path(get, path = "/metrics", tag = "ops",
    responses((status = 200, description = "Prometheus/OpenMetrics text", body = String,
        content_type = "application/openmetrics-text")),
    security(("bearer" = [])))]
pub async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    // The worker updates the depth as it goes; refresh it so a scrape is exact.
    let depth = state.store.queue_depth().await?;
    state.metrics.queue_depth.set(depth);
    Ok((
        [(header::CONTENT_TYPE, metrics::CONTENT_TYPE)],
        state.metrics.encode(),
    )
        .into_response())
}

#[utoipa::path(get, path = "/openapi.json", tag = "ops",
    responses((status = 200, description = "This API's OpenAPI 3.1 description", body = Object)),
    security(("bearer" = [])))]
pub async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(super::openapi::ApiDoc::openapi())
}
