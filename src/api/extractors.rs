//! Request extractors whose refusals are `ApiError`s, so malformed paths, queries and bodies
//! get the same `{"error": …}` shape as everything else, with the offending field named:
//! `ApiPath`, `ApiQuery`, `ApiJson` (a JSON body) and `OptionalJson` (a body that may be empty).
//!
//! JSON bodies are read as bytes (bounded by `DefaultBodyLimit`) and parsed with
//! `serde_path_to_error`, which reports the path of the field serde choked on. serde_json
//! errors of category *data* (wrong type, wrong array length, unknown field) become 422
//! `invalid_field`; everything else (syntax, truncation, recursion limit) 400 `invalid_json`.
//! Before parsing, a linear scan refuses bodies nested deeper than `MAX_JSON_DEPTH` (400
//! `invalid_json`): serde_json skips ignored fields to any depth, and the fuzz tests found a
//! trial with a 10^5-deep extra field accepted.
//! The `Content-Type` is not checked: robots posting with `curl -d` send a form type, and the
//! body is parsed as JSON either way.
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::StatusCode;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::error::ApiError;

/// Deepest nesting of arrays and objects a body may have. The API's own bodies need 4
/// (`steps[k].finger[i]`); scene settings are free JSON, so leave room.
pub const MAX_JSON_DEPTH: usize = 64;

/// The byte offset where `bytes` first nests arrays/objects deeper than `max`, if it does.
///
/// serde_json limits recursion in typed fields (128 levels) but skips ignored fields (extra
/// keys of a trial) iteratively, to any depth; this linear scan refuses such bodies before
/// parsing, whatever field they hide in. Brackets inside strings do not count.
pub fn excess_depth(bytes: &[u8], max: usize) -> Option<usize> {
    let (mut depth, mut in_string, mut escaped) = (0usize, false, false);
    for (at, &b) in bytes.iter().enumerate() {
        if in_string {
            match b {
                _ if escaped => escaped = false,
                b'\\' => escaped = true,
                b'"' => in_string = false,
                _ => {}
            }
            continue;
        }
        match b {
            b'"' => in_string = true,
            b'[' | b'{' => {
                depth += 1;
                if depth > max {
                    return Some(at);
                }
            }
            b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    None
}

/// Parses a JSON body, naming the failing field.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    if let Some(at) = excess_depth(bytes, MAX_JSON_DEPTH) {
        return Err(ApiError::InvalidJson {
            message: format!(
                "body is not acceptable JSON: nested deeper than {MAX_JSON_DEPTH} levels at byte {at}"
            ),
            field: None,
        });
    }
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let field = (path != ".").then_some(path);
        // serde_json reports an over-long fixed array ([f64; 6] given 7 numbers) as a syntax
        // error; if the body is well-formed JSON the problem is its shape, not its syntax.
        if inner.classify() == serde_json::error::Category::Syntax
            && serde_json::from_slice::<serde::de::IgnoredAny>(bytes).is_ok()
        {
            return ApiError::InvalidField {
                message: format!("wrong shape: {inner}"),
                field,
            };
        }
        json_error(&inner, field)
    })?;
    // Trailing characters after the value are a syntax error, not silently ignored.
    de.end().map_err(|e| json_error(&e, None))?;
    Ok(value)
}

fn json_error(e: &serde_json::Error, field: Option<String>) -> ApiError {
    match e.classify() {
        serde_json::error::Category::Data => ApiError::InvalidField {
            message: e.to_string(),
            field,
        },
        _ => ApiError::InvalidJson {
            message: format!("body is not valid JSON: {e}"),
            field,
        },
    }
}

/// Maps a failure to read the body (too large, connection dropped) to an `ApiError`.
pub fn body_error(rejection: BytesRejection) -> ApiError {
    if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge
    } else {
        ApiError::InvalidBody(rejection.body_text())
    }
}

/// Reads the whole body, bounded by the configured limit (`DefaultBodyLimit`).
async fn body_bytes<S: Send + Sync>(request: Request, state: &S) -> Result<Bytes, ApiError> {
    Bytes::from_request(request, state)
        .await
        .map_err(body_error)
}

/// A JSON body parsed with `parse_json`.
pub struct ApiJson<T>(pub T);

impl<S, T> FromRequest<S> for ApiJson<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        parse_json(&body_bytes(request, state).await?).map(ApiJson)
    }
}

