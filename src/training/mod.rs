//! Background training: the worker that turns pending training-queue rows into training
//! jobs, and the `TrainingJob` seam where the learner plugs in (DESIGN §1, "training
//! worker").
//!
//! How work flows: the API commits a trial together with a queue row and pokes the
//! `QueueNotifier`. The worker groups pending rows by (scene, region) and runs a group once
//! it is *due*: no new row arrived for `training.debounce_ms`, or its oldest row waited
//! `training.max_delay_ms` (so a steady trickle of trials still trains). The job runs on a
//! thread of its own at a lower priority (`training.nice`), never on the async runtime. Its result — the model rows
//! it changed (a scene's head row and the rows of the regions the batch touched) — is
//! committed in the same transaction that closes the rows, and only then is the in-memory model
//! published through the `Snapshot` holder. A job reads the stored trials it needs, and the
//! stored rows of the regions it trains, through a [`StoreReader`] (the trials table is the
//! only copy of the trials, and a published model keeps no training state in memory).
//!
//! Failures: a job error or panic is recorded in `training_runs`, the rows stay pending with
//! an exponential back-off, and after `training.max_attempts` attempts they are closed as
//! failed (the trials themselves stay stored). On restart every row without `done_ms` is
//! pending again, so interrupted work resumes by construction.
//!
//! One worker task runs the scenes' jobs one after another; inside a job, the per-region work
//! (machine extraction, validation) runs on a pool of threads sized to the cores
//! (`LearnerJob::threads`). Predictions never wait for it: they read the published snapshot.
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{Notify, watch};

use crate::config::TrainingConfig;
use crate::metrics::{Metrics, OutcomeLabels, RegionLabels};
pub use crate::store::StoredModel;
use crate::store::{
    BatchOutcome, ModelArtifact, PendingGroup, QueueItem, QueueReason, RegionKey, RunRecord,
    SceneId, SceneRow, Store, StoreError, StoredTrial, now_ms,
};

pub mod learner_job;
pub mod references;
pub mod snapshot;

pub use learner_job::{LearnerJob, SceneModel};
pub use snapshot::{Models, SceneSnapshot, Snapshot};

/// Wakes the worker when new work was committed.
pub type QueueNotifier = Arc<Notify>;

/// What a job is given: one (scene, region) and the trials of its pending rows.
pub struct JobInput {
    pub scene: SceneRow,
    pub region: RegionKey,
    /// The pending queue rows this job closes.
    pub items: Vec<QueueItem>,
    /// The trials those rows refer to, in id order (retrain rows refer to none). When a row
    /// asks for a `rebuild`, every trial of the scene queued up to this batch instead.
    pub trials: Vec<StoredTrial>,
    /// The version a model produced by this job will get (its rows carry it).
    pub next_version: i64,
    /// The models published when the job started (for warm starts).
    pub current: Arc<Models>,
    /// The scene's stored trials and model rows, for what the job does not hold in memory.
    pub source: Arc<dyn StoreReader>,
}

/// Stored trials and model rows of one scene, read from a blocking thread.
pub trait StoreReader: Send + Sync {
    /// The scene's stored row of `region` at `version`, if it is still stored.
    fn region_row(&self, region: usize, version: i64) -> Result<Option<StoredModel>, JobError>;
    /// The trials with these ids, in id order.
    fn by_ids(&self, ids: &[i64]) -> Result<Vec<StoredTrial>, JobError>;
    /// For a rebuild: up to `limit` trials with id > `after` that the batch's queue covers,
    /// in id order.
    fn queued_page(&self, after: i64, limit: i64) -> Result<Vec<StoredTrial>, JobError>;
    /// The newest `limit` trials of the scene with an id below `before`, in id order.
    fn before(&self, before: i64, limit: i64) -> Result<Vec<StoredTrial>, JobError>;
}

/// A [`StoreReader`] over the store, blocking on the runtime it was made on.
struct StoreSource {
    store: Store,
    runtime: tokio::runtime::Handle,
    scene_id: SceneId,
    max_queue_id: i64,
}

