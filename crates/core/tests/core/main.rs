//! Library-level integration tests: the learner and the simulated scene, called as a user's
//! program would, without the binary or the service. One test binary for all of them.
mod learning;
mod sim_scene;
