//! The RobustGNG training loop (thesis Algorithm 2, §4.1.1; DESIGN §3), warm start, and the
//! quantizer queries. The graph it trains is `graph::Graph`.
//!
//! One presented sample x (`present_sample`): winner s1 and second s2; s1 records its
//! inverse error (Eqs. 9–10) and recomputes its learning-rate factor (Eq. 11); its
//! restricting distance is updated (Eq. 14); s1 and its neighbours move by Eq. 12 with the
//! step capped by Eq. 13; s1–s2 are connected with age 0, s1's edges age by one, edges older
//! than α are removed and a node left without edges by that removal is deleted.
//!
//! Every λ samples (an *evaluation*): MDL (Eqs. 19–20) is computed, the graph of minimal MDL
//! is remembered, and the run stops when MDL has not decreased for T_m evaluations (Def. 14).
//! When the network error has not decreased for T_e evaluations (Def. 12), the growth stage
//! ends: inactive nodes (no data point in their Voronoi set) are deleted and a node is
//! inserted next to q = argmax ⟨e_c⟩ (Eq. 16) at `w_q + 2⟨e_q⟩` (Eqs. 17–18), wired to q and
//! its neighbour f of highest mean error, the edge q–f removed, the error histories of q, f
//! and r cleared. Restricting distances of all nodes are re-initialised (Eq. 15) whenever
//! nodes are added or deleted. At the end the minimal graph is restored and dislocated nodes
//! are deleted by Eq. 21, one at a time (the most negative ΔMDL first) until none is left.
//!
//! Readings where the thesis is loose (see also `formulas` and `params`):
//! - Def. 12 ("the mean error of all nodes is not reduced after T_e epochs") is read on the
//!   whole network: the harmonic mean of the (offset) distances of all data points to their
//!   nearest prototypes, computed in the evaluation pass, has not reached a new minimum for
//!   T_e evaluations since the last insertion. Per-node windowed means are too noisy for a
//!   conjunction over hundreds of nodes: some node always has a fresh minimum.
//! - Order inside a sample: the winner's history is updated first, so Eq. 11 at time t sees
//!   e(t); then Eq. 14 gives d(t) used by Eq. 13; then the weights move (Eq. 12).
//! - The initial history of the two start nodes is filled with the inverse of "the highest
//!   distance among the data set", taken as the diagonal of the data's bounding box.
//! - "Remove all nodes without any edge": only a node that loses its last edge in the
//!   current step, and has not won since the last evaluation, is deleted. In high
//!   dimensions with well-separated clusters the second-nearest node is nearly arbitrary, so
//!   a small cluster's node often sees its edges age out between two of its own wins;
//!   deleting it then threw away good nodes (an 18-D, 40-cluster set collapsed to 5 nodes).
//!   A node that still wins reconnects at its next win; one that does not is removed by
//!   this rule later or as inactive at the end of the growth stage. The two start nodes are
//!   unconnected and stay. The graph never drops below 2 nodes while training; Eq. 21 may
//!   leave a single node.
//! - The inserted node starts on the data point of q's Voronoi set nearest to the Eq. 18
//!   position `w_q + 2⟨e_q⟩`. In 2-D this is a small correction; in high dimensions the
//!   Eq. 18 point of a node that covers several clusters lies in empty space (every
//!   component is offset by about the typical distance), where the node wins nothing and
//!   is deleted again.
//! - Data are drawn uniformly with replacement, from a lexicographically sorted copy of the
//!   data set, so the result depends only on the seed and the multiset of points.
//! - The MDL history and the epoch count describe the most recent `fit`/`refit` call, so a
//!   long-lived quantizer's serialised form does not grow with every warm start.
//! - RNG: ChaCha8 seeded with `seed`, stream = number of previous `fit`/`refit` calls, so a
//!   deserialised quantizer continues exactly as the original would.
//!
//! - A warm start (`refit`) stops after `Params::warm_t_m` epochs without a lower MDL when
//!   that is set (T_m otherwise): it starts at the previous minimum, so the wait mostly
//!   confirms it (the learner sets 25 against the cold fit's 100; see its defaults).
//!
//! Cost: a presented sample is an exact two-nearest scan over a column-major copy of the
//! prototypes (`columns`: eight distances at a time, each summed in the row-major order, so
//! the winner is the one the row-major scan finds, bit for bit), started from the point's
//! winner and second at its last presentation so that blocks of far nodes are skipped on
//! partial sums, plus O(degree) work (Eq. 10's windows are running sums); an evaluation
//! pass uses an exact projection index (`ProjectionIndex`), so MDL every λ = 1000 samples
//! does not dominate on 5000 points; Eq. 15 uses at most 1000 strided points, by column, and
//! a node that has not moved since its last Eq. 15 value keeps it (same inputs, same value).
use super::formulas::{
    harmonic_mean_error, insertion_offset, inverse_error, restricted_step, restricting_update,
    sq_dist,
};
use super::graph::{Graph, RestrictSample};
use super::index::ProjectionIndex;
use super::mdl::{self, model_length, point_bits, vector_bits};
use super::{Error, Params, Points};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Why a `fit`/`refit` call stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// MDL did not decrease for T_m evaluations (Def. 14).
    Stable,
    /// The `max_epochs` safety cap was reached; the minimal graph so far is kept.
    MaxEpochs,
}

