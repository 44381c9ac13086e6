//! CrySSMEx extraction: `collect_split_data` (Algorithm 4), `split_cvq` (Def. 23), the UNDI
//! merge and the main loop with its stopping rule (Algorithm 5, Def. 24, DESIGN §4).
//!
//! Readings of what the thesis leaves open (the garbled lines 12 and 16 of Alg. 4 included):
//! - Split data of state q (Alg. 4): the input x_max with the highest output entropy
//!   H(Y|q, x) if any is > 0, else the input with the highest next-state entropy H(Q|q, x).
//!   Moore machines split on output using every event leaving q (their output does not depend
//!   on the input).
//! - Output splits, geometry first: the vectors are classed by output y(t) with wildcard model
//!   vectors (Jacobsson's CVQ); when the routing removes less than
//!   [`ExtractParams::geometric_separation`] of the class entropy — the symmetry problem of
//!   Fig. 26, vectors at the same place with different futures — the thesis's label split is
//!   used instead: classes by label ⟨y(t−1), y(t)⟩, model vectors carrying it (Eqs. 30–32).
//!   Next-state splits: classes by next state, wildcard model vectors.
//! - The vectors of q that are not split data (other inputs, ends of sequences) get one more,
//!   wildcard, model vector: their mean. Without it they would fall to whichever labelled model
//!   vector is nearest and pollute its state (e.g. the b and c vectors of the noisy automaton
//!   joining an a-state).
//! - A split that leaves fewer than two non-empty children (e.g. classes with identical means)
//!   is not applied; the next most entropic input is tried instead, up to
//!   [`ExtractParams::split_attempts`] inputs per state. Empty children are dropped.
//! - Classes of split data smaller than [`ExtractParams::min_class_points`] or
//!   [`ExtractParams::min_class_fraction`] of the split data get no model vector of their own;
//!   their vectors join the rest (robustness to misquantized symbols, §6.1 with σ ≥ 0.2).
//! - Complete split (Jacobsson 2006): after a split, each child whose split data still hold
//!   mixed classes is split again with its own data, to [`ExtractParams::max_split_depth`].
//!   Basic split (the thesis's default): no recursion.
//! - Merging (Alg. 5 lines 9–12): the UNDI sets of the split machine (see `undi`) are merged
//!   (`merge_cvq`) every iteration; [`ExtractParams::undi`] chooses the support rule (default)
//!   or ALERGIA's Hoeffding test.
//! - Improvement (Alg. 5 line 13; DESIGN §4 leaves it to us): a lower description length of
//!   the training outputs (see `score`): the filtering parser's log-loss plus ½·log2 N bits
//!   per free transition probability, or the same with fewer states. DESIGN's first
//!   suggestion, the total conditional entropy Σ p(q,x)·[H(Y|q,x) + H(Q|q,x)], is reported per iteration but does not work as the
//!   measure: splitting the *targets* of transitions raises H(Q|q,x), so on a stochastic source
//!   the first splits all look worse (measured: a 50-state stochastic Mealy source stopped at
//!   one state), and label-constrained splits make H(Y|q,x) zero by construction. The loop
//!   stops when the machine is deterministic, after τ iterations without improvement, when
//!   nothing could be split, or at the caps on states, iterations and time; the best machine is
//!   returned. Options measured against this default ([`Scoring::HeldOut`]: cross-fitted
//!   log-loss over folds of sequences, placed from y(t−1) alone as a predictor places states;
//!   [`StructureCost::Full`]: every transition pays for naming its output and next state) are
//!   kept off by default; the README's Machines section has the figures.
use std::time::Instant;

use super::cvq::Cvq;
use super::machine::Machine;
use super::undi::equivalence_sets_with;
use super::{Error, Sequence};

mod omega;
mod params;
mod score;
mod split;
#[cfg(test)]
mod tests;

use omega::{Work, build_omega};
pub use params::{ExtractParamError, ExtractParams, Scoring, StructureCost};
use score::score;
use split::Splitter;

/// Why the main loop stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtractionStop {
    Deterministic,
    NoImprovement,
    Stalled,
    MaxStates,
    MaxSeconds,
    MaxIterations,
}

