//! The service over real HTTP on an ephemeral loopback port with a temporary SQLite file:
//! trials in and back, refusals that store nothing, idempotent retries, auth roles, the
//! training worker's debounced batches, and restarts that keep everything and resume work.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::common::{TestService, error_of, test_config, trial};
use pushlearn::config::{Role, TokenConfig};
use pushlearn::learning::params::LearnerParams;
use pushlearn::service::{Service, StartError};
use pushlearn::store::{ModelArtifact, RegionKey, RunOutcome, SceneId};
use pushlearn::training::{
    JobError, JobInput, JobOutput, LearnerJob, SceneModel, TrainedModel, TrainingJob,
};
use serde_json::{Value, json};

#[tokio::test]
async fn trials_in_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start(test_config(dir.path())).await;
    assert_eq!(svc.get_json("/healthz").await["status"], "ok");
    assert_eq!(svc.get_json("/readyz").await["status"], "ready");

    let scene = svc.get_json("/v1/scenes/default").await;
    assert_eq!(scene["trials"], 0);
    assert_eq!(scene["model_version"], 0);
    assert_eq!(scene["model_versions"], json!([]));
    assert_eq!(scene["normalisation"], Value::Null);

    let r = svc
        .post(
            "/v1/scenes",
            &json!({"name": "cyl", "object_kind": "cylinder", "settings": {"phi": 10}}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    assert_eq!(created["object_kind"], "cylinder");
    assert_eq!(created["settings"]["phi"], 10);

    let mut ids = Vec::new();
    for k in 0..3 {
        let body = trial(5 + k, 0.1 * k as f64);
        let r = svc.post("/v1/scenes/cyl/trials", &body).await;
        assert_eq!(r.status(), 201);
        let location = r.headers()["location"].to_str().unwrap().to_owned();
        let reply: Value = r.json().await.unwrap();
        assert_eq!(reply["region"], 0, "root region until the learner routes");
        let id = reply["id"].as_i64().unwrap();
        assert_eq!(location, format!("/v1/scenes/cyl/trials/{id}"));
        let back = svc.get_json(&location).await;
        assert_eq!(back["id"], id);
        for field in ["motor_command", "action", "steps", "behavior"] {
            assert_eq!(back[field], body[field], "{field}");
        }
        ids.push(id);
    }
    // Paging: two, then the last one, then nothing.
    let page = svc.get_json("/v1/scenes/cyl/trials?limit=2").await;
    let got: Vec<i64> = page["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_i64().unwrap())
        .collect();
    assert_eq!(got, ids[..2]);
    let after = page["next_after"].as_i64().unwrap();
    let page = svc
        .get_json(&format!("/v1/scenes/cyl/trials?limit=2&after={after}"))
        .await;
    assert_eq!(page["trials"][0]["id"], ids[2]);
    assert!(page.get("next_after").is_none());
    // The default scene has none of them.
    assert_eq!(
        svc.get_json("/v1/scenes/default/trials").await["trials"],
        json!([])
    );
    let e = error_of(
        svc.get(&format!("/v1/scenes/default/trials/{}", ids[0]))
            .await,
        404,
    )
    .await;
    assert_eq!(e["code"], "not_found");

    let scenes = svc.get_json("/v1/scenes").await;
    let names: Vec<&str> = scenes["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["default", "cyl"]);
    assert_eq!(svc.get_json("/v1/scenes/cyl").await["trials"], 3);

    svc.wait_queue_empty(Duration::from_secs(5)).await;
    let metrics = svc.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("pushlearn_trials_ingested_total{scene=\"cyl\"} 3"),
        "{metrics}"
    );
    assert!(
        metrics.contains("pushlearn_training_queue_depth 0"),
        "{metrics}"
    );
    assert!(
        metrics.contains("pushlearn_training_runs_total{outcome=\"ok\"}"),
        "{metrics}"
    );
    assert!(
        metrics.contains("pushlearn_http_request_duration_seconds_count{method=\"POST\",route=\"/v1/scenes/{scene}/trials\"} 3"),
        "{metrics}"
    );

    // Every route is in the generated OpenAPI description.
    let doc = svc.get_json("/openapi.json").await;
    let paths = doc["paths"].as_object().unwrap();
    for (path, method) in [
        ("/healthz", "get"),
        ("/readyz", "get"),
        ("/metrics", "get"),
        ("/openapi.json", "get"),
        ("/", "get"),
        ("/v1/scenes", "get"),
        ("/v1/scenes", "post"),
        ("/v1/scenes/{scene}", "get"),
        ("/v1/scenes/{scene}/trials", "get"),
        ("/v1/scenes/{scene}/trials", "post"),
        ("/v1/scenes/{scene}/trials/{id}", "get"),
        ("/v1/scenes/{scene}/actions/next", "post"),
        ("/v1/scenes/{scene}/predict/step", "post"),
        ("/v1/scenes/{scene}/predict/trajectory", "post"),
        ("/v1/scenes/{scene}/predict/concept", "post"),
        ("/v1/scenes/{scene}/regions", "get"),
        ("/v1/scenes/{scene}/regions/{id}/machine", "get"),
        ("/v1/scenes/{scene}/metrics/history", "get"),
        ("/v1/scenes/{scene}/metrics/action-map", "get"),
        ("/v1/scenes/{scene}/retrain", "post"),
    ] {
        assert!(
            paths.get(path).and_then(|p| p.get(method)).is_some(),
            "{method} {path}"
        );
    }
    assert_eq!(paths.len(), 18);
    svc.stop().await;
}

/// (what, scene, body, status, code, field)
type Case<'a> = (&'a str, &'a str, Vec<u8>, u16, &'a str, Option<&'a str>);

#[tokio::test]
async fn learner_settings_the_job_cannot_train_with_are_refused_and_no_scene_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let job = LearnerJob::new(LearnerParams::default());
    let svc = TestService::start_with(test_config(dir.path()), Arc::new(job)).await;
    let scene = |learner: Value| json!({"name": "ok", "object_kind": "box", "settings": {"learner": learner}});
    for (learner, says) in [
        (json!({"phi": 0}), "settings.learner.phi must be at least 1"),
        (
            json!({"extract": {"tau": "five"}}),
            "settings.learner: invalid type",
        ),
        (
            json!({"input_quantizer": {"eta_winner": 2.0}}),
            "settings.learner.input_quantizer: eta_winner must be in (0, 1]",
        ),
        (
            json!({"policy": {"epsilon": -1}}),
            "settings.learner.policy.epsilon",
        ),
    ] {
        let e = error_of(svc.post("/v1/scenes", &scene(learner.clone())).await, 422).await;
        assert_eq!(e["field"], "settings", "{learner}");
        let message = e["message"].as_str().unwrap();
        assert!(message.starts_with(says), "{learner}: {message}");
        error_of(svc.get("/v1/scenes/ok").await, 404).await;
    }
    // Settings it can train with are taken.
    let r = svc.post("/v1/scenes", &scene(json!({"phi": 12}))).await;
    assert_eq!(r.status(), 201);
}

#[tokio::test]
async fn bad_input_is_refused_whole_and_nothing_is_stored() {
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start(test_config(dir.path())).await;
    let before = svc.counts().await;
    let good = trial(5, 0.1);
    let with = |f: &dyn Fn(&mut Value)| {
        let mut t = good.clone();
        f(&mut t);
        serde_json::to_vec(&t).unwrap()
    };
    let raw = |s: &str| s.as_bytes().to_vec();
    let huge_steps = {
        let mut t = good.clone();
        t["steps"] = json!(vec![good["steps"][0].clone(); 1000]);
        serde_json::to_vec(&t).unwrap()
    };
    assert!(huge_steps.len() > 64 * 1024);
    let good_text = serde_json::to_string(&good).unwrap();
    // (what, path, body, status, code, field)
    let cases: Vec<Case> = vec![
        (
            "short pose",
            "default",
            with(&|t| t["motor_command"] = json!([1, 2, 3, 4, 5])),
            422,
            "invalid_field",
            Some("motor_command"),
        ),
        (
            "long pose",
            "default",
            with(&|t| t["steps"][1]["object"] = json!([0, 0, 0, 0, 0, 0, 0])),
            422,
            "invalid_field",
            Some("steps[1].object"),
        ),
        (
            "string number",
            "default",
            with(&|t| t["steps"][0]["finger"][2] = json!("0.1")),
            422,
            "invalid_field",
            Some("steps[0].finger[2]"),
        ),
        (
            "null number",
            "default",
            with(&|t| t["motor_command"][0] = Value::Null),
            422,
            "invalid_field",
            Some("motor_command[0]"),
        ),
        (
            "overflowing number",
            "default",
            raw(&good_text.replacen("[0.1,", "[1e999,", 1)),
            422,
            "invalid_field",
            Some("motor_command[0]"),
        ),
        (
            "NaN literal",
            "default",
            raw(&good_text.replacen("[0.1,", "[NaN,", 1)),
            400,
            "invalid_json",
            None,
        ),
        (
            "no steps",
            "default",
            with(&|t| t["steps"] = json!([])),
            422,
            "invalid_trial",
            Some("steps"),
        ),
        (
            "too few steps",
            "default",
            with(&|t| t["steps"] = json!([t["steps"][0].clone(), t["steps"][1].clone()])),
            422,
            "invalid_trial",
            Some("steps"),
        ),
        (
            "too many steps",
            "default",
            with(&|t| t["steps"] = json!(vec![t["steps"][0].clone(); 51])),
            422,
            "invalid_trial",
            Some("steps"),
        ),
        (
            "missing steps",
            "default",
            with(&|t| {
                t.as_object_mut().unwrap().remove("steps");
            }),
            422,
            "invalid_field",
            None,
        ),
        (
            "unknown step field",
            "default",
            with(&|t| t["steps"][0]["velocity"] = json!([0])),
            422,
            "invalid_field",
            Some("steps[0].velocity"),
        ),
        (
            "bad behaviour",
            "default",
            with(&|t| t["behavior"] = json!("rolling")),
            422,
            "invalid_field",
            Some("behavior"),
        ),
        (
            "bad symbols",
            "default",
            with(&|t| t["symbols"] = json!([0, 0, 0, 0, 3])),
            422,
            "invalid_trial",
            Some("symbols[4]"),
        ),
        (
            "malformed JSON",
            "default",
            raw("{\"motor_command\": [0,0"),
            400,
            "invalid_json",
            None,
        ),
        (
            "trailing garbage",
            "default",
            raw(&format!("{good_text} extra")),
            400,
            "invalid_json",
            None,
        ),
        (
            "empty body",
            "default",
            Vec::new(),
            400,
            "invalid_json",
            None,
        ),
        (
            "not an object",
            "default",
            raw("[1,2,3]"),
            422,
            "invalid_field",
            None,
        ),
        (
            "deep nesting",
            "default",
            raw(&format!("{{\"x\":{}", "[".repeat(20_000))),
            400,
            "invalid_json",
            None,
        ),
        (
            "over the body limit",
            "default",
            huge_steps,
            413,
            "payload_too_large",
            None,
        ),
        (
            "unknown scene",
            "nowhere",
            with(&|_| {}),
            404,
            "not_found",
            Some("scene"),
        ),
    ];
    for (what, scene, body, status, code, field) in cases {
        let r = svc
            .post_raw(&format!("/v1/scenes/{scene}/trials"), body)
            .await;
        assert_eq!(r.status(), status, "{what}");
        let e = error_of(r, status).await;
        assert_eq!(e["code"], code, "{what}: {e}");
        if let Some(f) = field {
            assert_eq!(e["field"], f, "{what}: {e}");
        }
        assert_eq!(svc.counts().await, before, "{what} stored something");
    }
    // A bad Idempotency-Key header on a good trial.
    let r = svc
        .client
        .post(svc.url("/v1/scenes/default/trials"))
        .header("idempotency-key", "")
        .json(&good)
        .send()
        .await
        .unwrap();
    assert_eq!(error_of(r, 400).await["field"], "Idempotency-Key");
    // Bad scenes.
    for (body, status, field) in [
        (
            json!({"name": "a/b", "object_kind": "box"}),
            422,
            Some("name"),
        ),
        (
            json!({"name": "ok", "object_kind": "box", "colour": "red"}),
            422,
            None,
        ),
        (
            json!({"name": "ok", "object_kind": "box", "settings": [1]}),
            422,
            Some("settings"),
        ),
        (
            json!({"name": "default", "object_kind": "box"}),
            409,
            Some("name"),
        ),
    ] {
        let e = error_of(svc.post("/v1/scenes", &body).await, status).await;
        if let Some(f) = field {
            assert_eq!(e["field"], f, "{body}");
        }
    }
    // Bad paths and queries, wrong methods, unknown routes: JSON errors too.
    error_of(svc.get("/v1/scenes/default/trials/abc").await, 400).await;
    error_of(svc.get("/v1/scenes/default/trials?limit=0").await, 400).await;
    error_of(svc.get("/v1/scenes/default/trials?after=x").await, 400).await;
    error_of(svc.get("/v1/nothing").await, 404).await;
    let r = svc.client.put(svc.url("/v1/scenes")).send().await.unwrap();
    assert_eq!(error_of(r, 405).await["code"], "method_not_allowed");
    assert_eq!(svc.counts().await, before);

    let metrics = svc.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("pushlearn_trials_refused_total{code=\"invalid_trial\"} 4"),
        "{metrics}"
    );
    // The good trial itself is still accepted.
    assert_eq!(
        svc.post("/v1/scenes/default/trials", &good).await.status(),
        201
    );
    svc.stop().await;
}