/// What one `fit`/`refit` call did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub stop: StopReason,
    /// Epochs of |D| samples presented (rounded up).
    pub epochs: usize,
    pub samples: u64,
    pub evaluations: usize,
    pub insertions: usize,
    /// Nodes removed by the final Eq. 21 test.
    pub dislocated_removed: usize,
    pub nodes: usize,
    pub mdl: f64,
}

/// The result of one evaluation pass over the data.
struct Evaluation {
    mdl: f64,
    /// Harmonic mean of the offset distances to the nearest prototype (Def. 12 reading).
    network_error: f64,
    counts: Vec<usize>,
}

/// A RobustGNG quantizer: the graph, its parameters and its RNG position.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RobustGng {
    params: Params,
    seed: u64,
    /// Number of `fit`/`refit` calls so far: the ChaCha stream of the next one.
    calls: u64,
    graph: Graph,
    mdl_history: Vec<f64>,
    epochs: usize,
    total_samples: u64,
}

impl RobustGng {
    /// Train a quantizer from two random nodes inside the data bounds until stable
    /// (Algorithm 2).
    pub fn fit(data: &Points, params: &Params, seed: u64) -> Result<RobustGng, Error> {
        params.validate()?;
        if data.is_empty() {
            return Err(Error::Empty);
        }
        let canon = data.canonical();
        let mut rng = rng_for(seed, 0);
        let (lo, hi) = canon.bounds().ok_or(Error::Empty)?;
        let diag = lo
            .iter()
            .zip(&hi)
            .map(|(a, b)| (b - a) * (b - a))
            .sum::<f64>()
            .sqrt();
        let mut graph = Graph::new(data.dim(), params.theta + params.tau + 1);
        let prefill = inverse_error(diag, params.distance_offset);
        for _ in 0..2 {
            let w: Vec<f64> = lo
                .iter()
                .zip(&hi)
                .map(|(&a, &b)| if b > a { rng.random_range(a..b) } else { a })
                .collect();
            let i = graph.push_node(&w, Some(prefill));
            graph.resum(i, params.theta, params.tau);
        }
        let mut q = RobustGng {
            params: params.clone(),
            seed,
            calls: 1,
            graph,
            mdl_history: Vec::new(),
            epochs: 0,
            total_samples: 0,
        };
        q.train(&canon, &mut rng, false);
        Ok(q)
    }

    /// An untrained quantizer with the given prototypes, no edges and empty histories
    /// (for crafted cases, benchmarks, and seeding a quantizer from known centres).
    pub fn from_prototypes(prototypes: &Points, params: &Params, seed: u64) -> Result<Self, Error> {
        params.validate()?;
        if prototypes.is_empty() {
            return Err(Error::Empty);
        }
        let mut graph = Graph::new(prototypes.dim(), params.theta + params.tau + 1);
        for p in prototypes.rows() {
            graph.push_node(p, None);
        }
        let mut q = RobustGng {
            params: params.clone(),
            seed,
            calls: 0,
            graph,
            mdl_history: Vec::new(),
            epochs: 0,
            total_samples: 0,
        };
        q.graph.reinit_restrict(&RestrictSample::new(
            &prototypes.canonical(),
            params.distance_offset,
        ));
        Ok(q)
    }

    /// Warm start: continue training from the current graph on `data` (typically the old
    /// data set plus a new trial's points) until stable again. On data that barely changed
    /// this stops after about T_m evaluations without a lower MDL.
    pub fn refit(&mut self, data: &Points) -> Result<FitReport, Error> {
        self.params.validate()?;
        if data.dim() != self.dim() {
            return Err(Error::DimensionMismatch {
                got: data.dim(),
                expected: self.dim(),
            });
        }
        if data.is_empty() {
            return Err(Error::Empty);
        }
        if !self.graph.has_training_state() {
            return Err(Error::NoTrainingState);
        }
        let canon = data.canonical();
        let mut rng = rng_for(self.seed, self.calls);
        self.calls += 1;
        Ok(self.train(&canon, &mut rng, true))
    }

    /// Drops the state only training needs (each node's error history and window means, the
    /// last fit's MDL history): most of a quantizer's memory. It quantizes exactly as before;
    /// [`RobustGng::refit`] and [`RobustGng::prune_dislocated`] need the state back
    /// ([`RobustGng::restore_training`]). The service keeps its serving models stripped and
    /// their full state in their stored rows.
    pub fn strip_training(&mut self) {
        self.graph.strip_training();
        self.mdl_history = Vec::new();
    }

    /// Whether the quantizer can be trained (it was not stripped, or its state was restored).
    pub fn has_training_state(&self) -> bool {
        self.graph.has_training_state()
    }

    /// Takes back the training state from `full`: this very quantizer as it was before it was
    /// stripped (read back from where it was stored). Refused, leaving `self` as it is, when
    /// `full` is another quantizer (other prototypes, edges, parameters or fit count).
    pub fn restore_training(&mut self, full: RobustGng) -> Result<(), Error> {
        let same = full.graph.w == self.graph.w
            && full.graph.edges == self.graph.edges
            && full.graph.restrict == self.graph.restrict
            && full.params == self.params
            && full.seed == self.seed
            && full.calls == self.calls
            && full.epochs == self.epochs
            && full.total_samples == self.total_samples;
        if !same || !full.has_training_state() {
            return Err(Error::NotTheSame);
        }
        *self = full;
        Ok(())
    }

