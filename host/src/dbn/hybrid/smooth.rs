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
//!
//! The window's bookkeeping ([`Window`], [`step_all`]) is written once over any [`Mixture`]:
//! the unfactored mixture here and the factored filter's mixture per subsystem
//! ([`super::factored`]), on the host one filter at a time or for many filters in lockstep,
//! each round of every window's runs one Kalman batch.

use std::borrow::Cow;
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
    window: Window<Vec<Hypothesis>>,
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
            window: Window::new(lag, Vec::new()),
            systems: None,
        })
    }

    /// Expands each hypothesis into at most `m` successors ([`Expansion`]); errors on 0.
    pub fn with_successors(mut self, m: usize) -> Result<Self> {
        self.how = self.how.with_successors(m)?;
        Ok(self)
    }

    fn windowed(&mut self) -> Windowed<'_, Vec<Hypothesis>> {
        Windowed {
            cx: &(),
            window: &mut self.window,
            systems: &mut self.systems,
            how: self.how,
            reduction: self.reduction,
        }
    }
}

/// Ranks each of `expanded` (whose `root`s are their own positions) by the total weight its
/// descendants in `ahead` reach: its weight given the later evidence.
fn rank_by_descendants(expanded: &mut [Hypothesis], ahead: &[Hypothesis]) {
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

/// The hypotheses a step expands and, for each, the hypotheses of the belief it combines.
pub(super) type Joint<'a> = (Cow<'a, [Hypothesis]>, Vec<Vec<usize>>);

/// A belief that a window of evidence carries: the unfactored filter's mixture, or the
/// factored filter's mixture per subsystem ([`super::factored`]). `Context` is what its steps
/// need besides the hypotheses (the factored filter's subsystems).
pub(super) trait Mixture: Clone {
    type Context;
    /// The hypotheses a step after `steps` slices expands, and for each the positions of the
    /// hypotheses of this belief it combines (none for an unfactored mixture).
    fn joint(&self, cx: &Self::Context, steps: usize) -> Result<Joint<'_>>;
    /// The belief that `next`, the successors of [`Mixture::joint`]'s hypotheses, make.
    fn project(&self, cx: &Self::Context, next: Vec<Hypothesis>, picks: &[Vec<usize>]) -> Self;
    /// Pruned to as many hypotheses as `like` holds (per mixture).
    fn prune_like(&mut self, like: &Self);
    fn reduce(&mut self, reduction: Reduction, nc: usize);
    /// Each hypothesis' `root` set to its own position, so that its descendants name it.
    fn number(&mut self);
    /// Each hypothesis (numbered) ranked by the total weight its descendants in `ahead` reach.
    fn rank(&mut self, ahead: &Self);
}

impl Mixture for Vec<Hypothesis> {
    type Context = ();

    fn joint(&self, _: &(), _: usize) -> Result<Joint<'_>> {
        Ok((Cow::Borrowed(self), Vec::new()))
    }

    fn project(&self, _: &(), next: Vec<Hypothesis>, _: &[Vec<usize>]) -> Self {
        next
    }

    fn prune_like(&mut self, like: &Self) {
        prune(self, like.len());
    }

    fn reduce(&mut self, reduction: Reduction, nc: usize) {
        reduce(self, reduction, nc);
    }

    fn number(&mut self) {
        self.iter_mut().enumerate().for_each(|(i, h)| h.root = i);
    }

    fn rank(&mut self, ahead: &Self) {
        rank_by_descendants(self, ahead);
    }
}

/// A belief whose reductions wait for a window of later evidence: the reduced belief at the
/// last step whose reductions are decided, the evidence after it, and the belief now (that
/// belief carried through the window).
#[derive(Clone, Debug)]
pub(super) struct Window<B> {
    lag: usize,
    committed: B,
    committed_steps: usize,
    committed_log_likelihood: f64,
    /// The evidence of the steps after the committed one, oldest first (at most `lag`).
    slices: VecDeque<HybridSlice>,
    pub current: B,
    pub log_likelihood: f64,
}

impl<B: Clone> Window<B> {
    /// An empty window of `lag` slices before any evidence, `empty` the belief then.
    pub fn new(lag: usize, empty: B) -> Window<B> {
        Window {
            lag,
            committed: empty.clone(),
            committed_steps: 0,
            committed_log_likelihood: 0.0,
            slices: VecDeque::with_capacity(lag + 1),
            current: empty,
            log_likelihood: 0.0,
        }
    }

