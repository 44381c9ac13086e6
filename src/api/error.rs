//! The one place where errors become HTTP responses: `{"error": {"code", "message", "field"}}`.
//!
//! Codes and statuses:
//! | status | code | when |
//! | --- | --- | --- |
//! | 400 | `invalid_json` | the body is not JSON (syntax, truncated, nested too deep) |
//! | 400 | `invalid_path`, `invalid_query`, `invalid_header` | a path id, query or header is malformed |
//! | 401 | `unauthorized` | tokens are configured and the bearer token is missing or unknown |
//! | 403 | `forbidden` | a `read` token on a write route |
//! | 404 | `not_found` | unknown scene, trial or route |
//! | 405 | `method_not_allowed` | |
//! | 409 | `scene_exists` | `POST /v1/scenes` with a taken name |
//! | 413 | `payload_too_large` | body over `server.body_limit_bytes` |
//! | 422 | `invalid_field` | JSON of the wrong shape: wrong length, non-number, unknown field |
//! | 422 | `invalid_trial` | a trial that parses but fails `Trial::validate` (NaN/inf, step counts, …) |
//! | 422 | `idempotency_key_reused` | the `Idempotency-Key` was used before with a different trial |
//! | 422 | `no_action_space` | `actions/next` on a scene whose object kind has no known action space |
//! | 503 | `no_model` | a prediction or machine while the scene or region has no model yet (`Retry-After`) |
//! | 503 | `not_ready`, `timeout` | start-up not finished; request over `server.request_timeout_ms` |
//! | 503 | `store_unavailable` | the store takes no writes: disk full, `db_max_size_mib` reached, read-only or failing file (`Retry-After`; nothing was stored) |
//! | 500 | `internal` | a database failure (logged; never caused by input) |
use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::store::StoreError;

#[derive(Clone, Debug, PartialEq, Eq, Serialize, ToSchema)]
pub struct ErrorDetail {
    pub code: String,
    pub message: String,
    /// The offending field as a JSON path (`steps[3].object[2]`), header or parameter name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ApiError {
    pub status: StatusCode,
    pub detail: ErrorDetail,
    /// Seconds for a `Retry-After` header (503, 429).
    pub retry_after: Option<u32>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> ApiError {
        ApiError {
            status,
            detail: ErrorDetail {
                code: code.to_owned(),
                message: message.into(),
                field: None,
            },
            retry_after: None,
        }
    }

    pub fn with_retry_after(mut self, seconds: u32) -> ApiError {
        self.retry_after = Some(seconds);
        self
    }

    pub fn with_field(mut self, field: impl Into<String>) -> ApiError {
        self.detail.field = Some(field.into());
        self
    }

    pub fn not_found(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    pub fn unknown_scene(name: &str) -> ApiError {
        ApiError::not_found(format!("no scene named {name:?}")).with_field("scene")
    }

    pub fn internal(e: impl std::fmt::Display) -> ApiError {
        tracing::error!(error = %e, "internal error");
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "internal error; see the service log",
        )
    }

    pub fn code(&self) -> &str {
        &self.detail.code
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> ApiError {
        match e {
            StoreError::SceneExists(name) => ApiError::new(
                StatusCode::CONFLICT,
                "scene_exists",
                format!("scene {name:?} already exists"),
            )
            .with_field("name"),
            e if e.is_unwritable() => {
                tracing::error!(error = %e, "the store refuses writes");
                ApiError::new(
                    StatusCode::SERVICE_UNAVAILABLE,
                    "store_unavailable",
                    format!("the store cannot take writes ({e}); nothing was stored, retry later"),
                )
                .with_retry_after(30)
            }
            other => ApiError::internal(other),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut response = (self.status, Json(ErrorBody { error: self.detail })).into_response();
        if let Some(s) = self.retry_after {
            response
                .headers_mut()
                .insert(axum::http::header::RETRY_AFTER, s.into());
        }
        response
    }
}

/// The code used for a bare status that some layer (axum, tower-http) produced without a
/// JSON body, so every error the service sends has the same shape.
pub fn code_for_status(status: StatusCode) -> &'static str {
    match status {
        StatusCode::BAD_REQUEST => "bad_request",
        StatusCode::UNAUTHORIZED => "unauthorized",
        StatusCode::FORBIDDEN => "forbidden",
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid_field",
        StatusCode::REQUEST_TIMEOUT | StatusCode::SERVICE_UNAVAILABLE => "timeout",
        s if s.is_server_error() => "internal",
        _ => "error",
    }
}
