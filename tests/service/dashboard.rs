//! The dashboard (`GET /`): its routes and content types, its place outside auth, and the page
//! itself rendered by a real headless Chromium (Debian's `chromium`; `.ci/run` installs it),
//! first against fixture JSON that follows the API's documented shapes, then against a
//! running `pushlearn serve` that learnt from simulated trials.
//!
//! `PUSHLEARN_CHROMIUM` overrides the browser binary; `PUSHLEARN_SCREENSHOT=PATH` keeps the
//! end-to-end test's screenshot (it is always written into the test's temporary directory).

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Served, TestService, serve_command, spawn_served, test_config};
use axum::Router;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use pushlearn::config::{Role, TokenConfig};
use serde_json::{Value, json};

// ---- Chromium -------------------------------------------------------------------------------

fn chromium_binary() -> PathBuf {
    if let Some(p) = std::env::var_os("PUSHLEARN_CHROMIUM") {
        return PathBuf::from(p);
    }
    for p in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if Path::new(p).exists() {
            return PathBuf::from(p);
        }
    }
    panic!(
        "headless Chromium is needed for the dashboard tests but /usr/bin/chromium is missing: \
         run `.ci/test`, which installs Debian's `chromium`, or set \
         PUSHLEARN_CHROMIUM to a Chromium binary"
    );
}

/// Runs headless Chromium on `url` with `mode` (`--dump-dom` or `--screenshot=…`) and
/// returns its stdout. `budget_ms` of virtual time lets the page's 2 s poll run a few times
/// without the test waiting for it in real time.
fn chromium(url: &str, mode: &[String], budget_ms: u64) -> String {
    let profile = tempfile::tempdir().unwrap();
    let mut child = Command::new(chromium_binary())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--virtual-time-budget={budget_ms}"))
        .args(mode)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", chromium_binary().display()));
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut BufReader::new(stdout), &mut s).unwrap();
        s
    });
    let stderr = child.stderr.take().unwrap();
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut BufReader::new(stderr), &mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(40) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish within 40 s on {url}");
        }
        std::thread::sleep(Duration::from_millis(25));
    };
    let out = reader.join().unwrap();
    let err = err_reader.join().unwrap();
    assert!(
        status.success(),
        "chromium failed ({status:?}) on {url}:\n{err}"
    );
    out
}

fn dump_dom(url: &str) -> String {
    let dom = chromium(url, &["--dump-dom".to_owned()], 6000);
    assert!(dom.contains("</html>"), "not a DOM dump:\n{dom}");
    dom
}

fn screenshot(url: &str, path: &Path) {
    chromium(
        url,
        &[
            format!("--screenshot={}", path.display()),
            "--window-size=1400,1800".to_owned(),
        ],
        6000,
    );
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("no screenshot at {path:?}: {e}"));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 10_000,
        "the screenshot is not a PNG of a drawn page ({} bytes)",
        bytes.len()
    );
}

/// Every element marked `data-chart="…"`: its name and attributes.
#[derive(Debug)]
struct ChartMark {
    name: String,
    points: usize,
    states: Option<usize>,
    tag: String,
}

fn attribute(tag: &str, name: &str) -> Option<String> {
    let needle = format!(" {name}=\"");
    let start = tag.find(&needle)? + needle.len();
    let len = tag[start..].find('"')?;
    Some(tag[start..start + len].to_owned())
}

fn charts(dom: &str) -> Vec<ChartMark> {
    let mut marks = Vec::new();
    let mut rest = dom;
    while let Some(at) = rest.find(" data-chart=\"") {
        let open = rest[..at].rfind('<').expect("attribute inside a tag");
        let close = at + rest[at..].find('>').expect("tag ends");
        let tag = &rest[open..=close];
        let number = |n: &str| attribute(tag, n).map(|v| v.parse::<usize>().unwrap());
        marks.push(ChartMark {
            name: attribute(tag, "data-chart").unwrap(),
            points: number("data-points").unwrap_or_else(|| panic!("no data-points: {tag}")),
            states: number("data-states"),
            tag: tag.to_owned(),
        });
        rest = &rest[close..];
    }
    marks
}

