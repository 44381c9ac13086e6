//! `pushlearn extract` and `pushlearn parse` end to end on files: a parity machine written as
//! string symbols, and the bad files every user eventually writes.
use std::path::Path;

use crate::common::pushlearn as run;

/// Parity sequences: input "0"/"1", output the parity after the input, state vector near the
/// parity before it. Deterministic noise so the test is reproducible.
fn parity_file(path: &Path, n_seqs: usize, len: usize) {
    let mut lines = Vec::new();
    let mut k = 0u64;
    for s in 0..n_seqs {
        let mut parity = 0;
        let mut steps = Vec::new();
        for _ in 0..len {
            k = k
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let bit = ((k >> 33) & 1) as usize;
            let noise = ((k >> 40) % 1000) as f64 / 1000.0 * 0.1 - 0.05;
            let next = parity ^ bit;
            steps.push(format!(
                r#"{{"input": "{bit}", "state": [{}, {}], "output": "{}"}}"#,
                parity as f64 + noise,
                s as f64 * 1e-6,
                if next == 0 { "even" } else { "odd" }
            ));
            parity = next;
        }
        lines.push(format!(r#"{{"steps": [{}]}}"#, steps.join(", ")));
    }
    std::fs::write(path, lines.join("\n")).unwrap();
}

#[test]
fn extract_then_parse_a_parity_machine() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = dir.path().join("parity.jsonl");
    let machine = dir.path().join("machine.json");
    let dot = dir.path().join("machine.dot");
    parity_file(&seqs, 30, 20);
    let out = run(&[
        "extract",
        "--input",
        seqs.to_str().unwrap(),
        "--output",
        machine.to_str().unwrap(),
        "--dot",
        dot.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["states"], 2, "{summary}");
    assert_eq!(summary["deterministic"], true);
    assert_eq!(summary["input_symbols"], 2);
    assert_eq!(summary["output_symbols"], 2);
    assert_eq!(summary["entropy"], 0.0);
    assert!(summary["iterations"].as_u64().unwrap() >= 1);
    assert!(summary["seconds"].as_f64().unwrap() >= 0.0);
    let dot = std::fs::read_to_string(&dot).unwrap();
    assert!(dot.starts_with("digraph"), "{dot}");
    assert!(dot.contains("/ odd : 1.00"), "{dot}");

    let out = run(&[
        "parse",
        "--machine",
        machine.to_str().unwrap(),
        "--input",
        seqs.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 30);
    let given = std::fs::read_to_string(&seqs).unwrap();
    for (parsed, input) in lines.iter().zip(given.lines()) {
        let p: serde_json::Value = serde_json::from_str(parsed).unwrap();
        let i: serde_json::Value = serde_json::from_str(input).unwrap();
        let steps = p["steps"].as_array().unwrap();
        assert_eq!(steps.len(), 20);
        for (st, want) in steps.iter().zip(i["steps"].as_array().unwrap()) {
            // A deterministic machine predicts every output with certainty.
            let outs = st["outputs"].as_array().unwrap();
            assert_eq!(outs.len(), 1, "{st}");
            assert_eq!(outs[0]["symbol"], want["output"]);
            assert_eq!(outs[0]["p"], 1.0);
            assert!(outs[0]["prototype"].is_null());
            assert_eq!(st["entropy"], 0.0);
            assert_eq!(st["reanchored"], false);
        }
    }
    // Filtering changes nothing on a deterministic machine.
    let filtered = run(&[
        "parse",
        "--machine",
        machine.to_str().unwrap(),
        "--input",
        seqs.to_str().unwrap(),
        "--filter",
    ]);
    assert!(filtered.status.success());
    assert_eq!(String::from_utf8(filtered.stdout).unwrap(), text);
}

fn extract_fails_on(content: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let seqs = dir.path().join("bad.jsonl");
    std::fs::write(&seqs, content).unwrap();
    let out = run(&[
        "extract",
        "--input",
        seqs.to_str().unwrap(),
        "--output",
        dir.path().join("m.json").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(!dir.path().join("m.json").exists());
    String::from_utf8(out.stderr).unwrap()
}

const OK: &str = r#"{"steps": [{"input": "a", "state": [0, 1], "output": "x"}, {"input": "b", "state": [1, 1], "output": "y"}]}"#;

#[test]
fn bad_files_exit_non_zero_naming_line_and_field() {
    let e = extract_fails_on(&format!("{OK}\n{{\"steps\": [{{\"input\": \"a\",}}]}}\n"));
    assert!(e.contains("line 2") && e.contains("not valid JSON"), "{e}");
    let e = extract_fails_on(&format!(
        "{OK}\n{OK}\n{{\"steps\": [{{\"input\": \"a\", \"state\": [0, 1, 2], \"output\": \"x\"}}]}}\n"
    ));
    assert!(
        e.contains("line 3, field `steps[0].state`") && e.contains("mixed dimensions"),
        "{e}"
    );
    let e = extract_fails_on(&format!("{OK}\n{{\"steps\": []}}\n"));
    assert!(
        e.contains("line 2, field `steps`") && e.contains("empty sequence"),
        "{e}"
    );
    let e = extract_fails_on(&format!(
        "{OK}\n{{\"steps\": [{{\"input\": [1.0], \"state\": [0, 1], \"output\": \"x\"}}]}}\n"
    ));
    assert!(e.contains("line 2, field `steps[0].input`"), "{e}");
    let e = extract_fails_on("");
    assert!(e.contains("no sequences"), "{e}");
}

#[test]
fn parse_refuses_mismatched_files() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = dir.path().join("s.jsonl");
    let machine = dir.path().join("m.json");
    std::fs::write(&seqs, format!("{OK}\n{OK}\n")).unwrap();
    let out = run(&[
        "extract",
        "--input",
        seqs.to_str().unwrap(),
        "--output",
        machine.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let other = dir.path().join("o.jsonl");
    std::fs::write(
        &other,
        r#"{"steps": [{"input": "a", "state": [0, 1, 2], "output": "x"}]}"#,
    )
    .unwrap();
    let out = run(&[
        "parse",
        "--machine",
        machine.to_str().unwrap(),
        "--input",
        other.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let e = String::from_utf8(out.stderr).unwrap();
    assert!(e.contains("line 1, field `steps[0].state`"), "{e}");
    // A broken machine file.
    std::fs::write(&machine, r#"{"inputs": 3}"#).unwrap();
    let out = run(&[
        "parse",
        "--machine",
        machine.to_str().unwrap(),
        "--input",
        seqs.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("not a machine file")
    );
    // Unknown input symbols are not an error: the prediction is empty, then re-anchored.
    let out = run(&[
        "extract",
        "--input",
        seqs.to_str().unwrap(),
        "--output",
        machine.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let unk = dir.path().join("u.jsonl");
    std::fs::write(
        &unk,
        r#"{"steps": [{"input": "zzz", "state": [0, 1], "output": "x"}, {"input": "a", "state": [0, 1], "output": "x"}]}"#,
    )
    .unwrap();
    let out = run(&[
        "parse",
        "--machine",
        machine.to_str().unwrap(),
        "--input",
        unk.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["steps"][0]["outputs"].as_array().unwrap().len(), 0);
    assert_eq!(v["steps"][1]["reanchored"], true);
    assert_eq!(v["steps"][1]["outputs"][0]["symbol"], "x");
}

/// The noisy automaton (σ = 0.05, x = 0.2) written with vector inputs and outputs: RobustGNG
/// quantizes them; the parser's predictions after "b a" must give P(a→b) ≈ x.
#[test]
fn vectors_are_quantized_with_robust_gng() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = dir.path().join("automaton.jsonl");
    let machine = dir.path().join("machine.json");
    let d = pushlearn::experiments::automaton::generate(1500, 0.05, 0.2, 3);
    let pts: Vec<&[f64]> = d.points.chunks_exact(2).collect();
    let mut steps = Vec::new();
    for t in 0..pts.len() - 1 {
        let o = [pts[t + 1][0] - pts[t][0], pts[t + 1][1] - pts[t][1]];
        steps.push(format!(
            r#"{{"input": [{}, {}], "state": [{}, {}], "output": [{}, {}]}}"#,
            pts[t][0], pts[t][1], pts[t][0], pts[t][1], o[0], o[1]
        ));
    }
    std::fs::write(&seqs, format!(r#"{{"steps": [{}]}}"#, steps.join(", "))).unwrap();
    let out = run(&[
        "extract",
        "--input",
        seqs.to_str().unwrap(),
        "--output",
        machine.to_str().unwrap(),
        "--input-epsilon",
        "1e-4",
        "--output-kappa",
        "1",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["input_symbols"], 3, "{summary}");
    assert_eq!(summary["output_symbols"], 4, "{summary}");
    let out = run(&[
        "parse",
        "--machine",
        machine.to_str().unwrap(),
        "--input",
        seqs.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let parsed = v["steps"].as_array().unwrap();
    let (mut sum, mut n) = (0.0, 0);
    for (t, step) in parsed.iter().enumerate().skip(1) {
        if d.symbols[t - 1] == 1 && d.symbols[t] == 0 {
            for o in step["outputs"].as_array().unwrap() {
                let proto = o["prototype"].as_array().unwrap();
                let (px, py) = (proto[0].as_f64().unwrap(), proto[1].as_f64().unwrap());
                // The a→b transition is the prototype near [1, 0].
                if (px - 1.0).abs() < 0.3 && py.abs() < 0.3 {
                    sum += o["p"].as_f64().unwrap();
                }
            }
            n += 1;
        }
    }
    let p = sum / n as f64;
    assert!((p - 0.2).abs() < 0.08, "P(b|ba) = {p} over {n} contexts");
}

/// `extract` with its defaults on §6.1 automata in other units: the thesis's centres times
/// 10⁻³ and times 10³ (with an offset). The quantizers adapt κ and ε to the data's spread, so
/// both give the 3 clusters, the 4 transitions and the two-state Mealy machine; the former
/// robot presets (`--preset robot`) gave 1 input symbol at 10⁻³ and hundreds of output symbols
/// (one state) at unit scale.
#[test]
fn extract_defaults_adapt_to_the_data_scale() {
    use pushlearn::experiments::automaton::{Automaton, MEANS, sequences_jsonl};
    let dir = tempfile::tempdir().unwrap();
    for (scale, offset) in [(1e-3, 0.0), (1.0, 0.0), (1e3, 5e4)] {
        let a = Automaton {
            means: MEANS.map(|m| m.map(|v| offset + scale * v)),
            sigma: 0.05 * scale,
            x: 0.2,
        };
        let seqs = dir.path().join(format!("automaton_{scale}.jsonl"));
        std::fs::write(&seqs, sequences_jsonl(&a.generate(1500, 7))).unwrap();
        let machine = dir.path().join("machine.json");
        let out = run(&[
            "extract",
            "--input",
            seqs.to_str().unwrap(),
            "--output",
            machine.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["input_symbols"], 3, "scale {scale}: {v}");
        assert_eq!(v["output_symbols"], 4, "scale {scale}: {v}");
        assert_eq!(v["states"], 2, "scale {scale}: {v}");
    }
}
