//! The interacting multiple model filter (Blom and Bar-Shalom 1988), the classic baseline for
//! switching linear systems: one Gaussian per joint discrete assignment. Each step mixes, for
//! every assignment `j`, the previous Gaussians weighted by `P(j | i) P(i)` into one (moment
//! matching), then predicts and updates that mixture under `j`'s regressions. The cost is the
//! square of the number of assignments, against GPB2's expansion of every pair followed by a
//! collapse to one per assignment (`collapse:K` with `K` the number of assignments).
//!
//! [`step_batch`] advances many filters at once with every mode's Kalman step in one batch on
//! the engine (the `kalman` kernel on a GPU), as the history filters' [`super::exact::step_batch`]
//! does; the mixing stays on the host in f64.

use super::HybridTracker;
use super::hypothesis::{
    Expansion, Hypothesis, Successor, assemble, assignment_log_p, assignments, check_slice, continuous_step, expand,
    moment_match, renormalise, successors,
};
use super::kalman_batch::{Group, condition};
use super::model::{HybridDbn, HybridSlice};
use super::systems::Systems;
use crate::runtime::{BelError, Engine, Result, invalid};

pub struct Imm<'n> {
    net: &'n HybridDbn,
    modes: Vec<Hypothesis>,
    steps: usize,
    /// The linear-Gaussian systems this filter's batches have met ([`step_batch`]).
    systems: Option<Systems>,
}

impl<'n> Imm<'n> {
    pub fn new(net: &'n HybridDbn) -> Result<Imm<'n>> {
        net.validate()?;
        Ok(Imm { net, modes: Vec::new(), steps: 0, systems: None })
    }
}

impl Imm<'_> {
    /// One Gaussian per mode `j` allowed by `evidence`: the previous modes mixed by
    /// `P(j | i) P(i)` (moment matching), before `j`'s Kalman step. Slice 0 has none to mix.
    fn mix(&self, evidence: &HybridSlice) -> Vec<Hypothesis> {
        let net = self.net;
        let cards = net.discrete.cardinalities();
        let nc = net.continuous.len();
        let mut mixed = Vec::new();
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
            mixed.push(Hypothesis { states: j, log_weight: log_w, rank: log_w, root: 0, mean, cov });
        }
        mixed
    }

    /// The mixed modes after their Kalman steps (`conditioned[i]`: mean, covariance and the
    /// evidence's log-density for `mixed[i]`) become the belief state; returns the step's
    /// `ln P(slice | earlier evidence)`.
    fn commit(&mut self, mixed: Vec<Hypothesis>, conditioned: Vec<(Vec<f64>, Vec<f64>, f64)>) -> Result<f64> {
        let mut next: Vec<Hypothesis> = mixed
            .into_iter()
            .zip(conditioned)
            .map(|(h, (mean, cov, log_density))| {
                let log_weight = h.log_weight + log_density;
                Hypothesis { states: h.states, log_weight, rank: log_weight, root: 0, mean, cov }
            })
            .filter(|h| h.log_weight > f64::NEG_INFINITY)
            .collect();
        if next.is_empty() {
            return Err(invalid(format!("slice {}: the evidence is impossible under every mode", self.steps)));
        }
        let log_total = renormalise(&mut next);
        self.modes = next;
        self.steps += 1;
        Ok(log_total)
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
        let order = self.net.continuous_order(true);
        let mixed = self.mix(evidence);
        let conditioned = mixed
            .iter()
            .map(|h| continuous_step(self.net, h, &h.states, &order, evidence, true))
            .collect::<Result<Vec<_>>>()?;
        self.commit(mixed, conditioned)
    }

    fn hypotheses(&self) -> usize {
        self.modes.len()
    }

    mixture_answers!(modes);
}

/// What one filter's step conditions in a batch: slice 0's successors (the exact filter's
/// first step) or the mixed modes.
enum Planned {
    First(Vec<Successor>),
    Mixed(Vec<Hypothesis>),
}