const CHARTS: [&str; 8] = [
    "action-map",
    "norm-error-l",
    "action-frequencies",
    "validation",
    "training-runs",
    "queue",
    "region-tree",
    "machine",
];

fn chart<'a>(marks: &'a [ChartMark], name: &str) -> &'a ChartMark {
    let found: Vec<&ChartMark> = marks.iter().filter(|m| m.name == name).collect();
    assert_eq!(found.len(), 1, "chart {name:?} once in the page: {marks:?}");
    found[0]
}

/// The text of the element with `id` (a leaf element: its text runs to the next tag).
fn text_of(dom: &str, id: &str) -> String {
    let at = dom
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no #{id} in the page"));
    let start = at + dom[at..].find('>').unwrap() + 1;
    let end = start + dom[start..].find('<').unwrap();
    dom[start..end].trim().to_owned()
}

/// The `<rect>` of the action map's cell (row, col): its fill and its value.
fn map_cell(dom: &str, row: usize, col: usize) -> (String, Option<f64>) {
    let map = &dom[dom
        .find("data-chart=\"action-map\"")
        .expect("an action map")..];
    let needle = format!(" data-row=\"{row}\" data-col=\"{col}\"");
    let at = map
        .find(&needle)
        .unwrap_or_else(|| panic!("no cell ({row}, {col})"));
    let open = map[..at].rfind('<').unwrap();
    let tag = &map[open..open + map[open..].find('>').unwrap() + 1];
    (
        attribute(tag, "fill").unwrap(),
        attribute(tag, "data-value").map(|v| v.parse().unwrap()),
    )
}

/// The region tree as drawn: the markup from its container to the end of its card.
fn tree_of(dom: &str) -> &str {
    let at = dom.find("id=\"region-tree\"").expect("a region tree");
    &dom[at..at + dom[at..].find("</section>").unwrap()]
}

// ---- fixtures following /work/api-spec.md ---------------------------------------------------

const FIXTURE_TOKEN: &str = "fixture-read-token";

fn fixture_regions() -> Value {
    json!({"model_version": 7, "trials_learnt": 120, "regions": [
        {"id": 0, "parent": null, "children": [1, 2], "leaf": false, "depth": 0, "trials": 120,
         "split": {"dim": 3, "threshold": 0.12}, "input_nodes": 40, "output_nodes": 12,
         "states": 9, "concept_states": 6, "norm_error_l": 0.031, "machine_version": 4, "stale": false},
        {"id": 1, "parent": 0, "children": [], "leaf": true, "depth": 1, "trials": 70,
         "split": null, "input_nodes": 25, "output_nodes": 10, "states": 5,
         "concept_states": 3, "norm_error_l": 0.02, "machine_version": 7, "stale": false},
        {"id": 2, "parent": 0, "children": [], "leaf": true, "depth": 1, "trials": 50,
         "split": null, "input_nodes": 20, "output_nodes": 9, "states": 0,
         "concept_states": 0, "norm_error_l": null, "machine_version": null, "stale": true},
    ]})
}

fn fixture_machine(region: i64) -> Value {
    // Region 1: 5 states in a ring, each with a self-loop and an arrow to the next.
    let mut transitions = Vec::new();
    for s in 0..5 {
        transitions.push(json!({"from": s, "input": s % 3, "output": 1, "to": s, "p": 0.3}));
        transitions
            .push(json!({"from": s, "input": s % 3, "output": 2, "to": (s + 1) % 5, "p": 0.7}));
    }
    transitions.push(json!({"from": 3, "input": 1, "output": 0, "to": 1, "p": 1.0}));
    json!({"region": region, "kind": "trajectory", "states": 5, "inputs": 3, "outputs": 3,
           "transitions": transitions})
}

