//! Property tests of the API against hostile bodies, through the real router in-process
//! (`tower::ServiceExt::oneshot`, every layer included) on a real SQLite store:
//!
//! - mutated trial bodies (wrong lengths, strings for numbers, overflowing numbers, missing,
//!   null and extra fields, wrong types, truncated JSON, garbage bytes, step counts out of
//!   bounds, bad labels): never a 5xx; every refusal a 4xx with the JSON error shape and the
//!   row counts unchanged; and the service accepts exactly what `Trial` parsing plus
//!   `Trial::validate` accept (a local oracle), storing one trial per acceptance;
//! - mutated scene bodies, the same way;
//! - fixed hostile cases: 10^5 levels of nesting, a 10^6-element array within the body limit,
//!   a body over the limit;
//! - the CSV and sequences readers of `pushlearn::io` on arbitrary and corrupted text: no
//!   panic, and a corrupted line is the line the error names.
//!
//! The runs are seeded (proptest's ChaCha RNG from a fixed seed), so a failure reproduces.
//! Case counts and refusals by code are printed (`cargo test --test fuzz_api -- --nocapture`).

use std::collections::BTreeMap;
use std::sync::Mutex;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use proptest::prelude::*;
use proptest::test_runner::{Config as PropConfig, RngAlgorithm, TestRng, TestRunner};
use pushlearn::trial::Trial;
use serde_json::{Value, json};
use tower::ServiceExt;

use crate::common::{TestService, test_config};

/// What one request did.
struct Outcome {
    status: StatusCode,
    code: Option<String>,
}

/// Sends `body` to `path` through the full router and checks the reply's shape.
async fn send(svc: &TestService, path: &str, body: Vec<u8>) -> Outcome {
    let app = pushlearn::api::router(svc.running.state.clone());
    let request = Request::post(path)
        .header("content-type", "application/json")
        .body(Body::from(body))
        .unwrap();
    let response = app.oneshot(request).await.unwrap();
    let status = response.status();
    let is_json = response
        .headers()
        .get("content-type")
        .is_some_and(|v| v.as_bytes().starts_with(b"application/json"));
    let bytes = axum::body::to_bytes(response.into_body(), 1 << 20)
        .await
        .unwrap();
    assert!(
        !status.is_server_error(),
        "{status} for a client's body: {}",
        String::from_utf8_lossy(&bytes)
    );
    let code = if status.is_client_error() {
        assert!(is_json, "a {status} refusal without a JSON body");
        let v: Value = serde_json::from_slice(&bytes).expect("refusal body is JSON");
        let e = &v["error"];
        assert!(
            e["code"].is_string() && e["message"].is_string(),
            "refusal shape: {v}"
        );
        if let Some(f) = e.get("field") {
            assert!(f.is_string(), "field is a string: {v}");
        }
        Some(e["code"].as_str().unwrap().to_owned())
    } else {
        None
    };
    Outcome { status, code }
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![-2.0f64..2.0, Just(0.0), -1e6f64..1e6]
}

fn pose() -> impl Strategy<Value = Value> {
    proptest::collection::vec(finite(), 6).prop_map(|v| json!(v))
}

/// A valid trial body of 3..=50 steps (the test config's limits).
fn valid_trial() -> impl Strategy<Value = Value> {
    (
        pose(),
        proptest::collection::vec((pose(), pose()), 3..=50),
        proptest::option::of((0usize..8, 60.0f64..120.0)),
        proptest::option::of(prop_oneof![
            Just("sliding"),
            Just("flipping"),
            Just("tilting")
        ]),
        any::<bool>(),
    )
        .prop_map(|(m, steps, action, behavior, symbols)| {
            let n = steps.len();
            let mut t = json!({
                "motor_command": m,
                "steps": steps.into_iter()
                    .map(|(f, o)| json!({"finger": f, "object": o}))
                    .collect::<Vec<_>>(),
            });
            if let Some((p, a)) = action {
                t["action"] = json!({"start_pose": p, "angle_deg": a});
            }
            if let Some(b) = behavior {
                t["behavior"] = json!(b);
            }
            if symbols {
                t["symbols"] = json!((0..n).map(|k| [0.0, 0.5, -1.0][k % 3]).collect::<Vec<_>>());
            }
            t
        })
}

