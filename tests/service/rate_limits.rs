//! `[limits]` over real HTTP: a client over its burst is answered 429 `rate_limited` with
//! `Retry-After`, nothing is stored for a limited POST, budgets are per token (or per IP
//! without one), the probes are never limited, and the budget refills.

use std::time::Duration;

use crate::common::{TestService, error_of, test_config, trial};
use pushlearn::config::{Role, TokenConfig};

#[tokio::test]
async fn over_the_burst_is_429_with_retry_after_per_client() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.limits.requests_per_second = 2;
    config.limits.burst = 3;
    config.auth.tokens = vec![
        TokenConfig {
            token: "robot-one-secret".into(),
            role: Role::Write,
        },
        TokenConfig {
            token: "robot-two-secret".into(),
            role: Role::Write,
        },
    ];
    let svc = TestService::start(config).await;
    let post = |token: &'static str| {
        svc.client
            .post(svc.url("/v1/scenes/default/trials"))
            .bearer_auth(token)
            .json(&trial(5, 0.1))
            .send()
    };
    for _ in 0..3 {
        assert_eq!(post("robot-one-secret").await.unwrap().status(), 201);
    }
    let before = svc.counts().await;
    let r = post("robot-one-secret").await.unwrap();
    let retry: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=2).contains(&retry), "Retry-After {retry}");
    let e = error_of(r, 429).await;
    assert_eq!(e["code"], "rate_limited");
    assert!(
        e["message"].as_str().unwrap().contains("2 per second"),
        "{e}"
    );
    assert_eq!(svc.counts().await, before, "a limited POST stores nothing");

    // Another token has its own budget.
    assert_eq!(post("robot-two-secret").await.unwrap().status(), 201);
    // The probes are never limited, even from an exhausted client.
    for _ in 0..20 {
        assert_eq!(svc.get("/healthz").await.status(), 200);
        assert_eq!(svc.get("/readyz").await.status(), 200);
    }
    // The budget refills at the configured rate.
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert_eq!(post("robot-one-secret").await.unwrap().status(), 201);

    // Without a (known) token the client is its IP: invented tokens share one budget.
    let mut limited = 0;
    for k in 0..6 {
        let r = svc
            .client
            .get(svc.url("/v1/scenes"))
            .bearer_auth(format!("made-up-token-{k}"))
            .send()
            .await
            .unwrap();
        match r.status().as_u16() {
            401 => {}
            429 => limited += 1,
            s => panic!("unexpected status {s}"),
        }
    }
    assert_eq!(limited, 3, "three within the burst, then limited");
    svc.stop().await;
}

#[tokio::test]
async fn limits_are_off_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let config = test_config(dir.path());
    assert_eq!(config.limits.requests_per_second, 0);
    let svc = TestService::start(config).await;
    for _ in 0..200 {
        assert_eq!(svc.get("/v1/scenes").await.status(), 200);
    }
    svc.stop().await;
}