#[tokio::test]
async fn idempotent_retries_store_nothing_new() {
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start(test_config(dir.path())).await;
    let post = |key: &'static str, scene: &'static str, body: Value| {
        let req = svc
            .client
            .post(svc.url(&format!("/v1/scenes/{scene}/trials")))
            .header("idempotency-key", key)
            .json(&body);
        async move { req.send().await.unwrap() }
    };
    let first = post("push-1", "default", trial(5, 0.1)).await;
    assert_eq!(first.status(), 201);
    assert!(first.headers().get("idempotent-replayed").is_none());
    let first: Value = first.json().await.unwrap();
    for _ in 0..3 {
        let again = post("push-1", "default", trial(5, 0.1)).await;
        assert_eq!(again.status(), 201);
        assert_eq!(again.headers()["idempotent-replayed"], "true");
        assert_eq!(again.json::<Value>().await.unwrap(), first);
    }
    let counts = svc.counts().await;
    assert_eq!(
        (
            counts.trials,
            counts.training_queue,
            counts.idempotency_keys
        ),
        (1, 1, 1)
    );
    // Same key, different trial: refused, nothing stored.
    let e = error_of(post("push-1", "default", trial(5, 0.2)).await, 422).await;
    assert_eq!(e["code"], "idempotency_key_reused");
    assert_eq!(svc.counts().await, counts);
    // Keys are scoped to their scene.
    svc.post(
        "/v1/scenes",
        &json!({"name": "other", "object_kind": "box"}),
    )
    .await;
    let other: Value = post("push-1", "other", trial(5, 0.1))
        .await
        .json()
        .await
        .unwrap();
    assert_ne!(other["id"], first["id"]);
    // Concurrent retries of one new key store it once.
    let replies = futures_join(
        (0..8)
            .map(|_| post("push-2", "default", trial(6, 0.3)))
            .collect(),
    )
    .await;
    let ids: std::collections::BTreeSet<i64> = {
        let mut ids = std::collections::BTreeSet::new();
        for r in replies {
            assert_eq!(r.status(), 201);
            ids.insert(r.json::<Value>().await.unwrap()["id"].as_i64().unwrap());
        }
        ids
    };
    assert_eq!(ids.len(), 1);
    assert_eq!(svc.counts().await.trials, 3);
    svc.stop().await;
}

