//! The crystalline vector quantizer (CVQ) of the state space: Defs. 19–23, Eqs. 30–32.
//!
//! A CVQ graph holds leaf nodes (the states, numbered 0..|Q|), VQ nodes (model vectors, each
//! with an optional label and one child) and merged nodes (a link to the node of the group
//! they were merged into, `merge_cvq`). Nodes live in one arena; the root is node 0.
//!
//! Labels (our reading of Eqs. 30–32 with DESIGN §4): a label is the pair ⟨y(t−1), y(t)⟩ of
//! output symbols around the state vector s(t). A model vector with label `Some(l)` only wins
//! for vectors whose label is `l`; `None` is a wildcard that competes for every vector (used
//! for splits on the next state and for the "rest" of a split leaf, see `extract`). The winner
//! of a VQ node is the nearest matching model vector, falling back to the nearest model vector
//! of any label when none matches (DESIGN §4). Querying with no label (`None`) is the plain
//! nearest-model descent used to place the initial state when parsing.
//!
//! Splitting a leaf replaces it *in place* by a VQ node, so merged nodes that link to it route
//! through the new VQ node — a merged group is split as one state.
use serde::{Deserialize, Serialize};

/// ⟨y(t−1), y(t)⟩; [`super::NO_OUTPUT`] where the sequence has no such output.
pub type Label = (u32, u32);

/// A CVQ node (Defs. 20–22).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Node {
    /// A state of the machine.
    Leaf { id: usize },
    /// Model vectors (row-major, `labels.len() * dim`), their labels and children.
    Vq {
        models: Vec<f64>,
        labels: Vec<Option<Label>>,
        children: Vec<usize>,
    },
    /// Merged into the group whose node is `group`.
    Merged { group: usize },
}

/// The CVQ graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cvq {
    dim: usize,
    nodes: Vec<Node>,
    /// State id → its leaf node.
    leaf_nodes: Vec<usize>,
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Eq. 32 with the DESIGN §4 fallback: the index of the winning model vector.
pub(crate) fn choose(
    dim: usize,
    models: &[f64],
    labels: &[Option<Label>],
    s: &[f64],
    label: Option<Label>,
) -> usize {
    let mut best_any = (f64::INFINITY, 0usize);
    let mut best_match = (f64::INFINITY, usize::MAX);
    for (i, l) in labels.iter().enumerate() {
        let d = dist2(s, &models[i * dim..(i + 1) * dim]);
        if d < best_any.0 {
            best_any = (d, i);
        }
        let matches = match (l, label) {
            (None, _) | (_, None) => true,
            (Some(a), Some(b)) => *a == b,
        };
        if matches && d < best_match.0 {
            best_match = (d, i);
        }
    }
    if best_match.1 != usize::MAX {
        best_match.1
    } else {
        best_any.1
    }
}

