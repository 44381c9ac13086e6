//! The one place where errors become HTTP responses: `{"error": {"code", "message", "field"}}`.
//!
//! Every refusal is an `ApiError` variant; `status`, `code`, `field` and `retry_after` below are
//! the only mapping from variant to response. Store and predictor errors convert with `?`
//! (`#[from]`), and are mapped here by what they mean to a client.
//!
//! Codes and statuses:
//! | status | code | when |
//! | --- | --- | --- |
//! | 400 | `invalid_json` | the body is not JSON (syntax, truncated, nested too deep) |
//! | 400 | `invalid_body` | the body could not be read (connection dropped, bad framing) |
//! | 400 | `invalid_path`, `invalid_query`, `invalid_header` | a path id, query or header is malformed |
//! | 401 | `unauthorized` | tokens are configured and the bearer token is missing or unknown |
//! | 403 | `forbidden` | a `read` token on a write route |
//! | 404 | `not_found` | unknown scene, trial, region or route |
//! | 405 | `method_not_allowed` | |
//! | 409 | `scene_exists` | `POST /v1/scenes` with a taken name |
//! | 413 | `payload_too_large` | body over `server.body_limit_bytes` |
//! | 422 | `invalid_field` | JSON of the wrong shape: wrong length, non-number, unknown field |
//! | 422 | `invalid_trial` | a trial that parses but fails `Trial::validate` (NaN/inf, step counts, …) |
//! | 422 | `idempotency_key_reused` | the `Idempotency-Key` was used before with a different trial |
//! | 422 | `no_action_space` | `actions/next` on a scene whose object kind has no known action space |
//! | 429 | `rate_limited` | over the client's `[limits]` budget (`Retry-After`) |
//! | 503 | `no_model` | a prediction or machine while the scene or region has no model yet (`Retry-After`) |
//! | 503 | `not_ready`, `timeout` | start-up not finished; request over `server.request_timeout_ms` |
//! | 503 | `store_unavailable` | the store takes no writes: disk full, `db_max_size_mib` reached, read-only or failing file (`Retry-After`; nothing was stored) |
//! | 500 | `internal` | a database failure (logged; never caused by input) |
//!
//! A bare status that a layer (axum, tower-http) produced without a body becomes
//! `ApiError::Layer`, coded by `code_for_status`, so every error has the same shape.
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::learning::predict::PredictError;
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

/// Seconds a client should wait before retrying a prediction without a model.
const NO_MODEL_RETRY_S: u64 = 2;
/// Seconds before retrying a write the store refused (disk full, read-only file).
const STORE_RETRY_S: u64 = 30;

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{message}")]
    InvalidJson {
        message: String,
        field: Option<String>,
    },
    #[error("{0}")]
    InvalidBody(String),
    #[error("{0}")]
    InvalidPath(String),
    #[error("{message}")]
    InvalidQuery {
        message: String,
        field: Option<String>,
    },
    #[error("{message}")]
    InvalidHeader { message: String, field: String },
    #[error("a valid `Authorization: Bearer TOKEN` header is required")]
    Unauthorized,
    #[error("this token may only read; writing needs a token with role \"write\"")]
    Forbidden,
    #[error("{message}")]
    NotFound {
        message: String,
        field: Option<String>,
    },
    #[error("request body is over the configured limit (server.body_limit_bytes)")]
    PayloadTooLarge,
    #[error("{message}")]
    InvalidField {
        message: String,
        field: Option<String>,
    },
    #[error("{message}")]
    InvalidTrial { message: String, field: String },
    #[error("this Idempotency-Key was used for trial {existing_id} with a different body")]
    IdempotencyKeyReused { existing_id: i64 },
    #[error("{0}")]
    NoActionSpace(String),
    #[error("{0}")]
    NoModel(String),
    #[error("the service is starting or stopping")]
    NotReady,
    #[error("the request took longer than {limit_ms} ms")]
    Timeout { limit_ms: u128 },
    #[error("{message}")]
    RateLimited { message: String, retry_after: u64 },
    /// Logged with its cause; the client sees only that it was internal.
    #[error("{0}")]
    Internal(String),
    #[error("{message}")]
    Layer { status: StatusCode, message: String },
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Predict(#[from] PredictError),
}

