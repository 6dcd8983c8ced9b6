//! Learning a network from data: the fourth layer of [`crate::pgm`], above inference, which
//! its expectation steps call.
//!
//! - [`parameters`]: the CPTs of a discrete Bayesian network of known structure, by maximum
//!   likelihood or with Dirichlet pseudo-counts, in closed form from complete data and by EM
//!   (expected counts from junction-tree clique posteriors) where values are missing.
//! - [`structure`]: the graph too, by tabu search on BIC inside structural EM.
//! - [`hidden`]: hidden common causes proposed over the semi-cliques of a learned graph.

pub mod hidden;
pub mod parameters;
mod restricted;
pub mod structure;

pub use hidden::{Discovered, discover_hidden, semi_cliques};
pub use parameters::{Learned, ParameterOptions, Start, data_log_likelihood, learn_parameters, learn_parameters_on};
pub use structure::{LearnedStructure, StructureOptions, learn_structure, learn_structure_from, structural_hamming};
