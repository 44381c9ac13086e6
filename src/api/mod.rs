//! The HTTP API (axum): routes, the shared `AppState`, and the layers every request passes
//! through — request metrics, JSON-shaped errors, the request timeout, the body-size limit
//! and bearer-token auth (DESIGN §8).
//!
//! Layer order, outermost first: tracing → metrics (sees the final status and latency per
//! route template) → `json_errors` (any error a lower layer produced without a JSON body is
//! rewritten to `{"error": …}`) → rate limit (`limits`) → timeout → body limit → routing →
//! auth (only on matched protected routes) → handler.
//!
//! Auth (`auth`): with `[[auth.tokens]]` configured, every route except the probes and the
//! dashboard's static files needs a bearer token.
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Body;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::http::header;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};

use crate::config::Config;
use crate::metrics::Metrics;
use crate::store::Store;
use crate::training::{Models, QueueNotifier, Snapshot, TrainingJob};

pub mod action_map;
pub mod actions;
pub mod auth;
pub mod dashboard;
pub mod error;
pub mod extractors;
pub mod history;
pub mod limits;
pub mod openapi;
pub mod ops;
pub mod predict;
pub mod regions;
pub mod retrain;
pub mod scenes;
pub mod schemas;
pub mod trials;

use error::ApiError;

/// What every handler can reach. Cheap to clone (all shared behind `Arc`s or pools).
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub config: Arc<Config>,
    pub metrics: Arc<Metrics>,
    /// The published models; handlers read them lock-free.
    pub models: Arc<Snapshot<Models>>,
    /// Poked after a commit that created training work.
    pub queue: QueueNotifier,
    /// True once migrations ran and the worker started; false again while shutting down.
    pub ready: Arc<AtomicBool>,
    /// The training job, asked whether a new scene's settings are ones it can train with.
    pub job: Arc<dyn TrainingJob>,
}

/// The full router with its layers.
pub fn router(state: AppState) -> Router {
    let protected = Router::new()
        .merge(scenes::routes())
        .merge(trials::routes())
        .merge(actions::routes())
        .merge(regions::routes())
        .merge(history::routes())
        .merge(action_map::routes())
        .merge(retrain::routes())
        .merge(predict::routes())
        .merge(ops::routes())
        .route_layer(middleware::from_fn_with_state(state.clone(), auth::auth));
    Router::new()
        .merge(ops::probes())
        .merge(dashboard::routes())
        .merge(protected)
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(state.config.server.body_limit_bytes))
        .layer(middleware::from_fn_with_state(state.clone(), timeout))
        .layer(middleware::from_fn_with_state(
            limits::RateLimits::new(state.config.clone()),
            limits::rate_limit,
        ))
        .layer(middleware::from_fn(json_errors))
        .layer(middleware::from_fn_with_state(state.clone(), track))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}

async fn not_found() -> ApiError {
    ApiError::not_found("no such route")
}

async fn timeout(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let limit = Duration::from_millis(state.config.server.request_timeout_ms);
    match tokio::time::timeout(limit, next.run(request)).await {
        Ok(response) => response,
        // Dropping the handler future rolls back any open transaction: nothing is stored.
        Err(_) => ApiError::Timeout {
            limit_ms: limit.as_millis(),
        }
        .into_response(),
    }
}

/// Rewrites error responses that some layer produced without a JSON body.
async fn json_errors(request: Request, next: Next) -> Response {
    let response = next.run(request).await;
    let status = response.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return response;
    }
    let (parts, body) = response.into_parts();
    let text = axum::body::to_bytes(body, 4096)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_owned())
        .unwrap_or_default();
    let message = if text.is_empty() {
        status
            .canonical_reason()
            .unwrap_or("request refused")
            .to_owned()
    } else {
        text
    };
    let mut rewritten = ApiError::Layer { status, message }.into_response();
    // Keep headers such as `Allow` on a 405.
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            rewritten.headers_mut().insert(name.clone(), value.clone());
        }
    }
    rewritten
}

async fn track(State(state): State<AppState>, request: Request<Body>, next: Next) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_owned())
        .unwrap_or_else(|| "unmatched".to_owned());
    let method = request.method().as_str().to_owned();
    let started = Instant::now();
    let response = next.run(request).await;
    state.metrics.observe_request(
        &method,
        &route,
        response.status().as_u16(),
        started.elapsed().as_secs_f64(),
    );
    response
}
