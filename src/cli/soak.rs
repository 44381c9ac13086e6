//! `pushlearn check soak`: the robot against a running service for many trials, and what the
//! service does over time (DESIGN §9: "memory, bytes written per trial and learning rate stay
//! flat as trials accumulate").
//!
//! `--robots` robot tasks run the loop of `pushlearn robot` (ask `actions/next`, simulate the
//! push with rapier on threads at nice `--sim-nice`, post the trial; wait while more than
//! `--max-pending` trials are queued),
//! and one task sends one-step predictions (`predict/step`, a prefix of a recently simulated
//! trial) at `--predict-rate` per second. Every `--every` seconds a row is printed:
//!
//! - trials learnt (the scene's `trials_learnt`) and the learning rate over the interval;
//! - bytes the server process wrote to storage per trial learnt over the interval
//!   (`write_bytes` of `/proc/PID/io`: database, WAL and checkpoints together), with `--pid`
//!   (the kernel counts a page once when it is first dirtied, so a page rewritten before it
//!   reached the disk counts once: a lower bound that depends on the pace), and the bytes of
//!   model rows the service encoded and committed per trial (`GET /metrics`), which is exact;
//! - the store's size (database + WAL files, with `--data-dir`) and its ratio to the trials'
//!   own JSON (the bytes of the trial bodies posted by this run plus, at the start, the trials
//!   already stored, counted at this run's mean trial size);
//! - the server's resident memory (`VmRSS`, with `--pid`);
//! - the one-step prediction latency p50/p99 over the interval as the client measures it, the
//!   p99 of the service's own handling of those requests (its `predict/step` duration
//!   histogram), and 503 `no_model` answers. On a machine the robots' simulations share, the
//!   difference is mostly time spent waiting for a core, in the client or in the server.
//!
//! The run ends when the scene has learnt `--trials` trials more than at the start (or after
//! `--max-seconds`), then prints a summary. The exit status is 1 if a request failed other than
//! with a documented answer.
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::{Value, json};
use tokio::sync::Mutex;

use super::client::{ApiClient, ServiceArgs};
use crate::sim::{ObjectKind, SceneConfig, Simulator};
use crate::trial::{Action, Trial};

#[derive(Args, Debug, Clone)]
pub struct SoakArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    /// Trials to have learnt (beyond those learnt at the start).
    #[arg(long, default_value_t = 2000)]
    pub trials: u64,
    /// Robot tasks posting trials.
    #[arg(long, default_value_t = 2)]
    pub robots: usize,
    /// Probability of a random push (default: the service's); 1 is online learning.
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// A robot waits while more than this many trials are queued for training.
    #[arg(long, default_value_t = 30)]
    pub max_pending: i64,
    /// Nice value of the threads that simulate the robots' pushes. The simulation stands in
    /// for the world, which on a real robot takes no CPU from the computer that runs the
    /// service; at the controller's priority (0) its physics delays the predictions this run
    /// measures on a machine it shares (README, "Running for weeks").
    #[arg(long, default_value_t = 10)]
    pub sim_nice: i32,
    /// One-step predictions sent per second.
    #[arg(long, default_value_t = 20.0)]
    pub predict_rate: f64,
    /// Seconds between report rows.
    #[arg(long, default_value_t = 30)]
    pub every: u64,
    /// Give up after this many seconds (0: never).
    #[arg(long, default_value_t = 0)]
    pub max_seconds: u64,
    /// Pid of a local server process: its resident memory and bytes written.
    #[arg(long)]
    pub pid: Option<u32>,
    /// The server's data directory: the store's size.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the rows and the summary as JSON lines instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One report row.