fn fixture_history() -> Value {
    let mut actions = Vec::new();
    let mut validation = Vec::new();
    for t in 1..=120 {
        let region = if t <= 10 {
            0
        } else if t % 3 == 0 {
            2
        } else {
            1
        };
        let mode = if t <= 10 {
            Value::Null
        } else if t % 2 == 0 {
            json!("greedy")
        } else {
            json!("random")
        };
        actions.push(json!({"trial": t, "region": region, "mode": mode}));
        if t > 10 {
            // The references appear only after trial 60 (an older service reported none).
            let knn = if t > 60 { json!(0.05) } else { Value::Null };
            validation.push(json!({"trial": t, "nrmse_step": 0.2 / (t as f64).sqrt(),
                                   "persistence_step": 0.09, "knn_step": knn}));
        }
    }
    let pts = |from: i64, to: i64, scale: f64| -> Vec<Value> {
        (from..=to)
            .map(|n| json!([n, scale / (n as f64)]))
            .collect()
    };
    json!({
        "model_version": 7, "trials_learnt": 120, "queue_pending": 2,
        "norm_error_l": [
            {"region": 0, "points": pts(10, 10, 0.5)},
            {"region": 1, "points": pts(11, 120, 0.8)},
            {"region": 2, "points": pts(11, 120, 1.1)},
        ],
        "actions": actions,
        "validation": validation,
        "training_runs": (1..=7).map(|v| json!({"finished_ms": 1_765_550_000_000_i64 + v * 60_000,
            "seconds": 0.5 + 0.1 * v as f64, "items": 10, "outcome": "ok", "model_version": v}))
            .chain([json!({"finished_ms": 1_765_550_500_000_i64, "seconds": 0.2, "items": 1,
                           "outcome": "failed", "model_version": null})])
            .rev() // newest first, as the service lists them
            .collect::<Vec<_>>(),
    })
}

/// Three start poses × four angle bins over 60–120°: start pose 0 in region 1, the others in
/// region 2. Trials 1–60 push from start pose 0, later ones alternate between 1 and 2.
fn fixture_action_map() -> Value {
    let trials: Vec<Value> = (1..=120)
        .map(|t| {
            let start = if t <= 60 { 0 } else { 1 + t % 2 };
            json!([t, start, 60 + (t * 7) % 60])
        })
        .collect();
    let history = |scale: f64| -> Vec<Value> {
        (1..=12)
            .map(|k| {
                let n = 10 * k;
                json!([n, scale / n as f64, 0.5 * scale / n as f64])
            })
            .collect()
    };
    json!({"model_version": 7, "trials_learnt": 120, "reward_kind": "learning_progress",
           "start_poses": 3, "angle_min_deg": 60.0, "angle_max_deg": 120.0, "angle_bins": 4,
           "cells": [[1, 1, 1, 1], [2, 2, 2, 2], [2, 2, 2, 2]],
           "regions": [
               {"id": 1, "trials": 70, "reward": 0.05, "error": 0.01, "history": history(1.0)},
               {"id": 2, "trials": 50, "reward": 0.2, "error": 0.03, "history": history(3.0)},
           ],
           "trials": trials})
}

/// Scene `big`: a complete binary tree of 511 regions (256 leaves), as a long run grows.
const BIG_DEPTH: usize = 8;

fn big_regions() -> Value {
    let n = (1usize << (BIG_DEPTH + 1)) - 1;
    let regions: Vec<Value> = (0..n)
        .map(|id| {
            let depth = (usize::BITS - 1 - (id + 1).leading_zeros()) as usize;
            let leaf = depth == BIG_DEPTH;
            let children: Vec<usize> = if leaf {
                vec![]
            } else {
                vec![2 * id + 1, 2 * id + 2]
            };
            json!({"id": id, "parent": if id == 0 { Value::Null } else { json!((id - 1) / 2) },
                   "children": children, "leaf": leaf, "depth": depth, "trials": 10,
                   "split": if leaf { Value::Null } else { json!({"dim": 0, "threshold": 0.0}) },
                   "input_nodes": 3, "output_nodes": 3, "states": 0, "concept_states": 0,
                   "norm_error_l": 0.1, "machine_version": null, "stale": false})
        })
        .collect();
    json!({"model_version": 3, "trials_learnt": 2560, "regions": regions})
}

