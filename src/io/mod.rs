//! Reading data files for the command-line tools.

pub mod csv;