impl StoreReader for StoreSource {
    fn region_row(&self, region: usize, version: i64) -> Result<Option<StoredModel>, JobError> {
        Ok(self.runtime.block_on(self.store.model_row(
            self.scene_id,
            RegionKey::from(region),
            version,
        ))?)
    }

    fn by_ids(&self, ids: &[i64]) -> Result<Vec<StoredTrial>, JobError> {
        Ok(self.runtime.block_on(self.store.trials_by_ids(ids))?)
    }

    fn queued_page(&self, after: i64, limit: i64) -> Result<Vec<StoredTrial>, JobError> {
        Ok(self.runtime.block_on(self.store.trials_queued_page(
            self.scene_id,
            self.max_queue_id,
            after,
            limit,
        ))?)
    }

    fn before(&self, before: i64, limit: i64) -> Result<Vec<StoredTrial>, JobError> {
        Ok(self
            .runtime
            .block_on(self.store.trials_before(self.scene_id, before, limit))?)
    }
}

/// A model the job trained: the rows to persist and the live value to publish.
pub struct TrainedModel {
    /// The rows this run changed (each with its region, this run's version and a format).
    pub rows: Vec<ModelArtifact>,
    /// The rows replace every stored row of the scene (a rebuild from scratch).
    pub replace_all: bool,
    pub live: Arc<SceneModel>,
}

#[derive(Default)]
pub struct JobOutput {
    pub model: Option<TrainedModel>,
    /// A note for the `training_runs` row.
    pub message: Option<String>,
}

pub type JobError = Box<dyn std::error::Error + Send + Sync>;

/// A training job. Runs on a blocking thread; may take seconds.
pub trait TrainingJob: Send + Sync + 'static {
    fn run(&self, input: JobInput) -> Result<JobOutput, JobError>;

    /// Starts turning a scene's newest stored rows back into the live model (at start-up):
    /// [`load_published`] hands the loader the rows page by page, the head row first, so a
    /// scene's rows are never all in memory at once. An error makes the service relearn the
    /// scene from its trials.
    fn loader(&self, _scene: &SceneRow) -> Result<Box<dyn ModelLoader>, JobError> {
        Err("this job cannot load stored models".into())
    }

    /// Called after a model was published, to update the job's own metrics.
    fn observe(&self, _scene: &str, _model: &SceneModel, _metrics: &Metrics) {}

    /// Whether a new scene's `settings` are ones this job can train with: checked when the
    /// scene is created, so bad settings get a 400 instead of failing every training run.
    fn check_settings(&self, _settings: &serde_json::Value) -> Result<(), String> {
        Ok(())
    }
}

/// A scene's model being read back from its stored rows ([`TrainingJob::loader`]).
pub trait ModelLoader: Send {
    /// The next rows, in region order (the head, region −1, comes first).
    fn add(&mut self, rows: &[StoredModel]) -> Result<(), JobError>;
    /// The model the rows make.
    fn finish(self: Box<Self>) -> Result<Arc<SceneModel>, JobError>;
}

/// Model rows read at a time at start-up.
const LOAD_PAGE: i64 = 32;

impl<F> TrainingJob for F
where
    F: Fn(JobInput) -> Result<JobOutput, JobError> + Send + Sync + 'static,
{
    fn run(&self, input: JobInput) -> Result<JobOutput, JobError> {
        self(input)
    }
}

