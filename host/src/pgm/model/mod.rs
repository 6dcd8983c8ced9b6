//! Networks and what makes them valid; no file format and no inference (see [`crate::pgm`]).

pub mod augmented;
pub mod clg;
pub mod evidence;
pub mod expression;
pub mod factor;
pub mod markov;
pub mod network;
pub mod random;

/// Any network bel reads, by kind (what [`crate::pgm::io::read_model`] returns and
/// [`crate::pgm::infer::query::Query`] compiles).
#[derive(Clone, Debug, PartialEq)]
pub enum Model {
    Discrete(network::BayesNet),
    /// A CLG network with at least one continuous node.
    Clg(clg::ClgNet),
    /// A CLG network with softmax or nonlinear nodes.
    Augmented(augmented::AugmentedClg),
    Markov(markov::MarkovNet),
}

impl Model {
    /// The narrowest kind that holds `net`: discrete without continuous nodes.
    pub fn from_clg(net: clg::ClgNet) -> Model {
        if net.continuous.is_empty() { Model::Discrete(net.discrete) } else { Model::Clg(net) }
    }

    /// The narrowest kind that holds `net`: CLG (or discrete) without softmax and nonlinear
    /// nodes.
    pub fn from_augmented(net: augmented::AugmentedClg) -> Model {
        if net.softmax.is_empty() && net.nonlinear.is_empty() {
            Model::from_clg(net.clg)
        } else {
            Model::Augmented(net)
        }
    }
}
