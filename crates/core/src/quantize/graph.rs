//! The RobustGNG graph: prototypes, symmetric aged edges and each node's training state
//! (restricting distances of Eqs. 14–15, the inverse-error windows of Eqs. 9–11, the window
//! means of Eq. 17), with the operations Algorithm 2 applies to it: add, remove, connect,
//! disconnect, push an error, re-initialise the restricting distances. The training loop is
//! in `gng`.
//!
//! Besides that state the graph keeps derived data that only makes training faster and
//! never changes a result (`Derived`): a column-major copy of the prototypes for the winner
//! search, and each node's last Eq. 15 value, valid until the node moves.
use super::Points;
use super::columns::Columns;
use super::formulas::{harmonic_mean_error, learning_quality, rate_factor};
#[cfg(test)]
use super::mdl;
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// Points used for Eq. 15 (see `Graph::reinit_restrict`).
pub(super) const RESTRICT_SAMPLE: usize = 1000;

/// The points Eq. 15 averages over, by column, with the offset: at most `RESTRICT_SAMPLE`
/// points evenly strided through the canonical (sorted) data. It runs after every insertion
/// and deletion, and the harmonic mean is an initial value that Eq. 14 adapts within a few
/// wins anyway. Each sample has a process-unique id, so a node's cached Eq. 15 value is
/// only reused for the very points and offset it was computed on.
pub(super) struct RestrictSample {
    id: u64,
    offset: f64,
    cols: Columns,
    /// The same points row-major, for the reference path of the tests.
    #[cfg(test)]
    rows: Vec<f64>,
}

#[cfg(test)]
thread_local! {
    /// Tests set this to train with the plain row-major scans (`mdl::two_nearest` and
    /// `formulas::initial_restricting_distance` on every node), to check that the fast path
    /// gives the same quantizers bit for bit.
    pub(super) static REFERENCE_PATH: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

impl RestrictSample {
    pub(super) fn new(data: &Points, offset: f64) -> RestrictSample {
        static NEXT: AtomicU64 = AtomicU64::new(1);
        let n = data.len();
        let rows: std::borrow::Cow<'_, [f64]> = if n <= RESTRICT_SAMPLE {
            std::borrow::Cow::Borrowed(data.as_slice())
        } else {
            let mut v = Vec::with_capacity(RESTRICT_SAMPLE * data.dim());
            for j in 0..RESTRICT_SAMPLE {
                v.extend_from_slice(data.row(j * n / RESTRICT_SAMPLE));
            }
            std::borrow::Cow::Owned(v)
        };
        RestrictSample {
            id: NEXT.fetch_add(1, Ordering::Relaxed),
            offset,
            cols: Columns::from_rows(&rows, data.dim()),
            #[cfg(test)]
            rows: rows.into_owned(),
        }
    }
}

/// What the graph derives from its prototypes to train faster: not serialised, not
/// compared, rebuilt whenever it does not match the graph (after deserialising).
#[derive(Clone, Debug, Default)]
pub(super) struct Derived {
    /// The prototypes by column (`columns`), kept equal to `Graph::w`.
    pub(super) cols: Columns,
    /// Each node's Eq. 15 value and the id of the `RestrictSample` it was computed on
    /// (0: none, or the node has moved since).
    eq15: Vec<f64>,
    eq15_of: Vec<u64>,
    /// The prototypes by column for [`Graph::nearest`] where `cols` is not in step (a graph
    /// deserialised or stripped of its training state, which predicts through `&self`):
    /// built at its first query, dropped when the graph next changes (`Graph::sync`).
    queries: OnceLock<Columns>,
}

