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

use crate::features::{INPUT_DIM, OUTPUT_DIM, OUTPUT_POSITION_DIM, STATE_DIM};
use crate::quantize::RobustGng;

/// Dimension of the finger's step δa(t) = a(t+1) − a(t) (positions) in the regressor.
pub const FINGER_STEP_DIM: usize = 3;

/// Dimension of the regressor z = [i(t), s(t), o(t−1), δa(t)].
pub const REGRESSOR_DIM: usize = INPUT_DIM + STATE_DIM + OUTPUT_DIM + FINGER_STEP_DIM;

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
    /// A cell that holds fewer events than this clamps its displacements to the region's range
    /// instead of its own: the range of a handful of outputs says little of how far the cell's
    /// pushes can move the object (a cell holding one trial's settling and onset capped the
    /// first pushed step at a quarter of the truth, and the rollout lagged from there on). Its
    /// rotations keep their own range: widened too, they made long-term orientations 30%
    /// worse, clean and noisy.
    pub clamp_min_events: usize,
    /// In a long-term rollout on clean tracks every clamp on a displacement is widened on each
    /// side by this share of the region's range of displacements (rotations keep their ranges;
    /// one-step predictions and noisy scenes keep `clamp_margin`'s). A cell's range is that of
    /// the pushes it saw, and a rollout of a push between them held at its edge drifts off step
    /// after step: a push at 90.8° whose neighbours were pushed at other angles kept a sideways
    /// motion of +0.20 mm per step where the truth moved −0.04 mm, for six steps.
    pub rollout_clamp_margin: f64,
    /// Bandwidth h of the event correction (see [`LocalMaps::bandwidth`]), in normalised
    /// regressor units; 0 turns it off.
    pub bandwidth: f64,
    /// Also fit on each trial's first step t = 0 (b(0) standing in for b(−1), Eq. 39), the
    /// step every long-term prediction starts with and no event of Def. 6 covers.
    pub first_steps: bool,
    /// Let the event correction weigh the events of the winner's graph neighbours too.
    pub neighbour_cells: bool,
    /// A one-step prediction's event correction also weighs the events of the leaves across
    /// the region's last `pooled_cuts` cuts of the motor space ([`RegionTree::across_cuts`]):
    /// each region's maps are fitted on a handful of trials, and a rare event (a fall) may
    /// have been seen only next door. Long-term rollouts pool no events (see `rollout_cuts`).
    /// Needs `neighbour_cells`.
    ///
    /// [`RegionTree::across_cuts`]: super::regions::RegionTree::across_cuts
    pub pooled_cuts: usize,
    /// A long-term rollout is also run in each leaf across the region's last `rollout_cuts`
    /// cuts, each with its own maps and machine, and the medoid of the rollouts answers (the
    /// one nearest the others, summed over the steps, the region's own weighing three votes,
    /// two where its recent trials did not all behave alike, each neighbour one, and a leaf of
    /// fewer than three trials their share of its votes): where a push's outcome is uncertain,
    /// one region has seen a handful of its outcomes and its neighbours vote on which to
    /// follow. 0: the region's own.
    pub rollout_cuts: usize,
    /// Largest displacement per step (metres) of an object left to itself: an event whose
    /// previous and own motions are both within it (positions, and angles times
    /// [`REST_RADIUS`]) is a rest event (see [`LocalMaps::at_rest_of`]); 0 turns rest events off.
    pub rest_tolerance: f64,
    /// In a scene whose tracker is noisy (its poses filtered), the rest tolerance is at least
    /// this many of the tracker's position deviations (see [`Learner::rest_tolerance`]); 0 keeps
    /// `rest_tolerance` there too.
    ///
    /// [`Learner::rest_tolerance`]: super::learner::Learner::rest_tolerance
    pub rest_noise: f64,
    /// A long-term rollout's pose that moved by at most `rest_tolerance` since the step before
    /// and whose tilt is within this angle (rad) of a rest pose of the trials lands on it
    /// ([`super::rest_poses`]); 0 turns it off.
    pub rest_snap: f64,
    /// ρ_max: the largest share of the maps' error on a push's last observed step that a
    /// one-step prediction adds (the learner chooses its ρ up to it, [`super::carry`]); 0 turns
    /// the carry off.
    pub residual_carry: f64,
    /// A clean long-term rollout moves its object out of the finger's way where the finger
    /// first reaches it ([`super::contact`]), on the contact points of a region whose pushes
    /// all slid.
    pub contact_push: bool,
    /// Of a clean push's rollouts across the region's cuts (`rollout_cuts`), the one the
    /// training pushes' contact points explain best answers instead of the medoid, when one
    /// explains them strictly better ([`super::contact::implausibility`]; the points are those
    /// `contact_push` keeps).
    pub contact_choice: bool,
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
            // `check predictions`' clean set (500 trials seed 1, 300 validation seed 2),
            // long-term with every output widened: 0.2369 mm at 0 (every cell its own range),
            // 0.2212 at 3, 0.2086 at 7, 0.2073 at 10, 0.2098 at 14 and 20; 1-NN over actions
            // 0.2265. At 10 with the displacements only: 0.1916 mm, 0.80° (0.79° at 0, 0.98°
            // with every output widened). README, "Fourth round".
            clamp_min_events: 10,
            // Session 30 (README, "Eighteenth round"), fixed scene, clean, long-term:
            // `check predictions`' sets (seeds 1 / 2 / 3) 0.1854 / 0.1770 / 0.1672 mm at 0 →
            // 0.1613 / 0.1467 / 0.1592 at 0.05 (0.1692 / 0.1750 / 0.1598 at 0.02); the
            // issue's protocol (3 × 300) seeds 1 / 2 / 3 0.1660 / 0.1667 / 0.1915 → 0.1621 /
            // 0.1628 / 0.1761 mm; the rotations widened too made the orientations 12–19% worse.
            rollout_clamp_margin: 0.05,
            bandwidth: 0.02,
            first_steps: true,
            // The varied scene's falls: a query near its cell's edge may be nearer the events
            // of a neighbouring cell, whose map then answers (README, "Seventh round").
            // `experiment push --trials 100,250,500 --mode online --repeats 3
            // --validation-sets 3 --validation-trials 200 --seed 1`, at 500: one-step 0.1329 →
            // 0.1270 mm, 0.577 → 0.527° (fixed scene 0.0215 → 0.0206 mm); long-term 5.500 →
            // 5.524 mm (fixed 0.204 → 0.190).
            neighbour_cells: true,
            // Session 17, 300 trials seed 3, 200 validation trials (README, "Ninth round"),
            // one-step, cuts 0 / 1 / 2 / 3 / 4 / 6 / 8: varied 0.404 / 0.375 / 0.332 / 0.312 /
            // 0.295 / 0.290 / 0.290° (k-NN 0.278°), fixed 0.0242 / 0.0228 / 0.0218 / 0.0211 /
            // 0.0206 / 0.0210 mm. Rollouts pooled across 3 or more cuts were 5–7% worse on the
            // fixed scene (0.296 → 0.310 mm), so they do not pool.
            pooled_cuts: 4,
            // Session 18 (README, "Tenth round"): through the service, long-term varied 4.644 →
            // 3.816 mm, with `--noise` 8.670 → 6.900 mm (5-NN over actions 7.225), fixed
            // 0.183 → 0.207 mm (1-NN 0.228), fixed `--noise` 2.904 → 2.419 mm.
            rollout_cuts: 4,
            // Before the finger touches it the polyflap settles by at most 0.033 mm and 0.008°
            // per step, pushed it moves by ~2 mm: 0.1 mm (and 1 mrad) tells them apart. On the
            // dev split (500 trials seed 11, 300 validation seed 12, clean) the pre-contact
            // long-term error of t1..t3 went from 0.004/0.010/0.017 mm to 0.000/0.001/0.001,
            // long-term 0.2095 → 0.2070 mm, one-step 0.0238 → 0.0234 (0.3 mm: 0.2067, 0.0234).
            // Tracker noise (1 mm) leaves no event within it.
            rest_tolerance: 1e-4,
            // Session 21 (README, "Twelfth round"): with 1 mm of tracker noise no smoothed
            // event fell within 0.1 mm, and the rollouts of a resting polyflap drifted by ~0.5
            // mm per step before the finger touched it. Long-term on the noisy varied scene
            // (300 trials, 150 validation trials, one learner, the smoother's start window
            // shifted): 0.5 / 1 / 2 / 3 deviations 7.57 / 7.44 / 7.31 / 7.50 mm against 7.64
            // without (5-NN over actions 7.30 mm).
            rest_noise: 2.0,
            // Session 19 (README, "Eleventh round"): the fixed scene's rollouts of flips landed
            // 1–5.5° off the face. The issue's fixed protocol, long-term orientation: 0.80°
            // unsnapped, 0.745° within 6°, 0.737° within 10° and 15° (1-NN over actions 0.744°).
            rest_snap: 10f64.to_radians(),
            // Session 11, 300 trials seed 3, 200 validation trials: varied scene one-step
            // 0.2637 → 0.1108 mm (k-NN 0.1407), fixed 0.0276 → 0.0285 mm; README.
            residual_carry: 1.0,
            // Session 31 (README, issue 12's nineteenth round): clean fixed scene, long-term,
            // `check predictions`' sets seeds 1 / 2 / 3 0.1613 / 0.1467 / 0.1592 → 0.1543 /
            // 0.1431 / 0.1578 mm, three others 0.1477 / 0.1728 / 0.1647 → 0.1428 / 0.1728 /
            // 0.1617; varied, seed 1 3.795 → 3.739 mm.
            contact_push: true,
            // Session 32 (README, issue 12's twentieth round): clean fixed scene, long-term,
            // `check predictions`' sets seeds 1 / 2 / 3 0.1543 / 0.1431 / 0.1578 → 0.1477 /
            // 0.1394 / 0.1528 mm, three others 0.1428 / 0.1728 / 0.1617 → 0.1437 / 0.1648 /
            // 0.1511; varied, seed 1 3.739 → 3.701 mm.
            contact_choice: true,
        }
    }
}

