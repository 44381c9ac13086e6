//! UNDI-equivalence sets (`generate_UNDI_equivalence_sets`, thesis §5.3, Jacobsson 2006).
//!
//! Two states are *decisively inequivalent* when some input symbol observed in both leads to
//! outputs or next states that tell them apart. Jacobsson lets only deterministic transitions
//! decide; our reading, needed for the noisy state spaces of the thesis, lets a stochastic
//! transition decide by its *support*: on a shared input the two states must have the same set
//! of possible outputs and their possible next states must fall in the same set of classes.
//! Noise-split halves of one true state then merge again (their predecessors reach both halves
//! alike), while states that differ only through stochastic transitions stay apart; with
//! deterministic transitions this is exactly Jacobsson's rule. Unobserved inputs decide
//! nothing (closed world, substochastic machines).
//!
//! "Not decisively inequivalent" is not transitive when inputs are missing (a state with few
//! observed inputs can be compatible with two states that are inequivalent to each other), so
//! the sets are built by partition refinement with first-fit grouping, our reading of
//! "universally": start from one block; in every round, each block is re-grouped so that all
//! members of a group agree on every input they share (same output support, same next-block
//! support w.r.t. the previous round), each state joining the first compatible group of its
//! block (states with more observed inputs first, so that sparse ones join a well-defined
//! group); repeat until no block splits. Identical signatures are matched by hashing; other
//! states scan the groups of their block, so a round costs O(Σ transitions · groups tried),
//! and the number of rounds is that of Moore's minimisation — no all-pairs loop.
//!
//! States with no observed transition (ends of sequences) are left alone. In Moore machines
//! the output support of the state itself is compared too (it does not depend on the input).
//!
//! [`UndiTest::Hoeffding`] replaces the support comparison by ALERGIA's statistical test
//! (Carrasco & Oncina 1994): on a shared input with n₁ and n₂ events, two states (or a state and
//! the pooled counts of a group) are compatible when every outcome ⟨y, next block⟩ has
//! |c₁/n₁ − c₂/n₂| < √(½·ln(2/α))·(1/√n₁ + 1/√n₂) (Hoeffding's bound). One stray event then no
//! longer blocks a merge, and opposite distributions on the same support no longer merge once
//! the counts tell them apart. First-fit grouping inside blocks is kept, so the rounds still
//! only refine and terminate.
use std::collections::HashMap;

use super::table::Ssm;

/// One observed input of a state: (x, output support, next-state support), supports sorted.
type Entry = (u32, Vec<u32>, Vec<u32>);
/// A group's merged map x → (output support, next-block support).
type GroupMap = HashMap<u32, (Vec<u32>, Vec<u32>)>;

/// The observed transitions of each state with their supports.
fn entries(ssm: &Ssm) -> Vec<Vec<Entry>> {
    (0..ssm.n_states())
        .map(|q| {
            // Moore: the output belongs to the state, so it is compared whatever the inputs.
            let moore_output = ssm.is_moore() && !ssm.state_outputs(q).is_empty();
            let own: Option<Entry> = moore_output.then(|| {
                (
                    u32::MAX,
                    ssm.state_outputs(q).iter().map(|o| o.y).collect(),
                    vec![],
                )
            });
            own.into_iter()
                .chain(ssm.groups_of(q).iter().map(|g| {
                    let edges = ssm.edges_of(g);
                    let mut ys: Vec<u32> = if ssm.is_moore() {
                        ssm.state_outputs(q).iter().map(|o| o.y).collect()
                    } else {
                        edges.iter().map(|e| e.y).collect()
                    };
                    ys.sort_unstable();
                    ys.dedup();
                    let mut ns: Vec<u32> = edges.iter().map(|e| e.next).collect();
                    ns.sort_unstable();
                    ns.dedup();
                    (g.x, ys, ns)
                }))
                .collect()
        })
        .collect()
}

/// How two states' transitions on a shared input are compared.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "test")]
pub enum UndiTest {
    /// Same output support and next-block support (Jacobsson's rule, extended to supports).
    #[default]
    Support,
    /// ALERGIA's Hoeffding bound at significance `alpha` on every outcome's frequency.
    Hoeffding { alpha: f64 },
}

/// Per state: per observed input x (Moore: plus u32::MAX for the state's own outputs), the
/// event count and the (y, next state, count) outcomes.
type CountEntry = (u32, u64, Vec<(u32, u32, u64)>);

