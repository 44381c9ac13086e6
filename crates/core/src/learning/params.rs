//! What shapes a learner ([`LearnerParams`], thesis §6.2.1 for the defaults) and the rules they
//! are checked against ([`LearnerParams::validate`]), once, where they enter: the service's
//! scene settings, the CLI's `--params`, the experiments.
use serde::{Deserialize, Serialize};

use super::decode::LocalMapParams;
use super::policy::PolicyParams;
use crate::features::{FilterParams, LabelThresholds};
use crate::quantize;
use crate::ssm::ExtractParams;
use crate::trial::TrialLimits;

/// Everything that shapes learning; the defaults are the thesis's (§6.2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LearnerParams {
    /// Trials after which a region is split (thesis: 10).
    pub phi: usize,
    /// Trials the normalisation is fitted on before anything is learnt.
    pub scaling_trials: usize,
    pub policy: PolicyParams,
    pub input_quantizer: quantize::Params,
    pub output_quantizer: quantize::Params,
    pub extract: ExtractParams,
    pub labels: LabelThresholds,
    pub limits: TrialLimits,
    /// How predicted poses are decoded from the machines.
    pub decoding: Decoding,
    /// Ridge weights of the local linear maps ([`Decoding::LocalLinear`]).
    pub local_maps: LocalMapParams,
    /// Filtering of tracked object poses, for training and for queries.
    pub filter: FilterParams,
    /// Which leaf's model answers a prediction.
    pub region_choice: RegionChoice,
    /// How a push's behaviour is read from the concept machine.
    pub concept_decoding: ConceptDecoding,
    pub seed: u64,
    /// Trials a region learns from at most (a reservoir sample beyond that).
    pub max_region_trials: usize,
    /// A region refits its quantizers (and then its machines and maps) once the trials that
    /// entered it since its last fit make up this share of its trials, not for each one
    /// (at least one: 1/6 refits a reservoir of 30 every 5th trial it takes, a region of
    /// 12–17 every 2nd, below 12 on every trial, as the thesis does). A region that holds
    /// more than φ trials is one that may not split; there one trial barely moves the data,
    /// while the refit and the row a store rewrites for it cost as much as on the first. A
    /// share above 1/φ would put refits off in regions that still split.
    /// 0: refit on every trial.
    pub refit_share: f64,
    /// Smallest share of the action space (of the reference motor commands) a split may leave
    /// to either child.
    pub min_region_share: f64,
    /// Leaves at most, whatever the references.
    pub max_leaves: usize,
    /// Entries kept per history (reward series of a region, action log) before compaction.
    pub history_cap: usize,
}

impl Default for LearnerParams {
    fn default() -> Self {
        LearnerParams {
            phi: 10,
            scaling_trials: 10,
            policy: PolicyParams::default(),
            // The thesis's robot preset with κ = 8 instead of 1: with K counted per vector
            // (see `quantize::mdl`) κ = 1 leaves ~14 input symbols per region, too coarse to
            // tell the object's speed apart; κ = 8 measured one-step NRMSE 0.034 against 0.066
            // at 100 trials (persistence 0.094), for about twice the training time.
            //
            // Every warm start stops after T_m = 25 epochs without a lower MDL instead of the
            // cold fit's 100 (`quantize::Params::warm_t_m`): it begins at the previous MDL
            // minimum, on data that grew by one trial or changed by a share, and the long wait
            // that lets a cold fit grow through MDL plateaus is then spent confirming it. In a
            // region with a full reservoir, 100 kept growing the output quantizer by tiny MDL
            // gains (540 output nodes, 275 input nodes, 0.75 s of CPU per trial, `bench learning
            // --trials 100 --max-leaves 2`; with 25: 205 and 226 nodes, 0.15 s). Regions that
            // still split kept 100 until session 26: with 25 there too, `bench learning --trials
            // 300 --physics varied` learns in 21 s instead of 43 (28 s of CPU instead of 69),
            // and `experiment push` at 300 trials gave one-step 0.087 mm against 0.086 and
            // long-term 4.92 against 4.92 (varied, seed 3), 2.24 / 2.72 against 2.22 / 2.78
            // (fixed, `--noise`, seed 5); see README for 500 trials. 10 gave 1,053 machine
            // states against 117.
            input_quantizer: quantize::Params {
                kappa: 8.0,
                warm_t_m: Some(WARM_T_M),
                ..quantize::Params::robot_input()
            },
            output_quantizer: quantize::Params {
                warm_t_m: Some(WARM_T_M),
                ..quantize::Params::robot_output()
            },
            extract: ExtractParams::default(),
            labels: LabelThresholds::default(),
            limits: TrialLimits::default(),
            decoding: Decoding::default(),
            local_maps: LocalMapParams::default(),
            filter: FilterParams::default(),
            region_choice: RegionChoice::default(),
            concept_decoding: ConceptDecoding::default(),
            seed: 0,
            max_region_trials: 30,
            refit_share: 1.0 / 6.0,
            min_region_share: 1.0 / 512.0,
            max_leaves: 1024,
            history_cap: 1000,
        }
    }
}