    pub fn lag(&self) -> usize {
        self.lag
    }
}

/// One filter's share of a lockstep step ([`step_all`]).
pub(super) struct Windowed<'a, B: Mixture> {
    pub cx: &'a B::Context,
    pub window: &'a mut Window<B>,
    pub systems: &'a mut Option<Systems>,
    pub how: Expansion,
    pub reduction: Reduction,
}

/// What a batched run does to each step's belief.
#[derive(Clone, Copy)]
enum After<'a, B> {
    Keep,
    PruneLike(&'a B),
    Reduce(Reduction),
}

/// One filter's belief carried through `slices` in a batch ([`run_all`]), from `steps` slices
/// on, with the log-likelihood increments added to `total`.
struct Run<'a, B: Mixture> {
    cx: &'a B::Context,
    systems: &'a mut Option<Systems>,
    belief: B,
    steps: usize,
    slices: Vec<&'a HybridSlice>,
    how: Expansion,
    after: After<'a, B>,
    total: f64,
}

/// Expands every request of a round: on the host in f64 ([`on_host`]), or as one Kalman batch
/// ([`expand_all`]).
pub(super) type Expander<'e> = dyn FnMut(Vec<Expand<'_>>) -> Positioned<Vec<(Vec<Hypothesis>, f64)>> + 'e;

/// Every request expanded on the host in f64, one at a time: a filter's own step.
pub(super) fn on_host(net: &HybridDbn, requests: Vec<Expand<'_>>) -> Positioned<Vec<(Vec<Hypothesis>, f64)>> {
    let each = requests.iter().enumerate();
    each.map(|(k, r)| expand(net, r.previous, r.slice, r.evidence, r.how).map_err(|e| (k, e))).collect()
}

/// A live run's fields for one round, borrowed apart: its systems (lent to the batch) and
/// its belief (read).
struct Member<'r, B: Mixture> {
    systems: &'r mut Option<Systems>,
    belief: &'r B,
    cx: &'r B::Context,
    slice: usize,
    evidence: &'r HybridSlice,
    how: Expansion,
}

