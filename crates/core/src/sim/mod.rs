//! The simulated pushing scene (thesis ch. 3 and §6.2.1, DESIGN §7): configuration and
//! objects ([`scene`]), the action space ([`action`]), the rapier3d simulation and recording
//! ([`simulator`]), tracker noise ([`noise`]), per-trial physical variation ([`variation`]) and SVG drawings of trials ([`render`]).
pub mod action;
pub mod noise;
pub mod render;
pub mod scene;
pub mod simulator;
pub mod variation;

pub use action::ActionSpace;
pub use noise::TrackerNoise;
pub use scene::{BoxShape, ConfigError, Cuboid, ObjectKind, Physics, PolyflapShape, SceneConfig};
pub use simulator::Simulator;
pub use variation::{TrialPhysics, Variation};
