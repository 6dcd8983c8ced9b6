//! Probabilistic graphical models: discrete Bayesian networks ([`network`]), read and written
//! as BIF ([`bif`]) and read from XMLBIF ([`xmlbif`]) and Hugin `.net` ([`hugin`]), their
//! tables as log-space factors ([`factor`]), and exact inference by variable elimination
//! ([`elimination`]): posterior marginals, `log P(evidence)` and the most probable explanation;
//! [`junction_tree`] compiles a network once so that each evidence case, hard or soft, costs two
//! passes of messages for all marginals. [`uai`] reads the UAI competition's Markov networks,
//! which [`JunctionTree::from_factors`] compiles from bare factors. [`clg`] adds continuous
//! (conditional linear Gaussian) nodes, bel's JSON format for them, and exact inference.

pub mod bif;
pub mod cases;
pub mod clg;
pub mod elimination;
pub mod factor;
pub mod hugin;
pub mod junction_tree;
pub mod network;
pub mod propagation;
pub mod source;
mod tokens;
pub(crate) mod triangulation;
pub mod uai;
pub mod xmlbif;

pub use clg::{ClgEvidence, ClgJunctionTree, ClgNet, ClgPosterior, ContinuousNode, LinearGaussian};
pub use elimination::{Explanation, Posteriors, most_probable_explanation, posteriors};
pub use factor::Factor;
pub use junction_tree::{Calibrated, CliqueSize, JunctionTree};
pub use network::{BayesNet, Cpt, Variable};
pub use propagation::Likelihoods;