/// Advances every filter by one slice, `evidence[i]` for `filters[i]` (all of one linear
/// model), with the Kalman step of every mode of every filter as one batch on `engine`
/// ([`Engine::kalman_step`]: f32, the kernel on a GPU, its twin on the CPU). Returns each
/// filter's `ln P(slice | earlier evidence)`; an error comes with the position of the filter
/// whose input caused it (0 for the engine's own). Softmax sensors tilt each mode on the host
/// after the batch. Errors on a model without a fixed linear system (nonlinear terms).
pub fn step_batch(
    engine: &Engine,
    filters: &mut [&mut Imm<'_>],
    evidence: &[&HybridSlice],
) -> std::result::Result<Vec<f64>, (usize, BelError)> {
    assert_eq!(filters.len(), evidence.len(), "one slice per filter");
    let at = |k: usize| move |e: BelError| (k, e);
    let Some(net) = filters.first().map(|f| f.net) else { return Ok(Vec::new()) };
    let plans: Vec<Planned> = filters
        .iter()
        .zip(evidence)
        .enumerate()
        .map(|(k, (f, e))| {
            check_slice(net, e).map_err(at(k))?;
            Ok(if f.steps == 0 {
                Planned::First(successors(net, &[], 0, e, Expansion::default()).map_err(at(k))?)
            } else {
                Planned::Mixed(f.mix(e))
            })
        })
        .collect::<std::result::Result<_, _>>()?;
    let groups = filters
        .iter_mut()
        .zip(&plans)
        .map(|(f, plan)| match plan {
            Planned::First(s) => Group {
                systems: &mut f.systems,
                transition: false,
                items: s.iter().map(|s| (s.states.as_slice(), None)).collect(),
            },
            Planned::Mixed(m) => Group {
                systems: &mut f.systems,
                transition: true,
                items: m.iter().map(|h| (h.states.as_slice(), Some((h.mean.as_slice(), h.cov.as_slice())))).collect(),
            },
        })
        .collect();
    let conditioned = condition(engine, net, "the IMM Kalman batch", evidence, groups)?;
    let mut logs = Vec::with_capacity(filters.len());
    for (k, ((f, plan), conditioned)) in filters.iter_mut().zip(plans).zip(conditioned).enumerate() {
        let log = match plan {
            Planned::First(s) => {
                let (modes, log_total) = assemble(&[], 0, s, conditioned).map_err(at(k))?;
                f.modes = modes;
                f.steps = 1;
                log_total
            }
            Planned::Mixed(m) => f.commit(m, conditioned).map_err(at(k))?,
        };
        logs.push(log);
    }
    Ok(logs)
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

    /// Two filters in one Kalman batch (the kernel's f32 twin) follow the f64 host filter to
    /// 1e-4 in the marginals and in `ln P(slice)`, with as many modes.
    #[test]
    fn the_batch_follows_the_host_filter() {
        let net = crate::dbn::builders::two_tanks();
        let engine = crate::runtime::Engine::cpu();
        let runs: Vec<Vec<HybridSlice>> = [3, 4]
            .iter()
            .map(|&seed| {
                net.sample(seed, 8)
                    .unwrap()
                    .into_iter()
                    .map(|(_, x)| HybridSlice {
                        discrete: vec![None; net.discrete.variables.len()],
                        continuous: net.continuous.iter().zip(&x).map(|(c, &v)| c.observed.then_some(v)).collect(),
                    })
                    .collect()
            })
            .collect();
        let mut batch = [Imm::new(&net).unwrap(), Imm::new(&net).unwrap()];
        let mut host = [Imm::new(&net).unwrap(), Imm::new(&net).unwrap()];
        for (t, (a, b)) in runs[0].iter().zip(&runs[1]).enumerate() {
            let e = [a, b];
            let logs = {
                let mut refs: Vec<&mut Imm> = batch.iter_mut().collect();
                step_batch(&engine, &mut refs, &e).unwrap()
            };
            for k in 0..2 {
                let l = host[k].step(e[k]).unwrap();
                assert!((logs[k] - l).abs() < 1e-4 * l.abs().max(1.0), "t {t}: {} vs {l}", logs[k]);
                let (a, b) = (batch[k].discrete_marginals().concat(), host[k].discrete_marginals().concat());
                assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4), "t {t}: {a:?} vs {b:?}");
            }
            assert_eq!(batch[0].hypotheses(), host[0].hypotheses());
        }
    }
}
