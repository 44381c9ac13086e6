//! `pushlearn check predictions`: the prediction errors of a service as a robot sees them, the
//! protocol of issue 12's table. N simulated trials (`pushlearn sim`'s generator) are imported
//! into a fresh scene, the service learns them, then M other trials are predicted through the
//! HTTP API:
//!
//! - one-step: `predict/step` with the observed steps 0..=t and `next_finger` = a(t+1), for
//!   t = 1..n−1 (and once more without `next_finger`);
//! - long-term: `predict/trajectory` from b(0) and the whole finger path, steps 1..=n;
//! - behaviour: `predict/concept` from the same (the action alone), against the trial's label.
//!
//! Beside them, on the same validation steps: persistence, constant velocity, and the
//! references of `experiment push` fitted on the same N training trials (k-NN one-step, 1- and
//! 5-NN over actions; `learning::reference`), computed here, in the client. Errors are the mean
//! position error (mm) and geodesic orientation error (degrees) per predicted step, against the
//! trial as simulated (with `--noise`, the noisy poses: what a tracker reports).
//!
//! Without `--server` a fresh `pushlearn serve` (this binary) is started on an ephemeral
//! loopback port over a temporary data directory and stopped (SIGTERM) at the end; with it, a
//! new scene `check-predictions-<ms>` is created on that service, so its other scenes are not
//! touched.
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use serde::Serialize;
use serde_json::{Value, json};
use tokio::sync::Semaphore;

use super::client::{ApiClient, path_segment};
use super::transfer::line_key;
use crate::features::FeatureScaling;
use crate::geometry::{apply_motion, motion, pose_distance};
use crate::learning::evaluate::References;
use crate::learning::stats::Tail;
use crate::sim::{ObjectKind, Physics, Simulator, TrackerNoise};
use crate::trial::{Behavior, Pose, Trial};

#[derive(Args, Debug, Clone)]
pub struct PredictionsArgs {
    /// Base URL of a running service; without it a fresh `serve` is started on a temporary
    /// directory.
    #[arg(long, value_name = "URL")]
    pub server: Option<String>,
    /// Bearer token (role `write`) of `--server`.
    #[arg(long, env = "PUSHLEARN_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Trials imported and learnt.
    #[arg(long, default_value_t = 500)]
    pub trials: usize,
    /// Other trials predicted.
    #[arg(long, default_value_t = 300)]
    pub validation: usize,
    /// The simulated scene (see `pushlearn sim`).
    #[arg(long, default_value = "fixed")]
    pub physics: Physics,
    #[arg(long, default_value = "polyflap")]
    pub object: ObjectKind,
    /// Tracker noise on the object poses of both sets.
    #[arg(long)]
    pub noise: bool,
    /// Seed of the training trials (the validation trials use seed + 1).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Requests in flight at once while predicting.
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,
    /// Give up waiting for the service to learn after this many seconds.
    #[arg(long, default_value_t = 3600)]
    pub timeout: u64,
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Mean errors per predicted step.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Errors {
    pub position_mm: f64,
    pub orientation_deg: f64,
    pub steps: usize,
}

#[derive(Clone, Copy, Debug, Default)]
struct Acc {
    position_m: f64,
    orientation_rad: f64,
    steps: usize,
}

impl Acc {
    fn add(&mut self, predicted: &Pose, truth: &Pose) {
        let (dp, angle) = pose_distance(predicted, truth);
        self.position_m += dp;
        self.orientation_rad += angle;
        self.steps += 1;
    }

    fn errors(&self) -> Errors {
        let n = self.steps.max(1) as f64;
        Errors {
            position_mm: 1000.0 * self.position_m / n,
            orientation_deg: (self.orientation_rad / n).to_degrees(),
            steps: self.steps,
        }
    }
}

/// What `check predictions` measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PredictionsReport {
    pub server: String,
    pub scene: String,
    pub physics: Physics,
    pub noise: bool,
    pub trials: usize,
    pub validation: usize,
    /// Seconds from the first imported trial until every trial was learnt and every region
    /// had its machines.
    pub learn_seconds: f64,
    pub regions: usize,
    pub machine_states: usize,
    pub service_step: Errors,
    pub service_step_without_next_finger: Errors,
    pub service_long: Errors,
    /// Trials whose behaviour `predict/concept` got right, and of how many.
    pub concept_right: usize,
    pub concept_trials: usize,
    /// Trials whose behaviour the 1 and 5 nearest training actions' majority got right (a
    /// reference for `concept_right`).
    pub nearest_action_concept_right: usize,
    pub nearest_actions5_concept_right: usize,
    pub persistence_step: Errors,
    pub persistence_long: Errors,
    pub velocity_step: Errors,
    pub knn_step: Errors,
    pub nearest_action_long: Errors,
    pub nearest_actions5_long: Errors,
    /// The long-term errors trial by trial against the 5 nearest actions'.
    pub long_tail: Tail,
    /// Mean latency of the prediction requests (client side, ms), `concurrency` in flight.
    pub step_ms: f64,
    pub trajectory_ms: f64,
    pub concurrency: usize,
}