/// One node's affine map as a store's rows keep it (and as a fit builds it): the numbers that
/// grow with its events in arrays of their own. In memory, [`LocalMaps`] packs them into one
/// pool per region ([`LocalMap`]); a row reads and writes this form, so rows of every version
/// load and are written byte for byte as before.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct LocalMapRow {
    /// z̄_x.
    #[serde(with = "crate::io::fixed::f32s")]
    pub centre: [f32; REGRESSOR_DIM],
    /// c_x.
    #[serde(with = "crate::io::fixed::f64s")]
    pub offset: [f64; OUTPUT_DIM],
    /// A_x, row-major REGRESSOR_DIM × OUTPUT_DIM; empty when the cell keeps
    /// [`LocalMapRow::gain`] instead.
    #[serde(with = "crate::io::packed")]
    pub slope: Vec<f64>,
    /// The slope of a cell with fewer events n than REGRESSOR_DIM, as its exact low-rank
    /// form: the ridge solution shrunk towards the region's slope A_R is
    /// A_x = A_R + Z_cᵀ G, G = (Z_c Z_cᵀ + λI)⁻¹ (O_c − Z_c A_R) (Woodbury), with Z_c the
    /// cell's centred events (rows of [`LocalMapRow::events`] minus z̄_x) and O_c its centred
    /// outputs. G is n × OUTPUT_DIM, row-major: a cell of 3 events keeps 18 numbers instead
    /// of 198, the same map up to rounding. Empty: `slope` holds A_x.
    #[serde(default)]
    #[serde(with = "crate::io::packed32")]
    pub gain: Vec<f32>,
    /// Per output dimension, the clamp range (see [`LocalMapParams::clamp_margin`]); `None`:
    /// none.
    #[serde(default)]
    #[serde(with = "crate::io::fixed::optional_f64s")]
    pub lo: Option<[f64; OUTPUT_DIM]>,
    #[serde(default)]
    #[serde(with = "crate::io::fixed::optional_f64s")]
    pub hi: Option<[f64; OUTPUT_DIM]>,
    /// The cell's events z_e (row-major, REGRESSOR_DIM each) and their residuals
    /// r_e = o_e − (c + A(z_e − z̄)) (OUTPUT_DIM each), for the event correction (and the
    /// events for a low-rank slope, [`LocalMapRow::gain`]).
    #[serde(default)]
    #[serde(with = "crate::io::packed32")]
    pub events: Vec<f32>,
    #[serde(default)]
    #[serde(with = "crate::io::packed32")]
    pub residuals: Vec<f32>,
    /// Per event, whether the object was left to itself (its motions o(t−1) and o(t) both
    /// within [`Rest::tolerance`] of no motion: at rest, or settling before the finger touches
    /// it); empty: no event is. Such an event's slot in `residuals` holds its output o_e, and it
    /// stands for o_e in the event correction instead of being moved along the cell's slope: an
    /// untouched object does not move with the finger's pose or the action, while a cell's
    /// slope, fitted mostly on pushed events, makes it drift.
    #[serde(default)]
    pub at_rest: Vec<bool>,
}

/// One node's affine map in memory: its fixed-size parts inline, and where its events,
/// residuals and low-rank gain (a row's `LocalMapRow`) lie in its region's pool
/// ([`LocalMaps::events_of`], [`LocalMaps::at_rest_of`]). A region's maps are most of a
/// model's memory: three arrays per cell would be three allocations and five headers for each
/// of ~92,000 cells at 20,000 trials, long-lived small chunks scattered among a training run's
/// temporaries; one pool per region is one allocation.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalMap {
    pub centre: [f32; REGRESSOR_DIM],
    pub offset: [f64; OUTPUT_DIM],
    pub slope: Vec<f64>,
    pub lo: Option<[f64; OUTPUT_DIM]>,
    pub hi: Option<[f64; OUTPUT_DIM]>,
    span: Span,
}

/// Where a cell's arrays lie: `events`, `residuals` and `gain` values one after another from
/// `start` in the pool, and `at_rest` flags from `rest` in the flags.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Span {
    start: u32,
    events: u32,
    residuals: u32,
    gain: u32,
    rest: u32,
    rest_len: u32,
}

/// A cell's map with its arrays, wherever they are kept: what predictions compute on.
#[derive(Clone, Copy, Debug)]
struct Cell<'a> {
    centre: &'a [f32; REGRESSOR_DIM],
    offset: &'a [f64; OUTPUT_DIM],
    slope: &'a [f64],
    gain: &'a [f32],
    lo: Option<&'a [f64; OUTPUT_DIM]>,
    hi: Option<&'a [f64; OUTPUT_DIM]>,
    events: &'a [f32],
    residuals: &'a [f32],
    at_rest: &'a [bool],
}

impl LocalMapRow {
    fn cell(&self) -> Cell<'_> {
        Cell {
            centre: &self.centre,
            offset: &self.offset,
            slope: &self.slope,
            gain: &self.gain,
            lo: self.lo.as_ref(),
            hi: self.hi.as_ref(),
            events: &self.events,
            residuals: &self.residuals,
            at_rest: &self.at_rest,
        }
    }
}

