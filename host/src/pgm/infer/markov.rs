//! Exact inference on a [`MarkovNet`]: its junction tree, and the most probable explanation
//! by max-product elimination (the UAI competition's MAP task).

use crate::pgm::infer::elimination::{Explanation, max_product_assignment};
use crate::pgm::infer::junction_tree::JunctionTree;
use crate::pgm::model::markov::MarkovNet;
use crate::runtime::Result;

impl MarkovNet {
    pub fn junction_tree(&self) -> Result<JunctionTree> {
        JunctionTree::from_factors(self.cards.clone(), &self.factors)
    }

    /// The competition's MAP task: an assignment maximising the product of the factors given
    /// hard evidence, by max-product elimination.
    pub fn most_probable_explanation(&self, evidence: &[(usize, usize)]) -> Result<Explanation> {
        max_product_assignment(&self.cards, &self.factors, evidence)
    }
}
