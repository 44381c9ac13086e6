//! Implementations of the command-line subcommands: argument types (clap) and the code that
//! runs them on files. Kept in the library so tests can call them directly.
pub mod backup;
pub mod bench_learning;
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