fn count_entries(ssm: &Ssm) -> Vec<Vec<CountEntry>> {
    (0..ssm.n_states())
        .map(|q| {
            let mut v: Vec<CountEntry> = Vec::new();
            if ssm.is_moore() && !ssm.state_outputs(q).is_empty() {
                let outs: Vec<(u32, u32, u64)> = ssm
                    .state_outputs(q)
                    .iter()
                    .map(|o| (o.y, 0, o.count))
                    .collect();
                v.push((u32::MAX, outs.iter().map(|o| o.2).sum(), outs));
            }
            for g in ssm.groups_of(q) {
                let edges = ssm.edges_of(g);
                let outs: Vec<(u32, u32, u64)> = edges
                    .iter()
                    .map(|e| (if ssm.is_moore() { 0 } else { e.y }, e.next, e.count))
                    .collect();
                v.push((g.x, outs.iter().map(|o| o.2).sum(), outs));
            }
            v
        })
        .collect()
}

/// Outcome counts of one input, keyed by (y, next block).
type Outcomes = HashMap<(u32, u32), u64>;

fn hoeffding_compatible(a: &(u64, Outcomes), b: &(u64, Outcomes), alpha: f64) -> bool {
    let (n1, n2) = (a.0 as f64, b.0 as f64);
    if n1 == 0.0 || n2 == 0.0 {
        return true;
    }
    let bound = (0.5 * (2.0 / alpha).ln()).sqrt() * (1.0 / n1.sqrt() + 1.0 / n2.sqrt());
    let f = |m: &Outcomes, k: &(u32, u32), n: f64| m.get(k).copied().unwrap_or(0) as f64 / n;
    a.1.keys()
        .chain(b.1.keys())
        .all(|k| (f(&a.1, k, n1) - f(&b.1, k, n2)).abs() < bound)
}

/// [`equivalence_sets`] with the Hoeffding test (see the module doc): each state joins the
/// first group of its block whose pooled counts pass the test on every shared input.
fn hoeffding_sets(ssm: &Ssm, alpha: f64) -> Vec<Vec<usize>> {
    let n = ssm.n_states();
    let entries = count_entries(ssm);
    let mut order: Vec<usize> = (0..n).collect();
    // Best-estimated states first: groups form around reliable counts.
    let events = |q: usize| entries[q].iter().map(|e| e.1).sum::<u64>();
    order.sort_by_key(|&q| (std::cmp::Reverse(events(q)), q));
    let mut block = vec![0u32; n];
    let mut n_blocks = 1usize;
    loop {
        let mut group_of = vec![0u32; n];
        let mut pooled: Vec<HashMap<u32, (u64, Outcomes)>> = Vec::new();
        let mut by_block: Vec<Vec<u32>> = vec![Vec::new(); n_blocks];
        for &q in &order {
            let b = block[q];
            if entries[q].is_empty() {
                group_of[q] = pooled.len() as u32;
                pooled.push(HashMap::new());
                continue;
            }
            let sig: Vec<(u32, (u64, Outcomes))> = entries[q]
                .iter()
                .map(|(x, cnt, outs)| {
                    let mut m: Outcomes = HashMap::new();
                    for &(y, next, c) in outs {
                        let nb = if *x == u32::MAX {
                            0
                        } else {
                            block[next as usize]
                        };
                        *m.entry((y, nb)).or_insert(0) += c;
                    }
                    (*x, (*cnt, m))
                })
                .collect();
            let found = by_block[b as usize].iter().copied().find(|&g| {
                let m = &pooled[g as usize];
                sig.iter()
                    .all(|(x, e)| m.get(x).is_none_or(|pe| hoeffding_compatible(pe, e, alpha)))
            });
            let g = match found {
                Some(g) => g,
                None => {
                    let g = pooled.len() as u32;
                    pooled.push(HashMap::new());
                    by_block[b as usize].push(g);
                    g
                }
            };
            let m = &mut pooled[g as usize];
            for (x, (cnt, outs)) in sig {
                let pe = m.entry(x).or_insert_with(|| (0, HashMap::new()));
                pe.0 += cnt;
                for (k, c) in outs {
                    *pe.1.entry(k).or_insert(0) += c;
                }
            }
            group_of[q] = g;
        }
        let stable = pooled.len() == n_blocks;
        block = group_of;
        n_blocks = pooled.len();
        if stable {
            break;
        }
    }
    block_sets(&block, n_blocks)
}

/// The UNDI-equivalence sets under the chosen test.
pub fn equivalence_sets_with(ssm: &Ssm, test: UndiTest) -> Vec<Vec<usize>> {
    match test {
        UndiTest::Support => equivalence_sets(ssm),
        UndiTest::Hoeffding { alpha } => hoeffding_sets(ssm, alpha),
    }
}