/// How a body is damaged. Indices are reduced modulo the real sizes when applied.
#[derive(Clone, Debug)]
enum Mutation {
    None,
    /// Adds (true) or removes a number of a pose: 0 = motor_command, k = step k-1's finger.
    PoseLength(usize, bool),
    StringForNumber(usize, usize),
    /// A number replaced by raw text that is not a finite f64 (1e999, NaN, …).
    RawNumber(usize, usize, &'static str),
    MissingField(&'static str),
    MissingStepField(usize, &'static str),
    NullField(&'static str),
    ExtraTopField(String),
    ExtraStepField(usize),
    WrongType(&'static str, Value),
    /// Steps repeated until there are this many (out of bounds above 50).
    StepCount(usize),
    NoSteps,
    BadSymbol(usize, f64),
    BadBehavior(String),
    Truncate(usize),
    Garbage(Vec<u8>),
    TrailingText,
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        2 => Just(Mutation::None),
        2 => (any::<usize>(), any::<bool>()).prop_map(|(i, add)| Mutation::PoseLength(i, add)),
        2 => (any::<usize>(), 0usize..6).prop_map(|(i, k)| Mutation::StringForNumber(i, k)),
        2 => (any::<usize>(), 0usize..6, prop_oneof![
            Just("1e999"), Just("-1e400"), Just("NaN"), Just("Infinity"), Just("1e99999999999"),
            Just("123456789012345678901234567890e300"), Just("--1"), Just("0x10"),
        ]).prop_map(|(i, k, t)| Mutation::RawNumber(i, k, t)),
        1 => prop_oneof![Just("motor_command"), Just("steps")].prop_map(Mutation::MissingField),
        1 => (any::<usize>(), prop_oneof![Just("finger"), Just("object")])
            .prop_map(|(i, f)| Mutation::MissingStepField(i, f)),
        1 => prop_oneof![Just("motor_command"), Just("steps"), Just("action"), Just("behavior"),
            Just("symbols")].prop_map(Mutation::NullField),
        1 => "[a-z_]{1,12}".prop_map(Mutation::ExtraTopField),
        1 => any::<usize>().prop_map(Mutation::ExtraStepField),
        2 => (prop_oneof![Just("motor_command"), Just("steps"), Just("action"), Just("behavior"),
                Just("symbols")],
              prop_oneof![Just(json!("text")), Just(json!(1)), Just(json!({})), Just(json!([[]])),
                Just(json!(true)), Just(json!({"start_pose": -1, "angle_deg": 90})),
                Just(json!({"start_pose": 1.5, "angle_deg": 90}))])
            .prop_map(|(f, v)| Mutation::WrongType(f, v)),
        1 => prop_oneof![0usize..3, 51usize..200].prop_map(Mutation::StepCount),
        1 => Just(Mutation::NoSteps),
        1 => (any::<usize>(), prop_oneof![Just(0.25), Just(2.0), Just(-0.75)])
            .prop_map(|(i, s)| Mutation::BadSymbol(i, s)),
        1 => "[A-Za-z]{0,10}".prop_map(Mutation::BadBehavior),
        2 => any::<usize>().prop_map(Mutation::Truncate),
        1 => proptest::collection::vec(any::<u8>(), 0..64).prop_map(Mutation::Garbage),
        1 => Just(Mutation::TrailingText),
    ]
}

const SENTINEL: &str = "\"__RAW_NUMBER__\"";

fn pose_mut(t: &mut Value, i: usize) -> &mut Vec<Value> {
    let n = t["steps"].as_array().map_or(0, Vec::len);
    let i = i % (n + 1);
    let v = if i == 0 {
        &mut t["motor_command"]
    } else {
        &mut t["steps"][i - 1]["finger"]
    };
    v.as_array_mut().expect("a pose")
}

/// The body bytes of a mutated trial.
fn apply(mut t: Value, m: &Mutation) -> Vec<u8> {
    let steps_len = t["steps"].as_array().map_or(0, Vec::len);
    match m {
        Mutation::None => {}
        Mutation::PoseLength(i, add) => {
            let p = pose_mut(&mut t, *i);
            if *add {
                p.push(json!(0.5));
            } else {
                p.pop();
            }
        }
        Mutation::StringForNumber(i, k) => pose_mut(&mut t, *i)[*k] = json!("0.5"),
        Mutation::RawNumber(i, k, _) => pose_mut(&mut t, *i)[*k] = json!("__RAW_NUMBER__"),
        Mutation::MissingField(f) => {
            t.as_object_mut().unwrap().remove(*f);
        }
        Mutation::MissingStepField(i, f) => {
            t["steps"][i % steps_len]
                .as_object_mut()
                .unwrap()
                .remove(*f);
        }
        Mutation::NullField(f) => t[*f] = Value::Null,
        Mutation::ExtraTopField(name) => {
            t.as_object_mut()
                .unwrap()
                .entry(name.clone())
                .or_insert(json!({"note": [1, 2, 3]}));
        }
        Mutation::ExtraStepField(i) => t["steps"][i % steps_len]["torque"] = json!(1.0),
        Mutation::WrongType(f, v) => t[*f] = v.clone(),
        Mutation::StepCount(n) => {
            let first = t["steps"][0].clone();
            t["steps"] = json!(vec![first; *n]);
            t.as_object_mut().unwrap().remove("symbols");
        }
        Mutation::NoSteps => t["steps"] = json!([]),
        Mutation::BadSymbol(i, s) => {
            t["symbols"] = json!(vec![0.0; steps_len]);
            t["symbols"][i % steps_len] = json!(s);
        }
        Mutation::BadBehavior(b) => t["behavior"] = json!(b),
        Mutation::Truncate(_) | Mutation::Garbage(_) | Mutation::TrailingText => {}
    }
    let mut text = serde_json::to_string(&t).unwrap();
    match m {
        Mutation::RawNumber(_, _, raw) => text = text.replacen(SENTINEL, raw, 1),
        Mutation::Truncate(at) => text.truncate(at % text.len()),
        Mutation::TrailingText => text.push_str(" {}"),
        Mutation::Garbage(bytes) => return bytes.clone(),
        _ => {}
    }
    text.into_bytes()
}

/// What the service should do with a body: `Trial` parsing and validation, locally.
fn oracle_accepts(body: &[u8], svc: &TestService) -> bool {
    let Ok(trial) = serde_json::from_slice::<Trial>(body) else {
        return false;
    };
    trial
        .validate(&svc.running.state.config.trials.limits())
        .is_ok()
}

#[derive(Default)]
struct Tally {
    cases: usize,
    accepted: usize,
    refused: BTreeMap<String, usize>,
}

impl Tally {
    fn record(&mut self, o: &Outcome) {
        self.cases += 1;
        match &o.code {
            Some(c) => {
                *self
                    .refused
                    .entry(format!("{} {c}", o.status.as_u16()))
                    .or_default() += 1
            }
            None => self.accepted += 1,
        }
    }
}

fn runner(cases: u32) -> TestRunner {
    let config = PropConfig {
        cases,
        failure_persistence: None,
        ..PropConfig::default()
    };
    TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
}

#[test]
fn mutated_trials_are_refused_cleanly_or_stored_once() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    // Training stays out of the way: the property is about ingestion.
    config.training.debounce_ms = 600_000;
    config.training.max_delay_ms = 600_000;
    let svc = rt.block_on(TestService::start(config));
    let tally = Mutex::new(Tally::default());
    let started = std::time::Instant::now();
    runner(500)
        .run(&(valid_trial(), mutation()), |(t, m)| {
            let body = apply(t, &m);
            let expect = oracle_accepts(&body, &svc);
            rt.block_on(async {
                let before = svc.counts().await;
                let o = send(&svc, "/v1/scenes/default/trials", body).await;
                let after = svc.counts().await;
                if o.status == StatusCode::CREATED {
                    prop_assert!(expect, "accepted what Trial::validate refuses ({m:?})");
                    prop_assert_eq!(after.trials, before.trials + 1);
                    prop_assert_eq!(after.training_queue, before.training_queue + 1);
                } else {
                    prop_assert!(o.status.is_client_error(), "{} ({m:?})", o.status);
                    prop_assert!(!expect, "refused a valid trial with {:?} ({m:?})", o.code);
                    prop_assert_eq!(after, before, "a refusal stored something ({:?})", m);
                }
                tally.lock().unwrap().record(&o);
                Ok::<(), TestCaseError>(())
            })
        })
        .unwrap();
    let tally = tally.into_inner().unwrap();
    eprintln!(
        "fuzz trials: {} cases in {:.1} s, {} accepted, refused by code: {:?}",
        tally.cases,
        started.elapsed().as_secs_f64(),
        tally.accepted,
        tally.refused
    );
    assert_eq!(tally.cases, 500);
    // The generator reaches every kind of answer.
    for code in ["400 invalid_json", "422 invalid_field", "422 invalid_trial"] {
        assert!(
            tally.refused.get(code).copied().unwrap_or(0) > 5,
            "{code}: {:?}",
            tally.refused
        );
    }
    assert!(tally.accepted > 20, "{} accepted", tally.accepted);
    rt.block_on(svc.stop());
}

#[derive(Clone, Debug)]
enum SceneMutation {
    None,
    Name(String),
    Kind(Value),
    Settings(Value),
    Missing(&'static str),
    Extra,
    Truncate(usize),
}

#[test]
fn mutated_scene_bodies_are_refused_cleanly() {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let svc = rt.block_on(TestService::start(test_config(dir.path())));
    let tally = Mutex::new(Tally::default());
    let strategy = (
        "[a-z]{1,8}",
        prop_oneof![
            2 => Just(SceneMutation::None),
            2 => prop_oneof![Just(String::new()), Just(" ".to_string()), Just("a/b".to_string()),
                "\\PC{0,300}"].prop_map(SceneMutation::Name),
            1 => prop_oneof![Just(json!(null)), Just(json!(3)), Just(json!("")), Just(json!([]))]
                .prop_map(SceneMutation::Kind),
            1 => prop_oneof![Just(json!("x")), Just(json!([1])), Just(json!({"deep": {"a": [1]}}))]
                .prop_map(SceneMutation::Settings),
            1 => prop_oneof![Just("name"), Just("object_kind")].prop_map(SceneMutation::Missing),
            1 => Just(SceneMutation::Extra),
            1 => any::<usize>().prop_map(SceneMutation::Truncate),
        ],
    );
    runner(150)
        .run(&strategy, |(name, m)| {
            let mut body = json!({"name": name, "object_kind": "box"});
            match &m {
                SceneMutation::Name(n) => body["name"] = json!(n),
                SceneMutation::Kind(k) => body["object_kind"] = k.clone(),
                SceneMutation::Settings(s) => body["settings"] = s.clone(),
                SceneMutation::Missing(f) => {
                    body.as_object_mut().unwrap().remove(*f);
                }
                SceneMutation::Extra => body["colour"] = json!("red"),
                _ => {}
            }
            let mut text = serde_json::to_string(&body).unwrap();
            if let SceneMutation::Truncate(at) = m {
                text.truncate(at % text.len());
            }
            rt.block_on(async {
                let before = svc.counts().await;
                let o = send(&svc, "/v1/scenes", text.into_bytes()).await;
                let after = svc.counts().await;
                if o.status == StatusCode::CREATED {
                    prop_assert_eq!(after.scenes, before.scenes + 1);
                } else {
                    prop_assert!(o.status.is_client_error(), "{}", o.status);
                    prop_assert_eq!(after, before);
                }
                tally.lock().unwrap().record(&o);
                Ok::<(), TestCaseError>(())
            })
        })
        .unwrap();
    let tally = tally.into_inner().unwrap();
    eprintln!(
        "fuzz scenes: {} cases, {} created, refused by code: {:?}",
        tally.cases, tally.accepted, tally.refused
    );
    assert!(tally.accepted > 10 && !tally.refused.is_empty());
    rt.block_on(svc.stop());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deep_nesting_and_huge_arrays_are_refused_cheaply() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.server.body_limit_bytes = 4 * 1024 * 1024;
    let svc = TestService::start(config).await;
    let before = svc.counts().await;
    let path = "/v1/scenes/default/trials";
    let mut cases: Vec<(&str, Vec<u8>, u16)> = Vec::new();
    // 10^5 levels of nesting, in an ignored field and in a typed one.
    let deep = |open: &str, close: &str| {
        let mut s = String::from("{\"motor_command\":[0,0,0,0,0,0],\"steps\":[],\"extra\":");
        s.push_str(&open.repeat(100_000));
        s.push_str(&close.repeat(100_000));
        s.push('}');
        s.into_bytes()
    };
    cases.push(("nested arrays", deep("[", "]"), 400));
    cases.push(("nested objects", deep("{\"a\":", "}"), 400));
    let mut s = "{\"motor_command\":".to_string() + &"[".repeat(100_000);
    s.push_str(&"]".repeat(100_000));
    s.push('}');
    cases.push(("nested motor_command", s.into_bytes(), 400));
    // 10^6-element arrays (2 MB, within the 4 MB limit).
    let million = format!("[{}0]", "0,".repeat(999_999));
    let valid = serde_json::to_value(crate::common::trial(5, 0.1)).unwrap();
    let mut t = valid.clone();
    t["symbols"] = serde_json::from_str(&million).unwrap();
    cases.push(("10^6 symbols", serde_json::to_vec(&t).unwrap(), 422));
    let body = format!("{{\"motor_command\":{million},\"steps\":[]}}");
    cases.push(("10^6-number pose", body.into_bytes(), 422));
    let body = format!("{{\"motor_command\":[0,0,0,0,0,0],\"steps\":{million}}}");
    cases.push(("10^6 numbers as steps", body.into_bytes(), 422));
    let body = format!(
        "{{\"motor_command\":[0,0,0,0,0,0],\"steps\":[],\"extra\":{}}}",
        million.replace('0', "\"x\"")
    );
    cases.push(("10^6 strings in an ignored field", body.into_bytes(), 422));
    // Over the limit.
    cases.push(("5 MB body", vec![b' '; 5 * 1024 * 1024], 413));
    for (what, body, status) in cases {
        let len = body.len();
        let started = std::time::Instant::now();
        let o = send(&svc, path, body).await;
        let took = started.elapsed();
        eprintln!(
            "{what}: {len} bytes -> {} {:?} in {took:?}",
            o.status.as_u16(),
            o.code
        );
        assert_eq!(o.status.as_u16(), status, "{what}: {:?}", o.code);
        assert!(took.as_secs() < 5, "{what} took {took:?}");
    }
    assert_eq!(svc.counts().await, before);
    svc.stop().await;
}

/// Valid CSV text: an optional header, rows of `dim` numbers, blank lines here and there.
fn csv_text() -> impl Strategy<Value = (String, Vec<usize>)> {
    (
        1usize..5,
        any::<bool>(),
        proptest::collection::vec(
            (proptest::collection::vec(finite(), 4), any::<bool>()),
            1..40,
        ),
    )
        .prop_map(|(dim, header, rows)| {
            let mut text = String::new();
            let mut data_lines = Vec::new();
            let mut line = 0;
            if header {
                text.push_str(
                    &(0..dim)
                        .map(|d| format!("x{d}"))
                        .collect::<Vec<_>>()
                        .join(","),
                );
                text.push('\n');
                line += 1;
            }
            for (row, blank) in rows {
                if blank {
                    text.push('\n');
                    line += 1;
                }
                let fields: Vec<String> = row[..dim].iter().map(|v| format!("{v}")).collect();
                text.push_str(&fields.join(", "));
                text.push('\n');
                line += 1;
                data_lines.push(line);
            }
            (text, data_lines)
        })
}

#[test]
fn csv_reader_never_panics_and_names_the_corrupted_line() {
    use pushlearn::io::csv::{CsvError, parse_points};
    let mut cases = 0;
    let by_kind: Mutex<BTreeMap<&str, usize>> = Mutex::new(BTreeMap::new());
    runner(300)
        .run(&"\\PC{0,200}", |text| {
            let _ = parse_points(&text);
            Ok(())
        })
        .unwrap();
    cases += 300;
    runner(300)
        .run(
            &(csv_text(), any::<usize>(), 0usize..4),
            |((text, data_lines), pick, how)| {
                prop_assert!(parse_points(&text).is_ok(), "valid CSV refused: {text:?}");
                let target = data_lines[pick % data_lines.len()];
                let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
                let row = &mut lines[target - 1];
                match how {
                    0 => row.push_str(", 1"),
                    1 => row.push_str(", abc"),
                    2 => *row = row.replacen(|c: char| c.is_ascii_digit(), "z", 1),
                    _ => row.push_str(", inf"),
                }
                let corrupted = lines.join("\n");
                let first = target == data_lines[0];
                let e = match parse_points(&corrupted) {
                    Err(e) => e,
                    // The first data row sets the width, and one without any number left
                    // reads as a header line: a one-row file can stay valid.
                    Ok(_) if first && (how == 0 || how == 2) => return Ok(()),
                    Ok(_) => return Err(TestCaseError::fail(format!("accepted {corrupted:?}"))),
                };
                let line = match &e {
                    CsvError::Ragged { line, .. } => *line,
                    CsvError::NotANumber { line, .. } => *line,
                    CsvError::NotFinite { line, .. } => *line,
                    CsvError::Empty => 0,
                };
                // Corrupting the first data row changes what the others are compared with
                // (its width), or makes it look like a header: then a later line is named.
                if first {
                    prop_assert!(line >= target || matches!(e, CsvError::Empty), "{e}");
                } else {
                    prop_assert_eq!(line, target, "{}", e);
                }
                let named = format!("line {line}");
                prop_assert!(e.to_string().contains(&named) || line == 0, "{}", e);
                *by_kind
                    .lock()
                    .unwrap()
                    .entry(match e {
                        CsvError::Ragged { .. } => "ragged",
                        CsvError::NotANumber { .. } => "not_a_number",
                        CsvError::NotFinite { .. } => "not_finite",
                        CsvError::Empty => "empty",
                    })
                    .or_default() += 1;
                Ok(())
            },
        )
        .unwrap();
    cases += 300;
    let by_kind = by_kind.into_inner().unwrap();
    eprintln!("fuzz csv: {cases} cases, corrupted-line errors by kind: {by_kind:?}");
}

#[test]
fn sequences_reader_never_panics_and_names_the_corrupted_line() {
    use pushlearn::io::sequences::read_sequences;
    let line_of = |states: &[f64], symbols: bool| -> String {
        let steps: Vec<Value> = states
            .windows(2)
            .enumerate()
            .map(|(k, w)| {
                let io = if symbols {
                    (json!(format!("s{}", k % 3)), json!(format!("o{}", k % 2)))
                } else {
                    (json!([w[0], 1.0]), json!([w[1]]))
                };
                json!({"input": io.0, "state": [w[0]], "output": io.1})
            })
            .collect();
        serde_json::to_string(&json!({ "steps": steps })).unwrap()
    };
    let mut cases = 0;
    runner(300)
        .run(&"\\PC{0,200}", |text| {
            let _ = read_sequences(&text);
            Ok(())
        })
        .unwrap();
    cases += 300;
    let strategy = (
        proptest::collection::vec(proptest::collection::vec(finite(), 3..10), 1..12),
        any::<bool>(),
        any::<usize>(),
        0usize..5,
        any::<usize>(),
    );
    runner(300)
        .run(&strategy, |(seqs, symbols, pick, how, cut)| {
            let mut lines: Vec<String> = seqs.iter().map(|s| line_of(s, symbols)).collect();
            let text = lines.join("\n");
            prop_assert!(read_sequences(&text).is_ok(), "valid file refused: {text}");
            let target = pick % lines.len();
            let l = &mut lines[target];
            match how {
                0 => {
                    let at = 1 + cut % (l.len() - 1);
                    l.truncate(at);
                }
                1 => *l = l.replacen("\"steps\"", "\"stops\"", 1),
                2 => *l = l.replacen("\"state\":[", "\"state\":[\"x\",", 1),
                3 => *l = l.replacen("\"input\":", "\"input\":{},\"ignored\":", 1),
                _ => l.push_str(" trailing"),
            }
            let corrupted = lines.join("\n");
            let e = match read_sequences(&corrupted) {
                Err(e) => e,
                Ok(_) => return Err(TestCaseError::fail(format!("accepted {corrupted}"))),
            };
            prop_assert_eq!(e.line, target + 1, "{}", e);
            let named = format!("line {}", target + 1);
            prop_assert!(e.to_string().starts_with(&named), "{}", e);
            Ok(())
        })
        .unwrap();
    cases += 300;
    eprintln!("fuzz sequences: {cases} cases");
}

/// Every number of a reply is a JSON number: serde_json writes NaN and ±inf as `null`, so a
/// prediction that overflowed would show up here.
fn no_nulls(v: &Value, path: &str) -> Result<(), String> {
    match v {
        Value::Null => Err(format!("null at {path}")),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .try_for_each(|(k, x)| no_nulls(x, &format!("{path}[{k}]"))),
        Value::Object(o) => o
            .iter()
            .try_for_each(|(k, x)| no_nulls(x, &format!("{path}.{k}"))),
        _ => Ok(()),
    }
}

#[derive(Clone, Debug)]
enum PredictMutation {
    None,
    /// A number of a pose replaced by a huge or tiny finite value, or raw non-finite text.
    Number(usize, usize, &'static str),
    PoseLength(usize, bool),
    Truncate(usize),
    Prefix(usize),
    Extra,
    Missing(&'static str),
}

/// Sends `body` and returns the reply's JSON, checking the answer is 200 (with finite
/// numbers), 503 `no_model` or a well-formed 4xx.
async fn send_json(svc: &TestService, path: &str, body: Vec<u8>) -> (Outcome, Value) {
    let app = pushlearn::api::router(svc.running.state.clone());
    let request = Request::post(path)
        .header("content-type", "application/json")
        .body(Body::from(body))
        .unwrap();
    let response = app.oneshot(request).await.unwrap();
    let status = response.status();
    let bytes = axum::body::to_bytes(response.into_body(), 1 << 22)
        .await
        .unwrap();
    let v: Value = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
    let code = v["error"]["code"].as_str().map(str::to_owned);
    if status.is_client_error() || status.is_server_error() {
        assert!(
            v["error"]["code"].is_string() && v["error"]["message"].is_string(),
            "{status}: {v}"
        );
    }
    assert!(
        !status.is_server_error()
            || (status == StatusCode::SERVICE_UNAVAILABLE && code.as_deref() == Some("no_model")),
        "{status} {v}"
    );
    (Outcome { status, code }, v)
}

/// Pose `i` of a prediction body (modulo their number): the motor command, then the
/// observed objects (`predict/step`) or the finger path (trajectory, concept).
fn predict_pose(body: &mut Value, route: usize, i: usize) -> &mut Vec<Value> {
    let list = if route == 0 { "steps" } else { "finger" };
    let n = body[list].as_array().map_or(0, Vec::len);
    let i = i % (n + 1);
    let v = if i == 0 {
        &mut body["motor_command"]
    } else if route == 0 {
        &mut body["steps"][i - 1]["object"]
    } else {
        &mut body["finger"][i - 1]
    };
    v.as_array_mut().expect("a pose")
}

#[test]
fn mutated_prediction_bodies_against_a_trained_model() {
    use pushlearn::experiments::push::random_trials;
    use pushlearn::learning::params::LearnerParams;
    use pushlearn::sim::{ObjectKind, SceneConfig, Simulator};
    use pushlearn::training::LearnerJob;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.server.body_limit_bytes = 1 << 20;
    config.trials.max_steps = 2000;
    let sim = Simulator::new(ObjectKind::Polyflap, SceneConfig::default());
    let train = random_trials(&sim, 16, 5, None);
    let probes = random_trials(&sim, 8, 77, None);
    let svc = rt.block_on(async {
        let job = LearnerJob::new(LearnerParams::default());
        let svc = TestService::start_with(config, std::sync::Arc::new(job)).await;
        for t in &train {
            let r = svc
                .post(
                    "/v1/scenes/default/trials",
                    &serde_json::to_value(t).unwrap(),
                )
                .await;
            assert_eq!(r.status(), 201);
        }
        let started = std::time::Instant::now();
        while svc.get_json("/v1/scenes/default").await["trials_learnt"]
            .as_u64()
            .unwrap_or(0)
            < train.len() as u64
        {
            assert!(started.elapsed().as_secs() < 120, "no model after 120 s");
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
        svc
    });
    let tally = Mutex::new(Tally::default());
    let strategy = (
        0..probes.len(),
        0usize..3,
        prop_oneof![
            2 => Just(PredictMutation::None),
            3 => (any::<usize>(), 0usize..6, prop_oneof![
                Just("1e300"), Just("-1e308"), Just("1.7976931348623157e308"), Just("5e-324"),
                Just("1e999"), Just("NaN"), Just("-0.0"), Just("123456789.123456789"),
            ]).prop_map(|(i, k, t)| PredictMutation::Number(i, k, t)),
            1 => (any::<usize>(), any::<bool>()).prop_map(|(i, a)| PredictMutation::PoseLength(i, a)),
            1 => any::<usize>().prop_map(PredictMutation::Truncate),
            1 => (0usize..4).prop_map(PredictMutation::Prefix),
            1 => Just(PredictMutation::Extra),
            1 => prop_oneof![Just("motor_command"), Just("steps"), Just("finger"),
                Just("initial_object")].prop_map(PredictMutation::Missing),
        ],
    );
    let started = std::time::Instant::now();
    runner(300)
        .run(&strategy, |(p, route, m)| {
            let t = &probes[p];
            let (path, mut body) = match route {
                0 => (
                    "/v1/scenes/default/predict/step",
                    json!({"motor_command": t.motor_command, "steps": &t.steps[..t.steps.len() / 2]}),
                ),
                r => (
                    if r == 1 {
                        "/v1/scenes/default/predict/trajectory"
                    } else {
                        "/v1/scenes/default/predict/concept"
                    },
                    json!({
                        "motor_command": t.motor_command,
                        "initial_object": t.steps[0].object,
                        "finger": t.steps.iter().map(|s| s.finger).collect::<Vec<_>>(),
                    }),
                ),
            };
            let mut raw = None;
            match &m {
                PredictMutation::None | PredictMutation::Truncate(_) => {}
                PredictMutation::Number(i, k, text) => {
                    predict_pose(&mut body, route, *i)[*k] = json!("__RAW__");
                    raw = Some(*text);
                }
                PredictMutation::PoseLength(i, add) => {
                    let v = predict_pose(&mut body, route, *i);
                    if *add {
                        v.push(json!(1.0));
                    } else {
                        v.pop();
                    }
                }
                PredictMutation::Prefix(n) => {
                    let list = if route == 0 { "steps" } else { "finger" };
                    let a = body[list].as_array_mut().unwrap();
                    a.truncate(*n);
                }
                PredictMutation::Extra => body["next_action"] = json!(1),
                PredictMutation::Missing(f) => {
                    body.as_object_mut().unwrap().remove(*f);
                }
            }
            let mut text = serde_json::to_string(&body).unwrap();
            if let Some(raw) = raw {
                text = text.replacen("\"__RAW__\"", raw, 1);
            }
            if let PredictMutation::Truncate(at) = m {
                text.truncate(at % text.len());
            }
            rt.block_on(async {
                let (o, reply) = send_json(&svc, path, text.into_bytes()).await;
                if o.status.is_success()
                    && let Err(e) = no_nulls(&reply, "")
                {
                    return Err(TestCaseError::fail(format!("{e} in {reply} ({m:?})")));
                }
                tally.lock().unwrap().record(&o);
                Ok::<(), TestCaseError>(())
            })
        })
        .unwrap();
    let tally = tally.into_inner().unwrap();
    eprintln!(
        "fuzz predictions: {} cases in {:.1} s against a model of {} trials, {} answered 200, \
         others by code: {:?}",
        tally.cases,
        started.elapsed().as_secs_f64(),
        train.len(),
        tally.accepted,
        tally.refused
    );
    assert!(tally.accepted > 50, "{} answered", tally.accepted);
    rt.block_on(svc.stop());
}