    /// Eq. 21, recursively: delete the node whose removal lowers MDL most, until no removal
    /// lowers it. Returns the number of nodes removed. Never removes the last node, and
    /// leaves a quantizer without its training state as it is.
    pub fn prune_dislocated(&mut self, data: &Points) -> usize {
        if data.dim() != self.dim() || data.is_empty() || !self.has_training_state() {
            return 0;
        }
        let canon = data.canonical();
        let sample = RestrictSample::new(&canon, self.params.distance_offset);
        self.prune_canonical(&canon, &sample)
    }

    fn prune_canonical(&mut self, canon: &Points, sample: &RestrictSample) -> usize {
        let mut removed = 0;
        while self.graph.len() > 1 {
            let deltas = mdl::dislocation_deltas(
                canon,
                &self.graph.w,
                self.params.kappa,
                self.params.epsilon,
            );
            let (f, &d) = deltas
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .expect("at least two nodes");
            if d >= 0.0 {
                break;
            }
            self.graph.remove_node(f);
            removed += 1;
        }
        if removed > 0 {
            self.graph.reinit_restrict(sample);
        }
        removed
    }

    fn train(&mut self, canon: &Points, rng: &mut ChaCha8Rng, warm: bool) -> FitReport {
        let p = self.params.clone();
        let n = canon.len();
        let lambda = p
            .lambda
            .unwrap_or(n.min(super::params::DEFAULT_LAMBDA_CAP))
            .max(1) as u64;
        let k_bits = vector_bits(canon, p.epsilon);
        let sample = RestrictSample::new(canon, p.distance_offset);
        self.graph.reinit_restrict(&sample);
        self.mdl_history.clear();
        let mut guesses = vec![u32::MAX; n];
        // Each point's winner and second at its last presentation: the search's first guess.
        let mut last_pair = vec![[usize::MAX; 2]; n];

        let ev = self.evaluate(canon, k_bits, &mut guesses);
        self.mdl_history.push(ev.mdl);
        let mut best_mdl = ev.mdl;
        let mut best_graph = self.graph.clone();
        let mut since_best = 0usize;
        let mut best_err = ev.network_error;
        let mut since_err = 0usize;
        let mut insertions = 0usize;
        let max_samples = (p.max_epochs as u64).saturating_mul(n as u64);
        // Def. 14 counts T_m in epochs; MDL is evaluated every λ samples.
        let t_m = if warm {
            p.warm_t_m.unwrap_or(p.t_m)
        } else {
            p.t_m
        };
        let stable_after = ((t_m as u64 * n as u64).div_ceil(lambda)).max(1) as usize;
        let mut t: u64 = 0;

        let stop = loop {
            if t >= max_samples {
                break StopReason::MaxEpochs;
            }
            t += 1;
            let j = rng.random_range(0..n);
            let (deleted, pair) = self.present(canon.row(j), last_pair[j]);
            last_pair[j] = pair;
            if deleted {
                self.graph.reinit_restrict(&sample);
            }
            if !t.is_multiple_of(lambda) {
                continue;
            }
            let mut ev = self.evaluate(canon, k_bits, &mut guesses);
            self.mdl_history.push(ev.mdl);
            self.graph.recent_wins.fill(0);
            if ev.mdl < best_mdl {
                best_mdl = ev.mdl;
                best_graph.clone_from(&self.graph);
                since_best = 0;
            } else {
                since_best += 1;
            }
            if since_best >= stable_after {
                break StopReason::Stable;
            }
            if ev.network_error < best_err {
                best_err = ev.network_error;
                since_err = 0;
            } else {
                since_err += 1;
            }
            if since_err < p.t_e {
                continue;
            }
            // End of a growth stage: delete inactive nodes, then insert (Algorithm 2).
            let mut deleted = false;
            for i in (0..self.graph.len()).rev() {
                if ev.counts[i] == 0 && self.graph.len() > 2 {
                    self.graph.remove_node(i);
                    deleted = true;
                }
            }
            if deleted {
                self.graph.reinit_restrict(&sample);
                ev = self.evaluate(canon, k_bits, &mut guesses);
                self.mdl_history.push(ev.mdl);
                if ev.mdl < best_mdl {
                    best_mdl = ev.mdl;
                    best_graph.clone_from(&self.graph);
                    since_best = 0;
                }
            }
            if self.graph.len() < p.max_nodes {
                self.insert_node(&ev.counts, canon, &guesses);
                self.graph.reinit_restrict(&sample);
                insertions += 1;
            }
            best_err = f64::INFINITY;
            since_err = 0;
        };

        self.graph = best_graph;
        let dislocated_removed = self.prune_canonical(canon, &sample);
        self.epochs = t.div_ceil(n as u64) as usize;
        self.total_samples += t;
        FitReport {
            stop,
            epochs: self.epochs,
            samples: t,
            evaluations: self.mdl_history.len(),
            insertions,
            dislocated_removed,
            nodes: self.len(),
            mdl: mdl::mdl(canon, &self.graph.w, p.kappa, p.epsilon),
        }
    }

    /// One inner step of Algorithm 2 for sample `x` (no evaluation, no insertion). Returns
    /// whether a node was deleted (the caller re-initialises restricting distances).
    pub fn present_sample(&mut self, x: &[f64]) -> bool {
        self.present(x, [usize::MAX; 2]).0
    }

