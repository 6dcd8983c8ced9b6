//! Hybrid dynamic Bayesian networks and their filters: the model ([`model`]: a discrete 2TBN
//! with conditional linear-Gaussian continuous variables), observation sequences
//! ([`sequences`]), and trackers that share one interface ([`HybridTracker`]): the exact
//! filter over discrete histories and its bounded versions ([`exact`]), weight smoothing over
//! a lag ([`smooth`]), the factored belief state over subsystems ([`factored`]), and the baselines IMM ([`imm`]) and Rao-Blackwellised particle
//! filtering ([`rbpf`]); [`run`] names them ([`run::Method`]), runs one over a sequence and
//! measures the result. Their common belief state and reductions are [`hypothesis`]'s.

/// The two answers of a [`HybridTracker`] whose belief state is the one mixture of hypotheses
/// at the field path `$field`: its discrete marginals, continuous moments and softmax sensors'
/// distributions.
macro_rules! mixture_answers {
    ($($field:ident).+) => {
        fn discrete_marginals(&self) -> Vec<Vec<f64>> {
            super::hypothesis::discrete_marginals(&self.net.discrete.cardinalities(), &self.$($field).+)
        }

        fn continuous_moments(&self) -> (Vec<f64>, Vec<f64>) {
            super::hypothesis::continuous_moments(self.net.continuous.len(), &self.$($field).+)
        }

        fn sensor_marginals(
            &self,
            evidence: &$crate::dbn::hybrid::HybridSlice,
        ) -> $crate::runtime::Result<Vec<Vec<f64>>> {
            super::hypothesis::sensor_marginals(self.net, &[&self.$($field).+], None, evidence)
        }
    };
}

pub mod exact;
pub mod factored;
mod hypothesis;
pub mod imm;
mod kalman_batch;
pub mod model;
pub mod rbpf;
pub mod run;
pub mod sequences;
pub mod smooth;
mod systems;

pub use exact::HistoryFilter;
pub use factored::FactoredFilter;
pub use hypothesis::Reduction;
pub use imm::Imm;
pub use model::{ContinuousVar, GaussianCpd, HybridDbn, HybridSlice, SoftmaxSensor};
pub use rbpf::Rbpf;
pub use smooth::SmoothedFilter;

use crate::runtime::Result;

/// A filter of a hybrid DBN: fed one slice of evidence at a time, it answers the discrete
/// marginals and continuous moments given the evidence so far.
pub trait HybridTracker {
    /// Advances by one slice; returns `ln P(this slice's evidence | the earlier evidence)` as
    /// the filter estimates it.
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64>;
    /// Hypotheses (or particles) in the belief state now.
    fn hypotheses(&self) -> usize;
    /// `P(discrete variable v = s | evidence so far)`, `[v][s]`.
    fn discrete_marginals(&self) -> Vec<Vec<f64>>;
    /// The mean and variance of every continuous variable given the evidence so far.
    fn continuous_moments(&self) -> (Vec<f64>, Vec<f64>);
    /// `P(softmax sensor j = class | evidence so far)`, `[j][class]`, after a step with
    /// `evidence`: one-hot for a sensor it read, the belief's prediction for one it did not
    /// (by the quadrature that reading it would use).
    fn sensor_marginals(&self, evidence: &HybridSlice) -> Result<Vec<Vec<f64>>>;
}
