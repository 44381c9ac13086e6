//! The region tree over the motor space (thesis §4.1.2, Algorithm 3, split criterion Γ).
//!
//! Trials are routed to a leaf by their motor command m. When a leaf holds φ trials it is cut
//! in two along the motor-command component c and value v_c that minimise
//! `|D₁|·σ(D₁) + |D₂|·σ(D₂)`, where |D| counts trials and σ is the variance (mean squared
//! distance to the mean) of the concatenated finger/object vectors `[a(t) b(t)]` of all steps of
//! the trials on that side.
//!
//! Readings where the thesis is silent:
//! - v_c is the midpoint between two consecutive distinct values of m_c, so every trial of D₁
//!   has m_c < v_c and every trial of D₂ has m_c > v_c, as Γ demands. A later trial with
//!   m_c exactly equal to v_c goes to the upper child.
//! - Both sides must hold at least one trial; a region whose trials all share one motor command
//!   cannot be cut and simply keeps growing.
//! - Ties in cost are broken by the lower component, then the lower value, so that the tree is
//!   a function of the data alone.
//! - σ is computed from per-trial sufficient statistics (count, sum, sum of squared norms), so
//!   evaluating every cut of every component costs O(6 · T log T), not O(T² · steps).
use serde::{Deserialize, Serialize};

use crate::trial::{Pose, Trial};

/// Index of a region in its tree; the root is 0.
pub type RegionId = usize;

/// Dimension of the vectors whose variance Γ measures: finger pose and object pose.
pub const STEP_VECTOR_DIM: usize = 12;

/// A cut of the motor space: component `component` of m against `value`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub component: usize,
    pub value: f64,
}

impl Split {
    /// 0 for the lower child (m_c < v_c), 1 for the upper one.
    pub fn side(&self, m: &Pose) -> usize {
        usize::from(m[self.component] >= self.value)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    pub id: RegionId,
    pub parent: Option<RegionId>,
    /// The cut and the two children (lower, upper) once this region has been split.
    pub split: Option<(Split, [RegionId; 2])>,
    pub depth: usize,
}

impl Region {
    pub fn is_leaf(&self) -> bool {
        self.split.is_none()
    }
}

/// A binary tree of regions; ids are dense and never reused, so a region's id is stable for
/// the life of a scene (the service and the dashboard name regions by it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegionTree {
    regions: Vec<Region>,
}

impl Default for RegionTree {
    fn default() -> Self {
        Self::new()
    }
}

impl RegionTree {
    pub fn new() -> Self {
        RegionTree {
            regions: vec![Region {
                id: 0,
                parent: None,
                split: None,
                depth: 0,
            }],
        }
    }

    pub fn len(&self) -> usize {
        self.regions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.regions.is_empty()
    }

    pub fn region(&self, id: RegionId) -> Option<&Region> {
        self.regions.get(id)
    }

    pub fn regions(&self) -> &[Region] {
        &self.regions
    }

    /// The leaf a motor command belongs to.
    pub fn route(&self, m: &Pose) -> RegionId {
        self.route_from(0, m)
    }

    /// The leaf of `id`'s subtree a motor command belongs to.
    fn route_from(&self, mut id: RegionId, m: &Pose) -> RegionId {
        while let Some((split, children)) = &self.regions[id].split {
            id = children[split.side(m)];
        }
        id
    }

    /// The leaves across `region`'s last `k` cuts, the nearest cut first: for each cut on the way
    /// up to the root, the leaf `m` would belong to had that cut sent it the other way.
    pub fn across_cuts(&self, region: RegionId, m: &Pose, k: usize) -> Vec<RegionId> {
        let mut out = Vec::with_capacity(k);
        let mut child = region;
        while out.len() < k {
            let Some(parent) = self.regions.get(child).and_then(|r| r.parent) else {
                break;
            };
            if let Some((_, children)) = &self.regions[parent].split {
                let other = children[usize::from(children[0] == child)];
                out.push(self.route_from(other, m));
            }
            child = parent;
        }
        out
    }

