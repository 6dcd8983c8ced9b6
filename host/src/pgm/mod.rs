//! Probabilistic graphical models, in three layers that import only downwards:
//!
//! - [`model`]: what a network is and what makes it valid: discrete Bayesian networks
//!   ([`BayesNet`]), log-space factors ([`Factor`]), Markov networks as bare factors, CLG
//!   networks ([`ClgNet`]) and augmented ones with softmax and nonlinear nodes
//!   ([`AugmentedClg`]), the expressions of nonlinear CPDs, evidence, and seeded random
//!   networks to measure on.
//! - [`io`]: file formats, each reader with errors that name the file and line: BIF, XMLBIF,
//!   Hugin `.net` (discrete and CG nodes), the UAI competition's files, bel's JSON for hybrid
//!   networks (and pgmpy's), the evidence CSV, and the size-checked source reader.
//! - [`infer`]: exact inference by variable elimination (marginals, `log P(evidence)`, the
//!   most probable explanation) and by junction tree (one compilation, two passes per evidence
//!   case), both over one triangulation; on CLG networks the strong junction tree (Lauritzen &
//!   Jensen 2001) and the anytime enumeration of discrete hypotheses; on augmented ones the
//!   same two after quadrature; likelihood weighting as the sampling baseline, and forward
//!   sampling on the same passes.
//! - [`learn`]: parameters of a Bayesian network from data with missing values (counts, or EM
//!   whose E-step is the junction tree).

pub mod infer;
pub mod io;
pub mod learn;
pub mod model;

pub use infer::augmented::AugmentedPosterior;
pub use infer::augmented_junction_tree::AugmentedJunctionTree;
pub use infer::elimination::{Explanation, Posteriors, most_probable_explanation, posteriors};
pub use infer::enumerate::{Enumerated, Enumerator, Hypothesis, Stop};
pub use infer::junction_tree::{Calibrated, CliqueSize, JunctionTree};
pub use infer::likelihood_weighting::{
    Draw, Weighted, blanked, forward_samples, likelihood_weighting, likelihood_weighting_augmented,
};
pub use infer::linearize::linearize;
pub use infer::propagation::Likelihoods;
pub use infer::query::{Answer, How, Method, Options, Posterior, Query};
pub use infer::strong_junction_tree::{ClgJunctionTree, ClgPosterior, Component};
pub use io::read_model;
pub use learn::{
    Learned, LearnedStructure, ParameterOptions, Start, StructureOptions, data_log_likelihood, learn_parameters,
    learn_parameters_on, learn_structure,
};
pub use model::Model;
pub use model::augmented::{AugmentedClg, NonlinearCpd, NonlinearFn, NonlinearNode, Softmax, SoftmaxNode, crop};
pub use model::clg::{ClgNet, ContinuousNode, LinearGaussian};
pub use model::evidence::ClgEvidence;
pub use model::expression::Expr;
pub use model::factor::Factor;
pub use model::markov::MarkovNet;
pub use model::network::{BayesNet, Cpt, Variable};
pub use model::random::{RandomClg, random_augmented, random_clg};
