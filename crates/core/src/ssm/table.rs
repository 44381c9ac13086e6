//! The SSM table ⟨Q, X, Y, P⟩ (Def. 17) counted from quantized transition events
//! (`create_machine`, Def. 18, Eqs. 23–25) and its conditional entropies (Eqs. 26–29): the
//! state machine itself, to which [`super::Machine`] adds its state quantizer and vectors.
//!
//! Storage is sparse (compressed rows): per state a sorted run of (state, input) groups, per
//! group a sorted run of (output, next state) edges. Unobserved (q, x) have no group: the
//! machine is substochastic (closed world). Nothing is |Q|×|X| dense, so 10⁴-state machines
//! stay small.
//!
//! Mealy (default): p(q_j, y_l | q_i, x_k) = n(q_i, x_k, y_l, q_j) / n(q_i, x_k) (Eq. 25).
//! Moore: the output belongs to the state left, our reading of "output determined by the
//! current state only": p(q_j, y_l | q_i, x_k) = p(q_j | q_i, x_k) · p(y_l | q_i), with
//! p(y | q) counted over every event leaving q; H(Y|q, x) is then H(Y|q) for every x.
//! Entropies are in bits.
use serde::{Deserialize, Serialize};

use super::entropy_of_counts;

/// One (output, next state) entry of a (state, input) group.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Edge {
    pub y: u32,
    pub next: u32,
    pub count: u64,
    /// p(next, y | q, x) (Mealy) or p(next | q, x) summed per y-run (Moore: see `Ssm::prob`).
    pub p: f64,
}

/// The transitions of one observed (state, input) pair.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Group {
    pub x: u32,
    /// Range of this group's edges in `Ssm::edges`.
    pub start: u32,
    pub end: u32,
    /// n(q, x): events counted for this pair.
    pub count: u64,
    /// H(Y | q, x) (Eq. 26); for Moore machines H(Y | q).
    pub h_y: f64,
    /// H(Q | q, x) (Eq. 27).
    pub h_q: f64,
}

/// An output symbol of a Moore state with its probability.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateOutput {
    pub y: u32,
    pub count: u64,
    pub p: f64,
}

/// The substochastic sequential machine ⟨Q, X, Y, P⟩.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ssm {
    n_states: usize,
    n_inputs: usize,
    n_outputs: usize,
    moore: bool,
    total: u64,
    state_start: Vec<u32>,
    groups: Vec<Group>,
    edges: Vec<Edge>,
    /// Moore only: per state the output distribution p(y | q), compressed rows.
    out_start: Vec<u32>,
    outs: Vec<StateOutput>,
}

impl Ssm {
    /// `create_machine` (Def. 18): counts events `[q, x, y, q']` (sorted in place).
    pub fn from_events(
        n_states: usize,
        n_inputs: usize,
        n_outputs: usize,
        moore: bool,
        events: &mut [[u32; 4]],
    ) -> Ssm {
        events.sort_unstable();
        let mut state_start = Vec::with_capacity(n_states + 1);
        let mut groups: Vec<Group> = Vec::new();
        let mut edges: Vec<Edge> = Vec::new();
        let mut i = 0;
        state_start.push(0u32);
        let mut q_cur = 0u32;
        while i < events.len() {
            let [q, x, _, _] = events[i];
            while q_cur < q {
                state_start.push(groups.len() as u32);
                q_cur += 1;
            }
            let g_start = edges.len();
            let mut count = 0u64;
            while i < events.len() && events[i][0] == q && events[i][1] == x {
                let [_, _, y, n] = events[i];
                let mut c = 0u64;
                while i < events.len() && events[i] == [q, x, y, n] {
                    c += 1;
                    i += 1;
                }
                edges.push(Edge {
                    y,
                    next: n,
                    count: c,
                    p: 0.0,
                });
                count += c;
            }
            let end = edges.len();
            let run = &mut edges[g_start..];
            for e in run.iter_mut() {
                e.p = e.count as f64 / count as f64;
            }
            groups.push(Group {
                x,
                start: g_start as u32,
                end: end as u32,
                count,
                h_y: y_entropy(run),
                h_q: next_entropy(run),
            });
        }
        while (state_start.len()) < n_states + 1 {
            state_start.push(groups.len() as u32);
        }
        let mut ssm = Ssm {
            n_states,
            n_inputs,
            n_outputs,
            moore,
            total: events.len() as u64,
            state_start,
            groups,
            edges,
            out_start: Vec::new(),
            outs: Vec::new(),
        };
        if moore {
            ssm.build_moore_outputs();
        }
        ssm
    }