fn big_action_map() -> Value {
    let first_leaf = (1usize << BIG_DEPTH) - 1;
    let (rows, bins) = (18, 24);
    let cells: Vec<Vec<usize>> = (0..rows)
        .map(|s| {
            (0..bins)
                .map(|b| first_leaf + (s * bins + b) * 256 / (rows * bins))
                .collect()
        })
        .collect();
    let regions: Vec<Value> = (first_leaf..first_leaf + 256)
        .map(|id| {
            json!({"id": id, "trials": 10, "reward": 0.01 * (id % 7) as f64,
                         "error": 0.02, "history": [[2560, 0.01 * (id % 7) as f64, 0.02]]})
        })
        .collect();
    let trials: Vec<Value> = (1..=2560)
        .map(|t| json!([t, t % rows, 60.0 + (t * 13 % 600) as f64 / 10.0]))
        .collect();
    json!({"model_version": 3, "trials_learnt": 2560, "reward_kind": "learning_progress",
           "start_poses": rows, "angle_min_deg": 60.0, "angle_max_deg": 120.0,
           "angle_bins": bins, "cells": cells, "regions": regions, "trials": trials})
}

fn fixture_scene(name: &str) -> Value {
    json!({"name": name, "object_kind": "box", "settings": {}, "normalisation": null,
           "created_ms": 1_765_540_000_000_i64, "trials": 121, "queue_pending": 2,
           "model_version": 7, "model_versions": [{"region": 1, "version": 7}],
           "trials_learnt": 120, "regions": 2, "machine_states": 5})
}

fn fixture_error(status: StatusCode, code: &str, message: &str) -> Response {
    (
        status,
        axum::Json(json!({"error": {"code": code, "message": message}})),
    )
        .into_response()
}

