//! The improvement measure of CrySSMEx's main loop (Alg. 5 line 13, our reading; see the
//! parent module): the description length of the training outputs under a machine — the
//! filtering parser's log-loss (Eqs. 33–36 conditioned on each observed output), in-sample or
//! held out over folds of sequences — plus the machine's structure cost.
use std::collections::HashMap;

use super::omega::{Omega, Work};
use super::params::{ExtractParams, Scoring, StructureCost};
use crate::ssm::table::Ssm;

/// Most states a distribution keeps while scoring (the largest by probability).
const SCORE_SUPPORT: usize = 64;
/// Probability floor of an output the machine says is impossible (20 bits).
const SCORE_FLOOR: f64 = 1e-6;

/// The state distribution after a step: `next`'s (state, weight) pairs summed per state into
/// `d`, cut to the [`SCORE_SUPPORT`] heaviest and normalised (empty when no weight is left).
fn next_distribution(next: &mut [(u32, f64)], d: &mut Vec<(u32, f64)>) {
    next.sort_unstable_by_key(|x| x.0);
    d.clear();
    for &(q, w) in next.iter() {
        match d.last_mut() {
            Some(l) if l.0 == q => l.1 += w,
            _ => d.push((q, w)),
        }
    }
    if d.len() > SCORE_SUPPORT {
        d.sort_unstable_by(|x, y| y.1.total_cmp(&x.1));
        d.truncate(SCORE_SUPPORT);
    }
    let total: f64 = d.iter().map(|x| x.1).sum();
    if total > 0.0 {
        d.iter_mut().for_each(|x| x.1 /= total);
    } else {
        d.clear();
    }
}

/// The description length (bits) of the training outputs given the inputs under the machine,
/// the improvement measure of the main loop: Σ_t −log2 p(y(t) | s(0), x(0..=t), y(0..t)) by
/// the filtering parser (Eqs. 33–36 conditioned on each observed output; started, and
/// re-anchored when the mass vanishes, on the training state of the vector — in-sample the
/// label-constrained state is known, and the measure is about the transitions), plus ½·log2 N bits per free transition
/// probability (transitions minus observed (q, x) pairs, N events; the BIC) for the model — the MDL principle of RobustGNG applied to the machine. Distributions are
/// cut to their [`SCORE_SUPPORT`] most probable states to bound the cost.
pub(super) fn score(om: &Omega, work: &Work, ssm: &Ssm, p: &ExtractParams) -> f64 {
    let data = match p.scoring {
        Scoring::HeldOut if !om.moore => held_out_bits(om, work, ssm, p.folds),
        _ => in_sample_bits(om, work, ssm),
    };
    data + structure_bits(om, ssm, p.structure)
}

/// The model term of [`score`] (see [`StructureCost`]).
pub(super) fn structure_bits(om: &Omega, ssm: &Ssm, cost: StructureCost) -> f64 {
    let n = om.events.len().max(2) as f64;
    let bic = 0.5 * n.log2() * (ssm.n_transitions() - ssm.n_groups()) as f64;
    match cost {
        StructureCost::None => 0.0,
        StructureCost::Bic => bic,
        StructureCost::Full => {
            let per_edge =
                (ssm.n_outputs().max(2) as f64).log2() + (ssm.n_states().max(2) as f64).log2();
            bic + per_edge * ssm.n_transitions() as f64
        }
    }
}

/// The fold pieces of held-out scoring: event ranges (whole sequences, or contiguous pieces of
/// a single sequence), dealt round-robin into `k` folds.
// `folds` ≥ 2 and `split_attempts` ≥ 1 hold: `extract` validates its parameters first.
pub(super) fn fold_pieces(om: &Omega, folds: usize) -> Vec<(u32, u32)> {
    if om.seq_events.len() >= 2 {
        return om.seq_events.clone();
    }
    let (a, b) = om.seq_events[0];
    let k = folds as u32;
    let len = b - a;
    (0..k)
        .map(|i| (a + len * i / k, a + len * (i + 1) / k))
        .filter(|(x, y)| y > x)
        .collect()
}