/// T_m of the quantizers' warm starts (see [`LearnerParams::default`]).
pub(super) const WARM_T_M: usize = 25;

/// The two decodings of DESIGN §4.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decoding {
    /// Λ_s⁻¹: the expected state model vector of the predicted state distribution.
    StateVectors,
    /// Λ_o⁻¹: the current pose composed with the expected output prototype.
    OutputPrototypes,
    /// The current pose composed with the output of the input node's local linear map
    /// ([`super::decode`]); the default: measured best, see the experiment notes in README.
    #[default]
    LocalLinear,
}

/// Which leaf's model answers a prediction for a motor command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegionChoice {
    /// The leaf the motor command routes to (thesis).
    Routed,
    /// The leaf with current machines whose trials hold the motor command nearest to it
    /// ([`super::learner::Learner::predicting_region`]).
    #[default]
    NearestData,
}

/// How `predict_concept` reads a push's behaviour from the concept machine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConceptDecoding {
    /// The mean over steps of each step's marginal behaviour probabilities, and each step's
    /// most probable concept (the default).
    #[default]
    MeanMarginal,
    /// The behaviour whose concepts most probably accompany the predicted trajectory's motions
    /// step by step (the push as one mode; see `predict::most_likely_behavior`); measured in
    /// README ("Precision, noise and references"): per-step symbols better on clean pushes,
    /// worse with tracker noise.
    MostLikelyBehavior,
}

