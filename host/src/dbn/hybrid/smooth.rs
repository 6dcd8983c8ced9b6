//! The bounded hybrid filter with its reductions decided by smoothed weights (Lerner, Parr,
//! Koller and Biswas, AAAI 2000: "smoothing of hypothesis weights"): a fault whose signature
//! shows `d` steps after its onset is, at its onset, a light hypothesis that greedy pruning
//! drops before the evidence for it arrives. Here the reduction of step `t - L` waits until
//! step `t` and ranks the hypotheses by their weight given the evidence up to `t`, found by a
//! backward pass over the lag window on the weights only: each hypothesis' weight times the
//! likelihood of the window's evidence under the descendants it keeps in a forward run over the
//! window (bounded to as many hypotheses as were expanded). The Gaussians are not smoothed,
//! and the kept hypotheses keep their filtered weights: what the later evidence changes is
//! which ones are kept or merged, not the filtered belief they give.
//!
//! A step costs the window's forward run twice (once from the expanded set to rank it, once
//! from the committed set to give the belief now), `L` times a plain bounded step.

use std::collections::VecDeque;

use super::HybridTracker;
use super::hypothesis::{Expansion, Hypothesis, Reduction, check_slice, expand, prune, reduce};
use super::kalman_batch::{Expand, Positioned, expand_all};
use super::model::{HybridDbn, HybridSlice};
use super::systems::Systems;
use crate::runtime::{BelError, Engine, Result};

pub struct SmoothedFilter<'n> {
    net: &'n HybridDbn,
    reduction: Reduction,
    how: Expansion,
    lag: usize,
    /// The reduced belief at the last step whose reduction is decided.
    committed: Vec<Hypothesis>,
    committed_steps: usize,
    committed_log_likelihood: f64,
    /// The evidence of the steps after the committed one, oldest first (at most `lag`).
    window: VecDeque<HybridSlice>,
    /// The belief now: the committed set carried through the window.
    current: Vec<Hypothesis>,
    log_likelihood: f64,
    /// The linear-Gaussian systems this filter's batches have met ([`step_batch`]).
    systems: Option<Systems>,
}

impl<'n> SmoothedFilter<'n> {
    /// A filter bounded by `reduction` (prune or collapse) whose reductions see `lag` steps of
    /// later evidence; a lag of 0 is the plain bounded filter.
    pub fn new(net: &'n HybridDbn, reduction: Reduction, lag: usize) -> Result<SmoothedFilter<'n>> {
        net.validate()?;
        reduction.check_bounded("weight smoothing")?;
        Ok(SmoothedFilter {
            net,
            reduction,
            how: Expansion::default(),
            lag,
            committed: Vec::new(),
            committed_steps: 0,
            committed_log_likelihood: 0.0,
            window: VecDeque::with_capacity(lag + 1),
            current: Vec::new(),
            log_likelihood: 0.0,
            systems: None,
        })
    }

    /// Expands each hypothesis into at most `m` successors ([`Expansion`]); errors on 0.
    pub fn with_successors(mut self, m: usize) -> Result<Self> {
        self.how = self.how.with_successors(m)?;
        Ok(self)
    }
}

/// Ranks each of `expanded` (whose `root`s are their own positions) by the total weight its
/// descendants in `ahead` reach: its weight given the later evidence. The factored filter
/// ranks each subsystem's hypotheses so too.
pub(super) fn rank_by_descendants(expanded: &mut [Hypothesis], ahead: &[Hypothesis]) {
    let mut smoothed = vec![f64::NEG_INFINITY; expanded.len()];
    for h in ahead {
        let s = &mut smoothed[h.root];
        let (hi, lo) = (s.max(h.log_weight), s.min(h.log_weight));
        *s = if lo == f64::NEG_INFINITY { hi } else { hi + (lo - hi).exp().ln_1p() };
    }
    for (h, s) in expanded.iter_mut().zip(smoothed) {
        h.rank = s;
    }
}

/// What a batched run does to each expansion.
#[derive(Clone, Copy)]
enum After {
    Keep,
    Prune(usize),
    Reduce(Reduction),
}

/// One filter's belief carried through `slices` in a batch ([`run_all`]), from `steps` slices
/// on, with the log-likelihood increments added to `total`.
struct Run<'a> {
    systems: &'a mut Option<Systems>,
    belief: Vec<Hypothesis>,
    steps: usize,
    slices: Vec<&'a HybridSlice>,
    how: Expansion,
    after: After,
    total: f64,
}