    fn build_moore_outputs(&mut self) {
        let mut out_start = vec![0u32];
        let mut outs: Vec<StateOutput> = Vec::new();
        let mut ys: Vec<(u32, u64)> = Vec::new();
        for q in 0..self.n_states {
            ys.clear();
            for g in self.groups_of(q) {
                for e in &self.edges[g.start as usize..g.end as usize] {
                    ys.push((e.y, e.count));
                }
            }
            ys.sort_unstable();
            let total: u64 = ys.iter().map(|p| p.1).sum();
            let start = outs.len();
            for &(y, c) in &ys {
                let fresh = outs.len() == start;
                match outs.last_mut() {
                    Some(o) if !fresh && o.y == y => o.count += c,
                    _ => outs.push(StateOutput {
                        y,
                        count: c,
                        p: 0.0,
                    }),
                }
            }
            for o in &mut outs[start..] {
                o.p = o.count as f64 / total as f64;
            }
            let h = entropy_of_counts(outs[start..].iter().map(|o| o.count));
            let (a, b) = (
                self.state_start[q] as usize,
                self.state_start[q + 1] as usize,
            );
            for g in &mut self.groups[a..b] {
                g.h_y = h;
            }
            out_start.push(outs.len() as u32);
        }
        self.out_start = out_start;
        self.outs = outs;
    }

    pub fn n_states(&self) -> usize {
        self.n_states
    }
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    pub fn is_moore(&self) -> bool {
        self.moore
    }
    /// Number of events counted.
    pub fn n_events(&self) -> u64 {
        self.total
    }

    /// The observed (q, x) groups of state q, sorted by input.
    pub fn groups_of(&self, q: usize) -> &[Group] {
        &self.groups[self.state_start[q] as usize..self.state_start[q + 1] as usize]
    }

    /// The group of (q, x), if that pair was observed.
    pub fn group(&self, q: usize, x: usize) -> Option<&Group> {
        let gs = self.groups_of(q);
        gs.binary_search_by_key(&(x as u32), |g| g.x)
            .ok()
            .map(|i| &gs[i])
    }

    pub fn edges_of(&self, g: &Group) -> &[Edge] {
        &self.edges[g.start as usize..g.end as usize]
    }

    /// Moore machines: the output distribution of state q; empty for Mealy machines.
    pub fn state_outputs(&self, q: usize) -> &[StateOutput] {
        if !self.moore {
            return &[];
        }
        &self.outs[self.out_start[q] as usize..self.out_start[q + 1] as usize]
    }

    /// p(q_j, y_l | q_i, x_k) (Eq. 25; Moore: see the module doc).
    pub fn prob(&self, qi: usize, xk: usize, yl: usize, qj: usize) -> f64 {
        let Some(g) = self.group(qi, xk) else {
            return 0.0;
        };
        let edges = self.edges_of(g);
        if self.moore {
            let pq: f64 = edges
                .iter()
                .filter(|e| e.next as usize == qj)
                .map(|e| e.p)
                .sum();
            let py = self
                .state_outputs(qi)
                .iter()
                .find(|o| o.y as usize == yl)
                .map_or(0.0, |o| o.p);
            pq * py
        } else {
            edges
                .iter()
                .find(|e| e.y as usize == yl && e.next as usize == qj)
                .map_or(0.0, |e| e.p)
        }
    }