/// A rule [`LearnerParams`] breaks.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LearnerParamError {
    #[error("phi must be at least 1 (trials after which a region is split)")]
    Phi,
    #[error("scaling_trials must be at least 1")]
    ScalingTrials,
    #[error("min_region_share must be in [0, 0.5], got {0}")]
    MinRegionShare(f64),
    #[error("max_leaves must be at least 1")]
    MaxLeaves,
    #[error("refit_share must be a finite number ≥ 0, got {0}")]
    RefitShare(f64),
    #[error("history_cap must be at least 2, got {0}")]
    HistoryCap(usize),
    #[error("policy.epsilon must be in [0, 1], got {0}")]
    Epsilon(f64),
    #[error("policy.candidates must be at least 1")]
    Candidates,
    #[error("policy.progress.window must be at least 1")]
    ProgressWindow,
    #[error("policy.progress.exploration must be finite and at least 0, got {0}")]
    Exploration(f64),
    #[error("policy.progress.uncertainty must be finite and at least 0, got {0}")]
    Uncertainty(f64),
    #[error(
        "limits.min_steps must be at least 3 and at most limits.max_steps, got {min} and {max}"
    )]
    StepLimits { min: usize, max: usize },
    #[error("local_maps.{name} must be finite and at least 0, got {value}")]
    LocalMaps { name: &'static str, value: f64 },
    #[error("input_quantizer: {0}")]
    InputQuantizer(quantize::ParamError),
    #[error("output_quantizer: {0}")]
    OutputQuantizer(quantize::ParamError),
    #[error("extract: {0}")]
    Extract(#[from] crate::ssm::ExtractParamError),
}

impl LearnerParams {
    /// Checks every rule once; a learner built from parameters that pass does not fail on them
    /// later (a service refuses a scene's settings up front instead of failing its training).
    pub fn validate(&self) -> Result<(), LearnerParamError> {
        use LearnerParamError as E;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if self.phi == 0 {
            return Err(E::Phi);
        }
        if self.scaling_trials == 0 {
            return Err(E::ScalingTrials);
        }
        if !(0.0..=0.5).contains(&self.min_region_share) {
            return Err(E::MinRegionShare(self.min_region_share));
        }
        if self.max_leaves == 0 {
            return Err(E::MaxLeaves);
        }
        if !non_negative(self.refit_share) {
            return Err(E::RefitShare(self.refit_share));
        }
        if self.history_cap < 2 {
            return Err(E::HistoryCap(self.history_cap));
        }
        let policy = &self.policy;
        if !(0.0..=1.0).contains(&policy.epsilon) {
            return Err(E::Epsilon(policy.epsilon));
        }
        if policy.candidates == 0 {
            return Err(E::Candidates);
        }
        if policy.progress.window == 0 {
            return Err(E::ProgressWindow);
        }
        if !non_negative(policy.progress.exploration) {
            return Err(E::Exploration(policy.progress.exploration));
        }
        if !non_negative(policy.progress.uncertainty) {
            return Err(E::Uncertainty(policy.progress.uncertainty));
        }
        let limits = &self.limits;
        if limits.min_steps < 3 || limits.min_steps > limits.max_steps {
            return Err(E::StepLimits {
                min: limits.min_steps,
                max: limits.max_steps,
            });
        }
        let maps = &self.local_maps;
        for (name, value) in [
            ("node_ridge", maps.node_ridge),
            ("region_ridge", maps.region_ridge),
            ("clamp_margin", maps.clamp_margin),
            ("bandwidth", maps.bandwidth),
            ("residual_carry", maps.residual_carry),
        ] {
            if !non_negative(value) {
                return Err(E::LocalMaps { name, value });
            }
        }
        self.input_quantizer.validate().map_err(E::InputQuantizer)?;
        self.output_quantizer
            .validate()
            .map_err(E::OutputQuantizer)?;
        self.extract.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_and_each_rule_has_its_own_error() {
        assert_eq!(LearnerParams::default().validate(), Ok(()));
        let d = LearnerParams::default;
        let policy = PolicyParams {
            epsilon: 1.5,
            ..PolicyParams::default()
        };
        let maps = LocalMapParams {
            bandwidth: f64::NAN,
            ..LocalMapParams::default()
        };
        let mut gng = d().input_quantizer;
        gng.t_e = 0;
        let cases = [
            (LearnerParams { phi: 0, ..d() }, "phi"),
            (
                LearnerParams {
                    min_region_share: 0.7,
                    ..d()
                },
                "min_region_share",
            ),
            (
                LearnerParams {
                    history_cap: 1,
                    ..d()
                },
                "history_cap",
            ),
            (LearnerParams { policy, ..d() }, "policy.epsilon"),
            (
                LearnerParams {
                    local_maps: maps,
                    ..d()
                },
                "local_maps.bandwidth",
            ),
            (
                LearnerParams {
                    input_quantizer: gng,
                    ..d()
                },
                "input_quantizer: ",
            ),
            (
                LearnerParams {
                    limits: TrialLimits {
                        min_steps: 2,
                        max_steps: 100,
                    },
                    ..d()
                },
                "limits.min_steps",
            ),
            (
                LearnerParams {
                    extract: ExtractParams {
                        tau: 0,
                        ..ExtractParams::default()
                    },
                    ..d()
                },
                "extract: tau",
            ),
        ];
        for (p, want) in cases {
            let e = p.validate().unwrap_err().to_string();
            assert!(e.starts_with(want), "{e:?} should start with {want:?}");
        }
    }
}
