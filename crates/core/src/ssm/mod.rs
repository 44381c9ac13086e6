//! Substochastic sequential machines (SSMs) and their extraction with the improved CrySSMEx
//! (thesis ch. 5, Defs. 17–24, Eqs. 23–36, Algorithms 4 and 5; Jacobsson 2006 for what the
//! thesis defers to: UNDI equivalence, the complete split, `merge_cvq`).
//!
//! Everything here works on *symbols*: input and output alphabets are `0..n` (`usize`), state
//! vectors are flat `f64` rows. Quantizing vector inputs and outputs into symbols (RobustGNG) is
//! the caller's job, so the machine core needs no quantizer.
//!
//! - [`table`]: the SSM table ⟨Q, X, Y, P⟩ counted from events (Eqs. 23–25) and its entropies
//!   (Eqs. 26–29).
//! - [`machine`]: the [`Machine`] (SSM + CVQ + state model vectors Λ_s⁻¹).
//! - [`cvq`]: the crystalline vector quantizer (Defs. 19–23, Eqs. 30–32).
//! - [`undi`]: UNDI-equivalence sets by partition refinement.
//! - [`extract`](mod@extract): `collect_split_data` (Alg. 4), `split_cvq` (Def. 23), the improvement
//!   measure and the main loop (Alg. 5); its parameters are checked once
//!   ([`ExtractParams::validate`]).
//! - [`parse`]: state-distribution propagation (Eqs. 33–36), filtering and re-anchoring.
//! - [`export`]: Graphviz DOT (JSON is plain serde on [`Machine`]).
//!
//! ## Data and events (DESIGN §2)
//! A [`Sequence`] of `n` steps holds `n + 1` state vectors s(0..=n), `n` input symbols x(0..n)
//! and `n` output symbols y(0..n); step t is the event ⟨s(t), x(t), y(t−1), y(t), s(t+1)⟩.
//! The CVQ label of the state vector s(t) is the pair ⟨y(t−1), y(t)⟩ of the outputs around it
//! (Eqs. 30–32, our reading of DESIGN §4), with [`NO_OUTPUT`] standing for the missing y(−1)
//! of the first vector and y(n) of the last one.
//!
//! ## Use (what the learner does)
//! ```
//! use pushlearn_core::ssm::{extract, ExtractParams, Sequence};
//! // Parity: input bits, output the parity after the input, state vector = parity before it.
//! let bits = [1, 0, 1, 1, 0, 0, 1, 0, 1, 1, 1, 0];
//! let (mut states, mut outputs, mut parity) = (vec![0.0], vec![], 0);
//! for &b in &bits {
//!     parity ^= b;
//!     outputs.push(parity);
//!     states.push(parity as f64);
//! }
//! let seq = Sequence { states, inputs: bits.to_vec(), outputs };
//! let ex = extract(&[seq], 1, 2, 2, &ExtractParams::default()).unwrap();
//! let m = &ex.machine;
//! assert_eq!(m.n_states(), 2);
//! // One-step prediction: place s(0), feed x(0); long-term: keep stepping, computing the next
//! // input from `m.expected_state(&d)` (Λ_s⁻¹) where the input depends on the state (Eq. 38).
//! let d = m.start(&[0.0]);
//! let p = m.step(&d, 1);
//! assert_eq!(p.outputs, vec![(1, 1.0)]);
//! let d = if p.vanished { m.reanchor(&[1.0]) } else { p.next };
//! assert_eq!(m.expected_state(&d), vec![1.0]);
//! ```
pub mod cvq;
pub mod export;
pub mod extract;
pub mod machine;
pub mod parse;
pub mod quantizer;
pub mod table;
pub mod undi;

pub use cvq::{Cvq, Label};
pub use extract::{
    ExtractParamError, ExtractParams, Extraction, IterationStats, Scoring, StructureCost, extract,
};
pub use machine::Machine;
pub use parse::{ParsedStep, StateDist, StepPrediction, parse_sequence};
pub use quantizer::{NearestPrototype, SymbolQuantizer};
pub use table::Ssm;
pub use undi::UndiTest;

/// The output symbol standing for "no output" in a label (before the first or after the last step).
pub const NO_OUTPUT: u32 = u32::MAX;

/// Errors of the machine layer: bad sequences or parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    #[error("sequence {seq}: {message}")]
    BadSequence { seq: usize, message: String },
    #[error("invalid parameter `{name}`: {message}")]
    BadParam { name: &'static str, message: String },
    #[error("no transition events: every sequence is empty")]
    NoEvents,
    #[error("invalid extraction parameter: {0}")]
    Params(#[from] ExtractParamError),
}

/// One training sequence of symbols and state vectors (see the module doc for the event layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// s(0..=n), row-major, `(n + 1) * state_dim` numbers.
    pub states: Vec<f64>,
    /// x(0..n).
    pub inputs: Vec<usize>,
    /// y(0..n).
    pub outputs: Vec<usize>,
}

impl Sequence {
    /// Number of steps (events) n.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// Checks the shape of the sequence against the alphabets; `seq` is its index for messages.
    pub fn validate(
        &self,
        seq: usize,
        state_dim: usize,
        n_inputs: usize,
        n_outputs: usize,
    ) -> Result<(), Error> {
        let bad = |message: String| Error::BadSequence { seq, message };
        let n = self.inputs.len();
        if self.outputs.len() != n {
            return Err(bad(format!(
                "{} inputs but {} outputs",
                n,
                self.outputs.len()
            )));
        }
        if self.states.len() != (n + 1) * state_dim {
            return Err(bad(format!(
                "{} state numbers, expected (steps + 1) * state_dim = {}",
                self.states.len(),
                (n + 1) * state_dim
            )));
        }
        if let Some(i) = self.states.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("state number {i} is not finite")));
        }
        if let Some(t) = self.inputs.iter().position(|&x| x >= n_inputs) {
            return Err(bad(format!(
                "input symbol {} at step {t} is outside 0..{n_inputs}",
                self.inputs[t]
            )));
        }
        if let Some(t) = self.outputs.iter().position(|&y| y >= n_outputs) {
            return Err(bad(format!(
                "output symbol {} at step {t} is outside 0..{n_outputs}",
                self.outputs[t]
            )));
        }
        Ok(())
    }
}

/// Shannon entropy in bits of a distribution given by counts (Eq. 28).
pub(crate) fn entropy_of_counts(counts: impl Iterator<Item = u64> + Clone) -> f64 {
    let total: u64 = counts.clone().sum();
    if total == 0 {
        return 0.0;
    }
    let t = total as f64;
    let mut h = 0.0;
    for c in counts {
        if c > 0 && c < total {
            let p = c as f64 / t;
            h -= p * p.log2();
        }
    }
    h
}

/// Shannon entropy in bits of a probability vector (Eq. 28).
pub fn entropy(probs: impl Iterator<Item = f64>) -> f64 {
    let mut h = 0.0;
    for p in probs {
        if p > 0.0 && p < 1.0 {
            h -= p * p.log2();
        }
    }
    h
}