impl ApiError {
    pub fn not_found(message: impl Into<String>) -> ApiError {
        ApiError::NotFound {
            message: message.into(),
            field: None,
        }
    }

    pub fn unknown_scene(name: &str) -> ApiError {
        ApiError::NotFound {
            message: format!("no scene named {name:?}"),
            field: Some("scene".into()),
        }
    }

    pub fn invalid_field(field: impl Into<String>, message: impl Into<String>) -> ApiError {
        ApiError::InvalidField {
            message: message.into(),
            field: Some(field.into()),
        }
    }

    pub fn internal(e: impl std::fmt::Display) -> ApiError {
        ApiError::Internal(e.to_string())
    }

    pub fn status(&self) -> StatusCode {
        use ApiError::*;
        match self {
            InvalidJson { .. }
            | InvalidBody(_)
            | InvalidPath(_)
            | InvalidQuery { .. }
            | InvalidHeader { .. } => StatusCode::BAD_REQUEST,
            Unauthorized => StatusCode::UNAUTHORIZED,
            Forbidden => StatusCode::FORBIDDEN,
            NotFound { .. } => StatusCode::NOT_FOUND,
            PayloadTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            InvalidField { .. }
            | InvalidTrial { .. }
            | IdempotencyKeyReused { .. }
            | NoActionSpace(_) => StatusCode::UNPROCESSABLE_ENTITY,
            RateLimited { .. } => StatusCode::TOO_MANY_REQUESTS,
            NoModel(_) | NotReady | Timeout { .. } => StatusCode::SERVICE_UNAVAILABLE,
            Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            Layer { status, .. } => *status,
            Store(StoreError::SceneExists(_)) => StatusCode::CONFLICT,
            Store(e) if e.is_unwritable() => StatusCode::SERVICE_UNAVAILABLE,
            Store(_) => StatusCode::INTERNAL_SERVER_ERROR,
            Predict(PredictError::Invalid { .. }) => StatusCode::UNPROCESSABLE_ENTITY,
            Predict(_) => StatusCode::SERVICE_UNAVAILABLE,
        }
    }

