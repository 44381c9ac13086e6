//! Parsing: propagating state distributions through a machine (Eqs. 33–36), the filtering
//! variant conditioned on observed outputs, and re-anchoring on the CVQ.
//!
//! A [`StateDist`] is sparse (sorted state ids with probabilities). [`Machine::step`] feeds one
//! input symbol: the next-state distribution (Eq. 34) and the output distribution of that step
//! (Eq. 36). The machine is substochastic: states of the distribution that never saw the input
//! lose their mass. We renormalise over the mass that did go through (our reading: the parser
//! conditions on the sequence staying inside the model's closed world), and report that mass;
//! when none goes through, the step *vanishes* and the caller re-anchors on the current state
//! vector with [`Machine::reanchor`] (CVQ, no label) — the parser counts how often.
//!
//! The steps are one input at a time so that long-term prediction (Eq. 38) can compute the next
//! input symbol from the current distribution ([`Machine::expected_state`], Λ_s⁻¹).
use super::entropy;
use super::machine::Machine;

/// A distribution over states: sorted ids, probabilities summing to 1 (or empty: vanished).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StateDist {
    pub states: Vec<u32>,
    pub probs: Vec<f64>,
}

impl StateDist {
    /// All mass on one state.
    pub fn single(q: usize) -> StateDist {
        StateDist {
            states: vec![q as u32],
            probs: vec![1.0],
        }
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
    pub fn len(&self) -> usize {
        self.states.len()
    }
    /// p(q), 0 outside the support.
    pub fn prob(&self, q: usize) -> f64 {
        self.states
            .binary_search(&(q as u32))
            .map_or(0.0, |i| self.probs[i])
    }
    /// The most probable state.
    pub fn argmax(&self) -> Option<usize> {
        self.states
            .iter()
            .zip(&self.probs)
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(&q, _)| q as usize)
    }
    /// Entropy in bits.
    pub fn entropy(&self) -> f64 {
        entropy(self.probs.iter().copied())
    }
    /// Keeps at most `max_len` states, the most probable, dropping those below `min_p`, and
    /// renormalises: bounds the cost of long rollouts on stochastic machines.
    pub fn prune(&mut self, min_p: f64, max_len: usize) {
        if self.states.len() <= max_len && self.probs.iter().all(|&p| p >= min_p) {
            return;
        }
        let mut pairs: Vec<(u32, f64)> = self
            .states
            .iter()
            .copied()
            .zip(self.probs.iter().copied())
            .filter(|p| p.1 >= min_p)
            .collect();
        if pairs.len() > max_len {
            pairs.sort_unstable_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            pairs.truncate(max_len);
        }
        if pairs.is_empty() {
            return;
        }
        pairs.sort_unstable_by_key(|p| p.0);
        let mass: f64 = pairs.iter().map(|p| p.1).sum();
        self.states = pairs.iter().map(|p| p.0).collect();
        self.probs = pairs.iter().map(|p| p.1 / mass).collect();
    }
}

/// The result of feeding one input symbol.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepPrediction {
    /// p(q(t+1)) (Eq. 34), renormalised; empty when the step vanished.
    pub next: StateDist,
    /// p(y(t)) (Eq. 36) as sorted (symbol, probability) pairs, renormalised.
    pub outputs: Vec<(usize, f64)>,
    /// Mass of the input distribution that had a transition on the input (before renormalising).
    pub mass: f64,
    /// No state of the distribution had a transition on the input: re-anchor.
    pub vanished: bool,
}

impl StepPrediction {
    /// Entropy (bits) of the output distribution.
    pub fn output_entropy(&self) -> f64 {
        entropy(self.outputs.iter().map(|o| o.1))
    }
    /// p(y) of the output distribution.
    pub fn output_prob(&self, y: usize) -> f64 {
        self.outputs
            .binary_search_by_key(&y, |o| o.0)
            .map_or(0.0, |i| self.outputs[i].1)
    }
}

/// Dense accumulators reused across steps (one per thread).
#[derive(Default)]
struct Scratch {
    acc: Vec<f64>,
    touched: Vec<u32>,
    out_acc: Vec<f64>,
    out_touched: Vec<u32>,
}

