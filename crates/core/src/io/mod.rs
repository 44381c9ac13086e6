//! Readers of the command line's file formats, with errors that name the line and field.
pub mod csv;
pub mod fixed;
pub mod packed;
pub mod packed32;
pub mod sequences;
