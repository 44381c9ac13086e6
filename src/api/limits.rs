//! Per-client request rate limits (`[limits]` in the config), a GCRA keyed limiter from the
//! `governor` crate: each client may send `requests_per_second` on average with bursts of
//! `burst`; over that a request is answered 429 `{"error": {"code": "rate_limited"}}` with a
//! `Retry-After` header (whole seconds, at least 1) and never reaches a handler.
//!
//! Who is a client: the bearer token when the request carries one of the configured tokens
//! (a robot keeps its budget wherever it connects from), otherwise the peer's IP address.
//! An unknown token counts against its IP, so inventing tokens buys no extra budget and the
//! key space stays bounded by the configured tokens plus the peers. In-process callers without
//! a peer address (tests through `tower::ServiceExt::oneshot`) share one key.
//!
//! `/healthz` and `/readyz` are never limited: orchestrators probe them and must not see a
//! healthy service as down. With `requests_per_second = 0` (the default) the layer does nothing.
use std::net::{IpAddr, SocketAddr};
use std::num::NonZeroU32;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use axum::extract::{ConnectInfo, Request, State};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use governor::clock::Clock;
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter};

use super::auth::bearer_token;
use super::error::ApiError;
use crate::config::Config;

/// Routes that are never limited.
pub const UNLIMITED_PATHS: [&str; 2] = ["/healthz", "/readyz"];

/// After this many distinct clients, forget the ones whose budget is full again.
const MAX_TRACKED_CLIENTS: usize = 4096;

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum ClientKey {
    Token(String),
    Ip(IpAddr),
    Local,
}

/// The limiter shared by every request; `None` inside when limits are off.
#[derive(Clone)]
pub struct RateLimits {
    inner: Option<Arc<Inner>>,
}

struct Inner {
    limiter: DefaultKeyedRateLimiter<ClientKey>,
    config: Arc<Config>,
    requests_per_second: u32,
    burst: u32,
    seen: AtomicU64,
}

impl RateLimits {
    pub fn new(config: Arc<Config>) -> RateLimits {
        let limits = config.limits;
        let Some(rate) = NonZeroU32::new(limits.requests_per_second) else {
            return RateLimits { inner: None };
        };
        let burst = NonZeroU32::new(limits.burst).unwrap_or(rate);
        let quota = Quota::per_second(rate).allow_burst(burst);
        RateLimits {
            inner: Some(Arc::new(Inner {
                limiter: RateLimiter::keyed(quota),
                config,
                requests_per_second: rate.get(),
                burst: burst.get(),
                seen: AtomicU64::new(0),
            })),
        }
    }

    pub fn enabled(&self) -> bool {
        self.inner.is_some()
    }
}

fn client_key(inner: &Inner, request: &Request) -> ClientKey {
    if let Some(t) = bearer_token(request.headers())
        && inner.config.role_of(t).is_some()
    {
        return ClientKey::Token(t.to_owned());
    }
    match request.extensions().get::<ConnectInfo<SocketAddr>>() {
        Some(ConnectInfo(addr)) => ClientKey::Ip(addr.ip()),
        None => ClientKey::Local,
    }
}

/// The middleware (`axum::middleware::from_fn_with_state(limits, rate_limit)`).
pub async fn rate_limit(
    State(limits): State<RateLimits>,
    request: Request,
    next: Next,
) -> Response {
    let Some(inner) = &limits.inner else {
        return next.run(request).await;
    };
    if UNLIMITED_PATHS.contains(&request.uri().path()) {
        return next.run(request).await;
    }
    let key = client_key(inner, &request);
    if inner.seen.fetch_add(1, Ordering::Relaxed) % 1024 == 1023
        && inner.limiter.len() > MAX_TRACKED_CLIENTS
    {
        inner.limiter.retain_recent();
    }
    match inner.limiter.check_key(&key) {
        Ok(()) => next.run(request).await,
        Err(not_until) => {
            let wait = not_until.wait_time_from(inner.limiter.clock().now());
            let seconds = wait.as_secs() + u64::from(wait.subsec_nanos() > 0);
            let seconds = seconds.max(1);
            ApiError::RateLimited {
                message: format!(
                    "too many requests: at most {} per second with bursts of {} per client; \
                     retry after {seconds} s",
                    inner.requests_per_second, inner.burst
                ),
                retry_after: seconds,
            }
            .into_response()
        }
    }
}
