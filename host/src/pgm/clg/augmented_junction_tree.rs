//! Augmented CLG inference inside the strong junction tree (Lerner, Segal & Koller, UAI 2001).
//!
//! The network is first made a plain CLG network: nonlinear nodes by [`linearize`], softmax
//! nodes stay out of the tree's compilation (they have no children, and an unobserved one is
//! barren). An observed softmax node is a factor `P(s | x, d)` over its hidden continuous
//! parents `x` and its discrete parents `d`. A collect towards the strong root that keeps the
//! hidden parents of every observed softmax node (eliminating all other continuous variables
//! and entering every continuous evidence first) leaves a root potential holding, for each
//! configuration of its discrete variables, a weight and the Gaussian of those parents given
//! the configuration and the continuous evidence ([`ClgJunctionTree::kept_joint`]). There the
//! softmax factors are multiplied in: each product of that Gaussian and a softmax is replaced
//! by the Gaussian with the same moments, computed by quadrature, and the weight gains the
//! product's mass `Z = E[P(s | x, d)]`. Because the tilt happens at the root, after all the
//! continuous evidence, and everything else depends linearly on the parents given the
//! configuration, one observed softmax node gives exact discrete posteriors and exact first and
//! second moments of every continuous variable, up to the quadrature error, which is the
//! paper's sense of exact. Several observed softmax nodes are tilted one after another at the
//! root (assumed-density filtering), which is exact in the discrete weights only to the extent
//! the first tilts' Gaussians are.
//!
//! The marginal of a continuous variable that is not among the kept parents comes, as in
//! [`ClgJunctionTree::infer`], from a collect that keeps it too: its root holds the variable
//! with the parents, and the tilts carry over to it through its regression on them. An
//! unobserved softmax node's marginal is `E[softmax]` under the root's tilted Gaussians.
//!
//! The cost is that of the root: its configurations times the quadrature points. On a GPU
//! engine the tilts of all configurations are one batch of the `moments` kernel, as for the
//! hypotheses of [`super::augmented::infer`].

use super::augmented::{
    AugmentedClg, AugmentedPosterior, Reduced, Track, observed_softmax, reduce, softmax_marginal, split_evidence,
    tilt_tracks, update, with_nonlinear_evidence,
};
use super::enumerate::Conditioned;
use super::linearize::linearize;
use super::model::ClgNet;
use super::strong_junction_tree::{ClgEvidence, ClgJunctionTree, KeptJoint, Resolved, describe, resolve, sum_product};
use crate::pgm::factor::decode;
use crate::quadrature::Rule;
use crate::runtime::{Engine, Result, invalid};

/// A compiled augmented network: its [`linearize`]d CLG part and that part's strong junction
/// tree, with the quadrature rule for the softmax and nonlinear factors.
#[derive(Clone, Debug)]
pub struct AugmentedJunctionTree {
    net: AugmentedClg,
    linear: ClgNet,
    tree: ClgJunctionTree,
    rule: Rule,
}

/// One evidence case, resolved against the linearised network.
struct Case<'a> {
    resolved: &'a Resolved,
    /// The observed softmax nodes: index, class and CPD over the hidden parents.
    seen: &'a [(usize, usize, Reduced)],
    evidence: &'a ClgEvidence,
}

/// A root potential with the observed softmax factors multiplied in.
struct TiltedRoot {
    /// The root's discrete variables and tilted weights.
    joint: KeptJoint,
    /// The continuous variables the root's Gaussians range over, in their order.
    keep: Vec<usize>,
    /// One per configuration: the tilted Gaussian.
    tracks: Vec<Track>,
    /// Each configuration's posterior probability.
    weights: Vec<f64>,
    /// What the softmax factors added to each configuration's log weight.
    log_z: Vec<f64>,
}

impl TiltedRoot {
    fn index(&self, x: usize) -> usize {
        self.keep.iter().position(|&k| k == x).unwrap_or(0)
    }
}