/// Radius (metres) at which a rotation counts as a displacement for
/// [`LocalMapParams::rest_tolerance`]: about the size of the scene's objects.
pub const REST_RADIUS: f64 = 0.1;

/// The normalised output of no motion and the tolerance of a rest event (normalised units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rest {
    pub output: [f64; OUTPUT_DIM],
    pub tolerance: [f64; OUTPUT_DIM],
}

impl Rest {
    fn holds(&self, o: &[f64]) -> bool {
        o.iter()
            .zip(&self.output)
            .zip(&self.tolerance)
            .all(|((o, r), t)| (o - r).abs() <= *t)
    }
}

/// How a map keeps the numbers that grow with its events (events, residuals, low-rank gain,
/// centre): an f32 is exact to 6·10⁻⁸ of the value, far below any scale the maps resolve (the
/// event correction's bandwidth is 0.02 in normalised units), and it halves what is most of a
/// region's memory and of its stored row. Arithmetic stays in f64.
fn single(v: f64) -> f32 {
    v as f32
}

/// ‖z_e − z‖² with z_e as a map keeps it.
fn squared_distance(ze: &[f32], z: &[f64]) -> f64 {
    ze.iter()
        .zip(z)
        .map(|(a, b)| {
            let d = f64::from(*a) - b;
            d * d
        })
        .sum()
}

/// The event correction: with w_e = exp(−‖z − z_e‖² / 2h²) and W = Σ w_e, the kernel-weighted
/// residuals of the moving events Σ_{moving} w_e r_e / W, the rest events' outputs
/// Σ_{rest} w_e o_e / W and their share of the weight ρ = Σ_{rest} w_e / W; zeros without
/// events (or h = 0). Without rest events the first is Σ w_e r_e / Σ w_e.
fn event_correction(
    events: &[f32],
    residuals: &[f32],
    at_rest: &[bool],
    z: &[f64],
    h: f64,
) -> ([f64; OUTPUT_DIM], [f64; OUTPUT_DIM], f64) {
    let mut out = [0.0; OUTPUT_DIM];
    let mut still = [0.0; OUTPUT_DIM];
    if h <= 0.0 || events.is_empty() {
        return (out, still, 0.0);
    }
    let n = events.len() / REGRESSOR_DIM;
    let mut d2 = [0.0f64; 64];
    let mut dists: Vec<f64>;
    let d2: &mut [f64] = if n <= 64 {
        &mut d2[..n]
    } else {
        dists = vec![0.0; n];
        &mut dists
    };
    let mut min = f64::INFINITY;
    for (e, d) in d2.iter_mut().enumerate() {
        let ze = &events[e * REGRESSOR_DIM..(e + 1) * REGRESSOR_DIM];
        *d = squared_distance(ze, z);
        min = min.min(*d);
    }
    if !min.is_finite() {
        return (out, still, 0.0);
    }
    let inv = 1.0 / (2.0 * h * h);
    let mut total = 0.0;
    let mut rest = 0.0;
    for (e, d) in d2.iter().enumerate() {
        if !d.is_finite() {
            continue;
        }
        let w = (-(d - min) * inv).exp();
        total += w;
        let acc = if at_rest.get(e).copied().unwrap_or(false) {
            rest += w;
            &mut still
        } else {
            &mut out
        };
        for (o, r) in acc
            .iter_mut()
            .zip(&residuals[e * OUTPUT_DIM..(e + 1) * OUTPUT_DIM])
        {
            *o += w * f64::from(*r);
        }
    }
    out.iter_mut().for_each(|o| *o /= total);
    if rest > 0.0 {
        still.iter_mut().for_each(|o| *o /= total);
    }
    (out, still, rest / total)
}

impl Cell<'_> {
    /// The affine prediction plus the event correction: with the rest events' share ρ of the
    /// kernel weight (see [`LocalMapRow::at_rest`]),
    /// ô = (1 − ρ)(c + A(z − z̄)) + Σ_{moving} w_e r_e / W + Σ_{rest} w_e o_e / W, the
    /// affine map plus the correction when no event is at rest.
    fn apply(
        &self,
        z: &[f64],
        h: f64,
        region_slope: &[f64],
        widen: &[f64; OUTPUT_DIM],
    ) -> [f64; OUTPUT_DIM] {
        let mut o = self.affine(z, region_slope);
        let (c, still, rho) = event_correction(self.events, self.residuals, self.at_rest, z, h);
        if rho > 0.0 {
            for ((ok, ck), sk) in o.iter_mut().zip(c).zip(still) {
                *ok = (1.0 - rho) * *ok + ck + sk;
            }
        } else {
            for (ok, ck) in o.iter_mut().zip(c) {
                *ok += ck;
            }
        }
        self.finish(o, widen)
    }

    /// c + A(z − z̄), A the cell's slope (with a low-rank one, `region_slope` plus its
    /// correction).
    fn affine(&self, z: &[f64], region_slope: &[f64]) -> [f64; OUTPUT_DIM] {
        let mut o = *self.offset;
        let slope = if self.gain.is_empty() {
            self.slope
        } else {
            region_slope
        };
        for (k, (zk, ck)) in z.iter().zip(self.centre).enumerate() {
            let d = zk - f64::from(*ck);
            if d == 0.0 {
                continue;
            }
            let row = &slope[k * OUTPUT_DIM..(k + 1) * OUTPUT_DIM];
            for (ok, a) in o.iter_mut().zip(row) {
                *ok += a * d;
            }
        }
        // (Z_cᵀ G)ᵀ(z − z̄) = Gᵀ (Z_c (z − z̄)).
        for (ze, g) in self
            .events
            .chunks_exact(REGRESSOR_DIM)
            .zip(self.gain.chunks_exact(OUTPUT_DIM))
        {
            let p: f64 = ze
                .iter()
                .zip(self.centre)
                .zip(z)
                .map(|((&e, &c), zk)| {
                    let c = f64::from(c);
                    (f64::from(e) - c) * (zk - c)
                })
                .sum();
            for (ok, gk) in o.iter_mut().zip(g) {
                *ok += p * f64::from(*gk);
            }
        }
        o
    }

    /// `o` made finite and clamped to the cell's range, widened on each side by `widen`.
    fn finish(&self, mut o: [f64; OUTPUT_DIM], widen: &[f64; OUTPUT_DIM]) -> [f64; OUTPUT_DIM] {
        // A query far outside anything seen (a pose of 1e308 m reaches the API as a finite
        // number) overflows the affine part to ±inf or NaN: fall back to the cell's mean motion.
        for (ok, ck) in o.iter_mut().zip(self.offset) {
            if !ok.is_finite() {
                *ok = *ck;
            }
        }
        if let (Some(lo), Some(hi)) = (self.lo, self.hi) {
            for (((ok, lo), hi), w) in o.iter_mut().zip(lo).zip(hi).zip(widen) {
                *ok = ok.clamp(lo - w, hi + w);
            }
        }
        o
    }
}