/// A stand-in for the service: the real dashboard routes beside fixture JSON, with bearer
/// auth on the API like the real one. Scene `default` has data; scene `empty` has none yet.
fn fixture_app() -> Router {
    fn authorised(h: &HeaderMap) -> Result<(), Response> {
        let ok = h
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v == format!("Bearer {FIXTURE_TOKEN}"));
        if ok {
            Ok(())
        } else {
            Err(fixture_error(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "a valid `Authorization: Bearer TOKEN` header is required",
            ))
        }
    }
    type P = axum::extract::Path<Vec<(String, String)>>;
    fn scene_of(p: &P) -> String {
        p.0.iter()
            .find(|(k, _)| k == "scene")
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    }
    Router::new()
        .merge(pushlearn::api::dashboard::routes())
        .route(
            "/v1/scenes",
            get(|h: HeaderMap| async move {
                authorised(&h)?;
                Ok::<_, Response>(axum::Json(
                    json!({"scenes": [fixture_scene("default"), fixture_scene("empty"),
                                      fixture_scene("big")]}),
                ))
            }),
        )
        .route(
            "/v1/scenes/{scene}",
            get(|h: HeaderMap, p: P| async move {
                authorised(&h)?;
                let mut v = fixture_scene(&scene_of(&p));
                if scene_of(&p) == "empty" {
                    v["model_version"] = json!(0);
                    v["trials"] = json!(0);
                    v["queue_pending"] = json!(0);
                    v["trials_learnt"] = json!(0);
                    v["regions"] = json!(1);
                    v["machine_states"] = json!(0);
                }
                Ok::<_, Response>(axum::Json(v))
            }),
        )
        .route(
            "/v1/scenes/{scene}/regions",
            get(|h: HeaderMap, p: P| async move {
                authorised(&h)?;
                Ok::<_, Response>(axum::Json(match scene_of(&p).as_str() {
                    "empty" => json!({"model_version": 0, "trials_learnt": 0, "regions": []}),
                    "big" => big_regions(),
                    _ => fixture_regions(),
                }))
            }),
        )
        .route(
            "/v1/scenes/{scene}/metrics/history",
            get(|h: HeaderMap, p: P| async move {
                authorised(&h)?;
                Ok::<_, Response>(axum::Json(if scene_of(&p) == "empty" {
                    json!({"model_version": 0, "trials_learnt": 0, "queue_pending": 0,
                           "norm_error_l": [], "actions": [], "validation": [],
                           "training_runs": []})
                } else {
                    fixture_history()
                }))
            }),
        )
        .route(
            "/v1/scenes/{scene}/metrics/action-map",
            get(|h: HeaderMap, p: P| async move {
                authorised(&h)?;
                Ok::<_, Response>(axum::Json(match scene_of(&p).as_str() {
                    "empty" => json!({"model_version": 0, "trials_learnt": 0,
                        "reward_kind": "learning_progress", "start_poses": 18,
                        "angle_min_deg": 60.0, "angle_max_deg": 120.0, "angle_bins": 24,
                        "cells": [], "regions": [], "trials": []}),
                    "big" => big_action_map(),
                    _ => fixture_action_map(),
                }))
            }),
        )
        .route(
            "/v1/scenes/{scene}/regions/{id}/machine",
            get(|h: HeaderMap, axum::extract::Path((_, id)): axum::extract::Path<(String, i64)>| async move {
                authorised(&h)?;
                match id {
                    0 | 1 => Ok(axum::Json(fixture_machine(id))),
                    2 => Err(fixture_error(StatusCode::SERVICE_UNAVAILABLE, "no_model",
                        "region 2 has no machine yet")),
                    _ => Err(fixture_error(StatusCode::NOT_FOUND, "not_found", "no such region")),
                }
            }),
        )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn page_draws_fixture_data_in_headless_chromium() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let server = tokio::spawn(async move { axum::serve(listener, fixture_app()).await });
    let run = |url: String| tokio::task::spawn_blocking(move || dump_dom(&url));

    // With the token: every chart drawn from the fixtures, point for point.
    let dom = run(format!("{base}/?token={FIXTURE_TOKEN}")).await.unwrap();
    let marks = charts(&dom);
    assert_eq!(
        chart(&marks, "norm-error-l").points,
        1 + 110 + 110,
        "every normErrorL point"
    );
    // Region 0 for trials 1–10, then regions 1 and 2 (plus its first zero) and the greedy share.
    let freq = chart(&marks, "action-frequencies");
    assert!(freq.points > 200, "{freq:?}");
    assert!(freq.tag.contains("data-series=\"4\""), "{freq:?}");
    assert_eq!(
        chart(&marks, "validation").points,
        2 * 110 + 60,
        "running means of the model, persistence and the k-NN reference where reported"
    );
    assert_eq!(chart(&marks, "training-runs").points, 8);
    let runs = &dom[dom.find("id=\"runs-table\"").unwrap()..];
    assert!(
        runs.find("class=\"bad\"").unwrap() < runs.find("class=\"ok\"").unwrap(),
        "the newest run (the failed one) heads the table"
    );
    assert!(chart(&marks, "queue").points >= 1);
    assert_eq!(chart(&marks, "region-tree").points, 3);
    // The default region is the leaf with the largest machine: region 1.
    let machine = chart(&marks, "machine");
    assert_eq!(machine.states, Some(5), "{machine:?}");
    assert_eq!(machine.points, 11);
    assert_eq!(text_of(&dom, "machine-region"), "1");
    assert_eq!(dom.matches("class=\"state\"").count(), 5);
    assert!(dom.contains("0/2 0.70"), "edge labels input/output p");
    assert_eq!(text_of(&dom, "tile-model-version"), "7");
    assert_eq!(text_of(&dom, "tile-trials-learnt"), "120");
    assert_eq!(text_of(&dom, "tile-queue"), "2");
    assert!(dom.contains("split m[3] at 0.120"), "region facts");
    assert!(
        dom.contains("<option value=\"empty\">empty</option>"),
        "scene selector"
    );
    assert!(
        text_of(&dom, "status").starts_with("updated"),
        "no error shown"
    );
    assert!(!dom.contains("no data yet"), "every chart has data");

    // The action map: 3 start poses × 4 angle bins, coloured by recent visits by default.
    let map = chart(&marks, "action-map");
    assert_eq!(map.points, 12, "{map:?}");
    assert_eq!(attribute(&map.tag, "data-visits").as_deref(), Some("120"));
    assert_eq!(attribute(&map.tag, "data-color").as_deref(), Some("recent"));
    assert_eq!(text_of(&dom, "map-time-label"), "120 of 120 trials");
    // The tree is small: every region shown, each parent with an open toggle.
    let tree = tree_of(&dom);
    assert_eq!(attribute(tree, "data-shown").as_deref(), Some("3"));
    assert!(
        tree.contains("data-toggle=\"0\" aria-expanded=\"true\""),
        "{tree}"
    );

    // Visits at two trial counts: start pose 1 gets its first trials after trial 60, so its
    // cells change colour between t = 30 and t = 120; start pose 0's stop changing at 60.
    let at = |t: usize, color: &str| {
        let url = format!("{base}/?token={FIXTURE_TOKEN}&color={color}&t={t}");
        tokio::task::spawn_blocking(move || dump_dom(&url))
    };
    let (early, late) = (
        at(30, "visits").await.unwrap(),
        at(120, "visits").await.unwrap(),
    );
    let marks_early = charts(&early);
    assert_eq!(
        attribute(&chart(&marks_early, "action-map").tag, "data-visits").as_deref(),
        Some("30")
    );
    assert_eq!(text_of(&early, "map-time-label"), "30 of 120 trials");
    let (fill_early, visits_early) = map_cell(&early, 1, 0);
    let (fill_late, visits_late) = map_cell(&late, 1, 0);
    assert_eq!(visits_early, Some(0.0));
    assert!(visits_late.unwrap() > 0.0, "{visits_late:?}");
    assert_ne!(fill_early, fill_late, "the colour changes with the visits");
    let total = |dom: &str| -> f64 {
        (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| map_cell(dom, r, c).1.unwrap())
            .sum()
    };
    assert_eq!(total(&early), 30.0);
    assert_eq!(total(&late), 120.0);
    // Reward by region as of its last trial up to t = 55: region 1's history at 50 is 1/50,
    // region 2's 3/50; the two regions differ in colour.
    let reward = at(55, "reward").await.unwrap();
    let (fill1, r1) = map_cell(&reward, 0, 2);
    let (fill2, r2) = map_cell(&reward, 2, 3);
    assert!((r1.unwrap() - 0.02).abs() < 1e-9, "{r1:?}");
    assert!((r2.unwrap() - 0.06).abs() < 1e-9, "{r2:?}");
    assert_ne!(fill1, fill2);
    let error = at(120, "error").await.unwrap();
    assert!(
        (map_cell(&error, 0, 0).1.unwrap() - 0.01).abs() < 1e-9,
        "error now"
    );

    // Collapsing the root hides its children (the URL carries what the user collapsed).
    let dom = run(format!("{base}/?token={FIXTURE_TOKEN}&collapsed=0"))
        .await
        .unwrap();
    let tree = tree_of(&dom);
    assert_eq!(attribute(tree, "data-shown").as_deref(), Some("1"));
    assert!(tree.contains("data-region=\"0\""));
    assert!(!tree.contains("data-region=\"1\"") && !tree.contains("data-region=\"2\""));
    assert!(tree.contains("aria-expanded=\"false\"") && tree.contains("+2 regions"));

    // Hundreds of regions: the map stays one cell per action bin, the tree opens to depth 2
    // (1 + 2 + 4 regions, the 4 collapsed), the normErrorL legend names 8.
    let dom = run(format!("{base}/?token={FIXTURE_TOKEN}&scene=big"))
        .await
        .unwrap();
    let marks = charts(&dom);
    let map = chart(&marks, "action-map");
    assert_eq!(map.points, 18 * 24);
    assert_eq!(attribute(&map.tag, "data-visits").as_deref(), Some("2560"));
    let tree = tree_of(&dom);
    assert_eq!(attribute(tree, "data-points").as_deref(), Some("511"));
    assert_eq!(attribute(tree, "data-shown").as_deref(), Some("7"));
    assert_eq!(
        tree.matches("+126 regions").count(),
        4,
        "each depth-2 subtree collapsed"
    );

    // A region given in the URL whose machine is not built yet says so.
    let dom = run(format!("{base}/?token={FIXTURE_TOKEN}&region=2"))
        .await
        .unwrap();
    let marks = charts(&dom);
    assert_eq!(chart(&marks, "machine").points, 0);
    assert!(dom.contains("no machine yet for region 2"));

    // A scene without data: every chart is marked empty and says so.
    let dom = run(format!("{base}/?token={FIXTURE_TOKEN}&scene=empty"))
        .await
        .unwrap();
    let marks = charts(&dom);
    for name in CHARTS {
        if name != "queue" {
            assert_eq!(chart(&marks, name).points, 0, "{name} is empty");
        }
    }
    assert!(dom.matches("no data yet").count() >= 6, "{dom}");

    // Without the token the page loads but the API refuses it, and the page says why.
    let dom = run(format!("{base}/")).await.unwrap();
    let status = text_of(&dom, "status");
    assert!(
        status.contains("unauthorized") && status.contains("?token="),
        "{status}"
    );
    server.abort();
}

