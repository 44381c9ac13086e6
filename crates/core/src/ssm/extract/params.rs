//! The parameters of CrySSMEx's main loop, checked once ([`ExtractParams::validate`]).
use super::super::undi::UndiTest;

/// Parameters of the main loop.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ExtractParams {
    /// Moore machine instead of Mealy (default false).
    pub moore: bool,
    /// Iterations without improvement before stopping (Def. 24; thesis: 5).
    pub tau: usize,
    /// Stop once the machine has this many states (memory cap; the split of one leaf may
    /// overshoot it, no further leaf is split once it is reached).
    pub max_states: usize,
    /// Stop after this much wall-clock time.
    pub max_seconds: f64,
    /// Stop after this many iterations.
    pub max_iterations: usize,
    /// Complete split (true) or basic split (false, the thesis's choice).
    pub complete_split: bool,
    /// Recursion depth of the complete split.
    pub max_split_depth: usize,
    /// Inputs tried per state when a split does not separate its vectors.
    pub split_attempts: usize,
    /// Apply UNDI merging (Alg. 5 lines 9–12).
    pub merge: bool,
    /// A split on output first tries plain nearest-model vectors per output class; it is kept
    /// when its routing removes at least this fraction of the output entropy of the split data,
    /// else the label-constrained split (Eqs. 30–32) is used.
    pub geometric_separation: f64,
    /// A class of split data needs at least this many vectors to get its own model vector;
    /// smaller classes join the leaf's rest. Noise (misquantized inputs and outputs) otherwise
    /// creates a state per stray label.
    pub min_class_points: usize,
    /// … and at least this fraction of the split data.
    pub min_class_fraction: f64,
    /// How the improvement measure scores the outputs (see [`Scoring`]).
    pub scoring: Scoring,
    /// Folds of [`Scoring::HeldOut`] (at most one per sequence; a single sequence is cut into
    /// this many contiguous pieces).
    pub folds: usize,
    /// What the machine's own description costs in the improvement measure.
    pub structure: StructureCost,
    /// The UNDI merge's comparison of two states.
    pub undi: UndiTest,
}

/// How the improvement measure of the main loop scores the training outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scoring {
    /// The filtering parser's log-loss on the data the machine was counted from, started and
    /// re-anchored on the training state (which the CVQ placed with the very output scored).
    #[default]
    InSample,
    /// Cross-fitted: the sequences are dealt into folds; each fold's outputs are scored by the
    /// machine counted from the other folds (the partition is shared), started and re-anchored
    /// on the state placed from y(t−1) alone — as a predictor places it — with each (q, x)
    /// distribution backed off to p(y | x) of the other folds (one pseudo-event). Mealy only;
    /// Moore machines are scored in-sample.
    HeldOut,
}

/// The model term of the improvement measure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StructureCost {
    /// ½·log2 N bits per free transition probability (transitions − observed (q, x) pairs): a
    /// deterministic group costs nothing.
    #[default]
    Bic,
    /// The BIC plus the bits naming every transition's output and next state,
    /// log2 |Y| + log2 |Q| each: a state's transitions cost what writing them down costs.
    Full,
    /// No model term (with held-out scoring, over-fitting is paid in held-out bits).
    None,
}

impl Default for ExtractParams {
    fn default() -> Self {
        ExtractParams {
            moore: false,
            tau: 5,
            max_states: 20_000,
            max_seconds: 600.0,
            max_iterations: 1_000,
            complete_split: false,
            max_split_depth: 8,
            split_attempts: 4,
            merge: true,
            geometric_separation: 0.1,
            min_class_points: 2,
            min_class_fraction: 0.02,
            scoring: Scoring::InSample,
            folds: 5,
            structure: StructureCost::Bic,
            undi: UndiTest::Support,
        }
    }
}

/// A rule [`ExtractParams`] breaks.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExtractParamError {
    #[error("tau must be at least 1 (iterations without improvement before stopping)")]
    Tau,
    #[error("max_states must be at least 1")]
    MaxStates,
    #[error("max_seconds must be positive, got {0}")]
    MaxSeconds(f64),
    #[error("split_attempts must be at least 1")]
    SplitAttempts,
    #[error("geometric_separation must be in [0, 1], got {0}")]
    GeometricSeparation(f64),
    #[error("min_class_fraction must be in [0, 1], got {0}")]
    MinClassFraction(f64),
    #[error("folds must be at least 2, got {0}")]
    Folds(usize),
    #[error("the Hoeffding test's alpha must be in (0, 1), got {0}")]
    HoeffdingAlpha(f64),
}

impl ExtractParams {
    /// Checks every rule once, before the main loop runs ([`super::extract`] calls it).
    pub fn validate(&self) -> Result<(), ExtractParamError> {
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        if self.tau == 0 {
            return Err(ExtractParamError::Tau);
        }
        if self.max_states == 0 {
            return Err(ExtractParamError::MaxStates);
        }
        // NaN fails the comparison; infinity (no time limit) passes.
        if self.max_seconds.is_nan() || self.max_seconds <= 0.0 {
            return Err(ExtractParamError::MaxSeconds(self.max_seconds));
        }
        if self.split_attempts == 0 {
            return Err(ExtractParamError::SplitAttempts);
        }
        if !unit(self.geometric_separation) {
            return Err(ExtractParamError::GeometricSeparation(
                self.geometric_separation,
            ));
        }
        if !unit(self.min_class_fraction) {
            return Err(ExtractParamError::MinClassFraction(self.min_class_fraction));
        }
        if self.folds < 2 {
            return Err(ExtractParamError::Folds(self.folds));
        }
        if let UndiTest::Hoeffding { alpha } = self.undi
            && (alpha.is_nan() || alpha <= 0.0 || alpha >= 1.0)
        {
            return Err(ExtractParamError::HoeffdingAlpha(alpha));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rule_is_checked_with_its_own_error() {
        assert_eq!(ExtractParams::default().validate(), Ok(()));
        let d = ExtractParams::default;
        let cases = [
            (ExtractParams { tau: 0, ..d() }, ExtractParamError::Tau),
            (
                ExtractParams {
                    max_states: 0,
                    ..d()
                },
                ExtractParamError::MaxStates,
            ),
            (
                ExtractParams {
                    max_seconds: 0.0,
                    ..d()
                },
                ExtractParamError::MaxSeconds(0.0),
            ),
            (
                ExtractParams {
                    split_attempts: 0,
                    ..d()
                },
                ExtractParamError::SplitAttempts,
            ),
            (
                ExtractParams {
                    geometric_separation: 1.5,
                    ..d()
                },
                ExtractParamError::GeometricSeparation(1.5),
            ),
            (
                ExtractParams {
                    min_class_fraction: -0.1,
                    ..d()
                },
                ExtractParamError::MinClassFraction(-0.1),
            ),
            (
                ExtractParams { folds: 1, ..d() },
                ExtractParamError::Folds(1),
            ),
            (
                ExtractParams {
                    undi: UndiTest::Hoeffding { alpha: 1.0 },
                    ..d()
                },
                ExtractParamError::HoeffdingAlpha(1.0),
            ),
        ];
        for (p, want) in cases {
            assert_eq!(p.validate(), Err(want));
        }
        // NaN is refused, no time limit is not.
        let nan = ExtractParams {
            max_seconds: f64::NAN,
            ..d()
        };
        assert!(matches!(
            nan.validate(),
            Err(ExtractParamError::MaxSeconds(v)) if v.is_nan()
        ));
        let unlimited = ExtractParams {
            max_seconds: f64::INFINITY,
            ..d()
        };
        assert_eq!(unlimited.validate(), Ok(()));
    }
}
