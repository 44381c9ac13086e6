//! `POST /v1/scenes/{scene}/trials`, `GET …/trials`, `GET …/trials/{id}` (DESIGN §8).
//!
//! A trial is refused whole or stored whole: the body is parsed (serde names the failing
//! field), validated with `Trial::validate` under the configured `[trials]` limits, and only
//! then inserted — in one transaction with its idempotency key and its training-queue row.
//! The reply is sent after the commit, then the worker is poked.
//!
//! Non-finite numbers: JSON has no NaN or infinity literals (`NaN` is a 400 syntax error), and
//! serde_json (with `float_roundtrip`, so stored numbers are bit-exact) refuses numbers beyond
//! the f64 range such as `1e999` with "number out of range" (422 `invalid_field`, naming the
//! field); `Trial::validate` still checks finiteness for every other entry point.
//!
//! `region` in the reply is the leaf of the published region tree the trial's motor command
//! falls in (0, the root, before the first model). The trial may still make that region
//! split when it is learnt.
//!
//! `Idempotency-Key` (optional, 1–255 visible ASCII characters, scoped to the scene): a retry
//! with the same key and trial gets the first reply (201, same `id` and `region`, header
//! `Idempotent-Replayed: true`) and stores nothing; the same key with a different trial is
//! refused with 422 `idempotency_key_reused`.
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, ApiQuery, body_error, parse_json};
use super::scenes::find_scene;
use crate::metrics::{CodeLabels, SceneLabels};
use crate::store::{InsertOutcome, RegionKey, StoredTrial};
use crate::training::SceneModel;
use crate::trial::Trial;

pub const IDEMPOTENCY_KEY: &str = "idempotency-key";
pub const REPLAYED: &str = "idempotent-replayed";

/// Reply to a stored trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct TrialCreated {
    pub id: i64,
    /// The region the trial was routed to (0 is the root region).
    pub region: i64,
}

/// A stored trial: its id, region and arrival time, then the trial's own fields (so a
/// stored trial can be posted again as it is).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrialView {
    pub id: i64,
    pub region: i64,
    pub created_ms: i64,
    #[serde(flatten)]
    #[schema(value_type = super::schemas::TrialDoc)]
    pub trial: Trial,
}

impl From<StoredTrial> for TrialView {
    fn from(t: StoredTrial) -> TrialView {
        TrialView {
            id: t.id,
            region: t.region.0,
            created_ms: t.created_ms,
            trial: t.trial,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrialPage {
    pub trials: Vec<TrialView>,
    /// Pass as `after` for the next page; absent on the last page.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub next_after: Option<i64>,
}

#[derive(Clone, Copy, Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    /// Only trials with a larger id (default 0: from the start).
    pub after: Option<i64>,
    /// Page size, 1–1000 (default 100).
    pub limit: Option<i64>,
}

pub const DEFAULT_PAGE: i64 = 100;
pub const MAX_PAGE: i64 = 1000;

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(value) = headers.get(IDEMPOTENCY_KEY) else {
        return Ok(None);
    };
    let bad = || ApiError::InvalidHeader {
        message: "Idempotency-Key must have 1-255 visible ASCII characters".into(),
        field: "Idempotency-Key".into(),
    };
    let text = value.to_str().map_err(|_| bad())?;
    if text.is_empty() || text.len() > 255 || !text.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(bad());
    }
    Ok(Some(text.to_owned()))
}

