//! Hybrid networks with conditional linear Gaussian (CLG) nodes: the model ([`model`]), bel's
//! JSON format for it and pgmpy's hybrid JSON ([`json`]), Hugin `.net` with CG nodes
//! ([`hugin`]), and exact inference on a strong junction tree after Lauritzen & Jensen (2001)
//! ([`strong_junction_tree`]), and anytime inference by enumerating discrete hypotheses
//! ([`enumerate`]). Networks with softmax children of continuous parents and nonlinear CPDs
//! ([`augmented`]) are inferred inside the strong junction tree
//! ([`augmented_junction_tree`]) or on the enumeration, their nonlinear nodes made CLG nodes by
//! quadrature ([`linearize`](mod@linearize)); likelihood weighting is the sampling baseline
//! ([`likelihood_weighting`](mod@likelihood_weighting)) and seeded random networks are there to measure them on
//! ([`random`]).

pub mod augmented;
pub mod augmented_junction_tree;
pub mod enumerate;
pub mod expression;
pub mod hugin;
pub mod json;
pub mod likelihood_weighting;
pub mod linearize;
pub mod model;
pub mod random;
pub mod strong_junction_tree;

pub use augmented::{
    AugmentedClg, AugmentedPosterior, NonlinearCpd, NonlinearFn, NonlinearNode, Softmax, SoftmaxNode, crop,
};
pub use augmented_junction_tree::AugmentedJunctionTree;
pub use enumerate::{Enumerated, Enumerator, Hypothesis, Stop};
pub use expression::Expr;
pub use likelihood_weighting::{Weighted, likelihood_weighting, likelihood_weighting_augmented};
pub use linearize::linearize;
pub use model::{ClgNet, ContinuousNode, LinearGaussian};
pub use random::{RandomClg, random_augmented, random_clg};
pub use strong_junction_tree::{ClgEvidence, ClgJunctionTree, ClgPosterior, Component};

#[cfg(test)]
mod tests;
