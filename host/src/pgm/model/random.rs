//! Seeded random CLG networks and evidence, for the enumeration figure and benchmarks. The
//! generator follows the premise of Lerner & Parr's experiments: discrete variables are
//! mostly in a "normal" state (a fault-like prior, so that a few hypotheses carry most of the
//! prior mass) and each changes the intercepts of the continuous variables it is a parent of,
//! so that the continuous evidence discriminates between hypotheses.
//!
//! The procedure, for `discrete` variables `D0..` and `continuous` variables `X0..`, every
//! draw a Philox uniform keyed by the seed:
//! - `Di` has `states` states and up to `max_parents` parents among `D0..D(i-1)` (each
//!   considered with probability 0.3, first come first taken). Each CPT row puts a mass drawn
//!   uniformly from `[0.75, 0.98]` on one state (state 0 in a third of the rows, a random state
//!   otherwise) and spreads the rest over the other states by uniform weights.
//! - `Xj` has one or two discrete parents (uniform among all), up to `max_parents` continuous
//!   parents among `X0..X(j-1)` (each with probability 0.4), intercepts uniform in `[-3, 3]`
//!   for each discrete parent state, coefficients uniform in `[-1, 1]` and variances uniform in
//!   `[0.1, 1]`.
//! - Evidence: one joint sample drawn forward from the network; the last `observed`
//!   continuous variables are observed at their sampled values (no discrete evidence).
//!
//! [`random_augmented`] adds `softmax` softmax nodes `S0..` to such a network, each drawn after
//! it from the same stream: `states` states (2 or 3, alternating), two distinct continuous
//! parents (uniform among all continuous variables, so sometimes an observed one), one discrete
//! parent (uniform), weights uniform in `[-1, 1]` and biases in `[-0.5, 0.5]` for each discrete
//! parent state. Each is observed in the state drawn from its softmax at the forward sample's
//! values of its parents, so the evidence is a joint sample of the augmented network.

use bel_kernels::philox;

use crate::pgm::model::augmented::{AugmentedClg, Softmax, SoftmaxNode};
use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian};
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::network::{BayesNet, Cpt, Variable, draw};
use crate::quadrature::softmax_log_prob;
use crate::runtime::{Result, invalid};

/// The generator's sizes; see the module docs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomClg {
    pub discrete: usize,
    pub continuous: usize,
    pub states: usize,
    pub max_parents: usize,
    pub observed: usize,
}

impl Default for RandomClg {
    /// Twelve binary fault-like variables (4096 hypotheses), 24 continuous variables, 8 of
    /// them observed.
    fn default() -> Self {
        RandomClg { discrete: 12, continuous: 24, states: 2, max_parents: 2, observed: 8 }
    }
}

/// Philox uniforms in sequence: stream 0, one counter per draw.
struct Uniforms {
    key: [u32; 2],
    counter: u64,
}

impl Uniforms {
    fn next(&mut self) -> f64 {
        let bits = philox::draw(self.key, 0, philox::counter_words(self.counter), 0)[0];
        self.counter += 1;
        f64::from(bits) / 4294967296.0
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n.saturating_sub(1))
    }
}

/// A random network and evidence case from `seed`; see the module docs. Errors on sizes that
/// make no network (no discrete or continuous variable, fewer than 2 states, more observed
/// variables than continuous ones).
pub fn random_clg(spec: &RandomClg, seed: u64) -> Result<(ClgNet, ClgEvidence)> {
    let (net, evidence, _, _) = sampled_clg(spec, seed)?;
    Ok((net, evidence))
}

/// A random augmented network with `softmax` observed softmax nodes and its evidence case from
/// `seed`; see the module docs. Errors as [`random_clg`], and on a network with fewer than two
/// continuous variables when softmax nodes are asked for.
pub fn random_augmented(spec: &RandomClg, softmax: usize, seed: u64) -> Result<(AugmentedClg, ClgEvidence)> {
    let (clg, mut evidence, mut u, (d, x)) = sampled_clg(spec, seed)?;
    if softmax > 0 && spec.continuous < 2 {
        return Err(invalid(format!("random augmented CLG: softmax nodes need two continuous variables, {spec:?}")));
    }
    let mut nodes = Vec::with_capacity(softmax);
    for i in 0..softmax {
        let states = 2 + i % 2;
        let first = u.below(spec.continuous);
        let second = (first + 1 + u.below(spec.continuous - 1)) % spec.continuous;
        let parent = u.below(spec.discrete);
        let table: Vec<Softmax> = (0..spec.states)
            .map(|_| Softmax {
                weights: (0..2 * states).map(|_| u.range(-1.0, 1.0)).collect(),
                bias: (0..states).map(|_| u.range(-0.5, 0.5)).collect(),
            })
            .collect();
        let cpd = &table[d[parent]];
        let probs: Vec<f64> =
            (0..states).map(|k| softmax_log_prob(&cpd.weights, &cpd.bias, k, &[x[first], x[second]]).exp()).collect();
        let state = draw(&probs, u.next());
        let name = format!("S{i}");
        evidence.discrete.push((name.clone(), format!("s{state}")));
        nodes.push(SoftmaxNode {
            name,
            states: (0..states).map(|k| format!("s{k}")).collect(),
            discrete_parents: vec![parent],
            continuous_parents: vec![first, second],
            table,
        });
    }
    let net = AugmentedClg { clg, softmax: nodes, nonlinear: Vec::new() };
    net.validate()?;
    Ok((net, evidence))
}

