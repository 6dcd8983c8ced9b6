//! Exact filtering of a hybrid 2TBN by enumerating discrete histories: the belief state is a
//! set of hypotheses, each a distinct history of the slices' discrete assignments with its
//! weight and the joint Gaussian of the slice's continuous variables given that history and
//! the evidence so far. Histories ending in the same assignment are not merged (their
//! Gaussians differ), so the count multiplies by the number of discrete assignments a step
//! allows; with persistent faults that is polynomial in the steps, with free switching
//! exponential, and a cap turns the blow-up into an error. This is the reference the
//! approximate trackers are measured against, and it equals exact inference on the unrolled
//! CLG network ([`HybridDbn::unroll`]; tested to 1e-9).
//!
//! The same filter bounded to `K` hypotheses is the tracker of Lerner, Parr, Koller and Biswas
//! (AAAI 2000) in its two simplest reductions ([`Reduction`]): greedy pruning to the `K`
//! heaviest, and collapsing, which merges hypotheses of the same discrete assignment by moment
//! matching, cheapest first by Runnalls' (2007) bound on the KL divergence a merge adds, so the
//! slots freed keep hypotheses that are distinctly different. Collapsing with the number of
//! joint assignments as `K` is GPB2. Weight smoothing over a lag is [`super::smooth`].
//!
//! With a smoothing lag `L` ([`HistoryFilter::with_smoothing_lag`]) the filter also keeps, for
//! the last `L` steps, each hypothesis' assignment and the one it was expanded from, and
//! answers `P(discrete state at t - L | evidence up to t)` by summing each hypothesis' weight
//! back along its ancestry: exact fixed-lag smoothing of the discrete marginals for the exact
//! filter (tested against the unrolled network), and the smoothed marginals of what it kept for
//! a bounded one.

use super::HybridTracker;
use super::hypothesis::{Expansion, Hypothesis, Reduction, expand, reduce};
use super::kalman_batch::{Expand, expand_all};
use super::systems::Systems;
use std::collections::VecDeque;

use super::model::{HybridDbn, HybridSlice};
use crate::runtime::{BelError, Engine, Result, invalid};

pub struct HistoryFilter<'n> {
    net: &'n HybridDbn,
    reduction: Reduction,
    how: Expansion,
    hypotheses: Vec<Hypothesis>,
    log_likelihood: f64,
    steps: usize,
    /// The smoothing lag, and per step of the last `lag` (oldest first) each hypothesis'
    /// assignment and its parent's index in the step before.
    lag: usize,
    past: VecDeque<Vec<(Vec<usize>, usize)>>,
    /// The linear-Gaussian systems this filter's batches have met ([`step_batch`]), kept from
    /// step to step as the particle filter keeps its own.
    systems: Option<Systems>,
}