impl ExtractionStop {
    pub fn as_str(self) -> &'static str {
        match self {
            ExtractionStop::Deterministic => "deterministic",
            ExtractionStop::NoImprovement => "no_improvement",
            ExtractionStop::Stalled => "stalled",
            ExtractionStop::MaxStates => "max_states",
            ExtractionStop::MaxSeconds => "max_seconds",
            ExtractionStop::MaxIterations => "max_iterations",
        }
    }
}

/// One iteration of the main loop.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationStats {
    pub iteration: usize,
    /// States after the split, before merging.
    pub split_states: usize,
    /// Leaves split this iteration.
    pub splits: usize,
    /// States after merging.
    pub states: usize,
    /// Whether the UNDI merge was applied.
    pub merged: bool,
    pub entropy: f64,
    /// The improvement measure (bits, see the module doc).
    pub score: f64,
    pub deterministic: bool,
    pub seconds: f64,
}

/// The result of [`extract`].
#[derive(Clone, Debug, PartialEq)]
pub struct Extraction {
    /// The best machine found.
    pub machine: Machine,
    /// Iterations run.
    pub iterations: usize,
    /// Iteration that produced `machine` (0: the one-state machine).
    pub best_iteration: usize,
    pub history: Vec<IterationStats>,
    pub stop: ExtractionStop,
    pub seconds: f64,
}

/// CrySSMEx (Algorithm 5) on symbol sequences with `state_dim`-dimensional state vectors.
pub fn extract(
    seqs: &[Sequence],
    state_dim: usize,
    n_inputs: usize,
    n_outputs: usize,
    p: &ExtractParams,
) -> Result<Extraction, Error> {
    let t0 = Instant::now();
    if state_dim == 0 {
        return Err(Error::BadParam {
            name: "state_dim",
            message: "must be at least 1".into(),
        });
    }
    p.validate()?;
    let om = build_omega(seqs, state_dim, n_inputs, n_outputs, p.moore)?;
    let mut work = Work {
        cvq: Cvq::new(state_dim),
        terminal: vec![0; om.labels.len()],
    };
    let mut splitter = Splitter::new(&om, p);
    let mut ssm = work.build(&om);
    let mut best = (
        score(&om, &work, &ssm, p),
        ssm.n_states(),
        0usize,
        work.clone(),
    );
    let mut history = Vec::new();
    let mut it = 0;
    let mut last_improvement = 0;
    let stop = loop {
        if ssm.is_deterministic() {
            break ExtractionStop::Deterministic;
        }
        if it >= p.max_iterations {
            break ExtractionStop::MaxIterations;
        }
        if ssm.n_states() >= p.max_states {
            break ExtractionStop::MaxStates;
        }
        if t0.elapsed().as_secs_f64() >= p.max_seconds {
            break ExtractionStop::MaxSeconds;
        }
        if it - last_improvement >= p.tau {
            break ExtractionStop::NoImprovement;
        }
        it += 1;
        let splits = splitter.round(&mut work, &ssm);
        ssm = work.build(&om);
        let split_states = ssm.n_states();
        let mut merged = false;
        if p.merge {
            let sets = equivalence_sets_with(&ssm, p.undi);
            if sets.len() < ssm.n_states() {
                let mut trial = work.clone();
                let resolve = trial.cvq.merge(&sets);
                for t in trial.terminal.iter_mut() {
                    let q = work.cvq.state_of_leaf(*t as usize);
                    *t = resolve[q] as u32;
                }
                trial.cvq.renumber();
                let merged_ssm = trial.build(&om);
                work = trial;
                ssm = merged_ssm;
                merged = true;
            }
        }
        let e = ssm.entropy();
        let sc = score(&om, &work, &ssm, p);
        history.push(IterationStats {
            iteration: it,
            split_states,
            splits,
            states: ssm.n_states(),
            merged,
            entropy: e,
            score: sc,
            deterministic: ssm.is_deterministic(),
            seconds: t0.elapsed().as_secs_f64(),
        });
        let tol = 1e-9 * best.0.max(1.0);
        if sc < best.0 - tol || (sc <= best.0 + tol && ssm.n_states() < best.1) {
            best = (sc, ssm.n_states(), it, work.clone());
            last_improvement = it;
        }
        if splits == 0 && !merged {
            break ExtractionStop::Stalled;
        }
    };
    let (_, _, best_iteration, best_work) = best;
    let best_ssm = best_work.build(&om);
    let machine = best_work.machine(&om, best_ssm)?;
    Ok(Extraction {
        machine,
        iterations: it,
        best_iteration,
        history,
        stop,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
