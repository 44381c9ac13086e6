//! Bearer-token auth (DESIGN §8), and the one parser of the `Authorization` header (the rate
//! limiter keys clients by the same token).
//!
//! With `[[auth.tokens]]` configured, every route except `/healthz` and `/readyz` (probes) and
//! the dashboard's static page and assets (`/`, `/dashboard/*`: they hold no data; the page
//! sends the token given as `/?token=…` with its API calls) needs a bearer token; GET/HEAD
//! need `read` or `write`, every other method `write`. Without tokens the service refuses at
//! start-up to listen on anything but a loopback address (see `crate::service`).
use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::error::ApiError;
use crate::config::Role;

/// The token of an `Authorization: Bearer TOKEN` header, if the request has one.
pub fn bearer_token(headers: &HeaderMap) -> Option<&str> {
    let value = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = value.split_once(' ')?;
    // The scheme name is case-insensitive (RFC 9110 §11.1).
    scheme
        .eq_ignore_ascii_case("bearer")
        .then_some(token.trim())
}

/// The middleware on the protected routes.
pub async fn auth(State(state): State<AppState>, request: Request, next: Next) -> Response {
    if state.config.auth.tokens.is_empty() {
        return next.run(request).await;
    }
    let Some(role) = bearer_token(request.headers()).and_then(|t| state.config.role_of(t)) else {
        return ApiError::Unauthorized.into_response();
    };
    let needs = if matches!(*request.method(), Method::GET | Method::HEAD) {
        Role::Read
    } else {
        Role::Write
    };
    if role < needs {
        return ApiError::Forbidden.into_response();
    }
    next.run(request).await
}