/// A `pushlearn serve` child on a temporary directory; stopped and removed when dropped.
struct Spawned {
    child: Child,
    dir: PathBuf,
    url: String,
}

impl Spawned {
    fn start() -> anyhow::Result<Spawned> {
        let exe = std::env::current_exe().context("cannot find this binary to start `serve`")?;
        let dir = std::env::temp_dir().join(format!(
            "pushlearn-check-predictions-{}-{}",
            std::process::id(),
            crate::store::now_ms()
        ));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut child = Command::new(exe)
            .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
            .arg(&dir)
            .env("PUSHLEARN_LOG__LEVEL", "warn")
            .stdout(Stdio::piped())
            .spawn()
            .context("cannot start `pushlearn serve`")?;
        let mut line = String::new();
        if let Some(out) = child.stdout.take() {
            BufReader::new(out).read_line(&mut line)?;
        }
        let Some(url) = line.trim().strip_prefix("listening on ").map(str::to_owned) else {
            let _ = child.kill();
            let _ = child.wait();
            let _ = std::fs::remove_dir_all(&dir);
            anyhow::bail!("`pushlearn serve` did not start (it printed {line:?})");
        };
        Ok(Spawned { child, dir, url })
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        // SIGTERM: a graceful stop; then reap it and remove its data.
        #[cfg(unix)]
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        #[cfg(not(unix))]
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

async fn get_ok(client: &ApiClient, path: &str) -> anyhow::Result<Value> {
    let reply = client
        .get(path)
        .await
        .with_context(|| format!("GET {}", client.url(path)))?;
    anyhow::ensure!(
        reply.is_success(),
        "GET {}: {}",
        client.url(path),
        reply.describe_error()
    );
    Ok(reply.body)
}

async fn post_ok(client: &ApiClient, path: &str, body: &Value) -> anyhow::Result<Value> {
    let bytes = serde_json::to_vec(body)?;
    // Predictions and scene creation change nothing when repeated (a second create is a 409):
    // the retries of 429 and 503 timeouts are harmless. Only trials read the key.
    let reply = client
        .post_idempotent(path, &bytes, "check-predictions", 6)
        .await?;
    anyhow::ensure!(
        reply.is_success(),
        "POST {}: {}",
        client.url(path),
        reply.describe_error()
    );
    Ok(reply.body)
}

fn pose_of(v: &Value) -> anyhow::Result<Pose> {
    serde_json::from_value(v.clone()).context("the service answered a malformed pose")
}

/// Waits until the scene has learnt `n` trials, its queue is empty and every leaf region has
/// current machines.
async fn wait_learnt(
    client: &ApiClient,
    scene: &str,
    n: usize,
    timeout: Duration,
) -> anyhow::Result<(usize, usize)> {
    let started = Instant::now();
    let scene_path = format!("/v1/scenes/{}", path_segment(scene));
    let mut last_print = Instant::now();
    loop {
        let s = get_ok(client, &scene_path).await?;
        let learnt = s["trials_learnt"].as_u64().unwrap_or(0) as usize;
        let pending = s["queue_pending"].as_i64().unwrap_or(0);
        if learnt >= n && pending == 0 {
            let r = get_ok(client, &format!("{scene_path}/regions")).await?;
            let regions = r["regions"].as_array().cloned().unwrap_or_default();
            let leaves: Vec<&Value> = regions.iter().filter(|r| r["leaf"] == true).collect();
            let ready = leaves
                .iter()
                .all(|r| r["stale"] != true && r["machine_version"].as_i64().unwrap_or(0) > 0);
            if ready {
                return Ok((
                    leaves.len(),
                    s["machine_states"].as_u64().unwrap_or(0) as usize,
                ));
            }
        }
        anyhow::ensure!(
            started.elapsed() < timeout,
            "the service had learnt {learnt} of {n} trials ({pending} queued) after {} s",
            timeout.as_secs()
        );
        if last_print.elapsed() > Duration::from_secs(30) {
            eprintln!(
                "  {:.0} s: {learnt} of {n} trials learnt, {pending} queued",
                started.elapsed().as_secs_f64()
            );
            last_print = Instant::now();
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

/// The service's predictions of one validation trial.
struct TrialPredictions {
    /// b̂(t+1) for t = 1..n−1, with and without `next_finger`.
    step: Vec<Pose>,
    step_without: Vec<Pose>,
    long: Vec<Pose>,
    behavior: Behavior,
    step_seconds: f64,
    long_seconds: f64,
}

async fn predict_trial(
    client: &ApiClient,
    scene_path: &str,
    trial: &Trial,
) -> anyhow::Result<TrialPredictions> {
    let steps = &trial.steps;
    let n = steps.len() - 1;
    let mut out = TrialPredictions {
        step: Vec::with_capacity(n),
        step_without: Vec::with_capacity(n),
        long: Vec::new(),
        behavior: Behavior::Sliding,
        step_seconds: 0.0,
        long_seconds: 0.0,
    };
    for t in 1..n {
        for with_next in [true, false] {
            let mut body = json!({
                "motor_command": trial.motor_command,
                "steps": &steps[..=t],
            });
            if with_next {
                body["next_finger"] = json!(steps[t + 1].finger);
            }
            let started = Instant::now();
            let reply = post_ok(client, &format!("{scene_path}/predict/step"), &body).await?;
            let pose = pose_of(&reply["object"])?;
            if with_next {
                out.step_seconds += started.elapsed().as_secs_f64();
                out.step.push(pose);
            } else {
                out.step_without.push(pose);
            }
        }
    }
    let finger: Vec<Pose> = steps.iter().map(|s| s.finger).collect();
    let body = json!({
        "motor_command": trial.motor_command,
        "initial_object": steps[0].object,
        "finger": finger,
    });
    let started = Instant::now();
    let reply = post_ok(client, &format!("{scene_path}/predict/trajectory"), &body).await?;
    out.long_seconds = started.elapsed().as_secs_f64();
    out.long = reply["objects"]
        .as_array()
        .context("predict/trajectory: no objects")?
        .iter()
        .map(pose_of)
        .collect::<anyhow::Result<_>>()?;
    anyhow::ensure!(
        out.long.len() == steps.len(),
        "predict/trajectory answered {} poses for {} finger poses",
        out.long.len(),
        steps.len()
    );
    let reply = post_ok(client, &format!("{scene_path}/predict/concept"), &body).await?;
    out.behavior = serde_json::from_value(reply["behavior"].clone())
        .context("predict/concept: malformed behavior")?;
    Ok(out)
}

/// Runs the check against `client` (a service that already listens).
pub async fn run_check(
    args: &PredictionsArgs,
    client: Arc<ApiClient>,
    scene: &str,
) -> anyhow::Result<PredictionsReport> {
    anyhow::ensure!(args.trials >= 20, "--trials must be at least 20");
    anyhow::ensure!(args.validation >= 1, "--validation must be at least 1");
    let sim = Simulator::new(args.object, args.physics.config());
    let noise = args.noise.then(TrackerNoise::default);
    let (train, _) = super::sim::simulate(&sim, args.trials, args.seed, noise.as_ref());
    let (validation, _) = super::sim::simulate(
        &sim,
        args.validation,
        args.seed.wrapping_add(1),
        noise.as_ref(),
    );
    let scene_path = format!("/v1/scenes/{}", path_segment(scene));

    // Import, in order (the learner is a function of the trials in order).
    let started = Instant::now();
    for (k, t) in train.iter().enumerate() {
        let line = serde_json::to_string(t)?;
        let reply = client
            .post_idempotent(
                &format!("{scene_path}/trials"),
                line.as_bytes(),
                &line_key(&line),
                6,
            )
            .await?;
        anyhow::ensure!(
            reply.is_success(),
            "trial {k} refused: {}",
            reply.describe_error()
        );
    }
    eprintln!(
        "imported {} trials in {:.1} s; waiting for the service to learn them",
        train.len(),
        started.elapsed().as_secs_f64()
    );
    let (regions, machine_states) = wait_learnt(
        &client,
        scene,
        train.len(),
        Duration::from_secs(args.timeout),
    )
    .await?;
    let learn_seconds = started.elapsed().as_secs_f64();
    eprintln!(
        "learnt in {learn_seconds:.1} s: {regions} regions, {machine_states} states; predicting {} trials",
        validation.len()
    );

    // Predictions, `concurrency` trials at a time.
    let limit = Arc::new(Semaphore::new(args.concurrency.max(1)));
    let mut tasks = Vec::with_capacity(validation.len());
    for t in validation.iter().filter(|t| t.steps.len() >= 3) {
        let (client, limit, t, path) =
            (client.clone(), limit.clone(), t.clone(), scene_path.clone());
        tasks.push(tokio::spawn(async move {
            let _permit = limit.acquire_owned().await?;
            predict_trial(&client, &path, &t).await
        }));
    }
    let mut predictions = Vec::with_capacity(tasks.len());
    for task in tasks {
        predictions.push(task.await.context("a prediction task panicked")??);
    }

    // Scores, and the baselines and references on the same steps.
    let scaling = FeatureScaling::fit(&validation);
    let refs = References::fit(&train, &scaling)
        .context("the training trials hold no transition event")?;
    let mut acc: [Acc; 9] = Default::default();
    let [
        step,
        step_without,
        long,
        persist_step,
        persist_long,
        velocity,
        knn,
        nn1,
        nn5,
    ] = &mut acc;
    let mut report = PredictionsReport {
        server: client.base().to_owned(),
        scene: scene.to_owned(),
        physics: args.physics,
        noise: args.noise,
        trials: train.len(),
        validation: validation.len(),
        learn_seconds,
        regions,
        machine_states,
        concurrency: args.concurrency.max(1),
        ..PredictionsReport::default()
    };
    let (mut step_s, mut long_s) = (0.0, 0.0);
    let trials = validation.iter().filter(|t| t.steps.len() >= 3);
    for (t, p) in trials.zip(&predictions) {
        let s = &t.steps;
        let n = s.len() - 1;
        let m = &t.motor_command;
        for k in 1..n {
            let truth = &s[k + 1].object;
            step.add(&p.step[k - 1], truth);
            step_without.add(&p.step_without[k - 1], truth);
            persist_step.add(&s[k].object, truth);
            velocity.add(
                &apply_motion(&s[k].object, &motion(&s[k - 1].object, &s[k].object)),
                truth,
            );
            knn.add(&refs.knn.predict(m, &s[..=k]), truth);
        }
        let finger: Vec<Pose> = s.iter().map(|x| x.finger).collect();
        let r1 = refs.nearest_action.predict(m, &s[0].object, &finger);
        let r5 = refs.nearest_actions5.predict(m, &s[0].object, &finger);
        let (mut trial_long, mut trial_nn5) = (Acc::default(), Acc::default());
        for k in 1..=n {
            let truth = &s[k].object;
            long.add(&p.long[k], truth);
            trial_long.add(&p.long[k], truth);
            persist_long.add(&s[0].object, truth);
            nn1.add(&r1[k], truth);
            nn5.add(&r5[k], truth);
            trial_nn5.add(&r5[k], truth);
        }
        let label = t
            .behavior
            .unwrap_or_else(|| crate::features::behavior(t, &Default::default()));
        report.long_tail.add(
            trial_long.errors().position_mm / 1000.0,
            trial_nn5.errors().position_mm / 1000.0,
            p.behavior == label,
        );
        report.concept_trials += 1;
        report.concept_right += usize::from(p.behavior == label);
        report.nearest_action_concept_right +=
            usize::from(refs.nearest_action.behavior(m, &finger[0]) == label);
        report.nearest_actions5_concept_right +=
            usize::from(refs.nearest_actions5.behavior(m, &finger[0]) == label);
        step_s += p.step_seconds;
        long_s += p.long_seconds;
    }
    report.service_step = step.errors();
    report.service_step_without_next_finger = step_without.errors();
    report.service_long = long.errors();
    report.persistence_step = persist_step.errors();
    report.persistence_long = persist_long.errors();
    report.velocity_step = velocity.errors();
    report.knn_step = knn.errors();
    report.nearest_action_long = nn1.errors();
    report.nearest_actions5_long = nn5.errors();
    report.step_ms = 1000.0 * step_s / report.service_step.steps.max(1) as f64;
    report.trajectory_ms = 1000.0 * long_s / report.concept_trials.max(1) as f64;
    Ok(report)
}

/// The report as a Markdown table (mm / degrees per predicted step).
pub fn format_report(r: &PredictionsReport) -> String {
    let cell = |e: &Errors| format!("{:.4} mm / {:.3}°", e.position_mm, e.orientation_deg);
    let data = if r.noise { "`--noise`" } else { "clean" };
    let mut s = format!(
        "{} trials learnt by {} (scene {}, {} physics, {data}) in {:.0} s: {} regions, {} states; {} other trials predicted\n\n",
        r.trials,
        r.server,
        r.scene,
        r.physics.as_str(),
        r.learn_seconds,
        r.regions,
        r.machine_states,
        r.validation
    );
    s.push_str("| data | predictor | one-step | long-term |\n| --- | --- | --- | --- |\n");
    let rows: [(&str, Option<&Errors>, Option<&Errors>); 7] = [
        (
            "**pushlearn** (predict/step with next_finger, predict/trajectory)",
            Some(&r.service_step),
            Some(&r.service_long),
        ),
        (
            "pushlearn, predict/step without next_finger",
            Some(&r.service_step_without_next_finger),
            None,
        ),
        (
            "persistence",
            Some(&r.persistence_step),
            Some(&r.persistence_long),
        ),
        ("constant velocity", Some(&r.velocity_step), None),
        (
            "k-NN (k = 10) on [m, a(t), b(t), o(t−1)]",
            Some(&r.knn_step),
            None,
        ),
        ("1-NN over actions", None, Some(&r.nearest_action_long)),
        ("5-NN over actions", None, Some(&r.nearest_actions5_long)),
    ];
    for (name, a, b) in rows {
        s.push_str(&format!(
            "| {data} | {name} | {} | {} |\n",
            a.map_or("–".into(), cell),
            b.map_or("–".into(), cell)
        ));
    }
    let share = |right: usize| 100.0 * right as f64 / r.concept_trials.max(1) as f64;
    s.push_str(&format!(
        "\nbehaviour from the action alone (predict/concept): {} of {} trials right ({:.1}%; the majority of the 1 / 5 nearest training actions: {:.1}% / {:.1}%)\n",
        r.concept_right,
        r.concept_trials,
        share(r.concept_right),
        share(r.nearest_action_concept_right),
        share(r.nearest_actions5_concept_right)
    ));
    let t = &r.long_tail;
    s.push_str(&format!(
        "long-term, trial by trial against 5-NN over actions (more than {}× as far off, and by over {} mm): pushlearn on {:.1}% of the trials ({:.1}% of its error; its behaviour wrong on {} of those {}), 5-NN on {:.1}% ({:.1}% of its error)\n",
        Tail::FACTOR,
        1000.0 * Tail::FLOOR,
        100.0 * t.worse_share(),
        100.0 * t.worse_error_share(),
        t.worse_wrong_behavior,
        t.worse,
        100.0 * t.better_share(),
        100.0 * t.better_error_share(),
    ));
    s.push_str(&format!(
        "client-side latency: predict/step {:.2} ms, predict/trajectory {:.2} ms (mean, {} trials at a time)\n",
        r.step_ms, r.trajectory_ms, r.concurrency
    ));
    s
}

pub fn run(args: &PredictionsArgs) -> anyhow::Result<()> {
    let spawned = match &args.server {
        Some(_) => None,
        None => Some(Spawned::start()?),
    };
    let url = match (&args.server, &spawned) {
        (Some(u), _) => u.clone(),
        (None, Some(s)) => s.url.clone(),
        (None, None) => unreachable!(),
    };
    let client = Arc::new(ApiClient::new(&url, args.token.clone())?);
    let report = super::block_on(async {
        let scene = match &args.server {
            None => crate::store::DEFAULT_SCENE.to_owned(),
            Some(_) => {
                let name = format!("check-predictions-{}", crate::store::now_ms());
                post_ok(
                    &client,
                    "/v1/scenes",
                    &json!({"name": name, "object_kind": args.object.as_str()}),
                )
                .await
                .with_context(|| format!("creating scene {name} on {url}"))?;
                name
            }
        };
        run_check(args, client.clone(), &scene).await
    })?;
    drop(spawned);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", format_report(&report));
    }
    Ok(())
}