/// Runs futures concurrently on the test's runtime.
async fn futures_join<F>(futures: Vec<F>) -> Vec<F::Output>
where
    F: std::future::Future + Send + 'static,
    F::Output: Send + 'static,
{
    let handles: Vec<_> = futures.into_iter().map(tokio::spawn).collect();
    let mut out = Vec::new();
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}

#[tokio::test]
async fn auth_roles_and_the_loopback_rule() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.auth.tokens = vec![
        TokenConfig {
            token: "robot-token-1".into(),
            role: Role::Write,
        },
        TokenConfig {
            token: "dash-token-1".into(),
            role: Role::Read,
        },
    ];
    let svc = TestService::start(config).await;
    let with = |req: reqwest::RequestBuilder, token: Option<&str>| match token {
        Some(t) => req.bearer_auth(t),
        None => req,
    };
    for token in [None, Some("wrong-token"), Some("robot-token-")] {
        let r = with(svc.client.get(svc.url("/v1/scenes")), token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.headers()["www-authenticate"], "Bearer");
        assert_eq!(error_of(r, 401).await["code"], "unauthorized");
        let r = with(svc.client.post(svc.url("/v1/scenes/default/trials")), token)
            .json(&trial(5, 0.1))
            .send()
            .await
            .unwrap();
        error_of(r, 401).await;
        let r = with(svc.client.get(svc.url("/metrics")), token)
            .send()
            .await
            .unwrap();
        error_of(r, 401).await;
    }
    // Probes stay open.
    assert_eq!(svc.get("/healthz").await.status(), 200);
    assert_eq!(svc.get("/readyz").await.status(), 200);
    // Read token: GET yes, POST no.
    let r = svc
        .client
        .get(svc.url("/v1/scenes/default"))
        .bearer_auth("dash-token-1")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = svc
        .client
        .get(svc.url("/metrics"))
        .bearer_auth("dash-token-1")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = svc
        .client
        .post(svc.url("/v1/scenes/default/trials"))
        .bearer_auth("dash-token-1")
        .json(&trial(5, 0.1))
        .send()
        .await
        .unwrap();
    assert_eq!(error_of(r, 403).await["code"], "forbidden");
    let r = svc
        .client
        .post(svc.url("/v1/scenes"))
        .bearer_auth("dash-token-1")
        .json(&json!({"name": "x", "object_kind": "box"}))
        .send()
        .await
        .unwrap();
    error_of(r, 403).await;
    assert_eq!(svc.counts().await.trials, 0);
    // Write token: both.
    let r = svc
        .client
        .post(svc.url("/v1/scenes/default/trials"))
        .bearer_auth("robot-token-1")
        .json(&trial(5, 0.1))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let r = svc
        .client
        .get(svc.url("/v1/scenes/default"))
        .bearer_auth("robot-token-1")
        .send()
        .await
        .unwrap();
    assert_eq!(r.json::<Value>().await.unwrap()["trials"], 1);
    svc.stop().await;

    // Without tokens, only loopback.
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.server.listen = "0.0.0.0:0".parse().unwrap();
    match Service::new(config).start().await {
        Err(e @ StartError::Insecure { .. }) => assert!(e.to_string().contains("loopback"), "{e}"),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("listened on 0.0.0.0 without tokens"),
    }
}

