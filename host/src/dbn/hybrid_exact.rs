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
//! slots freed keep hypotheses that are distinctly different. Weight smoothing over a lag and
//! the factored decomposition are not built yet.

use super::hybrid::{GaussianCpd, HybridDbn};
use crate::runtime::{BelError, Result, invalid};

/// One slice's evidence: a state or `None` per discrete variable, a value or `None` per
/// continuous one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HybridSlice {
    pub discrete: Vec<Option<usize>>,
    pub continuous: Vec<Option<f64>>,
}

/// A history's end: its slice's discrete assignment, log-weight, and the Gaussian of the
/// slice's continuous variables (covariance row-major).
#[derive(Clone, Debug)]
struct Hypothesis {
    states: Vec<usize>,
    log_weight: f64,
    mean: Vec<f64>,
    cov: Vec<f64>,
}

/// What a step does when it holds more hypotheses than its bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reduction {
    /// Keep every history; more than `cap` is an error.
    Exact { cap: usize },
    /// Keep the `K` heaviest.
    Prune(usize),
    /// Merge same-assignment hypotheses, cheapest first, down to `K` (pruning the lightest when
    /// more than `K` distinct assignments remain).
    Collapse(usize),
}

pub struct HistoryFilter<'n> {
    net: &'n HybridDbn,
    reduction: Reduction,
    hypotheses: Vec<Hypothesis>,
    log_likelihood: f64,
    steps: usize,
}

