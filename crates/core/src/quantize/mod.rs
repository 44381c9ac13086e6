//! RobustGNG vector quantization (thesis §4.1, Eqs. 9–21, Algorithm 2; DESIGN §3).
//!
//! A quantizer maps a vector to the index of its nearest prototype. [`RobustGng`] learns the
//! prototypes *and their number*: it grows a Growing Neural Gas with outlier-resistant,
//! self-moderating learning rates and keeps the graph of minimal description length.
//!
//! Module map:
//! - [`points`]: the validated flat point set every routine takes.
//! - [`params`]: the parameters with the thesis's presets and their validation.
//! - [`formulas`]: the per-sample formulas (Eqs. 9–15, 17) as small pure functions.
//! - [`mdl`]: description lengths (Eqs. 19–22) and the dislocated-node test (Eq. 21).
//! - `columns`: column-major copies and the exact SIMD distance kernels (winner search,
//!   Eq. 15, Eq. 21's re-assignment).
//! - `graph`: the graph and each node's training state, with the operations on them.
//! - `index`: the exact nearest-prototype index of the evaluation passes.
//! - [`gng`]: the training loop (Algorithm 2), warm start, queries.

mod columns;
pub mod formulas;
pub mod gng;
mod graph;
mod index;
pub mod mdl;
pub mod params;
pub mod points;

pub use gng::{FitReport, RobustGng, StopReason};
pub use params::{ParamError, Params};
pub use points::Points;

/// Errors of the quantization layer: bad point sets, bad parameters, mismatched dimensions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    #[error("a point set needs dimension at least 1")]
    ZeroDimension,
    #[error("{len} values cannot be split into rows of dimension {dim}")]
    Ragged { len: usize, dim: usize },
    #[error("row {row} has {got} values, expected {expected}")]
    RowLength {
        row: usize,
        got: usize,
        expected: usize,
    },
    #[error("row {row}, column {column}: value {value} is not finite")]
    NonFinite {
        row: usize,
        column: usize,
        value: f64,
    },
    #[error("the point set is empty")]
    Empty,
    #[error("points have dimension {got}, the quantizer has dimension {expected}")]
    DimensionMismatch { got: usize, expected: usize },
    #[error("theta and tau cannot change on a trained quantizer (they size its error histories)")]
    HistoryWindow,
    #[error("invalid parameters: {0}")]
    Params(#[from] ParamError),
    #[error(
        "the quantizer's training state was dropped (it only quantizes); restore it before \
         training"
    )]
    NoTrainingState,
    #[error("the stored quantizer is not this one (its prototypes, edges or calls differ)")]
    NotTheSame,
}
