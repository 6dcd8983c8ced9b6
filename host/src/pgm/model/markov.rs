//! Markov networks as bare factors: what a UAI file gives (its `.uai` models, `MARKOV` and
//! `BAYES` alike, are read into [`MarkovNet`] by [`crate::pgm::io::uai`]); compiled by
//! [`crate::pgm::infer::junction_tree::JunctionTree::from_factors`].

use crate::pgm::model::factor::Factor;
use crate::runtime::{Result, invalid};

/// A model as a UAI file gives it: cardinalities and factors whose product is the unnormalised
/// joint. A `BAYES` file's CPTs are read the same way (their product is the joint, with total
/// 1), so inference needs no second type.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkovNet {
    pub cards: Vec<usize>,
    pub factors: Vec<Factor>,
}

impl MarkovNet {
    /// A network without tables whose variables and states are named by their indices (a UAI
    /// model names neither), for answers that go by name.
    pub fn index_names(&self) -> super::network::BayesNet {
        super::network::BayesNet {
            name: String::new(),
            variables: self
                .cards
                .iter()
                .enumerate()
                .map(|(v, &c)| super::network::Variable {
                    name: v.to_string(),
                    states: (0..c).map(|s| s.to_string()).collect(),
                })
                .collect(),
            cpts: Vec::new(),
        }
    }

    /// The natural log of the product of the factors at a full assignment, which is how MAP
    /// answers are compared (ties are common). Errors on a wrong length or a state out of range.
    pub fn log_score(&self, states: &[usize]) -> Result<f64> {
        if states.len() != self.cards.len() || states.iter().zip(&self.cards).any(|(&s, &k)| s >= k) {
            return Err(invalid(format!(
                "an assignment of {} states does not fit {} variables with cardinalities {:?}",
                states.len(),
                self.cards.len(),
                self.cards
            )));
        }
        Ok(self
            .factors
            .iter()
            .map(|f| {
                let at = f.vars().iter().zip(f.cards()).fold(0, |i, (&v, &k)| i * k + states[v]);
                f.log_values()[at]
            })
            .sum())
    }
}