/// The maps of one region: one per input node, and the region's map for nodes without events.
/// Stored as `LocalMapsRow`, the same fields with each cell's arrays of its own.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(from = "LocalMapsRow")]
pub struct LocalMaps {
    pub nodes: Vec<Option<LocalMap>>,
    pub region: LocalMap,
    /// Bandwidth h of the event correction: a node's affine prediction plus the kernel-weighted
    /// mean of its events' residuals, Σ w_e r_e / Σ w_e, w_e = exp(−‖z − z_e‖²/2h²). As
    /// h → ∞ this is the affine map (its residuals average to zero); as h → 0 it is the nearest
    /// event of the cell moved along the cell's slope. 0: off.
    pub bandwidth: f64,
    /// Per node, its neighbours in the input quantizer's graph: with
    /// [`LocalMapParams::neighbour_cells`] the event correction also weighs their events (each
    /// with its own node's map), as Fritzke's network adapts the winner and its neighbours.
    pub neighbours: Vec<Vec<u32>>,
    /// Every cell's events, residuals and gain (see [`Span`]), without spare capacity: a
    /// published model keeps its maps for as long as it serves.
    pool: Vec<f32>,
    rest: Vec<bool>,
    /// Where the region's fingers touched their objects ([`super::contact::contact_points`],
    /// [`super::contact::CONTACT_POINT_DIM`] numbers each); empty: no contact is checked.
    pub contact: Vec<f32>,
}

/// [`LocalMaps`] as a store's rows keep it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct LocalMapsRow {
    nodes: Vec<Option<LocalMapRow>>,
    region: LocalMapRow,
    #[serde(default)]
    bandwidth: f64,
    #[serde(default)]
    neighbours: Vec<Vec<u32>>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[serde(with = "crate::io::packed32")]
    contact: Vec<f32>,
}

impl From<LocalMapsRow> for LocalMaps {
    fn from(row: LocalMapsRow) -> LocalMaps {
        let cells = row
            .nodes
            .iter()
            .flatten()
            .chain(std::iter::once(&row.region));
        let (values, flags) = cells.fold((0, 0), |(v, f), m| {
            (
                v + m.events.len() + m.residuals.len() + m.gain.len(),
                f + m.at_rest.len(),
            )
        });
        let mut pool = Vec::with_capacity(values);
        let mut rest = Vec::with_capacity(flags);
        let mut pack = |m: LocalMapRow| {
            // A region's pool holds the events of at most its reservoir's trials.
            let at = |n: usize| u32::try_from(n).expect("a region's maps fit in u32 indices");
            let span = Span {
                start: at(pool.len()),
                events: at(m.events.len()),
                residuals: at(m.residuals.len()),
                gain: at(m.gain.len()),
                rest: at(rest.len()),
                rest_len: at(m.at_rest.len()),
            };
            pool.extend_from_slice(&m.events);
            pool.extend_from_slice(&m.residuals);
            pool.extend_from_slice(&m.gain);
            rest.extend_from_slice(&m.at_rest);
            LocalMap {
                centre: m.centre,
                offset: m.offset,
                slope: m.slope,
                lo: m.lo,
                hi: m.hi,
                span,
            }
        };
        let nodes = row.nodes.into_iter().map(|m| m.map(&mut pack)).collect();
        let region = pack(row.region);
        LocalMaps {
            nodes,
            region,
            bandwidth: row.bandwidth,
            neighbours: row.neighbours,
            pool,
            rest,
            contact: row.contact,
        }
    }
}

/// Written as its row, made from the pool without copying the maps first.
impl Serialize for LocalMaps {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        LocalMapsRow::from(self).serialize(s)
    }
}

impl From<&LocalMaps> for LocalMapsRow {
    fn from(maps: &LocalMaps) -> LocalMapsRow {
        let unpack = |m: &LocalMap| {
            let c = maps.cell(m);
            LocalMapRow {
                centre: m.centre,
                offset: m.offset,
                slope: m.slope.clone(),
                gain: c.gain.to_vec(),
                lo: m.lo,
                hi: m.hi,
                events: c.events.to_vec(),
                residuals: c.residuals.to_vec(),
                at_rest: c.at_rest.to_vec(),
            }
        };
        LocalMapsRow {
            nodes: maps.nodes.iter().map(|m| m.as_ref().map(unpack)).collect(),
            region: unpack(&maps.region),
            bandwidth: maps.bandwidth,
            neighbours: maps.neighbours.clone(),
            contact: maps.contact.clone(),
        }
    }
}

