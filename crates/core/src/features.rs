//! The feature vectors of a trial (thesis ch. 3, Defs. 5–9) and their normalisation.
//!
//! For a trial with steps t = 0..n (n + 1 steps), with m the motor command, a(t) the finger
//! pose and b(t) the object pose:
//! - input `i(t) = [m, a(t), b(t−1)]` (Def. 7, 18-D),
//! - state `s(t) = b(t)` (Def. 8, 6-D),
//! - output `o(t) = motion(b(t), b(t+1))` (Def. 9, 6-D, see [`crate::geometry::motion`]).
//!
//! The transition events of Def. 6 are `⟨s(t), i(t), o(t−1), o(t), s(t+1)⟩` for t = 1..n−1,
//! i.e. E = n − 1 events. [`TrialFeatures`] stores them without duplication, flat and
//! row-major, in raw units (metres, radians):
//! - `inputs`: E rows; row e is i(e + 1).
//! - `states`: E + 1 = n rows; row k is s(k + 1) = b(k + 1). Event e uses rows e (s(t)) and
//!   e + 1 (s(t+1)).
//! - `outputs`: E + 1 = n rows; row k is o(k). Event e uses rows e (o(t−1)) and e + 1 (o(t)).
//!
//! The accessors [`TrialFeatures::input`], [`TrialFeatures::state`],
//! [`TrialFeatures::next_state`], [`TrialFeatures::prev_output`] and
//! [`TrialFeatures::output`] spell this out per event. A trial of fewer than 3 steps has no
//! event and gives three empty vectors.
//!
//! Normalisation (Def. 5): every dimension to mean 0, and standard deviation 0.81650 — with one
//! departure from the thesis: the three positions of a pose share one scale and the three
//! angles another ([`Normalizer::fit_grouped`]), so that a dimension that barely varies in the
//! fitting data is not blown up until its jitter dominates distances and errors. The
//! statistics belong to a scene and must not change once models exist, so they are fitted
//! once ([`FeatureScaling::fit`], from the scene's first trials), stored (serde) and reused.
//! A group that does not vary in the fitting data (e.g. the finger's roll and pitch) keeps
//! scale 1 rather than an enormous one, so that later variation in it stays finite and sane.
//!
//! Behaviour labels (thesis ch. 3) are in `labels`, re-exported here. Robust filtering of
//! tracked poses (outlier gate, smoothing) is in [`filter`].
use serde::{Deserialize, Serialize};

use crate::geometry::motion;
use crate::trial::Trial;

pub mod filter;
mod labels;
pub use filter::{FilterParams, NoiseLevel};
pub use labels::{
    LabelThresholds, SYMBOLS, behavior, concept_symbol, motion_symbols, push_direction,
    symbol_index,
};

pub const INPUT_DIM: usize = 18;
pub const STATE_DIM: usize = 6;
pub const OUTPUT_DIM: usize = 6;
/// The output's displacement components, which come before its three rotation components.
pub const OUTPUT_POSITION_DIM: usize = 3;

/// Target standard deviation of every normalised dimension (thesis Def. 5: 0.81650 = √(2/3)).
pub const TARGET_STD: f64 = 0.816_496_580_927_726;

/// Below this standard deviation a dimension counts as constant and keeps scale 1.
const MIN_STD: f64 = 1e-9;

/// The feature vectors of one trial; see the module docs for how rows index t.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrialFeatures {
    pub inputs: Vec<f64>,
    pub states: Vec<f64>,
    pub outputs: Vec<f64>,
}

impl TrialFeatures {
    /// Number of transition events E = n − 1.
    pub fn events(&self) -> usize {
        self.inputs.len() / INPUT_DIM
    }

    /// i(t) of event e (t = e + 1).
    pub fn input(&self, e: usize) -> &[f64] {
        &self.inputs[e * INPUT_DIM..(e + 1) * INPUT_DIM]
    }

    /// s(t) = b(t) of event e.
    pub fn state(&self, e: usize) -> &[f64] {
        &self.states[e * STATE_DIM..(e + 1) * STATE_DIM]
    }

