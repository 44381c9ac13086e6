//! The extracted [`Machine`]: the SSM table ⟨Q, X, Y, P⟩ ([`super::table`]) with the CVQ that
//! quantizes state vectors into its states and the state model vectors Λ_s⁻¹ (§6.2.3.1).
use serde::{Deserialize, Serialize};

use super::cvq::Cvq;
use super::table::Ssm;

/// An extracted machine: the SSM, the CVQ that quantizes state vectors into its states, and the
/// state model vectors Λ_s⁻¹ (the mean of the training vectors that fell in each state, §6.2.3.1).
/// This is what is saved (serde JSON reloads into an identical value), parsed with and predicted
/// from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    pub(crate) ssm: Ssm,
    pub(crate) cvq: Cvq,
    pub(crate) state_dim: usize,
    /// Row-major, `n_states * state_dim`.
    pub(crate) state_vectors: Vec<f64>,
    /// Training vectors per state.
    pub(crate) state_counts: Vec<u64>,
}

impl Machine {
    /// Assembles a machine; `state_vectors` must hold `ssm.n_states() * state_dim` numbers and
    /// the CVQ must have as many leaves as the SSM has states.
    pub fn new(
        ssm: Ssm,
        cvq: Cvq,
        state_vectors: Vec<f64>,
        state_counts: Vec<u64>,
    ) -> Result<Machine, super::Error> {
        let state_dim = cvq.dim();
        if cvq.n_states() != ssm.n_states()
            || state_vectors.len() != ssm.n_states() * state_dim
            || state_counts.len() != ssm.n_states()
        {
            return Err(super::Error::BadParam {
                name: "machine",
                message: format!(
                    "inconsistent parts: {} SSM states, {} CVQ leaves, {} state numbers for dim {}",
                    ssm.n_states(),
                    cvq.n_states(),
                    state_vectors.len(),
                    state_dim
                ),
            });
        }
        Ok(Machine {
            ssm,
            cvq,
            state_dim,
            state_vectors,
            state_counts,
        })
    }

    pub fn ssm(&self) -> &Ssm {
        &self.ssm
    }
    /// Checks a machine read from a file (see [`Ssm::check`] and [`Cvq::check`]).
    pub fn check(&self) -> Result<(), String> {
        self.ssm.check()?;
        self.cvq.check()?;
        if self.cvq.n_states() != self.ssm.n_states()
            || self.cvq.dim() != self.state_dim
            || self.state_vectors.len() != self.ssm.n_states() * self.state_dim
            || self.state_counts.len() != self.ssm.n_states()
        {
            return Err("the state quantizer, state vectors and table disagree".into());
        }
        Ok(())
    }
    pub fn cvq(&self) -> &Cvq {
        &self.cvq
    }
    pub fn n_states(&self) -> usize {
        self.ssm.n_states()
    }
    pub fn n_inputs(&self) -> usize {
        self.ssm.n_inputs()
    }
    pub fn n_outputs(&self) -> usize {
        self.ssm.n_outputs()
    }
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }
    pub fn is_moore(&self) -> bool {
        self.ssm.is_moore()
    }
    pub fn is_deterministic(&self) -> bool {
        self.ssm.is_deterministic()
    }
    /// Total conditional entropy (see [`Ssm::entropy`]).
    pub fn entropy(&self) -> f64 {
        self.ssm.entropy()
    }
    /// Λ_s⁻¹(q): the mean training vector of state q.
    pub fn state_vector(&self, q: usize) -> &[f64] {
        &self.state_vectors[q * self.state_dim..(q + 1) * self.state_dim]
    }
    /// Training vectors that fell in state q.
    pub fn state_count(&self, q: usize) -> u64 {
        self.state_counts[q]
    }
}
