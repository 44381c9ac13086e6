//! `ProjectionIndex`: exact nearest-prototype queries for the evaluation passes of RobustGNG
//! (MDL, Eqs. 19–20, every λ samples), so a pass over 5,000 points does not scan every node
//! for every point.
use super::formulas::sq_dist;

/// Exact nearest-prototype search for a whole pass over the data. Prototypes are sorted by
/// their projection on a fixed oblique unit direction u (oblique so that grid-like layouts
/// do not stack many prototypes on one key). A query starts from a guess (the point's
/// nearest prototype at the previous evaluation, an upper bound on the distance), then
/// walks outwards from its own key and stops on a side once the key gap alone exceeds the
/// best distance (|u·(x − w)| ≤ ‖x − w‖). Same answer as the brute-force scan, ties to the
/// lower index.
pub(super) struct ProjectionIndex {
    pub(super) dim: usize,
    pub(super) u: Vec<f64>,
    pub(super) order: Vec<usize>,
    pub(super) keys: Vec<f64>,
    /// Position of each prototype in `order`.
    pub(super) rank: Vec<usize>,
}

impl ProjectionIndex {
    pub(super) fn new(w: &[f64], dim: usize) -> ProjectionIndex {
        let mut u: Vec<f64> = (0..dim).map(|k| 1.0 / (1.0 + 0.618 * k as f64)).collect();
        let norm = u.iter().map(|v| v * v).sum::<f64>().sqrt();
        u.iter_mut().for_each(|v| *v /= norm);
        let m = w.len() / dim;
        let key = |i: usize| -> f64 { (0..dim).map(|k| w[i * dim + k] * u[k]).sum() };
        let mut pairs: Vec<(f64, usize)> = (0..m).map(|i| (key(i), i)).collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut rank = vec![0; m];
        for (pos, p) in pairs.iter().enumerate() {
            rank[p.1] = pos;
        }
        ProjectionIndex {
            dim,
            u,
            order: pairs.iter().map(|p| p.1).collect(),
            keys: pairs.iter().map(|p| p.0).collect(),
            rank,
        }
    }

    /// (index, squared distance) of the nearest prototype; `guess` is any index (or
    /// anything ≥ M for none).
    pub(super) fn nearest(&self, w: &[f64], x: &[f64], guess: usize) -> (usize, f64) {
        let dim = self.dim;
        let m = self.keys.len();
        let kx: f64 = x.iter().zip(&self.u).map(|(a, b)| a * b).sum();
        let mut best = usize::MAX;
        let mut bd = f64::INFINITY;
        let consider = |i: usize, best: &mut usize, bd: &mut f64| {
            let d = sq_dist(x, &w[i * dim..(i + 1) * dim]);
            if d < *bd || (d == *bd && i < *best) {
                *bd = d;
                *best = i;
            }
        };
        // Walk outwards from the guess's position (inside the window, since its key gap
        // is at most its distance) or from the query's own key position. A side stops at
        // the first prototype beyond the query's key whose key gap exceeds the best
        // distance; prototypes between the start and the query's key are always visited.
        let (mut lo, mut hi) = if guess < m {
            consider(guess, &mut best, &mut bd);
            let p = self.rank[guess];
            (p, p + 1)
        } else {
            let p = self.keys.partition_point(|&k| k < kx);
            (p, p)
        };
        loop {
            let mut moved = false;
            if hi < m {
                let g = self.keys[hi] - kx;
                if g <= 0.0 || g * g <= bd {
                    consider(self.order[hi], &mut best, &mut bd);
                    hi += 1;
                    moved = true;
                } else {
                    hi = m;
                }
            }
            if lo > 0 {
                let g = kx - self.keys[lo - 1];
                if g <= 0.0 || g * g <= bd {
                    consider(self.order[lo - 1], &mut best, &mut bd);
                    lo -= 1;
                    moved = true;
                } else {
                    lo = 0;
                }
            }
            if !moved {
                break;
            }
        }
        (best, bd)
    }
}