/// Every run carried through its slices in lockstep, each round's expansions of every run
/// made by `expander`. An error comes with the position of the run.
fn run_all<B: Mixture>(net: &HybridDbn, expander: &mut Expander<'_>, runs: &mut [Run<'_, B>]) -> Positioned<()> {
    let nc = net.continuous.len();
    let rounds = runs.iter().map(|r| r.slices.len()).max().unwrap_or(0);
    for i in 0..rounds {
        let live: Vec<usize> = (0..runs.len()).filter(|&k| i < runs[k].slices.len()).collect();
        let mut members: Vec<Member<'_, B>> = runs
            .iter_mut()
            .filter(|r| i < r.slices.len())
            .map(|r| Member {
                systems: &mut *r.systems,
                belief: &r.belief,
                cx: r.cx,
                slice: r.steps + i,
                evidence: r.slices[i],
                how: r.how,
            })
            .collect();
        let joints = members
            .iter()
            .zip(&live)
            .map(|(m, &k)| m.belief.joint(m.cx, m.slice).map_err(|e| (k, e)))
            .collect::<Positioned<Vec<_>>>()?;
        let requests = members
            .iter_mut()
            .zip(&joints)
            .map(|(m, (joint, _))| Expand {
                systems: m.systems,
                previous: joint,
                slice: m.slice,
                evidence: m.evidence,
                how: m.how,
            })
            .collect();
        let out = expander(requests).map_err(|(j, e)| (live[j], e))?;
        let next: Vec<(B, f64)> = members
            .iter()
            .zip(&joints)
            .zip(out)
            .map(|((m, (_, picks)), (successors, increment))| (m.belief.project(m.cx, successors, picks), increment))
            .collect();
        drop(joints);
        for (&k, (mut belief, increment)) in live.iter().zip(next) {
            let r = &mut runs[k];
            match r.after {
                After::Keep => {}
                After::PruneLike(like) => belief.prune_like(like),
                After::Reduce(reduction) => belief.reduce(reduction, nc),
            }
            r.belief = belief;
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
    let mut windows: Vec<Windowed<'_, _>> = filters.iter_mut().map(|f| f.windowed()).collect();
    step_all(net, &mut windows, evidence, &mut |requests| {
        expand_all(engine, net, "the smoothed filter's Kalman batch", requests)
    })
}

/// [`step_batch`] with each round's expansions made by `expander`, for any [`Mixture`]: the
/// one step of the host filters (in f64, [`on_host`]) and of the batches. Each window's belief
/// now and log-likelihood move; returns the increments.
pub(super) fn step_all<B: Mixture>(
    net: &HybridDbn,
    filters: &mut [Windowed<'_, B>],
    evidence: &[&HybridSlice],
    expander: &mut Expander<'_>,
) -> Positioned<Vec<f64>> {
    assert_eq!(filters.len(), evidence.len(), "one slice per filter");
    for (k, (f, e)) in filters.iter_mut().zip(evidence).enumerate() {
        check_slice(net, e).map_err(|e| (k, e))?;
        f.window.slices.push_back((*e).clone());
    }
    // The oldest window step of every filter whose window is full: expanded, not yet reduced.
    let popped: Vec<Option<HybridSlice>> = filters
        .iter_mut()
        .map(|f| if f.window.slices.len() > f.window.lag { f.window.slices.pop_front() } else { None })
        .collect();
    let committing: Vec<usize> = (0..filters.len()).filter(|&k| popped[k].is_some()).collect();
    let mut expanded: Vec<(B, f64)> = {
        let mut runs: Vec<Run<'_, B>> = filters
            .iter_mut()
            .zip(&popped)
            .filter_map(|(f, p)| {
                let e = p.as_ref()?;
                Some(Run {
                    cx: f.cx,
                    systems: &mut *f.systems,
                    belief: f.window.committed.clone(),
                    steps: f.window.committed_steps,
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
    let rest = committing.iter().map(|&k| !filters[k].window.slices.is_empty());
    for ((e, _), more) in expanded.iter_mut().zip(rest) {
        if more {
            e.number();
        }
    }
    let ahead: Vec<B> = {
        let mut runs: Vec<Run<'_, B>> = filters
            .iter_mut()
            .zip(&popped)
            .filter(|(_, p)| p.is_some())
            .zip(&expanded)
            .map(|((f, _), (e, _))| Run {
                cx: f.cx,
                systems: &mut *f.systems,
                belief: e.clone(),
                steps: f.window.committed_steps + 1,
                slices: f.window.slices.iter().collect(),
                how: f.how,
                after: After::PruneLike(e),
                total: 0.0,
            })
            .collect();
        run_all(net, expander, &mut runs).map_err(|(j, e)| (committing[j], e))?;
        runs.into_iter().map(|r| r.belief).collect()
    };
    let nc = net.continuous.len();
    for ((&k, (mut e, log_total)), later) in committing.iter().zip(expanded).zip(ahead) {
        let f = &mut filters[k];
        if !f.window.slices.is_empty() {
            e.rank(&later);
        }
        e.reduce(f.reduction, nc);
        let w = &mut *f.window;
        w.committed = e;
        w.committed_steps += 1;
        w.committed_log_likelihood += log_total;
    }
    // Every filter's belief now: the committed belief replayed through its window.
    let mut runs: Vec<Run<'_, B>> = filters
        .iter_mut()
        .map(|f| Run {
            cx: f.cx,
            systems: &mut *f.systems,
            belief: f.window.committed.clone(),
            steps: f.window.committed_steps,
            slices: f.window.slices.iter().collect(),
            how: f.how,
            after: After::Reduce(f.reduction),
            total: f.window.committed_log_likelihood,
        })
        .collect();
    run_all(net, expander, &mut runs)?;
    let done: Vec<(B, f64)> = runs.into_iter().map(|r| (r.belief, r.total)).collect();
    Ok(filters
        .iter_mut()
        .zip(done)
        .map(|(f, (belief, log_likelihood))| {
            let w = &mut *f.window;
            let increment = log_likelihood - w.log_likelihood;
            w.current = belief;
            w.log_likelihood = log_likelihood;
            increment
        })
        .collect())
}

impl HybridTracker for SmoothedFilter<'_> {
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        let net = self.net;
        let mut host = |requests: Vec<Expand<'_>>| on_host(net, requests);
        step_all(net, &mut [self.windowed()], &[evidence], &mut host).map(|logs| logs[0]).map_err(|(_, e)| e)
    }

    fn hypotheses(&self) -> usize {
        self.window.current.len()
    }

    mixture_answers!(window.current);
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
