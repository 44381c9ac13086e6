//! `pushlearn serve`: run the learning service (HTTP API, SQLite store, training worker).
//!
//! Configuration: `config/default.toml` (embedded) ← `--config FILE` ← environment
//! `PUSHLEARN_<SECTION>__<KEY>` ← `--listen` / `--data-dir`. Prints `listening on
//! http://ADDR` on stdout once the socket accepts connections (so `--listen 127.0.0.1:0`
//! can be used by scripts and tests); logs go to stderr. SIGTERM or Ctrl-C stops it
//! gracefully with exit status 0.
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::Args;

use crate::config::{Config, LogFormat};
use crate::learning::params::LearnerParams;
use crate::service::Service;
use crate::training::{LearnerJob, TrainingJob};

#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// A TOML file overriding config/default.toml key by key.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Address to listen on (overrides server.listen), e.g. 127.0.0.1:0 for an ephemeral port.
    #[arg(long, value_name = "ADDR")]
    pub listen: Option<SocketAddr>,
    /// Directory of the SQLite database (overrides server.data_dir); created if missing.
    #[arg(long, value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
}

/// The configuration `serve` would run with.
pub fn resolve_config(args: &ServeArgs) -> anyhow::Result<Config> {
    let mut config = Config::load(args.config.as_deref())?;
    if let Some(listen) = args.listen {
        config.server.listen = listen;
    }
    if let Some(dir) = &args.data_dir {
        config.server.data_dir = dir.clone();
    }
    config.validate()?;
    Ok(config)
}

pub(crate) fn init_logging(config: &Config) {
    let filter = tracing_subscriber::EnvFilter::try_new(&config.log.level)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    // try_init: a second service in the same process (tests) keeps the first subscriber.
    let _ = match config.log.format {
        LogFormat::Human => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// SIGTERM and SIGINT, listened to from before the service starts: a signal that arrives
/// right after `listening on …` was printed must stop the service gracefully, not kill the
/// process with the default action (a race the binary tests once lost).
pub(crate) struct ShutdownSignals {
    #[cfg(unix)]
    term: tokio::signal::unix::Signal,
    #[cfg(unix)]
    int: tokio::signal::unix::Signal,
}

impl ShutdownSignals {
    pub(crate) fn install() -> anyhow::Result<ShutdownSignals> {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            Ok(ShutdownSignals {
                term: signal(SignalKind::terminate()).context("cannot handle SIGTERM")?,
                int: signal(SignalKind::interrupt()).context("cannot handle SIGINT")?,
            })
        }
        #[cfg(not(unix))]
        {
            Ok(ShutdownSignals {})
        }
    }

    pub(crate) async fn recv(&mut self) {
        #[cfg(unix)]
        {
            tokio::select! {
                _ = self.term.recv() => {}
                _ = self.int.recv() => {}
            }
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// Runs the service with the given training job until SIGTERM/Ctrl-C.
pub fn run_with_job(args: &ServeArgs, job: Arc<dyn TrainingJob>) -> anyhow::Result<()> {
    let config = resolve_config(args)?;
    init_logging(&config);
    super::block_on(async move {
        let mut signals = ShutdownSignals::install()?;
        let running = Service::new(config)
            .job(job)
            .start()
            .await
            .context("cannot start the service")?;
        {
            let mut out = std::io::stdout().lock();
            writeln!(out, "listening on {}", running.url())?;
            out.flush()?;
        }
        signals.recv().await;
        tracing::info!("shutdown requested");
        if !running.shutdown().await {
            tracing::warn!("shutdown was not clean; unfinished training resumes at next start");
        }
        Ok(())
    })
}

/// `pushlearn serve`: the service with the learner.
pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    let mut job = LearnerJob::new(LearnerParams::default());
    job.threads = resolve_config(args)?.training.threads;
    run_with_job(args, Arc::new(job))
}
