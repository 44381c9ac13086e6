//! `pushlearn demo`: the main job in one process — the service on its embedded default (a
//! SQLite file under `./data`) and the simulated robot posting to it, learning until stopped.
//!
//! It prints the dashboard's URL first. If the default port is taken, it falls back to an
//! ephemeral one rather than failing, since a demo should just run. Logs go to stderr at
//! `warn` (so the robot's progress bar stays readable) unless `PUSHLEARN_LOG__LEVEL` says
//! otherwise. Ctrl-C or SIGTERM stops the robot between trials, then the service gracefully.
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use tokio::sync::watch;

use super::client::ServiceArgs;
use super::robot::{RobotArgs, run_robot};
use super::serve::{ShutdownSignals, init_logging};
use crate::config::Config;
use crate::service::{Service, StartError};
use crate::sim::Physics;

#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Directory of the SQLite database; created if missing. Learning resumes from it.
    #[arg(long, default_value = "./data")]
    pub data_dir: PathBuf,
    /// Address of the service and its dashboard.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Trials the robot performs; 0 (the default) runs until stopped. The service keeps
    /// running after the robot is done, until stopped.
    #[arg(long, default_value_t = 0)]
    pub trials: u64,
    /// Probability of a random push (default: the learner's, 0.3).
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// Tracker noise on the object poses.
    #[arg(long)]
    pub noise: bool,
    /// The simulated physics: `varied` per trial or `fixed` (the thesis's scene).
    #[arg(long, default_value = "varied")]
    pub physics: Physics,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let mut config = Config::load(None)?;
    config.server.listen = args.listen;
    config.server.data_dir = args.data_dir.clone();
    if std::env::var_os("PUSHLEARN_LOG__LEVEL").is_none() {
        config.log.level = "warn".to_owned();
    }
    config.validate()?;
    init_logging(&config);
    super::block_on(async move {
        let mut signals = ShutdownSignals::install()?;
        let running = match Service::new(config.clone()).start().await {
            Err(StartError::Bind { addr, reason })
                if reason.kind() == std::io::ErrorKind::AddrInUse =>
            {
                eprintln!("{addr} is taken; using an ephemeral port instead");
                config.server.listen = SocketAddr::new(addr.ip(), 0);
                Service::new(config).start().await
            }
            other => other,
        }
        .context("cannot start the service")?;
        let url = running.url();
        {
            let mut out = std::io::stdout().lock();
            writeln!(out, "listening on {url}")?;
            writeln!(out, "dashboard: {url}/")?;
            writeln!(
                out,
                "data: {} (Ctrl-C to stop; learning resumes from it next time)",
                args.data_dir.display()
            )?;
            out.flush()?;
        }
        let (stop_tx, stop_rx) = watch::channel(false);
        tokio::spawn(async move {
            signals.recv().await;
            let _ = stop_tx.send(true);
        });
        let stopped = |mut rx: watch::Receiver<bool>| async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        let robot = RobotArgs {
            service: ServiceArgs {
                server: url.clone(),
                scene: crate::store::DEFAULT_SCENE.to_owned(),
                token: None,
            },
            trials: args.trials,
            noise: args.noise,
            physics: args.physics,
            epsilon: args.epsilon,
            max_pending: 10,
            seed: args.seed,
            quiet: false,
        };
        let result = run_robot(&robot, stopped(stop_rx.clone())).await;
        match &result {
            Ok(summary) if !*stop_rx.borrow() => {
                println!(
                    "robot done: {} trials posted; the service keeps serving {url}/ until Ctrl-C",
                    summary.trials
                );
                stopped(stop_rx).await;
            }
            Ok(_) => {}
            Err(e) => eprintln!("robot stopped: {e:#}"),
        }
        if !running.shutdown().await {
            eprintln!("shutdown was not clean; unfinished training resumes at next start");
        }
        result.map(|_| ())
    })
}
