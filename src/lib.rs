//! pushlearn: learning how objects behave when pushed, as a long-running service.
//!
//! This crate is the service and its command line: the HTTP API, the SQLite store, the background
//! training worker and the clients. The numeric core (quantizers, machines, learning, geometry,
//! simulation) is the `pushlearn-core` crate, re-exported here under its module names so that
//! `pushlearn::learning` and `crate::learning` name the same thing everywhere.
//! See `DESIGN.md` in the shared folder and the thesis for the science.

pub use pushlearn_core::{
    experiments, features, geometry, io, learning, parallel, quantize, sim, ssm, trial,
};

pub mod api;
pub mod cli;
pub mod config;
pub mod metrics;
pub mod sched;
pub mod service;
pub mod store;
pub mod training;