impl<'n> HistoryFilter<'n> {
    /// The exact filter, which errors once a step would hold more than `cap` histories.
    pub fn new(net: &'n HybridDbn, cap: usize) -> Result<HistoryFilter<'n>> {
        Self::with_reduction(net, Reduction::Exact { cap })
    }

    /// The filter bounded by `reduction`.
    pub fn with_reduction(net: &'n HybridDbn, reduction: Reduction) -> Result<HistoryFilter<'n>> {
        net.validate()?;
        reduction.check()?;
        let cap = match reduction {
            Reduction::Exact { cap } => Some(cap),
            _ => None,
        };
        let how = Expansion { cap, successors: None };
        Ok(HistoryFilter {
            net,
            reduction,
            how,
            hypotheses: Vec::new(),
            log_likelihood: 0.0,
            steps: 0,
            lag: 0,
            past: VecDeque::new(),
            systems: None,
        })
    }

    /// Keeps the ancestry of the last `lag` steps, for [`Self::smoothed_marginals`].
    pub fn with_smoothing_lag(mut self, lag: usize) -> Self {
        self.lag = lag;
        self
    }

    /// `P(discrete variable v = s at step t - L | evidence up to t)`, `[v][s]`, with `t` the
    /// last step and `L` the smoothing lag; `None` before step `L` (and without a lag, the
    /// filtered marginals).
    pub fn smoothed_marginals(&self) -> Option<Vec<Vec<f64>>> {
        if self.steps <= self.lag {
            return None;
        }
        let mut weight: Vec<f64> = self.hypotheses.iter().map(|h| h.log_weight.exp()).collect();
        let mut states: Vec<&[usize]> = self.hypotheses.iter().map(|h| h.states.as_slice()).collect();
        // `past` ends with the last step's entries; walk back `lag` parents.
        for back in (0..self.lag).rev() {
            let (newer, older) = (&self.past[back + 1], &self.past[back]);
            let mut up = vec![0.0; older.len()];
            for (w, (_, parent)) in weight.iter().zip(newer) {
                up[*parent] += w;
            }
            weight = up;
            states = older.iter().map(|(s, _)| s.as_slice()).collect();
        }
        let cards = self.net.discrete.cardinalities();
        let mut out: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
        for (w, st) in weight.iter().zip(states) {
            for (v, &x) in st.iter().enumerate() {
                out[v][x] += w;
            }
        }
        Some(out)
    }

    /// Expands each hypothesis into at most `m` successors, its most probable under the prior
    /// given its past ([`Expansion`]); errors on 0 and on the exact filter.
    pub fn with_successors(mut self, m: usize) -> Result<Self> {
        if matches!(self.reduction, Reduction::Exact { .. }) {
            return Err(invalid("the exact filter expands every successor"));
        }
        self.how = self.how.with_successors(m)?;
        Ok(self)
    }

    /// `ln P(evidence so far)`.
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }
}

impl HybridTracker for HistoryFilter<'_> {
    /// Errors on evidence of the wrong shape or out of range, on impossible evidence, on an
    /// observed continuous variable whose variance is 0 under a history, and past the cap.
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        self.number_roots();
        let (next, log_total) = expand(self.net, &self.hypotheses, self.steps, evidence, self.how)?;
        Ok(self.commit(next, log_total))
    }

    fn hypotheses(&self) -> usize {
        self.hypotheses.len()
    }

    mixture_answers!(hypotheses);
}

impl HistoryFilter<'_> {
    /// Each hypothesis' `root` its own position, so that its successors name it (the ancestry
    /// a smoothing lag reads).
    fn number_roots(&mut self) {
        for (i, h) in self.hypotheses.iter_mut().enumerate() {
            h.root = i;
        }
    }

    /// Reduces the expanded hypotheses `next` and makes them the belief state; returns
    /// `log_total`, the step's `ln P(slice | earlier evidence)`.
    fn commit(&mut self, mut next: Vec<Hypothesis>, log_total: f64) -> f64 {
        reduce(&mut next, self.reduction, self.net.continuous.len());
        if self.lag > 0 {
            self.past.push_back(next.iter().map(|h| (h.states.clone(), h.root)).collect());
            if self.past.len() > self.lag + 1 {
                self.past.pop_front();
            }
        }
        self.hypotheses = next;
        self.log_likelihood += log_total;
        self.steps += 1;
        log_total
    }
}

