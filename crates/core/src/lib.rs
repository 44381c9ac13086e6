//! pushlearn's numeric core: learning how objects behave when pushed.
//!
//! Quantizers (RobustGNG), machines (CrySSMEx), features, the learner, geometry and the
//! simulated pushing scene: plain synchronous Rust, usable from tests, the command line and the
//! service alike. This crate does not depend on tokio, axum or sqlx; the `pushlearn` crate wraps
//! it in a service. See `DESIGN.md` in the shared folder and the thesis for the science.

pub mod experiments;
pub mod features;
pub mod geometry;
pub mod io;
pub mod learning;
pub mod parallel;
pub mod quantize;
pub mod sim;
pub mod ssm;
pub mod trial;
