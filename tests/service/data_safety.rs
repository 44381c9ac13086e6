//! Data safety with the real binary: `pushlearn backup` while writers post trials (the copy
//! opens as a data directory and holds every trial acknowledged before the backup started),
//! `pushlearn export` from one service and `pushlearn import` into another (the trials compare
//! equal; a second import stores nothing; a bad line is reported by number and the rest go in).

use std::path::Path;
use std::process::Output;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::common::{TestService, pushlearn_command, test_config, trial};
use pushlearn::cli::transfer::EXPORT_PAGE;
use pushlearn::store::Store;
use pushlearn::trial::Trial;
use serde_json::{Value, json};
use tokio::sync::Mutex;

async fn run(args: Vec<String>) -> Output {
    tokio::task::spawn_blocking(move || pushlearn_command().args(&args).output().unwrap())
        .await
        .unwrap()
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every trial of the default scene, in id order, through the library (no paging limits).
async fn stored_trials(svc: &TestService) -> Vec<Trial> {
    let store = &svc.running.state.store;
    let scene = store.scene_by_name("default").await.unwrap().unwrap();
    store
        .list_trials(scene.id, 0, i64::MAX)
        .await
        .unwrap()
        .into_iter()
        .map(|t| t.trial)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn backup_while_writing_holds_every_trial_acknowledged_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let svc = Arc::new(TestService::start(test_config(&data)).await);
    let acked = Arc::new(Mutex::new(Vec::<i64>::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let mut writers = Vec::new();
    for w in 0..3 {
        let (svc, acked, stop) = (svc.clone(), acked.clone(), stop.clone());
        writers.push(tokio::spawn(async move {
            let mut k = 0;
            while !stop.load(Ordering::Relaxed) {
                let r = svc
                    .post(
                        "/v1/scenes/default/trials",
                        &trial(8, w as f64 + k as f64 * 1e-3),
                    )
                    .await;
                assert_eq!(r.status(), 201);
                let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
                acked.lock().await.push(id);
                k += 1;
            }
        }));
    }
    while acked.lock().await.len() < 30 {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let before: Vec<i64> = acked.lock().await.clone();
    let out_file = dir.path().join("backup.sqlite3");
    let out = run(args(&[
        "backup",
        "--data-dir",
        data.to_str().unwrap(),
        "--output",
        out_file.to_str().unwrap(),
    ]))
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let during = acked.lock().await.len();
    stop.store(true, Ordering::Relaxed);
    for w in writers {
        w.await.unwrap();
    }
    let total = acked.lock().await.clone();
    assert!(
        during > before.len(),
        "writers kept going during the backup ({} then {during})",
        before.len()
    );
    let printed = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(printed.contains("backup written to"), "{printed}");

    // The copy is a working data directory.
    let restored = dir.path().join("restored");
    std::fs::create_dir(&restored).unwrap();
    std::fs::copy(&out_file, restored.join(pushlearn::store::DB_FILE)).unwrap();
    let store = Store::open(&restored, 2, "box").await.unwrap();
    let scene = store.scene_by_name("default").await.unwrap().unwrap();
    let ids: Vec<i64> = store
        .list_trials(scene.id, 0, i64::MAX)
        .await
        .unwrap()
        .iter()
        .map(|t| t.id)
        .collect();
    for id in &before {
        assert!(
            ids.contains(id),
            "trial {id} acknowledged before the backup is missing"
        );
    }
    // Nothing in the copy that was never acknowledged, and each trial once.
    let mut sorted = ids.clone();
    sorted.dedup();
    assert_eq!(sorted.len(), ids.len());
    assert!(ids.iter().all(|id| total.contains(id)));
    // Every trial's training-queue row came along in the same transaction.
    let counts = store.row_counts().await.unwrap();
    assert_eq!(counts.training_queue, ids.len() as i64);
    store.close().await;
    eprintln!(
        "backup: {} acknowledged before, {} in the copy, {} acknowledged in all",
        before.len(),
        ids.len(),
        total.len()
    );

    // No overwrite without --force, a clear error, and the old file untouched.
    let size = std::fs::metadata(&out_file).unwrap().len();
    let out = run(args(&[
        "backup",
        "--data-dir",
        data.to_str().unwrap(),
        "--output",
        out_file.to_str().unwrap(),
    ]))
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--force"), "{}", stderr(&out));
    assert_eq!(std::fs::metadata(&out_file).unwrap().len(), size);
    let out = run(args(&[
        "backup",
        "--data-dir",
        data.to_str().unwrap(),
        "--output",
        out_file.to_str().unwrap(),
        "--force",
    ]))
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let out = run(args(&[
        "backup",
        "--data-dir",
        dir.path().join("nothing-here").to_str().unwrap(),
        "--output",
        dir.path().join("x").to_str().unwrap(),
    ]))
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("no database"), "{}", stderr(&out));
    Arc::into_inner(svc).unwrap().stop().await;
}

fn import_args(url: &str, file: &Path) -> Vec<String> {
    args(&["import", "--server", url, file.to_str().unwrap()])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn export_import_round_trip_is_idempotent_and_reports_bad_lines() {
    let dir = tempfile::tempdir().unwrap();
    let a = TestService::start(test_config(&dir.path().join("a"))).await;
    // More than one page of the export, with varied optional fields.
    let total = EXPORT_PAGE + 3;
    let mut posted = Vec::new();
    for k in 0..total {
        let mut body = trial(3 + k % 5, k as f64 * 1e-3);
        if k % 3 == 0 {
            body.as_object_mut().unwrap().remove("action");
            body.as_object_mut().unwrap().remove("behavior");
        }
        if k % 7 == 0 {
            let n = body["steps"].as_array().unwrap().len();
            body["symbols"] = json!(vec![0.5; n]);
        }
        posted.push(body);
    }
    for body in &posted {
        assert_eq!(
            a.post("/v1/scenes/default/trials", body).await.status(),
            201
        );
    }
    let file = dir.path().join("trials.jsonl");
    let out = run(args(&[
        "export",
        "--server",
        &a.url,
        "--output",
        file.to_str().unwrap(),
    ]))
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&file).unwrap();
    assert_eq!(text.lines().count(), total);

    let b = TestService::start(test_config(&dir.path().join("b"))).await;
    let out = run(import_args(&b.url, &file)).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&format!("{total} new, 0 already present, 0 refused")),
        "{}",
        stderr(&out)
    );
    let from_a = stored_trials(&a).await;
    let from_b = stored_trials(&b).await;
    assert_eq!(from_a.len(), total);
    assert_eq!(
        from_a, from_b,
        "the imported trials equal the exported ones"
    );

    // Re-import: nothing new.
    let counts = b.counts().await;
    let out = run(import_args(&b.url, &file)).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&format!("0 new, {total} already present")),
        "{}",
        stderr(&out)
    );
    assert_eq!(b.counts().await, counts);

    // Bad lines are reported by number; the good ones go in; the exit status says so.
    let good: Vec<&str> = text.lines().take(2).collect();
    let fresh = serde_json::to_string(&trial(4, 9.0)).unwrap();
    let mixed = format!(
        "{}\n{{\"motor_command\": [1, 2\n\n{}\n{}\n{}\n",
        good[0], r#"{"motor_command":[1,2,3,4,5],"steps":[]}"#, fresh, good[1]
    );
    let mixed_file = dir.path().join("mixed.jsonl");
    std::fs::write(&mixed_file, mixed).unwrap();
    let out = run(import_args(&b.url, &mixed_file)).await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.contains("mixed.jsonl:2: refused: 400 invalid_json"),
        "{e}"
    );
    assert!(
        e.contains("mixed.jsonl:4: refused: 422 invalid_field") && e.contains("motor_command"),
        "{e}"
    );
    assert!(e.contains("1 new, 2 already present, 2 refused"), "{e}");
    assert!(e.contains("lines 2, 4"), "{e}");
    assert_eq!(b.counts().await.trials, counts.trials + 1);
    a.stop().await;
    b.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_store_refuses_new_trials_with_503_and_keeps_every_acknowledged_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    // A 1 MiB store fills after a few thousand small trials: the same SQLITE_FULL as a full
    // disk.
    config.server.db_max_size_mib = 1;
    let svc = TestService::start(config).await;
    let mut acked = Vec::new();
    let mut refused = None;
    for k in 0..20_000 {
        let r = svc
            .post("/v1/scenes/default/trials", &trial(40, k as f64 * 1e-3))
            .await;
        match r.status().as_u16() {
            201 => acked.push(r.json::<Value>().await.unwrap()["id"].as_i64().unwrap()),
            503 => {
                assert!(r.headers().contains_key("retry-after"));
                refused = Some(r.json::<Value>().await.unwrap());
                break;
            }
            s => panic!("unexpected status {s}: {}", r.text().await.unwrap()),
        }
    }
    let refused = refused.expect("the store never filled up");
    assert_eq!(refused["error"]["code"], "store_unavailable", "{refused}");
    assert!(acked.len() > 10, "{}", acked.len());
    // Reads still work, and every acknowledged trial is stored.
    let stored = stored_trials(&svc).await;
    assert_eq!(stored.len(), acked.len());
    assert_eq!(
        svc.get_json("/v1/scenes/default").await["trials"],
        acked.len()
    );
    svc.stop().await;
    // After a restart without the limit, nothing acknowledged is missing and writes go on.
    let mut config = test_config(dir.path());
    config.server.db_max_size_mib = 0;
    let svc = TestService::start(config).await;
    assert_eq!(stored_trials(&svc).await.len(), acked.len());
    let r = svc.post("/v1/scenes/default/trials", &trial(40, 0.5)).await;
    assert_eq!(r.status(), 201);
    svc.stop().await;
}
