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

impl ClgEvidence {
    /// The hard evidence as `(variable, state)` slices, the form the discrete engines take.
    pub fn hard_refs(&self) -> Vec<(&str, &str)> {
        self.discrete.iter().map(|(v, s)| (v.as_str(), s.as_str())).collect()
    }

    pub fn soft_refs(&self) -> Vec<(&str, Vec<f64>)> {
        self.soft.iter().map(|(v, l)| (v.as_str(), l.clone())).collect()
    }

    /// Adds `other`'s evidence to this one's (a file's case on top of the command line's).
    pub fn extend(&mut self, other: &ClgEvidence) {
        self.discrete.extend(other.discrete.iter().cloned());
        self.soft.extend(other.soft.iter().cloned());
        self.continuous.extend(other.continuous.iter().cloned());
    }
}