/// A test job: records what it was given and produces a model whose bytes are the trial ids.
#[derive(Default)]
struct Recorder {
    batches: Mutex<Vec<(i64, Vec<i64>, i64)>>,
    fail_first: Mutex<u32>,
}

impl TrainingJob for Recorder {
    fn run(&self, input: JobInput) -> Result<JobOutput, JobError> {
        {
            let mut fail = self.fail_first.lock().unwrap();
            if *fail > 0 {
                *fail -= 1;
                return Err("injected failure".into());
            }
        }
        let ids: Vec<i64> = input.trials.iter().map(|t| t.id).collect();
        self.batches
            .lock()
            .unwrap()
            .push((input.region.0, ids.clone(), input.next_version));
        let mut live = SceneModel::new(LearnerParams::default());
        live.region_versions.insert(0, input.next_version);
        Ok(JobOutput {
            model: Some(TrainedModel {
                rows: vec![ModelArtifact {
                    region: RegionKey::ROOT,
                    version: input.next_version,
                    format: "test-trial-ids+json".into(),
                    blob: serde_json::to_vec(&ids)?,
                }],
                replace_all: false,
                live: Arc::new(live),
            }),
            message: None,
        })
    }
}

#[tokio::test]
async fn worker_debounces_trains_off_runtime_and_publishes() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.training.debounce_ms = 150;
    config.training.max_delay_ms = 2000;
    let job = Arc::new(Recorder::default());
    *job.fail_first.lock().unwrap() = 1;
    let svc = TestService::start_with(config, job.clone()).await;
    for k in 0..6 {
        assert_eq!(
            svc.post("/v1/scenes/default/trials", &trial(5, k as f64))
                .await
                .status(),
            201
        );
    }
    svc.wait_queue_empty(Duration::from_secs(10)).await;
    let batches = job.batches.lock().unwrap().clone();
    // Posted within the debounce window: one failed attempt, then one batch of all six.
    assert_eq!(batches.len(), 1, "{batches:?}");
    assert_eq!(batches[0].1.len(), 6);
    assert_eq!(batches[0].2, 1);
    let scene = svc.get_json("/v1/scenes/default").await;
    assert_eq!(scene["model_version"], 1);
    assert_eq!(
        scene["model_versions"],
        json!([{"region": 0, "version": 1}])
    );
    assert_eq!(scene["queue_pending"], 0);
    let models = svc.running.state.models.load();
    let scene = models.scene(SceneId(1)).expect("published");
    assert_eq!(scene.version, 1);
    let stored = svc
        .running
        .state
        .store
        .scene_model_rows(SceneId(1))
        .await
        .unwrap();
    assert_eq!(stored.len(), 1);
    assert_eq!(stored[0].blob, serde_json::to_vec(&batches[0].1).unwrap());
    let runs = svc
        .running
        .state
        .store
        .training_runs(SceneId(1), 10)
        .await
        .unwrap();
    let outcomes: Vec<RunOutcome> = runs.iter().map(|r| r.outcome).collect();
    assert_eq!(outcomes, [RunOutcome::Ok, RunOutcome::Failed]);
    let metrics = svc.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("pushlearn_model_version{scene=\"default\",region=\"0\"} 1"),
        "{metrics}"
    );
    assert!(
        metrics.contains("pushlearn_training_runs_total{outcome=\"failed\"} 1"),
        "{metrics}"
    );
    // The next trial makes version 2 with just that trial.
    let r: Value = svc
        .post("/v1/scenes/default/trials", &trial(5, 9.0))
        .await
        .json()
        .await
        .unwrap();
    svc.wait_queue_empty(Duration::from_secs(10)).await;
    let last = job.batches.lock().unwrap().last().cloned().unwrap();
    assert_eq!(last.1, vec![r["id"].as_i64().unwrap()]);
    assert_eq!(last.2, 2);
    assert_eq!(svc.get_json("/v1/scenes/default").await["model_version"], 2);
    svc.stop().await;
}