/// Publishes the newest stored model of every scene (at start-up, before the service is
/// ready). A model that does not load (a corrupt row, or a format of an earlier version) is
/// reported, counted, and its scene queued for a rebuild from the stored trials, so it never
/// stops the service.
pub async fn load_published(
    store: &Store,
    job: &dyn TrainingJob,
    models: &Snapshot<Models>,
    metrics: &Metrics,
) -> Result<(), StoreError> {
    for scene in store.list_scenes().await? {
        models.update(|m| m.with_scene_row(scene.clone()));
        let mut loader = job.loader(&scene);
        let mut after = RegionKey(i64::MIN);
        let mut version = None;
        loop {
            let page = store
                .scene_model_rows_page(scene.id, after, LOAD_PAGE)
                .await?;
            let Some(last) = page.last() else { break };
            after = last.region;
            version = version.max(page.iter().map(|r| r.version).max());
            if let Ok(l) = &mut loader
                && let Err(e) = l.add(&page)
            {
                loader = Err(e);
                break;
            }
        }
        let Some(version) = version else { continue };
        match loader.and_then(|l| l.finish()) {
            Ok(live) => {
                job.observe(&scene.name, live.as_ref(), metrics);
                let snapshot = SceneSnapshot {
                    version,
                    model: live,
                };
                models.update(|m| m.with_scene(scene.id, snapshot.clone()));
                metrics
                    .model_version
                    .get_or_create(&RegionLabels {
                        scene: scene.name.clone(),
                        region: RegionKey::ROOT.0.to_string(),
                    })
                    .set(version);
            }
            Err(e) => {
                tracing::error!(scene = %scene.name, version, error = %e,
                    "stored model does not load; relearning the scene from its trials");
                metrics.model_load_failures.inc();
                if !store.rebuild_pending(scene.id).await? {
                    store
                        .enqueue(scene.id, RegionKey::ROOT, QueueReason::Rebuild)
                        .await?;
                }
            }
        }
    }
    Ok(())
}

/// The job used while no learner exists: acknowledges the work and produces no model, so
/// queue rows are closed and model versions stay empty.
pub struct NoLearner;

impl TrainingJob for NoLearner {
    fn run(&self, input: JobInput) -> Result<JobOutput, JobError> {
        Ok(JobOutput {
            model: None,
            message: Some(format!(
                "no learner configured; {} trial(s) acknowledged",
                input.trials.len()
            )),
        })
    }
}

/// The background worker. Construct it, then [`Worker::spawn`] it.
pub struct Worker {
    pub store: Store,
    pub job: Arc<dyn TrainingJob>,
    pub models: Arc<Snapshot<Models>>,
    pub metrics: Arc<Metrics>,
    pub config: TrainingConfig,
    pub notify: QueueNotifier,
    pub shutdown: watch::Receiver<bool>,
}

/// Lowers the calling thread's priority as `config` says; a failure leaves it as it was.
fn lower_priority(config: &TrainingConfig) {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: no memory-safety preconditions; on Linux, pid 0 names the calling thread.
        unsafe {
            if config.idle {
                let param = libc::sched_param { sched_priority: 0 };
                if libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) == 0 {
                    return;
                }
            }
        }
    }
    crate::sched::nice_this_thread(config.nice);
}

/// Runs a training job on a thread of its own at a lower priority, so request handling keeps
/// the cores it needs; the threads the job starts inherit it. With `idle` (Linux) the thread
/// runs under SCHED_IDLE: the kernel preempts it as soon as any other thread wakes, where a
/// niced thread may finish its time slice first (EEVDF slices are ~3 ms; README, "Running for
/// weeks": the prediction p99 fell by about 1 ms). Otherwise it runs at `nice`.
async fn run_off_runtime<T: Send + 'static>(
    config: TrainingConfig,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, String> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let spawned = std::thread::Builder::new()
        .name("pushlearn-training".into())
        .spawn(move || {
            lower_priority(&config);
            let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
        });
    if let Err(e) = spawned {
        return Err(format!("cannot start a training thread: {e}"));
    }
    match rx.await {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(panic)) => Err(panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into())),
        Err(_) => Err("the training thread ended without an answer".into()),
    }
}

/// When a group may run: after its debounce (bounded by the maximal delay), at once when a
/// full batch is waiting (waiting longer gathers nothing: the batch is capped), and not before
/// its retry time.
fn due_ms(g: &PendingGroup, config: &TrainingConfig) -> i64 {
    if g.count >= i64::from(config.max_batch) {
        return g.not_before_ms;
    }
    let debounced = g.newest_ms.saturating_add(config.debounce_ms as i64);
    let capped = g.oldest_ms.saturating_add(config.max_delay_ms as i64);
    debounced.min(capped).max(g.not_before_ms)
}

