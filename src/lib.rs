//! pushlearn: learning how objects behave when pushed.
//!
//! The numeric core (quantizers, machines, learning, geometry, simulation) is plain
//! synchronous Rust, usable from tests, the command line and the service alike.
//! See `DESIGN.md` in the shared folder and the thesis for the science.

pub mod api;
pub mod cli;
pub mod config;
pub mod experiments;
pub mod features;
pub mod geometry;
pub mod io;
pub mod learning;
pub mod metrics;
pub mod quantize;
pub mod sim;
pub mod ssm;
pub mod store;
pub mod training;
pub mod trial;
