//! Every file format of the architecture, each with its reader, writer and validation.
//!
//! Readers take a path (or, for tests and fuzzing, text plus the name to report) and return a
//! [`FormatError`](crate::FormatError) naming the file, the line and the field; none panics.

pub mod camera;
pub mod config;
pub mod crops;
mod csv_text;
mod key_path;
pub mod landmarks;
pub mod lanelet2;
pub mod mot;
pub mod scene;
mod text;
pub mod trajectory;