async fn ingest(
    state: &AppState,
    scene: &str,
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    // Read here, not by an extractor, so that unreadable bodies count as refused trials too.
    let bytes = body.map_err(body_error)?;
    let scene = find_scene(state, scene).await?;
    let key = idempotency_key(headers)?;
    let trial: Trial = parse_json(&bytes)?;
    trial
        .validate(&state.config.trials.limits())
        .map_err(|e| ApiError::InvalidTrial {
            message: e.message,
            field: e.field,
        })?;
    let region = SceneModel::of(&state.models.load(), scene.id).map_or(RegionKey::ROOT, |m| {
        RegionKey::from(m.learner.tree().route(&trial.motor_command))
    });
    let outcome = state
        .store
        .insert_trial(scene.id, region, &trial, key.as_deref())
        .await?;
    let (id, region, replayed) = match outcome {
        InsertOutcome::Created { id, region } => {
            state
                .metrics
                .trials_ingested
                .get_or_create(&SceneLabels {
                    scene: scene.name.clone(),
                })
                .inc();
            state.queue.notify_one();
            (id, region, false)
        }
        InsertOutcome::Replayed { id, region } => {
            state.metrics.idempotent_replays.inc();
            (id, region, true)
        }
        InsertOutcome::KeyConflict { existing_id } => {
            return Err(ApiError::IdempotencyKeyReused { existing_id });
        }
    };
    let created = TrialCreated {
        id,
        region: region.0,
    };
    let mut response = (StatusCode::CREATED, Json(created)).into_response();
    let location = format!("/v1/scenes/{}/trials/{}", scene.name, created.id);
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    if replayed {
        response
            .headers_mut()
            .insert(REPLAYED, HeaderValue::from_static("true"));
    }
    Ok(response)
}

/// `/v1/scenes/{scene}/trials` and one trial by id.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route(
            "/v1/scenes/{scene}/trials",
            get(list_trials).post(post_trial),
        )
        .route("/v1/scenes/{scene}/trials/{id}", get(get_trial))
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/trials", tag = "trials", request_body = super::schemas::TrialDoc,
    params(
        ("scene" = String, Path, description = "Scene name"),
        ("Idempotency-Key" = Option<String>, Header,
            description = "A retry with the same key and body returns the first result"),
    ),
    responses(
        (status = 201, description = "Stored (or replayed for a known Idempotency-Key)", body = TrialCreated),
        (status = 400, description = "Malformed JSON or header", body = ErrorBody),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 413, description = "Body over the limit", body = ErrorBody),
        (status = 422, description = "Invalid trial or reused Idempotency-Key", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn post_trial(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let result = ingest(&state, &scene, &headers, body).await;
    if let Err(e) = &result
        && e.status().is_client_error()
    {
        state
            .metrics
            .trials_refused
            .get_or_create(&CodeLabels {
                code: e.code().to_owned(),
            })
            .inc();
    }
    result
}

#[utoipa::path(get, path = "/v1/scenes/{scene}/trials/{id}", tag = "trials",
    params(
        ("scene" = String, Path, description = "Scene name"),
        ("id" = i64, Path, description = "Trial id"),
    ),
    responses(
        (status = 200, description = "The trial", body = TrialView),
        (status = 404, description = "Unknown scene or trial", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn get_trial(
    State(state): State<AppState>,
    ApiPath((scene, id)): ApiPath<(String, i64)>,
) -> Result<Json<TrialView>, ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let trial = state
        .store
        .get_trial(scene.id, id)
        .await?
        .ok_or_else(|| ApiError::NotFound {
            message: format!("scene {:?} has no trial {id}", scene.name),
            field: Some("id".into()),
        })?;
    Ok(Json(trial.into()))
}

#[utoipa::path(get, path = "/v1/scenes/{scene}/trials", tag = "trials",
    params(("scene" = String, Path, description = "Scene name"), PageQuery),
    responses(
        (status = 200, description = "A page of trials in id order", body = TrialPage),
        (status = 400, description = "Bad paging parameters", body = ErrorBody),
        (status = 404, description = "Unknown scene", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn list_trials(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    ApiQuery(page): ApiQuery<PageQuery>,
) -> Result<Json<TrialPage>, ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let limit = page.limit.unwrap_or(DEFAULT_PAGE);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError::InvalidQuery {
            message: format!("limit must be between 1 and {MAX_PAGE}"),
            field: Some("limit".into()),
        });
    }
    let after = page.after.unwrap_or(0);
    let trials = state.store.list_trials(scene.id, after, limit).await?;
    let next_after = (trials.len() as i64 == limit)
        .then(|| trials.last().map(|t| t.id))
        .flatten();
    Ok(Json(TrialPage {
        trials: trials.into_iter().map(TrialView::from).collect(),
        next_after,
    }))
}
