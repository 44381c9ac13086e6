//! End-to-end tests of `pushlearn quantize` and `pushlearn experiment synthetic`: good input
//! gives the JSON summary (and a reloadable model), bad input exits non-zero with the line
//! and column and writes nothing.
use pushlearn::quantize::RobustGng;
use std::path::Path;

use crate::common::pushlearn;

/// Three Gaussian clusters (σ = 0.05), 100 points each, as CSV with a header.
fn three_clusters_csv() -> String {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let n = Normal::new(0.0, 0.05).unwrap();
    let mut s = String::from("x,y\n");
    let centres = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)];
    for i in 0..300 {
        let (cx, cy) = centres[i % 3];
        s.push_str(&format!(
            "{},{}\n",
            cx + n.sample(&mut rng),
            cy + n.sample(&mut rng)
        ));
    }
    s
}

#[test]
fn quantize_prints_a_summary_and_writes_a_reloadable_model() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("pts.csv");
    std::fs::write(&input, three_clusters_csv()).unwrap();
    let model = dir.path().join("model.json");
    let out = pushlearn(&[
        "quantize",
        "--input",
        input.to_str().unwrap(),
        "--seed",
        "3",
        "--output",
        model.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["nodes"], 3);
    assert_eq!(v["prototypes"].as_array().unwrap().len(), 3);
    for key in ["mse", "mdl", "norm_error_l", "epochs", "seconds"] {
        assert!(v[key].is_number(), "{key} missing in {v}");
    }
    assert!(v["mse"].as_f64().unwrap() < 0.01);
    let q: RobustGng = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(q.len(), 3);
    let p0 = q.prototype(0);
    let first = v["prototypes"][0].as_array().unwrap();
    assert_eq!(p0[0], first[0].as_f64().unwrap());
    // The same seed gives the same bytes.
    let again = pushlearn(&[
        "quantize",
        "--input",
        input.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    let w: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(v["prototypes"], w["prototypes"]);
    assert_eq!(v["mdl"], w["mdl"]);
}

fn assert_refused(content: &str, expected: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("bad.csv");
    std::fs::write(&input, content).unwrap();
    let model = dir.path().join("model.json");
    let out = pushlearn(&[
        "quantize",
        "--input",
        input.to_str().unwrap(),
        "--output",
        model.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted {content:?}");
    for e in expected {
        assert!(err.contains(e), "{content:?}: stderr {err:?} lacks {e:?}");
    }
    assert!(out.stdout.is_empty(), "printed output for bad input");
    assert!(!model.exists(), "wrote a model for bad input");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "only the input file remains");
}

#[test]
fn bad_input_names_line_and_column_and_writes_nothing() {
    assert_refused("", &["no data rows"]);
    assert_refused("x,y\n", &["no data rows"]);
    assert_refused("1,2\n3,4\n5\n", &["line 3", "1 columns, expected 2"]);
    assert_refused(
        "x,y\n1,2\n3,abc\n",
        &["line 3, column 2", "\"abc\" is not a number"],
    );
    assert_refused("1,2\nNaN,4\n", &["line 2, column 1", "not a finite number"]);
    assert_refused("1,2\n3,inf\n", &["line 2, column 2", "not a finite number"]);
}

#[test]
fn missing_file_and_bad_parameters_are_refused() {
    let out = pushlearn(&["quantize", "--input", "/nonexistent/pts.csv"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("pts.csv");
    std::fs::write(&input, "1,2\n3,4\n").unwrap();
    let out = pushlearn(&[
        "quantize",
        "--input",
        input.to_str().unwrap(),
        "--kappa",
        "0",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("kappa"));
}

#[test]
fn synthetic_experiment_prints_tables_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let plots = dir.path().join("plots");
    let out = pushlearn(&[
        "experiment",
        "synthetic",
        "--runs",
        "1",
        "--distributions",
        "2",
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Table 2 analogue") && text.contains("Table 3 analogue"));
    let row = text
        .lines()
        .find(|l| l.trim_start().starts_with("2 "))
        .expect("a row for distribution 2");
    assert!(row.contains("1000"), "{row}");
    for f in ["dist2_clean.svg", "dist2_noisy.svg", "dist2_clean_mdl.svg"] {
        let svg = std::fs::read_to_string(plots.join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("polygon") || f.ends_with("_mdl.svg"));
        assert!(Path::new(&plots.join(f)).exists());
    }
    let bad = pushlearn(&["experiment", "synthetic", "--distributions", "12"]);
    assert!(!bad.status.success());
}

/// The thesis's distribution 9: an 11 × 11 grid (spacing 1, σ = 0.1), 5,000 points, as CSV,
/// every coordinate multiplied by `scale` and shifted by `shift`.
fn grid_csv(scale: f64, shift: f64) -> String {
    let mut csv = String::from("x,y\n");
    // A fixed LCG and Box–Muller keep the data independent of any RNG crate's versions.
    let mut state: u64 = 9;
    let mut uniform = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    for i in 0..5000 {
        let c = i % 121;
        let (u1, u2) = (uniform(), uniform());
        let r = (-2.0 * u1.ln()).sqrt() * 0.1;
        let a = 2.0 * std::f64::consts::PI * u2;
        let (x, y) = ((c % 11) as f64 + r * a.cos(), (c / 11) as f64 + r * a.sin());
        csv.push_str(&format!("{},{}\n", x * scale + shift, y * scale + shift));
    }
    csv
}

/// `quantize` with its defaults on [`grid_csv`]: the summary.
fn quantize_grid(scale: f64, shift: f64) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("grid.csv");
    std::fs::write(&input, grid_csv(scale, shift)).unwrap();
    let out = pushlearn(&[
        "quantize",
        "--input",
        input.to_str().unwrap(),
        "--seed",
        "1",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// With its defaults `quantize` must find the grid's 121 clusters (λ = |D| used to stop at 10–14
/// nodes).
#[test]
fn defaults_find_the_121_clusters_of_the_thesis_grid() {
    let v = quantize_grid(1.0, 0.0);
    let nodes = v["nodes"].as_u64().unwrap();
    assert!(
        (110..=130).contains(&nodes),
        "{nodes} nodes for 121 clusters"
    );
    // One prototype per cluster: the error is the clusters' own spread (2σ² = 0.02), not the
    // grid's.
    assert!(v["mse"].as_f64().unwrap() < 0.1, "{v}");
}

/// The defaults adapt to the data's units: the same grid in thousandths, far from the origin,
/// gives the same quantizer (the thesis's absolute ε and distance offset gave 2 nodes there).
#[test]
fn defaults_do_not_depend_on_the_data_units() {
    let unit = quantize_grid(1.0, 0.0);
    let milli = quantize_grid(1e-3, 40.0);
    assert_eq!(milli["nodes"], unit["nodes"], "{milli}");
    let ratio = milli["mse"].as_f64().unwrap() / unit["mse"].as_f64().unwrap();
    assert!((ratio / 1e-6 - 1.0).abs() < 1e-3, "MSE ratio {ratio}");
}