/// Expands every request of a round: on the host in f64, or as one Kalman batch
/// ([`expand_all`]).
type Expander<'e> = dyn FnMut(Vec<Expand<'_>>) -> Positioned<Vec<(Vec<Hypothesis>, f64)>> + 'e;

/// Every run carried through its slices in lockstep, each round's expansions of every run
/// made by `expander`. An error comes with the position of the run.
fn run_all(net: &HybridDbn, expander: &mut Expander<'_>, runs: &mut [Run<'_>]) -> Positioned<()> {
    let nc = net.continuous.len();
    let rounds = runs.iter().map(|r| r.slices.len()).max().unwrap_or(0);
    for i in 0..rounds {
        let live: Vec<usize> = (0..runs.len()).filter(|&k| i < runs[k].slices.len()).collect();
        let requests = runs
            .iter_mut()
            .filter(|r| i < r.slices.len())
            .map(|r| Expand {
                systems: &mut *r.systems,
                previous: &r.belief,
                slice: r.steps + i,
                evidence: r.slices[i],
                how: r.how,
            })
            .collect();
        let out = expander(requests).map_err(|(j, e)| (live[j], e))?;
        for (&k, (mut next, increment)) in live.iter().zip(out) {
            let r = &mut runs[k];
            match r.after {
                After::Keep => {}
                After::Prune(n) => prune(&mut next, n),
                After::Reduce(reduction) => reduce(&mut next, reduction, nc),
            }
            r.belief = next;
            r.total += increment;
        }
    }
    Ok(())
}

