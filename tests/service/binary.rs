//! The real `pushlearn serve` binary: `--listen 127.0.0.1:0` prints the bound address, an
//! environment override takes effect, SIGTERM stops it with exit status 0 and the data is
//! there at the next start; start-up errors are clear messages, not panics.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Served, pushlearn_command, serve_command, spawn_served, trial};
use serde_json::Value;

fn serve(data_dir: &std::path::Path, extra_env: &[(&str, &str)]) -> Served {
    serve_with(data_dir, extra_env, Stdio::inherit())
}

fn serve_capturing_stderr(data_dir: &std::path::Path, extra_env: &[(&str, &str)]) -> Served {
    serve_with(data_dir, extra_env, Stdio::piped())
}

fn serve_with(data_dir: &std::path::Path, extra_env: &[(&str, &str)], stderr: Stdio) -> Served {
    let mut cmd = serve_command(data_dir);
    cmd.stderr(stderr).envs(extra_env.iter().copied());
    spawn_served(cmd)
}

fn sigterm_and_wait(mut served: Served) -> std::process::ExitStatus {
    let pid = served.child.id().to_string();
    // Through the shell's builtin `kill`, which every machine has.
    let killed = Command::new("sh")
        .args(["-c", &format!("kill -TERM {pid}")])
        .status()
        .unwrap();
    assert!(killed.success());
    let start = Instant::now();
    loop {
        if let Some(status) = served.child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > Duration::from_secs(20) {
            let _ = served.child.kill();
            panic!("no exit within 20 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test]
async fn binary_serves_honours_env_and_stops_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let served = serve(dir.path(), &[("PUSHLEARN_TRIALS__MAX_STEPS", "10")]);
    let client = reqwest::Client::new();
    let url = served.url.clone();
    let health: Value = client
        .get(format!("{url}/healthz"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(health["status"], "ok");
    // The environment override of trials.max_steps is in force.
    let r = client
        .post(format!("{url}/v1/scenes/default/trials"))
        .json(&trial(11, 0.1))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let r = client
        .post(format!("{url}/v1/scenes/default/trials"))
        .json(&trial(10, 0.1))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let status = sigterm_and_wait(served);
    assert!(status.success(), "exit status {status:?}");

    // Second life: JSON logs on stderr, and the trial is still there.
    let mut served = serve_capturing_stderr(
        dir.path(),
        &[
            ("PUSHLEARN_LOG__FORMAT", "json"),
            ("PUSHLEARN_LOG__LEVEL", "info"),
        ],
    );
    let url = served.url.clone();
    let back: Value = client
        .get(format!("{url}/v1/scenes/default/trials/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(back["steps"].as_array().unwrap().len(), 10);
    let mut stderr = served.child.stderr.take().unwrap();
    assert!(sigterm_and_wait(served).success());
    let mut logs = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut logs).unwrap();
    let lines: Vec<&str> = logs.lines().collect();
    assert!(
        lines.iter().any(|l| l.contains("service started")),
        "{logs}"
    );
    for line in lines {
        let parsed: Result<Value, _> = serde_json::from_str(line);
        assert!(parsed.is_ok(), "not a JSON log line: {line}");
    }
}

fn start_error(args: &[&str], env: &[(&str, &str)]) -> String {
    let mut cmd = pushlearn_command();
    cmd.arg("serve")
        .args(args)
        .env("PUSHLEARN_LOG__LEVEL", "warn");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    assert!(!out.status.success(), "started: {args:?}");
    assert_eq!(
        out.status.code(),
        Some(1),
        "an error exit, not a panic (101)"
    );
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

#[test]
fn startup_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let data = data.to_str().unwrap();

    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let e = start_error(&["--listen", &addr, "--data-dir", data], &[]);
    assert!(e.contains("cannot listen on") && e.contains(&addr), "{e}");

    let e = start_error(&["--listen", "0.0.0.0:0", "--data-dir", data], &[]);
    assert!(e.contains("refusing to listen"), "{e}");

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[server]\nrequest_timeout_ms = \"soon\"\n").unwrap();
    let e = start_error(
        &["--config", bad.to_str().unwrap(), "--data-dir", data],
        &[],
    );
    assert!(
        e.contains("server.request_timeout_ms") && e.contains("bad.toml"),
        "{e}"
    );

    let e = start_error(&["--config", "/nonexistent/pushlearn.toml"], &[]);
    assert!(e.contains("cannot read config file"), "{e}");

    let e = start_error(
        &["--data-dir", data],
        &[("PUSHLEARN_TRIALS__MIN_STEPS", "1")],
    );
    assert!(e.contains("trials.min_steps"), "{e}");

    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let e = start_error(
        &[
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            file.to_str().unwrap(),
        ],
        &[],
    );
    assert!(e.contains("data directory"), "{e}");
}

#[tokio::test]
async fn sigkill_loses_no_acknowledged_trial_and_pending_work_resumes() {
    let dir = tempfile::tempdir().unwrap();
    // First life: training debounced far into the future, then killed without warning.
    let mut served = serve(
        dir.path(),
        &[
            ("PUSHLEARN_TRAINING__DEBOUNCE_MS", "600000"),
            ("PUSHLEARN_TRAINING__MAX_DELAY_MS", "600000"),
        ],
    );
    let client = reqwest::Client::new();
    let mut ids = Vec::new();
    for k in 0..5 {
        let r = client
            .post(format!("{}/v1/scenes/default/trials", served.url))
            .json(&trial(6, k as f64 * 0.01))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        ids.push(r.json::<Value>().await.unwrap()["id"].as_i64().unwrap());
    }
    served.kill(); // SIGKILL

    // Second life with the default debounce: everything acknowledged is there, and the
    // pending training work is picked up and finished.
    let served = serve(dir.path(), &[]);
    let page: Value = client
        .get(format!("{}/v1/scenes/default/trials", served.url))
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
    assert_eq!(stored, ids);
    let start = Instant::now();
    loop {
        let scene: Value = client
            .get(format!("{}/v1/scenes/default", served.url))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if scene["queue_pending"] == 0 {
            break;
        }
        assert_eq!(scene["queue_pending"], 5, "all or nothing: one batch");
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "training did not resume"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let metrics = client
        .get(format!("{}/metrics", served.url))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        metrics.contains("pushlearn_training_runs_total{outcome=\"ok\"} 1"),
        "{metrics}"
    );
    assert!(sigterm_and_wait(served).success());
}

#[tokio::test]
async fn second_service_and_locked_database_are_clear_startup_errors() {
    use sqlx::ConnectOptions;
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_str().unwrap().to_owned();
    let served = serve(dir.path(), &[]);
    let e = start_error(&["--listen", "127.0.0.1:0", "--data-dir", &data], &[]);
    assert!(e.contains("in use by another pushlearn service"), "{e}");
    assert!(e.contains(&format!("pid {}", served.child.id())), "{e}");
    assert!(sigterm_and_wait(served).success());

    // Another process's connection holds the write lock: start-up waits the configured busy
    // timeout, then fails with a message saying so.
    let mut holder = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(dir.path().join("pushlearn.sqlite3"))
        .connect()
        .await
        .unwrap();
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut holder)
        .await
        .unwrap();
    sqlx::query("INSERT INTO scenes (name, object_kind, created_ms) VALUES ('x', 'box', 0)")
        .execute(&mut holder)
        .await
        .unwrap();
    let started = Instant::now();
    let e = start_error(
        &["--listen", "127.0.0.1:0", "--data-dir", &data],
        &[("PUSHLEARN_SERVER__DB_BUSY_TIMEOUT_MS", "300")],
    );
    let waited = started.elapsed();
    assert!(e.contains("is locked by another process"), "{e}");
    assert!(e.contains("300 ms"), "{e}");
    assert!(waited < Duration::from_secs(8), "bounded wait: {waited:?}");
    sqlx::query("ROLLBACK").execute(&mut holder).await.unwrap();
    drop(holder);

    // Lock released: it starts, and the failed attempt left nothing behind.
    let served = serve(dir.path(), &[]);
    let scenes: Value = reqwest::get(format!("{}/v1/scenes", served.url))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        scenes["scenes"].as_array().map(Vec::len),
        Some(1),
        "{scenes}"
    );
    assert!(sigterm_and_wait(served).success());
}

/// Name, nice value and (on kernels that show it) time slice in ns of each thread of `pid`.
#[cfg(target_os = "linux")]
fn threads_of(pid: u32) -> Vec<(String, i64, Option<u64>)> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let dir = task.unwrap().path();
        let Ok(stat) = std::fs::read_to_string(dir.join("stat")) else {
            continue;
        };
        let name = stat[stat.find('(').unwrap() + 1..stat.rfind(')').unwrap()].to_owned();
        let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
        let nice = fields[16].parse().unwrap();
        let slice = std::fs::read_to_string(dir.join("sched"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("se.slice"))
                    .and_then(|l| l.split(':').nth(1))
                    .and_then(|v| v.trim().parse().ok())
            });
        out.push((name, nice, slice));
    }
    out
}