#[derive(Clone, Debug, Serialize)]
pub struct SoakRow {
    pub seconds: f64,
    pub trials_learnt: i64,
    pub learnt_per_s: f64,
    pub bytes_written_per_trial: Option<f64>,
    /// Bytes of model rows the service encoded and committed per trial learnt over the interval
    /// (`pushlearn_model_bytes_written_total`): what it asked the store to write, exact, where
    /// `bytes_written_per_trial` counts each page once when it is first dirtied.
    pub row_bytes_per_trial: Option<f64>,
    pub store_mib: Option<f64>,
    pub store_over_json: Option<f64>,
    pub rss_mib: Option<f64>,
    pub predict_p50_ms: Option<f64>,
    pub predict_p99_ms: Option<f64>,
    /// The p99 of the `predict/step` handler's own duration over the interval (the service's
    /// histogram, interpolated in its power-of-two buckets): the service's part of
    /// `predict_p99_ms`, which also counts the client's and the network's.
    pub server_p99_ms: Option<f64>,
    pub predictions: u64,
    pub no_model: u64,
    pub queue_pending: i64,
    pub regions: i64,
    pub load_avg: Option<f64>,
}

#[derive(Default)]
struct Shared {
    latencies: Option<Histogram<u64>>,
    no_model: u64,
    errors: Vec<String>,
    json_bytes: u64,
    posted: u64,
    recent: Vec<Trial>,
}

