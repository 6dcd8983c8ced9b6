//! What the three DBN filters share: [`ExactFilter`], [`BkFilter`] and [`ParticleFilter`] are
//! each a [`Filter`], so a run ([`super::run::track_stream`]) and a user's own loop drive any of
//! them the same way.

use super::boyen_koller::BkFilter;
use super::exact::ExactFilter;
use super::particle::ParticleFilter;
use crate::runtime::Result;

/// A filter over the slices of one sequence.
pub trait Filter {
    /// Advances by one slice with its observation (one entry per variable, `None` where it
    /// was not observed); returns (the filter's estimate of) `log P(y_t | y_0..y_{t-1})`.
    fn step(&mut self, observation: &[Option<usize>]) -> Result<f64>;
    /// Every variable's filtered marginal after the last step, `marginals[v][s]`.
    fn marginals(&self) -> &[Vec<f64>];
    /// (The estimate of) `log P(y_0..y_t)`.
    fn log_likelihood(&self) -> f64;
    /// Entries of the largest clique table a step propagates; 0 for a sampler.
    fn largest_clique(&self) -> usize {
        0
    }
}

impl Filter for ExactFilter {
    fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        ExactFilter::step(self, observation)
    }
    fn marginals(&self) -> &[Vec<f64>] {
        ExactFilter::marginals(self)
    }
    fn log_likelihood(&self) -> f64 {
        ExactFilter::log_likelihood(self)
    }
    fn largest_clique(&self) -> usize {
        ExactFilter::largest_clique(self)
    }
}

impl Filter for BkFilter {
    fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        BkFilter::step(self, observation)
    }
    fn marginals(&self) -> &[Vec<f64>] {
        BkFilter::marginals(self)
    }
    fn log_likelihood(&self) -> f64 {
        BkFilter::log_likelihood(self)
    }
    fn largest_clique(&self) -> usize {
        BkFilter::largest_clique(self)
    }
}

impl Filter for ParticleFilter<'_> {
    fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        ParticleFilter::step(self, observation)
    }
    fn marginals(&self) -> &[Vec<f64>] {
        ParticleFilter::marginals(self)
    }
    fn log_likelihood(&self) -> f64 {
        ParticleFilter::log_likelihood(self)
    }
}