#[cfg(target_os = "linux")]
#[tokio::test]
async fn training_statements_run_niced_and_request_threads_ask_for_short_slices() {
    let dir = tempfile::tempdir().unwrap();
    let served = serve(dir.path(), &[("PUSHLEARN_TRAINING__NICE", "7")]);
    let threads = threads_of(served.child.id());
    let named = |prefix: &str| -> Vec<&(String, i64, Option<u64>)> {
        threads.iter().filter(|t| t.0.starts_with(prefix)).collect()
    };
    // The trainer's own connections (two) were opened from its niced thread, so SQLite runs
    // their statements at its priority; the requests' connections stay at the default.
    let trainer = named("pushlearn-train");
    assert_eq!(trainer.len(), 1, "{threads:?}");
    assert_eq!(trainer[0].1, 7, "{threads:?}");
    let sqlite = named("sqlx-sqlite");
    assert_eq!(sqlite.iter().filter(|t| t.1 == 7).count(), 2, "{threads:?}");
    assert!(sqlite.iter().any(|t| t.1 == 0), "{threads:?}");
    let workers = named("tokio-rt");
    assert!(!workers.is_empty(), "{threads:?}");
    // Custom slices came with Linux 6.12; there every worker shows the 0.1 ms it asked for.
    let release = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap();
    let mut version = release
        .split(['.', '-'])
        .map(|p| p.parse::<u32>().unwrap_or(0));
    let slices = (version.next().unwrap_or(0), version.next().unwrap_or(0)) >= (6, 12);
    for w in &workers {
        assert_eq!(w.1, 0, "{threads:?}");
        if slices && w.2.is_some() {
            assert_eq!(w.2, Some(100_000), "{threads:?}");
        }
    }
    drop(served);
}
