//! RobustGNG parameters with the thesis's presets (§4.2 for synthetic data, §6.2 for the
//! robot's input and output spaces; DESIGN §3) and their validation.
//!
//! Reading of the units: the thesis counts `T_e` and `T_m` in "learning epochs" and
//! evaluates MDL every λ samples, λ being "the time window for insertions and deletions",
//! |D| by default (one evaluation per epoch). For distribution 9 it sets λ = 1000 < |D| =
//! 5000. We count `T_e` in evaluations (λ-sample windows: λ sets the pace of growth, which
//! is what a smaller λ is for) and `T_m` in epochs of |D| samples, as Def. 14 says. Both
//! readings coincide whenever λ = |D|. (Counting T_m in evaluations stops distribution 9
//! on the MDL plateau that a 2-D mixture shows while each node still covers several
//! clusters: there errorL falls by N·d/2·log2 per doubling of M, exactly what modelL gains.)
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// η_s1: default learning rate of the winner (Eq. 11).
    pub eta_winner: f64,
    /// η_n: default learning rate of the winner's neighbours (Eq. 11).
    pub eta_neighbor: f64,
    /// T_e: evaluations (λ windows) without a lower network error before a node is
    /// inserted (Def. 12).
    pub t_e: usize,
    /// T_m: epochs (|D| samples) without a lower MDL after which the graph is stable (Def. 14).
    pub t_m: usize,
    /// α: maximal edge age; older edges are removed.
    pub alpha: u32,
    /// τ: lag, in wins of a node, between the current and the previous mean error (Eq. 10).
    pub tau: usize,
    /// θ: smoothing window, in wins of a node: θ+1 inverse errors are averaged (Eq. 10).
    pub theta: usize,
    /// λ: samples between MDL evaluations; `None` means min(|D|, [`DEFAULT_LAMBDA_CAP`]).
    pub lambda: Option<usize>,
    /// κ: weight of the error length against the model length (Eq. 20).
    pub kappa: f64,
    /// ε: data accuracy of the description length (Eq. 20).
    pub epsilon: f64,
    /// The 10⁻² the thesis adds to Euclidean distances before inverting them (after Eq. 15).
    pub distance_offset: f64,
    /// Safety cap: no node is inserted once the graph has this many.
    pub max_nodes: usize,
    /// Safety cap: one `fit`/`refit` call presents at most this many epochs of |D| samples.
    pub max_epochs: usize,
    /// T_m of a warm start ([`super::RobustGng::refit`]); `None` means `t_m`. A warm start
    /// begins at the previous MDL minimum, on data that grew by a few points: the long wait
    /// that lets a cold fit grow through MDL plateaus is then mostly spent confirming a
    /// minimum that is already there (see the learner's defaults for the measurement).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_t_m: Option<usize>,
}

/// The default λ is the data set's size up to this many samples: the thesis's own choices
/// (λ = |D| for its 1,000-point sets, λ = 1,000 for the 5,000-point 11 × 11 grid). Measured on
/// that grid (seed 1): λ = 500, 1,000, 2,000, 3,000 give 117–120 nodes, λ = |D| = 5,000 gives 12
/// (MSE 2.07): one evaluation per epoch is too rare for the T_e insertion test to fire before
/// T_m epochs without a lower MDL end the fit. The learner's regions (≤ φ trials, < 1,000
/// events) are unaffected.
pub const DEFAULT_LAMBDA_CAP: usize = 1000;

/// ε of [`Params::auto`] relative to the data's [`spread`]: the synthetic preset's 10⁻⁴ on the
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

/// One error per broken rule, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("eta_winner must be in (0, 1], got {0}")]
    EtaWinner(f64),
    #[error("eta_neighbor must be in [0, 1], got {0}")]
    EtaNeighbor(f64),
    #[error("t_e must be at least 1")]
    TE,
    #[error("t_m must be at least 1")]
    TM,
    #[error("alpha (maximal edge age) must be at least 1")]
    Alpha,
    #[error("tau must be at least 1")]
    Tau,
    #[error("lambda must be at least 1 when given")]
    Lambda,
    #[error("kappa must be finite and > 0, got {0}")]
    Kappa(f64),
    #[error("epsilon must be finite and > 0, got {0}")]
    Epsilon(f64),
    #[error("distance_offset must be finite and > 0, got {0}")]
    DistanceOffset(f64),
    #[error("max_nodes must be at least 2, got {0}")]
    MaxNodes(usize),
    #[error("max_epochs must be at least 1")]
    MaxEpochs,
}