    /// s(t+1) = b(t+1) of event e.
    pub fn next_state(&self, e: usize) -> &[f64] {
        &self.states[(e + 1) * STATE_DIM..(e + 2) * STATE_DIM]
    }

    /// o(t−1) of event e.
    pub fn prev_output(&self, e: usize) -> &[f64] {
        &self.outputs[e * OUTPUT_DIM..(e + 1) * OUTPUT_DIM]
    }

    /// o(t) of event e.
    pub fn output(&self, e: usize) -> &[f64] {
        &self.outputs[(e + 1) * OUTPUT_DIM..(e + 2) * OUTPUT_DIM]
    }
}

/// The vectors i(t), s(t), o(t) of a trial, raw units; see the module docs.
pub fn trial_features(trial: &Trial) -> TrialFeatures {
    let steps = &trial.steps;
    if steps.len() < 3 {
        return TrialFeatures::default();
    }
    let n = steps.len() - 1;
    let mut f = TrialFeatures {
        inputs: Vec::with_capacity((n - 1) * INPUT_DIM),
        states: Vec::with_capacity(n * STATE_DIM),
        outputs: Vec::with_capacity(n * OUTPUT_DIM),
    };
    for t in 1..n {
        f.inputs.extend_from_slice(&trial.motor_command);
        f.inputs.extend_from_slice(&steps[t].finger);
        f.inputs.extend_from_slice(&steps[t - 1].object);
    }
    for step in &steps[1..] {
        f.states.extend_from_slice(&step.object);
    }
    for w in steps.windows(2) {
        f.outputs
            .extend_from_slice(&motion(&w[0].object, &w[1].object));
    }
    f
}

/// Per-dimension affine normalisation `(x − mean)·scale`, scale = 0.8165 / std.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f64>,
    pub scale: Vec<f64>,
}

impl Normalizer {
    /// The identity normaliser of a dimension.
    pub fn identity(dim: usize) -> Normalizer {
        Normalizer {
            mean: vec![0.0; dim],
            scale: vec![1.0; dim],
        }
    }

    /// Fits mean and scale to `data`, flat row-major with `dim` columns (a trailing partial
    /// row is ignored). No data gives the identity.
    pub fn fit(dim: usize, data: &[f64]) -> Normalizer {
        let rows = data.len().checked_div(dim).unwrap_or(0);
        if rows == 0 {
            return Normalizer::identity(dim);
        }
        let mut mean = vec![0.0; dim];
        for row in data.chunks_exact(dim) {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += v;
            }
        }
        for m in &mut mean {
            *m /= rows as f64;
        }
        let mut var = vec![0.0; dim];
        for row in data.chunks_exact(dim) {
            for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let scale = var
            .iter()
            .map(|s| {
                let std = (s / rows as f64).sqrt();
                if std > MIN_STD { TARGET_STD / std } else { 1.0 }
            })
            .collect();
        Normalizer { mean, scale }
    }

    /// Like [`Normalizer::fit`], but consecutive groups of `group` dimensions share one scale:
    /// the pooled standard deviation of the group (the root of its mean variance) becomes
    /// 0.8165. Each dimension keeps its own mean.
    ///
    /// Why: a pose is three positions and three angles. Scaled one by one, a dimension that
    /// hardly varies in the fitting data (the polyflap's pitch varies by 10⁻⁴ rad, against half
    /// a radian of roll) is blown up ten thousand times, so that its jitter dominates both the
    /// quantizers' distances and the normalised error. Scaled per group, a millimetre is a
    /// millimetre along x, y and z, and a degree is a degree about every axis.
    pub fn fit_grouped(dim: usize, data: &[f64], group: usize) -> Normalizer {
        let mut n = Normalizer::fit(dim, data);
        let rows = data.len().checked_div(dim).unwrap_or(0);
        if rows == 0 || group <= 1 {
            return n;
        }
        let mut var = vec![0.0; dim];
        for row in data.chunks_exact(dim) {
            for ((s, v), m) in var.iter_mut().zip(row).zip(&n.mean) {
                *s += (v - m) * (v - m);
            }
        }
        for start in (0..dim).step_by(group) {
            let end = (start + group).min(dim);
            let pooled =
                (var[start..end].iter().sum::<f64>() / ((end - start) * rows) as f64).sqrt();
            let scale = if pooled > MIN_STD {
                TARGET_STD / pooled
            } else {
                1.0
            };
            n.scale[start..end].iter_mut().for_each(|s| *s = scale);
        }
        n
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Normalises flat rows of `dim()` columns (element k uses dimension k mod dim).
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let mut out = x.to_vec();
        self.apply_in_place(&mut out);
        out
    }

