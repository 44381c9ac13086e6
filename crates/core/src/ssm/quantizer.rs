//! The seam between vector data and the symbol-based machine core: a quantizer maps a vector
//! to a symbol and back to a prototype (Λ and Λ⁻¹ of the thesis's input and output spaces).
//!
//! RobustGNG (`crate::quantize`) is the quantizer of the thesis: [`fit_robust_gng`] fits it and
//! keeps its prototypes as a [`NearestPrototype`] (quantization is nearest prototype either
//! way, and the machine file needs nothing more). A [`NearestPrototype`] on fixed prototypes
//! (e.g. the known means of a synthetic source) tells the machine's errors from the quantizer's.
use serde::{Deserialize, Serialize};

/// A vector quantizer as the machine layer needs it.
pub trait SymbolQuantizer {
    /// The symbol (prototype index) of `x`.
    fn quantize(&self, x: &[f64]) -> usize;
    /// Λ⁻¹: the prototype of symbol `i`.
    fn prototype(&self, i: usize) -> &[f64];
    /// Number of symbols.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Λ_o⁻¹ in expectation: Σ_y p(y)·prototype(y) of a predicted output distribution (as from
/// [`crate::ssm::StepPrediction::outputs`]); zeros when the distribution is empty.
pub fn expected_prototype<Q: SymbolQuantizer + ?Sized>(
    q: &Q,
    dist: &[(usize, f64)],
    dim: usize,
) -> Vec<f64> {
    let mut v = vec![0.0; dim];
    for &(y, p) in dist {
        if y < q.len() {
            for (o, w) in v.iter_mut().zip(q.prototype(y)) {
                *o += p * w;
            }
        }
    }
    v
}

/// Nearest of a fixed list of prototypes (row-major).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NearestPrototype {
    dim: usize,
    prototypes: Vec<f64>,
}

impl NearestPrototype {
    /// `None` when the prototypes are empty, ragged or not finite.
    pub fn new(dim: usize, prototypes: Vec<f64>) -> Option<NearestPrototype> {
        if dim == 0
            || prototypes.is_empty()
            || !prototypes.len().is_multiple_of(dim)
            || prototypes.iter().any(|v| !v.is_finite())
        {
            return None;
        }
        Some(NearestPrototype { dim, prototypes })
    }
    pub fn dim(&self) -> usize {
        self.dim
    }
}

impl SymbolQuantizer for NearestPrototype {
    fn quantize(&self, x: &[f64]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, p) in self.prototypes.chunks_exact(self.dim).enumerate() {
            let d: f64 = p.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }
    fn prototype(&self, i: usize) -> &[f64] {
        &self.prototypes[i * self.dim..(i + 1) * self.dim]
    }
    fn len(&self) -> usize {
        self.prototypes.len() / self.dim
    }
}

/// Which RobustGNG preset a vector quantizer starts from (DESIGN §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GngPreset {
    /// Adapted to the data (the default of `pushlearn extract`, see [`auto_params`]): the
    /// synthetic schedule, κ = 1 and ε = [`AUTO_EPSILON`] × the data's spread.
    Auto,
    /// Synthetic data (η_s1 = 0.3, T_e = 3, T_m = 200, κ = 1, ε = 1e-4).
    Synthetic,
    /// Robot input spaces (κ = 1, ε = 1e-3).
    RobotInput,
    /// Robot output spaces (κ = 10, ε = 1e-4).
    RobotOutput,
}

/// ε of [`GngPreset::Auto`] relative to the data's spread: the synthetic preset's 10⁻⁴ on the
/// thesis's unit-scale data sets.
pub const AUTO_EPSILON: f64 = 1e-4;

/// The spread of row-major points: the root mean of the per-dimension variances. 0 for fewer
/// than two points or identical points.
pub fn spread(rows: &[f64], dim: usize) -> f64 {
    let n = rows.len().checked_div(dim).unwrap_or(0);
    if n < 2 || dim == 0 {
        return 0.0;
    }
    let mut mean = vec![0.0; dim];
    for r in rows.chunks_exact(dim) {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += v / n as f64;
        }
    }
    let mut var = 0.0;
    for r in rows.chunks_exact(dim) {
        for (m, v) in mean.iter().zip(r) {
            var += (v - m) * (v - m);
        }
    }
    (var / (n * dim) as f64).sqrt()
}