    pub fn leaves(&self) -> impl Iterator<Item = RegionId> + '_ {
        self.regions.iter().filter(|r| r.is_leaf()).map(|r| r.id)
    }

    /// The cuts that define a region, from the root down: (cut, side taken).
    pub fn constraints(&self, id: RegionId) -> Vec<(Split, usize)> {
        let mut out = Vec::new();
        let mut child = id;
        while let Some(parent) = self.regions.get(child).and_then(|r| r.parent) {
            if let Some((split, children)) = &self.regions[parent].split {
                let side = usize::from(children[1] == child);
                out.push((*split, side));
            }
            child = parent;
        }
        out.reverse();
        out
    }

    /// Ancestors of a region from the root down, itself last.
    pub fn lineage(&self, id: RegionId) -> Vec<RegionId> {
        let mut out = vec![id];
        let mut cur = id;
        while let Some(parent) = self.regions.get(cur).and_then(|r| r.parent) {
            out.push(parent);
            cur = parent;
        }
        out.reverse();
        out
    }

    /// Cuts leaf `id`; returns the (lower, upper) children. Refuses to cut an inner node.
    pub fn split(&mut self, id: RegionId, split: Split) -> Option<[RegionId; 2]> {
        let region = self.regions.get(id)?;
        if !region.is_leaf() {
            return None;
        }
        let depth = region.depth + 1;
        let children = [self.regions.len(), self.regions.len() + 1];
        for &child in &children {
            self.regions.push(Region {
                id: child,
                parent: Some(id),
                split: None,
                depth,
            });
        }
        self.regions[id].split = Some((split, children));
        Some(children)
    }
}

/// What Γ needs of one trial: its motor command and the sufficient statistics of its step
/// vectors `[a(t) b(t)]` (in whatever scaling the caller chose; the learner uses the normalised
/// feature space so that metres and radians weigh alike).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialSummary {
    pub motor: Pose,
    pub count: usize,
    pub sum: [f64; STEP_VECTOR_DIM],
    pub sum_sq: f64,
}

impl TrialSummary {
    pub fn new(motor: Pose, vectors: impl IntoIterator<Item = [f64; STEP_VECTOR_DIM]>) -> Self {
        let mut s = TrialSummary {
            motor,
            count: 0,
            sum: [0.0; STEP_VECTOR_DIM],
            sum_sq: 0.0,
        };
        for v in vectors {
            s.count += 1;
            for (acc, x) in s.sum.iter_mut().zip(v) {
                *acc += x;
            }
            s.sum_sq += v.iter().map(|x| x * x).sum::<f64>();
        }
        s
    }

    /// Raw poses, unscaled.
    pub fn from_trial(trial: &Trial) -> Self {
        Self::new(
            trial.motor_command,
            trial.steps.iter().map(|s| {
                let mut v = [0.0; STEP_VECTOR_DIM];
                v[..6].copy_from_slice(&s.finger);
                v[6..].copy_from_slice(&s.object);
                v
            }),
        )
    }
}

#[derive(Clone, Copy, Default)]
struct Moments {
    trials: usize,
    count: usize,
    sum: [f64; STEP_VECTOR_DIM],
    sum_sq: f64,
}

impl Moments {
    fn add(&mut self, t: &TrialSummary) {
        self.trials += 1;
        self.count += t.count;
        for (a, b) in self.sum.iter_mut().zip(&t.sum) {
            *a += b;
        }
        self.sum_sq += t.sum_sq;
    }

    fn minus(&self, other: &Moments) -> Moments {
        let mut out = *self;
        out.trials -= other.trials;
        out.count -= other.count;
        for (a, b) in out.sum.iter_mut().zip(&other.sum) {
            *a -= b;
        }
        out.sum_sq -= other.sum_sq;
        out
    }

