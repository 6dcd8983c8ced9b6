//! Nonlinear CPDs turned into CLG nodes by statistical linear regression under the prior.
//!
//! A nonlinear node `x = f(parents) + noise` is replaced by the linear-Gaussian regression of
//! `x` on its parents that has the same joint first and second moments as the Gaussian
//! approximation of the family: the parents' prior `N(mu, S)` (a mixture over discrete
//! configurations, one Gaussian each) is pushed through `f` by quadrature
//! ([`nonlinear_joint`], not linearisation at the mean), which gives `E[x]`, `Cov(x, P)` and
//! `Var(x)`; then `x | P ~ N(a + B P, s)` with `B = Cov(x, P) S^-1`, `a = E[x] - B mu` and
//! `s = Var(x) - B Cov(P, x)`. That is what an unscented or cubature filter does, with the
//! prior in place of a predicted state.
//!
//! The parents' prior depends on the discrete variables of the potential that holds them in
//! the strong junction tree (their ancestors' discrete parents), so the new node takes those as
//! discrete parents, besides its own: one regression per configuration. Nodes are linearised in
//! topological order, each on a network where its nonlinear ancestors already are CLG nodes,
//! so chains of nonlinear nodes work (each approximated on the approximation of its parents),
//! and so do linear children of nonlinear nodes. What comes
//! out is a plain CLG network: the strong junction tree, the hypothesis enumeration and every
//! kind of evidence then apply as they are, and with a single nonlinear family the moments are
//! those of the family's Gaussian approximation conditioned on the evidence.
//!
//! The prior is the right place to linearise where the evidence says little about the parents;
//! where it pins them down (a nonlinear sensor that is read), a regression fitted over the whole
//! prior is poor near the posterior. [`crate::pgm::AugmentedJunctionTree::relinearize`] fits it
//! again under the parents' posterior, iterated, which is what an iterated posterior
//! linearisation filter does; `regression` serves both.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

use crate::pgm::infer::strong_junction_tree::{ClgJunctionTree, resolve};
use crate::pgm::model::augmented::{AugmentedClg, NonlinearCpd, NonlinearNode};
use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian};
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::factor::decode;
use crate::quadrature::{Gaussian, Rule, nonlinear_joint};
use crate::runtime::{Result, invalid};

/// The CLG network of `net`'s linear nodes followed by its nonlinear nodes as linear-Gaussian
/// ones (continuous node `nc + i` is nonlinear node `i`, the numbering of
/// [`crate::pgm::SoftmaxNode::continuous_parents`]), linearised with `rule`. Errors on an invalid
/// network, a nonlinear node whose parents' prior covariance is singular under some
/// configuration, and an `f` that is not finite at a quadrature point.
pub fn linearize(net: &AugmentedClg, rule: &Rule) -> Result<ClgNet> {
    net.validate()?;
    // Nonlinear nodes stand in the skeleton with a placeholder regression until their turn;
    // in topological order, each one's ancestors are already linearised, and the
    // placeholders are not among them.
    let mut clg = net.skeleton();
    let nc = net.clg.continuous.len();
    let cards = clg.discrete.cardinalities();
    for j in clg.continuous_topological_order()?.into_iter().filter(|&j| j >= nc) {
        let node = &net.nonlinear[j - nc];
        let parents = &node.continuous_parents;
        let (discrete_parents, table) = if parents.is_empty() {
            let table =
                node.table.iter().map(|c| regression(node, c, rule, &[], &[], &[])).collect::<Result<Vec<_>>>()?;
            (node.discrete_parents.clone(), table)
        } else {
            let tree = ClgJunctionTree::build(&clg)?;
            let root = tree.kept_joint(&resolve(&clg, &ClgEvidence::default())?, parents, &node.discrete_parents)?;
            let table = root
                .gaussians
                .iter()
                .enumerate()
                .map(|(config, (mean, cov))| {
                    let digits = decode(config, &root.dcards);
                    let at = |d: usize| root.dvars.iter().position(|&v| v == d).map_or(0, |i| digits[i]);
                    let row = node.discrete_parents.iter().fold(0, |r, &d| r * cards[d] + at(d));
                    regression(node, &node.table[row], rule, &vec![None; parents.len()], mean, cov)
                })
                .collect::<Result<Vec<_>>>()?;
            (root.dvars, table)
        };
        clg.continuous[j] =
            ContinuousNode { name: node.name.clone(), discrete_parents, continuous_parents: parents.clone(), table };
    }
    clg.validate()?;
    Ok(clg)
}

/// The regression of `cpd`'s output on the node's parents, of which those with a value in
/// `fixed` (one entry per parent) are held there and the others are `N(mean, cov)`: the fixed
/// ones get coefficient 0 and enter the intercept through `f`.
pub(crate) fn regression(
    node: &NonlinearNode,
    cpd: &NonlinearCpd,
    rule: &Rule,
    fixed: &[Option<f64>],
    mean: &[f64],
    cov: &[f64],
) -> Result<LinearGaussian> {
    let what = |e: String| invalid(format!("nonlinear node {}: {e}", node.name));
    let hidden: Vec<usize> = (0..fixed.len()).filter(|&a| fixed[a].is_none()).collect();
    let p = hidden.len();
    if p != mean.len() || p * p != cov.len() {
        return Err(what(format!("{} moments for {p} free parents", mean.len())));
    }
    let mut full: Vec<f64> = fixed.iter().map(|v| v.unwrap_or(0.0)).collect();
    if p == 0 {
        let intercept = cpd.f.eval(&full);
        if !intercept.is_finite() {
            return Err(what(format!("f({full:?}) = {intercept} is not finite")));
        }
        return Ok(LinearGaussian { intercept, coefficients: vec![0.0; fixed.len()], variance: cpd.variance });
    }
    let g = Gaussian::new(mean.to_vec(), cov).map_err(|e| what(format!("its parents' distribution: {e}")))?;
    let eval = |x: &[f64], y: &mut [f64]| {
        let mut at = full.clone();
        for (&a, &v) in hidden.iter().zip(x) {
            at[a] = v;
        }
        y[0] = cpd.f.eval(&at);
    };
    let joint = nonlinear_joint(&g, rule, 1, eval, &[cpd.variance]).map_err(|e| what(e.to_string()))?;
    let n = p + 1;
    let across = Mat::<f64>::from_fn(p, 1, |a, _| joint.cov[p * n + a]);
    let llt = Mat::<f64>::from_fn(p, p, |a, b| cov[a * p + b])
        .llt(Side::Lower)
        .map_err(|e| what(format!("its parents' covariance is singular ({e:?})")))?;
    let b = llt.solve(&across);
    full.iter_mut().for_each(|c| *c = 0.0);
    for (k, &a) in hidden.iter().enumerate() {
        full[a] = b[(k, 0)];
    }
    let intercept = joint.mean[p] - (0..p).map(|k| b[(k, 0)] * mean[k]).sum::<f64>();
    let explained: f64 = (0..p).map(|k| b[(k, 0)] * across[(k, 0)]).sum();
    Ok(LinearGaussian { intercept, coefficients: full, variance: (joint.cov[p * n + p] - explained).max(0.0) })
}
