//! Evidence for one inference on a discrete, CLG or augmented network, by name (the networks
//! resolve the names: [`crate::pgm::infer::strong_junction_tree`]'s `resolve`).

/// Evidence for one inference, by name: hard discrete states, soft (likelihood) vectors on
/// discrete variables, and observed values of continuous variables.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClgEvidence {
    pub discrete: Vec<(String, String)>,
    pub soft: Vec<(String, Vec<f64>)>,
    pub continuous: Vec<(String, f64)>,
}
