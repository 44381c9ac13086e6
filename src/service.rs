//! Starting and stopping the whole service: store, training worker and HTTP server.
//!
//! `Service::new(config).job(job).start().await` opens the database (running migrations),
//! binds the listener, spawns the worker and the server and returns a `RunningService`
//! holding the bound address. `shutdown()` stops accepting connections, lets in-flight
//! requests and a running training job finish (bounded by `server.shutdown_timeout_ms`),
//! then closes the database. Whatever was not finished stays pending in the queue and
//! resumes at the next start.
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::sync::{Notify, watch};
use tokio::task::JoinHandle;

use crate::api::{AppState, router};
use crate::config::Config;
use crate::learning::params::LearnerParams;
use crate::metrics::Metrics;
use crate::store::{Store, StoreError, StoreOptions};
use crate::training::{LearnerJob, Models, Snapshot, TrainingJob, Worker, load_published};

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(
        "refusing to listen on {addr}: no [[auth.tokens]] are configured, so only loopback \
         addresses (127.0.0.1, ::1) are allowed; configure tokens or listen on loopback"
    )]
    Insecure { addr: SocketAddr },
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Training(#[from] crate::training::SpawnError),
    #[error("cannot listen on {addr}: {reason}")]
    Bind {
        addr: SocketAddr,
        reason: std::io::Error,
    },
}

/// A service under construction.
pub struct Service {
    config: Config,
    job: Arc<dyn TrainingJob>,
    models: Arc<Snapshot<Models>>,
    metrics: Option<Metrics>,
}

impl Service {
    /// A service running the learner (default parameters) unless `job` sets another.
    pub fn new(config: Config) -> Service {
        let mut job = LearnerJob::new(LearnerParams::default());
        job.threads = config.training.threads;
        Service {
            config,
            job: Arc::new(job),
            models: Arc::new(Snapshot::default()),
            metrics: None,
        }
    }

    /// The training job the worker runs.
    pub fn job(mut self, job: Arc<dyn TrainingJob>) -> Service {
        self.job = job;
        self
    }

    /// The snapshot holder to publish into (share it with the job if the job needs it).
    pub fn models(mut self, models: Arc<Snapshot<Models>>) -> Service {
        self.models = models;
        self
    }

    /// Metrics with extra collectors registered by the caller (the learner).
    pub fn metrics(mut self, metrics: Metrics) -> Service {
        self.metrics = Some(metrics);
        self
    }

    pub async fn start(self) -> Result<RunningService, StartError> {
        let config = self.config;
        let listen = config.server.listen;
        if config.auth.tokens.is_empty() && !listen.ip().is_loopback() {
            return Err(StartError::Insecure { addr: listen });
        }
        let store = Store::open_with(
            &config.server.data_dir,
            &StoreOptions {
                max_connections: config.server.db_max_connections,
                default_object_kind: config.scenes.default_object_kind.clone(),
                busy_timeout: Duration::from_millis(config.server.db_busy_timeout_ms),
                max_size_bytes: config.server.db_max_size_mib.saturating_mul(1 << 20),
            },
        )
        .await?;
        let listener = match tokio::net::TcpListener::bind(listen).await {
            Ok(l) => l,
            Err(reason) => {
                store.close().await;
                return Err(StartError::Bind {
                    addr: listen,
                    reason,
                });
            }
        };
        let addr = listener.local_addr().map_err(|reason| StartError::Bind {
            addr: listen,
            reason,
        })?;
        let (shutdown_tx, shutdown_rx) = watch::channel(false);
        let state = AppState {
            store: store.clone(),
            config: Arc::new(config),
            metrics: Arc::new(self.metrics.unwrap_or_default()),
            models: self.models,
            queue: Arc::new(Notify::new()),
            ready: Arc::new(AtomicBool::new(false)),
            job: self.job.clone(),
        };
        if let Err(e) =
            load_published(&store, self.job.as_ref(), &state.models, &state.metrics).await
        {
            store.close().await;
            return Err(e.into());
        }
        let worker = Worker {
            store: store.clone(),
            job: self.job,
            models: state.models.clone(),
            metrics: state.metrics.clone(),
            config: state.config.training,
            notify: state.queue.clone(),
            shutdown: shutdown_rx.clone(),
        };
        let worker = match worker.spawn().await {
            Ok(w) => w,
            Err(e) => {
                store.close().await;
                return Err(e.into());
            }
        };
        let app = router(state.clone());
        let mut server_shutdown = shutdown_rx;
        let server = tokio::spawn(async move {
            // The peer address keys the rate limits of clients without a token.
            axum::serve(
                listener,
                app.into_make_service_with_connect_info::<SocketAddr>(),
            )
            .with_graceful_shutdown(async move {
                let _ = server_shutdown.wait_for(|stop| *stop).await;
            })
            .await
        });
        state.ready.store(true, Ordering::Release);
        state.metrics.ready.set(1);
        tracing::info!(%addr, "service started");
        Ok(RunningService {
            addr,
            state,
            shutdown_tx,
            server,
            worker,
        })
    }
}

/// A started service.
pub struct RunningService {
    pub addr: SocketAddr,
    pub state: AppState,
    shutdown_tx: watch::Sender<bool>,
    server: JoinHandle<std::io::Result<()>>,
    worker: JoinHandle<()>,
}

impl RunningService {
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Graceful stop: no new connections, in-flight requests and the running training job
    /// finish (within `server.shutdown_timeout_ms`), the database is closed.
    /// Returns false if something had to be abandoned at the deadline.
    pub async fn shutdown(self) -> bool {
        let RunningService {
            state,
            shutdown_tx,
            server,
            worker,
            ..
        } = self;
        state.ready.store(false, Ordering::Release);
        state.metrics.ready.set(0);
        let _ = shutdown_tx.send(true);
        let deadline = Duration::from_millis(state.config.server.shutdown_timeout_ms);
        let joined = tokio::time::timeout(deadline, async {
            let served = server.await;
            let worked = worker.await;
            (served, worked)
        })
        .await;
        let clean = match joined {
            Ok((Ok(Ok(())), Ok(()))) => true,
            Ok((served, worked)) => {
                tracing::error!(?served, ?worked, "service task failed during shutdown");
                false
            }
            Err(_) => {
                tracing::warn!("shutdown deadline reached; pending work resumes at next start");
                false
            }
        };
        state.store.close().await;
        tracing::info!(clean, "service stopped");
        clean
    }
}
