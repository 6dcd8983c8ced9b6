//! Likelihood weighting (Fung & Chang 1989; Shachter & Peot 1989), the sampling baseline for
//! every network bel reads (a discrete network is a CLG network without continuous nodes):
//! each sample draws the unobserved variables forward from their conditionals, parents first,
//! clamps the observed ones and is weighted by the probability (density) of the evidence given
//! its parents. Its error falls as `1 / sqrt(effective samples)` whatever the network, which is
//! what the enumeration and quadrature methods are measured against.
//!
//! The random numbers are the foundation's Philox streams drawn on the engine (uniforms for
//! the discrete draws on stream 0, normals for the continuous ones on stream 1, one counter per
//! sample, so a seed gives the same run on every backend); the weights and sums are f64 on the
//! host.

use std::collections::HashMap;

use crate::pgm::infer::augmented::{Split, split_evidence};

use crate::pgm::infer::strong_junction_tree::resolve;
use crate::pgm::model::augmented::{AugmentedClg, NonlinearNode, SoftmaxNode};
use crate::pgm::model::clg::ClgNet;
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::factor::row_of;
use crate::pgm::model::network::draw;
use crate::quadrature::softmax_log_prob;
use crate::runtime::{Engine, Result, invalid, limits};

/// Samples per engine call, so that memory stays bounded for any sample count.
const CHUNK: usize = 1 << 16;

/// The estimate of one evidence case.
#[derive(Clone, Debug, PartialEq)]
pub struct Weighted {
    pub samples: usize,
    /// `(sum w)^2 / sum w^2`.
    pub effective_samples: f64,
    /// `ln` of the estimate of `P(evidence)`: the mean weight.
    pub log_prob_evidence: f64,
    pub marginals: Vec<Vec<f64>>,
    pub mean: Vec<f64>,
    pub variance: Vec<f64>,
    /// Each softmax node's marginal (an augmented network's; one-hot when observed).
    pub softmax_marginals: Vec<Vec<f64>>,
    /// The joint discrete assignment with the largest total weight: likelihood weighting's
    /// most likely hypothesis.
    pub top_hypothesis: Vec<usize>,
}

/// Likelihood weighting of `net` given `evidence` with `samples` samples from `seed`. Errors on
/// bad evidence (as [`crate::pgm::ClgJunctionTree::infer`]), on zero samples and when every sample
/// has weight 0.
pub fn likelihood_weighting(
    engine: &Engine,
    net: &ClgNet,
    evidence: &ClgEvidence,
    samples: usize,
    seed: u64,
) -> Result<Weighted> {
    net.validate()?;
    let none = Split { ordinary: evidence.clone(), softmax: Vec::new(), nonlinear: Vec::new() };
    weigh(engine, net, &[], &[], &none, samples, seed)
}

/// [`likelihood_weighting`] of an augmented network: nonlinear nodes are drawn in topological
/// order with the linear ones (normals on stream 3) or weighted by their density where
/// observed, and softmax
/// nodes are drawn (uniforms on stream 2) after their continuous parents, or weighted by their
/// softmax probability where `evidence` names their state.
pub fn likelihood_weighting_augmented(
    engine: &Engine,
    net: &AugmentedClg,
    evidence: &ClgEvidence,
    samples: usize,
    seed: u64,
) -> Result<Weighted> {
    net.validate()?;
    let split = split_evidence(net, evidence)?;
    weigh(engine, &net.clg, &net.nonlinear, &net.softmax, &split, samples, seed)
}

/// One forward pass through a network: each variable drawn from its conditional given its
/// parents (parents first), or clamped to its evidence and weighted by the probability or
/// density of that value. Likelihood weighting sums the passes' weights; forward sampling is
/// the same pass without evidence.
struct Forward<'a> {
    net: &'a ClgNet,
    nonlinear: &'a [NonlinearNode],
    softmax: &'a [SoftmaxNode],
    split: &'a Split,
    hard: Vec<Option<usize>>,
    observed: Vec<Option<f64>>,
    soft: Vec<Option<&'a [f64]>>,
    cards: Vec<usize>,
    discrete_order: Vec<usize>,
    /// Linear and nonlinear nodes together, parents first (`nc + j` is nonlinear node `j`).
    continuous_order: Vec<usize>,
}