    pub fn apply_in_place(&self, x: &mut [f64]) {
        let dim = self.dim();
        if dim == 0 {
            return;
        }
        for row in x.chunks_mut(dim) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *v = (*v - m) * s;
            }
        }
    }

    /// Back to raw units.
    pub fn invert(&self, x: &[f64]) -> Vec<f64> {
        let dim = self.dim();
        let mut out = x.to_vec();
        if dim == 0 {
            return out;
        }
        for row in out.chunks_mut(dim) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *v = *v / s + m;
            }
        }
        out
    }
}

/// The normalisation of a scene's three spaces.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FeatureScaling {
    pub input: Normalizer,
    pub state: Normalizer,
    pub output: Normalizer,
    /// The tracker noise of the fitting trials (decides whether poses are filtered, see
    /// [`filter`]); absent in scalings stored before it existed, which are never filtered.
    #[serde(default)]
    pub noise: Option<NoiseLevel>,
}

impl FeatureScaling {
    /// Fits the three normalisers to the events of `trials` (a scene's first trials), positions
    /// and angles of every pose scaled per group of three ([`Normalizer::fit_grouped`]).
    /// States are fitted on the rows of the `states` array (b(1)..b(n) of each trial).
    pub fn fit(trials: &[Trial]) -> FeatureScaling {
        let mut inputs = Vec::new();
        let mut states = Vec::new();
        let mut outputs = Vec::new();
        for t in trials {
            let f = trial_features(t);
            inputs.extend_from_slice(&f.inputs);
            states.extend_from_slice(&f.states);
            outputs.extend_from_slice(&f.outputs);
        }
        FeatureScaling {
            input: Normalizer::fit_grouped(INPUT_DIM, &inputs, 3),
            state: Normalizer::fit_grouped(STATE_DIM, &states, 3),
            output: Normalizer::fit_grouped(OUTPUT_DIM, &outputs, 3),
            noise: Some(NoiseLevel::estimate(trials)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::apply_motion;
    use crate::trial::Step;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn trial(n_steps: usize) -> Trial {
        Trial {
            motor_command: [0.0, -0.05, 0.02, 0.0, 0.0, -1.5],
            action: None,
            steps: (0..n_steps)
                .map(|t| {
                    let t = t as f64;
                    Step {
                        finger: [0.0, 0.1 - 0.01 * t, 0.02, 0.0, 0.0, -1.5],
                        object: [0.001 * t, -0.002 * t, 0.0, 0.01 * t, 0.0, 0.03 * t],
                    }
                })
                .collect(),
            behavior: None,
            symbols: None,
        }
    }

    #[test]
    fn rows_index_t_as_documented() {
        let tr = trial(6); // n = 5, E = 4 events
        let f = trial_features(&tr);
        assert_eq!(f.events(), 4);
        assert_eq!(f.inputs.len(), 4 * INPUT_DIM);
        assert_eq!(f.states.len(), 5 * STATE_DIM);
        assert_eq!(f.outputs.len(), 5 * OUTPUT_DIM);
        for e in 0..4 {
            let t = e + 1;
            assert_eq!(&f.input(e)[0..6], &tr.motor_command);
            assert_eq!(&f.input(e)[6..12], &tr.steps[t].finger);
            assert_eq!(&f.input(e)[12..18], &tr.steps[t - 1].object);
            assert_eq!(f.state(e), &tr.steps[t].object);
            assert_eq!(f.next_state(e), &tr.steps[t + 1].object);
            let o_prev = motion(&tr.steps[t - 1].object, &tr.steps[t].object);
            let o = motion(&tr.steps[t].object, &tr.steps[t + 1].object);
            assert_eq!(f.prev_output(e), &o_prev);
            assert_eq!(f.output(e), &o);
            // o(t) applied to s(t) gives s(t+1).
            let s: [f64; 6] = f.state(e).try_into().unwrap();
            let o: [f64; 6] = f.output(e).try_into().unwrap();
            let next = apply_motion(&s, &o);
            for (a, b) in next.iter().zip(f.next_state(e)) {
                assert!((a - b).abs() < 1e-12);
            }
        }
        assert_eq!(trial_features(&trial(2)), TrialFeatures::default());
        assert_eq!(trial_features(&trial(3)).events(), 1);
    }

    #[test]
    fn grouped_normalizer_pools_each_group() {
        // Two groups of two columns: (x: std 2, y: std ~0) and (constant, constant).
        let mut data = Vec::new();
        for k in 0..100 {
            let x = if k % 2 == 0 { 2.0 } else { -2.0 };
            data.extend_from_slice(&[x + 1.0, 1e-6 * x, 5.0, 5.0]);
        }
        let n = Normalizer::fit_grouped(4, &data, 2);
        // Pooled std of the first group: sqrt((4 + 4e-12) / 2) ≈ √2.
        let expected = TARGET_STD / 2f64.sqrt();
        assert!((n.scale[0] - expected).abs() < 1e-9);
        assert_eq!(n.scale[0], n.scale[1]);
        assert!((n.mean[0] - 1.0).abs() < 1e-12);
        // A constant group keeps scale 1; means are still per dimension.
        assert_eq!(&n.scale[2..], &[1.0, 1.0]);
        assert_eq!(&n.mean[2..], &[5.0, 5.0]);
        // The nearly constant column is not blown up: its normalised values stay tiny.
        let y = n.apply(&data[..4]);
        assert!(y[1].abs() < 1e-5, "{y:?}");
        let back = n.invert(&y);
        for (a, b) in back.iter().zip(&data[..4]) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn normalizer_gives_target_moments_and_inverts() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let dim = 3;
        let data: Vec<f64> = (0..3000)
            .map(|k| match k % dim {
                0 => rng.random_range(-2.0..6.0),
                1 => 1e-4 * rng.random::<f64>(),
                _ => 7.0, // constant
            })
            .collect();
        let nz = Normalizer::fit(dim, &data);
        let x = nz.apply(&data);
        for d in 0..dim {
            let col: Vec<f64> = x.iter().skip(d).step_by(dim).copied().collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let std =
                (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / col.len() as f64).sqrt();
            assert!(mean.abs() < 1e-9, "dim {d} mean {mean}");
            if d < 2 {
                assert!((std - TARGET_STD).abs() < 1e-9, "dim {d} std {std}");
            } else {
                assert_eq!(std, 0.0);
                assert_eq!(nz.scale[d], 1.0);
            }
        }
        let back = nz.invert(&x);
        for (a, b) in back.iter().zip(&data) {
            assert!((a - b).abs() < 1e-9);
        }
        let mut y = data.clone();
        nz.apply_in_place(&mut y);
        assert_eq!(y, x);
        assert_eq!(Normalizer::fit(4, &[]), Normalizer::identity(4));
        let json = serde_json::to_string(&nz).unwrap();
        assert_eq!(serde_json::from_str::<Normalizer>(&json).unwrap(), nz);
    }

    #[test]
    fn scaling_fits_all_three_spaces() {
        let trials = vec![trial(10), trial(20)];
        let sc = FeatureScaling::fit(&trials);
        assert_eq!(sc.input.dim(), INPUT_DIM);
        assert_eq!(sc.state.dim(), STATE_DIM);
        assert_eq!(sc.output.dim(), OUTPUT_DIM);
        // The finger's y varies over the steps: normalised, not identity.
        assert!(sc.input.scale[7] != 1.0);
        // Motor command is constant over these trials: identity scale.
        assert_eq!(sc.input.scale[0], 1.0);
    }
}