impl<'n> HistoryFilter<'n> {
    /// The exact filter, which errors once a step would hold more than `cap` histories.
    pub fn new(net: &'n HybridDbn, cap: usize) -> Result<HistoryFilter<'n>> {
        Self::with_reduction(net, Reduction::Exact { cap })
    }

    /// The filter bounded by `reduction`.
    pub fn with_reduction(net: &'n HybridDbn, reduction: Reduction) -> Result<HistoryFilter<'n>> {
        net.validate()?;
        if matches!(reduction, Reduction::Prune(0) | Reduction::Collapse(0)) {
            return Err(invalid("a bounded hybrid filter keeps at least one hypothesis"));
        }
        Ok(HistoryFilter { net, reduction, hypotheses: Vec::new(), log_likelihood: 0.0, steps: 0 })
    }

    pub fn hypotheses(&self) -> usize {
        self.hypotheses.len()
    }

    /// `ln P(evidence so far)`.
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// Advances by one slice; returns `ln P(this slice's evidence | the earlier evidence)`.
    /// Errors on evidence of the wrong shape or out of range, on impossible evidence, on an
    /// observed continuous variable whose variance is 0 under a history, and past the cap.
    pub fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        let (dbn, nc) = (&self.net.discrete, self.net.continuous.len());
        let cards = dbn.cardinalities();
        if evidence.discrete.len() != cards.len() || evidence.continuous.len() != nc {
            return Err(invalid(format!(
                "a hybrid slice needs {} discrete and {nc} continuous entries, got {} and {}",
                cards.len(),
                evidence.discrete.len(),
                evidence.continuous.len()
            )));
        }
        if let Some((v, s)) =
            evidence.discrete.iter().enumerate().find_map(|(v, s)| s.filter(|&s| s >= cards[v]).map(|s| (v, s)))
        {
            return Err(invalid(format!("state {s} of {} is out of range", dbn.variables[v].name)));
        }
        let transition = self.steps > 0;
        let root = [Hypothesis { states: Vec::new(), log_weight: 0.0, mean: Vec::new(), cov: Vec::new() }];
        let previous: &[Hypothesis] = if transition { &self.hypotheses } else { &root };
        let cpts = if transition { &dbn.transition } else { &dbn.prior };
        let order = self.net.continuous_order(transition);
        let assignments = assignments(&cards, &evidence.discrete);
        let mut next = Vec::new();
        for h in previous {
            for d in &assignments {
                let mut log_p = 0.0;
                for (v, cpt) in cpts.iter().enumerate() {
                    let row =
                        cpt.previous.iter().map(|&p| (p, h.states[p])).chain(cpt.current.iter().map(|&p| (p, d[p])));
                    let at = row.fold(0, |i, (p, s)| i * cards[p] + s) * cards[v] + d[v];
                    log_p += cpt.table[at].ln();
                }
                if log_p == f64::NEG_INFINITY {
                    continue;
                }
                let (mean, cov, log_density) = self.continuous_step(h, d, &order, evidence, transition)?;
                next.push(Hypothesis { states: d.clone(), log_weight: h.log_weight + log_p + log_density, mean, cov });
                if let Reduction::Exact { cap } = self.reduction
                    && next.len() > cap
                {
                    return Err(BelError::TooLarge {
                        what: "discrete histories of the exact hybrid filter".into(),
                        needed: (previous.len() * assignments.len()) as u64,
                        limit: cap as u64,
                    });
                }
            }
        }
        let top = next.iter().map(|h| h.log_weight).fold(f64::NEG_INFINITY, f64::max);
        if top == f64::NEG_INFINITY {
            return Err(invalid(format!("slice {}: the evidence is impossible under every history", self.steps)));
        }
        let log_total = top + next.iter().map(|h| (h.log_weight - top).exp()).sum::<f64>().ln();
        next.retain(|h| h.log_weight > f64::NEG_INFINITY);
        for h in &mut next {
            h.log_weight -= log_total;
        }
        match self.reduction {
            Reduction::Exact { .. } => {}
            Reduction::Prune(k) => prune(&mut next, k),
            Reduction::Collapse(k) => collapse(&mut next, k, self.net.continuous.len()),
        }
        self.hypotheses = next;
        self.log_likelihood += log_total;
        self.steps += 1;
        Ok(log_total)
    }

    /// The slice's continuous Gaussian under history `h` extended by `d`, conditioned on the
    /// slice's continuous evidence, and that evidence's log-density.
    fn continuous_step(
        &self,
        h: &Hypothesis,
        d: &[usize],
        order: &[usize],
        evidence: &HybridSlice,
        transition: bool,
    ) -> Result<(Vec<f64>, Vec<f64>, f64)> {
        let net = self.net;
        let cards = net.discrete.cardinalities();
        let nc = net.continuous.len();
        // The joint over (previous slice, this slice): 2 nc variables, the previous ones first.
        let m = 2 * nc;
        let mut mean = vec![0.0; m];
        let mut cov = vec![0.0; m * m];
        if transition {
            for i in 0..nc {
                mean[i] = h.mean[i];
                for j in 0..nc {
                    cov[i * m + j] = h.cov[i * nc + j];
                }
            }
        }
        for &c in order {
            let var = &net.continuous[c];
            let cpd: &GaussianCpd = if transition { &var.transition } else { &var.prior };
            let row = cpd.discrete.iter().fold(0, |i, &p| i * cards[p] + d[p]);
            let lg = &cpd.table[row];
            let parents: Vec<usize> = cpd.previous.iter().copied().chain(cpd.current.iter().map(|&p| nc + p)).collect();
            let x = nc + c;
            mean[x] = lg.intercept + parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * mean[p]).sum::<f64>();
            for j in 0..m {
                if j == x {
                    continue;
                }
                let v: f64 = parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * cov[p * m + j]).sum();
                cov[x * m + j] = v;
                cov[j * m + x] = v;
            }
            let own: f64 = parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * cov[p * m + x]).sum();
            cov[x * m + x] = own + lg.variance;
        }
        let mut log_density = 0.0;
        for (c, value) in evidence.continuous.iter().enumerate() {
            let Some(value) = *value else { continue };
            let x = nc + c;
            let s = cov[x * m + x];
            if s.is_nan() || s <= 0.0 {
                return Err(invalid(format!(
                    "{} is observed but has variance {s} under a history: its density is not defined",
                    net.continuous[c].name
                )));
            }
            let r = value - mean[x];
            log_density += -0.5 * (r * r / s + s.ln() + (2.0 * std::f64::consts::PI).ln());
            let k: Vec<f64> = (0..m).map(|i| cov[i * m + x] / s).collect();
            let row: Vec<f64> = (0..m).map(|j| cov[x * m + j]).collect();
            for i in 0..m {
                mean[i] += k[i] * r;
                for j in 0..m {
                    cov[i * m + j] -= k[i] * row[j];
                }
            }
        }
        let slice_mean = mean[nc..].to_vec();
        let slice_cov =
            (0..nc).flat_map(|i| (0..nc).map(move |j| (i, j))).map(|(i, j)| cov[(nc + i) * m + nc + j]).collect();
        Ok((slice_mean, slice_cov, log_density))
    }

    /// `P(discrete variable v = s | evidence so far)`, `[v][s]`.
    pub fn discrete_marginals(&self) -> Vec<Vec<f64>> {
        let mut out: Vec<Vec<f64>> = self.net.discrete.cardinalities().iter().map(|&k| vec![0.0; k]).collect();
        for h in &self.hypotheses {
            let w = h.log_weight.exp();
            for (v, &s) in h.states.iter().enumerate() {
                out[v][s] += w;
            }
        }
        out
    }

    /// The mixture's mean and variance of every continuous variable.
    pub fn continuous_moments(&self) -> (Vec<f64>, Vec<f64>) {
        let nc = self.net.continuous.len();
        let (mut mean, mut second) = (vec![0.0; nc], vec![0.0; nc]);
        for h in &self.hypotheses {
            let w = h.log_weight.exp();
            for c in 0..nc {
                mean[c] += w * h.mean[c];
                second[c] += w * (h.cov[c * nc + c] + h.mean[c] * h.mean[c]);
            }
        }
        let variance = (0..nc).map(|c| (second[c] - mean[c] * mean[c]).max(0.0)).collect();
        (mean, variance)
    }
}