fn proc_field(pid: u32, file: &str, name: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/{file}")).ok()?;
    text.lines()
        .find(|l| l.starts_with(name))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

fn store_bytes(dir: &std::path::Path) -> Option<u64> {
    let db = dir.join(crate::store::DB_FILE);
    let size = |p: PathBuf| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let main = std::fs::metadata(&db).ok()?.len();
    let mut wal = db.clone().into_os_string();
    wal.push("-wal");
    Some(main + size(PathBuf::from(wal)))
}

fn load_avg() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// What the soak reads from the service's `GET /metrics` at each row.
#[derive(Clone, Debug, Default)]
struct ServiceCounters {
    /// `pushlearn_model_bytes_written_total`.
    row_bytes: Option<u64>,
    /// The `predict/step` handler's duration histogram: cumulative counts per upper bound
    /// (seconds, the last `+Inf`), as the service exports them.
    predict_buckets: Vec<(f64, u64)>,
}

const PREDICT_STEP_ROUTE: &str = "route=\"/v1/scenes/{scene}/predict/step\"";

impl ServiceCounters {
    fn parse(text: &str) -> ServiceCounters {
        let row_bytes = text
            .lines()
            .find_map(|l| l.strip_prefix("pushlearn_model_bytes_written_total "))
            .and_then(|v| v.trim().parse().ok());
        let predict_buckets = text
            .lines()
            .filter(|l| {
                l.starts_with("pushlearn_http_request_duration_seconds_bucket{")
                    && l.contains(PREDICT_STEP_ROUTE)
            })
            .filter_map(|l| {
                let le = l.split("le=\"").nth(1)?.split('"').next()?;
                let le = if le == "+Inf" {
                    f64::INFINITY
                } else {
                    le.parse().ok()?
                };
                let count = l.rsplit(' ').next()?.trim().parse().ok()?;
                Some((le, count))
            })
            .collect();
        ServiceCounters {
            row_bytes,
            predict_buckets,
        }
    }

    /// The quantile `q` of the handler durations (ms) recorded since `before`, interpolated
    /// linearly inside its bucket as Prometheus' `histogram_quantile` does (the buckets double,
    /// so it is known to within a factor of 2); `None` without requests in between or when the
    /// bucket bounds differ.
    fn predict_quantile_ms(&self, before: &ServiceCounters, q: f64) -> Option<f64> {
        let now = &self.predict_buckets;
        let old = &before.predict_buckets;
        let same_bounds = old.is_empty()
            || (old.len() == now.len() && old.iter().zip(now).all(|(a, b)| a.0 == b.0));
        if !same_bounds {
            return None;
        }
        let delta: Vec<(f64, u64)> = now
            .iter()
            .enumerate()
            .map(|(i, &(le, c))| (le, c.saturating_sub(old.get(i).map_or(0, |b| b.1))))
            .collect();
        let total = delta.last()?.1;
        if total == 0 {
            return None;
        }
        let rank = q * total as f64;
        let (mut lo, mut below) = (0.0, 0u64);
        for &(le, count) in &delta {
            if count as f64 >= rank {
                if le.is_infinite() {
                    return Some(lo * 1e3);
                }
                let inside = (count - below).max(1) as f64;
                return Some((lo + (le - lo) * (rank - below as f64) / inside) * 1e3);
            }
            (lo, below) = (le, count);
        }
        None
    }
}

/// What the soak reads from the service's `GET /metrics`; empty if they are not reachable.
async fn service_counters(client: &ApiClient) -> ServiceCounters {
    match client.get_text("/metrics").await {
        Ok((status, text)) if status.is_success() => ServiceCounters::parse(&text),
        _ => ServiceCounters::default(),
    }
}

async fn scene_json(client: &ApiClient, path: &str) -> anyhow::Result<Value> {
    let reply = client.get(path).await?;
    anyhow::ensure!(reply.is_success(), "GET {path}: {}", reply.describe_error());
    Ok(reply.body)
}

/// Runs the soak; returns the rows.
pub async fn run_soak(args: &SoakArgs) -> anyhow::Result<Vec<SoakRow>> {
    anyhow::ensure!(args.robots > 0, "--robots must be at least 1");
    anyhow::ensure!(args.every > 0, "--every must be positive");
    let client = Arc::new(args.service.client()?);
    let scene_path = args.service.scene_path();
    let scene = scene_json(&client, &scene_path)
        .await
        .with_context(|| format!("is the service at {} running?", args.service.server))?;
    let kind: ObjectKind = scene["object_kind"]
        .as_str()
        .unwrap_or_default()
        .parse()
        .map_err(|e: String| anyhow::anyhow!("scene {:?}: {e}", args.service.scene))?;
    let start_learnt = scene["trials_learnt"].as_i64().unwrap_or(0);
    let start_stored = scene["trials"].as_i64().unwrap_or(0) as u64;
    let target = start_learnt + args.trials as i64;
    let sim = Simulator::new(kind, SceneConfig::default());
    let shared = Arc::new(Mutex::new(Shared {
        latencies: Some(Histogram::new_with_bounds(1, 60_000_000, 3)?),
        ..Shared::default()
    }));
    let stop = Arc::new(AtomicBool::new(false));
    let run_id = format!("soak-{}-{}", args.seed, crate::store::now_ms());
    let counter = Arc::new(AtomicU64::new(0));
    let mut tasks = Vec::new();
    let mut next_body = json!({});
    if let Some(e) = args.epsilon {
        next_body["epsilon"] = json!(e);
    }
    let next_body = serde_json::to_vec(&next_body)?;
    for r in 0..args.robots {
        let (client, shared, stop, sim, counter) = (
            client.clone(),
            shared.clone(),
            stop.clone(),
            sim.clone(),
            counter.clone(),
        );
        let (scene_path, run_id, next_body) =
            (scene_path.clone(), run_id.clone(), next_body.clone());
        let (max_pending, sim_nice) = (args.max_pending, args.sim_nice);
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed.wrapping_add(r as u64));
        tasks.push(tokio::spawn(async move {
            while !stop.load(Ordering::Relaxed) {
                let scene = scene_json(&client, &scene_path).await?;
                if scene["queue_pending"].as_i64().unwrap_or(0) > max_pending {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
                let i = counter.fetch_add(1, Ordering::Relaxed);
                let key = format!("{run_id}-{i}");
                let reply = client
                    .post_idempotent(&format!("{scene_path}/actions/next"), &next_body, &key, 8)
                    .await?;
                anyhow::ensure!(
                    reply.is_success(),
                    "actions/next: {}",
                    reply.describe_error()
                );
                let action: Action = serde_json::from_value(reply.body["action"].clone())
                    .context("actions/next: unexpected reply")?;
                let seed: u64 = rng.random();
                let s = sim.clone();
                let trial = tokio::task::spawn_blocking(move || {
                    crate::sched::nice_this_thread(sim_nice);
                    s.try_run(&action, seed)
                })
                .await
                .context("the simulation panicked")?
                .map_err(|e| anyhow::anyhow!("the service chose a refused action: {e}"))?;
                let body = serde_json::to_vec(&trial)?;
                let len = body.len() as u64;
                let reply = client
                    .post_idempotent(&format!("{scene_path}/trials"), &body, &key, 8)
                    .await?;
                let mut sh = shared.lock().await;
                if reply.is_success() {
                    sh.json_bytes += len;
                    sh.posted += 1;
                    if sh.recent.len() >= 64 {
                        let k = (i as usize) % 64;
                        sh.recent[k] = trial;
                    } else {
                        sh.recent.push(trial);
                    }
                } else {
                    sh.errors
                        .push(format!("POST trial: {}", reply.describe_error()));
                    if sh.errors.len() > 20 {
                        anyhow::bail!("too many refused trials: {:?}", sh.errors);
                    }
                }
            }
            Ok::<(), anyhow::Error>(())
        }));
    }
    // The predictor.
    {
        let (client, shared, stop) = (client.clone(), shared.clone(), stop.clone());
        let path = format!("{scene_path}/predict/step");
        let period = Duration::from_secs_f64(1.0 / args.predict_rate.max(0.01));
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ 0x50A4);
        tasks.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            while !stop.load(Ordering::Relaxed) {
                tick.tick().await;
                let body = {
                    let sh = shared.lock().await;
                    if sh.recent.is_empty() {
                        continue;
                    }
                    let t = &sh.recent[rng.random_range(0..sh.recent.len())];
                    if t.steps.len() < 3 {
                        continue;
                    }
                    let k = rng.random_range(2..t.steps.len());
                    serde_json::to_vec(&json!({
                        "motor_command": t.motor_command,
                        "steps": &t.steps[..k],
                    }))?
                };
                let started = Instant::now();
                let reply = client.post_body(&path, body).await;
                let micros = started.elapsed().as_micros() as u64;
                let mut sh = shared.lock().await;
                match reply {
                    Ok(r) if r.is_success() => {
                        if let Some(h) = sh.latencies.as_mut() {
                            h.saturating_record(micros.max(1));
                        }
                    }
                    Ok(r) if r.status == 503 && r.error_code() == "no_model" => sh.no_model += 1,
                    Ok(r) => sh
                        .errors
                        .push(format!("predict/step: {}", r.describe_error())),
                    Err(e) => sh.errors.push(format!("predict/step: {e}")),
                }
            }
            Ok::<(), anyhow::Error>(())
        }));
    }

    let started = Instant::now();
    let mut rows = Vec::new();
    let mut last_learnt = start_learnt;
    let mut last_t = 0.0;
    let mut last_written = args.pid.and_then(|p| proc_field(p, "io", "write_bytes:"));
    let mut last_counters = service_counters(&client).await;
    let mut tick = tokio::time::interval(Duration::from_secs(args.every));
    tick.tick().await;
    if !args.json {
        println!(
            "{:>7} {:>8} {:>9} {:>12} {:>11} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8} {:>6} {:>7} {:>7} {:>5}",
            "seconds",
            "learnt",
            "learnt/s",
            "bytes/trial",
            "rows/trial",
            "store MiB",
            "store/J",
            "RSS MiB",
            "p50 ms",
            "p99 ms",
            "srv p99",
            "503",
            "pending",
            "leaves",
            "load"
        );
    }
    let mut failed = None;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = tokio::time::sleep(Duration::from_millis(500)) => {
                if tasks.iter().any(|t| t.is_finished()) {
                    failed = Some("a task stopped");
                } else {
                    continue;
                }
            }
        }
        let t = started.elapsed().as_secs_f64();
        let scene = scene_json(&client, &scene_path).await?;
        let learnt = scene["trials_learnt"].as_i64().unwrap_or(0);
        let written = args.pid.and_then(|p| proc_field(p, "io", "write_bytes:"));
        let counters = service_counters(&client).await;
        let d_learnt = learnt - last_learnt;
        let per_trial = |now: Option<u64>, before: Option<u64>| match (now, before) {
            (Some(w), Some(l)) if d_learnt > 0 => {
                Some(w.saturating_sub(l) as f64 / d_learnt as f64)
            }
            _ => None,
        };
        let bytes_written_per_trial = per_trial(written, last_written);
        let row_bytes_per_trial = per_trial(counters.row_bytes, last_counters.row_bytes);
        let server_p99 = counters.predict_quantile_ms(&last_counters, 0.99);
        let (p50, p99, n, no_model, json_bytes, posted) = {
            let mut sh = shared.lock().await;
            let h = sh.latencies.as_mut().expect("histogram");
            let out = if h.is_empty() {
                (None, None, 0)
            } else {
                (
                    Some(h.value_at_quantile(0.5) as f64 / 1000.0),
                    Some(h.value_at_quantile(0.99) as f64 / 1000.0),
                    h.len(),
                )
            };
            h.reset();
            let nm = std::mem::take(&mut sh.no_model);
            (out.0, out.1, out.2, nm, sh.json_bytes, sh.posted)
        };
        let store = args.data_dir.as_deref().and_then(store_bytes);
        // The trials stored before this run are counted at this run's mean trial size.
        let json_total = if posted > 0 {
            json_bytes as f64 * (posted + start_stored) as f64 / posted as f64
        } else {
            0.0
        };
        let row = SoakRow {
            seconds: t,
            trials_learnt: learnt,
            learnt_per_s: d_learnt as f64 / (t - last_t).max(1e-9),
            bytes_written_per_trial,
            row_bytes_per_trial,
            store_mib: store.map(|b| b as f64 / (1 << 20) as f64),
            store_over_json: store
                .filter(|_| json_total > 0.0)
                .map(|b| b as f64 / json_total),
            rss_mib: args
                .pid
                .and_then(|p| proc_field(p, "status", "VmRSS:"))
                .map(|kb| kb as f64 / 1024.0),
            predict_p50_ms: p50,
            predict_p99_ms: p99,
            server_p99_ms: server_p99,
            predictions: n,
            no_model,
            queue_pending: scene["queue_pending"].as_i64().unwrap_or(0),
            regions: scene["regions"].as_i64().unwrap_or(0),
            load_avg: load_avg(),
        };
        let f = |v: Option<f64>, p: usize| v.map_or("-".to_owned(), |v| format!("{v:.p$}"));
        if args.json {
            println!("{}", serde_json::to_string(&row)?);
        } else {
            println!(
                "{:>7.0} {:>8} {:>9.2} {:>12} {:>11} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8} {:>6} {:>7} {:>7} {:>5}",
                row.seconds,
                row.trials_learnt,
                row.learnt_per_s,
                f(row.bytes_written_per_trial, 0),
                f(row.row_bytes_per_trial, 0),
                f(row.store_mib, 1),
                f(row.store_over_json, 2),
                f(row.rss_mib, 1),
                f(row.predict_p50_ms, 2),
                f(row.predict_p99_ms, 2),
                f(row.server_p99_ms, 2),
                row.no_model,
                row.queue_pending,
                row.regions,
                f(row.load_avg, 2),
            );
        }
        rows.push(row);
        last_learnt = learnt;
        last_t = t;
        last_written = written;
        last_counters = counters;
        if learnt >= target
            || failed.is_some()
            || (args.max_seconds > 0 && t >= args.max_seconds as f64)
        {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    let mut task_errors = Vec::new();
    for t in tasks {
        match tokio::time::timeout(Duration::from_secs(30), t).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => task_errors.push(e.to_string()),
            Ok(Err(e)) => task_errors.push(e.to_string()),
            Err(_) => {}
        }
    }
    let errors = shared.lock().await.errors.clone();
    if !errors.is_empty() || !task_errors.is_empty() {
        anyhow::bail!(
            "requests failed: {:?} {:?}",
            &errors[..errors.len().min(10)],
            task_errors
        );
    }
    Ok(rows)
}