#[tokio::test]
async fn restart_keeps_everything_and_resumes_pending_work() {
    let dir = tempfile::tempdir().unwrap();
    // First life: a debounce so long that nothing trains before the shutdown.
    let mut config = test_config(dir.path());
    config.training.debounce_ms = 60_000;
    config.training.max_delay_ms = 60_000;
    let svc = TestService::start(config).await;
    let mut ids = Vec::new();
    for k in 0..4 {
        let r = svc
            .client
            .post(svc.url("/v1/scenes/default/trials"))
            .header("idempotency-key", format!("key-{k}"))
            .json(&trial(5, k as f64))
            .send()
            .await
            .unwrap();
        ids.push(r.json::<Value>().await.unwrap()["id"].as_i64().unwrap());
    }
    svc.post("/v1/scenes", &json!({"name": "kept", "object_kind": "box"}))
        .await;
    let before = svc.counts().await;
    assert_eq!(svc.running.state.store.queue_depth().await.unwrap(), 4);
    svc.stop().await;

    // Second life on the same data, with a job and a short debounce.
    let job = Arc::new(Recorder::default());
    let svc = TestService::start_with(test_config(dir.path()), job.clone()).await;
    assert_eq!(svc.counts().await, before);
    assert_eq!(svc.get_json("/v1/scenes/kept").await["object_kind"], "box");
    svc.wait_queue_empty(Duration::from_secs(10)).await;
    let trained: Vec<i64> = job
        .batches
        .lock()
        .unwrap()
        .iter()
        .flat_map(|b| b.1.clone())
        .collect();
    assert_eq!(trained, ids, "the pending work resumed");
    // Idempotency keys survived too.
    let r = svc
        .client
        .post(svc.url("/v1/scenes/default/trials"))
        .header("idempotency-key", "key-2")
        .json(&trial(5, 2.0))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["idempotent-replayed"], "true");
    assert_eq!(r.json::<Value>().await.unwrap()["id"], ids[2]);
    let page = svc.get_json("/v1/scenes/default/trials").await;
    assert_eq!(page["trials"].as_array().unwrap().len(), 4);
    svc.stop().await;
}

