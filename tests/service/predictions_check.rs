//! `pushlearn check predictions` end to end: it starts its own `serve` on a temporary directory,
//! imports simulated trials, waits until they are learnt and predicts others through the API.
//! Its report must count what it predicted, and the service's predictions must beat
//! persistence (a learner that learnt nothing would not).

use crate::common::pushlearn_command;
use serde_json::Value;

#[tokio::test]
async fn check_predictions_reports_the_service_against_the_baselines() {
    let out = tokio::task::spawn_blocking(|| {
        pushlearn_command()
            .args([
                "check",
                "predictions",
                "--trials",
                "20",
                "--validation",
                "3",
                "--seed",
                "5",
                "--json",
            ])
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["trials"], 20);
    assert_eq!(r["concept_trials"], 3);
    let steps = r["service_step"]["steps"].as_u64().unwrap();
    assert!(steps > 3 * 20, "{r}");
    // The same validation steps for every predictor.
    for k in ["persistence_step", "velocity_step", "knn_step"] {
        assert_eq!(r[k]["steps"].as_u64(), Some(steps), "{k}");
    }
    let mm = |k: &str| r[k]["position_mm"].as_f64().unwrap();
    assert!(mm("service_step") < 0.5 * mm("persistence_step"), "{r}");
    assert!(mm("service_long") < 0.5 * mm("persistence_long"), "{r}");
    assert!(r["regions"].as_u64().unwrap() >= 1);
}