// ---- routes and auth on the real service ----------------------------------------------------

#[tokio::test]
async fn assets_are_public_with_their_content_types_while_the_api_needs_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.auth.tokens = vec![TokenConfig {
        token: "dashboard-read-token".into(),
        role: Role::Read,
    }];
    let svc = TestService::start(config).await;
    for (path, content_type) in pushlearn::api::dashboard::ASSETS {
        let r = svc.get(path).await;
        assert_eq!(r.status(), 200, "GET {path} without a token");
        let header = |name: &str| {
            r.headers()
                .get(name)
                .map(|v| v.to_str().unwrap().to_owned())
                .unwrap_or_else(|| panic!("GET {path}: no {name}"))
        };
        assert_eq!(header("content-type"), content_type, "GET {path}");
        assert!(header("content-security-policy").contains("connect-src 'self'"));
        assert_eq!(header("x-content-type-options"), "nosniff");
        let body = r.text().await.unwrap();
        assert!(body.len() > 500, "GET {path}: {} bytes", body.len());
    }
    let page = svc.get("/").await.text().await.unwrap();
    for id in [
        "chart-norm-error-l",
        "chart-action-frequencies",
        "chart-validation",
        "chart-training-runs",
        "region-tree",
        "chart-machine",
        "scene-select",
    ] {
        assert!(page.contains(&format!("id=\"{id}\"")), "the page has #{id}");
    }
    // Unknown assets are JSON 404s like any other unknown route.
    let e = crate::common::error_of(svc.get("/dashboard/nope.js").await, 404).await;
    assert_eq!(e["code"], "not_found");
    // The API behind the page still needs the token.
    let e = crate::common::error_of(svc.get("/v1/scenes").await, 401).await;
    assert_eq!(e["code"], "unauthorized");
    let r = svc
        .client
        .get(svc.url("/v1/scenes"))
        .bearer_auth("dashboard-read-token")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    svc.stop().await;
}

