//! The thesis's experiments, sized as commands (not tests): data generators, runners and
//! the tables and figures they print.
pub mod automaton;
pub mod push;
pub mod push_plots;
pub mod synthetic;
pub mod voronoi_svg;
