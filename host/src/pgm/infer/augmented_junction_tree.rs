//! Augmented CLG inference inside the strong junction tree (Lerner, Segal & Koller, UAI 2001).
//!
//! The network is first made a plain CLG network: nonlinear nodes by [`linearize`] (under their
//! parents' prior, or, with [`AugmentedJunctionTree::relinearize`], again and again under their
//! posterior given each query's evidence), softmax
//! nodes stay out of the tree's compilation (they have no children, and an unobserved one is
//! barren). An observed softmax node is a factor `P(s | x, d)` over its hidden continuous
//! parents `x` and its discrete parents `d`. A collect towards the strong root that keeps the
//! hidden parents of every observed softmax node (eliminating all other continuous variables
//! and entering every continuous evidence first) leaves a root potential holding, for each
//! configuration of its discrete variables, a weight and the Gaussian of those parents given
//! the configuration and the continuous evidence (`ClgJunctionTree::kept_joint`). There the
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
//! hypotheses of [`crate::pgm::infer::augmented::infer`].

use crate::pgm::infer::augmented::{
    AugmentedPosterior, Reduced, Track, observed_softmax, reduce, softmax_marginal, split_evidence, tilt_tracks,
    update, with_nonlinear_evidence,
};

use crate::pgm::infer::enumerate::Conditioned;
use crate::pgm::infer::linearize::{linearize, regression};
use crate::pgm::infer::strong_junction_tree::{ClgJunctionTree, KeptJoint, Resolved, describe, resolve, sum_product};
use crate::pgm::model::augmented::AugmentedClg;
use crate::pgm::model::clg::ClgNet;
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::factor::{decode, row_of};
use crate::quadrature::Rule;
use crate::runtime::{Engine, Result, invalid, limits};

/// A compiled augmented network: its [`linearize`]d CLG part and that part's strong junction
/// tree, with the quadrature rule for the softmax and nonlinear factors.
#[derive(Clone, Debug)]
pub struct AugmentedJunctionTree {
    net: AugmentedClg,
    compiled: Compiled,
    rule: Rule,
    relinearize: usize,
}

/// A linearised network and its strong junction tree.
#[derive(Clone, Debug)]
struct Compiled {
    linear: ClgNet,
    tree: ClgJunctionTree,
}

impl Compiled {
    fn new(linear: ClgNet) -> Result<Compiled> {
        let tree = ClgJunctionTree::build(&linear)?;
        Ok(Compiled { linear, tree })
    }
}

/// One evidence case, resolved against the linearised network.
struct Case<'a> {
    compiled: &'a Compiled,
    resolved: Resolved,
    /// Each softmax node's observed state.
    classes: Vec<Option<usize>>,
    /// The observed softmax nodes: index, class and CPD over the hidden parents.
    seen: Vec<(usize, usize, Reduced)>,
    evidence: &'a ClgEvidence,
}

