//! The `pushlearn` command line: one subcommand per job. Each subcommand's arguments and
//! implementation live in `pushlearn::cli::<name>`; this file only wires them together.
use clap::{Parser, Subcommand};

/// jemalloc, not glibc's malloc: the service frees a batch's transients (trials read back, a
/// region's events gathered for a fit, rows encoded) and the model versions it replaces while
/// it answers requests. glibc returns freed memory only when `malloc_trim` walks its arenas,
/// holding each arena's lock for 9-17 ms at 21,000 trials, and a request thread that allocated
/// in a locked arena waited: the one-step p99 per 30 s rose to 5.2-8.5 ms in a third of the
/// intervals. jemalloc's tcaches serve a request without arena locks, and its background thread
/// returns freed pages at once. README, "Running for weeks".
#[cfg(not(target_env = "msvc"))]
#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

/// jemalloc's options (its `malloc_conf`; `_RJEM_MALLOC_CONF` in the environment adds to them):
/// two arenas as glibc had, freed pages returned at once (no decay) by a background thread.
/// Two arenas and no decay held the resident size of a continuation on 21,000 trials at
/// 246-267 MiB, where jemalloc's defaults held 300-317 MiB.
#[cfg(not(target_env = "msvc"))]
#[unsafe(export_name = "_rjem_malloc_conf")]
static MALLOC_CONF: MallocConf =
    MallocConf(c"background_thread:true,narenas:2,dirty_decay_ms:0,muzzy_decay_ms:0".as_ptr());

/// A C string pointer jemalloc reads once, before `main`.
#[repr(transparent)]
struct MallocConf(*const std::ffi::c_char);

// SAFETY: it points to a string literal, never written.
unsafe impl Sync for MallocConf {}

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
    /// Extract a substochastic sequential machine (CrySSMEx) from a sequences file.
    Extract(pushlearn::cli::extract::ExtractArgs),
    /// Predict each step's output distribution of a sequences file with a machine.
    Parse(pushlearn::cli::parse::ParseArgs),
    /// Train a RobustGNG quantizer on a CSV file of points; print a JSON summary.
    Quantize(pushlearn::cli::quantize::QuantizeArgs),
    /// Run one of the thesis's experiments and print its tables.
    Experiment {
        #[command(subcommand)]
        which: Experiment,
    },
    /// Speed figures of the pipeline (run it from a release build).
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
    /// Simulate random pushes in the rapier3d scene and write them as JSON lines.
    Sim(pushlearn::cli::sim::SimArgs),
    /// Run the learning service: HTTP API, SQLite store, background training.
    Serve(pushlearn::cli::serve::ServeArgs),
    /// The simulated robot as a client of a running service: next push, simulate, post.
    Robot(pushlearn::cli::robot::RobotArgs),
    /// The service on ./data plus the simulated robot in one process, learning until stopped.
    Demo(pushlearn::cli::demo::DemoArgs),
    /// Write a consistent online backup of the service's database (safe while it runs).
    Backup(pushlearn::cli::backup::BackupArgs),
    /// Write a scene's trials as JSON lines, read from a running service.
    Export(pushlearn::cli::transfer::ExportArgs),
    /// Post JSON-lines trials to a running service; re-importing stores nothing twice.
    Import(pushlearn::cli::transfer::ImportArgs),
    /// Checks of a running service.
    Check {
        #[command(subcommand)]
        which: Check,
    },
}

#[derive(Subcommand)]
enum Check {
    /// Writers posting trials and readers asking for predictions for a fixed time; prints
    /// requests/s and latency percentiles per route.
    Load(pushlearn::cli::load::LoadArgs),
    /// The robot against the service for N trials; prints over time trials learnt/s, bytes
    /// written per learnt trial, store size, RSS and one-step prediction p99.
    Soak(pushlearn::cli::soak::SoakArgs),
    /// Import N simulated trials into a fresh scene, wait until learnt, predict M others
    /// through predict/step, predict/trajectory and predict/concept; prints the errors beside
    /// persistence and the k-NN references on the same trials.
    Predictions(pushlearn::cli::check_predictions::PredictionsArgs),
}

#[derive(Subcommand)]
enum Bench {
    /// Learning N simulated trials from scratch, then one-step and long-term prediction latency.
    Learning(pushlearn::cli::bench_learning::Args),
}

#[derive(Subcommand)]
enum Experiment {
    /// The noisy automaton of §6.1: Tables 5 and 6 reconstructed from the parser.
    Automaton(pushlearn::experiments::automaton::AutomatonArgs),
    /// The thesis's synthetic quantization tables (Tables 2 and 3, Figs. 22-25).
    Synthetic(pushlearn::cli::quantize::SyntheticArgs),
    /// The thesis's pushing experiment: online against active learning (Fig. 38, Tables 7, 9, 11, 12).
    Push(pushlearn::cli::experiment_push::Args),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Extract(args) => pushlearn::cli::extract::run_extract(&args),
        Command::Parse(args) => pushlearn::cli::parse::run_parse(&args),
        Command::Quantize(args) => pushlearn::cli::quantize::run_quantize(&args),
        Command::Experiment { which } => match which {
            Experiment::Automaton(args) => Ok(pushlearn::experiments::automaton::run(&args)?),
            Experiment::Synthetic(args) => pushlearn::cli::quantize::run_synthetic(&args),
            Experiment::Push(args) => pushlearn::cli::experiment_push::run(&args),
        },
        Command::Bench { which } => match which {
            Bench::Learning(args) => pushlearn::cli::bench_learning::run(&args),
        },
        Command::Sim(args) => pushlearn::cli::sim::run(args),
        Command::Serve(args) => pushlearn::cli::serve::run(&args),
        Command::Robot(args) => pushlearn::cli::robot::run(&args),
        Command::Demo(args) => pushlearn::cli::demo::run(&args),
        Command::Backup(args) => pushlearn::cli::backup::run(&args),
        Command::Export(args) => pushlearn::cli::transfer::run_export(&args),
        Command::Import(args) => pushlearn::cli::transfer::run_import(&args),
        Command::Check { which } => match which {
            Check::Load(args) => pushlearn::cli::load::run(&args),
            Check::Soak(args) => pushlearn::cli::soak::run(&args),
            Check::Predictions(args) => pushlearn::cli::check_predictions::run(&args),
        },
    }
}
