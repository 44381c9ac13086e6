//! The learner of thesis §4.1.2 and §6.2: a tree of regions over the motor space, each with its
//! own quantizers and machines; active choice of the next push; prediction; evaluation.
//!
//! - [`regions`]: the region tree and the split criterion Γ.
//! - [`policy`]: the ε-greedy choice of the next action (Algorithm 3, line 2).
//! - [`progress`]: learning progress, the reward of a region (IAC, R-IAC).
//! - [`learner`]: trials in, per-region RobustGNG quantizers and CrySSMEx machines out.
//! - [`predict`]: one-step, long-term (Eq. 38) and concept predictions in physical units.
//! - [`evaluate`], [`stats`]: errors against the persistence and constant-velocity baselines.
pub mod evaluate;
pub mod learner;
pub mod policy;
pub mod predict;
pub mod progress;
pub mod regions;
pub mod stats;
