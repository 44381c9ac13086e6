//! Crash consistency with the real binary: rounds of `pushlearn serve` on one data directory,
//! each killed with SIGKILL at a (seeded) random moment while writers post trials and the
//! worker trains. Writers retry a request that got no answer in the next life with the same
//! `Idempotency-Key` and body, as a robot would. After every restart: every trial acknowledged
//! so far is there, each exactly once, and the service answers (its stored state loads). At
//! the end, every key is acknowledged, the store holds exactly one trial per key, and the
//! training queue drains.
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use tokio::sync::Mutex;

use crate::common::{Served, serve_command, spawn_served};

const ROUNDS: usize = 8;
const WRITERS: usize = 3;

fn serve(dir: &std::path::Path) -> Served {
    let mut cmd = serve_command(dir);
    cmd.env("PUSHLEARN_LOG__LEVEL", "error")
        .env("PUSHLEARN_TRAINING__DEBOUNCE_MS", "20")
        .env("PUSHLEARN_TRAINING__MAX_DELAY_MS", "100");
    spawn_served(cmd)
}

fn body(key: usize) -> Value {
    let steps: Vec<Value> = (0..6)
        .map(|t| {
            json!({"finger": [0.1 + 0.01 * t as f64, 0.0, 0.05, 0.0, 0.0, 0.0],
                   "object": [0.2 + 0.001 * key as f64, 0.0, 0.0, 0.0, 0.0, 0.01 * t as f64]})
        })
        .collect();
    json!({"motor_command": [key as f64 * 1e-3, 0.0, 0.05, 0.0, 0.0, 0.0], "steps": steps})
}

/// Keys acknowledged (with the id the service gave) and keys sent without an answer.
#[derive(Default)]
struct Ledger {
    acked: BTreeMap<usize, i64>,
    unanswered: BTreeSet<usize>,
    next: usize,
    /// Requests sent again after a kill left them without an answer.
    retried: usize,
}

async fn stored_ids(client: &reqwest::Client, url: &str) -> Vec<i64> {
    let mut ids = Vec::new();
    let mut after = 0;
    loop {
        let page: Value = client
            .get(format!(
                "{url}/v1/scenes/default/trials?after={after}&limit=1000"
            ))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        for t in page["trials"].as_array().unwrap() {
            ids.push(t["id"].as_i64().unwrap());
        }
        match page["next_after"].as_i64() {
            Some(n) => after = n,
            None => return ids,
        }
    }
}

async fn post(client: &reqwest::Client, url: &str, key: usize) -> Option<i64> {
    let r = client
        .post(format!("{url}/v1/scenes/default/trials"))
        .header("Idempotency-Key", format!("crash-{key}"))
        .json(&body(key))
        .timeout(Duration::from_secs(5))
        .send()
        .await
        .ok()?;
    assert_eq!(r.status(), 201, "key {key}");
    let v: Value = r.json().await.ok()?;
    v["id"].as_i64()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_rounds_lose_nothing_acknowledged_and_store_each_trial_once() {
    let dir = tempfile::tempdir().unwrap();
    let client = reqwest::Client::new();
    let ledger = Arc::new(Mutex::new(Ledger::default()));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut last_version = 0;
    for round in 0..ROUNDS {
        let mut served = serve(dir.path());
        let url = served.url.clone();
        // Everything acknowledged in earlier lives is there, once.
        let ids = stored_ids(&client, &url).await;
        let unique: BTreeSet<i64> = ids.iter().copied().collect();
        assert_eq!(
            unique.len(),
            ids.len(),
            "round {round}: a trial stored twice"
        );
        for (key, id) in &ledger.lock().await.acked {
            assert!(
                unique.contains(id),
                "round {round}: acknowledged key {key} lost"
            );
        }
        // Whatever model the last life published loads again: versions never go back.
        let scene: Value = client
            .get(format!("{url}/v1/scenes/default"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let version = scene["model_version"].as_i64().unwrap_or(0);
        assert!(
            version >= last_version,
            "round {round}: model version {version} after {last_version}"
        );
        last_version = version;
        let mut writers = Vec::new();
        for _ in 0..WRITERS {
            let (client, url, ledger) = (client.clone(), url.clone(), ledger.clone());
            writers.push(tokio::spawn(async move {
                loop {
                    // Retry an unanswered key first, as a robot would after a reconnect.
                    let key = {
                        let mut l = ledger.lock().await;
                        match l.unanswered.pop_first() {
                            Some(k) => {
                                l.retried += 1;
                                k
                            }
                            None => {
                                l.next += 1;
                                l.next
                            }
                        }
                    };
                    match post(&client, &url, key).await {
                        Some(id) => {
                            {
                                let mut l = ledger.lock().await;
                                if let Some(old) = l.acked.insert(key, id) {
                                    assert_eq!(old, id, "key {key} got two ids");
                                }
                            }
                            // A robot's pace (~70 trials/s per writer), so a real learner
                            // can catch up at the end of the test.
                            tokio::time::sleep(Duration::from_millis(15)).await;
                        }
                        None => {
                            ledger.lock().await.unanswered.insert(key);
                            return;
                        }
                    }
                }
            }));
        }
        let life = Duration::from_millis(rng.random_range(100..600));
        tokio::time::sleep(life).await;
        served.kill(); // SIGKILL, mid-request for some writers
        for w in writers {
            w.await.unwrap();
        }
    }

    // Last life: finish every unanswered key, then check exactly-once and that training catches up.
    let served = serve(dir.path());
    let url = served.url.clone();
    let pending: Vec<usize> = ledger.lock().await.unanswered.iter().copied().collect();
    ledger.lock().await.retried += pending.len();
    for key in pending {
        let id = post(&client, &url, key).await.expect("answered");
        let mut l = ledger.lock().await;
        l.unanswered.remove(&key);
        l.acked.insert(key, id);
    }
    let l = ledger.lock().await;
    let ids = stored_ids(&client, &url).await;
    let acked_ids: BTreeSet<i64> = l.acked.values().copied().collect();
    assert_eq!(acked_ids.len(), l.acked.len(), "two keys share an id");
    assert_eq!(
        ids.iter().copied().collect::<BTreeSet<_>>(),
        acked_ids,
        "the store holds exactly the acknowledged trials"
    );
    assert_eq!(ids.len(), l.next, "one trial per key, no more");
    let started = Instant::now();
    loop {
        let scene: Value = client
            .get(format!("{url}/v1/scenes/default"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        // Caught up: nothing pending, and the published learner holds every stored trial
        // (its model row is written with the closing of the queue rows, so this also shows
        // that what survived the kills was whole).
        if scene["queue_pending"] == 0 {
            assert_eq!(scene["trials_learnt"], ids.len(), "{scene}");
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "training did not catch up: {scene}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let metrics = client
        .get(format!("{url}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        metrics.contains("pushlearn_model_load_failures_total 0"),
        "a stored model failed to load: {metrics}"
    );
    eprintln!(
        "crash rounds: {ROUNDS} SIGKILLs survived, {} trials acknowledged ({} re-sent after a \
         kill), 0 lost, 0 duplicated, queue drained in {:.1} s",
        l.next,
        l.retried,
        started.elapsed().as_secs_f64()
    );
    drop(served);
}