/// RobustGNG parameters adapted to the data, so that the first try works whatever its units.
///
/// MDL (Eq. 20) is scale-free except through ε: every error length is log2(|x − w| / ε) and K
/// is d·⌈log2(ν/ε)⌉, so multiplying the data by c with a fixed ε only shifts both by log2 c — but
/// an ε near the data's own spread floors every error at 1 bit and merges clusters (a fixed
/// ε = 10⁻³ on data of spread 10⁻³ gave one input symbol). ε is therefore [`AUTO_EPSILON`]
/// times the [`spread`], which makes the fit invariant to the data's scale and offset.
///
/// κ = 1: error and model bits weigh the same, the MDL principle without a bias. κ = 10 (the
/// thesis's robot output preset, chosen there for fine motion symbols) makes splitting a
/// Gaussian cluster pay: halving it along one axis saves ~0.7·κ bits per point against
/// N·log2((M+1)/M) ≈ 1.44·N/M bits of model, so with κ = 10 the output quantizer of a §6.1
/// automaton kept splitting until K·M ≈ N (634 symbols for 1,000 points, one CrySSMEx state)
/// where κ = 1 finds its four transitions. λ already adapts to the size (min(|D|, 1,000),
/// [`crate::quantize::params::DEFAULT_LAMBDA_CAP`]).
pub fn auto_params(rows: &[f64], dim: usize) -> crate::quantize::Params {
    let s = spread(rows, dim);
    crate::quantize::Params {
        kappa: 1.0,
        epsilon: if s > 0.0 && s.is_finite() {
            AUTO_EPSILON * s
        } else {
            AUTO_EPSILON
        },
        ..crate::quantize::Params::synthetic()
    }
}

/// Why a vector quantizer could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("vector quantizer: {0}")]
pub struct QuantizerError(pub String);

/// Fits RobustGNG on `rows` (row-major, `dim` wide) and keeps its prototypes: quantization is
/// nearest prototype, so [`NearestPrototype`] on them quantizes exactly as the GNG does.
/// `kappa`/`epsilon` override the preset's MDL parameters.
pub fn fit_robust_gng(
    rows: &[f64],
    dim: usize,
    preset: GngPreset,
    kappa: Option<f64>,
    epsilon: Option<f64>,
    seed: u64,
) -> Result<NearestPrototype, QuantizerError> {
    use crate::quantize::{Params, Points, RobustGng};
    let mut params = match preset {
        GngPreset::Auto => auto_params(rows, dim),
        GngPreset::Synthetic => Params::synthetic(),
        GngPreset::RobotInput => Params::robot_input(),
        GngPreset::RobotOutput => Params::robot_output(),
    };
    if let Some(k) = kappa {
        params.kappa = k;
    }
    if let Some(e) = epsilon {
        params.epsilon = e;
    }
    let points = Points::new(dim, rows.to_vec()).map_err(|e| QuantizerError(e.to_string()))?;
    let gng = RobustGng::fit(&points, &params, seed).map_err(|e| QuantizerError(e.to_string()))?;
    let prototypes: Vec<f64> = gng.prototypes().flatten().copied().collect();
    NearestPrototype::new(dim, prototypes)
        .ok_or_else(|| QuantizerError("RobustGNG returned no usable prototypes".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_prototype_and_expectation() {
        let q = NearestPrototype::new(2, vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0]).unwrap();
        assert_eq!(q.len(), 3);
        assert_eq!(q.quantize(&[0.9, 0.2]), 1);
        assert_eq!(q.quantize(&[0.1, 0.7]), 2);
        assert_eq!(
            expected_prototype(&q, &[(1, 0.25), (2, 0.75)], 2),
            vec![0.25, 0.75]
        );
        assert!(NearestPrototype::new(2, vec![0.0, 1.0, 2.0]).is_none());
        assert!(NearestPrototype::new(1, vec![f64::NAN]).is_none());
    }
}
