//! The interacting multiple model filter (Blom and Bar-Shalom 1988), the classic baseline for
//! switching linear systems: one Gaussian per joint discrete assignment. Each step mixes, for
//! every assignment `j`, the previous Gaussians weighted by `P(j | i) P(i)` into one (moment
//! matching), then predicts and updates that mixture under `j`'s regressions. The cost is the
//! square of the number of assignments, against GPB2's expansion of every pair followed by a
//! collapse to one per assignment (`collapse:K` with `K` the number of assignments).

use super::HybridTracker;
use super::hypothesis::{
    Expansion, Hypothesis, assignment_log_p, assignments, check_slice, continuous_step, expand, moment_match,
    renormalise,
};
use super::model::{HybridDbn, HybridSlice};
use crate::runtime::{Result, invalid};

pub struct Imm<'n> {
    net: &'n HybridDbn,
    modes: Vec<Hypothesis>,
    steps: usize,
}

impl<'n> Imm<'n> {
    pub fn new(net: &'n HybridDbn) -> Result<Imm<'n>> {
        net.validate()?;
        Ok(Imm { net, modes: Vec::new(), steps: 0 })
    }
}

impl HybridTracker for Imm<'_> {
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        check_slice(self.net, evidence)?;
        if self.steps == 0 {
            // Slice 0 has one history per assignment: the exact filter's first step.
            let (modes, log_total) = expand(self.net, &[], 0, evidence, Expansion::default())?;
            self.modes = modes;
            self.steps = 1;
            return Ok(log_total);
        }
        let net = self.net;
        let cards = net.discrete.cardinalities();
        let order = net.continuous_order(true);
        let nc = net.continuous.len();
        let mut next = Vec::new();
        for j in assignments(&cards, &evidence.discrete[..cards.len()]) {
            // The mixing weights in log space, taken relative to the largest before exp.
            let logs: Vec<f64> = self
                .modes
                .iter()
                .map(|h| h.log_weight + assignment_log_p(&net.discrete.transition, &cards, &h.states, &j))
                .collect();
            let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if top == f64::NEG_INFINITY {
                continue;
            }
            let parts: Vec<(f64, &Hypothesis)> =
                logs.iter().zip(&self.modes).map(|(l, h)| ((l - top).exp(), h)).filter(|p| p.0 > 0.0).collect();
            let (w, mean, cov) = moment_match(&parts, nc);
            let log_w = top + w.ln();
            let mixed = Hypothesis { states: j.clone(), log_weight: log_w, rank: log_w, root: 0, mean, cov };
            let (mean, cov, log_density) = continuous_step(net, &mixed, &j, &order, evidence, true)?;
            let log_weight = mixed.log_weight + log_density;
            next.push(Hypothesis { states: j, log_weight, rank: log_weight, root: 0, mean, cov });
        }
        next.retain(|h| h.log_weight > f64::NEG_INFINITY);
        if next.is_empty() {
            return Err(invalid(format!("slice {}: the evidence is impossible under every mode", self.steps)));
        }
        let log_total = renormalise(&mut next);
        self.modes = next;
        self.steps += 1;
        Ok(log_total)
    }

    fn hypotheses(&self) -> usize {
        self.modes.len()
    }

    mixture_answers!(modes);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;
    use crate::dbn::hybrid::{HistoryFilter, Reduction};

    /// Two steps are exact (the first mixes nothing); on sampled runs IMM stays close to exact
    /// and, keeping one Gaussian per mode, about as close as GPB2 (collapse to 3), measured when
    /// written: mean L1 IMM 0.03, GPB2 0.01 over 20 runs of 10 steps.
    #[test]
    fn imm_is_exact_for_two_steps_and_close_after() {
        let net = manoeuvring_target();
        let (mut l1_imm, mut l1_gpb2, mut n) = (0.0, 0.0, 0);
        for seed in 1..=20 {
            let mut exact = HistoryFilter::new(&net, 100_000).unwrap();
            let mut gpb2 = HistoryFilter::with_reduction(&net, Reduction::Collapse(3)).unwrap();
            let mut imm = Imm::new(&net).unwrap();
            for (t, (_, x)) in net.sample(seed, 10).unwrap().into_iter().enumerate() {
                let slice = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(x[2])] };
                let le = exact.step(&slice).unwrap();
                let li = imm.step(&slice).unwrap();
                gpb2.step(&slice).unwrap();
                let e = exact.discrete_marginals();
                let l1 = |m: Vec<Vec<f64>>| m[0].iter().zip(&e[0]).map(|(a, b)| (a - b).abs()).sum::<f64>();
                if t < 2 {
                    assert!((le - li).abs() < 1e-9, "t {t}: {le} vs {li}");
                    assert!(l1(imm.discrete_marginals()) < 1e-9);
                }
                l1_imm += l1(imm.discrete_marginals());
                l1_gpb2 += l1(gpb2.discrete_marginals());
                n += 1;
                assert!(imm.hypotheses() <= 3);
            }
        }
        let (i, g) = (l1_imm / n as f64, l1_gpb2 / n as f64);
        assert!(i < 0.1 && g < 0.1, "mean L1: IMM {i}, GPB2 {g}");
    }
}