impl AugmentedJunctionTree {
    /// Validates `net`, linearises its nonlinear nodes with `rule` and compiles the result.
    pub fn build(net: &AugmentedClg, rule: &Rule) -> Result<AugmentedJunctionTree> {
        let linear = linearize(net, rule)?;
        let tree = ClgJunctionTree::build(&linear)?;
        Ok(AugmentedJunctionTree { net: net.clone(), linear, tree, rule: *rule })
    }

    pub fn network(&self) -> &AugmentedClg {
        &self.net
    }

    /// The CLG network inference runs on: the linear nodes, then the nonlinear ones linearised.
    pub fn linearized(&self) -> &ClgNet {
        &self.linear
    }

    /// The strong junction tree of [`Self::linearized`].
    pub fn tree(&self) -> &ClgJunctionTree {
        &self.tree
    }

    /// The posterior given `evidence`, whose discrete entries may name softmax nodes and whose
    /// continuous ones nonlinear nodes. `hypotheses` counts the root's configurations and
    /// `exhausted` is always true. Errors on bad or impossible evidence and on a singular
    /// covariance of a softmax node's hidden parents under some configuration.
    pub fn infer(&self, engine: &Engine, evidence: &ClgEvidence) -> Result<AugmentedPosterior> {
        let split = split_evidence(&self.net, evidence)?;
        let resolved = resolve(&self.linear, &with_nonlinear_evidence(&self.net, &split))?;
        let cards = self.linear.discrete.cardinalities();
        let observed = &resolved.observed;
        let seen = observed_softmax(&self.net, &split.softmax, observed);
        let case = Case { resolved: &resolved, seen: &seen, evidence };
        let base = self.root(engine, &case, None, &[], &[])?;
        let all = base.joint.all_factors(&resolved.factors)?;
        let log_total = sum_product(&all, &[], &cards)?.log_total();
        let no_evidence = evidence.discrete.is_empty() && evidence.soft.is_empty() && evidence.continuous.is_empty();
        let marginals = (0..cards.len())
            .map(|v| Ok(sum_product(&all, &[v], &cards)?.normalized()?.0.values()))
            .collect::<Result<Vec<_>>>()?;
        let nc = self.linear.continuous.len();
        let (mut mean, mut variance) = (vec![0.0; nc], vec![0.0; nc]);
        for x in 0..nc {
            if let Some(value) = observed[x] {
                mean[x] = value;
                continue;
            }
            let extra =
                if base.keep.contains(&x) { None } else { Some(self.root(engine, &case, Some(&base), &[x], &[])?) };
            let root = extra.as_ref().unwrap_or(&base);
            let (k, n) = (root.index(x), root.keep.len());
            let (mut m1, mut m2) = (0.0, 0.0);
            for (t, &w) in root.tracks.iter().zip(&root.weights) {
                let (m, v) = (t.gauss.mean[k], t.gauss.cov[k * n + k].max(0.0));
                m1 += w * m;
                m2 += w * (v + m * m);
            }
            mean[x] = m1;
            variance[x] = (m2 - m1 * m1).max(0.0);
        }
        let softmax_marginals = (0..self.net.softmax.len())
            .map(|i| {
                let node = &self.net.softmax[i];
                if let Some(s) = split.softmax[i] {
                    return Ok((0..node.states.len()).map(|k| if k == s { 1.0 } else { 0.0 }).collect());
                }
                let reduced = reduce(node, observed);
                let hidden = &reduced.hidden;
                let fits = hidden.iter().all(|h| base.keep.contains(h))
                    && node.discrete_parents.iter().all(|d| base.joint.dvars.contains(d));
                let extra = if fits {
                    None
                } else {
                    Some(self.root(engine, &case, Some(&base), hidden, &node.discrete_parents)?)
                };
                let root = extra.as_ref().unwrap_or(&base);
                let local = reduced.localized(|x| root.index(x));
                softmax_marginal(engine, &self.net, i, &local, &root.tracks, &root.weights, &self.rule)
            })
            .collect::<Result<_>>()?;
        Ok(AugmentedPosterior {
            log_prob_evidence: if no_evidence { 0.0 } else { log_total },
            marginals,
            softmax_marginals,
            mean,
            variance,
            hypotheses: base.tracks.len(),
            exhausted: true,
        })
    }