/// The UNDI-equivalence sets of the machine: a partition of its states, each set sorted, sets
/// ordered by their smallest state.
pub fn equivalence_sets(ssm: &Ssm) -> Vec<Vec<usize>> {
    let n = ssm.n_states();
    let entries = entries(ssm);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&q| (std::cmp::Reverse(entries[q].len()), q));
    let mut block = vec![0u32; n];
    let mut n_blocks = 1usize;
    loop {
        let mut group_of = vec![0u32; n];
        // Per group: its merged map x → (output support, next-block support).
        let mut maps: Vec<GroupMap> = Vec::new();
        let mut by_block: Vec<Vec<u32>> = vec![Vec::new(); n_blocks];
        let mut exact: HashMap<(u32, Vec<Entry>), u32> = HashMap::new();
        for &q in &order {
            let b = block[q];
            if entries[q].is_empty() {
                group_of[q] = maps.len() as u32;
                maps.push(HashMap::new());
                continue;
            }
            let sig: Vec<Entry> = entries[q]
                .iter()
                .map(|(x, ys, ns)| {
                    let mut bs: Vec<u32> = ns.iter().map(|&s| block[s as usize]).collect();
                    bs.sort_unstable();
                    bs.dedup();
                    (*x, ys.clone(), bs)
                })
                .collect();
            let key = (b, sig);
            if let Some(&g) = exact.get(&key) {
                group_of[q] = g;
                continue;
            }
            let sig = key.1;
            let found = by_block[b as usize].iter().copied().find(|&g| {
                let m = &maps[g as usize];
                sig.iter()
                    .all(|(x, ys, bs)| m.get(x).is_none_or(|(gy, gb)| gy == ys && gb == bs))
            });
            let g = match found {
                Some(g) => g,
                None => {
                    let g = maps.len() as u32;
                    maps.push(HashMap::new());
                    by_block[b as usize].push(g);
                    g
                }
            };
            let m = &mut maps[g as usize];
            for (x, ys, bs) in &sig {
                m.entry(*x).or_insert_with(|| (ys.clone(), bs.clone()));
            }
            exact.insert((b, sig), g);
            group_of[q] = g;
        }
        let stable = maps.len() == n_blocks;
        block = group_of;
        n_blocks = maps.len();
        if stable {
            break;
        }
    }
    block_sets(&block, n_blocks)
}

/// The states of each block, as sets ordered by their first state.
fn block_sets(block: &[u32], n_blocks: usize) -> Vec<Vec<usize>> {
    let mut sets: Vec<Vec<usize>> = vec![Vec::new(); n_blocks];
    for (q, &b) in block.iter().enumerate() {
        sets[b as usize].push(q);
    }
    sets.retain(|s| !s.is_empty());
    sets.sort_by_key(|s| s[0]);
    sets
}

#[cfg(test)]
mod tests {
    use super::*;

    fn machine(n: usize, ev: &[[u32; 4]]) -> Ssm {
        let mut e = ev.to_vec();
        Ssm::from_events(n, 3, 3, false, &mut e)
    }

    #[test]
    fn duplicated_parity_states_merge() {
        // Parity over input {0,1}, output = parity after the input; states 0,2 are "even",
        // 1,3 are "odd" copies.
        let ev = [
            [0, 0, 0, 2],
            [0, 1, 1, 1],
            [2, 0, 0, 0],
            [2, 1, 1, 3],
            [1, 0, 1, 3],
            [1, 1, 0, 0],
            [3, 0, 1, 1],
            [3, 1, 0, 2],
        ];
        let sets = equivalence_sets(&machine(4, &ev));
        assert_eq!(sets, vec![vec![0, 2], vec![1, 3]]);
    }

    #[test]
    fn inequivalence_propagates_through_next_states() {
        // 0 and 1 both go on x0 with output 0 to 2 and 3 respectively; 2 and 3 differ in output
        // on x1, so 0 and 1 are decisively inequivalent too.
        let ev = [[0, 0, 0, 2], [1, 0, 0, 3], [2, 1, 0, 2], [3, 1, 1, 3]];
        let sets = equivalence_sets(&machine(4, &ev));
        let set_of = |q: usize| sets.iter().position(|s| s.contains(&q)).unwrap();
        assert_ne!(set_of(2), set_of(3));
        assert_ne!(set_of(0), set_of(1));
        // 0 and 2 share no input: nothing decides between them.
        assert_eq!(set_of(0), set_of(2));
    }