/// Back-off after `attempts` failures: the debounce (at least 100 ms) doubled per failure,
/// at most five minutes.
fn backoff_ms(attempts: i64, config: &TrainingConfig) -> i64 {
    let base = (config.debounce_ms as i64).max(100);
    let factor = 1i64 << attempts.clamp(0, 20);
    base.saturating_mul(factor).min(300_000)
}

/// Connections of the worker's own pool: one for its queries and one for a job's reads.
const WORKER_CONNECTIONS: u32 = 2;

/// Why the worker did not start.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    #[error("cannot start the training thread: {0}")]
    Thread(std::io::Error),
    #[error("the training thread cannot open its database connections: {0}")]
    Store(StoreError),
    #[error("the training thread ended while starting")]
    Ended,
}

impl Worker {
    /// Starts the worker on a thread of its own at the training's nice value, with a runtime
    /// and a pool of database connections of its own opened from that thread: SQLite runs
    /// each connection's statements on a thread the connection starts, which inherits the
    /// opener's priority, so the reads and writes of training (and the decoding of the trials
    /// it reads) yield the cores to request handling as the learning does. The returned task
    /// ends when the worker stops.
    pub async fn spawn(self) -> Result<tokio::task::JoinHandle<()>, SpawnError> {
        let (started_tx, started_rx) = tokio::sync::oneshot::channel();
        let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
        std::thread::Builder::new()
            .name("pushlearn-trainer".into())
            .spawn(move || {
                // Never SCHED_IDLE here: this thread's connection holds the write lock while
                // a batch commits, and an idle-class holder would stall every trial stored.
                crate::sched::nice_this_thread(self.config.nice);
                let runtime = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(r) => r,
                    Err(e) => {
                        let _ = started_tx.send(Err(SpawnError::Thread(e)));
                        return;
                    }
                };
                runtime.block_on(async move {
                    let store = match self.store.with_own_pool(WORKER_CONNECTIONS).await {
                        Ok(store) => store,
                        Err(e) => {
                            let _ = started_tx.send(Err(SpawnError::Store(e)));
                            return;
                        }
                    };
                    let _ = started_tx.send(Ok(()));
                    Worker {
                        store: store.clone(),
                        ..self
                    }
                    .run()
                    .await;
                    store.pool().close().await;
                });
                let _ = done_tx.send(());
            })
            .map_err(SpawnError::Thread)?;
        started_rx.await.map_err(|_| SpawnError::Ended)??;
        Ok(tokio::spawn(async move {
            let _ = done_rx.await;
        }))
    }

    async fn run(mut self) {
        tracing::info!("training worker started");
        loop {
            if *self.shutdown.borrow() {
                break;
            }
            let wait = match self.step().await {
                Ok(Some(wait)) => wait,
                Ok(None) => continue,
                Err(e) => {
                    tracing::error!(error = %e, "training worker: database error; retrying in 1 s");
                    Duration::from_secs(1)
                }
            };
            tokio::select! {
                _ = self.notify.notified() => {}
                _ = tokio::time::sleep(wait) => {}
                _ = self.shutdown.changed() => {}
            }
        }
        tracing::info!("training worker stopped");
    }

    /// Runs one due group, or says how long to wait for the next one (`Some(wait)`).
    async fn step(&mut self) -> Result<Option<Duration>, StoreError> {
        let groups = self.store.pending_groups().await?;
        self.metrics
            .queue_depth
            .set(groups.iter().map(|g| g.count).sum());
        let now = now_ms();
        let mut next_due: Option<i64> = None;
        for g in &groups {
            let due = due_ms(g, &self.config);
            if due <= now {
                self.run_group(g).await?;
                return Ok(None);
            }
            next_due = Some(next_due.map_or(due, |d| d.min(due)));
        }
        Ok(Some(match next_due {
            Some(due) => Duration::from_millis((due - now).max(1) as u64),
            // Nothing pending: sleep until notified.
            None => Duration::from_secs(3600),
        }))
    }

    async fn run_group(&self, g: &PendingGroup) -> Result<(), StoreError> {
        let mut items = self
            .store
            .pending_items(g.scene_id, g.region, g.max_id)
            .await?;
        if items.is_empty() {
            return Ok(());
        }
        // Bound a batch so that a burst of trials still publishes models as it goes; a
        // rebuild row ends the batch it is in (it relearns everything before it anyway).
        let cap = items
            .iter()
            .position(|i| i.reason == QueueReason::Rebuild)
            .map_or(items.len(), |k| k + 1)
            .min(self.config.max_batch as usize);
        items.truncate(cap);
        let max_id = items.last().map_or(g.max_id, |i| i.id);
        let rebuild = items.iter().any(|i| i.reason == QueueReason::Rebuild);
        let Some(scene) = self.store.scene_by_id(g.scene_id).await? else {
            return Err(StoreError::Corrupt(format!(
                "training queue refers to missing scene {}",
                g.scene_id
            )));
        };
        let trials = if rebuild {
            self.store.trials_queued_up_to(g.scene_id, max_id).await?
        } else {
            let trial_ids: Vec<i64> = items.iter().filter_map(|i| i.trial_id).collect();
            self.store.trials_by_ids(&trial_ids).await?
        };
        let next_version = self
            .store
            .latest_scene_version(g.scene_id)
            .await?
            .unwrap_or(0)
            + 1;
        let scene_name = scene.name.clone();
        let input = JobInput {
            scene,
            region: g.region,
            items: items.clone(),
            trials,
            next_version,
            current: self.models.load(),
            source: Arc::new(StoreSource {
                store: self.store.clone(),
                runtime: tokio::runtime::Handle::current(),
                scene_id: g.scene_id,
                max_queue_id: max_id,
            }),
        };
        let started_ms = now_ms();
        let clock = Instant::now();
        let job = self.job.clone();
        let result = run_off_runtime(self.config, move || job.run(input)).await;
        let seconds = clock.elapsed().as_secs_f64();
        let run = RunRecord {
            scene_id: g.scene_id,
            region: g.region,
            max_id,
            items: items.len() as i64,
            started_ms,
            finished_ms: now_ms(),
        };
        let attempts = items.iter().map(|i| i.attempts).max().unwrap_or(0);
        let failed = |message: String| BatchOutcome::Failed {
            message,
            max_attempts: self.config.max_attempts as i64,
            retry_at_ms: now_ms() + backoff_ms(attempts, &self.config),
        };
        let (outcome, live) = match result {
            Ok(Ok(out)) => {
                let (rows, replace_all, live) = match out.model {
                    Some(m) => (
                        m.rows
                            .into_iter()
                            .map(|r| ModelArtifact {
                                version: next_version,
                                ..r
                            })
                            .collect(),
                        m.replace_all,
                        Some(m.live),
                    ),
                    None => (Vec::new(), false, None),
                };
                (
                    BatchOutcome::Done {
                        models: rows,
                        replace_all,
                        version: live.as_ref().map(|_| next_version),
                        message: out.message,
                    },
                    live,
                )
            }
            Ok(Err(e)) => (failed(e.to_string()), None),
            Err(join) => (failed(format!("training job panicked: {join}")), None),
        };
        self.store.finish_batch(&run, &outcome).await?;
        let label = match &outcome {
            BatchOutcome::Done { models, .. } => {
                let bytes = models.iter().map(|r| r.blob.len() as u64).sum();
                self.metrics.model_bytes_written.inc_by(bytes);
                "ok"
            }
            BatchOutcome::Failed { message, .. } => {
                tracing::warn!(scene = %scene_name, region = g.region.0, attempts = attempts + 1,
                    %message, "training job failed");
                "failed"
            }
        };
        self.metrics
            .training_runs
            .get_or_create(&OutcomeLabels {
                outcome: label.to_owned(),
            })
            .inc();
        self.metrics.training_duration_seconds.observe(seconds);
        self.metrics
            .training_batch_items
            .observe(items.len() as f64);
        // Publish only after the commit: a reader never sees a model that is not durable.
        let mut replaced = None;
        if let Some(live) = live {
            self.job.observe(&scene_name, live.as_ref(), &self.metrics);
            let snapshot = SceneSnapshot {
                version: next_version,
                model: live,
            };
            replaced = Some(
                self.models
                    .update(|m| m.with_scene(g.scene_id, snapshot.clone())),
            );
            self.metrics
                .model_version
                .get_or_create(&RegionLabels {
                    scene: scene_name.clone(),
                    region: g.region.to_string(),
                })
                .set(next_version);
        }
        // Freeing the replaced model (the old versions of the regions the batch changed:
        // thousands of allocations) takes milliseconds on a large model; this thread is the
        // worker's own, so no request waits for it.
        let clock = Instant::now();
        drop(replaced);
        let free_seconds = clock.elapsed().as_secs_f64();
        tracing::info!(scene = %scene_name, region = g.region.0, items = items.len(),
            seconds, free_seconds, outcome = label, "training run finished");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> TrainingConfig {
        TrainingConfig {
            debounce_ms: 500,
            max_delay_ms: 5000,
            max_attempts: 3,
            max_batch: 10,
            nice: 0,
            idle: false,
            threads: 0,
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_training_thread_runs_idle_class_or_at_its_nice_value() {
        let on_thread = |c: TrainingConfig| {
            std::thread::spawn(move || {
                lower_priority(&c);
                // SAFETY: plain queries of the calling thread's scheduling.
                unsafe {
                    *libc::__errno_location() = 0;
                    let nice = libc::getpriority(libc::PRIO_PROCESS, 0);
                    (libc::sched_getscheduler(0), nice)
                }
            })
            .join()
            .unwrap()
        };
        let idle = TrainingConfig {
            idle: true,
            nice: 10,
            ..config()
        };
        assert_eq!(on_thread(idle).0, libc::SCHED_IDLE);
        let niced = TrainingConfig {
            idle: false,
            nice: 7,
            ..config()
        };
        let (policy, nice) = on_thread(niced);
        assert_eq!(policy, libc::SCHED_OTHER);
        assert_eq!(nice, 7);
    }

    fn group(oldest: i64, newest: i64, not_before: i64) -> PendingGroup {
        PendingGroup {
            scene_id: SceneId(1),
            region: RegionKey::ROOT,
            count: 2,
            oldest_ms: oldest,
            newest_ms: newest,
            not_before_ms: not_before,
            max_id: 2,
            attempts: 0,
        }
    }

    #[test]
    fn debounce_waits_for_quiet_but_not_forever() {
        let c = config();
        assert_eq!(due_ms(&group(1000, 1200, 0), &c), 1700);
        // A trickle that never goes quiet is still trained after max_delay.
        assert_eq!(due_ms(&group(1000, 5900, 0), &c), 6000);
        // A failed group waits for its retry time.
        assert_eq!(due_ms(&group(1000, 1200, 9000), &c), 9000);
        // A full batch runs at once (a busy robot keeps the queue full, never quiet), retries
        // excepted.
        let full = |not_before| PendingGroup {
            count: 10,
            ..group(1000, 1200, not_before)
        };
        assert_eq!(due_ms(&full(0), &c), 0);
        assert_eq!(due_ms(&full(9000), &c), 9000);
    }

    #[test]
    fn backoff_doubles_and_is_capped() {
        let c = config();
        assert_eq!(backoff_ms(0, &c), 500);
        assert_eq!(backoff_ms(2, &c), 2000);
        assert_eq!(backoff_ms(40, &c), 300_000);
    }
}
