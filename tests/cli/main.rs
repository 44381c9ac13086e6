//! The command line on files: `sim`, `quantize`, `experiment synthetic`, `extract`, `parse`.
//! One test binary for all of them.
#[path = "../common/mod.rs"]
mod common;
mod quantize;
mod sim;
mod ssm;
