//! The service with the real learner, over HTTP on an ephemeral port with a temporary SQLite
//! file: 503 before a model, model versions rising as simulated trials arrive, predictions
//! that beat persistence, the region tree, machines, history, retraining, reload after a
//! restart, and a corrupt model row relearnt instead of crashing the service.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::common::{TestService, error_of, test_config};
use pushlearn::config::Config;
use pushlearn::experiments::push::random_trials;
use pushlearn::learning::params::LearnerParams;
use pushlearn::sim::{ObjectKind, SceneConfig, Simulator};
use pushlearn::training::LearnerJob;
use pushlearn::trial::Trial;
use serde_json::{Value, json};

const SCENE: &str = "/v1/scenes/default";

fn config(dir: &std::path::Path) -> Config {
    let mut c = test_config(dir);
    c.server.body_limit_bytes = 1 << 20;
    c.trials.max_steps = 2000;
    c.training.max_batch = 8;
    c
}

fn job() -> Arc<LearnerJob> {
    Arc::new(LearnerJob::new(LearnerParams::default()))
}

fn trials(n: usize, seed: u64) -> Vec<Trial> {
    let sim = Simulator::new(ObjectKind::Polyflap, SceneConfig::default());
    random_trials(&sim, n, seed, None)
}

/// Waits until the scene's published model has learnt `n` trials.
async fn wait_learnt(svc: &TestService, n: usize, limit: Duration) -> Value {
    let start = Instant::now();
    loop {
        let scene = svc.get_json(SCENE).await;
        if scene["trials_learnt"].as_u64().unwrap() as usize >= n {
            return scene;
        }
        assert!(
            start.elapsed() < limit,
            "only {} of {n} trials learnt after {limit:?}: {scene}",
            scene["trials_learnt"]
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn post_trial(svc: &TestService, t: &Trial) {
    let r = svc
        .post(
            &format!("{SCENE}/trials"),
            &serde_json::to_value(t).unwrap(),
        )
        .await;
    assert_eq!(r.status(), 201);
}

fn step_body(t: &Trial, upto: usize) -> Value {
    json!({"motor_command": t.motor_command, "steps": &t.steps[..=upto]})
}

fn trajectory_body(t: &Trial) -> Value {
    json!({
        "motor_command": t.motor_command,
        "initial_object": t.steps[0].object,
        "finger": t.steps.iter().map(|s| s.finger).collect::<Vec<_>>(),
    })
}

fn position_error(a: &[f64], b: &[f64; 6]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

#[tokio::test]
async fn learns_from_posted_trials_and_serves_predictions() {
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start_with(config(dir.path()), job()).await;
    let train = trials(40, 3);
    let fresh = trials(6, 99);

    // Before any model: 503 with a clear code, and a random action all the same.
    let e = error_of(
        svc.post(&format!("{SCENE}/predict/step"), &step_body(&fresh[0], 3))
            .await,
        503,
    )
    .await;
    assert_eq!(e["code"], "no_model");
    let next = svc.post(&format!("{SCENE}/actions/next"), &json!({})).await;
    assert_eq!(next.status(), 200);
    let next: Value = next.json().await.unwrap();
    assert_eq!(next["region"], 0);
    assert_eq!(next["motor_command"].as_array().unwrap().len(), 6);
    assert_eq!(
        svc.get_json(&format!("{SCENE}/regions")).await["regions"],
        json!([])
    );

    let mut versions = Vec::new();
    for (k, t) in train.iter().enumerate() {
        post_trial(&svc, t).await;
        if k % 10 == 9 {
            let scene = wait_learnt(&svc, k + 1, Duration::from_secs(120)).await;
            versions.push(scene["model_version"].as_i64().unwrap());
        }
    }
    assert!(
        versions.windows(2).all(|w| w[1] > w[0]),
        "model versions rise: {versions:?}"
    );
    let scene = svc.get_json(SCENE).await;
    assert_eq!(scene["trials"], 40);
    assert!(
        scene["regions"].as_u64().unwrap() >= 2,
        "regions split: {scene}"
    );
    assert!(scene["machine_states"].as_u64().unwrap() >= 2, "{scene}");

    // One-step predictions over HTTP beat persistence on fresh trials.
    let (mut model_err, mut persist_err, mut n) = (0.0, 0.0, 0);
    for t in &fresh {
        for upto in (2..t.steps.len() - 1).step_by(3) {
            let r = svc
                .post(&format!("{SCENE}/predict/step"), &step_body(t, upto))
                .await;
            assert_eq!(r.status(), 200);
            let f: Value = r.json().await.unwrap();
            let object: Vec<f64> = serde_json::from_value(f["object"].clone()).unwrap();
            let p: f64 = f["output_distribution"]
                .as_array()
                .unwrap()
                .iter()
                .map(|o| o["p"].as_f64().unwrap())
                .sum();
            assert!((p - 1.0).abs() < 1e-6, "distribution sums to {p}");
            model_err += position_error(&object, &t.steps[upto + 1].object);
            persist_err += position_error(&t.steps[upto].object, &t.steps[upto + 1].object);
            n += 1;
        }
    }
    assert!(n > 50);
    assert!(
        model_err < 0.8 * persist_err,
        "mean position error {:.2} mm against persistence {:.2} mm",
        1000.0 * model_err / n as f64,
        1000.0 * persist_err / n as f64
    );

    // Long-term and concept predictions have the shapes of the contract.
    let t = &fresh[0];
    let traj: Value = svc
        .post(&format!("{SCENE}/predict/trajectory"), &trajectory_body(t))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(traj["objects"].as_array().unwrap().len(), t.steps.len());
    let concept: Value = svc
        .post(&format!("{SCENE}/predict/concept"), &trajectory_body(t))
        .await
        .json()
        .await
        .unwrap();
    let p = &concept["probabilities"];
    let total = p["sliding"].as_f64().unwrap()
        + p["flipping"].as_f64().unwrap()
        + p["tilting"].as_f64().unwrap();
    assert!((total - 1.0).abs() < 1e-6, "{concept}");
    assert!(["sliding", "flipping", "tilting"].contains(&concept["behavior"].as_str().unwrap()));
    // A finger path of one pose is refused, naming the field.
    let mut bad = trajectory_body(t);
    bad["finger"] = json!([t.steps[0].finger]);
    let e = error_of(
        svc.post(&format!("{SCENE}/predict/trajectory"), &bad).await,
        422,
    )
    .await;
    assert_eq!(e["field"], "finger");

    // The region tree, a machine in both formats, the history.
    let regions = svc.get_json(&format!("{SCENE}/regions")).await;
    let leaf = regions["regions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["leaf"] == true && r["states"].as_u64().unwrap() > 0)
        .expect("a leaf with a machine")
        .clone();
    let id = leaf["id"].as_i64().unwrap();
    let m = svc.get_json(&format!("{SCENE}/regions/{id}/machine")).await;
    assert_eq!(m["states"], leaf["states"]);
    assert!(!m["transitions"].as_array().unwrap().is_empty());
    let dot = svc
        .get(&format!(
            "{SCENE}/regions/{id}/machine?format=dot&kind=concept"
        ))
        .await;
    assert_eq!(dot.status(), 200);
    assert!(dot.text().await.unwrap().starts_with("digraph"));
    error_of(svc.get(&format!("{SCENE}/regions/999/machine")).await, 404).await;
    error_of(
        svc.get(&format!("{SCENE}/regions/{id}/machine?format=png"))
            .await,
        400,
    )
    .await;

    let history = svc.get_json(&format!("{SCENE}/metrics/history")).await;
    assert_eq!(history["actions"].as_array().unwrap().len(), 40);
    assert!(!history["norm_error_l"].as_array().unwrap().is_empty());
    let validation = history["validation"].as_array().unwrap();
    assert!(validation.len() >= 10, "{history}");
    // Beside persistence, constant velocity and the references fitted on the trials before
    // (all but the first validated batch have them), each a real NRMSE.
    let with_refs: Vec<&Value> = validation
        .iter()
        .filter(|v| v["knn_step"].is_f64())
        .collect();
    assert!(with_refs.len() >= validation.len() / 2, "{history}");
    for v in &with_refs {
        for field in ["knn_step", "nearest_action_long", "velocity_step"] {
            let x = v[field].as_f64().unwrap_or(-1.0);
            assert!(x > 0.0 && x < 10.0, "{field}: {v}");
        }
    }
    // 40 trials are inside the default warm-up of 100: without an ε of its own a client gets
    // random pushes only (at ε = 0.3, 20 in a row would happen once in 10¹⁰).
    for _ in 0..20 {
        let next: Value = svc
            .post(&format!("{SCENE}/actions/next"), &json!({}))
            .await
            .json()
            .await
            .unwrap();
        assert_eq!(next["mode"], "random", "{next}");
    }
    // Greedy choice goes to a region that exists in the tree.
    let next: Value = svc
        .post(&format!("{SCENE}/actions/next"), &json!({"epsilon": 0.0}))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(next["mode"], "greedy");
    let leaves: Vec<i64> = regions["regions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["leaf"] == true)
        .map(|r| r["id"].as_i64().unwrap())
        .collect();
    assert!(leaves.contains(&next["region"].as_i64().unwrap()), "{next}");
    let e = error_of(
        svc.post(&format!("{SCENE}/actions/next"), &json!({"epsilon": 2}))
            .await,
        422,
    )
    .await;
    assert_eq!(e["field"], "epsilon");

    let metrics = svc.get("/metrics").await.text().await.unwrap();
    assert!(metrics.contains("pushlearn_norm_error_l{"), "{metrics}");
    assert!(metrics.contains("pushlearn_reanchor_rate{"));

    // A retrain re-extracts every machine and publishes a new version.
    let before = svc.get_json(SCENE).await["model_version"].as_i64().unwrap();
    let r = svc.post(&format!("{SCENE}/retrain"), &json!({})).await;
    assert_eq!(r.status(), 202);
    svc.wait_queue_empty(Duration::from_secs(60)).await;
    // The model is published just after its queue row is closed: wait for the swap.
    let started = Instant::now();
    let mut after = before;
    while after == before && started.elapsed() < Duration::from_secs(10) {
        tokio::time::sleep(Duration::from_millis(20)).await;
        after = svc.get_json(SCENE).await["model_version"].as_i64().unwrap();
    }
    assert_eq!(after, before + 1);

    svc.stop().await;
}

/// A restart loads the stored model instead of relearning it and predicts identically; a corrupt
/// model row is reported, counted and relearnt from the stored trials instead of crashing.
#[tokio::test]
async fn a_restart_loads_the_model_and_a_corrupt_row_is_relearnt() {
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start_with(config(dir.path()), job()).await;
    let train = trials(20, 4);
    for t in &train {
        post_trial(&svc, t).await;
    }
    let scene = wait_learnt(&svc, 20, Duration::from_secs(120)).await;
    let after = scene["model_version"].as_i64().unwrap();
    let probe = step_body(&trials(2, 99)[1], 10);
    // Restart on the same data: the model is loaded, not relearnt, and predicts identically.
    let expected = svc
        .post(&format!("{SCENE}/predict/step"), &probe)
        .await
        .text()
        .await
        .unwrap();
    svc.stop().await;
    let svc = TestService::start_with(config(dir.path()), job()).await;
    let scene = svc.get_json(SCENE).await;
    assert_eq!(scene["model_version"], after);
    assert_eq!(scene["trials_learnt"], 20);
    let again = svc
        .post(&format!("{SCENE}/predict/step"), &probe)
        .await
        .text()
        .await
        .unwrap();
    assert_eq!(again, expected);
    // The loaded model keeps no training state: learning on reads it back from the rows.
    for t in &trials(4, 5) {
        post_trial(&svc, t).await;
    }
    let scene = wait_learnt(&svc, 24, Duration::from_secs(120)).await;
    let after = scene["model_version"].as_i64().unwrap();
    svc.stop().await;

    // A corrupt model row: reported, counted, relearnt from the stored trials.
    {
        let store = pushlearn::store::Store::open(dir.path(), 1, "polyflap")
            .await
            .unwrap();
        // Start-up reads the rows in pages: together they are the scene's rows.
        let scene = pushlearn::store::SceneId(1);
        let all = store.scene_model_rows(scene).await.unwrap();
        let mut paged = Vec::new();
        let mut last = pushlearn::store::RegionKey(i64::MIN);
        loop {
            let page = store.scene_model_rows_page(scene, last, 2).await.unwrap();
            let Some(r) = page.last() else { break };
            last = r.region;
            paged.extend(page);
        }
        assert!(all.len() > 2, "{} rows", all.len());
        assert_eq!(paged, all);
        let runs = store.training_runs(scene, 50).await.unwrap();
        assert!(
            runs.iter()
                .all(|r| r.outcome == pushlearn::store::RunOutcome::Ok),
            "{runs:?}"
        );
        sqlx::query("UPDATE models SET blob = x'00ff' WHERE version = ?")
            .bind(after)
            .execute(store.pool())
            .await
            .unwrap();
        store.close().await;
    }
    let svc = TestService::start_with(config(dir.path()), job()).await;
    let metrics = svc.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("pushlearn_model_load_failures_total 1"),
        "{metrics}"
    );
    let scene = wait_learnt(&svc, 24, Duration::from_secs(120)).await;
    assert!(scene["model_version"].as_i64().unwrap() > after);
    let r = svc.post(&format!("{SCENE}/predict/step"), &probe).await;
    assert_eq!(r.status(), 200);
    svc.stop().await;
}

/// The newest stored model row of a region key: (version, format, bytes), read beside the
/// running service.
/// The service's database, opened read-only beside it.
async fn read_only(dir: &std::path::Path) -> sqlx::SqlitePool {
    let opts = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(dir.join("pushlearn.sqlite3"))
        .read_only(true);
    sqlx::SqlitePool::connect_with(opts).await.unwrap()
}

async fn newest_row(dir: &std::path::Path, key: i64) -> Option<(i64, String, i64)> {
    let pool = read_only(dir).await;
    let row = sqlx::query_as(
        "SELECT version, format, LENGTH(blob) FROM models WHERE region = ?
         ORDER BY version DESC LIMIT 1",
    )
    .bind(key)
    .fetch_optional(&pool)
    .await
    .unwrap();
    pool.close().await;
    row
}

async fn region_trials(svc: &TestService) -> u64 {
    svc.get_json(&format!("{SCENE}/regions")).await["regions"][0]["trials"]
        .as_u64()
        .unwrap()
}

#[tokio::test]
async fn a_trial_the_reservoir_rejects_writes_a_history_row_that_a_restart_reads() {
    // One region that keeps 3 trials: from the 4th on, most trials are rejected, and a batch of
    // rejected trials changes only the region's history.
    let job = || {
        Arc::new(LearnerJob::new(LearnerParams {
            phi: 3,
            max_region_trials: 3,
            refit_share: 0.0,
            max_leaves: 1,
            scaling_trials: 3,
            ..LearnerParams::default()
        }))
    };
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start_with(config(dir.path()), job()).await;
    // One trial per batch, until the region's newest write is a history row.
    let train = trials(40, 7);
    // The first 3 wait for the normalisation, which they fit.
    for t in &train[..3] {
        post_trial(&svc, t).await;
    }
    wait_learnt(&svc, 3, Duration::from_secs(60)).await;
    let mut posted = 3;
    let (region, history) = loop {
        assert!(posted < train.len(), "no trial was rejected");
        post_trial(&svc, &train[posted]).await;
        posted += 1;
        wait_learnt(&svc, posted, Duration::from_secs(60)).await;
        let region = newest_row(dir.path(), 0).await.unwrap();
        if let Some(h) = newest_row(dir.path(), -2).await.filter(|h| h.0 > region.0) {
            break (region, h);
        }
    };
    assert!(posted > 3, "{posted}");
    assert_eq!(history.1, "pushlearn-region-history-v1+msgpack");
    assert_eq!(region.1, "pushlearn-region-v2+msgpack");
    assert!(
        history.2 * 10 < region.2,
        "a history row of {} bytes, a region row of {}",
        history.2,
        region.2
    );
    assert_eq!(region_trials(&svc).await, posted as u64);
    // The region row counts fewer trials than the history row after it: the restart must read
    // both, and learns on from the region row's training state.
    svc.stop().await;
    let svc = TestService::start_with(config(dir.path()), job()).await;
    assert_eq!(region_trials(&svc).await, posted as u64);
    post_trial(&svc, &train[posted]).await;
    wait_learnt(&svc, posted + 1, Duration::from_secs(60)).await;
    assert_eq!(region_trials(&svc).await, posted as u64 + 1);
    let history = svc.get_json(&format!("{SCENE}/metrics/history")).await;
    let runs = history["training_runs"].as_array().unwrap();
    assert!(
        !runs.is_empty() && runs.iter().all(|r| r["outcome"] == "ok"),
        "{runs:?}"
    );
    svc.stop().await;
}

/// The newest row of `key` (a region, or a history row's key), decoded.
async fn newest_blob<T: serde::de::DeserializeOwned>(dir: &std::path::Path, key: i64) -> (i64, T) {
    let pool = read_only(dir).await;
    let (version, blob): (i64, Vec<u8>) = sqlx::query_as(
        "SELECT version, blob FROM models WHERE region = ? ORDER BY version DESC LIMIT 1",
    )
    .bind(key)
    .fetch_one(&pool)
    .await
    .unwrap();
    pool.close().await;
    (version, rmp_serde::from_slice(&blob).unwrap())
}

#[tokio::test]
async fn trials_a_full_reservoir_takes_without_a_refit_are_kept_across_a_restart() {
    // One region of 3 trials that never refits once full: every trial after the 3rd writes only
    // its history row, which then carries the reservoir's keys. The keys must be the library
    // learner's for the same trials, before and after a restart.
    use pushlearn::learning::learner::Learner;
    use pushlearn::learning::model::{RegionHistory, RegionModel};
    let params = LearnerParams {
        phi: 3,
        max_region_trials: 3,
        refit_share: 1000.0,
        max_leaves: 1,
        scaling_trials: 3,
        ..LearnerParams::default()
    };
    let job = || Arc::new(LearnerJob::new(params.clone()));
    let mut library = Learner::new(params.clone());
    let dir = tempfile::tempdir().unwrap();
    let svc = TestService::start_with(config(dir.path()), job()).await;
    let train = trials(24, 11);
    let mut learn = |k: usize| {
        // The service names a trial by its row id: 1, 2, … in the order they were posted.
        library.learn_keyed(k as u64 + 1, train[k].clone()).unwrap();
        library.region(0).unwrap().trials.clone()
    };
    let mut expected = Vec::new();
    for (k, t) in train[..16].iter().enumerate() {
        post_trial(&svc, t).await;
        // The first 3 wait for the normalisation, which they fit.
        if k >= 2 {
            wait_learnt(&svc, k + 1, Duration::from_secs(60)).await;
        }
        expected = learn(k);
    }
    let (region_version, region): (i64, RegionModel) = newest_blob(dir.path(), 0).await;
    let (history_version, history): (i64, RegionHistory) = newest_blob(dir.path(), -2).await;
    assert!(history_version > region_version);
    assert_eq!(history.trials.as_ref(), Some(&expected));
    assert_ne!(
        region.trials, expected,
        "no trial entered the reservoir after its last fit"
    );
    assert!(history.unfitted > 0);
    // The service's count of the row bytes it wrote covers at least the rows still stored.
    let metrics = svc.get("/metrics").await.text().await.unwrap();
    let counted: i64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("pushlearn_model_bytes_written_total "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no model_bytes_written in {metrics}"));
    let stored: i64 = {
        let pool = read_only(dir.path()).await;
        let (n,): (i64,) = sqlx::query_as("SELECT SUM(LENGTH(blob)) FROM models")
            .fetch_one(&pool)
            .await
            .unwrap();
        pool.close().await;
        n
    };
    assert!(
        stored > 0 && counted >= stored,
        "{counted} bytes counted, {stored} stored"
    );
    svc.stop().await;
    let svc = TestService::start_with(config(dir.path()), job()).await;
    for (k, t) in train.iter().enumerate().skip(16) {
        post_trial(&svc, t).await;
        wait_learnt(&svc, k + 1, Duration::from_secs(60)).await;
        expected = learn(k);
    }
    let (_, history): (i64, RegionHistory) = newest_blob(dir.path(), -2).await;
    assert_eq!(history.trials.as_ref(), Some(&expected));
    assert_eq!(region_trials(&svc).await, train.len() as u64);
    svc.stop().await;
}
