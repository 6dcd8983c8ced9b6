//! Probabilistic graphical models: discrete Bayesian networks ([`network`]), read and written
//! as BIF ([`bif`]), their tables as log-space factors ([`factor`]), and exact inference by
//! variable elimination ([`elimination`]): posterior marginals, `log P(evidence)` and the most
//! probable explanation.

pub mod bif;
pub mod elimination;
pub mod factor;
pub mod network;

pub use elimination::{Explanation, Posteriors, most_probable_explanation, posteriors};
pub use factor::Factor;
pub use network::{BayesNet, Cpt, Variable};
