//! The service: in-process on an ephemeral loopback port with a temporary SQLite file, and the
//! real `pushlearn serve` binary (start-up, signals, crashes, backup, export and import, the
//! dashboard in headless Chromium). One test binary for all of them.
#[path = "../common/mod.rs"]
mod common;

mod binary;
mod crash_rounds;
mod dashboard;
mod data_safety;
mod fuzz_api;
mod http;
mod learning;
mod load_check;
mod predictions_check;
mod rate_limits;