#[tokio::test]
async fn slow_requests_time_out_and_store_nothing() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.server.request_timeout_ms = 200;
    let svc = TestService::start(config).await;
    let before = svc.counts().await;
    // A client that announces 1000 bytes and sends a few, then stalls.
    let mut stream = tokio::net::TcpStream::connect(svc.running.addr)
        .await
        .unwrap();
    stream
        .write_all(
            b"POST /v1/scenes/default/trials HTTP/1.1\r\nHost: test\r\n\
              Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"motor_command\":",
        )
        .await
        .unwrap();
    let started = std::time::Instant::now();
    let mut reply = Vec::new();
    let mut buf = [0u8; 1024];
    while !String::from_utf8_lossy(&reply).contains("}}") {
        let n = tokio::time::timeout(Duration::from_secs(5), stream.read(&mut buf))
            .await
            .expect("an answer within 5 s")
            .unwrap();
        if n == 0 {
            break;
        }
        reply.extend_from_slice(&buf[..n]);
    }
    let reply = String::from_utf8_lossy(&reply);
    assert!(reply.starts_with("HTTP/1.1 503"), "{reply}");
    assert!(reply.contains("\"code\":\"timeout\""), "{reply}");
    assert!(started.elapsed() >= Duration::from_millis(150));
    assert_eq!(svc.counts().await, before);
    // Normal requests are unaffected.
    assert_eq!(
        svc.post("/v1/scenes/default/trials", &trial(5, 0.1))
            .await
            .status(),
        201
    );
    svc.stop().await;
}
