//! The transition event set Ω of CrySSMEx (Def. 6 and Algorithm 4's input): the state vectors
//! ("points") of the training sequences with their labels ⟨y(t−1), y(t)⟩, the events between
//! them, and the state quantizer being trained with where each point currently lands.
use crate::ssm::cvq::{Cvq, Label};
use crate::ssm::machine::Machine;
use crate::ssm::table::Ssm;
use crate::ssm::{Error, NO_OUTPUT, Sequence};

#[derive(Clone, Copy)]
pub(super) struct Event {
    pub(super) from: u32,
    pub(super) x: u32,
    pub(super) y: u32,
    pub(super) to: u32,
}

/// The transition event set Ω with its state vectors ("points") and their labels.
pub(super) struct Omega {
    pub(super) dim: usize,
    pub(super) points: Vec<f64>,
    pub(super) labels: Vec<Label>,
    pub(super) events: Vec<Event>,
    pub(super) n_inputs: usize,
    pub(super) n_outputs: usize,
    pub(super) moore: bool,
    /// Event ranges of the sequences.
    pub(super) seq_events: Vec<(u32, u32)>,
}

impl Omega {
    pub(super) fn point(&self, p: usize) -> &[f64] {
        &self.points[p * self.dim..(p + 1) * self.dim]
    }
}

/// The state quantizer being trained and where each point currently lands.
#[derive(Clone)]
pub(super) struct Work {
    pub(super) cvq: Cvq,
    /// Leaf node of each point.
    pub(super) terminal: Vec<u32>,
}

impl Work {
    pub(super) fn state(&self, p: usize) -> u32 {
        self.cvq.state_of_leaf(self.terminal[p] as usize) as u32
    }

    pub(super) fn build(&self, om: &Omega) -> Ssm {
        let mut ev: Vec<[u32; 4]> = om
            .events
            .iter()
            .map(|e| {
                [
                    self.state(e.from as usize),
                    e.x,
                    e.y,
                    self.state(e.to as usize),
                ]
            })
            .collect();
        Ssm::from_events(
            self.cvq.n_states(),
            om.n_inputs,
            om.n_outputs,
            om.moore,
            &mut ev,
        )
    }

    pub(super) fn machine(&self, om: &Omega, ssm: Ssm) -> Result<Machine, Error> {
        let n = self.cvq.n_states();
        let mut sums = vec![0.0; n * om.dim];
        let mut counts = vec![0u64; n];
        for p in 0..om.labels.len() {
            let q = self.state(p) as usize;
            counts[q] += 1;
            for (s, v) in sums[q * om.dim..(q + 1) * om.dim]
                .iter_mut()
                .zip(om.point(p))
            {
                *s += v;
            }
        }
        for q in 0..n {
            if counts[q] > 0 {
                for s in &mut sums[q * om.dim..(q + 1) * om.dim] {
                    *s /= counts[q] as f64;
                }
            }
        }
        Machine::new(ssm, self.cvq.clone(), sums, counts)
    }
}

pub(super) fn encode(l: Label) -> u64 {
    ((l.0 as u64) << 32) | l.1 as u64
}
pub(super) fn decode(c: u64) -> Label {
    ((c >> 32) as u32, c as u32)
}
pub(super) fn build_omega(
    seqs: &[Sequence],
    state_dim: usize,
    n_inputs: usize,
    n_outputs: usize,
    moore: bool,
) -> Result<Omega, Error> {
    let mut om = Omega {
        dim: state_dim,
        points: Vec::new(),
        labels: Vec::new(),
        events: Vec::new(),
        n_inputs,
        n_outputs,
        moore,
        seq_events: Vec::new(),
    };
    for (i, s) in seqs.iter().enumerate() {
        s.validate(i, state_dim, n_inputs, n_outputs)?;
        if s.is_empty() {
            continue;
        }
        let base = om.labels.len() as u32;
        let n = s.len();
        om.points.extend_from_slice(&s.states);
        for t in 0..=n {
            let prev = if t > 0 {
                s.outputs[t - 1] as u32
            } else {
                NO_OUTPUT
            };
            let next = if t < n {
                s.outputs[t] as u32
            } else {
                NO_OUTPUT
            };
            om.labels.push((prev, next));
        }
        om.seq_events
            .push((om.events.len() as u32, (om.events.len() + n) as u32));
        for t in 0..n {
            om.events.push(Event {
                from: base + t as u32,
                x: s.inputs[t] as u32,
                y: s.outputs[t] as u32,
                to: base + t as u32 + 1,
            });
        }
    }
    if om.events.is_empty() {
        return Err(Error::NoEvents);
    }
    if om.labels.len() >= u32::MAX as usize {
        return Err(Error::BadParam {
            name: "sequences",
            message: "too many state vectors (at most 2^32 - 1)".into(),
        });
    }
    Ok(om)
}