/// The random numbers of `n` passes from the first one: uniforms for the discrete draws on
/// stream 0, normals for the linear nodes on stream 1, uniforms for the softmax nodes on
/// stream 2 and normals for the nonlinear nodes on stream 3, one counter per pass and variable.
struct Randoms {
    uniforms: Vec<f32>,
    normals: Vec<f32>,
    softmax_uniforms: Vec<f32>,
    nonlinear_normals: Vec<f32>,
}

/// One pass's values: discrete states, continuous values (linear, then nonlinear) and softmax
/// states.
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    pub discrete: Vec<usize>,
    pub continuous: Vec<f64>,
    pub softmax: Vec<usize>,
}

impl<'a> Forward<'a> {
    fn new(
        net: &'a ClgNet,
        nonlinear: &'a [NonlinearNode],
        softmax: &'a [SoftmaxNode],
        split: &'a Split,
    ) -> Result<Self> {
        let resolved = resolve(net, &split.ordinary)?;
        let cards = net.discrete.cardinalities();
        let mut soft: Vec<Option<&[f64]>> = vec![None; cards.len()];
        for (name, l) in &split.ordinary.soft {
            // resolve checked the name and the likelihood.
            if let Some(v) = net.discrete_index(name) {
                soft[v] = Some(l);
            }
        }
        let continuous_order = match nonlinear {
            [] => net.continuous_topological_order()?,
            _ => AugmentedClg { clg: net.clone(), softmax: Vec::new(), nonlinear: nonlinear.to_vec() }
                .skeleton()
                .continuous_topological_order()?,
        };
        Ok(Forward {
            net,
            nonlinear,
            softmax,
            split,
            hard: resolved.hard,
            observed: resolved.observed,
            soft,
            discrete_order: net.discrete.topological_order(),
            cards,
            continuous_order,
        })
    }

    fn randoms(&self, engine: &Engine, seed: u64, first: usize, n: usize) -> Result<Randoms> {
        let (nd, nc, nn, ns) = (self.cards.len(), self.net.continuous.len(), self.nonlinear.len(), self.softmax.len());
        let optional = |count: usize, f: &dyn Fn() -> Result<Vec<f32>>| if count > 0 { f() } else { Ok(Vec::new()) };
        Ok(Randoms {
            uniforms: engine.uniforms(seed, 0, (first * nd) as u64, n * nd)?,
            normals: engine.normals(seed, 1, (first * nc) as u64, n * nc)?,
            softmax_uniforms: optional(ns, &|| engine.uniforms(seed, 2, (first * ns) as u64, n * ns))?,
            nonlinear_normals: optional(nn, &|| engine.normals(seed, 3, (first * nn) as u64, n * nn))?,
        })
    }

    fn empty_draw(&self) -> Draw {
        Draw {
            discrete: vec![0; self.cards.len()],
            continuous: vec![0.0; self.net.continuous.len() + self.nonlinear.len()],
            softmax: vec![0; self.softmax.len()],
        }
    }