impl Cvq {
    /// One leaf: the single state of ssm⁰ (Alg. 5 line 3).
    pub fn new(dim: usize) -> Cvq {
        Cvq {
            dim,
            nodes: vec![Node::Leaf { id: 0 }],
            leaf_nodes: vec![0],
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn n_states(&self) -> usize {
        self.leaf_nodes.len()
    }
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }
    /// The leaf node of state q.
    pub fn leaf_node(&self, q: usize) -> usize {
        self.leaf_nodes[q]
    }
    /// The state of a leaf node (panics on other nodes: internal use with terminals only).
    pub(crate) fn state_of_leaf(&self, node: usize) -> usize {
        match self.nodes[node] {
            Node::Leaf { id } => id,
            _ => unreachable!("terminal nodes are leaves"),
        }
    }

    /// Λ_cvq (Eqs. 30–31): the state of vector `s` with label `label` (`None`: unconstrained).
    pub fn winner(&self, s: &[f64], label: Option<Label>) -> usize {
        self.state_of_leaf(self.terminal(0, s, label))
    }

    /// The state of vector `s` when only the output *before* it, y(t−1), is known: the winner of
    /// each VQ node is the nearest model vector whose label starts with `prev` (or carries no
    /// label), falling back to the nearest of any label. This is how a predictor places an
    /// observed state: the motion that led into it is known, the next one is what it predicts.
    pub fn winner_after(&self, s: &[f64], prev: u32) -> usize {
        let mut n = 0;
        loop {
            match &self.nodes[n] {
                Node::Leaf { id } => return *id,
                Node::Merged { group } => n = *group,
                Node::Vq {
                    models,
                    labels,
                    children,
                } => {
                    let mut best_any = (f64::INFINITY, 0usize);
                    let mut best_match = (f64::INFINITY, usize::MAX);
                    for (i, l) in labels.iter().enumerate() {
                        let d = dist2(s, &models[i * self.dim..(i + 1) * self.dim]);
                        if d < best_any.0 {
                            best_any = (d, i);
                        }
                        if l.is_none_or(|l| l.0 == prev) && d < best_match.0 {
                            best_match = (d, i);
                        }
                    }
                    let w = if best_match.1 != usize::MAX {
                        best_match.1
                    } else {
                        best_any.1
                    };
                    n = children[w];
                }
            }
        }
    }

    /// The leaf node reached from `from` (Eq. 31), following merged links.
    pub fn terminal(&self, from: usize, s: &[f64], label: Option<Label>) -> usize {
        let mut n = from;
        loop {
            match &self.nodes[n] {
                Node::Leaf { .. } => return n,
                Node::Merged { group } => n = *group,
                Node::Vq {
                    models,
                    labels,
                    children,
                } => n = children[choose(self.dim, models, labels, s, label)],
            }
        }
    }

    /// Replaces the leaf `node` by a VQ node with the given model vectors and labels, each with a
    /// new leaf child; returns the children. Leaf ids are stale until [`Cvq::renumber`].
    pub(crate) fn split(
        &mut self,
        node: usize,
        models: Vec<f64>,
        labels: Vec<Option<Label>>,
    ) -> Vec<usize> {
        debug_assert!(matches!(self.nodes[node], Node::Leaf { .. }));
        debug_assert_eq!(models.len(), labels.len() * self.dim);
        let first = self.nodes.len();
        let children: Vec<usize> = (first..first + labels.len()).collect();
        for _ in 0..labels.len() {
            self.nodes.push(Node::Leaf { id: usize::MAX });
        }
        self.nodes[node] = Node::Vq {
            models,
            labels,
            children: children.clone(),
        };
        children
    }

    /// `merge_cvq`: each group of states (ids) becomes one state, whose node is the first
    /// member's; the other members' leaves become merged nodes linking to it. Call
    /// [`Cvq::renumber`] afterwards. Returns, per old state, the leaf node it now resolves to.
    pub(crate) fn merge(&mut self, groups: &[Vec<usize>]) -> Vec<usize> {
        let mut resolve = self.leaf_nodes.clone();
        for g in groups {
            let Some(&first) = g.first() else { continue };
            let rep = self.leaf_nodes[first];
            for &q in &g[1..] {
                let n = self.leaf_nodes[q];
                self.nodes[n] = Node::Merged { group: rep };
                resolve[q] = rep;
            }
        }
        resolve
    }

    /// Numbers the leaves 0.. in node order (Def. 23: "re-enumerated after all splits").
    pub(crate) fn renumber(&mut self) {
        self.leaf_nodes.clear();
        for (i, n) in self.nodes.iter_mut().enumerate() {
            if let Node::Leaf { id } = n {
                *id = self.leaf_nodes.len();
                self.leaf_nodes.push(i);
            }
        }
    }

    /// Checks a CVQ read from a file: links in range, model sizes, leaf numbering, and no cycle
    /// (every descent must end at a leaf).
    pub fn check(&self) -> Result<(), String> {
        let n = self.nodes.len();
        let mut leaves = 0;
        for (i, node) in self.nodes.iter().enumerate() {
            match node {
                Node::Leaf { id } => {
                    if self.leaf_nodes.get(*id) != Some(&i) {
                        return Err(format!("leaf node {i} has id {id} out of order"));
                    }
                    leaves += 1;
                }
                Node::Merged { group } if *group >= n => {
                    return Err(format!("merged node {i} links to missing node {group}"));
                }
                Node::Merged { .. } => {}
                Node::Vq {
                    models,
                    labels,
                    children,
                } => {
                    if labels.is_empty()
                        || children.len() != labels.len()
                        || models.len() != labels.len() * self.dim
                    {
                        return Err(format!("VQ node {i} has inconsistent sizes"));
                    }
                    if children.iter().any(|&c| c >= n) {
                        return Err(format!("VQ node {i} has a missing child"));
                    }
                    if models.iter().any(|v| !v.is_finite()) {
                        return Err(format!("VQ node {i} has a non-finite model vector"));
                    }
                }
            }
        }
        if leaves != self.leaf_nodes.len() {
            return Err("leaf table does not match the leaves".into());
        }
        // Acyclic: depth-first colouring over child and merge links.
        let mut state = vec![0u8; n];
        let mut stack = vec![(0usize, false)];
        while let Some((v, done)) = stack.pop() {
            if done {
                state[v] = 2;
                continue;
            }
            if state[v] == 2 {
                continue;
            }
            if state[v] == 1 {
                return Err(format!("cycle through node {v}"));
            }
            state[v] = 1;
            stack.push((v, true));
            let next: Vec<usize> = match &self.nodes[v] {
                Node::Leaf { .. } => vec![],
                Node::Merged { group } => vec![*group],
                Node::Vq { children, .. } => children.clone(),
            };
            for c in next {
                if state[c] == 1 {
                    return Err(format!("cycle through node {c}"));
                }
                if state[c] == 0 {
                    stack.push((c, false));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_constrained_winner_with_fallback() {
        let models = [0.0, 0.0, 0.1, 0.0, 5.0, 5.0];
        let labels = [Some((0, 1)), Some((2, 3)), None];
        // Label (2,3) wins though model 0 is nearer.
        assert_eq!(choose(2, &models, &labels, &[0.0, 0.0], Some((2, 3))), 1);
        // Label (0,1): model 0.
        assert_eq!(choose(2, &models, &labels, &[0.09, 0.0], Some((0, 1))), 0);
        // Unknown label: only the wildcard matches, far as it is.
        assert_eq!(choose(2, &models, &labels, &[0.0, 0.0], Some((9, 9))), 2);
        // Unconstrained: nearest.
        assert_eq!(choose(2, &models, &labels, &[0.09, 0.0], None), 1);
        // No match and no wildcard: nearest of any label.
        let labels2 = [Some((0, 1)), Some((2, 3))];
        assert_eq!(
            choose(2, &models[..4], &labels2, &[0.09, 0.0], Some((7, 7))),
            1
        );
    }

    #[test]
    fn routing_goes_through_merged_nodes() {
        let mut c = Cvq::new(1);
        let kids = c.split(0, vec![0.0, 10.0, 20.0], vec![None, None, None]);
        c.renumber();
        assert_eq!(c.n_states(), 3);
        assert_eq!(c.winner(&[9.0], None), 1);
        // Merge states 0 and 2: the leaf of 2 links to the leaf of 0.
        c.merge(&[vec![0, 2]]);
        c.renumber();
        assert_eq!(c.n_states(), 2);
        assert_eq!(c.winner(&[19.0], None), c.winner(&[1.0], None));
        assert_ne!(c.winner(&[19.0], None), c.winner(&[10.0], None));
        // Splitting the merged group's node splits the group: vectors arriving through the
        // merged link are routed by the new VQ node.
        let rep = kids[0];
        c.split(rep, vec![0.0, 20.0], vec![None, None]);
        c.renumber();
        assert_eq!(c.n_states(), 3);
        let a = c.winner(&[19.0], None);
        let b = c.winner(&[1.0], None);
        assert_ne!(a, b);
        assert!(matches!(c.nodes()[kids[2]], Node::Merged { .. }));
        assert!(c.check().is_ok());
    }

    #[test]
    fn check_refuses_cycles() {
        let mut c = Cvq::new(1);
        c.split(0, vec![0.0, 1.0], vec![None, None]);
        c.renumber();
        let mut bad = c.clone();
        bad.nodes[2] = Node::Merged { group: 0 };
        bad.leaf_nodes.pop();
        assert!(bad.check().unwrap_err().contains("cycle"));
    }
}
