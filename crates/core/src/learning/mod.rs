//! The learner of thesis §4.1.2 and §6.2: a tree of regions over the motor space, each with its
//! own quantizers and machines; active choice of the next push; prediction; evaluation.
//!
//! - [`regions`]: the region tree and the split criterion Γ.
//! - [`policy`]: the ε-greedy choice of the next action (Algorithm 3, line 2).
//! - [`progress`]: learning progress, the reward of a region (IAC, R-IAC).
//! - [`params`]: what shapes a learner, checked once ([`params::LearnerParams::validate`]).
//! - [`learner`]: trials in, per-region RobustGNG quantizers and CrySSMEx machines out; a
//!   trial's normalised features while the learner needs them are in `prepared`.
//! - [`model`]: what a learner is made of as a store keeps it: region models and the head.
//! - [`decode`]: local linear maps of the output per input node (the precise decoding).
//! - [`carry`]: how much of the maps' error on a push's last step a one-step prediction adds.
//! - [`contact`]: where fingers touched objects, which a rollout's object is moved out of.
//! - [`predict`]: one-step, long-term (Eq. 38) and concept predictions in physical units.
//! - [`rest_poses`]: the poses an object comes to rest in, which a rollout at rest lands on.
//! - [`start_poses`]: where pushes begin, the prior of a noisy push's first pose.
//! - [`evaluate`], [`stats`]: errors against the persistence and constant-velocity baselines.
//! - [`reference`](mod@reference): k-NN one-step and nearest-actions long-term references (yardsticks).
pub mod carry;
pub mod contact;
pub mod decode;
pub mod evaluate;
pub mod learner;
pub mod model;
pub mod params;
pub mod policy;
pub mod predict;
mod prepared;
pub mod progress;
pub mod reference;
pub mod regions;
pub mod rest_poses;
pub mod start_poses;
pub mod stats;
pub mod uncertainty;

/// Synthetic pushes for the unit tests: a finger moving along x at a speed set by the trial,
/// and an object that rests until the finger reaches it, then is pushed along at the finger's
/// speed (so every motion follows from the finger's and the object's poses).
#[cfg(test)]
pub(crate) mod testdata {
    use crate::trial::{Behavior, Pose, Step, Trial};

    /// Steps per trial.
    pub const STEPS: usize = 24;

    /// Trial `k`: the finger starts 3–4.5 cm behind the object and moves at `speed(k)`.
    pub fn sliding(k: usize) -> Trial {
        let v = speed(k);
        let x0 = -0.03 - 0.005 * (k % 4) as f64;
        let y = 0.01 * (k % 7) as f64;
        let steps = (0..STEPS)
            .map(|t| {
                let fx = x0 + v * t as f64;
                let object: Pose = [fx.max(0.0), y, 0.01, 0.0, 0.0, 0.0];
                let finger: Pose = [fx, y, 0.01, 0.0, 0.0, 0.0];
                Step { finger, object }
            })
            .collect();
        Trial {
            motor_command: [x0 + v * STEPS as f64, y, 0.01, 0.0, 0.0, 0.0],
            action: None,
            steps,
            behavior: Some(Behavior::Sliding),
            symbols: None,
        }
    }

    /// The finger's speed (m per step) in trial `k`.
    pub fn speed(k: usize) -> f64 {
        0.004 + 0.0005 * (k % 5) as f64
    }
}
