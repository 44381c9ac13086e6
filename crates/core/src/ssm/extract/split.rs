//! The split step of CrySSMEx: `collect_split_data` (Algorithm 4) chooses what each state is
//! split on, and `split_cvq` (Def. 23) splits its leaf of the state quantizer (Jacobsson's CVQ,
//! Eqs. 30–32), recursively for the complete split. Our readings of the thesis's open points are
//! in the parent module's doc.
use std::collections::HashMap;

use super::omega::{Omega, Work, decode, encode};
use super::params::ExtractParams;
use crate::ssm::cvq::{Label, choose};
use crate::ssm::entropy_of_counts;
use crate::ssm::table::Ssm;

/// A split of one leaf, computed but not applied.
struct Plan {
    models: Vec<f64>,
    labels: Vec<Option<Label>>,
    /// Child (index into `models`) of each of the leaf's points.
    assign: Vec<usize>,
}

/// What one leaf is split on: its points `pts` and the classed split data `split`
/// (point, class); `labelled`: the classes are labels and the model vectors carry them.
#[derive(Clone, Copy)]
pub(super) struct SplitData<'a> {
    pub(super) pts: &'a [u32],
    pub(super) split: &'a [(u32, u64)],
    pub(super) labelled: bool,
}

/// Splits leaves of the state quantizer on one event set (Alg. 4 + Def. 23).
pub(super) struct Splitter<'a> {
    om: &'a Omega,
    params: &'a ExtractParams,
    /// Scratch: which of the leaf's points are split data (all false between calls).
    mark: Vec<bool>,
}

impl<'a> Splitter<'a> {
    pub(super) fn new(om: &'a Omega, params: &'a ExtractParams) -> Splitter<'a> {
        Splitter {
            om,
            params,
            mark: vec![false; om.labels.len()],
        }
    }

    /// Plans the split of a leaf (see [`SplitData`]). `None` when the split would leave fewer
    /// than two non-empty children.
    fn plan(&mut self, data: SplitData) -> Option<Plan> {
        let SplitData {
            pts,
            split,
            labelled,
        } = data;
        let (om, params, mark) = (self.om, self.params, &mut self.mark);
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

impl Splitter<'_> {
    /// Applies a plan to the leaf `node`; with `depth_left > 0` (complete split) children whose
    /// split data are still mixed are split again. Returns the number of states gained.
    fn apply(
        &mut self,
        work: &mut Work,
        node: usize,
        data: SplitData,
        plan: Plan,
        depth_left: usize,
    ) -> usize {
        let SplitData {
            pts,
            split,
            labelled,
        } = data;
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
                let child_data = SplitData {
                    pts: &child_pts,
                    split: &child_split,
                    labelled,
                };
                if mixed && let Some(sub) = self.plan(child_data) {
                    gained += self.apply(work, child, child_data, sub, depth_left - 1);
                }
            }
        }
        gained
    }

    /// Plans and applies a split (see [`Splitter::plan`], [`Splitter::apply`]).
    pub(super) fn split_leaf(
        &mut self,
        work: &mut Work,
        node: usize,
        data: SplitData,
        depth_left: usize,
    ) -> usize {
        match self.plan(data) {
            Some(plan) => self.apply(work, node, data, plan, depth_left),
            None => 0,
        }
    }

    /// One split round (Alg. 4 + Def. 23) over every state; returns the number of leaves split.
    pub(super) fn round(&mut self, work: &mut Work, ssm: &Ssm) -> usize {
        let (om, p) = (self.om, self.params);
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
            for &(_, x, by_output) in cands.iter().take(p.split_attempts) {
                let events = ev_of[q]
                    .iter()
                    .map(|&i| om.events[i as usize])
                    .filter(|e| x.is_none_or(|x| e.x == x));
                let gained = if by_output {
                    // Geometry first: classes by output, wildcard model vectors (Jacobsson's CVQ).
                    // Only when that leaves the outputs mixed — the symmetry problem of Fig. 26 —
                    // the labelled split of Eqs. 30–32 is used.
                    let by_y: Vec<(u32, u64)> =
                        events.clone().map(|e| (e.from, e.y as u64)).collect();
                    let data = SplitData {
                        pts: &pts_of[q],
                        split: &by_y,
                        labelled: false,
                    };
                    let geometric = self.plan(data).filter(|plan| {
                        separation(data.pts, data.split, plan) >= p.geometric_separation
                    });
                    match geometric {
                        Some(plan) => self.apply(work, node, data, plan, depth),
                        None => {
                            let by_label: Vec<(u32, u64)> = events
                                .map(|e| (e.from, encode(om.labels[e.from as usize])))
                                .collect();
                            let data = SplitData {
                                pts: &pts_of[q],
                                split: &by_label,
                                labelled: true,
                            };
                            self.split_leaf(work, node, data, depth)
                        }
                    }
                } else {
                    let by_next: Vec<(u32, u64)> = events
                        .map(|e| (e.from, work.state(e.to as usize) as u64))
                        .collect();
                    let data = SplitData {
                        pts: &pts_of[q],
                        split: &by_next,
                        labelled: false,
                    };
                    self.split_leaf(work, node, data, depth)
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
}
