//! Anytime inference in CLG networks (Lerner & Parr, "Inference in hybrid networks:
//! theoretical limits and practical algorithms", UAI 2001): joint assignments of the discrete
//! variables are enumerated in decreasing prior probability, each one makes the continuous
//! part a single Gaussian that is conditioned on the continuous evidence exactly, and the
//! posterior is the mixture over what has been enumerated. Exact inference pays for every
//! discrete hypothesis at once; when a few likely hypotheses explain the evidence (single
//! faults, rare manoeuvres), a short enumeration is already close.
//!
//! The k-best assignments come from Nilsson's (1998) partitioning scheme in Lawler and
//! Murty's form: the best assignment of a subspace is found by max-product, and once taken,
//! the rest of the subspace is split into disjoint subspaces (the first `j` branching
//! variables fixed to its values and the next one barred from its value), each with its own
//! best assignment in a priority queue. Nilsson reuses one calibrated max-junction tree for the
//! subspaces' maxima; here each is a max-product elimination of the (small) discrete part,
//! which costs more per hypothesis but is the same enumeration.
//!
//! The bound: with `R` the prior mass (given the discrete evidence) not yet enumerated and
//! `L` an upper bound on the density of the continuous evidence under any hypothesis (the
//! product over observed variables of their largest conditional density, `1 / sqrt(2 pi v)`
//! for the smallest variance `v` in their tables), the posterior mass outside the enumerated
//! set is at most `R L / (sum_i P_i L_i + R L)`, so the discrete posterior over the enumerated
//! set is within twice that in L1 of the exact one.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

use crate::pgm::infer::elimination::{Explanation, max_product_or_none};
use crate::pgm::infer::junction_tree::JunctionTree;
use crate::pgm::infer::strong_junction_tree::resolve;
use crate::pgm::model::clg::{ClgNet, chain_joint};
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::factor::Factor;
use crate::pgm::model::factor::row_of;
use crate::runtime::{Result, invalid};

/// One enumerated joint assignment of the discrete variables and its Gaussian.
#[derive(Clone, Debug, PartialEq)]
pub struct Hypothesis {
    /// A state per discrete variable.
    pub states: Vec<usize>,
    /// `ln P(states)` times the soft evidence, normalised by the discrete evidence: the prior
    /// of the hypothesis given the discrete evidence.
    pub log_prior: f64,
    /// `ln p(continuous evidence | states)`.
    pub log_likelihood: f64,
    /// Posterior mean and variance of each continuous variable under this hypothesis (the
    /// value and 0 where observed).
    pub mean: Vec<f64>,
    pub variance: Vec<f64>,
}

/// When [`Enumerator::run`] stops: after this many hypotheses in all, after this many
/// seconds of this call, or once the enumerated prior mass reaches `mass`; whichever comes
/// first (and always when the space is exhausted).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stop {
    pub hypotheses: Option<usize>,
    pub seconds: Option<f64>,
    pub mass: Option<f64>,
}

/// The posterior over the hypotheses enumerated so far.
#[derive(Clone, Debug, PartialEq)]
pub struct Enumerated {
    pub hypotheses: usize,
    /// `marginals[v][s]`: the discrete posterior over the enumerated set.
    pub marginals: Vec<Vec<f64>>,
    /// Mixture mean and variance of each continuous variable over the enumerated set.
    pub mean: Vec<f64>,
    pub variance: Vec<f64>,
    /// `ln` of the enumerated part of `P(evidence)`: a lower bound on the exact value.
    pub log_prob_evidence_lower: f64,
    /// Prior mass (given the discrete evidence) not yet enumerated.
    pub remaining_prior: f64,
    /// Upper bound on the posterior mass outside the enumerated set (see the module docs);
    /// `None` when an observed continuous variable can be deterministic, whose density has no
    /// finite bound.
    pub posterior_bound: Option<f64>,
    /// Every assignment of nonzero prior has been enumerated: the posterior is exact.
    pub exhausted: bool,
}

/// The continuous variables' Gaussian under one hypothesis, given the continuous evidence:
/// mean, covariance (row-major; the rows and columns of observed variables are 0) and the
/// evidence's log-density.
pub(crate) struct Conditioned {
    pub mean: Vec<f64>,
    pub cov: Vec<f64>,
    pub log_likelihood: f64,
}

/// A subspace of assignments and its best member.
struct Subspace {
    best: Explanation,
    /// Branching variables `0..fixed.len()` are fixed to these states...
    fixed: Vec<usize>,
    /// ...and branching variable `fixed.len()` may not take these.
    barred: Vec<usize>,
}