    /// `present_sample` with guesses of the winner and second (`Graph::two_nearest`); also
    /// returns the winner and second found.
    fn present(&mut self, x: &[f64], hints: [usize; 2]) -> (bool, [usize; 2]) {
        let p = &self.params;
        let g = &mut self.graph;
        let dim = g.dim;
        let off = p.distance_offset;
        let (s1, d1sq, s2, _) = g.two_nearest(x, hints);
        let raw1 = d1sq.sqrt();
        let delta1 = raw1 + off;
        g.recent_wins[s1] = g.recent_wins[s1].saturating_add(1);

        // Eqs. 9–11: the winner's history and learning-rate factor.
        g.push_inverse_error(s1, 1.0 / delta1, p.theta, p.tau);
        g.rate[s1] = g.rate_from_history(s1, p.theta, p.tau);
        // Eq. 17's window (exponential after θ+1 wins).
        let c = g.vec_count[s1] as f64;
        let beta = 1.0 / (c + 1.0).min((p.theta + 1) as f64);
        let ws1 = &g.w[s1 * dim..(s1 + 1) * dim];
        let vi = &mut g.vec_inv[s1 * dim..(s1 + 1) * dim];
        let vs = &mut g.vec_signed[s1 * dim..(s1 + 1) * dim];
        for (((xk, wk), vi), vs) in x.iter().zip(ws1).zip(vi).zip(vs) {
            let a = xk - wk;
            *vi += beta * (1.0 / a.abs().max(off) - *vi);
            *vs += beta * (a - *vs);
        }
        g.vec_count[s1] = g.vec_count[s1].saturating_add(1);

        // Eqs. 13–14 and 12 for the winner.
        let d_prev = g.restrict[s1];
        let d_now = restricting_update(d_prev, delta1);
        g.restrict[s1] = d_now;
        if raw1 > 0.0 {
            let sigma = restricted_step(d_prev, d_now, delta1, raw1);
            // Eq. 12 moves by η·σ along the unit vector to x. σ includes the 10⁻² offset, so
            // for a sample closer than σ the literal step would carry the winner past x (η·σ/raw
            // > 1 when raw ≪ 10⁻²): the step is capped at the sample's own distance.
            let f = p.eta_winner * g.rate[s1] * sigma.min(raw1) / raw1;
            g.move_node(s1, x, f);
        }
        // Eqs. 13 and 12 for the neighbours (their d_k only changes when they win).
        for e in 0..g.edges[s1].len() {
            let j = g.edges[s1][e].to as usize;
            let wj = &g.w[j * dim..(j + 1) * dim];
            let raw = sq_dist(x, wj).sqrt();
            if raw > 0.0 {
                let dj = g.restrict[j];
                let sigma = restricted_step(dj, dj, raw + off, raw);
                // Capped like the winner's step: never past the sample.
                let f = p.eta_neighbor * g.rate[j] * sigma.min(raw) / raw;
                g.move_node(j, x, f);
            }
        }

        // Edges: connect s1–s2 (age 0), age s1's edges, drop those older than α.
        if s2 != usize::MAX {
            g.connect(s1, s2);
        }
        let mut orphans: Vec<usize> = Vec::new();
        let mut i = 0;
        while i < g.edges[s1].len() {
            let j = g.edges[s1][i].to as usize;
            let age = g.edges[s1][i].age + 1;
            g.edges[s1][i].age = age;
            if let Some(e) = g.edges[j].iter_mut().find(|e| e.to as usize == s1) {
                e.age = age;
            }
            if age > p.alpha {
                g.disconnect(s1, j);
                if g.edges[j].is_empty() {
                    orphans.push(j);
                }
            } else {
                i += 1;
            }
        }
        if g.edges[s1].is_empty() && !orphans.is_empty() {
            orphans.push(s1);
        }
        orphans.retain(|&o| g.recent_wins[o] == 0);
        orphans.sort_unstable();
        orphans.dedup();
        let mut deleted = false;
        for &o in orphans.iter().rev() {
            if g.len() > 2 {
                g.remove_node(o);
                deleted = true;
            }
        }
        (deleted, [s1, s2])
    }

    /// Eqs. 16–18: insert a node next to the node of highest mean error, snapped onto the
    /// nearest data point of q's Voronoi set (`assign` holds each canonical point's nearest
    /// prototype from the evaluation just done).
    fn insert_node(&mut self, counts: &[usize], canon: &Points, assign: &[u32]) {
        let theta = self.params.theta;
        let off = self.params.distance_offset;
        let g = &mut self.graph;
        let dim = g.dim;
        let errs: Vec<f64> = (0..g.len()).map(|i| g.mean_error(i, theta)).collect();
        let q = if errs.iter().any(|&e| e > 0.0) {
            argmax(&errs)
        } else {
            // No node has a history (only right after a warm start on crafted nodes):
            // the node with the most points.
            let c: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
            argmax(&c)
        };
        let f = g.edges[q]
            .iter()
            .map(|e| e.to as usize)
            .max_by(|&a, &b| errs[a].total_cmp(&errs[b]).then(b.cmp(&a)));
        let mut offset = vec![0.0; dim];
        if g.vec_count[q] > 0 {
            insertion_offset(
                &g.vec_inv[q * dim..(q + 1) * dim],
                &g.vec_signed[q * dim..(q + 1) * dim],
                &mut offset,
            );
        } else if let Some(f) = f {
            for (o, (a, b)) in offset.iter_mut().zip(g.proto(f).iter().zip(g.proto(q))) {
                *o = 0.5 * (a - b);
            }
        } else {
            offset[0] = off;
        }
        let target: Vec<f64> = (0..dim).map(|k| g.w[q * dim + k] + offset[k]).collect();
        let wr = canon
            .rows()
            .zip(assign)
            .filter(|(_, a)| **a as usize == q)
            .map(|(x, _)| (sq_dist(x, &target), x))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or(target.clone(), |(_, x)| x.to_vec());
        let r = g.push_node(&wr, None);
        g.connect(r, q);
        g.clear_history(q);
        if let Some(f) = f {
            g.connect(r, f);
            g.disconnect(q, f);
            g.clear_history(f);
        }
    }

