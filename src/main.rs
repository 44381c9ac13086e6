//! The `pushlearn` command line: one subcommand per job. Each subcommand's arguments and
//! implementation live in `pushlearn::cli::<name>`; this file only wires them together.
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "pushlearn",
    version,
    about = "Learn how pushed objects behave: RobustGNG quantizers, CrySSMEx machines, a rapier3d pushing scene"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one of the thesis's experiments and print its tables.
    Experiment {
        #[command(subcommand)]
        which: Experiment,
    },
    /// Run the learning service: HTTP API, SQLite store, background training.
    Serve(pushlearn::cli::serve::ServeArgs),
}

#[derive(Subcommand)]
enum Experiment {}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Experiment { which } => match which {},
        Command::Serve(args) => pushlearn::cli::serve::run(&args),
    }
}