impl Scratch {
    fn fit(&mut self, n_states: usize, n_outputs: usize) {
        if self.acc.len() < n_states {
            self.acc.resize(n_states, 0.0);
        }
        if self.out_acc.len() < n_outputs {
            self.out_acc.resize(n_outputs, 0.0);
        }
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

fn add(acc: &mut [f64], touched: &mut Vec<u32>, i: u32, w: f64) {
    if w <= 0.0 {
        return;
    }
    let a = &mut acc[i as usize];
    if *a == 0.0 {
        touched.push(i);
    }
    *a += w;
}

/// The accumulated distribution, renormalised, with the accumulator reset.
fn drain_dist(acc: &mut [f64], touched: &mut Vec<u32>) -> StateDist {
    touched.sort_unstable();
    let mass: f64 = touched.iter().map(|&i| acc[i as usize]).sum();
    let mut d = StateDist {
        states: Vec::with_capacity(touched.len()),
        probs: Vec::with_capacity(touched.len()),
    };
    for &i in touched.iter() {
        if mass > 0.0 {
            d.states.push(i);
            d.probs.push(acc[i as usize] / mass);
        }
        acc[i as usize] = 0.0;
    }
    touched.clear();
    d
}

impl Machine {
    /// Places the initial state: the CVQ's unconstrained nearest leaf (DESIGN §4).
    pub fn start(&self, s0: &[f64]) -> StateDist {
        StateDist::single(self.cvq.winner(s0, None))
    }

    /// Places an observed state whose incoming output y(t−1) is known (see
    /// [`super::Cvq::winner_after`]): the label of the state's context narrows the placement.
    pub fn start_after(&self, s: &[f64], prev_output: usize) -> StateDist {
        StateDist::single(self.cvq.winner_after(s, prev_output as u32))
    }

    /// Re-anchors on the state vector `s` when the mass vanished (same placement as `start`).
    pub fn reanchor(&self, s: &[f64]) -> StateDist {
        self.start(s)
    }

    /// Feeds input symbol `x` (Eqs. 33–36). Accumulates in a per-thread dense scratch so that
    /// a step costs O(transitions touched + support · log support), whatever |Q|.
    pub fn step(&self, d: &StateDist, x: usize) -> StepPrediction {
        let ssm = &self.ssm;
        SCRATCH.with(|cell| {
            let mut guard = cell.borrow_mut();
            let sc = &mut *guard;
            sc.fit(ssm.n_states(), ssm.n_outputs());
            let mut mass = 0.0;
            for (&q, &pq) in d.states.iter().zip(&d.probs) {
                let Some(g) = ssm.group(q as usize, x) else {
                    continue;
                };
                mass += pq;
                for e in ssm.edges_of(g) {
                    let w = pq * e.p;
                    add(&mut sc.acc, &mut sc.touched, e.next, w);
                    if !ssm.is_moore() {
                        add(&mut sc.out_acc, &mut sc.out_touched, e.y, w);
                    }
                }
                if ssm.is_moore() {
                    for o in ssm.state_outputs(q as usize) {
                        add(&mut sc.out_acc, &mut sc.out_touched, o.y, pq * o.p);
                    }
                }
            }
            let next = drain_dist(&mut sc.acc, &mut sc.touched);
            let outs = drain_dist(&mut sc.out_acc, &mut sc.out_touched);
            StepPrediction {
                vanished: next.is_empty(),
                next,
                outputs: outs
                    .states
                    .iter()
                    .zip(&outs.probs)
                    .map(|(&y, &p)| (y as usize, p))
                    .collect(),
                mass,
            }
        })
    }

    /// Filtering: the next-state distribution after input `x` given that the output of this
    /// step was `y`, p(q_j) ∝ Σ_i p(q_i)·p(q_j, y | q_i, x). Empty when y was impossible.
    pub fn observe(&self, d: &StateDist, x: usize, y: usize) -> StateDist {
        let ssm = &self.ssm;
        SCRATCH.with(|cell| {
            let mut guard = cell.borrow_mut();
            let sc = &mut *guard;
            sc.fit(ssm.n_states(), ssm.n_outputs());
            for (&q, &pq) in d.states.iter().zip(&d.probs) {
                let Some(g) = ssm.group(q as usize, x) else {
                    continue;
                };
                let py = if ssm.is_moore() {
                    ssm.state_outputs(q as usize)
                        .iter()
                        .find(|o| o.y as usize == y)
                        .map_or(0.0, |o| o.p)
                } else {
                    1.0
                };
                if py == 0.0 {
                    continue;
                }
                for e in ssm.edges_of(g) {
                    if ssm.is_moore() || e.y as usize == y {
                        add(&mut sc.acc, &mut sc.touched, e.next, pq * py * e.p);
                    }
                }
            }
            drain_dist(&mut sc.acc, &mut sc.touched)
        })
    }

    /// E[Λ_s⁻¹(q)] under the distribution: the expected state vector.
    pub fn expected_state(&self, d: &StateDist) -> Vec<f64> {
        let mut v = vec![0.0; self.state_dim];
        self.expected_state_into(d, &mut v);
        v
    }

    /// [`Machine::expected_state`] into a caller's buffer (no allocation).
    pub fn expected_state_into(&self, d: &StateDist, out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        for (&q, &p) in d.states.iter().zip(&d.probs) {
            for (o, v) in out.iter_mut().zip(self.state_vector(q as usize)) {
                *o += p * v;
            }
        }
    }
}

/// One parsed step (see [`parse_sequence`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedStep {
    /// Predicted distribution of y(t) given s(0) and x(0..=t), before y(t) is seen.
    pub outputs: Vec<(usize, f64)>,
    pub entropy: f64,
    /// The distribution was re-anchored on s(t) before this step.
    pub reanchored: bool,
}

/// Parses one sequence: `states` holds at least s(0) (and s(t) for every step where a
/// re-anchor may be needed: `inputs.len()` rows, or `inputs.len() + 1`); `outputs`, when given
/// and `filter` is set, condition the distribution on each observed output after it was
/// predicted. Inputs `>= n_inputs` are unseen symbols: the mass vanishes.
pub fn parse_sequence(
    m: &Machine,
    states: &[f64],
    inputs: &[usize],
    outputs: Option<&[usize]>,
    filter: bool,
) -> Vec<ParsedStep> {
    let dim = m.state_dim();
    let row = |t: usize| states.get(t * dim..(t + 1) * dim);
    let mut steps = Vec::with_capacity(inputs.len());
    let Some(s0) = row(0) else {
        return steps;
    };
    let mut d = m.start(s0);
    for (t, &x) in inputs.iter().enumerate() {
        let mut reanchored = false;
        let mut pred = m.step(&d, x);
        if pred.vanished
            && t > 0
            && let Some(s) = row(t)
        {
            d = m.reanchor(s);
            pred = m.step(&d, x);
            reanchored = true;
        }
        let entropy = pred.output_entropy();
        d = match (filter, outputs.and_then(|o| o.get(t))) {
            (true, Some(&y)) => {
                let f = m.observe(&d, x, y);
                if f.is_empty() { pred.next.clone() } else { f }
            }
            _ => pred.next.clone(),
        };
        steps.push(ParsedStep {
            outputs: pred.outputs,
            entropy,
            reanchored,
        });
    }
    steps
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::automaton::generate;
    use crate::ssm::cvq::Cvq;
    use crate::ssm::table::Ssm;
    use crate::ssm::{ExtractParams, Sequence, extract};

    /// Output symbol of the transition from→to: ab 0, ac 1, ba 2, ca 3.
    fn transition(from: usize, to: usize) -> usize {
        match (from, to) {
            (0, 1) => 0,
            (0, 2) => 1,
            (1, _) => 2,
            _ => 3,
        }
    }

    fn automaton_sequence(n: usize, sigma: f64, x: f64, seed: u64) -> Sequence {
        let d = generate(n, sigma, x, seed);
        Sequence {
            states: d.points.clone(),
            inputs: d.symbols[..n - 1].to_vec(),
            outputs: d
                .symbols
                .windows(2)
                .map(|w| transition(w[0], w[1]))
                .collect(),
        }
    }

    /// [P(b|ba), P(c|ba), P(b|ca), P(c|ca)] from the parser's predictions on a test sequence.
    fn reconstruct(m: &Machine, test: &Sequence, filter: bool) -> [f64; 4] {
        let steps = parse_sequence(m, &test.states, &test.inputs, Some(&test.outputs), filter);
        let mut sums = [0.0; 4];
        let mut n = [0usize; 2];
        for (t, step) in steps.iter().enumerate().skip(1) {
            let (p, c) = (test.inputs[t - 1], test.inputs[t]);
            if c != 0 || p == 0 {
                continue;
            }
            let k = if p == 1 { 0 } else { 1 };
            let pr = |y: usize| step.outputs.iter().find(|o| o.0 == y).map_or(0.0, |o| o.1);
            sums[2 * k] += pr(0);
            sums[2 * k + 1] += pr(1);
            n[k] += 1;
        }
        [
            sums[0] / n[0] as f64,
            sums[1] / n[0] as f64,
            sums[2] / n[1] as f64,
            sums[3] / n[1] as f64,
        ]
    }

    #[test]
    fn parser_reconstructs_the_noisy_automaton() {
        for (sigma, x) in [(0.0, 0.1), (0.1, 0.3)] {
            let train = automaton_sequence(3000, sigma, x, 11);
            let test = automaton_sequence(3000, sigma, x, 12);
            let ex = extract(&[train], 2, 3, 4, &ExtractParams::default()).unwrap();
            let r = reconstruct(&ex.machine, &test, false);
            let want = [x, 1.0 - x, 1.0 - x, x];
            for k in 0..4 {
                assert!(
                    (r[k] - want[k]).abs() < 0.06,
                    "σ={sigma} x={x}: got {r:?}, want {want:?}, {} states",
                    ex.machine.n_states()
                );
            }
        }
    }

    /// q0 --x0/y0--> q1 (½), q0 --x0/y1--> q2 (½); q1 --x0/y0--> q1; q2 --x0/y1--> q2;
    /// q1 --x1/y0--> q0. q2 never saw x1. State vectors 0, 10, 20.
    fn branching_machine() -> Machine {
        let mut ev = vec![
            [0, 0, 0, 1],
            [0, 0, 1, 2],
            [1, 0, 0, 1],
            [2, 0, 1, 2],
            [1, 1, 0, 0],
        ];
        let ssm = Ssm::from_events(3, 2, 2, false, &mut ev);
        let mut cvq = Cvq::new(1);
        cvq.split(0, vec![0.0, 10.0, 20.0], vec![None, None, None]);
        cvq.renumber();
        Machine::new(ssm, cvq, vec![0.0, 10.0, 20.0], vec![1, 1, 1]).unwrap()
    }

    #[test]
    fn step_propagates_states_and_outputs() {
        let m = branching_machine();
        let d = m.start(&[1.0]);
        assert_eq!(d, StateDist::single(0));
        let p = m.step(&d, 0);
        assert_eq!(p.next.states, vec![1, 2]);
        assert!((p.next.prob(1) - 0.5).abs() < 1e-12);
        assert_eq!(p.outputs, vec![(0, 0.5), (1, 0.5)]);
        assert!((p.output_entropy() - 1.0).abs() < 1e-12);
        assert_eq!(m.expected_state(&p.next), vec![15.0]);
        // x1 only goes through q1: the mass of q2 is lost and the rest renormalised.
        let p2 = m.step(&p.next, 1);
        assert!((p2.mass - 0.5).abs() < 1e-12);
        assert_eq!(p2.next, StateDist::single(0));
        assert!(!p2.vanished);
        // From q2 alone x1 vanishes.
        let v = m.step(&StateDist::single(2), 1);
        assert!(v.vanished && v.outputs.is_empty());
    }

    #[test]
    fn pruning_keeps_the_most_probable_states() {
        let mut d = StateDist {
            states: vec![1, 4, 7, 9],
            probs: vec![0.1, 0.4, 0.3, 0.2],
        };
        d.prune(0.15, 2);
        assert_eq!(d.states, vec![4, 7]);
        assert!((d.prob(4) - 4.0 / 7.0).abs() < 1e-12);
    }

    #[test]
    fn filtering_conditions_on_the_observed_output() {
        let m = branching_machine();
        let states = [0.0, 0.0, 0.0];
        let plain = parse_sequence(&m, &states, &[0, 0], Some(&[0, 0]), false);
        let filt = parse_sequence(&m, &states, &[0, 0], Some(&[0, 0]), true);
        assert_eq!(plain[1].outputs, vec![(0, 0.5), (1, 0.5)]);
        assert_eq!(filt[1].outputs, vec![(0, 1.0)]);
        assert_eq!(filt[1].entropy, 0.0);
        assert_eq!(m.observe(&StateDist::single(0), 0, 1), StateDist::single(2));
    }

    #[test]
    fn vanished_mass_is_reanchored_on_the_cvq_and_flagged() {
        let m = branching_machine();
        // s(0) = 20 places q2; x1 is unseen from q2: re-anchor on s(1) = 9.5 → q1.
        let states = [20.0, 9.5, 0.0];
        let steps = parse_sequence(&m, &states, &[0, 1], None, false);
        assert!(!steps[0].reanchored);
        assert_eq!(steps[0].outputs, vec![(1, 1.0)]);
        assert!(steps[1].reanchored);
        assert_eq!(steps[1].outputs, vec![(0, 1.0)]);
    }

    #[test]
    fn json_round_trip_gives_an_identical_machine() {
        let train = automaton_sequence(600, 0.1, 0.2, 5);
        let ex = extract(
            std::slice::from_ref(&train),
            2,
            3,
            4,
            &ExtractParams::default(),
        )
        .unwrap();
        let json = serde_json::to_string(&ex.machine).unwrap();
        // Deterministic: the same data give the same bytes.
        let again = extract(
            std::slice::from_ref(&train),
            2,
            3,
            4,
            &ExtractParams::default(),
        );
        assert_eq!(
            serde_json::to_string(&again.unwrap().machine).unwrap(),
            json
        );
        let back: Machine = serde_json::from_str(&json).unwrap();
        assert_eq!(back, ex.machine);
        assert!(back.check().is_ok());
        // A corrupted file is refused, not parsed into a panic.
        let bad = json.replacen("\"next\":0", "\"next\":99", 1);
        assert_ne!(bad, json);
        let broken: Machine = serde_json::from_str(&bad).unwrap();
        assert!(broken.check().is_err());
        let a = parse_sequence(&ex.machine, &train.states, &train.inputs, None, false);
        let b = parse_sequence(&back, &train.states, &train.inputs, None, false);
        assert_eq!(a, b);
        assert_eq!(serde_json::to_string(&back).unwrap(), json);
    }
}