/// Keeps the `k` heaviest hypotheses, renormalised.
fn prune(hs: &mut Vec<Hypothesis>, k: usize) {
    if hs.len() <= k {
        return;
    }
    hs.sort_by(|a, b| b.log_weight.total_cmp(&a.log_weight));
    hs.truncate(k);
    renormalise(hs);
}

fn renormalise(hs: &mut [Hypothesis]) {
    let top = hs.iter().map(|h| h.log_weight).fold(f64::NEG_INFINITY, f64::max);
    let log_total = top + hs.iter().map(|h| (h.log_weight - top).exp()).sum::<f64>().ln();
    for h in hs {
        h.log_weight -= log_total;
    }
}

/// The moment-matched merge of two weighted Gaussians (the mixture's weight, mean and
/// covariance, exactly).
fn merged(a: &Hypothesis, b: &Hypothesis, n: usize) -> Hypothesis {
    let (wa, wb) = (a.log_weight.exp(), b.log_weight.exp());
    let w = wa + wb;
    let mean: Vec<f64> = (0..n).map(|i| (wa * a.mean[i] + wb * b.mean[i]) / w).collect();
    let cov = (0..n * n)
        .map(|ij| {
            let (i, j) = (ij / n, ij % n);
            let term = |h: &Hypothesis, wh: f64| wh * (h.cov[ij] + (h.mean[i] - mean[i]) * (h.mean[j] - mean[j]));
            (term(a, wa) + term(b, wb)) / w
        })
        .collect();
    Hypothesis { states: a.states.clone(), log_weight: w.ln(), mean, cov }
}

/// `ln det` of the covariance's block over `dims` by Cholesky; `None` when not positive.
fn log_det(cov: &[f64], n: usize, dims: &[usize]) -> Option<f64> {
    let k = dims.len();
    let mut l = vec![0.0; k * k];
    let mut out = 0.0;
    for j in 0..k {
        let d = cov[dims[j] * n + dims[j]] - (0..j).map(|p| l[j * k + p] * l[j * k + p]).sum::<f64>();
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        l[j * k + j] = d.sqrt();
        out += d.ln();
        for i in j + 1..k {
            let v = cov[dims[i] * n + dims[j]] - (0..j).map(|p| l[i * k + p] * l[j * k + p]).sum::<f64>();
            l[i * k + j] = v / l[j * k + j];
        }
    }
    Some(out)
}

/// Runnalls' upper bound on the KL divergence that merging `a` and `b` adds to the mixture:
/// `((wa + wb) ln det P - wa ln det Pa - wb ln det Pb) / 2`, over the variables with variance
/// in either (an observed variable has none).
fn merge_cost(a: &Hypothesis, b: &Hypothesis, n: usize) -> f64 {
    let m = merged(a, b, n);
    let dims: Vec<usize> = (0..n).filter(|&i| a.cov[i * n + i].max(b.cov[i * n + i]) > 1e-12).collect();
    let (wa, wb) = (a.log_weight.exp(), b.log_weight.exp());
    match (log_det(&m.cov, n, &dims), log_det(&a.cov, n, &dims), log_det(&b.cov, n, &dims)) {
        (Some(lm), Some(la), Some(lb)) => 0.5 * ((wa + wb) * lm - wa * la - wb * lb),
        // A degenerate block: fall back to the weighted distance between the means.
        _ => {
            let d2: f64 = dims.iter().map(|&i| (a.mean[i] - b.mean[i]).powi(2)).sum();
            0.5 * wa * wb / (wa + wb) * d2
        }
    }
}

