//! `pushlearn sim` end to end: the file format other programs read, byte-identical output for a
//! seed, the summary, the drawings, noise, and clear errors.
use crate::common::pushlearn_command;
use pushlearn::trial::{Trial, TrialLimits};

fn sim(args: &[&str]) -> std::process::Output {
    pushlearn_command()
        .arg("sim")
        .args(args)
        .output()
        .expect("run pushlearn")
}

fn read_trials(path: &std::path::Path) -> Vec<Trial> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn same_seed_same_bytes_and_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.jsonl");
    let b = dir.path().join("b.jsonl");
    let c = dir.path().join("c.jsonl");
    for (path, seed) in [(&a, "5"), (&b, "5"), (&c, "6")] {
        let out = sim(&[
            "--object",
            "polyflap",
            "--trials",
            "6",
            "--seed",
            seed,
            "--output",
            path.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("trials/s") && err.contains("sliding"), "{err}");
    }
    let bytes_a = std::fs::read(&a).unwrap();
    assert_eq!(bytes_a, std::fs::read(&b).unwrap());
    assert_ne!(bytes_a, std::fs::read(&c).unwrap());

    let text = String::from_utf8(bytes_a).unwrap();
    assert_eq!(text.lines().count(), 6);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["motor_command"].as_array().unwrap().len(), 6);
        assert!(v["action"]["start_pose"].as_u64().unwrap() < 18);
        let angle = v["action"]["angle_deg"].as_f64().unwrap();
        assert!((60.0..=120.0).contains(&angle));
        let steps = v["steps"].as_array().unwrap();
        assert_eq!(steps[0]["finger"].as_array().unwrap().len(), 6);
        assert_eq!(steps[0]["object"].as_array().unwrap().len(), 6);
        let behavior = v["behavior"].as_str().unwrap();
        assert!(["sliding", "flipping", "tilting"].contains(&behavior));
        assert_eq!(v["symbols"].as_array().unwrap().len(), steps.len());
        // A valid request body as it is.
        let t: Trial = serde_json::from_str(line).unwrap();
        t.validate(&TrialLimits::default()).unwrap();
    }
}

#[test]
fn summary_render_and_noise() {
    let dir = tempfile::tempdir().unwrap();
    let clean = dir.path().join("clean.jsonl");
    let noisy = dir.path().join("noisy.jsonl");
    let svg = dir.path().join("svg");
    let out = sim(&[
        "--object",
        "box",
        "--trials",
        "4",
        "--seed",
        "2",
        "--summary",
        "--render",
        svg.to_str().unwrap(),
        "--output",
        clean.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["trials"], 4);
    let counts = &summary["behaviors"];
    let total: u64 = ["sliding", "flipping", "tilting"]
        .iter()
        .map(|b| counts[b].as_u64().unwrap())
        .sum();
    assert_eq!(total, 4);
    assert!(summary["max_sink_mm"].as_f64().unwrap() < 1.0);
    assert_eq!(summary["all_finite"], true);
    assert!(summary["steps_mean"].as_f64().unwrap() > 30.0);
    let mut files: Vec<_> = std::fs::read_dir(&svg)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(files.len(), 4);
    assert_eq!(files[0], "trial_00000.svg");
    let drawing = std::fs::read_to_string(svg.join(&files[0])).unwrap();
    assert!(drawing.starts_with("<svg") && drawing.contains("<polyline"));

    let out = sim(&[
        "--object",
        "box",
        "--trials",
        "4",
        "--seed",
        "2",
        "--noise",
        "--output",
        noisy.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    // The noise is seeded too.
    let again = dir.path().join("again.jsonl");
    let out = sim(&[
        "--object",
        "box",
        "--trials",
        "4",
        "--seed",
        "2",
        "--noise",
        "--output",
        again.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    assert_eq!(
        std::fs::read(&noisy).unwrap(),
        std::fs::read(&again).unwrap()
    );
    let (c, n) = (read_trials(&clean), read_trials(&noisy));
    for (tc, tn) in c.iter().zip(&n) {
        // Same pushes, same labels; the tracker only blurs the object.
        assert_eq!(tc.action, tn.action);
        assert_eq!(tc.behavior, tn.behavior);
        for (sc, sn) in tc.steps.iter().zip(&tn.steps) {
            assert_eq!(sc.finger, sn.finger);
            assert_ne!(sc.object, sn.object);
            assert!((sc.object[0] - sn.object[0]).abs() < 0.03);
        }
    }
}

#[test]
fn bad_arguments_are_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("x.jsonl");
    let out = sim(&["--object", "teapot", "--output", out_path.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown object \"teapot\""));

    let cfg = dir.path().join("scene.json");
    std::fs::write(&cfg, r#"{"dt": -1}"#).unwrap();
    let out = sim(&[
        "--scene-config",
        cfg.to_str().unwrap(),
        "--output",
        out_path.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dt") && err.contains("positive"), "{err}");

    std::fs::write(&cfg, r#"{"friction": 0.3, "fricton": 1}"#).unwrap();
    let out = sim(&[
        "--scene-config",
        cfg.to_str().unwrap(),
        "--output",
        out_path.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("fricton"));
}
