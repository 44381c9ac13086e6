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
use std::collections::HashMap;
use std::time::Instant;

use super::cvq::{Cvq, Label, choose};
use super::machine::{Machine, Ssm};
use super::undi::{UndiTest, equivalence_sets_with};
use super::{Error, NO_OUTPUT, Sequence, entropy_of_counts};

/// Parameters of the main loop.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ExtractParams {
    /// Moore machine instead of Mealy (default false).
    pub moore: bool,
    /// Iterations without improvement before stopping (Def. 24; thesis: 5).
    pub tau: usize,
    /// Stop once the machine has this many states (memory cap; the split of one leaf may
    /// overshoot it, no further leaf is split once it is reached).
    pub max_states: usize,
    /// Stop after this much wall-clock time.
    pub max_seconds: f64,
    /// Stop after this many iterations.
    pub max_iterations: usize,
    /// Complete split (true) or basic split (false, the thesis's choice).
    pub complete_split: bool,
    /// Recursion depth of the complete split.
    pub max_split_depth: usize,
    /// Inputs tried per state when a split does not separate its vectors.
    pub split_attempts: usize,
    /// Apply UNDI merging (Alg. 5 lines 9–12).
    pub merge: bool,
    /// A split on output first tries plain nearest-model vectors per output class; it is kept
    /// when its routing removes at least this fraction of the output entropy of the split data,
    /// else the label-constrained split (Eqs. 30–32) is used.
    pub geometric_separation: f64,
    /// A class of split data needs at least this many vectors to get its own model vector;
    /// smaller classes join the leaf's rest. Noise (misquantized inputs and outputs) otherwise
    /// creates a state per stray label.
    pub min_class_points: usize,
    /// … and at least this fraction of the split data.
    pub min_class_fraction: f64,
    /// How the improvement measure scores the outputs (see [`Scoring`]).
    pub scoring: Scoring,
    /// Folds of [`Scoring::HeldOut`] (at most one per sequence; a single sequence is cut into
    /// this many contiguous pieces).
    pub folds: usize,
    /// What the machine's own description costs in the improvement measure.
    pub structure: StructureCost,
    /// The UNDI merge's comparison of two states.
    pub undi: UndiTest,
}

/// How the improvement measure of the main loop scores the training outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scoring {
    /// The filtering parser's log-loss on the data the machine was counted from, started and
    /// re-anchored on the training state (which the CVQ placed with the very output scored).
    #[default]
    InSample,
    /// Cross-fitted: the sequences are dealt into folds; each fold's outputs are scored by the
    /// machine counted from the other folds (the partition is shared), started and re-anchored
    /// on the state placed from y(t−1) alone — as a predictor places it — with each (q, x)
    /// distribution backed off to p(y | x) of the other folds (one pseudo-event). Mealy only;
    /// Moore machines are scored in-sample.
    HeldOut,
}

/// The model term of the improvement measure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StructureCost {
    /// ½·log2 N bits per free transition probability (transitions − observed (q, x) pairs): a
    /// deterministic group costs nothing.
    #[default]
    Bic,
    /// The BIC plus the bits naming every transition's output and next state,
    /// log2 |Y| + log2 |Q| each: a state's transitions cost what writing them down costs.
    Full,
    /// No model term (with held-out scoring, over-fitting is paid in held-out bits).
    None,
}

impl Default for ExtractParams {
    fn default() -> Self {
        ExtractParams {
            moore: false,
            tau: 5,
            max_states: 20_000,
            max_seconds: 600.0,
            max_iterations: 1_000,
            complete_split: false,
            max_split_depth: 8,
            split_attempts: 4,
            merge: true,
            geometric_separation: 0.1,
            min_class_points: 2,
            min_class_fraction: 0.02,
            scoring: Scoring::InSample,
            folds: 5,
            structure: StructureCost::Bic,
            undi: UndiTest::Support,
        }
    }
}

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

#[derive(Clone, Copy)]
struct Event {
    from: u32,
    x: u32,
    y: u32,
    to: u32,
}

/// The transition event set Ω with its state vectors ("points") and their labels.
struct Omega {
    dim: usize,
    points: Vec<f64>,
    labels: Vec<Label>,
    events: Vec<Event>,
    n_inputs: usize,
    n_outputs: usize,
    moore: bool,
    /// Event ranges of the sequences.
    seq_events: Vec<(u32, u32)>,
}

impl Omega {
    fn point(&self, p: usize) -> &[f64] {
        &self.points[p * self.dim..(p + 1) * self.dim]
    }
}

/// The state quantizer being trained and where each point currently lands.
#[derive(Clone)]
struct Work {
    cvq: Cvq,
    /// Leaf node of each point.
    terminal: Vec<u32>,
}