impl PartialEq for Subspace {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Subspace {}
impl PartialOrd for Subspace {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Subspace {
    fn cmp(&self, other: &Self) -> Ordering {
        // Larger probability first; among ties the lexicographically smaller assignment, so
        // the order is deterministic.
        self.best.log_prob.total_cmp(&other.best.log_prob).then_with(|| other.best.states.cmp(&self.best.states))
    }
}

/// The anytime enumeration of one evidence case; see the module docs.
pub struct Enumerator {
    net: ClgNet,
    cards: Vec<usize>,
    /// The discrete CPTs with the evidence's indicator and likelihood factors.
    factors: Vec<Factor>,
    hard: Vec<(usize, usize)>,
    /// The discrete variables the enumeration branches on (those without hard evidence).
    branch: Vec<usize>,
    observed: Vec<Option<f64>>,
    /// Continuous variables in topological order.
    order: Vec<usize>,
    /// `ln P(discrete evidence)` (with the soft evidence).
    log_evidence: f64,
    /// `ln` of the bound on the continuous evidence's density; `None` when unbounded.
    log_density_bound: Option<f64>,
    queue: BinaryHeap<Subspace>,
    found: Vec<Hypothesis>,
    /// `sum exp(log_prior)` over `found`.
    prior_mass: f64,
}

impl Enumerator {
    /// Prepares the enumeration of `net` given `evidence`. Errors as
    /// [`crate::pgm::ClgJunctionTree::infer`] does on bad evidence, and when the discrete evidence
    /// is impossible.
    pub fn new(net: &ClgNet, evidence: &ClgEvidence) -> Result<Enumerator> {
        net.validate()?;
        let resolved = resolve(net, evidence)?;
        let cards = net.discrete.cardinalities();
        let hard: Vec<(usize, usize)> =
            resolved.hard.iter().enumerate().filter_map(|(v, s)| s.map(|s| (v, s))).collect();
        // Without discrete variables there is one hypothesis, the empty assignment, of prior 1.
        let log_evidence = if cards.is_empty() {
            0.0
        } else {
            JunctionTree::from_factors(cards.clone(), &resolved.factors)?.calibrate_states(&[])?.log_prob_evidence
        };
        let branch = (0..cards.len()).filter(|&v| resolved.hard[v].is_none()).collect();
        let mut log_density_bound = Some(0.0);
        for (_, node) in net.continuous.iter().enumerate().filter(|(x, _)| resolved.observed[*x].is_some()) {
            let least = node.table.iter().map(|g| g.variance).fold(f64::INFINITY, f64::min);
            log_density_bound =
                log_density_bound.filter(|_| least > 0.0).map(|b| b - 0.5 * (2.0 * std::f64::consts::PI * least).ln());
        }
        let mut e = Enumerator {
            order: net.continuous_topological_order()?,
            net: net.clone(),
            cards,
            factors: resolved.factors,
            hard,
            branch,
            observed: resolved.observed,
            log_evidence,
            log_density_bound,
            queue: BinaryHeap::new(),
            found: Vec::new(),
            prior_mass: 0.0,
        };
        if let Some(best) = e.best_of(&[], &[])? {
            e.queue.push(Subspace { best, fixed: Vec::new(), barred: Vec::new() });
        }
        Ok(e)
    }

    /// The best assignment with branching variables `0..fixed.len()` fixed and the next one
    /// barred from `barred`; `None` when that subspace has prior 0.
    fn best_of(&self, fixed: &[usize], barred: &[usize]) -> Result<Option<Explanation>> {
        let mut evidence = self.hard.clone();
        evidence.extend(self.branch.iter().zip(fixed).map(|(&v, &s)| (v, s)));
        let mut factors = self.factors.clone();
        if !barred.is_empty() {
            let v = self.branch[fixed.len()];
            let logs = (0..self.cards[v]).map(|s| if barred.contains(&s) { f64::NEG_INFINITY } else { 0.0 }).collect();
            factors.push(Factor::new(vec![v], vec![self.cards[v]], logs)?);
        }
        max_product_or_none(&self.cards, &factors, &evidence)
    }