/// A JSON body that may be left out: an empty (or all-blank) body means `T::default()`.
pub struct OptionalJson<T>(pub T);

impl<S, T> FromRequest<S> for OptionalJson<T>
where
    S: Send + Sync,
    T: DeserializeOwned + Default,
{
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        let bytes = body_bytes(request, state).await?;
        if bytes.iter().all(u8::is_ascii_whitespace) {
            Ok(OptionalJson(T::default()))
        } else {
            parse_json(&bytes).map(OptionalJson)
        }
    }
}

/// `axum::extract::Path` with an `ApiError` rejection.
pub struct ApiPath<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiPath<T>
where
    S: Send + Sync,
    T: DeserializeOwned + Send,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        match Path::<T>::from_request_parts(parts, state).await {
            Ok(Path(value)) => Ok(ApiPath(value)),
            Err(e) => Err(ApiError::InvalidPath(e.body_text())),
        }
    }
}

/// `axum::extract::Query` with an `ApiError` rejection.
pub struct ApiQuery<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiQuery<T>
where
    S: Send + Sync,
    T: DeserializeOwned + Send,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        match Query::<T>::from_request_parts(parts, state).await {
            Ok(Query(value)) => Ok(ApiQuery(value)),
            Err(e) => Err(ApiError::InvalidQuery {
                message: e.body_text(),
                field: None,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::Trial;

    #[test]
    fn serde_failures_name_the_field_and_pick_the_status() {
        let e = parse_json::<Trial>(br#"{"motor_command":[1,2,3,4,5],"steps":[]}"#).unwrap_err();
        assert_eq!(e.status(), StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(e.field(), Some("motor_command"));

        let e = parse_json::<Trial>(
            br#"{"motor_command":[1,2,3,4,5,6],"steps":[{"finger":[0,0,0,0,0,"x"],"object":[0,0,0,0,0,0]}]}"#,
        )
        .unwrap_err();
        assert_eq!(e.field(), Some("steps[0].finger[5]"));

        let e = parse_json::<Trial>(br#"{"motor_command":[1,2"#).unwrap_err();
        assert_eq!(
            (e.status(), e.code()),
            (StatusCode::BAD_REQUEST, "invalid_json")
        );

        let e =
            parse_json::<Trial>(br#"{"motor_command":[1,2,3,4,5,6],"steps":[]} x"#).unwrap_err();
        assert_eq!(e.code(), "invalid_json");

        // Deep nesting in an ignored field hits serde_json's recursion limit, not the stack.
        let deep = format!("{{\"extra\":{}", "[".repeat(100_000));
        let e = parse_json::<Trial>(deep.as_bytes()).unwrap_err();
        assert_eq!(e.code(), "invalid_json");
    }

    #[test]
    fn depth_is_counted_outside_strings_only() {
        assert_eq!(excess_depth(br#"{"a":[[1]]}"#, 3), None);
        assert_eq!(excess_depth(br#"{"a":[[[1]]]}"#, 3), Some(7));
        assert_eq!(excess_depth(br#"{"a":"[[[[\"[[[["}"#, 1), None);
        assert_eq!(excess_depth(br#"[][][][]"#, 1), None);
        // An ignored field nested 10^5 deep, well-formed: refused before serde sees it.
        let n = 100_000;
        let deep = format!(
            "{{\"motor_command\":[0,0,0,0,0,0],\"steps\":[],\"x\":{}{}}}",
            "[".repeat(n),
            "]".repeat(n)
        );
        let e = parse_json::<Trial>(deep.as_bytes()).unwrap_err();
        assert_eq!(
            (e.status(), e.code()),
            (StatusCode::BAD_REQUEST, "invalid_json")
        );
        assert!(e.detail().message.contains("deeper than 64"), "{e:?}");
    }

    #[test]
    fn huge_exponents_never_become_accepted_numbers() {
        // serde_json reads 1e999 as +inf or refuses it; either way the trial is refused.
        let body = br#"{"motor_command":[1e999,0,0,0,0,0],"steps":[]}"#;
        match parse_json::<Trial>(body) {
            Ok(t) => assert!(!t.motor_command[0].is_finite()),
            Err(e) => {
                assert!(e.status().is_client_error());
                assert_eq!(e.field(), Some("motor_command[0]"));
            }
        }
    }
}