impl Params {
    /// RobustGNG parameters adapted to the data, so that a first try works whatever its units:
    /// the synthetic schedule with κ = 1, scaled to the data's [`spread`] (see
    /// [`Params::scaled_to`]; ε = [`AUTO_EPSILON`] × spread).
    ///
    /// κ = 1: error and model bits weigh the same, the MDL principle without a bias. κ = 10 (the
    /// thesis's robot output preset, chosen there for fine motion symbols) makes splitting a
    /// Gaussian cluster pay: halving it along one axis saves ~0.7·κ bits per point against
    /// N·log2((M+1)/M) ≈ 1.44·N/M bits of model, so with κ = 10 the output quantizer of a §6.1
    /// automaton kept splitting until K·M ≈ N (634 symbols for 1,000 points, one CrySSMEx
    /// state) where κ = 1 finds its four transitions. λ already adapts to the size
    /// (min(|D|, [`DEFAULT_LAMBDA_CAP`])).
    pub fn auto(rows: &[f64], dim: usize) -> Self {
        Params {
            kappa: 1.0,
            ..Params::synthetic()
        }
        .scaled_to(spread(rows, dim))
    }

    /// These parameters for data of the given spread, the presets' ε and distance offset being
    /// meant for unit-scale data: both are in the data's units, and nothing else is.
    ///
    /// MDL (Eq. 20) is scale-free except through ε: every error length is log2(|x − w| / ε) and
    /// K is d·⌈log2(ν/ε)⌉, so a fixed ε on data c times larger shifts both by log2 c, and an ε
    /// near the data's own spread floors every error at 1 bit and merges clusters. The offset
    /// added to distances before they are inverted (Eqs. 12–15) swamps every distance of data
    /// much smaller than it. Scaling both makes the fit invariant to the data's units and offset
    /// (`quantize` on the 11 × 11 grid gave 2 nodes at a 10⁻³ scale and 70 at 10⁶ with the
    /// synthetic preset's absolute values). A spread of 0 or not finite leaves them as they are.
    pub fn scaled_to(self, spread: f64) -> Self {
        if !(spread > 0.0 && spread.is_finite()) {
            return self;
        }
        Params {
            epsilon: self.epsilon * spread,
            distance_offset: self.distance_offset * spread,
            ..self
        }
    }

    /// The thesis's parameters for the synthetic data sets (§4.2).
    pub fn synthetic() -> Self {
        Params {
            eta_winner: 0.3,
            eta_neighbor: 0.001,
            t_e: 3,
            t_m: 200,
            alpha: 50,
            tau: 30,
            theta: 50,
            lambda: None,
            kappa: 1.0,
            epsilon: 1e-4,
            distance_offset: 1e-2,
            max_nodes: 1000,
            max_epochs: 5000,
            warm_t_m: None,
        }
    }

    /// Robot input spaces (18-D): η_s1 = 0.8, T_e = 1, T_m = 100, κ = 1, ε = 10⁻³.
    pub fn robot_input() -> Self {
        Params {
            eta_winner: 0.8,
            t_e: 1,
            t_m: 100,
            kappa: 1.0,
            epsilon: 1e-3,
            max_epochs: 2000,
            ..Params::synthetic()
        }
    }