    /// The root of a collect that keeps the hidden parents of the observed softmax nodes `seen`
    /// and `extra_keep`, over at least their discrete parents and `extra_dvars`, with the
    /// softmax factors multiplied in. With `base`, the root of the same case without extras,
    /// the tilts are not integrated again: the kept parents' Gaussian under a configuration
    /// depends only on its restriction to the base root's discrete variables (the collect put
    /// every discrete variable it depends on there), so each configuration takes the base's
    /// tilted Gaussian of the parents and its mass, and the extras follow by regression.
    fn root(
        &self,
        engine: &Engine,
        case: &Case,
        base: Option<&TiltedRoot>,
        extra_keep: &[usize],
        extra_dvars: &[usize],
    ) -> Result<TiltedRoot> {
        let Case { resolved, seen, evidence } = *case;
        let mut keep: Vec<usize> = Vec::new();
        for &x in seen.iter().flat_map(|(_, _, r)| &r.hidden).chain(extra_keep) {
            if !keep.contains(&x) {
                keep.push(x);
            }
        }
        let mut dvars: Vec<usize> = Vec::new();
        for &d in seen.iter().flat_map(|&(i, _, _)| &self.net.softmax[i].discrete_parents).chain(extra_dvars) {
            if !dvars.contains(&d) {
                dvars.push(d);
            }
        }
        let mut joint = self.tree.kept_joint(resolved, &keep, &dvars)?;
        let nd = self.linear.discrete.variables.len();
        let mut tracks: Vec<Track> = std::mem::take(&mut joint.gaussians)
            .into_iter()
            .enumerate()
            .map(|(config, (mean, cov))| {
                let digits = decode(config, &joint.dcards);
                let mut states = vec![0; nd];
                for (&d, &s) in joint.dvars.iter().zip(&digits) {
                    states[d] = s;
                }
                Track { states, log_weight: joint.log_w[config], gauss: Conditioned { mean, cov, log_likelihood: 0.0 } }
            })
            .collect();
        let reusable =
            base.filter(|b| keep.starts_with(&b.keep) && b.joint.dvars.iter().all(|d| joint.dvars.contains(d)));
        match reusable {
            Some(b) => {
                let parents: Vec<usize> = (0..b.keep.len()).collect();
                for t in tracks.iter_mut().filter(|t| t.log_weight > f64::NEG_INFINITY) {
                    let at = b.joint.dvars.iter().zip(&b.joint.dcards).fold(0, |r, (&d, &k)| r * k + t.states[d]);
                    t.log_weight += b.log_z[at];
                    if t.log_weight > f64::NEG_INFINITY && !parents.is_empty() {
                        let tilted = &b.tracks[at].gauss;
                        update(&mut t.gauss, &parents, &tilted.mean, &tilted.cov)?;
                    }
                }
            }
            None => {
                let index = |x: usize| keep.iter().position(|&k| k == x).unwrap_or(0);
                tilt_tracks(engine, &self.net, &mut tracks, seen, index, &self.rule)?;
            }
        }
        // What the softmax factors added to each configuration's log weight (-inf where it was
        // impossible already).
        let log_z: Vec<f64> = joint
            .log_w
            .iter()
            .zip(&tracks)
            .map(|(&w, t)| if w > f64::NEG_INFINITY { t.log_weight - w } else { f64::NEG_INFINITY })
            .collect();
        for (w, t) in joint.log_w.iter_mut().zip(&tracks) {
            *w = t.log_weight;
        }
        let all = joint.all_factors(&resolved.factors)?;
        let posterior = sum_product(&all, &joint.dvars, &self.linear.discrete.cardinalities())?;
        if posterior.log_total() == f64::NEG_INFINITY {
            return Err(invalid(format!(
                "evidence {} is impossible: its probability or density is 0",
                describe(evidence)
            )));
        }
        let weights = posterior.normalized()?.0.values();
        Ok(TiltedRoot { joint, keep, tracks, weights, log_z })
    }
}
