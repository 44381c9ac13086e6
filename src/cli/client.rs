//! A small HTTP client of the service's API for the command-line tools (`export`, `import`,
//! `check load`, and the simulated robot): one shared `reqwest::Client`, the bearer token,
//! and replies decoded into `Reply`, whose refusals keep the service's
//! `{"error": {"code", "message", "field"}}` so a tool can print them as they are.
//!
//! Retries: `post_idempotent` retries a request that never got an answer, a 429 (after its
//! `Retry-After`) or a 503 `timeout`/`not_ready`, with exponential back-off. That is safe only
//! because the request carries an `Idempotency-Key`: a retry of a trial that was stored before
//! the connection dropped returns the first result and stores nothing new.
use std::time::Duration;

use anyhow::Context;
use reqwest::StatusCode;
use serde_json::Value;

/// Where a client command finds the service: its URL, the scene and the bearer token.
#[derive(clap::Args, Debug, Clone)]
pub struct ServiceArgs {
    /// Base URL of the service, e.g. http://127.0.0.1:8080.
    #[arg(long, value_name = "URL")]
    pub server: String,
    #[arg(long, default_value = "default")]
    pub scene: String,
    /// Bearer token, when the service has tokens: role `write` to post trials, `read` to read.
    #[arg(long, env = "PUSHLEARN_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

impl ServiceArgs {
    /// A client of the service.
    pub fn client(&self) -> anyhow::Result<ApiClient> {
        ApiClient::new(&self.server, self.token.clone())
    }

    /// `/v1/scenes/{scene}`, the scene's path segment escaped.
    pub fn scene_path(&self) -> String {
        format!("/v1/scenes/{}", path_segment(&self.scene))
    }
}

/// How a tool reaches the service.
#[derive(Clone, Debug)]
pub struct ApiClient {
    base: String,
    token: Option<String>,
    http: reqwest::Client,
}

/// A decoded answer: the status and the JSON body (`Value::Null` if the body was not JSON).
#[derive(Clone, Debug)]
pub struct Reply {
    pub status: StatusCode,
    pub body: Value,
    /// Seconds from a `Retry-After` header, if there was one.
    pub retry_after: Option<u64>,
    /// The service answered `Idempotent-Replayed: true` (a known key: nothing was stored).
    pub replayed: bool,
}

impl Reply {
    pub fn is_success(&self) -> bool {
        self.status.is_success()
    }

    /// `error.code` of a refusal (or the status text when the body had none).
    pub fn error_code(&self) -> String {
        self.body["error"]["code"]
            .as_str()
            .map(str::to_owned)
            .unwrap_or_else(|| self.status.as_u16().to_string())
    }

    /// `STATUS code: message (field)` of a refusal, for reports.
    pub fn describe_error(&self) -> String {
        let e = &self.body["error"];
        let mut s = format!(
            "{} {}: {}",
            self.status.as_u16(),
            self.error_code(),
            e["message"].as_str().unwrap_or("(no message)")
        );
        if let Some(f) = e["field"].as_str() {
            s.push_str(&format!(" (field {f})"));
        }
        s
    }
}

impl ApiClient {
    /// `server` is the base URL (`http://127.0.0.1:8080`); a trailing `/` is ignored.
    pub fn new(server: &str, token: Option<String>) -> anyhow::Result<ApiClient> {
        let base = server.trim_end_matches('/').to_owned();
        anyhow::ensure!(
            base.starts_with("http://") || base.starts_with("https://"),
            "--server must be an http:// or https:// URL, got {server:?}"
        );
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(5))
            .timeout(Duration::from_secs(60))
            .pool_max_idle_per_host(64)
            .build()
            .context("cannot build the HTTP client")?;
        Ok(ApiClient { base, token, http })
    }

    pub fn base(&self) -> &str {
        &self.base
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    fn authorise(&self, rb: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
        match &self.token {
            Some(t) => rb.bearer_auth(t),
            None => rb,
        }
    }

    /// Sends a request and decodes the answer; only transport failures are `Err`.
    pub async fn send(&self, rb: reqwest::RequestBuilder) -> reqwest::Result<Reply> {
        let response = self.authorise(rb).send().await?;
        let status = response.status();
        let retry_after = response
            .headers()
            .get(reqwest::header::RETRY_AFTER)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse().ok());
        let replayed = response
            .headers()
            .get("idempotent-replayed")
            .is_some_and(|v| v.as_bytes() == b"true");
        let bytes = response.bytes().await?;
        let body = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
        Ok(Reply {
            status,
            body,
            retry_after,
            replayed,
        })
    }

    pub async fn get(&self, path: &str) -> reqwest::Result<Reply> {
        self.send(self.http.get(self.url(path))).await
    }

    /// GETs a text resource (`/metrics`): its status and body.
    pub async fn get_text(&self, path: &str) -> reqwest::Result<(reqwest::StatusCode, String)> {
        let response = self.authorise(self.http.get(self.url(path))).send().await?;
        let status = response.status();
        Ok((status, response.text().await?))
    }

    /// POSTs a raw JSON body.
    pub async fn post_body(&self, path: &str, body: Vec<u8>) -> reqwest::Result<Reply> {
        self.send(
            self.http
                .post(self.url(path))
                .header(reqwest::header::CONTENT_TYPE, "application/json")
                .body(body),
        )
        .await
    }

    /// POSTs a raw JSON body with an `Idempotency-Key`, retrying transient failures (see the
    /// module doc) up to `attempts` times in all.
    pub async fn post_idempotent(
        &self,
        path: &str,
        body: &[u8],
        key: &str,
        attempts: u32,
    ) -> anyhow::Result<Reply> {
        let mut delay = Duration::from_millis(100);
        let mut last_err = None;
        for attempt in 1..=attempts.max(1) {
            let rb = self
                .http
                .post(self.url(path))
                .header(reqwest::header::CONTENT_TYPE, "application/json")
                .header("Idempotency-Key", key)
                .body(body.to_vec());
            match self.send(rb).await {
                Ok(reply) if is_transient(&reply) && attempt < attempts => {
                    let wait = reply.retry_after.map(Duration::from_secs).unwrap_or(delay);
                    tokio::time::sleep(wait.min(Duration::from_secs(30))).await;
                }
                Ok(reply) => return Ok(reply),
                Err(e) if attempt < attempts && (e.is_connect() || e.is_timeout()) => {
                    last_err = Some(e);
                    tokio::time::sleep(delay).await;
                }
                Err(e) => {
                    return Err(e).with_context(|| format!("POST {}", self.url(path)));
                }
            }
            delay = (delay * 2).min(Duration::from_secs(5));
        }
        match last_err {
            Some(e) => Err(e).with_context(|| format!("POST {}", self.url(path))),
            None => anyhow::bail!("POST {}: no answer", self.url(path)),
        }
    }
}

fn is_transient(reply: &Reply) -> bool {
    reply.status == StatusCode::TOO_MANY_REQUESTS
        || (reply.status == StatusCode::SERVICE_UNAVAILABLE
            && matches!(reply.error_code().as_str(), "timeout" | "not_ready"))
}

/// Percent-encodes a path segment (scene names are free text).
pub fn path_segment(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.' | b'~') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_escaped_and_urls_checked() {
        assert_eq!(path_segment("default"), "default");
        assert_eq!(path_segment("a b/c"), "a%20b%2Fc");
        assert!(ApiClient::new("localhost:8080", None).is_err());
        let c = ApiClient::new("http://127.0.0.1:1/", None).unwrap();
        assert_eq!(c.url("/healthz"), "http://127.0.0.1:1/healthz");
    }
}