    /// Enumerates the next most probable hypothesis; `None` once every assignment of nonzero
    /// prior has been.
    pub fn next_hypothesis(&mut self) -> Result<Option<&Hypothesis>> {
        let Some(Subspace { best, fixed, barred }) = self.queue.pop() else { return Ok(None) };
        // The rest of this subspace, split: branching variable `j` barred from the best's state
        // with the ones before it fixed to the best's states.
        for j in fixed.len()..self.branch.len() {
            let prefix: Vec<usize> = self.branch[..j].iter().map(|&v| best.states[v]).collect();
            let mut bar = if j == fixed.len() { barred.clone() } else { Vec::new() };
            bar.push(best.states[self.branch[j]]);
            if let Some(b) = self.best_of(&prefix, &bar)? {
                self.queue.push(Subspace { best: b, fixed: prefix, barred: bar });
            }
        }
        let hypothesis = self.gaussian(best.states, best.log_prob - self.log_evidence)?;
        self.prior_mass += hypothesis.log_prior.exp();
        self.found.push(hypothesis);
        Ok(self.found.last())
    }

    /// Enumerates until `stop`; returns how many hypotheses this call added.
    pub fn run(&mut self, stop: Stop) -> Result<usize> {
        let start = Instant::now();
        let mut added = 0;
        loop {
            let done = stop.hypotheses.is_some_and(|k| self.found.len() >= k)
                || stop.seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s)
                || stop.mass.is_some_and(|m| self.prior_mass >= m);
            if done || self.next_hypothesis()?.is_none() {
                return Ok(added);
            }
            added += 1;
        }
    }

    /// The hypotheses so far, most probable a priori first.
    pub fn hypotheses(&self) -> &[Hypothesis] {
        &self.found
    }

    /// The hypothesis `states` (a state per discrete variable) solved directly, whether or not
    /// it has been enumerated: its prior given the discrete evidence and its Gaussian. Errors
    /// on a wrong number of states or a state out of range.
    pub fn solve(&self, states: &[usize]) -> Result<Hypothesis> {
        if states.len() != self.cards.len() || states.iter().zip(&self.cards).any(|(&s, &k)| s >= k) {
            return Err(invalid(format!("hypothesis {states:?}: not a state per variable of {:?}", self.cards)));
        }
        let log_joint: f64 = self
            .factors
            .iter()
            .map(|f| {
                let at = f.vars().iter().zip(f.cards()).fold(0, |i, (&v, &k)| i * k + states[v]);
                f.log_values()[at]
            })
            .sum();
        self.gaussian(states.to_vec(), log_joint - self.log_evidence)
    }

    /// The Gaussian of the continuous variables under `states`, conditioned on the continuous
    /// evidence, as a [`Hypothesis`].
    fn gaussian(&self, states: Vec<usize>, log_prior: f64) -> Result<Hypothesis> {
        let c = self.conditioned(&states)?;
        let nc = c.mean.len();
        let variance = (0..nc).map(|x| c.cov[x * nc + x]).collect();
        Ok(Hypothesis { states, log_prior, log_likelihood: c.log_likelihood, mean: c.mean, variance })
    }

    /// The joint Gaussian of the continuous variables under `states` (built in topological
    /// order), conditioned on the continuous evidence, with the evidence's log-density. Errors
    /// when the evidence's covariance is singular (an observed variable that is a deterministic
    /// function of other observed ones).
    pub(crate) fn conditioned(&self, states: &[usize]) -> Result<Conditioned> {
        let (mu, cov) = self.prior_joint(states);
        condition(mu, cov, &self.observed)
    }

    /// The prior joint Gaussian of the continuous variables under `states`: mean and
    /// covariance (row-major), built in topological order from the linear regressions.
    pub(crate) fn prior_joint(&self, states: &[usize]) -> (Vec<f64>, Vec<f64>) {
        let links = self.order.iter().map(|&x| {
            let node = &self.net.continuous[x];
            let g = &node.table[row_of(&node.discrete_parents, &self.cards, states)];
            (x, g.intercept, node.continuous_parents.iter().copied().zip(g.coefficients.iter().copied()), g.variance)
        });
        chain_joint(self.net.continuous.len(), links)
    }

    /// The observed value of each continuous variable, `None` when hidden.
    pub(crate) fn observed(&self) -> &[Option<f64>] {
        &self.observed
    }

    /// `ln P(discrete evidence)`, with the soft evidence.
    pub(crate) fn log_discrete_evidence(&self) -> f64 {
        self.log_evidence
    }

