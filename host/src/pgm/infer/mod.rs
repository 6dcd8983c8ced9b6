//! Inference on [`crate::pgm::model`]'s networks (see [`crate::pgm`] for the list).

pub mod augmented;
pub mod augmented_junction_tree;
pub mod elimination;
pub mod enumerate;
pub mod junction_tree;
pub mod likelihood_weighting;
pub mod linearize;
pub mod loopy_bp;
pub mod markov;
pub mod propagation;
pub mod query;
pub mod strong_junction_tree;
pub(crate) mod triangulation;

#[cfg(test)]
mod clg_tests;
