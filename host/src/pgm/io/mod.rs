//! File formats of networks, evidence and answers, read (and, for BIF and bel's JSON,
//! written) into [`crate::pgm::model`]'s types; readers cap their input by
//! [`crate::runtime::limits`] and name the file and line in errors.

pub mod bif;
pub mod cases;
pub mod hugin;
pub mod json;
pub mod source;
mod tokens;
pub mod uai;
pub mod xmlbif;
