//! Exact filtering of a hybrid 2TBN by enumerating discrete histories: the belief state is a
//! set of hypotheses, each a distinct history of the slices' discrete assignments with its
//! weight and the joint Gaussian of the slice's continuous variables given that history and
//! the evidence so far. Histories ending in the same assignment are not merged (their
//! Gaussians differ), so the count multiplies by the number of discrete assignments a step
//! allows; with persistent faults that is polynomial in the steps, with free switching
//! exponential, and a cap turns the blow-up into an error. This is the reference the
//! approximate trackers are measured against, and it equals exact inference on the unrolled
//! CLG network ([`HybridDbn::unroll`]; tested to 1e-9).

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

pub struct HistoryFilter<'n> {
    net: &'n HybridDbn,
    cap: usize,
    hypotheses: Vec<Hypothesis>,
    log_likelihood: f64,
    steps: usize,
}

impl<'n> HistoryFilter<'n> {
    /// A filter that errors once a step would hold more than `cap` histories.
    pub fn new(net: &'n HybridDbn, cap: usize) -> Result<HistoryFilter<'n>> {
        net.validate()?;
        Ok(HistoryFilter { net, cap, hypotheses: Vec::new(), log_likelihood: 0.0, steps: 0 })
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
                if next.len() > self.cap {
                    return Err(BelError::TooLarge {
                        what: "discrete histories of the exact hybrid filter".into(),
                        needed: (previous.len() * assignments.len()) as u64,
                        limit: self.cap as u64,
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
}