/// Merges same-assignment pairs, cheapest first, until at most `k` hypotheses remain; then
/// prunes the lightest if distinct assignments alone are more than `k`.
fn collapse(hs: &mut Vec<Hypothesis>, k: usize, n: usize) {
    while hs.len() > k {
        let mut best: Option<(f64, usize, usize)> = None;
        for i in 0..hs.len() {
            for j in i + 1..hs.len() {
                if hs[i].states != hs[j].states {
                    continue;
                }
                let c = merge_cost(&hs[i], &hs[j], n);
                if best.is_none_or(|(b, _, _)| c < b) {
                    best = Some((c, i, j));
                }
            }
        }
        let Some((_, i, j)) = best else { break };
        let m = merged(&hs[i], &hs[j], n);
        hs.swap_remove(j);
        hs[i] = m;
    }
    prune(hs, k);
}

/// Every joint assignment of the slice's discrete variables that agrees with the observed ones.
fn assignments(cards: &[usize], observed: &[Option<usize>]) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new()];
    for (v, &k) in cards.iter().enumerate() {
        let states: Vec<usize> = match observed[v] {
            Some(s) => vec![s],
            None => (0..k).collect(),
        };
        out = out.into_iter().flat_map(|a| states.iter().map(move |&s| [a.clone(), vec![s]].concat())).collect();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;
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
        // An observed mode leaves one history per step.
        let mut g = HistoryFilter::new(&net, 1).unwrap();
        for _ in 0..5 {
            g.step(&HybridSlice { discrete: vec![Some(1)], continuous: vec![None, None, Some(1.0)] }).unwrap();
        }
        assert_eq!(g.hypotheses(), 1);
        assert_eq!(g.discrete_marginals()[0], vec![0.0, 1.0, 0.0]);
    }

    /// A bound at least the number of histories changes nothing; a merge keeps the mixture's
    /// moments; collapsing to K and pruning to K both keep at most K and stay normalised.
    #[test]
    fn bounded_filters_equal_exact_when_the_bound_is_loose_and_merge_by_moments() {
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
        // Collapsing to 3 keeps one hypothesis per mode: the modes' marginals are exact's at the
        // first step and the mixture moments are preserved by every merge.
        let n = 3;
        let a = Hypothesis {
            states: vec![0],
            log_weight: 0.3f64.ln(),
            mean: vec![1.0, 0.0, 0.0],
            cov: vec![1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0],
        };
        let b = Hypothesis {
            states: vec![0],
            log_weight: 0.5f64.ln(),
            mean: vec![-1.0, 2.0, 0.0],
            cov: vec![0.5, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0],
        };
        let m = merged(&a, &b, n);
        let (wa, wb) = (0.3, 0.5);
        for i in 0..n {
            let mean = (wa * a.mean[i] + wb * b.mean[i]) / (wa + wb);
            assert!((m.mean[i] - mean).abs() < 1e-12);
            let second =
                (wa * (a.cov[i * n + i] + a.mean[i].powi(2)) + wb * (b.cov[i * n + i] + b.mean[i].powi(2))) / (wa + wb);
            assert!((m.cov[i * n + i] - (second - mean * mean)).abs() < 1e-12);
        }
        assert!((m.log_weight.exp() - 0.8).abs() < 1e-12);
        assert!(merge_cost(&a, &b, n) > 0.0 && merge_cost(&a, &a, n).abs() < 1e-12);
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
    /// assignment (32) finds it from the levels alone and clears the other four faults.
    #[test]
    fn the_two_tanks_leak_is_diagnosed() {
        let net = crate::dbn::builders::two_tanks();
        let (mut h1, mut h2) = (2.0f64, 1.0f64);
        let mut f = HistoryFilter::with_reduction(&net, Reduction::Collapse(32)).unwrap();
        for t in 0..14 {
            if t > 0 {
                let drain = if t >= 4 { 0.15 } else { 0.05 };
                let flow = 0.1 * (h1 - h2);
                (h1, h2) = (h1 + 0.2 - flow, h2 + flow - drain * h2);
            }
            let slice = HybridSlice { discrete: vec![None; 5], continuous: vec![None, None, Some(h1), Some(h2)] };
            f.step(&slice).unwrap();
        }
        let m = f.discrete_marginals();
        assert!(m[2][1] > 0.9, "P(Leak) = {}", m[2][1]);
        for v in [0, 1, 3, 4] {
            assert!(m[v][1] < 0.1, "P({}) = {}", net.discrete.variables[v].name, m[v][1]);
        }
        assert!(f.hypotheses() <= 32);
    }
}