impl PartialEq for Derived {
    /// Derived data never tells two graphs apart.
    fn eq(&self, _: &Derived) -> bool {
        true
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct Edge {
    pub(super) to: u32,
    pub(super) age: u32,
}

/// The node state: everything that changes while training, cloned as the minimal graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct Graph {
    pub(super) dim: usize,
    /// Prototypes, row-major.
    #[serde(with = "crate::io::packed")]
    pub(super) w: Vec<f64>,
    /// Symmetric adjacency lists (each edge stored at both ends with the same age).
    pub(super) edges: Vec<Vec<Edge>>,
    /// Restricting distances d_k (Eqs. 14–15).
    #[serde(with = "crate::io::packed")]
    pub(super) restrict: Vec<f64>,
    /// Ring buffers of the last θ+τ+1 inverse errors of each node (Eq. 10).
    #[serde(with = "crate::io::packed")]
    pub(super) hist: Vec<f64>,
    pub(super) hist_cap: usize,
    pub(super) hist_pos: Vec<u32>,
    pub(super) hist_len: Vec<u32>,
    /// Running sums of the current (lags 0..=θ) and previous (lags τ..=τ+θ) windows,
    /// recomputed exactly whenever a ring wraps around.
    #[serde(with = "crate::io::packed")]
    pub(super) sum_now: Vec<f64>,
    #[serde(with = "crate::io::packed")]
    pub(super) sum_before: Vec<f64>,
    /// Cached factor of Eq. 11 (in [0.1, 1]) from each node's current history.
    #[serde(with = "crate::io::packed")]
    pub(super) rate: Vec<f64>,
    /// Window means of 1/max(|x_k − w_k|, offset) and of x_k − w_k (Eq. 17), row-major.
    #[serde(with = "crate::io::packed")]
    pub(super) vec_inv: Vec<f64>,
    #[serde(with = "crate::io::packed")]
    pub(super) vec_signed: Vec<f64>,
    pub(super) vec_count: Vec<u32>,
    /// Wins since the last evaluation (a node left without edges is only deleted when it
    /// has not won in the current window).
    pub(super) recent_wins: Vec<u32>,
    #[serde(skip)]
    pub(super) derived: Derived,
}

impl Graph {
    /// `hist_cap` = θ + τ + 1.
    pub(super) fn new(dim: usize, hist_cap: usize) -> Graph {
        Graph {
            dim,
            w: Vec::new(),
            edges: Vec::new(),
            restrict: Vec::new(),
            hist: Vec::new(),
            hist_cap,
            hist_pos: Vec::new(),
            hist_len: Vec::new(),
            sum_now: Vec::new(),
            sum_before: Vec::new(),
            rate: Vec::new(),
            vec_inv: Vec::new(),
            vec_signed: Vec::new(),
            vec_count: Vec::new(),
            recent_wins: Vec::new(),
            derived: Derived::default(),
        }
    }

    /// Drops what only training needs: the error histories and window means (Eqs. 9–11, 17),
    /// the win counts and the derived caches. The prototypes, edges and restricting distances
    /// stay, so the graph quantizes exactly as before; training needs the state back first
    /// (`RobustGng::restore_training`).
    pub(super) fn strip_training(&mut self) {
        self.hist = Vec::new();
        self.hist_pos = Vec::new();
        self.hist_len = Vec::new();
        self.sum_now = Vec::new();
        self.sum_before = Vec::new();
        self.rate = Vec::new();
        self.vec_inv = Vec::new();
        self.vec_signed = Vec::new();
        self.vec_count = Vec::new();
        self.recent_wins = Vec::new();
        self.derived = Derived::default();
    }

    /// Whether every node has its training state (see [`Graph::strip_training`]).
    pub(super) fn has_training_state(&self) -> bool {
        let n = self.len();
        self.hist.len() == n * self.hist_cap
            && self.hist_pos.len() == n
            && self.hist_len.len() == n
            && self.sum_now.len() == n
            && self.sum_before.len() == n
            && self.rate.len() == n
            && self.vec_inv.len() == n * self.dim
            && self.vec_signed.len() == n * self.dim
            && self.vec_count.len() == n
            && self.recent_wins.len() == n
    }