    /// p(q_i, x_k) (Eq. 24) as a fraction of all events.
    pub fn joint(&self, q: usize, x: usize) -> f64 {
        match self.group(q, x) {
            Some(g) if self.total > 0 => g.count as f64 / self.total as f64,
            _ => 0.0,
        }
    }

    /// The total conditional entropy Σ p(q, x)·[H(Y|q, x) + H(Q|q, x)]: what the main loop
    /// minimises (DESIGN §4).
    pub fn entropy(&self) -> f64 {
        if self.total == 0 {
            return 0.0;
        }
        let t = self.total as f64;
        self.groups
            .iter()
            .map(|g| g.count as f64 / t * (g.h_y + g.h_q))
            .sum()
    }

    /// Deterministic: every observed (q, x) has one output and one next state.
    pub fn is_deterministic(&self) -> bool {
        self.groups.iter().all(|g| g.h_y == 0.0 && g.h_q == 0.0)
    }

    /// Checks the invariants of a table read from a file, so that parsing cannot index out of
    /// range: row offsets, group ranges, symbols and states in range, probabilities in [0, 1].
    pub fn check(&self) -> Result<(), String> {
        if self.state_start.len() != self.n_states + 1 || self.state_start.first() != Some(&0) {
            return Err("state rows do not match the number of states".into());
        }
        if self.state_start.windows(2).any(|w| w[0] > w[1])
            || *self.state_start.last().unwrap_or(&0) as usize != self.groups.len()
        {
            return Err("state rows are not monotone".into());
        }
        for q in 0..self.n_states {
            let gs = self.groups_of(q);
            if gs.windows(2).any(|w| w[0].x >= w[1].x) {
                return Err(format!("state {q}: inputs not strictly sorted"));
            }
            for g in gs {
                if g.x as usize >= self.n_inputs
                    || g.start > g.end
                    || g.end as usize > self.edges.len()
                    || g.start == g.end
                {
                    return Err(format!("state {q}, input {}: bad transition range", g.x));
                }
                for e in self.edges_of(g) {
                    if e.next as usize >= self.n_states
                        || e.y as usize >= self.n_outputs
                        || !(0.0..=1.0).contains(&e.p)
                    {
                        return Err(format!("state {q}, input {}: bad transition", g.x));
                    }
                }
            }
        }
        if self.moore {
            if self.out_start.len() != self.n_states + 1
                || self.out_start.windows(2).any(|w| w[0] > w[1])
                || *self.out_start.last().unwrap_or(&0) as usize != self.outs.len()
            {
                return Err("Moore output rows are inconsistent".into());
            }
            if self
                .outs
                .iter()
                .any(|o| o.y as usize >= self.n_outputs || !(0.0..=1.0).contains(&o.p))
            {
                return Err("bad Moore output".into());
            }
        }
        Ok(())
    }

    /// Number of observed (q, x) pairs.
    pub fn n_groups(&self) -> usize {
        self.groups.len()
    }
    /// Number of distinct (q, x, y, q') transitions.
    pub fn n_transitions(&self) -> usize {
        self.edges.len()
    }
}

/// H(Y | q, x): edges are sorted by (y, next), so equal outputs are consecutive.
fn y_entropy(run: &[Edge]) -> f64 {
    let mut counts: Vec<u64> = Vec::new();
    let mut last = None;
    for e in run {
        if last == Some(e.y) {
            if let Some(c) = counts.last_mut() {
                *c += e.count;
            }
        } else {
            counts.push(e.count);
            last = Some(e.y);
        }
    }
    entropy_of_counts(counts.into_iter())
}

