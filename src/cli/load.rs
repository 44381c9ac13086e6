//! `pushlearn check load`: a bounded load generator for a running service, on loopback.
//!
//! W writer tasks post simulated trials (`POST …/trials`) and R reader tasks post one-step
//! predictions (`POST …/predict/step`) as fast as the service answers, for N seconds, over one
//! shared `reqwest` client (keep-alive connections, one tokio runtime). The trials are
//! simulated before the clock starts (a pool of `--pool` rapier pushes of the scene's object,
//! seeded), so the generator's own CPU goes to HTTP, not physics; the prediction bodies are
//! prefixes of the pool's trials.
//!
//! Reported per route: requests/s, latency p50/p90/p99/max from an HDR histogram
//! (microsecond resolution, 3 significant digits), and the answers by status. 503 `no_model`
//! (no model for that region yet, a documented answer) is counted apart from errors. With
//! `--retrain`, `POST …/retrain` is sent a third of the way in and predictions answered while
//! the retrain runs (until the scene's `queue_pending` is 0 again) get their own row, so a
//! retrain that stalls predictions shows. With `--pid` (a local server), its resident memory
//! is sampled from `/proc/PID/status` every 100 ms: the peak during the run (`VmRSS`) and the
//! process's high-water mark since it started (`VmHWM`) are reported.
//!
//! The exit status is 1 if any request failed other than with a documented answer (201/200,
//! 503 `no_model`, 429 when rate limits are configured): transport errors, 5xx, other 4xx.
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::json;

use super::client::ServiceArgs;
use crate::sim::{ObjectKind, SceneConfig, Simulator};
use crate::trial::Trial;

#[derive(Args, Debug, Clone)]
pub struct LoadArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    /// How long to send requests.
    #[arg(long, default_value_t = 10)]
    pub seconds: u64,
    /// Tasks posting trials.
    #[arg(long, default_value_t = 2)]
    pub writers: usize,
    /// Tasks posting one-step predictions.
    #[arg(long, default_value_t = 4)]
    pub readers: usize,
    /// Simulated trials to cycle through.
    #[arg(long, default_value_t = 32)]
    pub pool: usize,
    /// Seed of the simulated pool.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Request a retrain a third of the way in; report predictions during it separately.
    #[arg(long)]
    pub retrain: bool,
    /// With --retrain: relearn every stored trial from scratch (`{"from_scratch": true}`)
    /// instead of re-extracting the machines.
    #[arg(long, requires = "retrain")]
    pub from_scratch: bool,
    /// Pid of a local server process: report its peak resident memory.
    #[arg(long)]
    pub pid: Option<u32>,
    /// Print the report as JSON on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Figures of one route.
#[derive(Clone, Debug, Serialize)]
pub struct RouteReport {
    pub route: String,
    pub requests: u64,
    pub requests_per_second: f64,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// Answers by status (`"201"`, `"503 no_model"`, `"transport"` …).
    pub answers: BTreeMap<String, u64>,
    /// Answers that are neither success nor documented (503 no_model, 429).
    pub errors: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct LoadReport {
    pub seconds: f64,
    pub writers: usize,
    pub readers: usize,
    pub routes: Vec<RouteReport>,
    pub errors: u64,
    /// Largest resident set of the server sampled during the run (kB), with `--pid`.
    pub server_peak_rss_kb: Option<u64>,
    /// The server's resident high-water mark since it started (`VmHWM`, kB), with `--pid`.
    pub server_lifetime_peak_rss_kb: Option<u64>,
    /// Seconds the retrain took to drain the queue, when `--retrain` was given.
    pub retrain_seconds: Option<f64>,
}

struct RouteStats {
    histogram: Histogram<u64>,
    answers: BTreeMap<String, u64>,
    errors: u64,
}

impl RouteStats {
    fn new() -> RouteStats {
        RouteStats {
            // 1 µs .. 120 s.
            histogram: Histogram::new_with_bounds(1, 120_000_000, 3)
                .expect("static histogram bounds"),
            answers: BTreeMap::new(),
            errors: 0,
        }
    }