    /// Rebuild the derived data if it does not describe this graph (a fresh or deserialised
    /// graph); every method that changes the prototypes keeps it in step otherwise.
    #[inline]
    pub(super) fn sync(&mut self) {
        if !self.derived_in_step() {
            let d = &mut self.derived;
            let m = self.restrict.len();
            d.queries = OnceLock::new();
            d.cols.assign(&self.w, self.dim);
            d.eq15.clear();
            d.eq15.resize(m, f64::NAN);
            d.eq15_of.clear();
            d.eq15_of.resize(m, 0);
        }
    }

    /// Whether the derived data describes this graph: false only for a fresh, deserialised or
    /// stripped one, since every method that changes the prototypes keeps it in step.
    fn derived_in_step(&self) -> bool {
        let (d, m) = (&self.derived, self.restrict.len());
        d.cols.len == m && d.cols.dim == self.dim && d.eq15.len() == m
    }

    /// w_i ← w_i + f·(x − w_i) (Eq. 12's step).
    #[inline]
    pub(super) fn move_node(&mut self, i: usize, x: &[f64], f: f64) {
        self.sync();
        let row = &mut self.w[i * self.dim..(i + 1) * self.dim];
        move_towards(row, x, f);
        self.derived.cols.set(i, row);
        self.derived.eq15_of[i] = 0;
    }

    pub(super) fn len(&self) -> usize {
        self.restrict.len()
    }

    pub(super) fn proto(&self, i: usize) -> &[f64] {
        &self.w[i * self.dim..(i + 1) * self.dim]
    }

    /// Append a node at `w`; its history is prefilled with `prefill` inverse errors or empty.
    pub(super) fn push_node(&mut self, w: &[f64], prefill: Option<f64>) -> usize {
        self.sync();
        self.derived.cols.push(w);
        self.derived.eq15.push(f64::NAN);
        self.derived.eq15_of.push(0);
        self.w.extend_from_slice(w);
        self.edges.push(Vec::new());
        self.restrict.push(1.0);
        match prefill {
            Some(v) => {
                self.hist.extend(std::iter::repeat_n(v, self.hist_cap));
                self.hist_len.push(self.hist_cap as u32);
            }
            None => {
                self.hist.extend(std::iter::repeat_n(0.0, self.hist_cap));
                self.hist_len.push(0);
            }
        }
        self.sum_now.push(0.0);
        self.sum_before.push(0.0);
        self.hist_pos.push(0);
        self.rate.push(1.0);
        self.vec_inv.extend(std::iter::repeat_n(0.0, self.dim));
        self.vec_signed.extend(std::iter::repeat_n(0.0, self.dim));
        self.vec_count.push(0);
        self.recent_wins.push(0);
        self.len() - 1
    }

    /// Forget a node's error history (Algorithm 2: e_r = e_q = e_f = 0).
    pub(super) fn clear_history(&mut self, i: usize) {
        self.hist_len[i] = 0;
        self.hist_pos[i] = 0;
        self.sum_now[i] = 0.0;
        self.sum_before[i] = 0.0;
        self.rate[i] = 1.0;
        self.vec_count[i] = 0;
        self.vec_inv[i * self.dim..(i + 1) * self.dim].fill(0.0);
        self.vec_signed[i * self.dim..(i + 1) * self.dim].fill(0.0);
    }