    #[test]
    fn equal_supports_decide_nothing() {
        // 0 and 1 share x0 (same output, same next) and on x1 they have the same supports
        // with different probabilities: not decisively inequivalent.
        let ev = [
            [0, 0, 0, 2],
            [1, 0, 0, 2],
            [0, 1, 0, 2],
            [0, 1, 1, 2],
            [0, 1, 1, 2],
            [1, 1, 0, 2],
            [1, 1, 0, 2],
            [1, 1, 1, 2],
            [2, 0, 2, 2],
        ];
        let sets = equivalence_sets(&machine(3, &ev));
        assert_eq!(sets, vec![vec![0, 1], vec![2]]);
    }

    #[test]
    fn different_supports_are_decisive() {
        // 0 on x0 reaches {1, 2}, 3 on x0 reaches {1, 4}; 2 and 4 differ in output.
        let ev = [
            [0, 0, 0, 1],
            [0, 0, 0, 2],
            [3, 0, 0, 1],
            [3, 0, 0, 4],
            [1, 1, 0, 1],
            [2, 1, 1, 2],
            [4, 1, 2, 4],
        ];
        let sets = equivalence_sets(&machine(5, &ev));
        let set_of = |q: usize| sets.iter().position(|s| s.contains(&q)).unwrap();
        assert_ne!(set_of(0), set_of(3));
        assert_ne!(set_of(2), set_of(4));
    }

    #[test]
    fn moore_states_with_different_outputs_never_merge() {
        // 0 only sees x0, 1 only sees x1: Mealy merges them, Moore keeps them apart because
        // their own outputs differ.
        let ev = [[0, 0, 0, 1], [1, 1, 1, 0]];
        let mut e = ev.to_vec();
        let mealy = Ssm::from_events(2, 2, 2, false, &mut e);
        assert_eq!(equivalence_sets(&mealy), vec![vec![0, 1]]);
        let moore = Ssm::from_events(2, 2, 2, true, &mut e);
        assert_eq!(equivalence_sets(&moore), vec![vec![0], vec![1]]);
    }

    fn hoeffding(ssm: &Ssm) -> Vec<Vec<usize>> {
        equivalence_sets_with(ssm, UndiTest::Hoeffding { alpha: 0.05 })
    }

    /// `n` copies of each event.
    fn repeat(ev: &[([u32; 4], usize)]) -> Vec<[u32; 4]> {
        ev.iter()
            .flat_map(|&(e, n)| std::iter::repeat_n(e, n))
            .collect()
    }

    #[test]
    fn hoeffding_merges_despite_a_stray_event() {
        // 0 and 1 both go x0 → y0 → 2, 50 times; 1 once more gives y1 (a misquantized
        // output). The support rule keeps them apart, the test merges them.
        let ev = repeat(&[
            ([0, 0, 0, 2], 50),
            ([1, 0, 0, 2], 50),
            ([1, 0, 1, 2], 1),
            ([2, 0, 2, 2], 10),
        ]);
        let m = machine(3, &ev);
        assert_eq!(equivalence_sets(&m).len(), 3);
        assert_eq!(hoeffding(&m), vec![vec![0, 1], vec![2]]);
    }

    #[test]
    fn hoeffding_keeps_opposite_distributions_on_one_support_apart() {
        // Same support {y0, y1} on x0, but 90/10 against 10/90: the support rule merges them.
        let ev = repeat(&[
            ([0, 0, 0, 2], 90),
            ([0, 0, 1, 2], 10),
            ([1, 0, 0, 2], 10),
            ([1, 0, 1, 2], 90),
            ([2, 0, 2, 2], 10),
        ]);
        let m = machine(3, &ev);
        assert_eq!(equivalence_sets(&m), vec![vec![0, 1], vec![2]]);
        assert_eq!(hoeffding(&m), vec![vec![0], vec![1], vec![2]]);
        // With three events each, even disjoint outputs cannot be told apart (ALERGIA's price:
        // it needs counts).
        let few = repeat(&[([0, 0, 0, 2], 3), ([1, 0, 1, 2], 3), ([2, 0, 2, 2], 3)]);
        assert_eq!(hoeffding(&machine(3, &few)), vec![vec![0, 1, 2]]);
    }

    #[test]
    fn sparse_state_is_not_merged_with_two_inequivalent_ones() {
        // 0: x0→y0, x1→y0. 1: x0→y1. 2: x1→y0 only: compatible with 0, inequivalent to nothing
        // on x0; it must end with 0, never with both.
        let ev = [[0, 0, 0, 0], [0, 1, 0, 0], [1, 0, 1, 1], [2, 1, 0, 0]];
        let sets = equivalence_sets(&machine(3, &ev));
        assert_eq!(sets, vec![vec![0, 2], vec![1]]);
    }
}