    fn merge(&mut self, other: RouteStats) {
        let _ = self.histogram.add(&other.histogram);
        for (k, v) in other.answers {
            *self.answers.entry(k).or_default() += v;
        }
        self.errors += other.errors;
    }
}

/// The report's rows of predictions outside and during a retrain: each row's rate is over the
/// time it covers.
const PREDICT: &str = "POST predict/step";
const PREDICT_DURING_RETRAIN: &str = "POST predict/step (during retrain)";

/// Each task keeps its own stats (no lock on the hot path); they are merged at the end.
#[derive(Default)]
struct Stats {
    routes: BTreeMap<String, RouteStats>,
}

impl Stats {
    fn record(
        &mut self,
        route: &str,
        latency: Duration,
        reply: &reqwest::Result<super::client::Reply>,
    ) {
        let s = self
            .routes
            .entry(route.to_owned())
            .or_insert_with(RouteStats::new);
        let _ = s
            .histogram
            .record((latency.as_micros() as u64).clamp(1, 120_000_000));
        let (key, error) = match reply {
            Ok(r) if r.status.is_success() => (r.status.as_u16().to_string(), false),
            Ok(r) if r.status.as_u16() == 503 && r.error_code() == "no_model" => {
                ("503 no_model".to_owned(), false)
            }
            Ok(r) if r.status.as_u16() == 429 => ("429 rate_limited".to_owned(), false),
            Ok(r) => (format!("{} {}", r.status.as_u16(), r.error_code()), true),
            Err(_) => ("transport".to_owned(), true),
        };
        *s.answers.entry(key).or_default() += 1;
        s.errors += u64::from(error);
    }

    fn merge(&mut self, other: Stats) {
        for (route, s) in other.routes {
            match self.routes.get_mut(&route) {
                Some(mine) => mine.merge(s),
                None => {
                    self.routes.insert(route, s);
                }
            }
        }
    }
}

/// The pool of simulated trials of the scene's object.
fn simulate_pool(kind: ObjectKind, n: usize, seed: u64) -> Vec<Trial> {
    let sim = Simulator::new(kind, SceneConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n.max(1))
        .map(|_| {
            let action = sim.action_space().sample(&mut rng);
            sim.run(&action, rng.random())
        })
        .collect()
}

/// Prediction bodies: the motor command and a prefix of 2.. steps of each pool trial.
fn predict_bodies(pool: &[Trial], rng: &mut ChaCha8Rng) -> Vec<Vec<u8>> {
    pool.iter()
        .filter(|t| t.steps.len() >= 3)
        .map(|t| {
            let k = rng.random_range(2..t.steps.len());
            serde_json::to_vec(&json!({
                "motor_command": t.motor_command,
                "steps": &t.steps[..k],
            }))
            .expect("trials serialise")
        })
        .collect()
}

fn rss_kb(pid: u32) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
    };
    Some((field("VmRSS:")?, field("VmHWM:").unwrap_or(0)))
}