    /// Pass `i` of the chunk `r` into `out`; returns its log-weight.
    fn pass(&self, r: &Randoms, i: usize, out: &mut Draw, parents: &mut Vec<f64>) -> f64 {
        let (net, cards) = (self.net, &self.cards);
        let (nd, nc, nn, ns) = (cards.len(), net.continuous.len(), self.nonlinear.len(), self.softmax.len());
        let (d, x) = (&mut out.discrete, &mut out.continuous);
        let mut logw = 0.0;
        for &v in &self.discrete_order {
            let cpt = &net.discrete.cpts[v];
            let row = row_of(&cpt.parents, cards, d);
            let probs = &cpt.table[row * cards[v]..(row + 1) * cards[v]];
            d[v] = match self.hard[v] {
                Some(s) => {
                    logw += probs[s].ln();
                    s
                }
                None => draw(probs, f64::from(r.uniforms[i * nd + v])),
            };
            if let Some(l) = self.soft[v] {
                logw += l[d[v]].ln();
            }
        }
        for &c in &self.continuous_order {
            if c >= nc {
                let j = c - nc;
                let node = &self.nonlinear[j];
                let cpd = &node.table[row_of(&node.discrete_parents, cards, d)];
                parents.clear();
                parents.extend(node.continuous_parents.iter().map(|&p| x[p]));
                let mean = cpd.f.eval(parents);
                x[c] = match self.split.nonlinear[j] {
                    Some(value) => {
                        logw += log_density(value, mean, cpd.variance);
                        value
                    }
                    None => mean + cpd.variance.sqrt() * f64::from(r.nonlinear_normals[i * nn + j]),
                };
                continue;
            }
            let node = &net.continuous[c];
            let g = &node.table[row_of(&node.discrete_parents, cards, d)];
            let mean =
                g.intercept + node.continuous_parents.iter().zip(&g.coefficients).map(|(&p, a)| a * x[p]).sum::<f64>();
            x[c] = match self.observed[c] {
                Some(value) => {
                    logw += log_density(value, mean, g.variance);
                    value
                }
                None => mean + g.variance.sqrt() * f64::from(r.normals[i * nc + c]),
            };
        }
        for (j, node) in self.softmax.iter().enumerate() {
            let cpd = &node.table[row_of(&node.discrete_parents, cards, d)];
            parents.clear();
            parents.extend(node.continuous_parents.iter().map(|&p| x[p]));
            out.softmax[j] = match self.split.softmax[j] {
                Some(s) => {
                    logw += softmax_log_prob(&cpd.weights, &cpd.bias, s, parents);
                    s
                }
                None => {
                    let probs: Vec<f64> = (0..node.states.len())
                        .map(|s| softmax_log_prob(&cpd.weights, &cpd.bias, s, parents).exp())
                        .collect();
                    draw(&probs, f64::from(r.softmax_uniforms[i * ns + j]))
                }
            };
        }
        logw
    }
}

/// `cases` independent draws from `net`'s joint distribution by forward sampling, on the
/// random streams of [`likelihood_weighting_augmented`] (a seed gives the same cases on every
/// backend). Errors on a network that does not validate and on more cases than
/// [`limits::SAMPLES`] allows.
pub fn forward_samples(engine: &Engine, net: &AugmentedClg, cases: usize, seed: u64) -> Result<Vec<Draw>> {
    net.validate()?;
    limits::SAMPLES.check_usize(cases, "forward sampling")?;
    let split = split_evidence(net, &ClgEvidence::default())?;
    let forward = Forward::new(&net.clg, &net.nonlinear, &net.softmax, &split)?;
    let mut out = Vec::with_capacity(cases);
    let mut parents = Vec::new();
    for first in (0..cases).step_by(CHUNK) {
        let n = CHUNK.min(cases - first);
        let r = forward.randoms(engine, seed, first, n)?;
        for i in 0..n {
            let mut d = forward.empty_draw();
            forward.pass(&r, i, &mut d, &mut parents);
            out.push(d);
        }
    }
    Ok(out)
}

/// Philox stream of [`blanked`], apart from the samplers' streams 0 to 3.
const BLANK_STREAM: u32 = 7;

/// Whether cell `column` of case `row` is left out at rate `missing` (missing completely at
/// random), counter-addressed so that one seed blanks the same cells wherever it is asked:
/// how `bel sample --missing` and the Python module make data with holes.
pub fn blanked(seed: u64, missing: f64, row: u64, column: usize) -> bool {
    use bel_kernels::philox;
    missing > 0.0 && {
        let w = philox::draw(philox::key(seed), BLANK_STREAM, philox::counter_words(row), column as u32)[0];
        (f64::from(w) + 0.5) / 4_294_967_296.0 < missing
    }
}

