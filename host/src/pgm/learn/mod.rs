//! Learning a network from data: the fourth layer of [`crate::pgm`], above inference, which
//! its expectation steps call.
//!
//! - [`parameters`]: the CPTs of a discrete Bayesian network of known structure, by maximum
//!   likelihood or with Dirichlet pseudo-counts, in closed form from complete data and by EM
//!   (expected counts from junction-tree clique posteriors) where values are missing.

pub mod parameters;

pub use parameters::{Learned, ParameterOptions, Start, learn_parameters};
