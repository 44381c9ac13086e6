//! The simulated pushing scene (thesis ch. 3 and §6.2.1, DESIGN §7): configuration and
//! objects ([`scene`]), the action space ([`action`]), the rapier3d simulation and recording
//! ([`simulator`]), tracker noise ([`noise`]) and SVG drawings of trials ([`render`]).
pub mod action;
pub mod noise;
pub mod render;
pub mod scene;
pub mod simulator;

pub use action::ActionSpace;
pub use noise::TrackerNoise;
pub use scene::{BoxShape, ConfigError, Cuboid, ObjectKind, PolyflapShape, SceneConfig};
pub use simulator::Simulator;
