//! Implementations of the command-line subcommands: argument types (clap) and the code that
//! runs them on files. Kept in the library so tests can call them directly.
pub mod backup;
pub mod bench_learning;
pub mod check_predictions;
pub mod client;
pub mod demo;
pub mod experiment_push;
pub mod extract;
pub mod load;
pub mod parse;
pub mod quantize;
pub mod robot;
pub mod serve;
pub mod sim;
pub mod soak;
pub mod transfer;

/// Runs `future` to completion on a multi-threaded tokio runtime: the one place where the
/// commands that talk HTTP or SQLite (serve, demo, robot, backup, export, import, check) leave
/// synchronous code. The numeric commands never start a runtime.
pub fn block_on<T>(
    future: impl std::future::Future<Output = anyhow::Result<T>>,
) -> anyhow::Result<T> {
    use anyhow::Context;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .on_thread_start(|| {
            crate::sched::short_slices_this_thread();
        })
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(future)
}