    pub fn code(&self) -> &'static str {
        use ApiError::*;
        match self {
            InvalidJson { .. } => "invalid_json",
            InvalidBody(_) => "invalid_body",
            InvalidPath(_) => "invalid_path",
            InvalidQuery { .. } => "invalid_query",
            InvalidHeader { .. } => "invalid_header",
            Unauthorized => "unauthorized",
            Forbidden => "forbidden",
            NotFound { .. } => "not_found",
            PayloadTooLarge => "payload_too_large",
            InvalidField { .. } | Predict(PredictError::Invalid { .. }) => "invalid_field",
            InvalidTrial { .. } => "invalid_trial",
            IdempotencyKeyReused { .. } => "idempotency_key_reused",
            NoActionSpace(_) => "no_action_space",
            RateLimited { .. } => "rate_limited",
            NoModel(_) | Predict(_) => "no_model",
            NotReady => "not_ready",
            Timeout { .. } => "timeout",
            Internal(_) => "internal",
            Layer { status, .. } => code_for_status(*status),
            Store(StoreError::SceneExists(_)) => "scene_exists",
            Store(e) if e.is_unwritable() => "store_unavailable",
            Store(_) => "internal",
        }
    }

    /// The offending field, header or parameter, when there is one.
    pub fn field(&self) -> Option<&str> {
        use ApiError::*;
        match self {
            InvalidJson { field, .. }
            | InvalidQuery { field, .. }
            | NotFound { field, .. }
            | InvalidField { field, .. } => field.as_deref(),
            InvalidHeader { field, .. } | InvalidTrial { field, .. } => Some(field),
            Predict(PredictError::Invalid { field, .. }) => Some(field),
            Unauthorized => Some("Authorization"),
            IdempotencyKeyReused { .. } => Some("Idempotency-Key"),
            Store(StoreError::SceneExists(_)) => Some("name"),
            _ => None,
        }
    }

    /// Seconds for a `Retry-After` header.
    pub fn retry_after(&self) -> Option<u64> {
        match self {
            ApiError::NoModel(_) | ApiError::Predict(_) if self.status().is_server_error() => {
                Some(NO_MODEL_RETRY_S)
            }
            ApiError::RateLimited { retry_after, .. } => Some(*retry_after),
            ApiError::Store(e) if e.is_unwritable() => Some(STORE_RETRY_S),
            _ => None,
        }
    }

    /// What the client reads: the variant's own message, except for failures of ours, whose
    /// cause goes to the log only.
    fn message(&self) -> String {
        match self {
            ApiError::Internal(_) => "internal error; see the service log".into(),
            ApiError::Store(StoreError::SceneExists(name)) => {
                format!("scene {name:?} already exists")
            }
            ApiError::Store(e) if e.is_unwritable() => {
                format!("the store cannot take writes ({e}); nothing was stored, retry later")
            }
            ApiError::Store(_) => ApiError::Internal(String::new()).message(),
            ApiError::Predict(e @ PredictError::NoModel { .. }) => {
                format!("{e}: its region has too few trials for a machine yet")
            }
            ApiError::Predict(PredictError::Invalid { message, .. }) => message.clone(),
            other => other.to_string(),
        }
    }

    pub fn detail(&self) -> ErrorDetail {
        ErrorDetail {
            code: self.code().to_owned(),
            message: self.message(),
            field: self.field().map(str::to_owned),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        match &self {
            ApiError::Internal(_) | ApiError::Store(_) if status.is_server_error() => {
                if self.code() == "store_unavailable" {
                    tracing::error!(error = %self, "the store refuses writes");
                } else {
                    tracing::error!(error = %self, "internal error");
                }
            }
            _ => {}
        }
        let mut response = (
            status,
            Json(ErrorBody {
                error: self.detail(),
            }),
        )
            .into_response();
        let headers = response.headers_mut();
        if let Some(s) = self.retry_after() {
            headers.insert(header::RETRY_AFTER, s.into());
        }
        if matches!(self, ApiError::Unauthorized) {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variant_has_one_status_and_code() {
        let cases = [
            (ApiError::InvalidBody("x".into()), 400, "invalid_body"),
            (
                ApiError::RateLimited {
                    message: "slow down".into(),
                    retry_after: 3,
                },
                429,
                "rate_limited",
            ),
            (
                ApiError::Store(StoreError::SceneExists("a".into())),
                409,
                "scene_exists",
            ),
            (
                ApiError::Store(StoreError::Corrupt("x".into())),
                500,
                "internal",
            ),
            (ApiError::Predict(PredictError::NoScaling), 503, "no_model"),
            (
                ApiError::Predict(PredictError::Invalid {
                    field: "steps".into(),
                    message: "too short".into(),
                }),
                422,
                "invalid_field",
            ),
            (
                ApiError::Layer {
                    status: StatusCode::METHOD_NOT_ALLOWED,
                    message: "no".into(),
                },
                405,
                "method_not_allowed",
            ),
        ];
        for (e, status, code) in cases {
            assert_eq!((e.status().as_u16(), e.code()), (status, code), "{e:?}");
        }
    }

    #[test]
    fn internal_causes_stay_in_the_log() {
        let e = ApiError::Store(StoreError::Corrupt("row 7 is garbage".into()));
        assert!(!e.detail().message.contains("row 7"));
        let e = ApiError::Predict(PredictError::NoScaling);
        assert_eq!(e.retry_after(), Some(NO_MODEL_RETRY_S));
        let e = ApiError::Predict(PredictError::Invalid {
            field: "finger".into(),
            message: "non-finite".into(),
        });
        assert_eq!((e.retry_after(), e.field()), (None, Some("finger")));
    }
}
