//! Local linear maps of the output per input-quantizer node: a precise decoding of o(t) (the
//! continuous counterpart of the thesis's Λ_o⁻¹ decoding, Eq. 36; DESIGN §9).
//!
//! Decoding o(t) as the prototype of a predicted output symbol makes the output quantizer's
//! resolution a floor on the error. As in Fritzke's GNG with local linear mappings
//! ("Incremental learning of local linear mappings", 1995), every node x of a region's input
//! quantizer Λ_i carries an affine map fitted on the events whose input falls in its Voronoi
//! cell:
//!
//! ```text
//! ô(t) = c_x + A_xᵀ (z(t) − z̄_x),   z(t) = [i(t), s(t), o(t−1)]   (all normalised, 30-D)
//! ```
//!
//! c_x and z̄_x are the cell's mean output and regressor; A_x solves the ridge problem
//! `min Σ‖o − c_x − Aᵀ(z − z̄_x)‖² + λ‖A − A_R‖²`, shrunk towards the region's own map A_R (fitted
//! the same way on all the region's events, shrunk towards 0). So a cell with one event predicts
//! that event's output corrected by the region's slope, and a well-populated cell its own
//! slope. o(t−1) is part of z because the object's current velocity is the strongest single
//! predictor of its next motion (constant velocity is 6× better than persistence on clean pushes),
//! and i(t) alone holds it only through the non-linear difference of b(t−1) and s(t).
//!
//! The maps are refitted with the machines (they depend on Λ_i and on the region's trials only),
//! and cost one 30×6 product per prediction.
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::features::{INPUT_DIM, OUTPUT_DIM, STATE_DIM};
use crate::quantize::RobustGng;

/// Dimension of the regressor z = [i(t), s(t), o(t−1)].
pub const REGRESSOR_DIM: usize = INPUT_DIM + STATE_DIM + OUTPUT_DIM;

/// Ridge weights of the fits, in the normalised feature space (where every dimension has a
/// spread of about 0.8 over the scene).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LocalMapParams {
    /// Shrinkage of a node's slope towards the region's (per unit of squared regressor spread).
    pub node_ridge: f64,
    /// Shrinkage of the region's slope towards 0.
    pub region_ridge: f64,
    /// A prediction is clamped to the range of the outputs seen in its cell, widened on each
    /// side by this fraction of the region's range: a linear map extrapolates without bound, and
    /// fed back in a long-term rollout (Eq. 38) an unclamped map can run away.
    pub clamp_margin: f64,
}

impl Default for LocalMapParams {
    fn default() -> Self {
        // Measured on 500 simulated polyflap trials, 300 validation trials (README, "Decoding"):
        // one-step 0.041 mm at node_ridge 1e-3 against 0.052 at 0.03 and 0.061 at 0.3; the
        // region's ridge matters little (1e-5..1e-2: ±8%); the clamp matters long-term:
        // margin 0 gives 0.35 mm, 0.1 gives 0.41, 1.0 gives 1.17 (one-step within 5%).
        LocalMapParams {
            node_ridge: 1e-3,
            region_ridge: 3e-3,
            clamp_margin: 0.0,
        }
    }
}

/// One node's affine map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalMap {
    /// z̄_x (REGRESSOR_DIM).
    pub centre: Vec<f64>,
    /// c_x (OUTPUT_DIM).
    pub offset: Vec<f64>,
    /// A_x, row-major REGRESSOR_DIM × OUTPUT_DIM.
    pub slope: Vec<f64>,
    /// Per output dimension, the clamp range (see [`LocalMapParams::clamp_margin`]); empty: none.
    #[serde(default)]
    pub lo: Vec<f64>,
    #[serde(default)]
    pub hi: Vec<f64>,
}

