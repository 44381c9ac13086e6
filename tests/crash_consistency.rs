//! Crash consistency of the real `pushlearn serve` binary with the real learner: a writer
//! posts simulated trials (each with its own `Idempotency-Key`, retried after a failure as a
//! robot would) while training runs, and the service is killed with SIGKILL at random moments,
//! then restarted on the same data, many times. At the end every acknowledged trial is stored
//! exactly once, the stored model loads (none is half-written) and training catches up with
//! every stored trial.
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use pushlearn::experiments::push::random_trials;
use pushlearn::sim::{ObjectKind, SceneConfig, Simulator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_pushlearn");
const ROUNDS: usize = 8;
const TRIALS: usize = 36;

fn start(data_dir: &std::path::Path) -> (Child, String) {
    let mut child = Command::new(BIN)
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(data_dir)
        .env("PUSHLEARN_LOG__LEVEL", "error")
        .env("PUSHLEARN_TRAINING__DEBOUNCE_MS", "20")
        .env("PUSHLEARN_TRAINING__MAX_DELAY_MS", "100")
        .env("PUSHLEARN_TRAINING__MAX_BATCH", "3")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("binary starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_owned();
    (child, url)
}

async fn scene(client: &reqwest::Client, url: &str) -> Value {
    client
        .get(format!("{url}/v1/scenes/default"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

#[tokio::test]
async fn sigkill_at_random_moments_loses_nothing_and_training_catches_up() {
    let sim = Simulator::new(ObjectKind::Polyflap, SceneConfig::default());
    let trials = random_trials(&sim, TRIALS, 7, None);
    let dir = tempfile::tempdir().unwrap();
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(10))
        .build()
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // acknowledged[k]: the id the service gave trial k.
    let mut acknowledged: Vec<Option<i64>> = vec![None; TRIALS];
    let mut next = 0;
    let mut kills_during_training = 0;
    for _round in 0..ROUNDS {
        let (mut child, url) = start(dir.path());
        let kill_at = Instant::now() + Duration::from_millis(rng.random_range(300..2500));
        while Instant::now() < kill_at && next < TRIALS {
            let body = serde_json::to_value(&trials[next]).unwrap();
            let r = client
                .post(format!("{url}/v1/scenes/default/trials"))
                .header("Idempotency-Key", format!("trial-{next}"))
                .json(&body)
                .send()
                .await;
            if let Ok(r) = r {
                assert_eq!(r.status(), 201);
                let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
                // A retry of an acknowledged key must return the same id.
                if let Some(first) = acknowledged[next] {
                    assert_eq!(first, id);
                }
                acknowledged[next] = Some(id);
                next += 1;
            }
        }
        if scene(&client, &url).await["queue_pending"]
            .as_i64()
            .unwrap()
            > 0
        {
            kills_during_training += 1;
        }
        // Let training get going when the writer is done, so later kills hit it too.
        tokio::time::sleep(Duration::from_millis(rng.random_range(0..800))).await;
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
    }

    // Last life: finish posting (retrying keys the writer was unsure about), then catch up.
    let (child, url) = start(dir.path());
    for (k, trial) in trials.iter().enumerate().skip(next) {
        let r = client
            .post(format!("{url}/v1/scenes/default/trials"))
            .header("Idempotency-Key", format!("trial-{k}"))
            .json(&serde_json::to_value(trial).unwrap())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        acknowledged[k] = Some(r.json::<Value>().await.unwrap()["id"].as_i64().unwrap());
    }
    let page: Value = client
        .get(format!("{url}/v1/scenes/default/trials?limit=1000"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let stored: Vec<i64> = page["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_i64().unwrap())
        .collect();
    let expected: Vec<i64> = acknowledged.iter().map(|a| a.unwrap()).collect();
    assert_eq!(
        stored, expected,
        "every acknowledged trial, exactly once, in order"
    );
    for (t, trial) in page["trials"].as_array().unwrap().iter().zip(&trials) {
        assert_eq!(
            t["motor_command"],
            serde_json::to_value(trial.motor_command).unwrap()
        );
    }
    let started = Instant::now();
    let final_scene = loop {
        let s = scene(&client, &url).await;
        if s["queue_pending"] == 0 && s["trials_learnt"] == TRIALS {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(240),
            "training did not catch up: {s}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let metrics = client
        .get(format!("{url}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        !metrics.contains("pushlearn_model_load_failures_total 1"),
        "a stored model failed to load: {metrics}"
    );
    eprintln!(
        "crash consistency: {ROUNDS} SIGKILLs ({kills_during_training} with training pending), \
         {TRIALS} trials acknowledged and stored once, model v{} has learnt all {}",
        final_scene["model_version"], final_scene["trials_learnt"]
    );
    let pid = child.id().to_string();
    let mut child = child;
    Command::new("sh")
        .args(["-c", &format!("kill -TERM {pid}")])
        .status()
        .unwrap();
    assert!(child.wait().unwrap().success());
}