// ---- end to end: `pushlearn serve` with learnt data -----------------------------------------

const READ_TOKEN: &str = "dashboard-e2e-read";
const WRITE_TOKEN: &str = "dashboard-e2e-write";
/// Enough for a first split of the root (φ = 10) and machines in the children.
const TRIALS: usize = 30;
const LEARN_LIMIT_S: u64 = 40;

fn serve(dir: &Path) -> Served {
    let config = dir.join("pushlearn.toml");
    std::fs::write(
        &config,
        format!(
            "[[auth.tokens]]\ntoken = \"{READ_TOKEN}\"\nrole = \"read\"\n\n\
             [[auth.tokens]]\ntoken = \"{WRITE_TOKEN}\"\nrole = \"write\"\n"
        ),
    )
    .unwrap();
    let mut cmd = serve_command(&dir.join("data"));
    cmd.arg("--config")
        .arg(&config)
        .env("PUSHLEARN_TRAINING__DEBOUNCE_MS", "100")
        .env("PUSHLEARN_TRAINING__MAX_DELAY_MS", "1000");
    spawn_served(cmd)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_of_a_learning_service_in_headless_chromium() {
    use pushlearn::sim::{ObjectKind, SceneConfig, Simulator};
    use rand::SeedableRng;

    let dir = tempfile::tempdir().unwrap();
    let served = serve(dir.path());
    let client = reqwest::Client::new();
    // The default scene's object is the polyflap.
    let sim = Simulator::new(ObjectKind::Polyflap, SceneConfig::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
    for k in 0..TRIALS {
        let action = sim.action_space().sample(&mut rng);
        let trial = sim.run(&action, k as u64);
        let r = client
            .post(format!("{}/v1/scenes/default/trials", served.url))
            .bearer_auth(WRITE_TOKEN)
            .json(&trial)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    }
    // Wait until every trial is learnt, so the page has a model and its whole history.
    let deadline = Instant::now() + Duration::from_secs(LEARN_LIMIT_S);
    loop {
        let scene: Value = client
            .get(format!("{}/v1/scenes/default", served.url))
            .bearer_auth(READ_TOKEN)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if scene["model_version"].as_i64().unwrap_or(0) >= 1
            && scene["trials_learnt"].as_u64() == Some(TRIALS as u64)
        {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{TRIALS} trials not learnt within {LEARN_LIMIT_S} s: {scene}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    let url = format!("{}/?token={READ_TOKEN}", served.url);
    let dom = {
        let url = url.clone();
        tokio::task::spawn_blocking(move || dump_dom(&url))
            .await
            .unwrap()
    };
    let marks = charts(&dom);
    for name in CHARTS {
        let m = chart(&marks, name);
        assert!(m.points > 0, "chart {name} has no content: {m:?}");
    }
    let machine = chart(&marks, "machine");
    assert!(machine.states.unwrap_or(0) >= 1, "{machine:?}");
    assert!(dom.matches("class=\"state\"").count() >= 1);
    let status = text_of(&dom, "status");
    assert!(status.starts_with("updated"), "an API error: {status}");

    // The page draws what the API says, point for point.
    let api = |path: String| {
        let client = client.clone();
        let url = format!("{}{path}", served.url);
        async move {
            let r = client
                .get(url)
                .bearer_auth(READ_TOKEN)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 200, "GET {path}");
            r.json::<Value>().await.unwrap()
        }
    };
    let history = api("/v1/scenes/default/metrics/history".into()).await;
    let regions = api("/v1/scenes/default/regions".into()).await;
    let len = |v: &Value| v.as_array().map_or(0, Vec::len);
    let norm_points: usize = history["norm_error_l"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| len(&s["points"]))
        .sum();
    assert_eq!(chart(&marks, "norm-error-l").points, norm_points);
    let finite = |field: &str| {
        history["validation"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|v| v[field].is_f64())
            .count()
    };
    assert_eq!(
        chart(&marks, "validation").points,
        finite("nrmse_step")
            + finite("persistence_step")
            + finite("velocity_step")
            + finite("knn_step"),
        "running means of the model, persistence, constant velocity and the k-NN reference"
    );
    assert_eq!(
        chart(&marks, "training-runs").points,
        len(&history["training_runs"])
    );
    assert_eq!(
        chart(&marks, "region-tree").points,
        len(&regions["regions"])
    );
    // The action map of the real endpoint: the default scene's 18 start poses × 24 bins,
    // every learnt trial counted once, each leaf with its history.
    let map = api("/v1/scenes/default/metrics/action-map".into()).await;
    assert_eq!(len(&map["cells"]), 18);
    assert!(
        map["cells"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| len(r) == 24)
    );
    assert_eq!(len(&map["trials"]), TRIALS);
    let leaves = regions["regions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["leaf"] == true)
        .count();
    assert_eq!(len(&map["regions"]), leaves);
    assert!(
        map["regions"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["history"]
                .as_array()
                .unwrap()
                .iter()
                .any(|p| p[2].is_f64())),
        "prequential errors in the leaves' histories: {map}"
    );
    let drawn_map = chart(&marks, "action-map");
    assert_eq!(drawn_map.points, 18 * 24);
    assert_eq!(
        attribute(&drawn_map.tag, "data-visits"),
        Some(TRIALS.to_string())
    );
    let shown: i64 = text_of(&dom, "machine-region").parse().unwrap();
    let drawn = api(format!("/v1/scenes/default/regions/{shown}/machine")).await;
    assert_eq!(machine.states, drawn["states"].as_u64().map(|n| n as usize));
    assert_eq!(machine.points, len(&drawn["transitions"]));
    assert_eq!(
        text_of(&dom, "tile-trials"),
        TRIALS.to_string(),
        "the page shows the stored trials"
    );

    let shot = dir.path().join("dashboard.png");
    {
        let shot = shot.clone();
        tokio::task::spawn_blocking(move || screenshot(&url, &shot))
            .await
            .unwrap();
    }
    if let Some(keep) = std::env::var_os("PUSHLEARN_SCREENSHOT") {
        std::fs::copy(&shot, &keep)
            .unwrap_or_else(|e| panic!("cannot copy the screenshot to {keep:?}: {e}"));
    }
    drop(served);
}
