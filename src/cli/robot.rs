//! `pushlearn robot`: the rapier3d simulator acting as the robot controller of a running
//! service (thesis Algorithm 3 from the robot's side): ask for the next push, perform it in
//! simulation, post the trial, repeat.
//!
//! What a real controller should copy from it:
//! - Every trial is posted with an `Idempotency-Key` (`<run id>-<trial number>`), so a post
//!   whose reply was lost is simply retried: the service stores it once.
//! - Transient failures (no answer, 429, 503 `timeout`/`not_ready`) are retried with
//!   exponential back-off, bounded (`client::ApiClient::post_idempotent`); a refusal is a bug
//!   in the trial and stops the robot with the service's message.
//! - Back-pressure: while more than `--max-pending` trials wait for training, the robot waits,
//!   so that active learning chooses each push with a model that has seen the previous ones.
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use serde_json::{Value, json};

use super::client::{Reply, ServiceArgs};
use crate::sim::{ObjectKind, Physics, Simulator, TrackerNoise};
use crate::trial::{Action, Pose};

#[derive(Args, Debug, Clone)]
pub struct RobotArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    /// Trials to perform; 0 runs until stopped.
    #[arg(long, default_value_t = 100)]
    pub trials: u64,
    /// Add tracker noise (jitter and rare outliers) to the object poses.
    #[arg(long)]
    pub noise: bool,
    /// The simulated physics: `varied` per trial (friction, mass, payload, finger speed, start
    /// pose) or `fixed` (the thesis's scene).
    #[arg(long, default_value = "varied")]
    pub physics: Physics,
    /// Probability of a random push (default: the service's, 0.3); 1 is online learning.
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// Wait while more than this many trials are queued for training.
    #[arg(long, default_value_t = 10)]
    pub max_pending: i64,
    /// Seed of the simulation's and noise's random streams.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// No progress bar (logs one line per 25 trials instead).
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Deserialize)]
struct NextAction {
    action: Action,
    #[allow(dead_code)]
    motor_command: Pose,
    region: i64,
    model_version: i64,
}

/// Attempts of one request before the robot gives up.
const ATTEMPTS: u32 = 8;

/// The JSON of a 2xx reply, or the service's refusal as an error.
fn success(what: &str, reply: Reply) -> anyhow::Result<Value> {
    if !reply.is_success() {
        bail!("{what} refused: {}", reply.describe_error());
    }
    Ok(reply.body)
}

/// What a robot run did.
#[derive(Debug, Clone, Copy, Default)]
pub struct RobotSummary {
    pub trials: u64,
    pub last_model_version: i64,
}

/// Runs the robot loop; `stop` ends it early (between trials) when it resolves.
pub async fn run_robot(
    args: &RobotArgs,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<RobotSummary> {
    let client = args.service.client()?;
    let scene_path = args.service.scene_path();
    let scene = success("GET scene", client.get(&scene_path).await?)?;
    let kind: ObjectKind = scene["object_kind"]
        .as_str()
        .unwrap_or_default()
        .parse()
        .map_err(|e: String| anyhow::anyhow!("scene {:?}: {e}", args.service.scene))?;
    let sim = Simulator::new(kind, args.physics.config());
    let noise = args.noise.then(TrackerNoise::default);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    // Keys unique to this run, so that two runs never collide but retries within one do.
    let run_id = format!("robot-{}-{}", args.seed, crate::store::now_ms());
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else if args.trials == 0 {
        ProgressBar::new_spinner()
    } else {
        ProgressBar::new(args.trials)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} trials ({per_sec}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut body = json!({});
    if let Some(e) = args.epsilon {
        body["epsilon"] = json!(e);
    }
    let body = serde_json::to_vec(&body)?;
    let mut summary = RobotSummary::default();
    tokio::pin!(stop);
    let mut i: u64 = 0;
    while args.trials == 0 || i < args.trials {
        // Back-pressure first, so the choice below sees the freshest model.
        loop {
            let scene = success("GET scene", client.get(&scene_path).await?)?;
            if scene["queue_pending"].as_i64().unwrap_or(0) <= args.max_pending {
                break;
            }
            tokio::select! {
                _ = &mut stop => return Ok(finish(&bar, summary)),
                _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            }
        }
        // actions/next stores nothing, so its retries need no key of their own; the one sent
        // is the trial's, which the route ignores.
        let key = format!("{run_id}-{i}");
        let reply = client
            .post_idempotent(&format!("{scene_path}/actions/next"), &body, &key, ATTEMPTS)
            .await?;
        let next: NextAction = serde_json::from_value(success("actions/next", reply)?)
            .context("actions/next: unexpected reply")?;
        let seed = rand::Rng::random::<u64>(&mut rng);
        let sim_ref = sim.clone();
        let action = next.action;
        let mut trial = tokio::task::spawn_blocking(move || sim_ref.try_run(&action, seed))
            .await
            .context("the simulation panicked")?
            .map_err(|e| anyhow::anyhow!("the service chose an action the scene refuses: {e}"))?;
        if let Some(n) = &noise {
            n.apply(&mut trial, &mut rng);
        }
        let reply = client
            .post_idempotent(
                &format!("{scene_path}/trials"),
                &serde_json::to_vec(&trial)?,
                &key,
                ATTEMPTS,
            )
            .await?;
        let created = success("POST trial", reply)?;
        i += 1;
        summary.trials = i;
        summary.last_model_version = next.model_version;
        bar.inc(1);
        bar.set_message(format!(
            "region {} (chosen {}), model v{}",
            created["region"], next.region, next.model_version
        ));
        if args.quiet && i.is_multiple_of(25) {
            tracing::info!(
                trials = i,
                model_version = next.model_version,
                "robot progress"
            );
        }
        if futures_ready(&mut stop).await {
            break;
        }
    }
    Ok(finish(&bar, summary))
}

/// True if `stop` has resolved (polled once, without waiting).
async fn futures_ready(
    stop: &mut std::pin::Pin<&mut impl std::future::Future<Output = ()>>,
) -> bool {
    tokio::select! {
        biased;
        _ = stop.as_mut() => true,
        _ = std::future::ready(()) => false,
    }
}

fn finish(bar: &ProgressBar, summary: RobotSummary) -> RobotSummary {
    bar.finish_with_message(format!("{} trials posted", summary.trials));
    summary
}

/// `pushlearn robot`.
pub fn run(args: &RobotArgs) -> anyhow::Result<()> {
    let summary = super::block_on(run_robot(args, async {
        let _ = tokio::signal::ctrl_c().await;
    }))?;
    println!(
        "{} trials posted to {} (scene {}); the last choice used model v{}",
        summary.trials, args.service.server, args.service.scene, summary.last_model_version
    );
    Ok(())
}