impl LocalMap {
    fn apply(&self, z: &[f64]) -> [f64; OUTPUT_DIM] {
        let mut o = [0.0; OUTPUT_DIM];
        o.copy_from_slice(&self.offset);
        for (k, (zk, ck)) in z.iter().zip(&self.centre).enumerate() {
            let d = zk - ck;
            if d == 0.0 {
                continue;
            }
            let row = &self.slope[k * OUTPUT_DIM..(k + 1) * OUTPUT_DIM];
            for (ok, a) in o.iter_mut().zip(row) {
                *ok += a * d;
            }
        }
        // A query far outside anything seen (a pose of 1e308 m reaches the API as a finite
        // number) overflows the affine part to ±inf or NaN: fall back to the cell's mean motion.
        for (ok, ck) in o.iter_mut().zip(&self.offset) {
            if !ok.is_finite() {
                *ok = *ck;
            }
        }
        if self.lo.len() == OUTPUT_DIM && self.hi.len() == OUTPUT_DIM {
            for ((ok, lo), hi) in o.iter_mut().zip(&self.lo).zip(&self.hi) {
                *ok = ok.clamp(*lo, *hi);
            }
        }
        o
    }
}

/// The maps of one region: one per input node, and the region's map for nodes without events.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalMaps {
    pub nodes: Vec<Option<LocalMap>>,
    pub region: LocalMap,
}

/// Builds z(t) = [i(t), s(t), o(t−1)] (normalised parts) into `z`.
pub fn regressor(input: &[f64], state: &[f64], prev_output: &[f64]) -> [f64; REGRESSOR_DIM] {
    let mut z = [0.0; REGRESSOR_DIM];
    z[..INPUT_DIM].copy_from_slice(input);
    z[INPUT_DIM..INPUT_DIM + STATE_DIM].copy_from_slice(state);
    z[INPUT_DIM + STATE_DIM..].copy_from_slice(prev_output);
    z
}

/// Sufficient statistics of a set of (z, o) pairs.
struct Moments {
    n: usize,
    lo: [f64; OUTPUT_DIM],
    hi: [f64; OUTPUT_DIM],
    sz: DVector<f64>,
    so: DVector<f64>,
    szz: DMatrix<f64>,
    szo: DMatrix<f64>,
}

impl Moments {
    fn new() -> Moments {
        Moments {
            n: 0,
            lo: [f64::INFINITY; OUTPUT_DIM],
            hi: [f64::NEG_INFINITY; OUTPUT_DIM],
            sz: DVector::zeros(REGRESSOR_DIM),
            so: DVector::zeros(OUTPUT_DIM),
            szz: DMatrix::zeros(REGRESSOR_DIM, REGRESSOR_DIM),
            szo: DMatrix::zeros(REGRESSOR_DIM, OUTPUT_DIM),
        }
    }

    fn add(&mut self, z: &[f64], o: &[f64]) {
        self.n += 1;
        for i in 0..REGRESSOR_DIM {
            self.sz[i] += z[i];
            for j in i..REGRESSOR_DIM {
                self.szz[(i, j)] += z[i] * z[j];
            }
            for (j, oj) in o.iter().enumerate() {
                self.szo[(i, j)] += z[i] * oj;
            }
        }
        for (j, oj) in o.iter().enumerate() {
            self.so[j] += oj;
            self.lo[j] = self.lo[j].min(*oj);
            self.hi[j] = self.hi[j].max(*oj);
        }
    }