/// Advances every filter by one slice, `evidence[i]` for `filters[i]` (all of one linear
/// model), with the Kalman steps of every filter's successors as one batch on `engine`
/// ([`Engine::kalman_step`]: f32, the kernel on a GPU, its twin on the CPU), where
/// [`HybridTracker::step`] takes them one by one on the host in f64. Returns each filter's
/// `ln P(slice | earlier evidence)`; an error comes with the position of the filter whose input
/// caused it (0 for the engine's own). Softmax sensors tilt each successor on the host after
/// the batch. Errors on a model without a fixed linear system ([`Systems::of`]: nonlinear
/// terms).
pub fn step_batch(
    engine: &Engine,
    filters: &mut [&mut HistoryFilter<'_>],
    evidence: &[&HybridSlice],
) -> std::result::Result<Vec<f64>, (usize, BelError)> {
    assert_eq!(filters.len(), evidence.len(), "one slice per filter");
    let Some(net) = filters.first().map(|f| f.net) else { return Ok(Vec::new()) };
    let requests = filters
        .iter_mut()
        .zip(evidence)
        .map(|(f, e)| {
            f.number_roots();
            let HistoryFilter { hypotheses, systems, steps, how, .. } = &mut **f;
            Expand { systems, previous: hypotheses, slice: *steps, evidence: e, how: *how }
        })
        .collect();
    let expanded = expand_all(engine, net, "the hypotheses' Kalman batch", requests)?;
    let logs = filters.iter_mut().zip(expanded).map(|(f, (next, log_total))| f.commit(next, log_total)).collect();
    Ok(logs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;
    use crate::dbn::hybrid::{HybridSlice, HybridTracker};
    use crate::pgm::{ClgEvidence, ClgJunctionTree};

    /// The history filter after `steps` slices equals exact inference on the unrolled network.
    #[test]
    fn the_history_filter_equals_the_unrolled_network_s_exact_posterior() {
        let net = manoeuvring_target();
        let z = [0.2, 0.1, 0.9, 2.1, 3.6];
        let mut f = HistoryFilter::new(&net, 10_000).unwrap();
        for (t, &zt) in z.iter().enumerate() {
            let slice = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(zt)] };
            f.step(&slice).unwrap();
            let steps = t + 1;
            let clg = net.unroll(steps).unwrap();
            let evidence = ClgEvidence {
                continuous: (0..steps).map(|s| (format!("Measured_{s}"), z[s])).collect(),
                ..ClgEvidence::default()
            };
            let exact = ClgJunctionTree::build(&clg).unwrap().infer(&evidence).unwrap();
            let mode = clg.discrete_index(&format!("Mode_{t}")).unwrap();
            let got = f.discrete_marginals();
            for s in 0..3 {
                assert!(
                    (got[0][s] - exact.marginals[mode][s]).abs() < 1e-9,
                    "t {t}: {got:?} vs {:?}",
                    exact.marginals[mode]
                );
            }
            let (mean, var) = f.continuous_moments();
            for (c, name) in ["Velocity", "Position"].iter().enumerate() {
                let j = clg.continuous_index(&format!("{name}_{t}")).unwrap();
                assert!((mean[c] - exact.mean[j]).abs() < 1e-9, "t {t} {name}: {} vs {}", mean[c], exact.mean[j]);
                assert!((var[c] - exact.variance[j]).abs() < 1e-9, "t {t} {name}: {} vs {}", var[c], exact.variance[j]);
            }
            assert!((f.log_likelihood() - exact.log_prob_evidence).abs() < 1e-9);
            assert_eq!(f.hypotheses(), 3usize.pow(steps as u32));
        }
    }

    /// The same on seeded random hybrid 2TBNs (several discrete parents, current continuous
    /// parents, a sensor with a discrete bias), with some sensors and discrete states observed.
    #[test]
    fn the_history_filter_equals_the_unrolled_network_on_random_models() {
        for seed in 1..=6 {
            let net = crate::dbn::builders::random_hybrid(seed, 2, 3);
            net.validate().unwrap();
            let run = net.sample(seed, 4).unwrap();
            let mut f = HistoryFilter::new(&net, 100_000).unwrap();
            let mut evidence = ClgEvidence::default();
            for (t, (d, x)) in run.iter().enumerate() {
                let mut slice = HybridSlice { discrete: vec![None; 2], continuous: vec![None; 6] };
                for (c, &value) in x.iter().enumerate().skip(3) {
                    if (t + c) % 3 != 0 {
                        slice.continuous[c] = Some(value);
                        evidence.continuous.push((format!("{}_{t}", net.continuous[c].name), value));
                    }
                }
                if t == 2 {
                    slice.discrete[1] = Some(d[1]);
                    evidence.discrete.push((format!("D1_{t}"), net.discrete.variables[1].states[d[1]].clone()));
                }
                f.step(&slice).unwrap();
                let clg = net.unroll(t + 1).unwrap();
                let exact = ClgJunctionTree::build(&clg).unwrap().infer(&evidence).unwrap();
                let got = f.discrete_marginals();
                for (v, p) in got.iter().enumerate() {
                    let i = clg.discrete_index(&format!("D{v}_{t}")).unwrap();
                    for (a, b) in p.iter().zip(&exact.marginals[i]) {
                        assert!((a - b).abs() < 1e-9, "seed {seed} t {t} D{v}");
                    }
                }
                let (mean, var) = f.continuous_moments();
                for (c, var_c) in var.iter().enumerate() {
                    let j = clg.continuous_index(&format!("{}_{t}", net.continuous[c].name)).unwrap();
                    assert!((mean[c] - exact.mean[j]).abs() < 1e-9, "seed {seed} t {t} c {c}");
                    assert!((var_c - exact.variance[j]).abs() < 1e-9, "seed {seed} t {t} c {c}");
                }
                assert!((f.log_likelihood() - exact.log_prob_evidence).abs() < 1e-9, "seed {seed} t {t}");
            }
        }
    }

    /// Fixed-lag smoothing: with lag 2, the mode marginal of step t - 2 given the evidence up
    /// to t equals the unrolled network's `Mode_{t-2}` posterior; with lag 0 it is the filter's.
    #[test]
    fn fixed_lag_smoothing_equals_the_unrolled_network() {
        let net = manoeuvring_target();
        let z = [0.2, 0.1, 0.9, 2.1, 3.6, 5.0];
        let mut f = HistoryFilter::new(&net, 10_000).unwrap().with_smoothing_lag(2);
        let mut g = HistoryFilter::new(&net, 10_000).unwrap();
        for (t, &zt) in z.iter().enumerate() {
            let slice = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(zt)] };
            f.step(&slice).unwrap();
            g.step(&slice).unwrap();
            assert_eq!(g.smoothed_marginals().unwrap(), g.discrete_marginals());
            let Some(smoothed) = f.smoothed_marginals() else {
                assert!(t < 2);
                continue;
            };
            let clg = net.unroll(t + 1).unwrap();
            let evidence = ClgEvidence {
                continuous: (0..=t).map(|s| (format!("Measured_{s}"), z[s])).collect(),
                ..ClgEvidence::default()
            };
            let exact = ClgJunctionTree::build(&clg).unwrap().infer(&evidence).unwrap();
            let mode = clg.discrete_index(&format!("Mode_{}", t - 2)).unwrap();
            for (a, b) in smoothed[0].iter().zip(&exact.marginals[mode]) {
                assert!((a - b).abs() < 1e-9, "t {t}: {smoothed:?} vs {:?}", exact.marginals[mode]);
            }
        }
    }

    #[test]
    fn bad_slices_and_the_cap_are_errors() {
        let net = manoeuvring_target();
        // Three modes: 3, then 9 histories fit a cap of 9; the third step's 27 do not.
        let mut f = HistoryFilter::new(&net, 9).unwrap();
        assert!(f.step(&HybridSlice { discrete: vec![None], continuous: vec![None] }).is_err());
        assert!(f.step(&HybridSlice { discrete: vec![Some(3)], continuous: vec![None; 3] }).is_err());
        let slice = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(0.0)] };
        f.step(&slice).unwrap();
        f.step(&slice).unwrap();
        let err = f.step(&slice).unwrap_err().to_string();
        assert!(err.contains("discrete histories"), "{err}");
        // 8 discrete variables and 300 continuous ones: the second step's 256 x 256 successors
        // would hold 5.9e9 entries, refused before allocating.
        let wide = crate::dbn::builders::random_hybrid(2, 8, 150);
        let mut w = HistoryFilter::new(&wide, 1 << 30).unwrap();
        let none = HybridSlice { discrete: vec![None; 8], continuous: vec![None; 300] };
        w.step(&none).unwrap();
        let err = w.step(&none).unwrap_err().to_string();
        assert!(err.contains("Gaussians of a hybrid filter step's successors"), "{err}");
        // An observed mode leaves one history per step.
        let mut g = HistoryFilter::new(&net, 1).unwrap();
        for _ in 0..5 {
            g.step(&HybridSlice { discrete: vec![Some(1)], continuous: vec![None, None, Some(1.0)] }).unwrap();
        }
        assert_eq!(g.hypotheses(), 1);
        assert_eq!(g.discrete_marginals()[0], vec![0.0, 1.0, 0.0]);
    }

    /// A bound at least the number of histories changes nothing; collapsing to K and pruning
    /// to K both keep at most K and stay normalised.
    #[test]
    fn bounded_filters_equal_exact_when_the_bound_is_loose() {
        let net = manoeuvring_target();
        let z = [0.2, 0.1, 0.9, 2.1];
        let slice = |zt: f64| HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(zt)] };
        let mut exact = HistoryFilter::new(&net, 1000).unwrap();
        let mut loose = [
            HistoryFilter::with_reduction(&net, Reduction::Prune(81)).unwrap(),
            HistoryFilter::with_reduction(&net, Reduction::Collapse(81)).unwrap(),
        ];
        let mut tight = [
            HistoryFilter::with_reduction(&net, Reduction::Prune(3)).unwrap(),
            HistoryFilter::with_reduction(&net, Reduction::Collapse(3)).unwrap(),
        ];
        for &zt in &z {
            exact.step(&slice(zt)).unwrap();
            for f in loose.iter_mut().chain(tight.iter_mut()) {
                f.step(&slice(zt)).unwrap();
            }
            for f in &loose {
                assert_eq!(f.discrete_marginals(), exact.discrete_marginals());
                assert_eq!(f.continuous_moments(), exact.continuous_moments());
            }
            for f in &tight {
                assert!(f.hypotheses() <= 3);
                let total: f64 = f.discrete_marginals()[0].iter().sum();
                assert!((total - 1.0).abs() < 1e-12, "{total}");
            }
        }
    }

    /// On sampled runs of the manoeuvring target, collapsing to K keeps the mode marginals
    /// closer to exact than pruning to K (mean L1 over 20 runs of 8 steps at K = 3, measured
    /// when written: collapsing 0.010, pruning 0.24; pruning to 3 histories drops the modes it
    /// will need a few steps later).
    #[test]
    fn collapsing_beats_pruning_on_the_manoeuvring_target() {
        let net = manoeuvring_target();
        let k = 3;
        let (mut l1_prune, mut l1_collapse, mut n) = (0.0, 0.0, 0);
        for seed in 1..=20 {
            let run = net.sample(seed, 8).unwrap();
            let mut exact = HistoryFilter::new(&net, 10_000).unwrap();
            let mut prune = HistoryFilter::with_reduction(&net, Reduction::Prune(k)).unwrap();
            let mut collapse = HistoryFilter::with_reduction(&net, Reduction::Collapse(k)).unwrap();
            for (_, x) in &run {
                let slice = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(x[2])] };
                exact.step(&slice).unwrap();
                prune.step(&slice).unwrap();
                collapse.step(&slice).unwrap();
                let e = exact.discrete_marginals();
                let l1 = |f: &HistoryFilter| {
                    f.discrete_marginals()[0].iter().zip(&e[0]).map(|(a, b)| (a - b).abs()).sum::<f64>()
                };
                l1_prune += l1(&prune);
                l1_collapse += l1(&collapse);
                n += 1;
            }
        }
        let (p, c) = (l1_prune / n as f64, l1_collapse / n as f64);
        assert!(c < 0.05 && 5.0 * c < p, "mean L1: collapse {c}, prune {p}");
    }

    /// The two tanks with a leak from step 4: collapsing to one hypothesis per fault
    /// assignment (32) finds it from the levels alone and clears the other four faults, with
    /// every successor expanded or only the 6 most probable of each hypothesis (no change, or
    /// one more fault); one successor (no change) never sees the fault.
    #[test]
    fn the_two_tanks_leak_is_diagnosed() {
        for successors in [None, Some(6)] {
            let m = diagnose(successors);
            assert!(m[2][1] > 0.9, "{successors:?}: P(Leak) = {}", m[2][1]);
            for v in [0, 1, 3, 4] {
                assert!(m[v][1] < 0.1, "{successors:?}: P(fault {v}) = {}", m[v][1]);
            }
        }
        assert!(diagnose(Some(1)).iter().all(|p| p[1] == 0.0));
        let net = crate::dbn::builders::two_tanks();
        assert!(HistoryFilter::with_reduction(&net, Reduction::Collapse(3)).unwrap().with_successors(0).is_err());
        assert!(HistoryFilter::new(&net, 10).unwrap().with_successors(2).is_err());
    }

    /// The fault marginals after 14 steps of the leaking tanks, collapsed to 32.
    fn diagnose(successors: Option<usize>) -> Vec<Vec<f64>> {
        let net = crate::dbn::builders::two_tanks();
        let (mut h1, mut h2) = (2.0f64, 1.0f64);
        let mut f = HistoryFilter::with_reduction(&net, Reduction::Collapse(32)).unwrap();
        if let Some(m) = successors {
            f = f.with_successors(m).unwrap();
        }
        for t in 0..14 {
            if t > 0 {
                let drain = if t >= 4 { 0.15 } else { 0.05 };
                let flow = 0.1 * (h1 - h2);
                (h1, h2) = (h1 + 0.2 - flow, h2 + flow - drain * h2);
            }
            let slice = HybridSlice { discrete: vec![None; 5], continuous: vec![None, None, Some(h1), Some(h2)] };
            f.step(&slice).unwrap();
        }
        assert!(f.hypotheses() <= 32);
        f.discrete_marginals()
    }
}
