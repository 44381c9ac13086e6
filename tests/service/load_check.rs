//! `pushlearn check load` against a service on an ephemeral port: its JSON report counts what
//! the service stored, and an undocumented error makes its exit status 1.

use crate::common::{TestService, pushlearn_command, test_config};
use serde_json::Value;

async fn load(url: &str, extra: &[&str]) -> (Option<i32>, Value, String) {
    let mut args: Vec<String> = [
        "check",
        "load",
        "--server",
        url,
        "--seconds",
        "1",
        "--pool",
        "4",
        "--json",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    let out =
        tokio::task::spawn_blocking(move || pushlearn_command().args(&args).output().unwrap())
            .await
            .unwrap();
    let report = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
    (
        out.status.code(),
        report,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn route<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["routes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["route"] == name)
        .unwrap_or_else(|| panic!("no route {name} in {report}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn load_report_matches_what_the_service_stored() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.trials.max_steps = 2000;
    config.server.body_limit_bytes = 4 * 1024 * 1024;
    let svc = TestService::start(config).await;
    // No learner in this service: every prediction is the documented 503 no_model. The
    // service runs in this process, so its memory is ours.
    let pid = std::process::id().to_string();
    let (code, report, stderr) = load(
        &svc.url,
        &["--writers", "2", "--readers", "1", "--pid", &pid],
    )
    .await;
    assert_eq!(code, Some(0), "{stderr}");
    let trials = route(&report, "POST trials");
    let n = trials["requests"].as_u64().unwrap();
    assert!(n > 0, "{report}");
    assert_eq!(trials["answers"]["201"].as_u64(), Some(n), "{report}");
    assert_eq!(svc.counts().await.trials as u64, n);
    for key in [
        "p50_ms",
        "p90_ms",
        "p99_ms",
        "max_ms",
        "requests_per_second",
    ] {
        assert!(trials[key].as_f64().unwrap() > 0.0, "{key}: {report}");
    }
    let p = |k: &str| trials[k].as_f64().unwrap();
    assert!(p("p50_ms") <= p("p90_ms") && p("p90_ms") <= p("p99_ms") && p("p99_ms") <= p("max_ms"));
    let predict = route(&report, "POST predict/step");
    let asked = predict["requests"].as_u64().unwrap();
    assert!(asked > 0, "{report}");
    assert_eq!(
        predict["answers"]["503 no_model"].as_u64(),
        Some(asked),
        "{report}"
    );
    assert_eq!(report["errors"], 0);
    let (rss, hwm) = (
        report["server_peak_rss_kb"].as_u64().unwrap(),
        report["server_lifetime_peak_rss_kb"].as_u64().unwrap(),
    );
    assert!(rss > 1000 && hwm >= rss, "{report}");
    svc.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_requests_make_the_exit_status_1() {
    let dir = tempfile::tempdir().unwrap();
    // max_steps below the simulated trials' length: every POST is refused with 422.
    let mut config = test_config(dir.path());
    config.trials.max_steps = 5;
    let svc = TestService::start(config).await;
    let (code, report, _) = load(&svc.url, &["--writers", "1", "--readers", "0"]).await;
    assert_eq!(code, Some(1));
    let trials = route(&report, "POST trials");
    assert!(
        trials["answers"]["422 invalid_trial"].as_u64().unwrap() > 0,
        "{report}"
    );
    assert_eq!(report["errors"], trials["requests"]);
    assert_eq!(svc.counts().await.trials, 0);
    svc.stop().await;
}