/// Advances every filter by one slice, `evidence[i]` for `filters[i]` (all of one linear
/// model), as [`HybridTracker::step`] does: the oldest window step's expansion, its look-ahead
/// over the window and the replay of the window, each a lockstep run over the filters whose
/// expansions of a round are one Kalman batch on `engine` (f32, the kernel on a GPU, its twin
/// on the CPU); the ranking and reductions stay on the host in f64. Returns each filter's
/// `ln P(slice | earlier evidence)`; an error comes with the position of the filter whose input
/// caused it (0 for the engine's own). Errors on a model without a fixed linear system.
pub fn step_batch(
    engine: &Engine,
    filters: &mut [&mut SmoothedFilter<'_>],
    evidence: &[&HybridSlice],
) -> std::result::Result<Vec<f64>, (usize, BelError)> {
    let Some(net) = filters.first().map(|f| f.net) else { return Ok(Vec::new()) };
    step_all(filters, evidence, &mut |requests| expand_all(engine, net, "the smoothed filter's Kalman batch", requests))
}

/// [`step_batch`] with each round's expansions made by `expander`: the one step of the host
/// filter (in f64, [`HybridTracker::step`]) and of the batch.
fn step_all(
    filters: &mut [&mut SmoothedFilter<'_>],
    evidence: &[&HybridSlice],
    expander: &mut Expander<'_>,
) -> Positioned<Vec<f64>> {
    assert_eq!(filters.len(), evidence.len(), "one slice per filter");
    let Some(net) = filters.first().map(|f| f.net) else { return Ok(Vec::new()) };
    for (k, (f, e)) in filters.iter_mut().zip(evidence).enumerate() {
        check_slice(net, e).map_err(|e| (k, e))?;
        f.window.push_back((*e).clone());
    }
    // The oldest window step of every filter whose window is full: expanded, not yet reduced.
    let popped: Vec<Option<HybridSlice>> =
        filters.iter_mut().map(|f| if f.window.len() > f.lag { f.window.pop_front() } else { None }).collect();
    let committing: Vec<usize> = (0..filters.len()).filter(|&k| popped[k].is_some()).collect();
    let mut expanded: Vec<(Vec<Hypothesis>, f64)> = {
        let mut runs: Vec<Run> = filters
            .iter_mut()
            .zip(&popped)
            .filter_map(|(f, p)| {
                let e = p.as_ref()?;
                let belief = f.committed.clone();
                Some(Run {
                    systems: &mut f.systems,
                    belief,
                    steps: f.committed_steps,
                    slices: vec![e],
                    how: f.how,
                    after: After::Keep,
                    total: 0.0,
                })
            })
            .collect();
        run_all(net, expander, &mut runs).map_err(|(j, e)| (committing[j], e))?;
        runs.into_iter().map(|r| (r.belief, r.total)).collect()
    };
    // Their look-ahead over the rest of the window ranks them by their smoothed weights.
    let rest = filters.iter().zip(&popped).filter(|(_, p)| p.is_some()).map(|(f, _)| !f.window.is_empty());
    for ((e, _), more) in expanded.iter_mut().zip(rest) {
        if more {
            e.iter_mut().enumerate().for_each(|(i, h)| h.root = i);
        }
    }
    let ahead: Vec<Vec<Hypothesis>> = {
        let mut runs: Vec<Run> = filters
            .iter_mut()
            .zip(&popped)
            .filter(|(_, p)| p.is_some())
            .zip(&expanded)
            .map(|((f, _), (e, _))| {
                let SmoothedFilter { systems, window, committed_steps, how, .. } = &mut **f;
                Run {
                    systems,
                    belief: e.clone(),
                    steps: *committed_steps + 1,
                    slices: window.iter().collect(),
                    how: *how,
                    after: After::Prune(e.len()),
                    total: 0.0,
                }
            })
            .collect();
        run_all(net, expander, &mut runs).map_err(|(j, e)| (committing[j], e))?;
        runs.into_iter().map(|r| r.belief).collect()
    };
    let nc = net.continuous.len();
    for ((&k, (mut e, log_total)), later) in committing.iter().zip(expanded).zip(ahead) {
        let f = &mut *filters[k];
        if !f.window.is_empty() {
            rank_by_descendants(&mut e, &later);
        }
        reduce(&mut e, f.reduction, nc);
        f.committed = e;
        f.committed_steps += 1;
        f.committed_log_likelihood += log_total;
    }
    // Every filter's belief now: the committed belief replayed through its window.
    let mut runs: Vec<Run> = filters
        .iter_mut()
        .map(|f| {
            let SmoothedFilter {
                systems,
                window,
                committed,
                committed_steps,
                committed_log_likelihood,
                how,
                reduction,
                ..
            } = &mut **f;
            Run {
                systems,
                belief: committed.clone(),
                steps: *committed_steps,
                slices: window.iter().collect(),
                how: *how,
                after: After::Reduce(*reduction),
                total: *committed_log_likelihood,
            }
        })
        .collect();
    run_all(net, expander, &mut runs)?;
    let done: Vec<(Vec<Hypothesis>, f64)> = runs.into_iter().map(|r| (r.belief, r.total)).collect();
    Ok(filters
        .iter_mut()
        .zip(done)
        .map(|(f, (belief, log_likelihood))| {
            let increment = log_likelihood - f.log_likelihood;
            f.current = belief;
            f.log_likelihood = log_likelihood;
            increment
        })
        .collect())
}

/// The belief now of a filter whose reductions wait for a window of evidence: the committed
/// belief (after `steps` slices, with its log-likelihood) carried through every slice of the
/// window by `advance(belief, steps so far, slice)`, which returns the next belief and its
/// log-likelihood increment.
pub(super) fn replay<B: Clone>(
    (committed, log_likelihood, steps): (&B, f64, usize),
    window: &VecDeque<HybridSlice>,
    advance: impl Fn(&B, usize, &HybridSlice) -> Result<(B, f64)>,
) -> Result<(B, f64)> {
    let mut belief = committed.clone();
    let mut total = log_likelihood;
    for (i, slice) in window.iter().enumerate() {
        let (next, increment) = advance(&belief, steps + i, slice)?;
        belief = next;
        total += increment;
    }
    Ok((belief, total))
}

impl HybridTracker for SmoothedFilter<'_> {
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        let net = self.net;
        let mut on_host = |requests: Vec<Expand<'_>>| {
            let each = requests.iter().enumerate();
            each.map(|(k, r)| expand(net, r.previous, r.slice, r.evidence, r.how).map_err(|e| (k, e))).collect()
        };
        step_all(&mut [self], &[evidence], &mut on_host).map(|logs| logs[0]).map_err(|(_, e)| e)
    }

    fn hypotheses(&self) -> usize {
        self.current.len()
    }

    mixture_answers!(current);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::{delayed_fault, manoeuvring_target};
    use crate::dbn::hybrid::HistoryFilter;

    /// A lag of 0 is the plain bounded filter: the same belief to the bit (the log-likelihood
    /// increment is a difference of totals here, so to rounding).
    #[test]
    fn lag_zero_is_the_bounded_filter() {
        let net = manoeuvring_target();
        for reduction in [Reduction::Prune(3), Reduction::Collapse(4)] {
            let mut plain = HistoryFilter::with_reduction(&net, reduction).unwrap();
            let mut smoothed = SmoothedFilter::new(&net, reduction, 0).unwrap();
            for (_, x) in net.sample(3, 12).unwrap() {
                let slice = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(x[2])] };
                assert!((plain.step(&slice).unwrap() - smoothed.step(&slice).unwrap()).abs() < 1e-12);
                assert_eq!(plain.discrete_marginals(), smoothed.discrete_marginals());
                assert_eq!(plain.continuous_moments(), smoothed.continuous_moments());
            }
        }
        assert!(SmoothedFilter::new(&net, Reduction::Exact { cap: 10 }, 2).is_err());
        assert!(SmoothedFilter::new(&net, Reduction::Prune(0), 2).is_err());
    }

    /// The delayed-evidence case: a fault from step 6 whose signature reaches the sensor 3
    /// steps later. At the step the signature shows, greedy pruning to 2 hypotheses has dropped
    /// the onset it needs (P(fault) at most 0.1); smoothing the weights over a lag of 3 kept it
    /// (at least 0.9), as the exact filter says.
    #[test]
    fn weight_smoothing_keeps_a_fault_whose_signature_is_delayed() {
        let (delay, onset) = (3, 6);
        let net = delayed_fault(delay);
        let sensor = net.continuous_index("Sensor").unwrap();
        let nc = net.continuous.len();
        let signature = onset + delay;
        let slices: Vec<HybridSlice> = (0..=signature)
            .map(|t| {
                let mut continuous = vec![None; nc];
                continuous[sensor] = Some(if t >= signature { 1.0 } else { 0.0 });
                HybridSlice { discrete: vec![None], continuous }
            })
            .collect();
        let fault_at_end = |f: &mut dyn HybridTracker| {
            for s in &slices {
                f.step(s).unwrap();
            }
            f.discrete_marginals()[0][1]
        };
        let exact = fault_at_end(&mut HistoryFilter::new(&net, 1000).unwrap());
        let pruned = fault_at_end(&mut HistoryFilter::with_reduction(&net, Reduction::Prune(2)).unwrap());
        let smoothed_prune = fault_at_end(&mut SmoothedFilter::new(&net, Reduction::Prune(2), delay).unwrap());
        let smoothed_collapse = fault_at_end(&mut SmoothedFilter::new(&net, Reduction::Collapse(2), delay).unwrap());
        assert!(exact > 0.99, "exact {exact}");
        assert!(pruned <= 0.1, "pruning {pruned}");
        assert!(smoothed_prune >= 0.9 && smoothed_collapse >= 0.9, "{smoothed_prune} {smoothed_collapse}");
    }
}