    /// σ of the vectors: Σ‖v − v̄‖² / n = (Σ‖v‖² − ‖Σv‖²/n) / n.
    fn variance(&self) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let n = self.count as f64;
        let norm_sq: f64 = self.sum.iter().map(|x| x * x).sum();
        ((self.sum_sq - norm_sq / n) / n).max(0.0)
    }

    fn weighted(&self) -> f64 {
        self.trials as f64 * self.variance()
    }
}

/// The cut Γ chooses, with its cost and the number of trials on each side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitChoice {
    pub split: Split,
    pub cost: f64,
    pub lower: usize,
    pub upper: usize,
}

/// Criterion Γ over all components of m and all cuts between distinct values; `None` when no
/// cut leaves a trial on both sides.
pub fn best_split(trials: &[TrialSummary]) -> Option<SplitChoice> {
    best_split_where(trials, |_| true)
}

/// [`best_split`] among the cuts `allowed` accepts (e.g. those that leave both children at
/// least a minimum share of the action space).
pub fn best_split_where(
    trials: &[TrialSummary],
    allowed: impl Fn(&Split) -> bool,
) -> Option<SplitChoice> {
    let mut best: Option<SplitChoice> = None;
    let mut total = Moments::default();
    for t in trials {
        total.add(t);
    }
    let mut order: Vec<usize> = (0..trials.len()).collect();
    for component in 0..6 {
        order.sort_by(|&a, &b| trials[a].motor[component].total_cmp(&trials[b].motor[component]));
        let mut lower = Moments::default();
        for k in 0..order.len().saturating_sub(1) {
            lower.add(&trials[order[k]]);
            let here = trials[order[k]].motor[component];
            let next = trials[order[k + 1]].motor[component];
            if next <= here {
                continue;
            }
            let upper = total.minus(&lower);
            let cost = lower.weighted() + upper.weighted();
            let value = here + (next - here) / 2.0;
            let better = match &best {
                None => true,
                // Strictly lower cost wins; scanning components and values in increasing order
                // gives the documented tie-break for free.
                Some(b) => cost < b.cost - 1e-12 * b.cost.abs().max(1e-300),
            };
            if better && allowed(&Split { component, value }) {
                best = Some(SplitChoice {
                    split: Split { component, value },
                    cost,
                    lower: lower.trials,
                    upper: upper.trials,
                });
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(motor: Pose, vectors: &[[f64; STEP_VECTOR_DIM]]) -> TrialSummary {
        TrialSummary::new(motor, vectors.iter().copied())
    }

    fn vec12(x: f64) -> [f64; STEP_VECTOR_DIM] {
        let mut v = [0.0; STEP_VECTOR_DIM];
        v[0] = x;
        v
    }

    #[test]
    fn the_leaves_across_a_regions_cuts_are_where_the_command_would_go_the_other_way() {
        // Root cut on m0 at 0.5; its lower half cut on m1 at 0.5; that one's upper half on m2.
        let mut tree = RegionTree::new();
        let cut = |component| Split {
            component,
            value: 0.5,
        };
        let [lo, hi] = tree.split(0, cut(0)).unwrap();
        let [lo_lo, lo_hi] = tree.split(lo, cut(1)).unwrap();
        let [lo_hi_lo, lo_hi_hi] = tree.split(lo_hi, cut(2)).unwrap();
        let m = [0.2, 0.7, 0.9, 0.0, 0.0, 0.0];
        assert_eq!(tree.route(&m), lo_hi_hi);
        assert_eq!(tree.across_cuts(lo_hi_hi, &m, 9), vec![lo_hi_lo, lo_lo, hi]);
        assert_eq!(tree.across_cuts(lo_hi_hi, &m, 2), vec![lo_hi_lo, lo_lo]);
        // Across a cut lies a subtree: the command is routed down it.
        let [hi_lo, _] = tree.split(hi, cut(1)).unwrap();
        let m = [0.2, 0.2, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(tree.across_cuts(lo_lo, &m, 9), vec![lo_hi_lo, hi_lo]);
        assert!(tree.across_cuts(0, &m, 9).is_empty());
    }

    #[test]
    fn moments_variance_matches_definition() {
        // Vectors 0, 2 and 4 along one axis: mean 2, σ = (4 + 0 + 4) / 3.
        let t = summary([0.0; 6], &[vec12(0.0), vec12(2.0), vec12(4.0)]);
        let mut m = Moments::default();
        m.add(&t);
        assert!((m.variance() - 8.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn gamma_cuts_where_behaviour_changes() {
        // Motor component 2 separates two behaviours (step vectors near 0 versus near 10);
        // component 0 is noise that would cut the data badly.
        let mut trials = Vec::new();
        for i in 0..10 {
            let high = i >= 6;
            let m = [
                [0.3, 0.1, 0.5, 0.9, 0.7, 0.2, 0.4, 0.8, 0.6, 0.0][i],
                0.0,
                if high {
                    0.10 + i as f64 * 0.01
                } else {
                    i as f64 * 0.01
                },
                0.0,
                0.0,
                0.0,
            ];
            let base = if high { 10.0 } else { 0.0 };
            trials.push(summary(m, &[vec12(base), vec12(base + 0.1)]));
        }
        let choice = best_split(&trials).expect("a cut exists");
        assert_eq!(choice.split.component, 2);
        // Between the last low trial (0.05) and the first high one (0.16).
        assert!((choice.split.value - 0.105).abs() < 1e-12);
        assert_eq!((choice.lower, choice.upper), (6, 4));
        // Each side holds vectors {b, b+0.1}: σ = 0.0025, cost = 10 · 0.0025.
        assert!((choice.cost - 10.0 * 0.0025).abs() < 1e-9);
    }

    #[test]
    fn gamma_weights_sides_by_trial_count() {
        // Three trials; cutting off the middle-valued outlier vector on either side must compare
        // |D|·σ, not the pooled variance.
        let trials = vec![
            summary([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[vec12(0.0)]),
            summary([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[vec12(0.0)]),
            summary([2.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[vec12(6.0)]),
        ];
        let c = best_split(&trials).unwrap();
        assert_eq!(c.split.component, 0);
        assert!((c.split.value - 1.5).abs() < 1e-12);
        assert_eq!(c.cost, 0.0);
    }

    #[test]
    fn identical_motor_commands_cannot_be_cut() {
        let trials = vec![
            summary([0.5; 6], &[vec12(0.0)]),
            summary([0.5; 6], &[vec12(1.0)]),
        ];
        assert_eq!(best_split(&trials), None);
        assert_eq!(best_split(&[]), None);
    }

    #[test]
    fn routing_follows_cuts_and_constraints_are_recorded() {
        let mut tree = RegionTree::new();
        let [lo, hi] = tree
            .split(
                0,
                Split {
                    component: 1,
                    value: 0.5,
                },
            )
            .unwrap();
        let [hl, hh] = tree
            .split(
                hi,
                Split {
                    component: 0,
                    value: -1.0,
                },
            )
            .unwrap();
        assert_eq!(
            tree.split(
                0,
                Split {
                    component: 0,
                    value: 0.0
                }
            ),
            None
        );
        assert_eq!(tree.route(&[0.0, 0.1, 0.0, 0.0, 0.0, 0.0]), lo);
        assert_eq!(tree.route(&[-2.0, 0.9, 0.0, 0.0, 0.0, 0.0]), hl);
        assert_eq!(tree.route(&[0.0, 0.5, 0.0, 0.0, 0.0, 0.0]), hh);
        assert_eq!(tree.leaves().collect::<Vec<_>>(), vec![lo, hl, hh]);
        assert_eq!(tree.lineage(hh), vec![0, hi, hh]);
        let c = tree.constraints(hl);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].0.component, c[0].1), (1, 1));
        assert_eq!((c[1].0.component, c[1].1), (0, 0));
        let json = serde_json::to_string(&tree).unwrap();
        assert_eq!(serde_json::from_str::<RegionTree>(&json).unwrap(), tree);
    }
}
