use super::omega::{Omega, Work};
use super::score::{fold_pieces, structure_bits};
use super::split::{SplitData, Splitter};
use super::*;
use crate::ssm::cvq::Cvq;
use crate::ssm::table::Ssm;
use crate::ssm::undi::UndiTest;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Minimal number of states of a complete deterministic Mealy machine (Moore's algorithm),
/// to check that a test machine is minimal.
fn minimal_states(delta: &[Vec<usize>], lambda: &[Vec<usize>]) -> usize {
    let n = delta.len();
    let mut block: Vec<usize> = vec![0; n];
    loop {
        let mut sigs: Vec<(usize, Vec<(usize, usize)>)> = (0..n)
            .map(|q| {
                (
                    block[q],
                    (0..delta[q].len())
                        .map(|x| (lambda[q][x], block[delta[q][x]]))
                        .collect(),
                )
            })
            .collect();
        let mut uniq = sigs.clone();
        uniq.sort();
        uniq.dedup();
        let nb: Vec<usize> = sigs
            .drain(..)
            .map(|s| uniq.binary_search(&s).unwrap())
            .collect();
        let count = uniq.len();
        let old = block.iter().collect::<std::collections::HashSet<_>>().len();
        block = nb;
        if count == old {
            return count;
        }
    }
}

/// Sequences of a deterministic Mealy machine with noisy state vectors around one random
/// centre per state.
fn mealy_sequences(
    delta: &[Vec<usize>],
    lambda: &[Vec<usize>],
    n_seqs: usize,
    len: usize,
    noise: f64,
    seed: u64,
) -> Vec<Sequence> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dim = 3;
    let centres: Vec<f64> = (0..delta.len() * dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let nz = Normal::new(0.0, noise.max(1e-12)).unwrap();
    let n_in = delta[0].len();
    (0..n_seqs)
        .map(|_| {
            let mut q = rng.random_range(0..delta.len());
            let mut s = Sequence {
                states: Vec::new(),
                inputs: Vec::new(),
                outputs: Vec::new(),
            };
            for t in 0..=len {
                for d in 0..dim {
                    s.states.push(centres[q * dim + d] + nz.sample(&mut rng));
                }
                if t < len {
                    let x = rng.random_range(0..n_in);
                    s.inputs.push(x);
                    s.outputs.push(lambda[q][x]);
                    q = delta[q][x];
                }
            }
            s
        })
        .collect()
}

#[test]
fn parity_gives_back_two_deterministic_states() {
    // Output: the parity of the ones seen so far, after the input.
    let delta = vec![vec![0, 1], vec![1, 0]];
    let lambda = vec![vec![0, 1], vec![1, 0]];
    assert_eq!(minimal_states(&delta, &lambda), 2);
    let seqs = mealy_sequences(&delta, &lambda, 40, 25, 0.05, 1);
    let ex = extract(&seqs, 3, 2, 2, &ExtractParams::default()).unwrap();
    assert_eq!(ex.machine.n_states(), 2, "{:?}", ex.history);
    assert!(ex.machine.is_deterministic());
    assert_eq!(ex.stop, ExtractionStop::Deterministic);
}

/// A minimal 5-state Mealy machine over 3 input and 2 output symbols: (δ, λ) per state and input.
fn five_state_mealy() -> (Vec<Vec<usize>>, Vec<Vec<usize>>) {
    let delta = vec![
        vec![1, 2, 0],
        vec![3, 0, 4],
        vec![4, 1, 2],
        vec![0, 3, 1],
        vec![2, 4, 3],
    ];
    let lambda = vec![
        vec![0, 1, 0],
        vec![1, 0, 0],
        vec![0, 0, 1],
        vec![1, 1, 0],
        vec![0, 1, 1],
    ];
    (delta, lambda)
}

#[test]
fn five_state_machine_over_three_symbols_is_recovered_exactly() {
    let (delta, lambda) = five_state_mealy();
    assert_eq!(minimal_states(&delta, &lambda), 5);
    for complete in [false, true] {
        let seqs = mealy_sequences(&delta, &lambda, 60, 30, 0.05, 2);
        let p = ExtractParams {
            complete_split: complete,
            ..ExtractParams::default()
        };
        let ex = extract(&seqs, 3, 3, 2, &p).unwrap();
        assert_eq!(
            ex.machine.n_states(),
            5,
            "complete={complete}: {:?}",
            ex.history
        );
        assert!(
            ex.machine.is_deterministic(),
            "complete={complete}: {:#?} {:?}",
            ex.history,
            ex.machine.ssm()
        );
    }
}

#[test]
fn held_out_scoring_and_the_hoeffding_merge_recover_deterministic_machines() {
    let (delta, lambda) = five_state_mealy();
    let variants = [
        (Scoring::HeldOut, StructureCost::Bic, UndiTest::Support),
        (Scoring::HeldOut, StructureCost::Full, UndiTest::Support),
        (
            Scoring::InSample,
            StructureCost::Bic,
            UndiTest::Hoeffding { alpha: 0.05 },
        ),
        (
            Scoring::HeldOut,
            StructureCost::None,
            UndiTest::Hoeffding { alpha: 0.05 },
        ),
    ];
    for (scoring, structure, undi) in variants {
        let p = ExtractParams {
            scoring,
            structure,
            undi,
            ..ExtractParams::default()
        };
        let seqs = mealy_sequences(&delta, &lambda, 60, 30, 0.05, 2);
        let ex = extract(&seqs, 3, 3, 2, &p).unwrap();
        assert_eq!(ex.machine.n_states(), 5, "{p:?}: {:?}", ex.history);
        assert!(ex.machine.is_deterministic(), "{p:?}");
    }
}

#[test]
fn a_deterministic_transition_costs_bits_under_the_full_structure_cost() {
    // Two states, one input, each transition deterministic: the BIC charges nothing.
    let mut ev = vec![[0, 0, 0, 1], [1, 0, 1, 0], [0, 0, 0, 1]];
    let ssm = Ssm::from_events(2, 1, 2, false, &mut ev);
    let (om, _) = leaf_points(3, &[0.0, 1.0, 0.0]);
    assert_eq!(structure_bits(&om, &ssm, StructureCost::Bic), 0.0);
    assert_eq!(structure_bits(&om, &ssm, StructureCost::None), 0.0);
    // log2 |Y| + log2 |Q| = 2 bits for each of the 2 transitions.
    assert!((structure_bits(&om, &ssm, StructureCost::Full) - 4.0).abs() < 1e-12);
}

#[test]
fn one_sequence_is_cut_into_contiguous_folds() {
    let (mut om, _) = leaf_points(1, &[0.0]);
    om.seq_events = vec![(0, 103)];
    let pieces = fold_pieces(&om, 5);
    assert_eq!(pieces.len(), 5);
    assert_eq!(pieces[0].0, 0);
    assert_eq!(pieces[4].1, 103);
    assert!(pieces.windows(2).all(|w| w[0].1 == w[1].0));
    om.seq_events = vec![(0, 10), (10, 30), (30, 31)];
    assert_eq!(fold_pieces(&om, 5), om.seq_events);
}

/// Parameters that keep every class, for the hand-made split tests.
fn tiny() -> ExtractParams {
    ExtractParams {
        min_class_points: 1,
        min_class_fraction: 0.0,
        ..ExtractParams::default()
    }
}

fn leaf_points(n: usize, xs: &[f64]) -> (Omega, Vec<u32>) {
    let om = Omega {
        dim: 1,
        points: xs.to_vec(),
        labels: vec![(0, 0); n],
        events: Vec::new(),
        n_inputs: 1,
        n_outputs: 1,
        moore: false,
        seq_events: Vec::new(),
    };
    (om, (0..n as u32).collect())
}

#[test]
fn complete_split_separates_what_the_basic_split_cannot() {
    // Class A at 0, 0.1, 3, 3.1 (mean 1.55), class B at 1, 1.1 (mean 1.05): the nearest
    // model vector sends 0 and 0.1 to B, so one basic split leaves a mixed child.
    let xs = [0.0, 0.1, 3.0, 3.1, 1.0, 1.1];
    let split: Vec<(u32, u64)> = vec![(0, 7), (1, 7), (2, 7), (3, 7), (4, 9), (5, 9)];
    let (om, pts) = leaf_points(6, &xs);
    let run = |depth: usize| {
        let mut w = Work {
            cvq: Cvq::new(1),
            terminal: vec![0; 6],
        };
        let p = tiny();
        let data = SplitData {
            pts: &pts,
            split: &split,
            labelled: false,
        };
        let gained = Splitter::new(&om, &p).split_leaf(&mut w, 0, data, depth);
        w.cvq.renumber();
        (gained, w)
    };
    let (g_basic, basic) = run(0);
    assert_eq!(g_basic, 1);
    assert_eq!(basic.cvq.n_states(), 2);
    // 0 and 0.1 (class A) share a state with 1 and 1.1 (class B).
    assert_eq!(basic.state(0), basic.state(4));
    let (g_complete, complete) = run(8);
    assert_eq!(g_complete, 2);
    assert_eq!(complete.cvq.n_states(), 3);
    assert_ne!(complete.state(0), complete.state(4));
    assert_eq!(complete.state(0), complete.state(1));
    assert_eq!(complete.state(4), complete.state(5));
    // Class purity of every state.
    for a in 0..6 {
        for b in 0..6 {
            if complete.state(a) == complete.state(b) {
                assert_eq!(split[a].1, split[b].1);
            }
        }
    }
}

#[test]
fn a_split_that_separates_nothing_is_not_applied() {
    let xs = [1.0, 1.0, 1.0, 1.0];
    let split: Vec<(u32, u64)> = vec![(0, 1), (1, 2), (2, 1), (3, 2)];
    let (om, pts) = leaf_points(4, &xs);
    let mut w = Work {
        cvq: Cvq::new(1),
        terminal: vec![0; 4],
    };
    let p = tiny();
    let data = SplitData {
        pts: &pts,
        split: &split,
        labelled: false,
    };
    assert_eq!(Splitter::new(&om, &p).split_leaf(&mut w, 0, data, 8), 0);
    assert_eq!(w.cvq.nodes().len(), 1);
}

#[test]
fn the_state_cap_stops_the_loop() {
    let (delta, lambda) = five_state_mealy();
    let seqs = mealy_sequences(&delta, &lambda, 60, 30, 0.05, 2);
    let p = ExtractParams {
        max_states: 2,
        ..ExtractParams::default()
    };
    let ex = extract(&seqs, 3, 3, 2, &p).unwrap();
    assert_eq!(ex.stop, ExtractionStop::MaxStates);
    // One leaf's split may overshoot the cap; no further leaf is split after it.
    assert!(ex.history.iter().all(|h| h.splits <= 1), "{:?}", ex.history);
    assert!(!ex.machine.is_deterministic());
}

#[test]
fn bad_sequences_are_refused() {
    let s = Sequence {
        states: vec![0.0; 3],
        inputs: vec![0, 1],
        outputs: vec![0],
    };
    let e = extract(&[s], 1, 2, 2, &ExtractParams::default()).unwrap_err();
    assert!(matches!(e, Error::BadSequence { seq: 0, .. }), "{e}");
    let empty = Sequence {
        states: vec![0.0],
        inputs: vec![],
        outputs: vec![],
    };
    assert_eq!(
        extract(&[empty], 1, 1, 1, &ExtractParams::default()).unwrap_err(),
        Error::NoEvents
    );
}

#[test]
fn bad_parameters_are_refused_before_anything_runs() {
    let (delta, lambda) = five_state_mealy();
    let seqs = mealy_sequences(&delta, &lambda, 4, 10, 0.05, 1);
    let p = ExtractParams {
        max_states: 0,
        ..ExtractParams::default()
    };
    assert_eq!(
        extract(&seqs, 3, 3, 2, &p).unwrap_err(),
        Error::Params(ExtractParamError::MaxStates)
    );
}