impl Work {
    fn state(&self, p: usize) -> u32 {
        self.cvq.state_of_leaf(self.terminal[p] as usize) as u32
    }

    fn build(&self, om: &Omega) -> Ssm {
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

    fn machine(&self, om: &Omega, ssm: Ssm) -> Result<Machine, Error> {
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

fn encode(l: Label) -> u64 {
    ((l.0 as u64) << 32) | l.1 as u64
}
fn decode(c: u64) -> Label {
    ((c >> 32) as u32, c as u32)
}

/// A split of one leaf, computed but not applied.
struct Plan {
    models: Vec<f64>,
    labels: Vec<Option<Label>>,
    /// Child (index into `models`) of each of the leaf's points.
    assign: Vec<usize>,
}

/// Plans the split of a leaf holding `pts` with the classed split data `split` (point, class);
/// `labelled`: the classes are labels and the model vectors carry them. `None` when the split
/// would leave fewer than two non-empty children.
fn plan_split(
    om: &Omega,
    mark: &mut [bool],
    pts: &[u32],
    split: &[(u32, u64)],
    labelled: bool,
    params: &ExtractParams,
) -> Option<Plan> {
    let dim = om.dim;
    // Classes too small to be more than noise join the rest (see `ExtractParams::min_class_*`).
    let mut sizes: HashMap<u64, usize> = HashMap::new();
    for &(_, c) in split {
        *sizes.entry(c).or_default() += 1;
    }
    let min = params
        .min_class_points
        .max((params.min_class_fraction * split.len() as f64).ceil() as usize);
    let mut class_ix: HashMap<u64, usize> = HashMap::new();
    let mut classes: Vec<u64> = Vec::new();
    let mut sums: Vec<f64> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    for &(p, c) in split {
        if sizes[&c] < min {
            continue;
        }
        mark[p as usize] = true;
        let k = *class_ix.entry(c).or_insert_with(|| {
            classes.push(c);
            sums.extend(std::iter::repeat_n(0.0, dim));
            counts.push(0);
            classes.len() - 1
        });
        counts[k] += 1;
        for (s, v) in sums[k * dim..(k + 1) * dim]
            .iter_mut()
            .zip(om.point(p as usize))
        {
            *s += v;
        }
    }
    let mut labels: Vec<Option<Label>> = classes
        .iter()
        .map(|&c| if labelled { Some(decode(c)) } else { None })
        .collect();
    let residual = pts.iter().filter(|&&p| !mark[p as usize]).count();
    if residual > 0 {
        let k = labels.len();
        labels.push(None);
        sums.extend(std::iter::repeat_n(0.0, dim));
        counts.push(residual);
        for &p in pts.iter().filter(|&&p| !mark[p as usize]) {
            for (s, v) in sums[k * dim..(k + 1) * dim]
                .iter_mut()
                .zip(om.point(p as usize))
            {
                *s += v;
            }
        }
    }
    for &(p, _) in split {
        mark[p as usize] = false;
    }
    if labels.len() < 2 {
        return None;
    }
    for (k, &c) in counts.iter().enumerate() {
        for s in &mut sums[k * dim..(k + 1) * dim] {
            *s /= c as f64;
        }
    }
    // Route the leaf's vectors through the candidate VQ node (Eq. 32).
    let assign: Vec<usize> = pts
        .iter()
        .map(|&p| {
            choose(
                dim,
                &sums,
                &labels,
                om.point(p as usize),
                Some(om.labels[p as usize]),
            )
        })
        .collect();
    let mut filled = vec![0usize; labels.len()];
    for &a in &assign {
        filled[a] += 1;
    }
    let keep: Vec<usize> = (0..labels.len()).filter(|&k| filled[k] > 0).collect();
    if keep.len() < 2 {
        return None;
    }
    // Dropping empty children does not change any winner: an empty child won no vector.
    let mut remap = vec![usize::MAX; labels.len()];
    let mut models = Vec::with_capacity(keep.len() * dim);
    let mut kept_labels = Vec::with_capacity(keep.len());
    for (j, &k) in keep.iter().enumerate() {
        remap[k] = j;
        models.extend_from_slice(&sums[k * dim..(k + 1) * dim]);
        kept_labels.push(labels[k]);
    }
    Some(Plan {
        models,
        labels: kept_labels,
        assign: assign.into_iter().map(|a| remap[a]).collect(),
    })
}

/// How much of the class entropy of the split data the routing of `plan` removes (0..=1):
/// 1 when every child is pure.
fn separation(pts: &[u32], split: &[(u32, u64)], plan: &Plan) -> f64 {
    let child: HashMap<u32, usize> = pts
        .iter()
        .copied()
        .zip(plan.assign.iter().copied())
        .collect();
    let mut joint: HashMap<(usize, u64), u64> = HashMap::new();
    let mut by_class: HashMap<u64, u64> = HashMap::new();
    let mut by_child: HashMap<usize, u64> = HashMap::new();
    for &(p, c) in split {
        let k = child[&p];
        *joint.entry((k, c)).or_default() += 1;
        *by_class.entry(c).or_default() += 1;
        *by_child.entry(k).or_default() += 1;
    }
    // Sorted counts: the sums must not depend on the hash order (same input, same bytes out).
    let sorted = |v: Vec<u64>| {
        let mut v = v;
        v.sort_unstable();
        v
    };
    let h_class = entropy_of_counts(sorted(by_class.into_values().collect()).into_iter());
    if h_class <= 0.0 {
        return 1.0;
    }
    // H(class | child) = H(child, class) − H(child).
    let h_cond = entropy_of_counts(sorted(joint.into_values().collect()).into_iter())
        - entropy_of_counts(sorted(by_child.into_values().collect()).into_iter());
    (1.0 - h_cond / h_class).clamp(0.0, 1.0)
}

#[allow(clippy::too_many_arguments)]
/// Applies a plan to the leaf `node`; with `depth_left > 0` (complete split) children whose
/// split data are still mixed are split again. Returns the number of states gained.
fn apply_split(
    om: &Omega,
    work: &mut Work,
    mark: &mut [bool],
    node: usize,
    pts: &[u32],
    split: &[(u32, u64)],
    labelled: bool,
    plan: Plan,
    params: &ExtractParams,
    depth_left: usize,
) -> usize {
    let children = work.cvq.split(node, plan.models, plan.labels);
    let mut gained = children.len() - 1;
    for (&p, &a) in pts.iter().zip(&plan.assign) {
        work.terminal[p as usize] = children[a] as u32;
    }
    if depth_left > 0 {
        let split_class: HashMap<u32, u64> = split.iter().copied().collect();
        for (j, &child) in children.iter().enumerate() {
            let child_pts: Vec<u32> = pts
                .iter()
                .zip(&plan.assign)
                .filter(|&(_, &a)| a == j)
                .map(|(&p, _)| p)
                .collect();
            let child_split: Vec<(u32, u64)> = child_pts
                .iter()
                .filter_map(|p| split_class.get(p).map(|&c| (*p, c)))
                .collect();
            let mixed = child_split.iter().any(|&(_, c)| c != child_split[0].1);
            if mixed
                && let Some(sub) = plan_split(om, mark, &child_pts, &child_split, labelled, params)
            {
                gained += apply_split(
                    om,
                    work,
                    mark,
                    child,
                    &child_pts,
                    &child_split,
                    labelled,
                    sub,
                    params,
                    depth_left - 1,
                );
            }
        }
    }
    gained
}

/// Plans and applies a split (see [`plan_split`], [`apply_split`]).
#[allow(clippy::too_many_arguments)]
fn split_leaf(
    om: &Omega,
    work: &mut Work,
    mark: &mut [bool],
    node: usize,
    pts: &[u32],
    split: &[(u32, u64)],
    labelled: bool,
    params: &ExtractParams,
    depth_left: usize,
) -> usize {
    match plan_split(om, mark, pts, split, labelled, params) {
        Some(plan) => apply_split(
            om, work, mark, node, pts, split, labelled, plan, params, depth_left,
        ),
        None => 0,
    }
}

/// One split round (Alg. 4 + Def. 23) over every state; returns the number of leaves split.
fn split_round(
    om: &Omega,
    work: &mut Work,
    ssm: &Ssm,
    p: &ExtractParams,
    mark: &mut [bool],
) -> usize {
    let n = ssm.n_states();
    // Points per state, and events per (state, input), by counting sort.
    let mut pts_of: Vec<Vec<u32>> = vec![Vec::new(); n];
    for pt in 0..om.labels.len() {
        pts_of[work.state(pt) as usize].push(pt as u32);
    }
    let mut ev_of: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (i, e) in om.events.iter().enumerate() {
        ev_of[work.state(e.from as usize) as usize].push(i as u32);
    }
    let mut splits = 0;
    let mut n_states = n;
    for q in 0..n {
        if n_states >= p.max_states {
            break;
        }
        let groups = ssm.groups_of(q);
        // Candidate (input, by-output) pairs, most entropic first (Alg. 4 lines 9–16).
        let mut cands: Vec<(f64, Option<u32>, bool)> = Vec::new();
        if om.moore {
            if groups.first().is_some_and(|g| g.h_y > 0.0) {
                cands.push((groups[0].h_y, None, true));
            }
        } else {
            let mut by_y: Vec<(f64, Option<u32>, bool)> = groups
                .iter()
                .filter(|g| g.h_y > 0.0)
                .map(|g| (g.h_y, Some(g.x), true))
                .collect();
            by_y.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            cands.extend(by_y);
        }
        let mut by_q: Vec<(f64, Option<u32>, bool)> = groups
            .iter()
            .filter(|g| g.h_q > 0.0)
            .map(|g| (g.h_q, Some(g.x), false))
            .collect();
        by_q.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        cands.extend(by_q);
        let node = work.cvq.leaf_node(q);
        let depth = if p.complete_split {
            p.max_split_depth
        } else {
            0
        };
        for &(_, x, by_output) in cands.iter().take(p.split_attempts.max(1)) {
            let events = ev_of[q]
                .iter()
                .map(|&i| om.events[i as usize])
                .filter(|e| x.is_none_or(|x| e.x == x));
            let gained = if by_output {
                // Geometry first: classes by output, wildcard model vectors (Jacobsson's CVQ).
                // Only when that leaves the outputs mixed — the symmetry problem of Fig. 26 —
                // the labelled split of Eqs. 30–32 is used.
                let by_y: Vec<(u32, u64)> = events.clone().map(|e| (e.from, e.y as u64)).collect();
                let geometric = plan_split(om, mark, &pts_of[q], &by_y, false, p)
                    .filter(|plan| separation(&pts_of[q], &by_y, plan) >= p.geometric_separation);
                match geometric {
                    Some(plan) => apply_split(
                        om, work, mark, node, &pts_of[q], &by_y, false, plan, p, depth,
                    ),
                    None => {
                        let by_label: Vec<(u32, u64)> = events
                            .map(|e| (e.from, encode(om.labels[e.from as usize])))
                            .collect();
                        split_leaf(om, work, mark, node, &pts_of[q], &by_label, true, p, depth)
                    }
                }
            } else {
                let by_next: Vec<(u32, u64)> = events
                    .map(|e| (e.from, work.state(e.to as usize) as u64))
                    .collect();
                split_leaf(om, work, mark, node, &pts_of[q], &by_next, false, p, depth)
            };
            if gained > 0 {
                splits += 1;
                n_states += gained;
                break;
            }
        }
    }
    work.cvq.renumber();
    splits
}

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
fn score(om: &Omega, work: &Work, ssm: &Ssm, p: &ExtractParams) -> f64 {
    let data = match p.scoring {
        Scoring::HeldOut if !om.moore => held_out_bits(om, work, ssm, p.folds),
        _ => in_sample_bits(om, work, ssm),
    };
    data + structure_bits(om, ssm, p.structure)
}

/// The model term of [`score`] (see [`StructureCost`]).
fn structure_bits(om: &Omega, ssm: &Ssm, cost: StructureCost) -> f64 {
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
fn fold_pieces(om: &Omega, folds: usize) -> Vec<(u32, u32)> {
    if om.seq_events.len() >= 2 {
        return om.seq_events.clone();
    }
    let (a, b) = om.seq_events[0];
    let k = folds.max(2) as u32;
    let len = b - a;
    (0..k)
        .map(|i| (a + len * i / k, a + len * (i + 1) / k))
        .filter(|(x, y)| y > x)
        .collect()
}

/// Held-out bits of the training outputs (see [`Scoring::HeldOut`]).
fn held_out_bits(om: &Omega, work: &Work, full: &Ssm, folds: usize) -> f64 {
    let pieces = fold_pieces(om, folds);
    let k = folds.max(2).min(pieces.len());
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

fn build_omega(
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
    if p.max_states == 0 {
        return Err(Error::BadParam {
            name: "max_states",
            message: "must be at least 1".into(),
        });
    }
    let om = build_omega(seqs, state_dim, n_inputs, n_outputs, p.moore)?;
    let mut work = Work {
        cvq: Cvq::new(state_dim),
        terminal: vec![0; om.labels.len()],
    };
    let mut mark = vec![false; om.labels.len()];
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
        let splits = split_round(&om, &mut work, &ssm, p, &mut mark);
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

#[cfg(test)]
mod tests {
    use super::*;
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
            let mut mark = vec![false; 6];
            let gained = split_leaf(
                &om,
                &mut w,
                &mut mark,
                0,
                &pts,
                &split,
                false,
                &tiny(),
                depth,
            );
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
        let mut mark = vec![false; 4];
        assert_eq!(
            split_leaf(&om, &mut w, &mut mark, 0, &pts, &split, false, &tiny(), 8),
            0
        );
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
}