/// Runs the load and returns the figures.
pub async fn run_load(args: &LoadArgs) -> anyhow::Result<LoadReport> {
    anyhow::ensure!(args.seconds > 0, "--seconds must be positive");
    anyhow::ensure!(
        args.writers + args.readers > 0,
        "nothing to do: --writers and --readers are both 0"
    );
    let client = args.service.client()?;
    let scene_path = args.service.scene_path();
    let scene = client
        .get(&scene_path)
        .await
        .with_context(|| format!("GET {}", client.url(&scene_path)))?;
    anyhow::ensure!(
        scene.is_success(),
        "GET {}: {}",
        client.url(&scene_path),
        scene.describe_error()
    );
    let kind: ObjectKind = scene.body["object_kind"]
        .as_str()
        .unwrap_or("box")
        .parse()
        .unwrap_or(ObjectKind::Box);
    let (pool_n, seed) = (args.pool, args.seed);
    let pool = tokio::task::spawn_blocking(move || simulate_pool(kind, pool_n, seed)).await?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ 0x5eed);
    let trials: Arc<Vec<Vec<u8>>> = Arc::new(
        pool.iter()
            .map(|t| serde_json::to_vec(t).expect("trials serialise"))
            .collect(),
    );
    let predictions = Arc::new(predict_bodies(&pool, &mut rng));
    anyhow::ensure!(!predictions.is_empty(), "no simulated trial has 3 steps");

    let started = Instant::now();
    let deadline = started + Duration::from_secs(args.seconds);
    let retraining = Arc::new(AtomicBool::new(false));
    let mut tasks = Vec::new();
    for w in 0..args.writers {
        let (client, trials) = (client.clone(), trials.clone());
        let path = format!("{scene_path}/trials");
        tasks.push(tokio::spawn(async move {
            let mut stats = Stats::default();
            let mut k = w;
            while Instant::now() < deadline {
                let body = trials[k % trials.len()].clone();
                let t0 = Instant::now();
                let reply = client.post_body(&path, body).await;
                stats.record("POST trials", t0.elapsed(), &reply);
                k += stride(w);
            }
            stats
        }));
    }
    for r in 0..args.readers {
        let (client, bodies, retraining) =
            (client.clone(), predictions.clone(), retraining.clone());
        let path = format!("{scene_path}/predict/step");
        tasks.push(tokio::spawn(async move {
            let mut stats = Stats::default();
            let mut k = r;
            while Instant::now() < deadline {
                let body = bodies[k % bodies.len()].clone();
                let t0 = Instant::now();
                let reply = client.post_body(&path, body).await;
                let route = if retraining.load(Ordering::Relaxed) {
                    PREDICT_DURING_RETRAIN
                } else {
                    PREDICT
                };
                stats.record(route, t0.elapsed(), &reply);
                k += 1;
            }
            stats
        }));
    }
    // Memory sampler.
    let peak = Arc::new(AtomicU64::new(0));
    let lifetime = Arc::new(AtomicU64::new(0));
    let sampler = args.pid.map(|pid| {
        let (peak, lifetime) = (peak.clone(), lifetime.clone());
        tokio::spawn(async move {
            while Instant::now() < deadline {
                if let Some((rss, hwm)) = rss_kb(pid) {
                    peak.fetch_max(rss, Ordering::Relaxed);
                    lifetime.fetch_max(hwm, Ordering::Relaxed);
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
    });
    // Retrain: trigger, then watch the queue drain.
    let retrain_task = args.retrain.then(|| {
        let (client, retraining) = (client.clone(), retraining.clone());
        let seconds = args.seconds;
        let scene_path = scene_path.clone();
        let body =
            serde_json::to_vec(&json!({"from_scratch": args.from_scratch})).expect("static JSON");
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs_f64(seconds as f64 / 3.0)).await;
            let mut stats = Stats::default();
            let t0 = Instant::now();
            let reply = client
                .post_body(&format!("{scene_path}/retrain"), body)
                .await;
            stats.record("POST retrain", t0.elapsed(), &reply);
            retraining.store(true, Ordering::Relaxed);
            let window_start = Instant::now();
            let mut took = None;
            while Instant::now() < deadline + Duration::from_secs(60) {
                tokio::time::sleep(Duration::from_millis(100)).await;
                if let Ok(r) = client.get(&scene_path).await
                    && r.body["queue_pending"].as_i64() == Some(0)
                {
                    took = Some(t0.elapsed().as_secs_f64());
                    break;
                }
            }
            retraining.store(false, Ordering::Relaxed);
            // The part of the load's time that predictions were counted as "during retrain".
            let window = deadline
                .min(Instant::now())
                .saturating_duration_since(window_start)
                .as_secs_f64();
            (stats, took, window)
        })
    });

    let mut stats = Stats::default();
    for t in tasks {
        stats.merge(t.await?);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let mut retrain_seconds = None;
    let mut retrain_window = 0.0;
    if let Some(t) = retrain_task {
        let (s, took, window) = t.await?;
        stats.merge(s);
        retrain_seconds = took;
        retrain_window = window;
    }
    if let Some(s) = sampler {
        s.await?;
    }
    let routes: Vec<RouteReport> = stats
        .routes
        .into_iter()
        .map(|(route, s)| {
            let ms = |q: f64| s.histogram.value_at_quantile(q) as f64 / 1000.0;
            // Rates over the time each row covers: predictions are split by the retrain.
            let seconds = match route.as_str() {
                PREDICT_DURING_RETRAIN => retrain_window,
                PREDICT => elapsed - retrain_window,
                _ => elapsed,
            };
            RouteReport {
                requests: s.histogram.len(),
                requests_per_second: s.histogram.len() as f64 / seconds.max(1e-9),
                p50_ms: ms(0.50),
                p90_ms: ms(0.90),
                p99_ms: ms(0.99),
                max_ms: s.histogram.max() as f64 / 1000.0,
                answers: s.answers,
                errors: s.errors,
                route,
            }
        })
        .collect();
    let errors = routes.iter().map(|r| r.errors).sum();
    Ok(LoadReport {
        seconds: elapsed,
        writers: args.writers,
        readers: args.readers,
        routes,
        errors,
        server_peak_rss_kb: args.pid.map(|_| peak.load(Ordering::Relaxed)),
        server_lifetime_peak_rss_kb: args.pid.map(|_| lifetime.load(Ordering::Relaxed)),
        retrain_seconds,
    })
}

/// Writers walk the pool with different strides so they do not post in lockstep.
fn stride(w: usize) -> usize {
    1 + w % 3
}

/// The report as a table for people.
pub fn format_report(r: &LoadReport) -> String {
    let mut out = format!(
        "load: {:.1} s, {} writers, {} readers\n{:<36} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8}  answers\n",
        r.seconds,
        r.writers,
        r.readers,
        "route",
        "requests",
        "req/s",
        "p50 ms",
        "p90 ms",
        "p99 ms",
        "max ms"
    );
    for route in &r.routes {
        let answers: Vec<String> = route
            .answers
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect();
        out.push_str(&format!(
            "{:<36} {:>8} {:>9.1} {:>8.2} {:>8.2} {:>8.2} {:>8.2}  {}\n",
            route.route,
            route.requests,
            route.requests_per_second,
            route.p50_ms,
            route.p90_ms,
            route.p99_ms,
            route.max_ms,
            answers.join(", ")
        ));
    }
    if let (Some(kb), Some(hwm)) = (r.server_peak_rss_kb, r.server_lifetime_peak_rss_kb) {
        out.push_str(&format!(
            "server RSS: peak {:.1} MiB during the run, {:.1} MiB since it started\n",
            kb as f64 / 1024.0,
            hwm as f64 / 1024.0
        ));
    }
    if let Some(s) = r.retrain_seconds {
        out.push_str(&format!("retrain drained the queue in {s:.2} s\n"));
    }
    out.push_str(&format!(
        "errors (other than 503 no_model and 429): {}\n",
        r.errors
    ));
    out
}

pub fn run(args: &LoadArgs) -> anyhow::Result<()> {
    let report = super::block_on(run_load(args))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", format_report(&report));
    }
    anyhow::ensure!(
        report.errors == 0,
        "{} requests failed with undocumented errors",
        report.errors
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_sort_answers_and_count_only_undocumented_errors() {
        let mut s = Stats::default();
        let reply = |status: u16, code: &str| {
            Ok(super::super::client::Reply {
                status: reqwest::StatusCode::from_u16(status).unwrap(),
                body: json!({"error": {"code": code, "message": "m"}}),
                retry_after: None,
                replayed: false,
            })
        };
        s.record("r", Duration::from_micros(500), &reply(200, ""));
        s.record("r", Duration::from_micros(1500), &reply(503, "no_model"));
        s.record("r", Duration::from_micros(2500), &reply(503, "timeout"));
        s.record("r", Duration::from_micros(900), &reply(429, "rate_limited"));
        let r = &s.routes["r"];
        assert_eq!(r.errors, 1);
        assert_eq!(r.answers["503 no_model"], 1);
        assert_eq!(r.answers["503 timeout"], 1);
        assert_eq!(r.histogram.len(), 4);
        assert!((r.histogram.max() as i64 - 2500).abs() < 5);
    }

    #[test]
    fn prediction_bodies_are_prefixes_of_at_least_two_steps() {
        let pool = simulate_pool(ObjectKind::Box, 2, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let bodies = predict_bodies(&pool, &mut rng);
        assert_eq!(bodies.len(), 2);
        for b in bodies {
            let v: serde_json::Value = serde_json::from_slice(&b).unwrap();
            let n = v["steps"].as_array().unwrap().len();
            assert!(n >= 2, "{n}");
        }
    }
}