/// Builds z(t) = [i(t), s(t), o(t−1), δa(t)] (normalised parts; δa in the units of the
/// output's positions).
pub fn regressor(
    input: &[f64],
    state: &[f64],
    prev_output: &[f64],
    finger_step: &[f64; FINGER_STEP_DIM],
) -> [f64; REGRESSOR_DIM] {
    let mut z = [0.0; REGRESSOR_DIM];
    z[..INPUT_DIM].copy_from_slice(input);
    z[INPUT_DIM..INPUT_DIM + STATE_DIM].copy_from_slice(state);
    z[INPUT_DIM + STATE_DIM..INPUT_DIM + STATE_DIM + OUTPUT_DIM].copy_from_slice(prev_output);
    z[INPUT_DIM + STATE_DIM + OUTPUT_DIM..].copy_from_slice(finger_step);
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

    /// A map with this cell's centre, offset and clamp range (`margin[j]` widens the range of
    /// output j on each side), and no slope yet.
    fn centred(&self, margin: &[f64]) -> LocalMapRow {
        let n = self.n as f64;
        LocalMapRow {
            centre: std::array::from_fn(|i| (self.sz[i] / n) as f32),
            offset: std::array::from_fn(|j| self.so[j] / n),
            slope: Vec::new(),
            gain: Vec::new(),
            lo: Some(std::array::from_fn(|j| self.lo[j] - margin[j])),
            hi: Some(std::array::from_fn(|j| self.hi[j] + margin[j])),
            events: Vec::new(),
            residuals: Vec::new(),
            at_rest: Vec::new(),
        }
    }

    /// [`Moments::fit`] in its low-rank form ([`LocalMapRow::gain`]) from the cell's own events
    /// (the ones these moments were summed over, in order).
    fn fit_low_rank(
        &self,
        events: &[(&[f64], &[f64])],
        ridge: f64,
        prior: &DMatrix<f64>,
        margin: &[f64],
    ) -> Option<LocalMapRow> {
        if self.n == 0 || events.len() != self.n {
            return None;
        }
        let mut map = self.centred(margin);
        let k = events.len();
        let zc = DMatrix::from_fn(k, REGRESSOR_DIM, |e, i| {
            f64::from(single(events[e].0[i])) - f64::from(map.centre[i])
        });
        let oc = DMatrix::from_fn(k, OUTPUT_DIM, |e, j| events[e].1[j] - map.offset[j]);
        let mut gram = &zc * zc.transpose();
        let lambda = ridge * self.n as f64;
        for e in 0..k {
            gram[(e, e)] += lambda;
        }
        let gain = gram.cholesky()?.solve(&(oc - &zc * prior));
        map.gain = (0..k)
            .flat_map(|e| (0..OUTPUT_DIM).map(move |j| (e, j)))
            .map(|(e, j)| gain[(e, j)] as f32)
            .collect();
        if map.gain.iter().any(|v| !v.is_finite()) {
            return None;
        }
        map.events = events
            .iter()
            .flat_map(|(z, _)| z.iter().map(|&v| single(v)))
            .collect();
        Some(map)
    }

    /// The ridge fit shrunk towards `prior` (REGRESSOR_DIM × OUTPUT_DIM).
    /// `margin[j]` widens the clamp range of output j on each side.
    fn fit(&self, ridge: f64, prior: &DMatrix<f64>, margin: &[f64]) -> Option<LocalMapRow> {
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
        Some(LocalMapRow {
            slope: flat,
            ..self.centred(margin)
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
        Self::fit_with_rest(q_in, events, params, None)
    }

    /// [`Self::fit`], marking the events at rest by `rest` (see [`LocalMaps::at_rest_of`]).
    pub fn fit_with_rest<'a>(
        q_in: &RobustGng,
        events: impl Iterator<Item = (&'a [f64], &'a [f64])> + Clone,
        params: &LocalMapParams,
        rest: Option<&Rest>,
    ) -> Option<LocalMaps> {
        let events: Vec<(&[f64], &[f64])> = events.collect();
        let cells: Vec<usize> = events
            .iter()
            .map(|(z, _)| q_in.quantize(&z[..INPUT_DIM]))
            .collect();
        let mut all = Moments::new();
        let mut per_node: Vec<Moments> = (0..q_in.len()).map(|_| Moments::new()).collect();
        let mut members: Vec<Vec<(&[f64], &[f64])>> = vec![Vec::new(); q_in.len()];
        for (&(z, o), &x) in events.iter().zip(&cells) {
            all.add(z, o);
            per_node[x].add(z, o);
            members[x].push((z, o));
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
        let mut nodes: Vec<Option<LocalMapRow>> = per_node
            .iter()
            .zip(&members)
            .map(|(m, own)| {
                // Fewer events than regressor dimensions: the low-rank form is smaller.
                let mut map = if m.n < REGRESSOR_DIM {
                    m.fit_low_rank(own, params.node_ridge, &prior, &margin)?
                } else {
                    m.fit(params.node_ridge, &prior, &margin)?
                };
                if m.n < params.clamp_min_events {
                    let p = OUTPUT_POSITION_DIM;
                    if let (Some(lo), Some(hi), Some(rlo), Some(rhi)) =
                        (&mut map.lo, &mut map.hi, &region.lo, &region.hi)
                    {
                        lo[..p].copy_from_slice(&rlo[..p]);
                        hi[..p].copy_from_slice(&rhi[..p]);
                    }
                }
                Some(map)
            })
            .collect();
        // The events and residuals of each cell, for the event correction.
        let bandwidth = params.bandwidth.max(0.0);
        if bandwidth > 0.0 {
            for (&(z, o), &x) in events.iter().zip(&cells) {
                if let Some(Some(m)) = nodes.get_mut(x) {
                    let p = m.cell().affine(z, &region.slope);
                    // A low-rank cell holds its events already.
                    if m.gain.is_empty() {
                        m.events.extend(z.iter().map(|&v| single(v)));
                    }
                    let prev = &z[INPUT_DIM + STATE_DIM..INPUT_DIM + STATE_DIM + OUTPUT_DIM];
                    let still = rest.is_some_and(|r| r.holds(prev) && r.holds(o));
                    if still {
                        m.residuals.extend(o.iter().map(|&v| single(v)));
                    } else {
                        m.residuals
                            .extend(p.iter().zip(o).map(|(p, o)| single(o - p)));
                    }
                    if rest.is_some() {
                        m.at_rest.push(still);
                    }
                }
            }
            // Cells without a rest event keep no flags (nor the models saved before them).
            for m in nodes.iter_mut().flatten() {
                if !m.at_rest.iter().any(|&r| r) {
                    m.at_rest = Vec::new();
                }
            }
        }

        let mut neighbours = Vec::new();
        if params.neighbour_cells {
            neighbours = vec![Vec::new(); q_in.len()];
            for (a, b) in q_in.edges() {
                neighbours[a].push(b as u32);
                neighbours[b].push(a as u32);
            }
        }
        Some(LocalMaps::from(LocalMapsRow {
            nodes,
            region,
            bandwidth,
            neighbours,
            contact: Vec::new(),
        }))
    }

    /// `m` (one of these maps') with its arrays.
    fn cell<'m>(&'m self, m: &'m LocalMap) -> Cell<'m> {
        let Span {
            start,
            events,
            residuals,
            gain,
            rest,
            rest_len,
        } = m.span;
        let (start, events, residuals) = (start as usize, events as usize, residuals as usize);
        let values = &self.pool[start..start + events + residuals + gain as usize];
        let (events, values) = values.split_at(events);
        let (residuals, gain) = values.split_at(residuals);
        Cell {
            centre: &m.centre,
            offset: &m.offset,
            slope: &m.slope,
            gain,
            lo: m.lo.as_ref(),
            hi: m.hi.as_ref(),
            events,
            residuals,
            at_rest: &self.rest[rest as usize..(rest + rest_len) as usize],
        }
    }

    /// Node `x`'s events: REGRESSOR_DIM values each, row-major (empty without a map there).
    pub fn events_of(&self, x: usize) -> &[f32] {
        self.nodes
            .get(x)
            .and_then(Option::as_ref)
            .map_or(&[], |m| self.cell(m).events)
    }

    /// Node `x`'s at-rest flags, one per event: whether the object was left to itself (see
    /// [`LocalMapParams::rest_tolerance`]), so that the event stands for its own output in the
    /// event correction; empty when no event is.
    pub fn at_rest_of(&self, x: usize) -> &[bool] {
        self.nodes
            .get(x)
            .and_then(Option::as_ref)
            .map_or(&[], |m| self.cell(m).at_rest)
    }

    /// ô(t) (normalised) for an event whose input falls in node `x`.
    pub fn predict(&self, x: usize, z: &[f64]) -> [f64; OUTPUT_DIM] {
        self.predict_pooled(x, z, &[], 0.0)
    }

    /// How far a clamp is widened on each side for `share`: that share of the region's range of
    /// displacements (rotations are not widened).
    fn widening(&self, share: f64) -> [f64; OUTPUT_DIM] {
        let mut w = [0.0; OUTPUT_DIM];
        if share > 0.0
            && let (Some(lo), Some(hi)) = (&self.region.lo, &self.region.hi)
        {
            for j in 0..OUTPUT_POSITION_DIM {
                w[j] = share * (hi[j] - lo[j]);
            }
        }
        w
    }

    /// Node `x`'s map and those of its graph neighbours, each with its region's slope (a
    /// low-rank cell's map needs it).
    fn cells_around<'m>(&'m self, x: usize, out: &mut Vec<(Cell<'m>, &'m [f64])>) {
        let around = self.neighbours.get(x).map_or(&[][..], Vec::as_slice);
        for c in std::iter::once(x).chain(around.iter().map(|&c| c as usize)) {
            if let Some(Some(m)) = self.nodes.get(c) {
                out.push((self.cell(m), &self.region.slope));
            }
        }
    }

    /// [`Self::predict`] with the event correction also weighing the events of other regions'
    /// maps: `pooled` pairs each with the node its own input quantizer gives the query, whose
    /// cell and neighbours are weighed as this region's are. Every clamp is widened on each
    /// side by `widen` of the region's range of displacements
    /// ([`LocalMapParams::rollout_clamp_margin`]; 0 for a one-step prediction).
    pub fn predict_pooled(
        &self,
        x: usize,
        z: &[f64],
        pooled: &[(&LocalMaps, usize)],
        widen: f64,
    ) -> [f64; OUTPUT_DIM] {
        let widen = self.widening(widen);
        let Some(Some(own)) = self.nodes.get(x) else {
            return self.cell(&self.region).apply(z, 0.0, &[], &widen);
        };
        let own = self.cell(own);
        if self.bandwidth <= 0.0 || self.neighbours.get(x).is_none() {
            return own.apply(z, self.bandwidth, &self.region.slope, &widen);
        }
        // The events of the node and of its neighbours (and of the pooled regions' cells), each
        // from its own node's map: Σ w_e (c_{x_e} + A_{x_e}(z − z̄_{x_e}) + r_e) / Σ w_e, clamped
        // to the range of the cells that contributed.
        let mut cells: Vec<(Cell, &[f64])> = Vec::with_capacity(8 * (1 + pooled.len()));
        self.cells_around(x, &mut cells);
        for (maps, px) in pooled {
            maps.cells_around(*px, &mut cells);
        }
        cells.retain(|(m, _)| !m.events.is_empty());
        if cells.is_empty() {
            return own.apply(z, self.bandwidth, &self.region.slope, &widen);
        }
        let mut d2: Vec<(usize, usize, f64)> = Vec::with_capacity(16);
        let mut min = f64::INFINITY;
        for (c, (m, _)) in cells.iter().enumerate() {
            for (e, ze) in m.events.chunks_exact(REGRESSOR_DIM).enumerate() {
                let d = squared_distance(ze, z);
                min = min.min(d);
                d2.push((c, e, d));
            }
        }
        if !min.is_finite() {
            return own.apply(z, self.bandwidth, &self.region.slope, &widen);
        }
        let inv = 1.0 / (2.0 * self.bandwidth * self.bandwidth);
        // A cell's affine map only for the cells one of whose moving events weighs: most of the
        // neighbours' events are far from the query (a third of a rollout's time went to maps
        // whose weight was nil).
        let mut affine: Vec<Option<[f64; OUTPUT_DIM]>> = vec![None; cells.len()];
        let mut o = [0.0; OUTPUT_DIM];
        let mut total = 0.0;
        let mut lo = [f64::INFINITY; OUTPUT_DIM];
        let mut hi = [f64::NEG_INFINITY; OUTPUT_DIM];
        for &(c, e, d) in &d2 {
            let w = (-(d - min) * inv).exp();
            if w < 1e-12 {
                continue;
            }
            total += w;
            let r = &cells[c].0.residuals[e * OUTPUT_DIM..(e + 1) * OUTPUT_DIM];
            if cells[c].0.at_rest.get(e).copied().unwrap_or(false) {
                for j in 0..OUTPUT_DIM {
                    o[j] += w * f64::from(r[j]);
                }
            } else {
                let (m, slope) = &cells[c];
                let a = affine[c].get_or_insert_with(|| m.affine(z, slope));
                for j in 0..OUTPUT_DIM {
                    o[j] += w * (a[j] + f64::from(r[j]));
                }
            }
            if let (Some(clo), Some(chi)) = (cells[c].0.lo, cells[c].0.hi) {
                for j in 0..OUTPUT_DIM {
                    lo[j] = lo[j].min(clo[j]);
                    hi[j] = hi[j].max(chi[j]);
                }
            }
        }
        for j in 0..OUTPUT_DIM {
            o[j] /= total;
            if !o[j].is_finite() {
                o[j] = own.offset[j];
            }
            if lo[j] <= hi[j] {
                o[j] = o[j].clamp(lo[j] - widen[j], hi[j] + widen[j]);
            }
        }
        o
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
                bandwidth: 0.0,
                ..LocalMapParams::default()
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
        // A single region-wide map cannot fit both laws (without the event correction).
        let one = quantizer(&[a]);
        let pooled = LocalMaps::fit(
            &one,
            data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
            &LocalMapParams {
                bandwidth: 0.0,
                ..LocalMapParams::default()
            },
        )
        .unwrap();
        let worst = data
            .iter()
            .map(|(z, o)| (pooled.predict(0, z)[0] - o[0]).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.1, "{worst}");
    }

    #[test]
    fn a_low_rank_slope_is_the_full_ridge_solution() {
        // Deterministic pseudo-random events: a cell of n < REGRESSOR_DIM events, a prior slope.
        let mut x = 0.5f64;
        let mut next = || {
            x = (x * 3.7 + 0.1).fract();
            x - 0.5
        };
        let prior_flat: Vec<f64> = (0..REGRESSOR_DIM * OUTPUT_DIM).map(|_| next()).collect();
        let prior = DMatrix::from_row_slice(REGRESSOR_DIM, OUTPUT_DIM, &prior_flat);
        for n in [1, 2, 5, 20] {
            let data: Vec<(Vec<f64>, Vec<f64>)> = (0..n)
                .map(|_| {
                    let z: Vec<f64> = (0..REGRESSOR_DIM).map(|_| next()).collect();
                    let o: Vec<f64> = (0..OUTPUT_DIM).map(|_| next()).collect();
                    (z, o)
                })
                .collect();
            let events: Vec<(&[f64], &[f64])> = data
                .iter()
                .map(|(z, o)| (z.as_slice(), o.as_slice()))
                .collect();
            let mut m = Moments::new();
            for (z, o) in &events {
                m.add(z, o);
            }
            let margin = [0.0; OUTPUT_DIM];
            let full = m.fit(1e-3, &prior, &margin).unwrap();
            let low = m.fit_low_rank(&events, 1e-3, &prior, &margin).unwrap();
            assert_eq!(low.gain.len(), n * OUTPUT_DIM);
            assert!(low.slope.is_empty());
            for _ in 0..10 {
                let z: Vec<f64> = (0..REGRESSOR_DIM).map(|_| 2.0 * next()).collect();
                let (a, b) = (
                    full.cell().affine(&z, &[]),
                    low.cell().affine(&z, &prior_flat),
                );
                // The same map up to the f32 in which a cell keeps its events and gain.
                for j in 0..OUTPUT_DIM {
                    assert!((a[j] - b[j]).abs() < 1e-6, "n = {n}: {a:?} against {b:?}");
                }
            }
        }
    }

    #[test]
    fn an_overflowing_query_falls_back_to_the_cell_mean() {
        let map = LocalMapRow {
            centre: [0.0; REGRESSOR_DIM],
            offset: [0.5; OUTPUT_DIM],
            slope: vec![1.0; REGRESSOR_DIM * OUTPUT_DIM],
            gain: Vec::new(),
            lo: None,
            hi: None,
            events: Vec::new(),
            residuals: Vec::new(),
            at_rest: Vec::new(),
        };
        let mut z = vec![0.0; REGRESSOR_DIM];
        z[0] = f64::MAX;
        z[1] = f64::MAX;
        assert_eq!(
            map.cell().apply(&z, 0.0, &[], &[0.0; OUTPUT_DIM]),
            [0.5; OUTPUT_DIM]
        );
        z[0] = -f64::MAX;
        z[1] = -f64::MAX;
        assert_eq!(
            map.cell().apply(&z, 0.0, &[], &[0.0; OUTPUT_DIM]),
            [0.5; OUTPUT_DIM]
        );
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
                o[OUTPUT_POSITION_DIM] = z[1];
                (z, o)
            })
            .collect();
        let mut z = vec![0.0; REGRESSOR_DIM];
        z[0] = 1.0;
        z[1] = 0.3;
        data.push((z.clone(), vec![0.3, 0.0, 0.0, 0.3, 0.0, 0.0]));
        let maps = LocalMaps::fit(
            &q,
            data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
            &LocalMapParams {
                clamp_margin: 1.0,
                bandwidth: 0.0,
                ..LocalMapParams::default()
            },
        )
        .unwrap();
        z[1] = 0.5;
        let p = maps.predict(1, &z);
        assert!((p[0] - 0.5).abs() < 0.02, "{p:?}");
        // With no margin a cell of one event is clamped to the region's range of displacements
        // (by default: too few events to bound it), or, if asked, to its one output.
        let few = |clamp_min_events| {
            LocalMaps::fit(
                &q,
                data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
                &LocalMapParams {
                    clamp_margin: 0.0,
                    bandwidth: 0.0,
                    clamp_min_events,
                    ..LocalMapParams::default()
                },
            )
            .unwrap()
        };
        assert!((few(10).predict(1, &z)[0] - 0.5).abs() < 0.02);
        assert_eq!(few(1).predict(1, &z)[0], 0.3);
        // A rollout's clamp is widened by its share of the region's range of displacements
        // (−1 to 0.96), a rotation's is not.
        let widened = few(1).predict_pooled(1, &z, &[], 0.05);
        assert!(
            (widened[0] - (0.3 + 0.05 * 1.96)).abs() < 1e-12,
            "{widened:?}"
        );
        assert_eq!(widened[OUTPUT_POSITION_DIM], 0.3);
        // The region's range still bounds it: o[0] never exceeded 0.96 in the region.
        z[1] = 5.0;
        assert!((few(10).predict(1, &z)[0] - 0.96).abs() < 1e-12);
        assert!((few(10).predict_pooled(1, &z, &[], 0.05)[0] - (0.96 + 0.098)).abs() < 1e-12);
    }

    #[test]
    fn the_event_correction_finds_a_hinge_inside_one_cell() {
        // One cell whose output is a hinge of z[1] (0 before a contact at z[1] = 0, then
        // proportional): an affine map blends the two sides; with a small bandwidth each query
        // takes the residual of its nearest events, so it is right on both sides; a huge
        // bandwidth gives back the affine map.
        let mut a = [0.0; INPUT_DIM];
        a[0] = 1.0;
        let q = quantizer(&[a]);
        let data: Vec<(Vec<f64>, Vec<f64>)> = (0..41)
            .map(|i| {
                let mut z = vec![0.0; REGRESSOR_DIM];
                z[0] = 1.0;
                z[1] = (i as f64 - 20.0) / 20.0;
                let mut o = vec![0.0; OUTPUT_DIM];
                o[0] = z[1].max(0.0);
                (z, o)
            })
            .collect();
        let fit = |bandwidth: f64| {
            LocalMaps::fit(
                &q,
                data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
                &LocalMapParams {
                    bandwidth,
                    clamp_margin: 1.0,
                    ..LocalMapParams::default()
                },
            )
            .unwrap()
        };
        let worst = |maps: &LocalMaps| {
            (0..40)
                .map(|i| {
                    // Queries halfway between the events.
                    let mut z = vec![0.0; REGRESSOR_DIM];
                    z[0] = 1.0;
                    z[1] = (i as f64 - 19.5) / 20.0;
                    (maps.predict(0, &z)[0] - z[1].max(0.0)).abs()
                })
                .fold(0.0, f64::max)
        };
        let affine = fit(0.0);
        let sharp = fit(0.02);
        let wide = fit(1e6);
        // 41 events grew the cell's arrays one at a time; what a published model keeps is
        // exactly their size, in one pool.
        assert_eq!(sharp.events_of(0).len(), 41 * REGRESSOR_DIM);
        assert_eq!(sharp.pool.capacity(), sharp.pool.len());
        assert_eq!(sharp.pool.len(), 41 * (REGRESSOR_DIM + OUTPUT_DIM));
        assert!(worst(&affine) > 0.1, "{}", worst(&affine));
        assert!(worst(&sharp) < 0.03, "{}", worst(&sharp));
        let mut z = vec![0.0; REGRESSOR_DIM];
        z[0] = 1.0;
        z[1] = 0.3;
        assert!((wide.predict(0, &z)[0] - affine.predict(0, &z)[0]).abs() < 1e-9);
    }

    #[test]
    fn a_pooled_regions_nearer_events_answer_a_query_its_own_region_has_not_seen() {
        // Two regions of one cell each. Region a has seen only z[INPUT_DIM] = −1 with o = 0,
        // region b only z[INPUT_DIM] = +1 with o[0] = 1 (a fall seen next door).
        let fitted = |centre: f64, tail: f64| {
            let mut p = [0.0; INPUT_DIM];
            p[0] = centre;
            let q = quantizer(&[p]);
            let data: Vec<(Vec<f64>, Vec<f64>)> = (0..20)
                .map(|k| {
                    let mut z = vec![0.0; REGRESSOR_DIM];
                    z[0] = centre + 0.01 * (k as f64).sin();
                    z[1] = 0.01 * (k as f64).cos();
                    z[INPUT_DIM] = tail;
                    let mut o = vec![0.0; OUTPUT_DIM];
                    o[0] = if tail > 0.0 { 1.0 } else { 0.0 };
                    (z, o)
                })
                .collect();
            let maps = LocalMaps::fit(
                &q,
                data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
                &LocalMapParams::default(),
            )
            .unwrap();
            (q, maps)
        };
        let (_, a) = fitted(0.0, -1.0);
        let (qb, b) = fitted(0.1, 1.0);
        let query = |tail: f64| {
            let mut z = vec![0.0; REGRESSOR_DIM];
            z[INPUT_DIM] = tail;
            z
        };
        let z = query(1.0);
        let pooled = [(&b, qb.quantize(&z[..INPUT_DIM]))];
        assert!(a.predict(0, &z)[0].abs() < 1e-9);
        assert!((a.predict_pooled(0, &z, &pooled, 0.0)[0] - 1.0).abs() < 1e-3);
        // A query like the region's own events keeps their answer.
        let z = query(-1.0);
        assert!(a.predict_pooled(0, &z, &pooled, 0.0)[0].abs() < 1e-3);
    }

    #[test]
    fn a_query_at_the_edge_of_its_cell_takes_the_nearer_events_of_the_neighbouring_cell() {
        // Three clusters of inputs along input[0]; the quantizer's graph joins neighbours. The
        // middle cell's events all have z[INPUT_DIM] = −1 and o = 0, a neighbour's have
        // z[INPUT_DIM] = +1 and o[0] = 1. A query with the middle cell's input and the
        // neighbour's z[INPUT_DIM] is nearer the neighbour's events (squared distance about 1
        // against 4): only with `neighbour_cells` does the correction see them.
        let mut flat = Vec::new();
        for c in [-1.0, 0.0, 1.0] {
            for k in 0..60 {
                let mut p = [0.0; INPUT_DIM];
                p[0] = c + 0.02 * ((k as f64) * 0.7).sin();
                p[1] = 0.02 * ((k as f64) * 1.3).cos();
                flat.extend(p);
            }
        }
        let q = RobustGng::fit(
            &Points::new(INPUT_DIM, flat).unwrap(),
            &Params::robot_input(),
            0,
        )
        .unwrap();
        let x = q.quantize(&[0.0; INPUT_DIM]);
        let edges = q.edges();
        let y = edges
            .iter()
            .find_map(|&(a, b)| (a == x).then_some(b).or((b == x).then_some(a)))
            .expect("the middle cell has a neighbour");
        let event = |node: usize, tail: f64, k: usize| {
            let mut z = vec![0.0; REGRESSOR_DIM];
            z[..INPUT_DIM].copy_from_slice(q.prototype(node));
            z[1] += 0.01 * (k as f64).sin();
            z[INPUT_DIM] = tail;
            let mut o = vec![0.0; OUTPUT_DIM];
            o[0] = if tail > 0.0 { 1.0 } else { 0.0 };
            (z, o)
        };
        let data: Vec<(Vec<f64>, Vec<f64>)> = (0..20)
            .map(|k| event(x, -1.0, k))
            .chain((0..20).map(|k| event(y, 1.0, k)))
            .collect();
        let fit = |neighbour_cells: bool| {
            LocalMaps::fit(
                &q,
                data.iter().map(|(z, o)| (z.as_slice(), o.as_slice())),
                &LocalMapParams {
                    neighbour_cells,
                    ..LocalMapParams::default()
                },
            )
            .unwrap()
        };
        let mut z = vec![0.0; REGRESSOR_DIM];
        z[..INPUT_DIM].copy_from_slice(q.prototype(x));
        z[INPUT_DIM] = 1.0;
        assert_eq!(q.quantize(&z[..INPUT_DIM]), x);
        let own = fit(false).predict(x, &z)[0];
        let around = fit(true).predict(x, &z)[0];
        assert!(own.abs() < 1e-9, "own cell only: {own}");
        assert!((around - 1.0).abs() < 1e-3, "with the neighbours: {around}");
    }

    #[test]
    fn a_region_s_cells_share_one_pool_and_are_written_as_rows_of_their_own() {
        // Three nodes: 40 events near the first (a full slope), 3 near the second (a low-rank
        // one), none near the third; some events at rest.
        let mut protos = [[0.0; INPUT_DIM]; 3];
        protos[0][0] = -1.0;
        protos[1][0] = 1.0;
        protos[2][1] = 5.0;
        let q = quantizer(&protos);
        let data: Vec<(Vec<f64>, Vec<f64>)> = (0..43)
            .map(|i| {
                let mut z = vec![0.0; REGRESSOR_DIM];
                z[0] = if i < 40 { -1.0 } else { 1.0 };
                for (k, v) in z.iter_mut().enumerate().skip(1) {
                    *v = 0.1 * ((i * 7 + k * 3) as f64).sin();
                }
                let mut o = vec![0.0; OUTPUT_DIM];
                if i % 5 != 0 {
                    o[0] = z[1] + 0.5 * z[2];
                    o[1] = -z[3];
                } else {
                    z[INPUT_DIM + STATE_DIM..INPUT_DIM + STATE_DIM + OUTPUT_DIM].fill(0.0);
                }
                (z, o)
            })
            .collect();
        let params = LocalMapParams {
            bandwidth: 0.05,
            ..LocalMapParams::default()
        };
        let rest = Rest {
            output: [0.0; OUTPUT_DIM],
            tolerance: [1e-9; OUTPUT_DIM],
        };
        let events = data.iter().map(|(z, o)| (z.as_slice(), o.as_slice()));
        let maps = LocalMaps::fit_with_rest(&q, events, &params, Some(&rest)).unwrap();
        let row = LocalMapsRow::from(&maps);
        let (full, low) = (
            row.nodes[0].as_ref().unwrap(),
            row.nodes[1].as_ref().unwrap(),
        );
        assert!(row.nodes[2].is_none());
        assert_eq!(
            (full.slope.len(), full.gain.len()),
            (REGRESSOR_DIM * OUTPUT_DIM, 0)
        );
        assert_eq!((low.slope.len(), low.gain.len()), (0, 3 * OUTPUT_DIM));
        assert_eq!(full.at_rest.iter().filter(|&&r| r).count(), 8);
        // One pool holds every cell's arrays, and nothing more.
        let sizes = |m: &LocalMapRow| m.events.len() + m.residuals.len() + m.gain.len();
        assert_eq!(
            maps.pool.len(),
            sizes(full) + sizes(low) + sizes(&row.region)
        );
        assert_eq!(maps.pool.capacity(), maps.pool.len());
        assert_eq!(maps.events_of(1), &low.events[..]);
        assert_eq!(maps.at_rest_of(0), &full.at_rest[..]);
        // A row is the maps with each cell's own arrays: written as such, it loads to the same
        // pool and the same predictions as the cells it was packed from.
        let bytes = rmp_serde::to_vec_named(&maps).unwrap();
        assert_eq!(bytes, rmp_serde::to_vec_named(&row).unwrap());
        let back: LocalMaps = rmp_serde::from_slice(&bytes).unwrap();
        assert_eq!(back, maps);
        // Contact points are written only where there are some, and read back as written.
        let touched = LocalMaps {
            contact: vec![0.25; 12],
            ..maps.clone()
        };
        let bytes = rmp_serde::to_vec_named(&touched).unwrap();
        assert_eq!(rmp_serde::from_slice::<LocalMaps>(&bytes).unwrap(), touched);
        let no_neighbours = LocalMaps {
            neighbours: Vec::new(),
            ..maps.clone()
        };
        for (z, _) in &data {
            for x in 0..2 {
                let cell = row.nodes[x].as_ref().unwrap().cell();
                let own = cell.apply(z, params.bandwidth, &row.region.slope, &[0.0; OUTPUT_DIM]);
                assert_eq!(no_neighbours.predict(x, z), own);
            }
        }
    }

    #[test]
    fn rest_events_keep_an_untouched_object_still() {
        // One cell: the finger at z[1] touches the object at z[1] = 0; before that the object
        // is at rest (o = 0, and o(t−1) = 0 in z), after it moves with the finger and with the
        // action z[2] (o[0] = z[1] + z[2]). The cell's slope, fitted mostly on the pushed
        // events, makes an untouched object drift when a rest event is moved along it to a
        // query of another action; as rest events they stand for their own output, so the
        // object stays still before the contact, and the pushed side is predicted as before.
        let mut a = [0.0; INPUT_DIM];
        a[0] = 1.0;
        let q = quantizer(&[a]);
        let prev = INPUT_DIM + STATE_DIM;
        let law = |z: &[f64]| if z[1] > 0.0 { z[1] + z[2] } else { 0.0 };
        let event = |i: usize, dx: f64, da: f64| {
            let mut z = vec![0.0; REGRESSOR_DIM];
            z[0] = 1.0;
            z[1] = (i as f64 - 20.0) / 20.0 + dx;
            z[2] = 0.2 * (1.7 * i as f64).sin() + da;
            let mut before = z.clone();
            before[1] -= 0.05;
            z[prev] = law(&before);
            z
        };
        let data: Vec<(Vec<f64>, Vec<f64>)> = (0..41)
            .map(|i| {
                let z = event(i, 0.0, 0.0);
                let mut o = vec![0.0; OUTPUT_DIM];
                o[0] = law(&z);
                (z, o)
            })
            .collect();
        let params = LocalMapParams {
            bandwidth: 0.02,
            clamp_margin: 1.0,
            ..LocalMapParams::default()
        };
        let rest = Rest {
            output: [0.0; OUTPUT_DIM],
            tolerance: [1e-9; OUTPUT_DIM],
        };
        let events = || data.iter().map(|(z, o)| (z.as_slice(), o.as_slice()));
        let plain = LocalMaps::fit(&q, events(), &params).unwrap();
        let still = LocalMaps::fit_with_rest(&q, events(), &params, Some(&rest)).unwrap();
        let marked = still.at_rest_of(0);
        assert_eq!(marked.iter().filter(|&&r| r).count(), 21);
        let (mut drift_plain, mut drift_still) = (0.0f64, 0.0f64);
        for i in 0..19 {
            let z = event(i, 0.015, 0.05);
            drift_plain = drift_plain.max(plain.predict(0, &z)[0].abs());
            drift_still = drift_still.max(still.predict(0, &z)[0].abs());
        }
        assert!(drift_plain > 1e-3, "{drift_plain}");
        assert!(drift_still < 1e-9, "{drift_still}");
        for i in 22..40 {
            let z = event(i, 0.015, 0.05);
            let (p, s) = (plain.predict(0, &z)[0], still.predict(0, &z)[0]);
            assert!(
                (s - law(&z)).abs() <= (p - law(&z)).abs() + 1e-9,
                "{s} vs {p}"
            );
        }
        // Without rest events the fits are the same bits.
        let none = LocalMaps::fit_with_rest(&q, events(), &params, None).unwrap();
        assert_eq!(none, plain);
    }
}