    /// The ridge fit shrunk towards `prior` (REGRESSOR_DIM × OUTPUT_DIM).
    /// `margin[j]` widens the clamp range of output j on each side.
    fn fit(&self, ridge: f64, prior: &DMatrix<f64>, margin: &[f64]) -> Option<LocalMap> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        let zbar = &self.sz / n;
        let obar = &self.so / n;
        // Centred scatter matrices: C = Σzzᵀ − n z̄z̄ᵀ, B = Σzoᵀ − n z̄ōᵀ.
        let mut c = DMatrix::zeros(REGRESSOR_DIM, REGRESSOR_DIM);
        for i in 0..REGRESSOR_DIM {
            for j in i..REGRESSOR_DIM {
                let v = self.szz[(i, j)] - n * zbar[i] * zbar[j];
                c[(i, j)] = v;
                c[(j, i)] = v;
            }
        }
        let b = &self.szo - &zbar * obar.transpose() * n;
        // The ridge scales with n so that the shrinkage means the same for a small and a large
        // cell: a cell needs spread in a direction comparable to √ridge to own its slope there.
        let lambda = ridge * n;
        for i in 0..REGRESSOR_DIM {
            c[(i, i)] += lambda;
        }
        let rhs = b + prior * lambda;
        let slope = c.cholesky()?.solve(&rhs);
        let mut flat = Vec::with_capacity(REGRESSOR_DIM * OUTPUT_DIM);
        for i in 0..REGRESSOR_DIM {
            for j in 0..OUTPUT_DIM {
                flat.push(slope[(i, j)]);
            }
        }
        if flat.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(LocalMap {
            centre: zbar.iter().copied().collect(),
            offset: obar.iter().copied().collect(),
            slope: flat,
            lo: self.lo.iter().zip(margin).map(|(l, m)| l - m).collect(),
            hi: self.hi.iter().zip(margin).map(|(h, m)| h + m).collect(),
        })
    }
}