/// Held-out bits of the training outputs (see [`Scoring::HeldOut`]).
fn held_out_bits(om: &Omega, work: &Work, full: &Ssm, folds: usize) -> f64 {
    let pieces = fold_pieces(om, folds);
    let k = folds.min(pieces.len());
    if k < 2 {
        return in_sample_bits(om, work, full);
    }
    let n_states = full.n_states();
    let n_out = om.n_outputs.max(1);
    let mut bits = 0.0;
    let mut d: Vec<(u32, f64)> = Vec::new();
    let mut next: Vec<(u32, f64)> = Vec::new();
    for f in 0..k {
        let mut ev: Vec<[u32; 4]> = Vec::new();
        let mut cxy: HashMap<(u32, u32), u64> = HashMap::new();
        let mut cx: HashMap<u32, u64> = HashMap::new();
        for (i, &(a, b)) in pieces.iter().enumerate() {
            if i % k == f {
                continue;
            }
            for e in &om.events[a as usize..b as usize] {
                ev.push([
                    work.state(e.from as usize),
                    e.x,
                    e.y,
                    work.state(e.to as usize),
                ]);
                *cxy.entry((e.x, e.y)).or_insert(0) += 1;
                *cx.entry(e.x).or_insert(0) += 1;
            }
        }
        let ssm = Ssm::from_events(n_states, om.n_inputs, om.n_outputs, false, &mut ev);
        // p(y | x) of the other folds, itself backed off to uniform by one pseudo-event.
        let backoff = |x: u32, y: u32| {
            let c = cxy.get(&(x, y)).copied().unwrap_or(0) as f64;
            let n = cx.get(&x).copied().unwrap_or(0) as f64;
            (c + 1.0 / n_out as f64) / (n + 1.0)
        };
        for (i, &(a, b)) in pieces.iter().enumerate() {
            if i % k != f {
                continue;
            }
            d.clear();
            for e in &om.events[a as usize..b as usize] {
                if d.is_empty() {
                    let s = om.point(e.from as usize);
                    let prev = om.labels[e.from as usize].0;
                    d.push((work.cvq.winner_after(s, prev) as u32, 1.0));
                }
                let u = backoff(e.x, e.y);
                let mut py = 0.0;
                next.clear();
                for &(q, pq) in &d {
                    match ssm.group(q as usize, e.x as usize) {
                        None => py += pq * u,
                        Some(g) => {
                            let n = g.count as f64;
                            let mut c = 0.0;
                            for edge in ssm.edges_of(g) {
                                if edge.y == e.y {
                                    c += edge.count as f64;
                                    next.push((edge.next, pq * edge.count as f64 / n));
                                }
                            }
                            py += pq * (c + u) / (n + 1.0);
                        }
                    }
                }
                bits -= py.max(SCORE_FLOOR).log2();
                next_distribution(&mut next, &mut d);
            }
        }
    }
    bits
}

/// In-sample bits of the training outputs (see [`Scoring::InSample`]).
fn in_sample_bits(om: &Omega, work: &Work, ssm: &Ssm) -> f64 {
    let mut bits = 0.0;
    let mut d: Vec<(u32, f64)> = Vec::new();
    let mut next: Vec<(u32, f64)> = Vec::new();
    for &(a, b) in &om.seq_events {
        d.clear();
        for i in a..b {
            let e = om.events[i as usize];
            for attempt in 0..2 {
                if d.is_empty() || attempt == 1 {
                    d.clear();
                    d.push((work.state(e.from as usize), 1.0));
                }
                next.clear();
                let mut mass = 0.0;
                let mut py = 0.0;
                for &(q, pq) in &d {
                    let Some(g) = ssm.group(q as usize, e.x as usize) else {
                        continue;
                    };
                    mass += pq;
                    let p_out = if ssm.is_moore() {
                        ssm.state_outputs(q as usize)
                            .iter()
                            .find(|o| o.y == e.y)
                            .map_or(0.0, |o| o.p)
                    } else {
                        1.0
                    };
                    for edge in ssm.edges_of(g) {
                        if ssm.is_moore() || edge.y == e.y {
                            let w = pq * edge.p * p_out;
                            py += w;
                            next.push((edge.next, w));
                        }
                    }
                }
                if mass <= 0.0 && attempt == 0 {
                    continue;
                }
                let p = if mass > 0.0 { py / mass } else { 0.0 };
                bits -= p.max(SCORE_FLOOR).log2();
                next_distribution(&mut next, &mut d);
                break;
            }
        }
    }
    bits
}