impl<'a> Case<'a> {
    /// `evidence` sorted for `net` and resolved against its linearisation `compiled`.
    fn new(net: &AugmentedClg, compiled: &'a Compiled, evidence: &'a ClgEvidence) -> Result<Case<'a>> {
        let split = split_evidence(net, evidence)?;
        let resolved = resolve(&compiled.linear, &with_nonlinear_evidence(net, &split))?;
        let seen = observed_softmax(net, &split.softmax, &resolved.observed);
        Ok(Case { compiled, resolved, classes: split.softmax, seen, evidence })
    }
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
        let compiled = Compiled::new(linearize(net, rule)?)?;
        Ok(AugmentedJunctionTree { net: net.clone(), compiled, rule: *rule, relinearize: 0 })
    }

    /// Re-linearises every nonlinear node `iterations` times per query, each time under its
    /// parents' posterior given the query's evidence (softmax evidence included) instead of
    /// their prior, as an iterated posterior linearisation filter does: the linear model is
    /// then accurate where the evidence puts the parents, at the cost of a recompilation per
    /// iteration. 0, the default, keeps the prior linearisation of [`Self::build`].
    pub fn relinearize(mut self, iterations: usize) -> AugmentedJunctionTree {
        self.relinearize = iterations;
        self
    }

    pub fn network(&self) -> &AugmentedClg {
        &self.net
    }

    /// The CLG network inference runs on: the linear nodes, then the nonlinear ones linearised.
    pub fn linearized(&self) -> &ClgNet {
        &self.compiled.linear
    }

    /// The strong junction tree of [`Self::linearized`].
    pub fn tree(&self) -> &ClgJunctionTree {
        &self.compiled.tree
    }

    /// The posterior given `evidence`, whose discrete entries may name softmax nodes and whose
    /// continuous ones nonlinear nodes. `hypotheses` counts the root's configurations and
    /// `exhausted` is always true. Errors on bad or impossible evidence and on a singular
    /// covariance of a softmax node's hidden parents under some configuration.
    pub fn infer(&self, engine: &Engine, evidence: &ClgEvidence) -> Result<AugmentedPosterior> {
        limits::ITERATIONS.check_usize(self.relinearize, "relinearisation")?;
        if self.relinearize == 0 || self.net.nonlinear.is_empty() {
            return self.infer_on(&self.compiled, engine, evidence);
        }
        let mut compiled = self.relinearized(&self.compiled, engine, evidence)?;
        for _ in 1..self.relinearize {
            compiled = self.relinearized(&compiled, engine, evidence)?;
        }
        self.infer_on(&compiled, engine, evidence)
    }

    /// [`Self::infer`] on one linearisation.
    fn infer_on(&self, compiled: &Compiled, engine: &Engine, evidence: &ClgEvidence) -> Result<AugmentedPosterior> {
        let case = Case::new(&self.net, compiled, evidence)?;
        let (resolved, cards) = (&case.resolved, compiled.linear.discrete.cardinalities());
        let observed = &resolved.observed;
        let base = self.root(engine, &case, None, &[], &[])?;
        let all = base.joint.all_factors(&resolved.factors)?;
        let log_total = sum_product(&all, &[], &cards)?.log_total() + base.joint.log_scale;
        let no_evidence = evidence.discrete.is_empty() && evidence.soft.is_empty() && evidence.continuous.is_empty();
        let marginals = (0..cards.len())
            .map(|v| Ok(sum_product(&all, &[v], &cards)?.factor.normalized()?.0.values()))
            .collect::<Result<Vec<_>>>()?;
        let nc = compiled.linear.continuous.len();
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
                if let Some(s) = case.classes[i] {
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
        let Case { compiled, resolved, seen, evidence, .. } = case;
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
        let mut joint = compiled.tree.kept_joint(resolved, &keep, &dvars)?;
        let nd = compiled.linear.discrete.variables.len();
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
        let posterior = sum_product(&all, &joint.dvars, &compiled.linear.discrete.cardinalities())?;
        if posterior.log_total() == f64::NEG_INFINITY {
            return Err(invalid(format!(
                "evidence {} is impossible: its probability or density is 0",
                describe(evidence)
            )));
        }
        let weights = posterior.factor.normalized()?.0.values();
        Ok(TiltedRoot { joint, keep, tracks, weights, log_z })
    }

    /// `compiled` with each nonlinear node linearised again under its parents' posterior given
    /// `evidence` (under `compiled`): for each configuration of the node's discrete parents in
    /// the linearised network, the mixture of the root's tilted Gaussians of the hidden parents
    /// collapsed to its mean and covariance; observed parents stay at their values.
    /// Configurations the evidence rules out keep their linearisation.
    fn relinearized(&self, compiled: &Compiled, engine: &Engine, evidence: &ClgEvidence) -> Result<Compiled> {
        let case = Case::new(&self.net, compiled, evidence)?;
        let resolved = &case.resolved;
        let base = self.root(engine, &case, None, &[], &[])?;
        let cards = compiled.linear.discrete.cardinalities();
        let nc = self.net.clg.continuous.len();
        let mut linear = compiled.linear.clone();
        for (i, node) in self.net.nonlinear.iter().enumerate() {
            let lin = &compiled.linear.continuous[nc + i];
            let fixed: Vec<Option<f64>> = node.continuous_parents.iter().map(|&p| resolved.observed[p]).collect();
            let hidden: Vec<usize> =
                node.continuous_parents.iter().copied().filter(|&p| resolved.observed[p].is_none()).collect();
            let root = self.root(engine, &case, Some(&base), &hidden, &lin.discrete_parents)?;
            let h = hidden.len();
            let at: Vec<usize> = hidden.iter().map(|&p| root.index(p)).collect();
            let n = root.keep.len();
            // Per configuration: total weight, first and second moments.
            let mut sums = vec![(0.0, vec![0.0; h], vec![0.0; h * h]); lin.table.len()];
            for (t, &w) in root.tracks.iter().zip(&root.weights).filter(|&(_, &w)| w > 0.0) {
                let (total, first, second) = &mut sums[row_of(&lin.discrete_parents, &cards, &t.states)];
                *total += w;
                for a in 0..h {
                    let ma = t.gauss.mean[at[a]];
                    first[a] += w * ma;
                    for b in 0..h {
                        second[a * h + b] += w * (t.gauss.cov[at[a] * n + at[b]] + ma * t.gauss.mean[at[b]]);
                    }
                }
            }
            let lin_cards: Vec<usize> = lin.discrete_parents.iter().map(|&d| cards[d]).collect();
            for (row, (total, first, second)) in sums.into_iter().enumerate() {
                if total <= 0.0 {
                    continue;
                }
                let mean: Vec<f64> = first.iter().map(|m| m / total).collect();
                let cov: Vec<f64> = (0..h * h).map(|k| second[k] / total - mean[k / h] * mean[k % h]).collect();
                let mut states = vec![0; cards.len()];
                for (&d, s) in lin.discrete_parents.iter().zip(decode(row, &lin_cards)) {
                    states[d] = s;
                }
                let cpd = &node.table[row_of(&node.discrete_parents, &cards, &states)];
                linear.continuous[nc + i].table[row] = regression(node, cpd, &self.rule, &fixed, &mean, &cov)?;
            }
        }
        Compiled::new(linear)
    }
}
