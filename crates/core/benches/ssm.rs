//! Speed figures of the machine layer (release): `cargo bench --bench ssm`.
//! Run the binary under `/usr/bin/time -v` for the peak memory.
//!
//! - extraction: a random 50-state stochastic Mealy machine, 20 input and 10 output symbols,
//!   noisy 6-D state vectors, 10⁵ events (target ≤ 30 s, ≤ 1 GiB);
//! - UNDI merging on a 10⁴-state machine (target ≤ 5 s): 100 true states of a deterministic
//!   machine, each copied 100 times with transitions to random copies;
//! - parsing: one `step` and a 40-step rollout on the extracted machine (the learner's budgets
//!   are 50 µs and 1 ms).
use std::hint::black_box;
use std::time::Instant;

use pushlearn_core::ssm::undi::equivalence_sets;
use pushlearn_core::ssm::{ExtractParams, Sequence, Ssm, extract};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const DIM: usize = 6;

fn stochastic_mealy_sequences(seed: u64) -> Vec<Sequence> {
    let (nq, nx, ny) = (50usize, 20usize, 10usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<f64> = (0..nq * DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
    // Per (q, x): 1–3 outcomes (y, q') with random weights.
    let table: Vec<Vec<(usize, usize, f64)>> = (0..nq * nx)
        .map(|_| {
            let k = rng.random_range(1..=3);
            let mut o: Vec<(usize, usize, f64)> = (0..k)
                .map(|_| {
                    (
                        rng.random_range(0..ny),
                        rng.random_range(0..nq),
                        rng.random_range(0.1..1.0),
                    )
                })
                .collect();
            let s: f64 = o.iter().map(|e| e.2).sum();
            o.iter_mut().for_each(|e| e.2 /= s);
            o
        })
        .collect();
    let noise = Normal::new(0.0, 0.05).unwrap();
    (0..1000)
        .map(|_| {
            let mut q = rng.random_range(0..nq);
            let mut s = Sequence {
                states: Vec::new(),
                inputs: Vec::new(),
                outputs: Vec::new(),
            };
            for t in 0..=100 {
                for d in 0..DIM {
                    s.states.push(centres[q * DIM + d] + noise.sample(&mut rng));
                }
                if t < 100 {
                    let x = rng.random_range(0..nx);
                    let mut u = rng.random::<f64>();
                    let outs = &table[q * nx + x];
                    let mut pick = outs[outs.len() - 1];
                    for &o in outs {
                        if u < o.2 {
                            pick = o;
                            break;
                        }
                        u -= o.2;
                    }
                    s.inputs.push(x);
                    s.outputs.push(pick.0);
                    q = pick.1;
                }
            }
            s
        })
        .collect()
}

fn redundant_machine(seed: u64) -> Ssm {
    let (nq, copies, nx, ny) = (100u32, 100u32, 20u32, 10u32);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let delta: Vec<u32> = (0..nq * nx).map(|_| rng.random_range(0..nq)).collect();
    let lambda: Vec<u32> = (0..nq * nx).map(|_| rng.random_range(0..ny)).collect();
    let mut ev = Vec::new();
    for q in 0..nq {
        for c in 0..copies {
            let state = q * copies + c;
            for x in 0..nx {
                // Each copy sees ~90% of the inputs.
                if rng.random::<f64>() < 0.1 {
                    continue;
                }
                let t = delta[(q * nx + x) as usize];
                let tc = rng.random_range(0..copies);
                ev.push([state, x, lambda[(q * nx + x) as usize], t * copies + tc]);
            }
        }
    }
    Ssm::from_events(
        (nq * copies) as usize,
        nx as usize,
        ny as usize,
        false,
        &mut ev,
    )
}

fn main() {
    let seqs = stochastic_mealy_sequences(7);
    let events: usize = seqs.iter().map(|s| s.len()).sum();
    let t = Instant::now();
    let ex = extract(&seqs, DIM, 20, 10, &ExtractParams::default()).expect("extract");
    let secs = t.elapsed().as_secs_f64();
    println!(
        "extract: {events} events, 50-state stochastic Mealy source, 20/10 symbols, 6-D: \
         {secs:.2} s, {} iterations (best {}), stop {}, {} states, entropy {:.3}",
        ex.iterations,
        ex.best_iteration,
        ex.stop.as_str(),
        ex.machine.n_states(),
        ex.machine.entropy()
    );
    for h in &ex.history {
        println!(
            "  it {:>3}: split {:>6} → {:>6} states, entropy {:.4}, {:.2} s",
            h.iteration, h.split_states, h.states, h.entropy, h.seconds
        );
    }

    let ssm = redundant_machine(3);
    let t = Instant::now();
    let sets = equivalence_sets(&ssm);
    let secs = t.elapsed().as_secs_f64();
    println!(
        "undi: {} states, {} transitions → {} sets in {secs:.3} s",
        ssm.n_states(),
        ssm.n_transitions(),
        sets.len()
    );

    // Parsing speed on the extracted machine.
    let m = &ex.machine;
    let s0 = &seqs[0].states[..DIM];
    let d0 = m.start(s0);
    let inputs: Vec<usize> = seqs[1].inputs.clone();
    let reps = 20_000;
    let t = Instant::now();
    let mut d = d0.clone();
    for i in 0..reps {
        let p = m.step(&d, inputs[i % inputs.len()]);
        d = if p.vanished { m.reanchor(s0) } else { p.next };
        black_box(&p.outputs);
    }
    let per_step = t.elapsed().as_secs_f64() / reps as f64;
    let t = Instant::now();
    let rollouts = 2_000;
    let mut buf = vec![0.0; DIM];
    for r in 0..rollouts {
        let mut d = d0.clone();
        for k in 0..40 {
            let p = m.step(&d, inputs[(r + k) % inputs.len()]);
            d = if p.vanished { m.reanchor(s0) } else { p.next };
            m.expected_state_into(&d, &mut buf);
            black_box(&buf);
        }
    }
    let per_rollout = t.elapsed().as_secs_f64() / rollouts as f64;
    // The same rollout with distributions pruned to their 16 most probable states.
    let t = Instant::now();
    let mut support = 0usize;
    for r in 0..rollouts {
        let mut d = d0.clone();
        for k in 0..40 {
            let p = m.step(&d, inputs[(r + k) % inputs.len()]);
            d = if p.vanished { m.reanchor(s0) } else { p.next };
            support += d.len();
            d.prune(1e-4, 16);
            m.expected_state_into(&d, &mut buf);
            black_box(&buf);
        }
    }
    let per_pruned = t.elapsed().as_secs_f64() / rollouts as f64;
    println!(
        "parse ({} states): step {:.2} µs, 40-step rollout with expected state {:.1} µs, \
         pruned to 16 states {:.1} µs (mean support before pruning {:.1})",
        m.n_states(),
        per_step * 1e6,
        per_rollout * 1e6,
        per_pruned * 1e6,
        support as f64 / (rollouts * 40) as f64
    );
}