    /// Delete node `i`; the last node takes its index.
    pub(super) fn remove_node(&mut self, i: usize) {
        self.sync();
        self.derived.cols.swap_remove(i);
        self.derived.eq15.swap_remove(i);
        self.derived.eq15_of.swap_remove(i);
        let last = self.len() - 1;
        let nbrs: Vec<u32> = self.edges[i].iter().map(|e| e.to).collect();
        for j in nbrs {
            self.edges[j as usize].retain(|e| e.to as usize != i);
        }
        if i != last {
            let moved: Vec<u32> = self.edges[last].iter().map(|e| e.to).collect();
            for j in moved {
                for e in self.edges[j as usize].iter_mut() {
                    if e.to as usize == last {
                        e.to = i as u32;
                    }
                }
            }
        }
        let d = self.dim;
        let c = self.hist_cap;
        swap_remove_chunk(&mut self.w, i, d);
        swap_remove_chunk(&mut self.hist, i, c);
        swap_remove_chunk(&mut self.vec_inv, i, d);
        swap_remove_chunk(&mut self.vec_signed, i, d);
        self.edges.swap_remove(i);
        self.restrict.swap_remove(i);
        self.hist_pos.swap_remove(i);
        self.hist_len.swap_remove(i);
        self.sum_now.swap_remove(i);
        self.sum_before.swap_remove(i);
        self.rate.swap_remove(i);
        self.vec_count.swap_remove(i);
        self.recent_wins.swap_remove(i);
    }

    /// Create the edge a–b or reset its age to 0.
    pub(super) fn connect(&mut self, a: usize, b: usize) {
        for (x, y) in [(a, b), (b, a)] {
            match self.edges[x].iter_mut().find(|e| e.to as usize == y) {
                Some(e) => e.age = 0,
                None => self.edges[x].push(Edge {
                    to: y as u32,
                    age: 0,
                }),
            }
        }
    }

    pub(super) fn disconnect(&mut self, a: usize, b: usize) {
        self.edges[a].retain(|e| e.to as usize != b);
        self.edges[b].retain(|e| e.to as usize != a);
    }

    /// Recompute node `i`'s window sums exactly.
    pub(super) fn resum(&mut self, i: usize, theta: usize, tau: usize) {
        self.sum_now[i] = self.window_sum(i, 0, theta + 1).0;
        self.sum_before[i] = self.window_sum(i, tau, tau + theta + 1).0;
    }

    /// Record a new inverse error of node `i` and update the two window sums.
    pub(super) fn push_inverse_error(&mut self, i: usize, v: f64, theta: usize, tau: usize) {
        let c = self.hist_cap;
        let pos = self.hist_pos[i] as usize;
        let len = self.hist_len[i] as usize;
        let ring = &mut self.hist[i * c..(i + 1) * c];
        // Before the push, lag L sits at (pos − 1 − L) mod c; every lag grows by one.
        let at = |lag: usize| (pos + c - 1 - lag) % c;
        let mut now = self.sum_now[i] + v;
        if len > theta {
            now -= ring[at(theta)];
        }
        let mut before = self.sum_before[i];
        if len >= tau {
            before += ring[at(tau - 1)];
        }
        if len > tau + theta {
            before -= ring[at(tau + theta)];
        }
        ring[pos] = v;
        let next = (pos + 1) % c;
        self.hist_pos[i] = next as u32;
        if len < c {
            self.hist_len[i] += 1;
        }
        self.sum_now[i] = now;
        self.sum_before[i] = before;
        if next == 0 {
            // Bound the rounding drift of the running sums.
            self.resum(i, theta, tau);
        }
    }

    /// Sum and count of the inverse errors at lags `from..to` (lag 0 = newest) that exist.
    pub(super) fn window_sum(&self, i: usize, from: usize, to: usize) -> (f64, usize) {
        let c = self.hist_cap;
        let len = self.hist_len[i] as usize;
        let to = to.min(len);
        if from >= to {
            return (0.0, 0);
        }
        let pos = self.hist_pos[i] as usize;
        let ring = &self.hist[i * c..(i + 1) * c];
        // Lag L sits at (pos − 1 − L) mod c: the window is one or two contiguous slices.
        let newest = (pos + c - 1 - from) % c;
        let count = to - from;
        let s = if count <= newest + 1 {
            ring[newest + 1 - count..=newest].iter().sum::<f64>()
        } else {
            let rest = count - (newest + 1);
            ring[..=newest].iter().sum::<f64>() + ring[c - rest..].iter().sum::<f64>()
        };
        (s, count)
    }