/// H(Q | q, x): marginalise the outputs away.
fn next_entropy(run: &[Edge]) -> f64 {
    if run.len() == 1 {
        return 0.0;
    }
    let mut pairs: Vec<(u32, u64)> = run.iter().map(|e| (e.next, e.count)).collect();
    pairs.sort_unstable();
    let mut counts: Vec<u64> = Vec::new();
    let mut last = None;
    for (n, c) in pairs {
        if last == Some(n) {
            if let Some(l) = counts.last_mut() {
                *l += c;
            }
        } else {
            counts.push(c);
            last = Some(n);
        }
    }
    entropy_of_counts(counts.into_iter())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(q: u32, x: u32, y: u32, n: u32) -> [u32; 4] {
        [q, x, y, n]
    }

    #[test]
    fn probabilities_come_from_counted_events() {
        // (0, x0): 3× (y0 → 1), 1× (y1 → 0); (1, x1): 2× (y1 → 0).
        let mut e = vec![
            ev(0, 0, 0, 1),
            ev(1, 1, 1, 0),
            ev(0, 0, 0, 1),
            ev(0, 0, 1, 0),
            ev(0, 0, 0, 1),
            ev(1, 1, 1, 0),
        ];
        let m = Ssm::from_events(2, 2, 2, false, &mut e);
        assert_eq!(m.n_events(), 6);
        assert!((m.prob(0, 0, 0, 1) - 0.75).abs() < 1e-12);
        assert!((m.prob(0, 0, 1, 0) - 0.25).abs() < 1e-12);
        assert_eq!(m.prob(0, 0, 1, 1), 0.0);
        assert_eq!(m.prob(1, 1, 1, 0), 1.0);
        // Unobserved (q, x): substochastic, no mass.
        assert_eq!(m.prob(0, 1, 0, 0), 0.0);
        assert!(m.group(0, 1).is_none());
        assert!((m.joint(0, 0) - 4.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn entropies_and_determinism() {
        // (0,0): y0→1 twice, y1→1 twice: H(Y)=1 bit, H(Q)=0.
        // (1,0): y0→0 once, y0→1 three times: H(Y)=0, H(Q)=H(1/4).
        let mut e = vec![
            ev(0, 0, 0, 1),
            ev(0, 0, 0, 1),
            ev(0, 0, 1, 1),
            ev(0, 0, 1, 1),
            ev(1, 0, 0, 0),
            ev(1, 0, 0, 1),
            ev(1, 0, 0, 1),
            ev(1, 0, 0, 1),
        ];
        let m = Ssm::from_events(2, 1, 2, false, &mut e);
        let g0 = m.group(0, 0).unwrap();
        let g1 = m.group(1, 0).unwrap();
        assert!((g0.h_y - 1.0).abs() < 1e-12);
        assert_eq!(g0.h_q, 0.0);
        let h14 = -(0.25f64 * 0.25f64.log2() + 0.75 * 0.75f64.log2());
        assert_eq!(g1.h_y, 0.0);
        assert!((g1.h_q - h14).abs() < 1e-12);
        assert!((m.entropy() - (0.5 * 1.0 + 0.5 * h14)).abs() < 1e-12);
        assert!(!m.is_deterministic());
        let mut d = vec![ev(0, 0, 1, 1), ev(1, 0, 0, 0), ev(0, 0, 1, 1)];
        let m = Ssm::from_events(2, 1, 2, false, &mut d);
        assert!(m.is_deterministic());
        assert_eq!(m.entropy(), 0.0);
    }

    #[test]
    fn moore_outputs_belong_to_the_state() {
        // State 0 emits y0 on input 0 and y1 on input 1: Mealy-deterministic, Moore H(Y|q)=1.
        let mut e = vec![ev(0, 0, 0, 0), ev(0, 1, 1, 0)];
        let mealy = Ssm::from_events(1, 2, 2, false, &mut e.clone());
        assert!(mealy.is_deterministic());
        let moore = Ssm::from_events(1, 2, 2, true, &mut e);
        assert!(!moore.is_deterministic());
        assert!((moore.group(0, 0).unwrap().h_y - 1.0).abs() < 1e-12);
        assert!((moore.prob(0, 0, 1, 0) - 0.5).abs() < 1e-12);
        assert_eq!(moore.state_outputs(0).len(), 2);
    }
}