/// The forward sample of a random CLG: discrete states and continuous values.
type Sample = (Vec<usize>, Vec<f64>);

/// [`random_clg`] with the stream left where it stopped and the forward sample, for
/// [`random_augmented`] to go on from.
fn sampled_clg(spec: &RandomClg, seed: u64) -> Result<(ClgNet, ClgEvidence, Uniforms, Sample)> {
    let RandomClg { discrete: nd, continuous: nc, states: k, max_parents, observed } = *spec;
    if nd == 0 || nc == 0 || k < 2 || observed > nc {
        return Err(invalid(format!("random CLG: cannot build {spec:?}")));
    }
    let mut u = Uniforms { key: philox::key(seed), counter: 0 };
    let mut variables = Vec::with_capacity(nd);
    let mut cpts = Vec::with_capacity(nd);
    for i in 0..nd {
        variables.push(Variable { name: format!("D{i}"), states: (0..k).map(|s| format!("s{s}")).collect() });
        let mut parents = Vec::new();
        for p in 0..i {
            if parents.len() < max_parents && u.next() < 0.3 {
                parents.push(p);
            }
        }
        let rows = k.pow(parents.len() as u32);
        let mut table = Vec::with_capacity(rows * k);
        for _ in 0..rows {
            let main = if u.next() < 1.0 / 3.0 { 0 } else { u.below(k) };
            let mass = u.range(0.75, 0.98);
            let rest: Vec<f64> = (0..k).map(|_| u.range(0.05, 1.0)).collect();
            let rest_total: f64 = rest.iter().enumerate().filter(|&(s, _)| s != main).map(|(_, w)| w).sum();
            table.extend((0..k).map(|s| if s == main { mass } else { (1.0 - mass) * rest[s] / rest_total }));
        }
        cpts.push(Cpt { child: i, parents, table });
    }
    let discrete = BayesNet { name: format!("random-clg-{seed}"), variables, cpts };
    let mut continuous = Vec::with_capacity(nc);
    for j in 0..nc {
        let mut discrete_parents = vec![u.below(nd)];
        if nd > 1 && u.next() < 0.5 {
            let other = u.below(nd);
            if other != discrete_parents[0] {
                discrete_parents.push(other);
            }
        }
        discrete_parents.sort_unstable();
        let mut continuous_parents = Vec::new();
        for p in 0..j {
            if continuous_parents.len() < max_parents && u.next() < 0.4 {
                continuous_parents.push(p);
            }
        }
        let rows = k.pow(discrete_parents.len() as u32);
        let table = (0..rows)
            .map(|_| LinearGaussian {
                intercept: u.range(-3.0, 3.0),
                coefficients: continuous_parents.iter().map(|_| u.range(-1.0, 1.0)).collect(),
                variance: u.range(0.1, 1.0),
            })
            .collect();
        continuous.push(ContinuousNode { name: format!("X{j}"), discrete_parents, continuous_parents, table });
    }
    let net = ClgNet { name: format!("random-clg-{seed}"), discrete, continuous };
    net.validate()?;

    // One forward sample (D in index order is topological, so is X).
    let mut d = vec![0usize; nd];
    for (i, cpt) in net.discrete.cpts.iter().enumerate() {
        let row = cpt.parents.iter().fold(0, |r, &p| r * k + d[p]);
        d[i] = draw(&cpt.table[row * k..(row + 1) * k], u.next());
    }
    let mut x = vec![0.0; nc];
    for (j, node) in net.continuous.iter().enumerate() {
        let row = node.discrete_parents.iter().fold(0, |r, &p| r * k + d[p]);
        let g = &node.table[row];
        let mean =
            g.intercept + node.continuous_parents.iter().zip(&g.coefficients).map(|(&p, a)| a * x[p]).sum::<f64>();
        // Box-Muller from two uniforms (the first kept away from 0).
        let (u1, u2) = (u.next().max(1e-300), u.next());
        let z = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        x[j] = mean + g.variance.sqrt() * z;
    }
    let evidence = ClgEvidence {
        continuous: (nc - observed..nc).map(|j| (net.continuous[j].name.clone(), x[j])).collect(),
        ..ClgEvidence::default()
    };
    Ok((net, evidence, u, (d, x)))
}