    /// ⟨e_i(t)⟩ of Eq. 10 over the last θ+1 wins (0 without history).
    pub(super) fn mean_error(&self, i: usize, theta: usize) -> f64 {
        let n = (self.hist_len[i] as usize).min(theta + 1);
        harmonic_mean_error(self.sum_now[i], n)
    }

    /// Eq. 11's factor from ⟨e(t)⟩ and ⟨e(t−τ)⟩.
    pub(super) fn rate_from_history(&self, i: usize, theta: usize, tau: usize) -> f64 {
        let len = self.hist_len[i] as usize;
        let n = len.min(theta + 1);
        let no = len.saturating_sub(tau).min(theta + 1);
        let before = if no == 0 {
            None
        } else {
            Some(harmonic_mean_error(self.sum_before[i], no))
        };
        rate_factor(learning_quality(
            harmonic_mean_error(self.sum_now[i], n),
            before,
        ))
    }

    /// Eq. 15 for every node, over `sample` (see [`RestrictSample`]). A node that has not
    /// moved since its value was computed on the same sample gets that value again: the same
    /// arithmetic on the same numbers, without the pass over the points.
    pub(super) fn reinit_restrict(&mut self, sample: &RestrictSample) {
        self.sync();
        #[cfg(test)]
        if REFERENCE_PATH.get() {
            for i in 0..self.restrict.len() {
                self.restrict[i] = super::formulas::initial_restricting_distance(
                    &sample.rows,
                    self.proto(i),
                    sample.offset,
                );
            }
            return;
        }
        let dim = self.dim;
        let d = &mut self.derived;
        for i in 0..self.restrict.len() {
            if d.eq15_of[i] != sample.id {
                let w = &self.w[i * dim..(i + 1) * dim];
                d.eq15[i] = sample.cols.harmonic_mean_distance(w, sample.offset);
                d.eq15_of[i] = sample.id;
            }
            self.restrict[i] = d.eq15[i];
        }
    }

    /// Nearest and second-nearest prototype of `x` with their squared distances, exactly
    /// `mdl::two_nearest`'s; `hints` are guesses (e.g. the last winners for this point) that
    /// only make the search faster (`Columns::two_nearest_hinted`).
    #[inline]
    pub(super) fn two_nearest(&mut self, x: &[f64], hints: [usize; 2]) -> (usize, f64, usize, f64) {
        self.sync();
        #[cfg(test)]
        if REFERENCE_PATH.get() {
            return mdl::two_nearest(&self.w, self.dim, x);
        }
        self.derived.cols.two_nearest_hinted(x, hints)
    }

    /// Index of the nearest prototype and its squared distance, exactly `mdl::nearest`'s,
    /// scanned by column (`Columns::nearest`): a third of a one-step prediction's time went
    /// to the row-major scan.
    #[inline]
    pub(super) fn nearest(&self, x: &[f64]) -> (usize, f64) {
        #[cfg(test)]
        if REFERENCE_PATH.get() {
            return mdl::nearest(&self.w, self.dim, x);
        }
        if self.derived_in_step() {
            return self.derived.cols.nearest(x);
        }
        self.derived
            .queries
            .get_or_init(|| Columns::from_rows(&self.w, self.dim))
            .nearest(x)
    }
}

/// w ← w + f·(x − w).
#[inline]
pub(super) fn move_towards(w: &mut [f64], x: &[f64], f: f64) {
    for (wk, xk) in w.iter_mut().zip(x) {
        *wk += f * (xk - *wk);
    }
}

pub(super) fn swap_remove_chunk(v: &mut Vec<f64>, i: usize, width: usize) {
    let n = v.len() / width;
    if i + 1 != n {
        let (head, tail) = v.split_at_mut((n - 1) * width);
        head[i * width..(i + 1) * width].copy_from_slice(&tail[..width]);
    }
    v.truncate((n - 1) * width);
}