pub fn run(args: &SoakArgs) -> anyhow::Result<()> {
    let rows = super::block_on(run_soak(args))?;
    let learnt: Vec<&SoakRow> = rows.iter().filter(|r| r.learnt_per_s > 0.0).collect();
    if let (Some(first), Some(last)) = (rows.first(), rows.last()) {
        let secs = last.seconds;
        let n =
            last.trials_learnt - first.trials_learnt + (first.learnt_per_s * first.seconds) as i64;
        let p99 = rows
            .iter()
            .filter_map(|r| r.predict_p99_ms)
            .fold(0.0f64, f64::max);
        let server_p99 = rows
            .iter()
            .filter_map(|r| r.server_p99_ms)
            .fold(0.0f64, f64::max);
        let rss = rows.iter().filter_map(|r| r.rss_mib).fold(0.0f64, f64::max);
        let summary = json!({
            "seconds": secs,
            "trials_learnt": n,
            "mean_learnt_per_s": n as f64 / secs.max(1e-9),
            "intervals_learning": learnt.len(),
            "max_predict_p99_ms": p99,
            "max_server_p99_ms": server_p99,
            "max_rss_mib": rss,
            "final_store_mib": last.store_mib,
            "final_store_over_json": last.store_over_json,
        });
        if args.json {
            println!("{summary}");
        } else {
            println!("summary: {}", serde_json::to_string_pretty(&summary)?);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(counts: &[(&str, u64)], bytes: u64) -> String {
        let mut text = format!(
            "# TYPE pushlearn_model_bytes_written counter\npushlearn_model_bytes_written_total {bytes}\n"
        );
        for (le, c) in counts {
            // Another route's buckets must not be counted.
            text.push_str(&format!(
                "pushlearn_http_request_duration_seconds_bucket{{le=\"{le}\",method=\"GET\",route=\"/healthz\"}} 999\n"
            ));
            text.push_str(&format!(
                "pushlearn_http_request_duration_seconds_bucket{{le=\"{le}\",method=\"POST\",route=\"/v1/scenes/{{scene}}/predict/step\"}} {c}\n"
            ));
        }
        text
    }

    #[test]
    fn the_server_p99_is_read_from_the_interval_s_bucket_counts() {
        let before = ServiceCounters::parse(&metrics(
            &[("0.0001", 0), ("0.0002", 50), ("0.0004", 90), ("+Inf", 100)],
            7,
        ));
        assert_eq!(before.row_bytes, Some(7));
        assert_eq!(before.predict_buckets.len(), 4);
        // Over the interval: 100 requests more, 80 within 0.2 ms, 19 in (0.2, 0.4], 1 beyond.
        let now = ServiceCounters::parse(&metrics(
            &[
                ("0.0001", 0),
                ("0.0002", 130),
                ("0.0004", 189),
                ("+Inf", 200),
            ],
            9,
        ));
        // The 50th of 100 is the 50th of the 80 in (0.1, 0.2] ms.
        let p50 = now.predict_quantile_ms(&before, 0.5).unwrap();
        assert!((p50 - (0.1 + 0.1 * 50.0 / 80.0)).abs() < 1e-9, "{p50}");
        // The 99th is the last of the 19 in (0.2, 0.4] ms.
        let p99 = now.predict_quantile_ms(&before, 0.99).unwrap();
        assert!((p99 - 0.4).abs() < 1e-9, "{p99}");
        // Beyond the last finite bound, the quantile is that bound.
        let p999 = now.predict_quantile_ms(&before, 0.999).unwrap();
        assert!((p999 - 0.4).abs() < 1e-9, "{p999}");
        // Without requests in between, none.
        assert_eq!(now.predict_quantile_ms(&now, 0.99), None);
        // From no earlier reading, the whole histogram counts.
        let all = now
            .predict_quantile_ms(&ServiceCounters::default(), 0.5)
            .unwrap();
        assert!((all - (0.1 + 0.1 * 100.0 / 130.0)).abs() < 1e-9, "{all}");
    }

    #[test]
    fn other_bucket_bounds_give_no_server_quantile() {
        let before = ServiceCounters::parse(&metrics(&[("0.001", 5), ("+Inf", 5)], 0));
        let now = ServiceCounters::parse(&metrics(&[("0.002", 9), ("+Inf", 9)], 0));
        assert_eq!(now.predict_quantile_ms(&before, 0.99), None);
        assert!(
            ServiceCounters::parse("garbage\n")
                .predict_buckets
                .is_empty()
        );
    }
}
