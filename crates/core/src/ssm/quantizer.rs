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
    /// Adapted to the data (the default of `pushlearn extract`, see
    /// [`crate::quantize::Params::auto`]): the synthetic schedule, κ = 1, ε and the distance
    /// offset scaled to the data's spread.
    Auto,
    /// Synthetic data (η_s1 = 0.3, T_e = 3, T_m = 200, κ = 1, ε = 1e-4).
    Synthetic,
    /// Robot input spaces (κ = 1, ε = 1e-3).
    RobotInput,
    /// Robot output spaces (κ = 10, ε = 1e-4).
    RobotOutput,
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
        GngPreset::Auto => Params::auto(rows, dim),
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
