//! Shared helpers of the integration tests: the binary (run to completion, or `serve` as a child
//! that printed its address), a service in-process on an ephemeral loopback port with a temporary
//! SQLite file, and trial bodies.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::Arc;
use std::time::Duration;

use pushlearn::config::Config;
use pushlearn::service::{RunningService, Service};
use pushlearn::training::{NoLearner, TrainingJob};
use serde_json::{Value, json};

/// Defaults with an ephemeral port, `dir` as data directory and a short debounce.
pub fn test_config(dir: &Path) -> Config {
    let mut c = Config::defaults();
    c.server.listen = "127.0.0.1:0".parse().unwrap();
    c.server.data_dir = dir.to_owned();
    c.server.body_limit_bytes = 64 * 1024;
    c.trials.max_steps = 50;
    c.training.debounce_ms = 30;
    c.training.max_delay_ms = 200;
    c
}

pub struct TestService {
    pub running: RunningService,
    pub url: String,
    pub client: reqwest::Client,
}

impl TestService {
    pub async fn start(config: Config) -> TestService {
        Self::start_with(config, Arc::new(NoLearner)).await
    }

    pub async fn start_with(config: Config, job: Arc<dyn TrainingJob>) -> TestService {
        let running = Service::new(config)
            .job(job)
            .start()
            .await
            .expect("service starts");
        let url = running.url();
        TestService {
            running,
            url,
            client: reqwest::Client::new(),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.url)
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    pub async fn get_json(&self, path: &str) -> Value {
        let r = self.get(path).await;
        assert_eq!(r.status(), 200, "GET {path}");
        r.json().await.unwrap()
    }

    pub async fn post(&self, path: &str, body: &Value) -> reqwest::Response {
        self.client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn post_raw(&self, path: &str, body: impl Into<reqwest::Body>) -> reqwest::Response {
        self.client
            .post(self.url(path))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn counts(&self) -> pushlearn::store::RowCounts {
        self.running.state.store.row_counts().await.unwrap()
    }

    /// Waits until the training queue is empty (or panics after `limit`).
    pub async fn wait_queue_empty(&self, limit: Duration) {
        let start = std::time::Instant::now();
        loop {
            if self.running.state.store.queue_depth().await.unwrap() == 0 {
                return;
            }
            assert!(
                start.elapsed() < limit,
                "training queue not drained in {limit:?}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    pub async fn stop(self) {
        assert!(self.running.shutdown().await, "clean shutdown");
    }
}

/// A valid trial of `n` steps whose motor command starts with `x`.
pub fn trial(n: usize, x: f64) -> Value {
    let steps: Vec<Value> = (0..n)
        .map(|t| {
            json!({
                "finger": [0.1 + 0.01 * t as f64, 0.0, 0.05, 0.0, 0.0, 0.0],
                "object": [0.2 + 0.005 * t as f64, 0.0, 0.0, 0.0, 0.0, 0.01 * t as f64],
            })
        })
        .collect();
    json!({
        "motor_command": [x, 0.0, 0.05, 0.0, 0.0, 0.0],
        "action": {"start_pose": 2, "angle_deg": 90.0},
        "steps": steps,
        "behavior": "sliding",
    })
}

/// The `error` object of a refusal, after checking its status.
pub async fn error_of(r: reqwest::Response, status: u16) -> Value {
    assert_eq!(r.status(), status);
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned());
    assert_eq!(ct.as_deref(), Some("application/json"));
    let body: Value = r.json().await.unwrap();
    let e = body["error"].clone();
    assert!(e["code"].is_string() && e["message"].is_string(), "{body}");
    e
}

/// The `pushlearn` binary that Cargo built for these tests.
pub const BIN: &str = env!("CARGO_BIN_EXE_pushlearn");

/// The binary with `PUSHLEARN_*` variables of the test's own environment removed: the binary
/// reads every `PUSHLEARN_<SECTION>__<KEY>` as configuration, and a developer's shell may set some.
pub fn pushlearn_command() -> Command {
    let mut cmd = Command::new(BIN);
    for (name, _) in std::env::vars_os() {
        if name.to_string_lossy().starts_with("PUSHLEARN_") {
            cmd.env_remove(name);
        }
    }
    cmd
}

/// Runs `pushlearn ARGS…` to completion.
pub fn pushlearn(args: &[&str]) -> Output {
    pushlearn_command()
        .args(args)
        .output()
        .expect("run pushlearn")
}

/// `pushlearn serve` on an ephemeral loopback port over `data_dir`, logging warnings only; add
/// arguments or environment before handing it to [`spawn_served`].
pub fn serve_command(data_dir: &Path) -> Command {
    let mut cmd = pushlearn_command();
    cmd.args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(data_dir)
        .env("PUSHLEARN_LOG__LEVEL", "warn");
    cmd
}

/// A `pushlearn serve` child process; killed (SIGKILL) and reaped when dropped.
pub struct Served {
    pub child: Child,
    pub url: String,
}

impl Served {
    /// SIGKILL, as a power cut would, and reap the process.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Starts `cmd` (a [`serve_command`]) and reads its first stdout line, `listening on URL`.
pub fn spawn_served(mut cmd: Command) -> Served {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let Some(url) = line.trim().strip_prefix("listening on ").map(str::to_owned) else {
        let status = child.wait();
        panic!("`pushlearn serve` did not start (first line {line:?}, exit {status:?})");
    };
    assert!(url.starts_with("http://127.0.0.1:"), "{url}");
    Served { child, url }
}