    /// Robot output spaces (6-D, small motions): as the input spaces but κ = 10, ε = 10⁻⁴.
    pub fn robot_output() -> Self {
        Params {
            kappa: 10.0,
            epsilon: 1e-4,
            ..Params::robot_input()
        }
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.eta_winner > 0.0 && self.eta_winner <= 1.0) {
            return Err(ParamError::EtaWinner(self.eta_winner));
        }
        if !(self.eta_neighbor >= 0.0 && self.eta_neighbor <= 1.0) {
            return Err(ParamError::EtaNeighbor(self.eta_neighbor));
        }
        if self.t_e == 0 {
            return Err(ParamError::TE);
        }
        if self.t_m == 0 || self.warm_t_m == Some(0) {
            return Err(ParamError::TM);
        }
        if self.alpha == 0 {
            return Err(ParamError::Alpha);
        }
        if self.tau == 0 {
            return Err(ParamError::Tau);
        }
        if self.lambda == Some(0) {
            return Err(ParamError::Lambda);
        }
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return Err(ParamError::Kappa(self.kappa));
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(ParamError::Epsilon(self.epsilon));
        }
        if !(self.distance_offset.is_finite() && self.distance_offset > 0.0) {
            return Err(ParamError::DistanceOffset(self.distance_offset));
        }
        if self.max_nodes < 2 {
            return Err(ParamError::MaxNodes(self.max_nodes));
        }
        if self.max_epochs == 0 {
            return Err(ParamError::MaxEpochs);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_scales_only_the_data_units_and_ignores_a_degenerate_spread() {
        // Two points 2·10⁻³ apart: spread 10⁻³.
        let p = Params::auto(&[5.0, 5.002], 1);
        let base = Params {
            kappa: 1.0,
            ..Params::synthetic()
        };
        assert!((p.epsilon / (base.epsilon * 1e-3) - 1.0).abs() < 1e-9);
        assert!((p.distance_offset / (base.distance_offset * 1e-3) - 1.0).abs() < 1e-9);
        assert_eq!(
            Params {
                epsilon: base.epsilon,
                distance_offset: base.distance_offset,
                ..p
            },
            base
        );
        assert_eq!(Params::auto(&[3.0, 3.0], 1), base);
        assert_eq!(base.clone().scaled_to(f64::NAN), base);
    }

    #[test]
    fn presets_are_valid_and_match_the_thesis() {
        for p in [
            Params::synthetic(),
            Params::robot_input(),
            Params::robot_output(),
        ] {
            p.validate().unwrap();
        }
        let s = Params::synthetic();
        assert_eq!(
            (s.eta_winner, s.eta_neighbor, s.t_e, s.t_m),
            (0.3, 0.001, 3, 200)
        );
        assert_eq!(
            (s.alpha, s.tau, s.theta, s.kappa, s.epsilon),
            (50, 30, 50, 1.0, 1e-4)
        );
        let r = Params::robot_input();
        assert_eq!((r.eta_winner, r.t_e, r.t_m, r.epsilon), (0.8, 1, 100, 1e-3));
        let o = Params::robot_output();
        assert_eq!((o.kappa, o.epsilon), (10.0, 1e-4));
    }

    #[test]
    fn each_broken_rule_has_its_error() {
        let ok = Params::synthetic();
        let cases: Vec<(Params, ParamError)> = vec![
            (
                Params {
                    eta_winner: 0.0,
                    ..ok.clone()
                },
                ParamError::EtaWinner(0.0),
            ),
            (
                Params {
                    eta_neighbor: -1.0,
                    ..ok.clone()
                },
                ParamError::EtaNeighbor(-1.0),
            ),
            (
                Params {
                    t_e: 0,
                    ..ok.clone()
                },
                ParamError::TE,
            ),
            (
                Params {
                    t_m: 0,
                    ..ok.clone()
                },
                ParamError::TM,
            ),
            (
                Params {
                    alpha: 0,
                    ..ok.clone()
                },
                ParamError::Alpha,
            ),
            (
                Params {
                    tau: 0,
                    ..ok.clone()
                },
                ParamError::Tau,
            ),
            (
                Params {
                    lambda: Some(0),
                    ..ok.clone()
                },
                ParamError::Lambda,
            ),
            (
                Params {
                    kappa: 0.0,
                    ..ok.clone()
                },
                ParamError::Kappa(0.0),
            ),
            (
                Params {
                    epsilon: -1.0,
                    ..ok.clone()
                },
                ParamError::Epsilon(-1.0),
            ),
            (
                Params {
                    distance_offset: 0.0,
                    ..ok.clone()
                },
                ParamError::DistanceOffset(0.0),
            ),
            (
                Params {
                    max_nodes: 1,
                    ..ok.clone()
                },
                ParamError::MaxNodes(1),
            ),
            (
                Params {
                    max_epochs: 0,
                    ..ok.clone()
                },
                ParamError::MaxEpochs,
            ),
        ];
        for (p, e) in cases {
            assert_eq!(p.validate(), Err(e));
        }
        assert!(matches!(
            Params {
                kappa: f64::NAN,
                ..ok
            }
            .validate(),
            Err(ParamError::Kappa(_))
        ));
    }
}