impl LocalMaps {
    /// Fits the maps of a region from its events: `(z, o)` pairs with `z` a regressor (see
    /// [`regressor`]) and `o` the normalised o(t); `q_in` assigns events to nodes by the input
    /// part of z. `None` when there is no event.
    pub fn fit<'a>(
        q_in: &RobustGng,
        events: impl Iterator<Item = (&'a [f64], &'a [f64])> + Clone,
        params: &LocalMapParams,
    ) -> Option<LocalMaps> {
        let mut all = Moments::new();
        let mut per_node: Vec<Moments> = (0..q_in.len()).map(|_| Moments::new()).collect();
        for (z, o) in events {
            all.add(z, o);
            per_node[q_in.quantize(&z[..INPUT_DIM])].add(z, o);
        }
        let zero = DMatrix::zeros(REGRESSOR_DIM, OUTPUT_DIM);
        if all.n == 0 {
            return None;
        }
        let margin: Vec<f64> = (0..OUTPUT_DIM)
            .map(|j| params.clamp_margin * (all.hi[j] - all.lo[j]))
            .collect();
        let region = all.fit(params.region_ridge, &zero, &margin)?;
        let prior = DMatrix::from_row_slice(REGRESSOR_DIM, OUTPUT_DIM, &region.slope);
        let nodes = per_node
            .iter()
            .map(|m| m.fit(params.node_ridge, &prior, &margin))
            .collect();
        Some(LocalMaps { nodes, region })
    }

    /// ô(t) (normalised) for an event whose input falls in node `x`.
    pub fn predict(&self, x: usize, z: &[f64]) -> [f64; OUTPUT_DIM] {
        match self.nodes.get(x) {
            Some(Some(m)) => m.apply(z),
            _ => self.region.apply(z),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quantize::{Params, Points};

    fn quantizer(protos: &[[f64; INPUT_DIM]]) -> RobustGng {
        let flat: Vec<f64> = protos.iter().flatten().copied().collect();
        RobustGng::from_prototypes(
            &Points::new(INPUT_DIM, flat).unwrap(),
            &Params::robot_input(),
            0,
        )
        .unwrap()
    }

    #[test]
    fn recovers_a_different_affine_law_in_each_cell() {
        // Two cells (input[0] near −1 and near +1) with different laws of o from z.
        let mut a = [0.0; INPUT_DIM];
        a[0] = -1.0;
        let mut b = [0.0; INPUT_DIM];
        b[0] = 1.0;
        let q = quantizer(&[a, b]);
        let law = |z: &[f64]| -> [f64; OUTPUT_DIM] {
            let mut o = [0.0; OUTPUT_DIM];
            if z[0] < 0.0 {
                o[0] = 0.5 + 2.0 * z[1] - z[INPUT_DIM + STATE_DIM];
            } else {
                o[0] = -0.2 - 3.0 * z[1];
                o[5] = 0.7 * z[INPUT_DIM];
            }
            o
        };
        let mut data: Vec<(Vec<f64>, [f64; OUTPUT_DIM])> = Vec::new();
        let mut k = 0.0f64;
        for side in [-1.0, 1.0] {
            for i in 0..200 {
                k += 1.0;
                let mut z = [0.0; REGRESSOR_DIM];
                z[0] = side + 0.1 * (k * 0.37).sin();
                z[1] = (k * 0.11).cos();
                z[INPUT_DIM] = (k * 0.23).sin();
                z[INPUT_DIM + STATE_DIM] = ((i as f64) * 0.05).sin();
                let o = law(&z);
                data.push((z.to_vec(), o));
            }
        }
        let maps = LocalMaps::fit(
            &q,
            data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
            &LocalMapParams {
                node_ridge: 1e-6,
                region_ridge: 1e-6,
                clamp_margin: 0.1,
            },
        )
        .unwrap();
        for (z, o) in &data {
            let x = q.quantize(&z[..INPUT_DIM]);
            let p = maps.predict(x, z);
            for j in 0..OUTPUT_DIM {
                assert!((p[j] - o[j]).abs() < 1e-3, "{p:?} vs {o:?}");
            }
        }
        // A single region-wide map cannot fit both laws.
        let one = quantizer(&[a]);
        let pooled = LocalMaps::fit(
            &one,
            data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
            &LocalMapParams::default(),
        )
        .unwrap();
        let worst = data
            .iter()
            .map(|(z, o)| (pooled.predict(0, z)[0] - o[0]).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.1, "{worst}");
    }

    #[test]
    fn an_overflowing_query_falls_back_to_the_cell_mean() {
        let map = LocalMap {
            centre: vec![0.0; REGRESSOR_DIM],
            offset: vec![0.5; OUTPUT_DIM],
            slope: vec![1.0; REGRESSOR_DIM * OUTPUT_DIM],
            lo: Vec::new(),
            hi: Vec::new(),
        };
        let mut z = vec![0.0; REGRESSOR_DIM];
        z[0] = f64::MAX;
        z[1] = f64::MAX;
        assert_eq!(map.apply(&z), [0.5; OUTPUT_DIM]);
        z[0] = -f64::MAX;
        z[1] = -f64::MAX;
        assert_eq!(map.apply(&z), [0.5; OUTPUT_DIM]);
    }

    #[test]
    fn a_cell_with_one_event_predicts_it_shifted_by_the_region_slope() {
        let mut a = [0.0; INPUT_DIM];
        a[0] = -1.0;
        let mut b = [0.0; INPUT_DIM];
        b[0] = 1.0;
        let q = quantizer(&[a, b]);
        // o[0] = z[1] everywhere; cell b holds a single event.
        let mut data: Vec<(Vec<f64>, Vec<f64>)> = (0..50)
            .map(|i| {
                let mut z = vec![0.0; REGRESSOR_DIM];
                z[0] = -1.0;
                z[1] = i as f64 / 25.0 - 1.0;
                let mut o = vec![0.0; OUTPUT_DIM];
                o[0] = z[1];
                (z, o)
            })
            .collect();
        let mut z = vec![0.0; REGRESSOR_DIM];
        z[0] = 1.0;
        z[1] = 0.3;
        data.push((z.clone(), vec![0.3, 0.0, 0.0, 0.0, 0.0, 0.0]));
        let maps = LocalMaps::fit(
            &q,
            data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
            &LocalMapParams {
                clamp_margin: 1.0,
                ..LocalMapParams::default()
            },
        )
        .unwrap();
        z[1] = 0.5;
        let p = maps.predict(1, &z);
        assert!((p[0] - 0.5).abs() < 0.02, "{p:?}");
        // With no margin the cell's one output bounds the prediction.
        let tight = LocalMaps::fit(
            &q,
            data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
            &LocalMapParams {
                clamp_margin: 0.0,
                ..LocalMapParams::default()
            },
        )
        .unwrap();
        assert_eq!(tight.predict(1, &z)[0], 0.3);
    }
}