fn weigh(
    engine: &Engine,
    net: &ClgNet,
    nonlinear: &[NonlinearNode],
    softmax: &[SoftmaxNode],
    split: &Split,
    samples: usize,
    seed: u64,
) -> Result<Weighted> {
    if samples == 0 {
        return Err(invalid("likelihood weighting needs at least one sample"));
    }
    limits::SAMPLES.check_usize(samples, "likelihood weighting")?;
    let forward = Forward::new(net, nonlinear, softmax, split)?;
    let cards = &forward.cards;
    let all = net.continuous.len() + nonlinear.len();

    // Log-weights and the samples' values, chunk by chunk; the sums are shifted by the largest
    // log-weight seen so far.
    let mut top = f64::NEG_INFINITY;
    let (mut sum_w, mut sum_w2) = (0.0f64, 0.0f64);
    let mut counts: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
    let mut joint: HashMap<Vec<usize>, f64> = HashMap::new();
    let mut softmax_counts: Vec<Vec<f64>> = softmax.iter().map(|n| vec![0.0; n.states.len()]).collect();
    let mut parents = Vec::new();
    let (mut sum_x, mut sum_x2) = (vec![0.0; all], vec![0.0; all]);
    let mut one = forward.empty_draw();
    for first in (0..samples).step_by(CHUNK) {
        let n = CHUNK.min(samples - first);
        let r = forward.randoms(engine, seed, first, n)?;
        for i in 0..n {
            let logw = forward.pass(&r, i, &mut one, &mut parents);
            if logw == f64::NEG_INFINITY {
                continue;
            }
            if logw > top {
                // Rescale what was summed against the old top.
                let r = (top - logw).exp();
                sum_w *= r;
                sum_w2 *= r * r;
                counts.iter_mut().flatten().for_each(|c| *c *= r);
                joint.values_mut().for_each(|c| *c *= r);
                softmax_counts.iter_mut().flatten().for_each(|c| *c *= r);
                sum_x.iter_mut().chain(sum_x2.iter_mut()).for_each(|s| *s *= r);
                top = logw;
            }
            let w = (logw - top).exp();
            sum_w += w;
            sum_w2 += w * w;
            for (v, &s) in one.discrete.iter().enumerate() {
                counts[v][s] += w;
            }
            *joint.entry(one.discrete.clone()).or_insert(0.0) += w;
            for (c, &s) in softmax_counts.iter_mut().zip(&one.softmax) {
                c[s] += w;
            }
            for c in 0..all {
                sum_x[c] += w * one.continuous[c];
                sum_x2[c] += w * one.continuous[c] * one.continuous[c];
            }
        }
    }
    if sum_w == 0.0 {
        return Err(invalid(format!("likelihood weighting: all {samples} samples have weight 0 given the evidence")));
    }
    let top_hypothesis = joint
        .into_iter()
        .max_by(|a, b| a.1.total_cmp(&b.1).then_with(|| b.0.cmp(&a.0)))
        .map(|(h, _)| h)
        .unwrap_or_default();
    let marginals = counts.iter().map(|c| c.iter().map(|w| w / sum_w).collect()).collect();
    let mean: Vec<f64> = sum_x.iter().map(|s| s / sum_w).collect();
    let variance = sum_x2.iter().zip(&mean).map(|(s, m)| (s / sum_w - m * m).max(0.0)).collect();
    Ok(Weighted {
        samples,
        effective_samples: sum_w * sum_w / sum_w2,
        log_prob_evidence: top + sum_w.ln() - (samples as f64).ln(),
        marginals,
        mean,
        variance,
        softmax_marginals: softmax_counts.iter().map(|c| c.iter().map(|w| w / sum_w).collect()).collect(),
        top_hypothesis,
    })
}

/// `ln N(value; mean, variance)`; for variance 0, 0 at the mean and -inf elsewhere. A mean that
/// is not finite (a nonlinear CPD outside its domain) gives -inf.
fn log_density(value: f64, mean: f64, variance: f64) -> f64 {
    if !mean.is_finite() {
        f64::NEG_INFINITY
    } else if variance > 0.0 {
        -0.5 * (value - mean).powi(2) / variance - 0.5 * (2.0 * std::f64::consts::PI * variance).ln()
    } else if value == mean {
        0.0
    } else {
        f64::NEG_INFINITY
    }
}
