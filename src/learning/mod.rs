//! The learner of thesis §4.1.2 and §6.2: a tree of regions over the motor space, each with its
//! own quantizers and machines; active choice of the next push; prediction; evaluation.
pub mod policy;
pub mod regions;
pub mod stats;