    /// One pass over the data: MDL, the network error and the Voronoi counts. `guesses`
    /// holds each point's nearest prototype from the previous pass (updated here).
    fn evaluate(&self, canon: &Points, k_bits: f64, guesses: &mut [u32]) -> Evaluation {
        let g = &self.graph;
        let index = ProjectionIndex::new(&g.w, g.dim);
        let mut counts = vec![0usize; g.len()];
        let mut bits = 0.0;
        let mut inv = 0.0;
        for (x, guess) in canon.rows().zip(guesses.iter_mut()) {
            let (i, d2) = index.nearest(&g.w, x, *guess as usize);
            *guess = i as u32;
            counts[i] += 1;
            bits += point_bits(x, g.proto(i), self.params.epsilon);
            inv += inverse_error(d2.sqrt(), self.params.distance_offset);
        }
        Evaluation {
            mdl: model_length(k_bits, g.len(), canon.len()) + self.params.kappa * bits,
            network_error: harmonic_mean_error(inv, canon.len()),
            counts,
        }
    }

    /// Number of prototypes M.
    pub fn len(&self) -> usize {
        self.graph.len()
    }

    pub fn is_empty(&self) -> bool {
        self.graph.len() == 0
    }

    pub fn dim(&self) -> usize {
        self.graph.dim
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Replace the parameters used by later `refit` calls (for example a smaller `t_m` or
    /// `max_epochs` for cheap warm starts). The graph is kept; θ and τ must stay as they
    /// were, since the error histories are sized by them.
    pub fn set_params(&mut self, params: Params) -> Result<(), Error> {
        params.validate()?;
        if params.theta != self.params.theta || params.tau != self.params.tau {
            return Err(Error::HistoryWindow);
        }
        self.params = params;
        Ok(())
    }

    pub fn prototype(&self, i: usize) -> &[f64] {
        self.graph.proto(i)
    }

    pub fn prototypes(&self) -> impl Iterator<Item = &[f64]> {
        self.graph.w.chunks_exact(self.graph.dim)
    }

    /// The graph's edges as index pairs (i < j).
    pub fn edges(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (i, es) in self.graph.edges.iter().enumerate() {
            for e in es {
                if i < e.to as usize {
                    out.push((i, e.to as usize));
                }
            }
        }
        out
    }

    /// Index of the nearest prototype (brute force over the flat prototype array, no
    /// allocation). `x` must have `dim()` components: a caller bug, not user input, so a
    /// wrong length panics.
    #[inline]
    pub fn quantize(&self, x: &[f64]) -> usize {
        debug_assert_eq!(x.len(), self.dim());
        self.graph.nearest(x).0
    }

    /// Index of the nearest prototype and its Euclidean distance.
    #[inline]
    pub fn quantize_with_distance(&self, x: &[f64]) -> (usize, f64) {
        debug_assert_eq!(x.len(), self.dim());
        let (i, d2) = self.graph.nearest(x);
        (i, d2.sqrt())
    }

    /// Mean squared quantization error: the mean over the points of the squared Euclidean
    /// distance to the nearest prototype (0 for an empty set).
    /// NaN when `data` has another dimension.
    pub fn mse(&self, data: &Points) -> f64 {
        if data.dim() != self.dim() {
            return f64::NAN;
        }
        if data.is_empty() {
            return 0.0;
        }
        data.rows().map(|x| self.graph.nearest(x).1).sum::<f64>() / data.len() as f64
    }

    /// MDL of Eq. 19 on `data` (NaN when `data` has another dimension).
    pub fn mdl(&self, data: &Points) -> f64 {
        if data.dim() != self.dim() {
            return f64::NAN;
        }
        mdl::mdl(data, &self.graph.w, self.params.kappa, self.params.epsilon)
    }

    /// errorL of Eq. 20 on `data`, κ included (NaN when `data` has another dimension).
    pub fn error_l(&self, data: &Points) -> f64 {
        if data.dim() != self.dim() {
            return f64::NAN;
        }
        mdl::error_length(data, &self.graph.w, self.params.kappa, self.params.epsilon)
    }

    /// normErrorL of Def. 15: errorL / N (0 for an empty set).
    pub fn norm_error_l(&self, data: &Points) -> f64 {
        if data.is_empty() {
            0.0
        } else {
            self.error_l(data) / data.len() as f64
        }
    }

    /// MDL at every evaluation of the most recent `fit`/`refit` call.
    pub fn mdl_history(&self) -> &[f64] {
        &self.mdl_history
    }

    /// Epochs (of |D| samples, rounded up) of the most recent `fit`/`refit` call.
    pub fn epochs(&self) -> usize {
        self.epochs
    }

    /// Samples presented over the quantizer's whole life.
    pub fn total_samples(&self) -> u64 {
        self.total_samples
    }
}

fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for i in 1..v.len() {
        if v[i] > v[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quantize::formulas::{self, learning_quality, rate_factor};
    use crate::quantize::graph;
    use rand_distr::{Distribution, Normal};

    /// `k` Gaussian clusters of `per` points, σ = 0.05, centres on a circle of radius 1.
    fn mixture(k: usize, per: usize, seed: u64) -> Points {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, 0.05).unwrap();
        let mut v = Vec::new();
        for i in 0..per * k {
            let a = (i % k) as f64 * std::f64::consts::TAU / k as f64;
            v.push(a.cos() + n.sample(&mut rng));
            v.push(a.sin() + n.sample(&mut rng));
        }
        Points::new(2, v).unwrap()
    }

    #[test]
    fn a_small_mixture_gets_its_cluster_count() {
        for (k, seed) in [(3, 1), (5, 2)] {
            let data = mixture(k, 60, seed);
            let q = RobustGng::fit(&data, &Params::synthetic(), seed).unwrap();
            assert_eq!(q.len(), k, "seed {seed}");
            // Each prototype sits on a centre: MSE ≈ 2σ² = 0.005.
            assert!(q.mse(&data) < 0.008, "mse {}", q.mse(&data));
            assert!(!q.mdl_history().is_empty());
            assert!(q.epochs() >= Params::synthetic().t_m);
        }
    }

    /// Well-separated 18-D clusters are all covered: the graph does not collapse to a few
    /// nodes (it did, before orphan deletion spared nodes that still win). With 50 points
    /// per cluster and ε = 10⁻³, MDL is allowed to spend more than one node per cluster:
    /// a node on a single point saves ~4 bits per component against ~15 bits of model.
    #[test]
    fn separated_clusters_in_18_d_are_all_covered() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = Normal::new(0.0, 0.05).unwrap();
        let centres: Vec<Vec<f64>> = (0..40)
            .map(|_| (0..18).map(|_| rng.random_range(-1.5..1.5)).collect())
            .collect();
        let mut v = Vec::new();
        for i in 0..40 * 50 {
            for c in &centres[i % 40] {
                v.push(c + n.sample(&mut rng));
            }
        }
        let data = Points::new(18, v).unwrap();
        let q = RobustGng::fit(&data, &Params::robot_input(), 1).unwrap();
        assert!(q.len() >= 40);
        for c in &centres {
            let (_, d) = q.quantize_with_distance(c);
            // σ√d ≈ 0.21: a prototype inside every cluster.
            assert!(d < 0.4, "a cluster without a prototype: {d}");
        }
    }

    #[test]
    fn deterministic_for_a_seed_and_independent_of_row_order() {
        let data = mixture(3, 50, 7);
        let p = Params::synthetic();
        let a = RobustGng::fit(&data, &p, 11).unwrap();
        let b = RobustGng::fit(&data, &p, 11).unwrap();
        assert_eq!(a, b);
        let mut rows: Vec<Vec<f64>> = data.rows().map(|r| r.to_vec()).collect();
        rows.reverse();
        rows.swap(3, 40);
        let shuffled = Points::from_rows(&rows).unwrap();
        let c = RobustGng::fit(&shuffled, &p, 11).unwrap();
        assert_eq!(a, c);
        // Another seed is another run (RNG really used).
        let d = RobustGng::fit(&data, &p, 12).unwrap();
        assert_ne!(a.prototype(0), d.prototype(0));
    }

    #[test]
    fn warm_start_keeps_a_good_graph_and_is_cheap() {
        let p = Params::synthetic();
        let mut data = mixture(4, 50, 3);
        let mut q = RobustGng::fit(&data, &p, 5).unwrap();
        assert_eq!(q.len(), 4);
        let cold_epochs = q.epochs();
        let mse_before = q.mse(&data);
        // The data set grows by 40 points from the same clusters (like one more trial).
        let more = mixture(4, 10, 99);
        data.extend(&more).unwrap();
        let report = q.refit(&data).unwrap();
        assert_eq!(report.nodes, 4);
        assert_eq!(q.len(), 4);
        assert!(q.mse(&data) < 1.5 * mse_before + 1e-3);
        // Stops on stability after about T_m epochs, not after a re-growth.
        assert_eq!(report.stop, StopReason::Stable);
        assert!(report.epochs <= p.t_m + 30, "{} epochs", report.epochs);
        assert!(report.epochs < cold_epochs);
        // A data set with a new cluster: the warm start grows the graph.
        let mut v = data.as_slice().to_vec();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = Normal::new(0.0, 0.05).unwrap();
        for _ in 0..50 {
            v.push(3.0 + n.sample(&mut rng));
            v.push(3.0 + n.sample(&mut rng));
        }
        let grown = Points::new(2, v).unwrap();
        q.refit(&grown).unwrap();
        assert_eq!(q.len(), 5);
    }

    /// The fast path (column-major SIMD winner search with guesses, cached Eq. 15) trains
    /// exactly the quantizers of the plain row-major scans: cold fits and warm starts, in
    /// 2, 6 and 18 dimensions (with node insertions and deletions along the way).
    #[test]
    fn the_fast_path_trains_the_reference_path_quantizers_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let noise = Normal::new(0.0, 0.05).unwrap();
        let clusters = |dim: usize, k: usize, n: usize, rng: &mut ChaCha8Rng| {
            let centres: Vec<Vec<f64>> = (0..k)
                .map(|_| (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect();
            let v: Vec<f64> = (0..n)
                .flat_map(|i| {
                    centres[i % k]
                        .iter()
                        .map(|c| c + noise.sample(rng))
                        .collect::<Vec<_>>()
                })
                .collect();
            Points::new(dim, v).unwrap()
        };
        let short = |p: Params| Params {
            t_m: 15,
            warm_t_m: Some(5),
            ..p
        };
        let cases = [
            (
                mixture(4, 40, 2),
                mixture(4, 10, 3),
                short(Params::synthetic()),
            ),
            (
                clusters(6, 5, 160, &mut rng),
                clusters(6, 5, 40, &mut rng),
                short(Params::robot_output()),
            ),
            (
                clusters(18, 8, 240, &mut rng),
                clusters(18, 8, 40, &mut rng),
                short(Params::robot_input()),
            ),
        ];
        for (data, more, params) in cases {
            let mut grown = data.clone();
            grown.extend(&more).unwrap();
            let run = |reference: bool| {
                graph::REFERENCE_PATH.set(reference);
                let mut q = RobustGng::fit(&data, &params, 3).unwrap();
                let report = q.refit(&grown).unwrap();
                graph::REFERENCE_PATH.set(false);
                (q, report)
            };
            let (fast, fast_report) = run(false);
            let (reference, reference_report) = run(true);
            assert!(fast_report.insertions > 0, "the case must grow the graph");
            assert_eq!(fast_report, reference_report);
            assert_eq!(fast, reference);
            let bits = |q: &RobustGng| -> Vec<u64> {
                q.prototypes().flatten().map(|v| v.to_bits()).collect()
            };
            assert_eq!(bits(&fast), bits(&reference));
        }
    }

    #[test]
    fn json_round_trip_gives_the_same_quantizer() {
        let data = mixture(3, 40, 8);
        let mut q = RobustGng::fit(&data, &Params::synthetic(), 1).unwrap();
        let json = serde_json::to_string(&q).unwrap();
        let mut back: RobustGng = serde_json::from_str(&json).unwrap();
        assert_eq!(back, q);
        // And it continues exactly as the original would.
        q.refit(&data).unwrap();
        back.refit(&data).unwrap();
        assert_eq!(back, q);
    }

    #[test]
    fn a_stripped_quantizer_quantizes_alike_and_trains_alike_once_restored() {
        let data = mixture(3, 40, 8);
        let more = mixture(4, 40, 9);
        let p = Params::synthetic();
        let full = RobustGng::fit(&data, &p, 1).unwrap();
        let stored = serde_json::to_string(&full).unwrap();
        let mut stripped = full.clone();
        stripped.strip_training();
        assert!(!stripped.has_training_state());
        assert!(serde_json::to_string(&stripped).unwrap().len() * 2 < stored.len());
        // Stripped, trained or just read back, a quantizer finds each point's nearest node by
        // column exactly as the row-major scan does.
        let read: RobustGng = serde_json::from_str(&stored).unwrap();
        let exact = |q: &RobustGng, x: &[f64]| {
            let (i, d2) = mdl::nearest(&q.graph.w, q.graph.dim, x);
            (i, d2.sqrt().to_bits())
        };
        for x in more.rows() {
            assert_eq!(stripped.quantize(x), full.quantize(x));
            for q in [&stripped, &full, &read] {
                let (i, d) = q.quantize_with_distance(x);
                assert_eq!((i, d.to_bits()), exact(q, x));
            }
        }
        // Training refuses it, and leaves it as it was.
        let before = stripped.clone();
        assert!(matches!(stripped.refit(&more), Err(Error::NoTrainingState)));
        assert_eq!(stripped, before);
        // Another quantizer's state is refused; its own (as stored) is taken back.
        let other = RobustGng::fit(&more, &p, 2).unwrap();
        assert!(matches!(
            stripped.restore_training(other),
            Err(Error::NotTheSame)
        ));
        stripped
            .restore_training(serde_json::from_str(&stored).unwrap())
            .unwrap();
        let mut reference = full.clone();
        reference.refit(&more).unwrap();
        stripped.refit(&more).unwrap();
        assert_eq!(stripped, reference);
        // Its prototypes have moved since its first queries: they answer, not the old ones.
        for x in data.rows() {
            let (i, d) = stripped.quantize_with_distance(x);
            assert_eq!((i, d.to_bits()), exact(&stripped, x));
        }
    }

    #[test]
    fn dislocated_nodes_are_pruned_by_eq_21() {
        // Two tight 1-D clusters and a node far between them owning a single point.
        let mut v = Vec::new();
        for i in 0..30 {
            v.push(i as f64 * 0.001);
            v.push(5.0 + i as f64 * 0.001);
        }
        v.push(2.4);
        let data = Points::new(1, v).unwrap();
        let protos = Points::new(1, vec![0.015, 2.5, 5.015]).unwrap();
        let mut q = RobustGng::from_prototypes(&protos, &Params::synthetic(), 0).unwrap();
        assert_eq!(q.prune_dislocated(&data), 1);
        assert_eq!(q.len(), 2);
        let mut left: Vec<f64> = q.prototypes().map(|p| p[0]).collect();
        left.sort_by(f64::total_cmp);
        assert_eq!(left, vec![0.015, 5.015]);
        // Nothing more to remove: the two cluster nodes are not dislocated.
        assert_eq!(q.prune_dislocated(&data), 0);
    }

    #[test]
    fn an_outlier_moves_the_winner_by_at_most_its_restricting_distance() {
        let protos = Points::new(2, vec![0.0, 0.0, 5.0, 5.0]).unwrap();
        let mut q = RobustGng::from_prototypes(&protos, &Params::synthetic(), 0).unwrap();
        let d_before = q.graph.restrict[0];
        q.present_sample(&[1.0, 1.0]);
        let moved = formulas::dist(q.prototype(0), &[0.0, 0.0]);
        // η·σ with σ = d(t) ≤ 2·d(t−1) (harmonic mean with a farther sample).
        assert!(
            moved <= 0.3 * 2.0 * d_before + 1e-12,
            "{moved} vs {d_before}"
        );
        assert!(
            moved < 0.3 * 2f64.sqrt(),
            "an unrestricted step would be η·‖x − w‖"
        );
        // The two nodes are now connected (s1–s2 edge).
        assert_eq!(q.edges(), vec![(0, 1)]);
    }

    #[test]
    fn a_sample_closer_than_the_offset_never_carries_the_winner_past_it() {
        // Raw distance 10⁻⁴ ≪ the 10⁻² offset: the literal Eq. 12 factor η·σ/raw is ~30, which
        // would throw the winner ~30× the distance beyond the sample.
        let protos = Points::new(2, vec![0.0, 0.0, 5.0, 5.0]).unwrap();
        let mut q = RobustGng::from_prototypes(&protos, &Params::synthetic(), 0).unwrap();
        let x = [1e-4, 0.0];
        q.present_sample(&x);
        let w = q.prototype(0);
        assert!(
            w[0] >= 0.0 && w[0] <= x[0] + 1e-15,
            "winner at {w:?}, sample {x:?}"
        );
        assert!(formulas::dist(w, &x) <= 1e-4 + 1e-15);
    }

    #[test]
    fn running_window_sums_match_the_windows() {
        let (theta, tau) = (5, 3);
        let mut g = Graph::new(1, theta + tau + 1);
        g.push_node(&[0.0], None);
        let i = g.push_node(&[0.0], Some(0.5));
        g.resum(i, theta, tau);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for step in 0..40 {
            for node in 0..2 {
                let (s, n) = g.window_sum(node, 0, theta + 1);
                let (so, no) = g.window_sum(node, tau, tau + theta + 1);
                assert!((g.sum_now[node] - s).abs() < 1e-12, "step {step}");
                assert!((g.sum_before[node] - so).abs() < 1e-12, "step {step}");
                assert!((g.mean_error(node, theta) - harmonic_mean_error(s, n)).abs() < 1e-12);
                let before = (no > 0).then(|| harmonic_mean_error(so, no));
                let r = rate_factor(learning_quality(harmonic_mean_error(s, n), before));
                assert!((g.rate_from_history(node, theta, tau) - r).abs() < 1e-9);
                g.push_inverse_error(node, rng.random_range(0.1..10.0), theta, tau);
            }
            if step == 20 {
                g.clear_history(0);
            }
        }
    }

    #[test]
    fn projection_index_agrees_with_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        for dim in [1, 2, 5, 18] {
            let w: Vec<f64> = (0..60 * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            // Duplicate a prototype to exercise ties.
            let mut w = w;
            let first: Vec<f64> = w[..dim].to_vec();
            w.extend_from_slice(&first);
            let index = ProjectionIndex::new(&w, dim);
            for t in 0..200 {
                let x: Vec<f64> = if t == 0 {
                    first.clone()
                } else {
                    (0..dim).map(|_| rng.random_range(-1.2..1.2)).collect()
                };
                let brute = mdl::nearest(&w, dim, &x);
                assert_eq!(index.nearest(&w, &x, usize::MAX), brute);
                assert_eq!(index.nearest(&w, &x, t % 61), brute);
            }
        }
    }

    #[test]
    fn caps_and_bad_input() {
        let data = mixture(3, 30, 1);
        let p = Params {
            max_epochs: 2,
            ..Params::synthetic()
        };
        let q = RobustGng::fit(&data, &p, 0).unwrap();
        assert!(q.epochs() <= 2);
        let p = Params {
            max_nodes: 2,
            t_m: 20,
            ..Params::synthetic()
        };
        assert!(RobustGng::fit(&data, &p, 0).unwrap().len() <= 2);
        assert_eq!(
            RobustGng::fit(&Points::empty(2).unwrap(), &Params::synthetic(), 0),
            Err(Error::Empty)
        );
        let bad = Params {
            tau: 0,
            ..Params::synthetic()
        };
        assert!(matches!(
            RobustGng::fit(&data, &bad, 0),
            Err(Error::Params(_))
        ));
        let mut q = RobustGng::fit(&data, &Params::synthetic(), 0).unwrap();
        let other = Points::new(3, vec![0.0; 3]).unwrap();
        assert_eq!(
            q.refit(&other),
            Err(Error::DimensionMismatch {
                got: 3,
                expected: 2
            })
        );
        assert!(q.mse(&other).is_nan() && q.norm_error_l(&other).is_nan());
        let cheaper = Params {
            t_m: 5,
            ..Params::synthetic()
        };
        q.set_params(cheaper).unwrap();
        assert!(q.refit(&data).unwrap().epochs <= 5 + 10);
        let other_window = Params {
            theta: 10,
            ..Params::synthetic()
        };
        assert_eq!(q.set_params(other_window), Err(Error::HistoryWindow));
        assert_eq!(q.prune_dislocated(&other), 0);
        // One point: the graph collapses to a single node on it.
        let one = Points::new(2, vec![0.5, 0.5]).unwrap();
        let q = RobustGng::fit(&one, &Params::synthetic(), 0).unwrap();
        assert_eq!(q.len(), 1);
        assert_eq!(q.quantize_with_distance(&[0.5, 0.5]).0, 0);
    }
}