    /// The posterior over the hypotheses enumerated so far. Errors before the first one.
    pub fn posterior(&self) -> Result<Enumerated> {
        if self.found.is_empty() {
            return Err(invalid("enumeration: no hypothesis has been enumerated yet"));
        }
        // The densities relative to the largest first: beside a log density of -5e15 (evidence
        // 1e6 standard deviations out) a log prior would be rounded away.
        let top_likelihood = self.found.iter().map(|h| h.log_likelihood).fold(f64::NEG_INFINITY, f64::max);
        let logs: Vec<f64> = self.found.iter().map(|h| h.log_prior + (h.log_likelihood - top_likelihood)).collect();
        let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if top_likelihood == f64::NEG_INFINITY || top == f64::NEG_INFINITY {
            return Err(invalid("enumeration: every enumerated hypothesis gives the evidence density 0"));
        }
        let weights: Vec<f64> = logs.iter().map(|l| (l - top).exp()).collect();
        let total: f64 = weights.iter().sum();
        let mut marginals: Vec<Vec<f64>> = self.cards.iter().map(|&k| vec![0.0; k]).collect();
        let nc = self.net.continuous.len();
        let (mut mean, mut second) = (vec![0.0; nc], vec![0.0; nc]);
        for (h, w) in self.found.iter().zip(&weights) {
            let w = w / total;
            for (v, &s) in h.states.iter().enumerate() {
                marginals[v][s] += w;
            }
            for x in 0..nc {
                mean[x] += w * h.mean[x];
                second[x] += w * (h.variance[x] + h.mean[x] * h.mean[x]);
            }
        }
        let variance = (0..nc).map(|x| (second[x] - mean[x] * mean[x]).max(0.0)).collect();
        let log_enumerated = top_likelihood + top + total.ln();
        let remaining_prior = (1.0 - self.prior_mass).max(0.0);
        let exhausted = self.queue.is_empty();
        let posterior_bound = if exhausted {
            Some(0.0)
        } else {
            self.log_density_bound.map(|lb| {
                // R L / (enumerated + R L), in logs so that tiny densities do not underflow.
                let outside = remaining_prior.ln() + lb;
                let inside = log_enumerated;
                1.0 / (1.0 + (inside - outside).exp())
            })
        };
        Ok(Enumerated {
            hypotheses: self.found.len(),
            marginals,
            mean,
            variance,
            log_prob_evidence_lower: self.log_evidence + log_enumerated,
            remaining_prior,
            posterior_bound,
            exhausted,
        })
    }
}

/// `N(mu, cov)` (row-major) conditioned on the `observed` values, with their log-density.
/// Errors when their covariance is singular.
pub(crate) fn condition(mu: Vec<f64>, cov: Vec<f64>, observed: &[Option<f64>]) -> Result<Conditioned> {
    let nc = mu.len();
    let seen: Vec<usize> = (0..nc).filter(|&x| observed[x].is_some()).collect();
    let hidden: Vec<usize> = (0..nc).filter(|&x| observed[x].is_none()).collect();
    let mut mean = mu.clone();
    let mut post = cov.clone();
    let mut log_likelihood = 0.0;
    if !seen.is_empty() {
        let k = seen.len();
        let see = Mat::<f64>::from_fn(k, k, |i, j| cov[seen[i] * nc + seen[j]]);
        let llt = see.llt(Side::Lower).map_err(|e| {
            invalid(format!(
                "enumeration: the covariance of the continuous evidence is singular under a hypothesis ({e:?})"
            ))
        })?;
        let resid = Mat::<f64>::from_fn(k, 1, |i, _| observed[seen[i]].unwrap_or(0.0) - mu[seen[i]]);
        let solved = llt.solve(&resid);
        let l = llt.L();
        let log_det: f64 = (0..k).map(|i| 2.0 * l[(i, i)].ln()).sum();
        let quad: f64 = (0..k).map(|i| resid[(i, 0)] * solved[(i, 0)]).sum();
        log_likelihood = -0.5 * (quad + log_det + k as f64 * (2.0 * std::f64::consts::PI).ln());
        let cross = Mat::<f64>::from_fn(k, hidden.len(), |i, j| cov[seen[i] * nc + hidden[j]]);
        let gain = llt.solve(&cross);
        for (j, &h) in hidden.iter().enumerate() {
            mean[h] += (0..k).map(|i| gain[(i, j)] * resid[(i, 0)]).sum::<f64>();
            for (jj, &hh) in hidden.iter().enumerate() {
                post[h * nc + hh] -= (0..k).map(|i| gain[(i, j)] * cross[(i, jj)]).sum::<f64>();
            }
            post[h * nc + h] = post[h * nc + h].max(0.0);
        }
        for &s in &seen {
            mean[s] = observed[s].unwrap_or(mean[s]);
            for x in 0..nc {
                post[s * nc + x] = 0.0;
                post[x * nc + s] = 0.0;
            }
        }
    }
    Ok(Conditioned { mean, cov: post, log_likelihood })
}
