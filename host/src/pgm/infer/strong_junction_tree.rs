//! Exact inference in CLG networks on a strong junction tree, after Lauritzen & Jensen (2001),
//! "Stable local computation with conditional Gaussian distributions" (Statistics and
//! Computing 11:191-203).
//!
//! **Compilation** ([`ClgJunctionTree::build`]) moralises the network and triangulates it with
//! a *strong* elimination order: every continuous variable is eliminated before any discrete
//! one (min-fill within each group). The elimination cliques `{v} ∪ neighbours(v)`, each joined
//! to the clique of the first of its neighbours to be eliminated, form a junction tree whose
//! root (the last clique) is a strong root: towards the root every separator is either purely
//! discrete or the clique beyond it adds only continuous variables, which is what makes
//! marginalising towards the root exact (a continuous variable is never summed over a discrete
//! one, which would collapse a mixture to a single Gaussian).
//!
//! **Potentials** are Lauritzen-Jensen CG regressions: for each joint state of the potential's
//! discrete variables, a log weight and a chain of univariate regressions
//! `h_k | tail, h_1..h_{k-1} ~ N(a + b · (tail, h_<k), s)` (the "lpotentials"), never a
//! covariance or precision matrix. Variances may be 0 (deterministic nodes such as
//! healthcare's `D | H=none`): no operation inverts a matrix, and the only division is by a
//! variance that is tested for 0 first. The chain is kept in the network's topological order,
//! so every head regresses on variables before it and the product of two potentials is always a
//! valid chain (a merge by rank).
//!
//! **Collect** is variable elimination in the strong order, the messages of the tree towards
//! its strong root: eliminating a continuous `v` multiplies the potentials that mention it and
//! moves `v` to the end of the chain by *exchanges* (Shachter-Kenley arc reversals, exact and
//! division-safe), where it is dropped. Continuous **evidence** is entered by the *push*
//! operation: an observed variable is not eliminated at its place in the order but kept (pushed
//! towards the strong root) until every unobserved continuous variable is gone; then, taken in
//! topological order, each observed variable heads a regression with no continuous tail, whose
//! Gaussian density of the observed value goes into the discrete weights, and the value is
//! substituted into every regression that has it as a regressor. This is LJ's push with its
//! cliques enlarged along the whole path to the continuous boundary rather than just as far as
//! needed: equally exact, sometimes larger. What is left is discrete factors, summed exactly.
//!
//! **Continuous marginals** are exact mixtures: for each unobserved continuous variable `X` a
//! separate collect keeps `X` too, so the clique where it ends holds `p(x | d, e)` for each
//! state `d` of its discrete variables, weighted by `P(d | e)`. That is one collect per
//! continuous variable instead of LJ's single distribute pass: the cost grows with the number of
//! continuous variables, which is small in the networks this serves, and one code path (collect)
//! is easier to trust than two. The exception is a continuous component (continuous variables
//! joined by continuous parent links) without discrete parents or deterministic nodes, such as
//! a linear-Gaussian chain: it is independent of everything else and its posterior a single
//! Gaussian, so all of its marginals come from one sparse elimination in information form and
//! one pass back, in time linear on a chain rather than a collect per variable.
//!
//! A collect finds the potentials that mention a variable through an index, so each
//! elimination costs its own potentials; the strong order comes from the shared sparse
//! triangulation ([`crate::pgm::infer::triangulation`]).

use crate::pgm::model::factor::decode;
use std::collections::BTreeSet;

use crate::pgm::infer::elimination::{eliminate_each, sum_out_product};
use crate::pgm::infer::triangulation::{Heuristic, greedy};
use crate::pgm::model::clg::{ClgNet, chain_joint};
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::factor::Factor;
use crate::runtime::{Result, invalid};

/// The most floating-point numbers one CG potential may hold before inference refuses.
pub const MAX_POTENTIAL_SIZE: usize = 1 << 26;

/// One Gaussian component of a continuous posterior: `(weight, mean, variance)`.
pub type Component = (f64, f64, f64);

/// The exact posterior of one evidence case.
#[derive(Clone, Debug, PartialEq)]
pub struct ClgPosterior {
    /// Natural log of the probability of the discrete evidence times the density of the
    /// continuous evidence (both summed over everything unobserved); exactly 0 without evidence.
    pub log_prob_evidence: f64,
    /// `marginals[v][s] = P(discrete variable v = s | evidence)`, in the network's order.
    pub marginals: Vec<Vec<f64>>,
    /// Posterior mean of each continuous variable (its value when observed).
    pub mean: Vec<f64>,
    /// Posterior variance of each continuous variable, of the whole mixture (0 when observed).
    pub variance: Vec<f64>,
    /// Each continuous variable's posterior as a mixture; components of weight 0 are dropped.
    pub mixtures: Vec<Vec<Component>>,
}

impl ClgPosterior {
    /// The posterior of continuous variable `v` as `(weight, mean, variance)` components.
    pub fn mixture(&self, v: usize) -> &[Component] {
        self.mixtures.get(v).map_or(&[], Vec::as_slice)
    }
}

/// A compiled CLG network: its strong elimination order and strong junction tree.
#[derive(Clone, Debug)]
pub struct ClgJunctionTree {
    net: ClgNet,
    /// Topological rank of each continuous variable.
    rank: Vec<usize>,
    /// Variables as global ids: discrete `i` is `i`, continuous `j` is `nd + j`.
    order: Vec<usize>,
    cliques: Vec<Vec<usize>>,
    parent: Vec<Option<usize>>,
    /// Per continuous variable, whether its continuous component (the continuous variables
    /// joined by continuous parent links) has no discrete parent and no deterministic node:
    /// such a component is independent of the rest and its posterior Gaussian, found for all of
    /// its variables at once by [`gaussian_posteriors`].
    gaussian: Vec<bool>,
}

impl ClgJunctionTree {
    /// Compiles `net` (see the module documentation). Errors on a network that fails
    /// [`ClgNet::validate`].
    pub fn build(net: &ClgNet) -> Result<ClgJunctionTree> {
        net.validate()?;
        let nd = net.discrete.variables.len();
        let nc = net.continuous.len();
        let n = nd + nc;
        let topo = net.continuous_topological_order()?;
        let mut rank = vec![0; nc];
        for (r, &c) in topo.iter().enumerate() {
            rank[c] = r;
        }
        let mut families: Vec<Vec<usize>> =
            net.discrete.cpts.iter().map(|cpt| cpt.parents.iter().copied().chain([cpt.child]).collect()).collect();
        for (j, c) in net.continuous.iter().enumerate() {
            let f = c.discrete_parents.iter().copied().chain(c.continuous_parents.iter().map(|&p| nd + p));
            families.push(f.chain([nd + j]).collect());
        }
        // Min-fill, continuous variables first; every variable counts as binary, so that ties go
        // to the fewest neighbours, then to the lower id.
        let continuous: Vec<u32> = (0..n).map(|v| u32::from(v < nd)).collect();
        let all: Vec<usize> = (0..n).collect();
        let eliminated =
            greedy(families.iter().map(Vec::as_slice), &all, &vec![2; n], Heuristic::MinFill, Some(&continuous));
        let mut order = Vec::with_capacity(n);
        let mut cliques = Vec::with_capacity(n);
        for (v, mut clique) in eliminated {
            order.push(v);
            clique.push(v);
            clique.sort_unstable();
            cliques.push(clique);
        }
        let position: Vec<usize> = {
            let mut p = vec![0; n];
            for (i, &v) in order.iter().enumerate() {
                p[v] = i;
            }
            p
        };
        let parent = order
            .iter()
            .zip(&cliques)
            .map(|(&v, c)| c.iter().filter(|&&u| u != v).map(|&u| position[u]).min())
            .collect();
        let gaussian = gaussian_components(net);
        Ok(ClgJunctionTree { net: net.clone(), rank, order, cliques, parent, gaussian })
    }

    pub fn network(&self) -> &ClgNet {
        &self.net
    }

    /// The strong elimination order as global ids: discrete variable `i` is `i`, continuous
    /// variable `j` is `discrete.len() + j`. Every continuous id comes before every discrete one.
    pub fn elimination_order(&self) -> &[usize] {
        &self.order
    }

    /// The elimination clique of each variable of [`Self::elimination_order`], in that order
    /// (global ids, ascending); not all maximal.
    pub fn cliques(&self) -> &[Vec<usize>] {
        &self.cliques
    }

    /// `clique_parents()[i]`: clique `i`'s neighbour towards the strong root, `None` for a root
    /// (one per connected piece of the network; the last clique is the strong root).
    pub fn clique_parents(&self) -> &[Option<usize>] {
        &self.parent
    }

    /// Exact posterior marginals and `log P(evidence)`. Errors on unknown names or states, a
    /// variable given two different values, a soft likelihood of the wrong length or with
    /// negative or non-finite entries, a non-finite observed value, evidence of probability or
    /// density 0, and evidence on a variable that is deterministic (variance 0) given the rest
    /// of the evidence, whose density is infinite.
    pub fn infer(&self, evidence: &ClgEvidence) -> Result<ClgPosterior> {
        let net = &self.net;
        let nd = net.discrete.variables.len();
        let nc = net.continuous.len();
        let cards = net.discrete.cardinalities();
        let resolved = resolve(&self.net, evidence)?;
        let (base, _) = self.collect(&resolved.hard, &resolved.observed, &[], &[])?;
        let mut all: Vec<Factor> = resolved.factors.clone();
        all.extend(base);
        let log_total = sum_product(&all, &[], &cards)?.log_total();
        if log_total == f64::NEG_INFINITY {
            return Err(invalid(format!(
                "evidence {} is impossible: its probability or density is 0",
                describe(evidence)
            )));
        }
        let no_evidence = evidence.discrete.is_empty() && evidence.soft.is_empty() && evidence.continuous.is_empty();
        let log_prob_evidence = if no_evidence { 0.0 } else { log_total };
        let marginals = (0..nd)
            .map(|v| Ok(sum_product(&all, &[v], &cards)?.factor.normalized()?.0.values()))
            .collect::<Result<Vec<_>>>()?;

        let mut mixtures = Vec::with_capacity(nc);
        let gaussian = gaussian_posteriors(net, &self.gaussian, &resolved.observed);
        for x in 0..nc {
            if let Some(value) = resolved.observed[x] {
                mixtures.push(vec![(1.0, value, 0.0)]);
                continue;
            }
            if let Some((mean, variance)) = gaussian.as_ref().and_then(|g| g[x]) {
                mixtures.push(vec![(1.0, mean, variance)]);
                continue;
            }
            // Else a collect of its own, which keeps x.
            let kept = self.kept_joint(&resolved, &[x], &[])?;
            let joint = kept.posterior(&resolved.factors, &cards)?;
            let mixture = joint
                .iter()
                .zip(&kept.gaussians)
                .filter(|(w, _)| **w > 0.0)
                .map(|(&w, (mean, cov))| (w, mean[0], cov[0]))
                .collect();
            mixtures.push(mixture);
        }
        let (mean, variance) = mixtures
            .iter()
            .map(|m| {
                let mean: f64 = m.iter().map(|(w, mu, _)| w * mu).sum();
                let var: f64 = m.iter().map(|(w, mu, s)| w * (s + (mu - mean) * (mu - mean))).sum();
                (mean, var)
            })
            .unzip();
        Ok(ClgPosterior { log_prob_evidence, marginals, mean, variance, mixtures })
    }

    /// The posterior of the continuous variable `name` as a mixture of Gaussians (this runs the
    /// whole of [`Self::infer`]; keep its result to read several).
    pub fn mixture(&self, evidence: &ClgEvidence, name: &str) -> Result<Vec<Component>> {
        let x = self
            .net
            .continuous_index(name)
            .ok_or_else(|| invalid(format!("the network has no continuous variable {name}")))?;
        Ok(self.infer(evidence)?.mixtures.swap_remove(x))
    }

    /// The joint of the unobserved continuous variables `keep` given the evidence, as a mixture
    /// over the discrete variables of the potential that ends up holding them (the strong
    /// root of a collect that eliminates everything else): for each of its configurations a
    /// log weight and a Gaussian over `keep` (in that order). The potential ranges over `dvars`
    /// too, so that a factor over those and `keep` can be multiplied in afterwards; that is how
    /// the softmax factors of [`crate::pgm::infer::augmented_junction_tree`] enter the tree. The discrete
    /// factors the collect leaves elsewhere come with it, to be summed with the CPTs.
    pub(crate) fn kept_joint(&self, resolved: &Resolved, keep: &[usize], dvars: &[usize]) -> Result<KeptJoint> {
        let net = &self.net;
        if let Some(&x) = keep.iter().find(|&&x| resolved.observed.get(x).is_none_or(|o| o.is_some())) {
            return Err(invalid(format!("CLG inference: continuous variable {x} is observed or out of range")));
        }
        let (factors, pot) = self.collect(&resolved.hard, &resolved.observed, keep, dvars)?;
        // Nothing to keep and no discrete variables asked for: a root of weight 1.
        let pot = pot.unwrap_or_else(|| CgPot::constant(&[], &[]));
        let at: Vec<usize> = pot
            .heads
            .iter()
            .map(|h| keep.iter().position(|k| k == h))
            .collect::<Option<_>>()
            .ok_or_else(|| invalid("CLG inference: the root potential heads a variable it should not"))?;
        let from: Vec<Option<usize>> = pot.cvars.iter().map(|v| pot.heads.iter().position(|h| h == v)).collect();
        let gaussians = pot
            .regs
            .iter()
            .map(|regs| {
                // Head i regresses on the heads before it (and nothing else, after the push).
                let mut coefs: Vec<Vec<(usize, f64)>> = Vec::with_capacity(regs.len());
                for (i, r) in regs.iter().enumerate() {
                    let mut b = vec![0.0; i];
                    for (c, &coef) in r.coef.iter().enumerate() {
                        match from[c] {
                            Some(j) if j < i => b[j] += coef,
                            _ if coef == 0.0 => {}
                            _ => {
                                let name = &net.continuous[pot.cvars[c]].name;
                                return Err(invalid(format!(
                                    "CLG inference: the root chain still regresses on {name}"
                                )));
                            }
                        }
                    }
                    coefs.push(b.iter().enumerate().map(|(j, &bj)| (at[j], bj)).collect());
                }
                let links = regs
                    .iter()
                    .zip(&coefs)
                    .enumerate()
                    .map(|(i, (r, b))| (at[i], r.intercept, b.iter().copied(), r.variance));
                Ok(chain_joint(keep.len(), links))
            })
            .collect::<Result<_>>()?;
        // Weights relative to the largest, so that the softmax tilts and the CPTs added to them
        // later are not rounded away beside a huge log density.
        let mut log_w = pot.log_w;
        let log_scale = log_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if log_scale > f64::NEG_INFINITY {
            log_w.iter_mut().for_each(|w| *w -= log_scale);
        }
        Ok(KeptJoint { factors, dvars: pot.dvars, dcards: pot.dcards, log_w, log_scale, gaussians })
    }

    /// One collect pass: eliminates every unobserved continuous variable but `keep`, enters the
    /// continuous evidence, and returns the discrete factors left and, with `keep` or `dvars`,
    /// the potential that holds them (over `keep` as heads without continuous regressors, in
    /// that order, and at least the discrete variables `dvars`). Continuous variables that are
    /// neither kept, observed nor ancestors of one are barren (their densities integrate to 1)
    /// and stay out of it.
    fn collect(
        &self,
        hard: &[Option<usize>],
        observed: &[Option<f64>],
        keep: &[usize],
        dvars: &[usize],
    ) -> Result<(Vec<Factor>, Option<CgPot>)> {
        let net = &self.net;
        let nd = net.discrete.variables.len();
        let cards = net.discrete.cardinalities();
        let rank = &self.rank;
        let mut needed: Vec<bool> =
            (0..net.continuous.len()).map(|j| observed[j].is_some() || keep.contains(&j)).collect();
        let mut stack: Vec<usize> = (0..needed.len()).filter(|&j| needed[j]).collect();
        while let Some(j) = stack.pop() {
            for &p in &net.continuous[j].continuous_parents {
                if !needed[p] {
                    needed[p] = true;
                    stack.push(p);
                }
            }
        }
        let initial = net
            .continuous
            .iter()
            .enumerate()
            .filter(|&(j, _)| needed[j])
            .map(|(j, node)| {
                let dcards: Vec<usize> = node.discrete_parents.iter().map(|&d| cards[d]).collect();
                let mut cvars = node.continuous_parents.clone();
                cvars.push(j);
                let mut log_w = Vec::with_capacity(node.table.len());
                let mut regs = Vec::with_capacity(node.table.len());
                for (config, lg) in node.table.iter().enumerate() {
                    let digits = decode(config, &dcards);
                    let consistent =
                        node.discrete_parents.iter().zip(&digits).all(|(&d, &s)| hard[d].is_none_or(|h| h == s));
                    log_w.push(if consistent { 0.0 } else { f64::NEG_INFINITY });
                    let mut coef = lg.coefficients.clone();
                    coef.push(0.0);
                    regs.push(vec![Reg { intercept: lg.intercept, coef, variance: lg.variance }]);
                }
                CgPot { dvars: node.discrete_parents.clone(), dcards, cvars, heads: vec![j], log_w, regs }
            })
            .collect::<Vec<_>>();
        let mut pots = Pots::new(net.continuous.len());
        for p in initial {
            pots.push(p);
        }

        // Unobserved continuous variables, in the strong order.
        for &g in &self.order {
            if g < nd {
                continue;
            }
            let v = g - nd;
            if !needed[v] || observed[v].is_some() || keep.contains(&v) {
                continue;
            }
            let mut p = pots.gather(&[v], rank)?;
            p.move_to_end(v)?;
            p.drop_last_head();
            pots.push(p);
        }
        let mut kept = None;
        if !keep.is_empty() || !dvars.is_empty() {
            let mut p = pots.gather(keep, rank)?;
            let missing: Vec<usize> = dvars.iter().copied().filter(|d| !p.dvars.contains(d)).collect();
            if !missing.is_empty() {
                p = p.product(&CgPot::constant(&missing, &cards), rank)?;
            }
            for &x in keep {
                p.move_to_end(x)?;
            }
            kept = Some(pots.push(p));
        }

        // Push: observed variables in topological order, each now a regression without tail.
        let mut seen: Vec<usize> = (0..net.continuous.len()).filter(|&y| observed[y].is_some()).collect();
        seen.sort_by_key(|&y| rank[y]);
        for y in seen {
            let value = observed[y].unwrap_or(0.0);
            let name = &net.continuous[y].name;
            let p = pots
                .holding(&[y])
                .into_iter()
                .find(|&i| pots.get(i).heads.contains(&y))
                .map(|i| pots.get_mut(i))
                .ok_or_else(|| invalid(format!("CLG inference: no potential holds {name}")))?;
            if p.heads[0] != y {
                return Err(invalid(format!("CLG inference: {name} is not first in its chain when observed")));
            }
            for (w, regs) in p.log_w.iter_mut().zip(&mut p.regs) {
                let r = regs.remove(0);
                if r.coef.iter().any(|&b| b != 0.0) {
                    return Err(invalid(format!(
                        "CLG inference: {name} still has continuous regressors when observed"
                    )));
                }
                if *w == f64::NEG_INFINITY {
                    continue;
                }
                if r.variance == 0.0 {
                    if value == r.intercept {
                        return Err(invalid(format!(
                            "evidence {name}={value}: {name} is deterministic given the rest of the evidence \
                             (variance 0), so its density there is infinite"
                        )));
                    }
                    *w = f64::NEG_INFINITY;
                } else {
                    let z = value - r.intercept;
                    *w += -0.5 * (z * z / r.variance + (2.0 * std::f64::consts::PI * r.variance).ln());
                }
            }
            p.heads.remove(0);
            for i in pots.holding(&[y]) {
                pots.get_mut(i).substitute(y, value);
            }
        }
        let mut factors = Vec::new();
        let mut kept_pot = None;
        for (i, p) in pots.into_live() {
            if Some(i) == kept {
                kept_pot = Some(p);
            } else {
                if !p.heads.is_empty() {
                    return Err(invalid("CLG inference: a continuous variable was left uneliminated"));
                }
                factors.push(Factor::new(p.dvars, p.dcards, p.log_w)?);
            }
        }
        Ok((factors, kept_pot))
    }
}

/// [`ClgJunctionTree::gaussian`] for `net`.
fn gaussian_components(net: &ClgNet) -> Vec<bool> {
    let nc = net.continuous.len();
    let mut root: Vec<usize> = (0..nc).collect();
    fn find(root: &mut [usize], mut x: usize) -> usize {
        while root[x] != x {
            root[x] = root[root[x]];
            x = root[x];
        }
        x
    }
    for (j, node) in net.continuous.iter().enumerate() {
        for &p in &node.continuous_parents {
            let (a, b) = (find(&mut root, j), find(&mut root, p));
            root[a.max(b)] = a.min(b);
        }
    }
    let mut pure = vec![true; nc];
    for (j, node) in net.continuous.iter().enumerate() {
        let linear_gaussian = node.discrete_parents.is_empty() && node.table.iter().all(|lg| lg.variance > 0.0);
        if !linear_gaussian {
            let r = find(&mut root, j);
            pure[r] = false;
        }
    }
    (0..nc).map(|j| pure[find(&mut root, j)]).collect()
}

/// The posterior `(mean, variance)` of every unobserved variable of the components marked in
/// `gaussian`, given the `observed` values: the joint of those variables in information form
/// (a precision matrix `J` and a vector `h`, one term per node's regression), eliminated in a
/// min-fill order with scalar pivots (a sparse Cholesky factorisation, as a Kalman filter runs
/// along a chain) and then read back in reverse order, each variable's mean and covariances
/// with its later neighbours from theirs (as a smoother does). Time and memory grow with the
/// cliques of the order, linearly on a chain or tree. `None` when a pivot is not positive, which
/// the variances' all being positive rules out short of rounding: then the caller's collect.
fn gaussian_posteriors(net: &ClgNet, gaussian: &[bool], observed: &[Option<f64>]) -> Option<Vec<Option<(f64, f64)>>> {
    let nc = net.continuous.len();
    let mut local = vec![usize::MAX; nc];
    let mut vars = Vec::new();
    for x in (0..nc).filter(|&x| gaussian[x] && observed[x].is_none()) {
        local[x] = vars.len();
        vars.push(x);
    }
    let m = vars.len();
    let mut out = vec![None; nc];
    if m == 0 {
        return Some(out);
    }
    fn add(row: &mut Vec<(usize, f64)>, b: usize, x: f64) {
        match row.iter_mut().find(|(c, _)| *c == b) {
            Some((_, y)) => *y += x,
            None => row.push((b, x)),
        }
    }
    let get = |row: &[(usize, f64)], b: usize| row.iter().find(|(c, _)| *c == b).map_or(0.0, |e| e.1);
    let (mut diag, mut h) = (vec![0.0; m], vec![0.0; m]);
    let mut off: Vec<Vec<(usize, f64)>> = vec![Vec::new(); m];
    let mut scopes: Vec<Vec<usize>> = Vec::new();
    for (j, node) in net.continuous.iter().enumerate().filter(|&(j, _)| gaussian[j]) {
        let lg = &node.table[0];
        // The residual x_j - intercept - coefficients . parents as sum_u w_u x_u + k over the
        // unobserved u, its density exp(-(w . x + k)^2 / 2s).
        let mut w: Vec<(usize, f64)> = Vec::with_capacity(node.continuous_parents.len() + 1);
        let mut k = -lg.intercept;
        match observed[j] {
            Some(x) => k += x,
            None => w.push((local[j], 1.0)),
        }
        for (&p, &b) in node.continuous_parents.iter().zip(&lg.coefficients) {
            match observed[p] {
                Some(x) => k -= b * x,
                None => w.push((local[p], -b)),
            }
        }
        let s = lg.variance;
        for &(a, wa) in &w {
            diag[a] += wa * wa / s;
            h[a] -= wa * k / s;
            for &(b, wb) in w.iter().filter(|&&(b, _)| b != a) {
                add(&mut off[a], b, wa * wb / s);
            }
        }
        if !w.is_empty() {
            scopes.push(w.iter().map(|&(a, _)| a).collect());
        }
    }
    let all: Vec<usize> = (0..m).collect();
    let eliminated = greedy(scopes.iter().map(Vec::as_slice), &all, &vec![2; m], Heuristic::MinFill, None);
    // Forward: x_v | later neighbours ~ N(mean + betas . x, variance) at each elimination.
    let mut conditionals: Vec<(f64, Vec<f64>, f64)> = Vec::with_capacity(m);
    for (v, around) in &eliminated {
        let pivot = diag[*v];
        if !(pivot > 0.0 && pivot.is_finite()) {
            return None;
        }
        let jv: Vec<f64> = around.iter().map(|&a| get(&off[*v], a)).collect();
        let hv = h[*v];
        for (i, &a) in around.iter().enumerate() {
            h[a] -= jv[i] * hv / pivot;
            diag[a] -= jv[i] * jv[i] / pivot;
            for (l, &b) in around.iter().enumerate().skip(i + 1) {
                let d = jv[i] * jv[l] / pivot;
                add(&mut off[a], b, -d);
                add(&mut off[b], a, -d);
            }
            off[a].retain(|&(b, _)| b != *v);
        }
        off[*v] = Vec::new();
        conditionals.push((hv / pivot, jv.iter().map(|&j| -j / pivot).collect(), 1.0 / pivot));
    }
    // Backward: means and covariances, later variables first.
    let mut position = vec![0; m];
    for (i, (v, _)) in eliminated.iter().enumerate() {
        position[*v] = i;
    }
    let (mut mean, mut var) = (vec![0.0; m], vec![0.0; m]);
    // covariance[i][k]: of the i-th eliminated variable with its k-th later neighbour.
    let mut covariance: Vec<Vec<f64>> = vec![Vec::new(); m];
    for i in (0..eliminated.len()).rev() {
        let (v, around) = &eliminated[i];
        let (mu, betas, variance) = &conditionals[i];
        mean[*v] = mu + around.iter().zip(betas).map(|(&a, b)| b * mean[a]).sum::<f64>();
        let cov = |a: usize, b: usize| -> f64 {
            if a == b {
                return var[a];
            }
            let (x, y) = if position[a] < position[b] { (a, b) } else { (b, a) };
            let k = eliminated[position[x]].1.binary_search(&y).expect("neighbours of an earlier clique");
            covariance[position[x]][k]
        };
        let row: Vec<f64> =
            around.iter().map(|&a| around.iter().zip(betas).map(|(&b, beta)| beta * cov(b, a)).sum()).collect();
        var[*v] = variance + row.iter().zip(betas).map(|(c, b)| b * c).sum::<f64>();
        covariance[i] = row;
    }
    for (i, &x) in vars.iter().enumerate() {
        out[x] = Some((mean[i], var[i].max(0.0)));
    }
    Some(out)
}

/// Evidence by index: a hard state or `None` per discrete variable, the discrete factors (CPTs,
/// indicators of hard evidence, soft likelihoods), an observed value or `None` per continuous one.
pub(crate) struct Resolved {
    pub hard: Vec<Option<usize>>,
    pub factors: Vec<Factor>,
    pub observed: Vec<Option<f64>>,
}

/// What [`ClgJunctionTree::kept_joint`] returns: the root potential over `dvars` (last
/// fastest), with a log weight and a Gaussian `(mean, row-major covariance)` per configuration,
/// and the discrete factors the collect left elsewhere.
pub(crate) struct KeptJoint {
    pub factors: Vec<Factor>,
    pub dvars: Vec<usize>,
    pub dcards: Vec<usize>,
    /// Log weights relative to `log_scale`, the largest (the weights' true logs are the sums).
    pub log_w: Vec<f64>,
    pub log_scale: f64,
    pub gaussians: Vec<(Vec<f64>, Vec<f64>)>,
}

impl KeptJoint {
    /// The root's weights as a discrete factor.
    pub fn weights(&self) -> Result<Factor> {
        Factor::new(self.dvars.clone(), self.dcards.clone(), self.log_w.clone())
    }

    /// Every discrete factor of the case: `evidence` (the CPTs and evidence indicators), those
    /// the collect left and the root's weights.
    pub fn all_factors(&self, evidence: &[Factor]) -> Result<Vec<Factor>> {
        let mut all: Vec<Factor> = evidence.to_vec();
        all.extend(self.factors.iter().cloned());
        all.push(self.weights()?);
        Ok(all)
    }

    /// The posterior probability of each root configuration, given `evidence`'s factors.
    pub fn posterior(&self, evidence: &[Factor], cards: &[usize]) -> Result<Vec<f64>> {
        Ok(sum_product(&self.all_factors(evidence)?, &self.dvars, cards)?.factor.normalized()?.0.values())
    }
}

/// Evidence by name checked against `net`: each discrete variable's hard state, the discrete
/// CPTs with an indicator factor per hard state and a likelihood factor per soft one, and each
/// continuous variable's observed value. Errors name the variable and what is wrong.
pub(crate) fn resolve(net: &ClgNet, evidence: &ClgEvidence) -> Result<Resolved> {
    let cards = net.discrete.cardinalities();
    let mut hard: Vec<Option<usize>> = vec![None; cards.len()];
    let mut factors = net.discrete.factors()?;
    for (name, state) in &evidence.discrete {
        let v = net
            .discrete_index(name)
            .ok_or_else(|| invalid(format!("evidence {name}={state}: the network has no discrete variable {name}")))?;
        let var = &net.discrete.variables[v];
        let s = var.state_index(state).ok_or_else(|| {
            invalid(format!("evidence {name}={state}: {name} has no state {state} (states: {})", var.states.join(", ")))
        })?;
        if let Some(t) = hard[v].replace(s)
            && t != s
        {
            return Err(invalid(format!("evidence gives {name} two states: {} and {state}", var.states[t])));
        }
        let logs = (0..cards[v]).map(|i| if i == s { 0.0 } else { f64::NEG_INFINITY }).collect();
        factors.push(Factor::new(vec![v], vec![cards[v]], logs)?);
    }
    for (name, likelihood) in &evidence.soft {
        let v = net
            .discrete_index(name)
            .ok_or_else(|| invalid(format!("soft evidence on {name}: the network has no discrete variable {name}")))?;
        if likelihood.len() != cards[v] || likelihood.iter().any(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(invalid(format!(
                "soft evidence on {name}: {likelihood:?} is not {} finite non-negative numbers",
                cards[v]
            )));
        }
        factors.push(Factor::from_values(vec![v], vec![cards[v]], likelihood)?);
    }
    let mut observed: Vec<Option<f64>> = vec![None; net.continuous.len()];
    for (name, value) in &evidence.continuous {
        let x = net.continuous_index(name).ok_or_else(|| {
            invalid(format!("evidence {name}={value}: the network has no continuous variable {name}"))
        })?;
        if !value.is_finite() {
            return Err(invalid(format!("evidence {name}={value}: the value is not finite")));
        }
        if let Some(old) = observed[x].replace(*value)
            && old != *value
        {
            return Err(invalid(format!("evidence gives {name} two values: {old} and {value}")));
        }
    }
    Ok(Resolved { hard, factors, observed })
}

pub(crate) fn describe(evidence: &ClgEvidence) -> String {
    let mut parts: Vec<String> = evidence.discrete.iter().map(|(v, s)| format!("{v}={s}")).collect();
    parts.extend(evidence.soft.iter().map(|(v, l)| format!("{v}~{l:?}")));
    parts.extend(evidence.continuous.iter().map(|(v, x)| format!("{v}={x}")));
    parts.join(", ")
}

/// A factor whose largest entry is 1 and the log of the scale taken out of it.
pub(crate) struct Scaled {
    pub factor: Factor,
    pub log_scale: f64,
}

impl Scaled {
    /// The log of the sum of the unscaled factor's entries.
    pub fn log_total(&self) -> f64 {
        self.factor.log_total() + self.log_scale
    }
}

/// The product of `factors` with every discrete variable but `keep` summed out, as a factor
/// over exactly `keep` in that order. Every factor is scaled to its largest entry before it
/// is multiplied in, and every intermediate one after it is formed, so that a huge common log
/// density (evidence far in a tail) never swamps the small log probabilities beside it.
pub(crate) fn sum_product(factors: &[Factor], keep: &[usize], cards: &[usize]) -> Result<Scaled> {
    let mut log_scale = 0.0;
    let mut rescale = |f: Factor| {
        let (f, s) = f.scaled_to_max();
        log_scale += s;
        f
    };
    let eliminate: Vec<usize> = (0..cards.len()).filter(|v| !keep.contains(v)).collect();
    let order: Vec<usize> = greedy(factors.iter().map(Factor::vars), &eliminate, cards, Heuristic::MinFill, None)
        .into_iter()
        .map(|(v, _)| v)
        .collect();
    let factors: Vec<Factor> = factors.iter().cloned().map(&mut rescale).collect();
    let factors = eliminate_each(factors, &order, |v, with| Ok(sum_out_product(v, with)?.map(&mut rescale)))?;
    let start = Factor::new(
        keep.to_vec(),
        keep.iter().map(|&v| cards[v]).collect(),
        vec![0.0; keep.iter().map(|&v| cards[v]).product()],
    )?;
    let factor = rescale(factors.iter().try_fold(start, |acc, f| acc.product(f))?);
    Ok(Scaled { factor, log_scale })
}

/// One univariate regression `head ~ N(intercept + coef · cvars, variance)`.
#[derive(Clone, Debug)]
struct Reg {
    intercept: f64,
    /// Over the potential's `cvars`.
    coef: Vec<f64>,
    variance: f64,
}

/// A CG potential in Lauritzen-Jensen's regression form.
#[derive(Clone, Debug)]
struct CgPot {
    dvars: Vec<usize>,
    dcards: Vec<usize>,
    /// Continuous variables mentioned, heads and tail.
    cvars: Vec<usize>,
    /// Head variables in chain order (topological rank, except a variable being moved out).
    heads: Vec<usize>,
    /// Per discrete configuration (last fastest): log weight and one regression per head.
    log_w: Vec<f64>,
    regs: Vec<Vec<Reg>>,
}

/// The potentials of a collect in the order they were made (the order a list that drops the
/// ones multiplied and appends each product would hold them), with the potentials that mention
/// each continuous variable, so that a step finds its own without a scan of them all.
struct Pots {
    pots: Vec<Option<CgPot>>,
    /// Per continuous variable, the potentials made mentioning it (some since multiplied away
    /// or no longer mentioning it).
    holders: Vec<Vec<usize>>,
}

impl Pots {
    fn new(continuous: usize) -> Pots {
        Pots { pots: Vec::new(), holders: vec![Vec::new(); continuous] }
    }

    /// Adds `p`; returns its index.
    fn push(&mut self, p: CgPot) -> usize {
        let i = self.pots.len();
        for &v in &p.cvars {
            self.holders[v].push(i);
        }
        self.pots.push(Some(p));
        i
    }

    fn get(&self, i: usize) -> &CgPot {
        self.pots[i].as_ref().expect("a live potential")
    }

    fn get_mut(&mut self, i: usize) -> &mut CgPot {
        self.pots[i].as_mut().expect("a live potential")
    }

    /// The potentials that mention any of `vars`, in order.
    fn holding(&self, vars: &[usize]) -> Vec<usize> {
        let mut at: Vec<usize> = vars
            .iter()
            .flat_map(|&v| {
                self.holders[v]
                    .iter()
                    .copied()
                    .filter(move |&i| self.pots[i].as_ref().is_some_and(|p| p.cvars.contains(&v)))
            })
            .collect();
        at.sort_unstable();
        at.dedup();
        at
    }

    /// Removes every potential that mentions any of the continuous `vars` and returns their
    /// product (a constant potential when none does and `vars` is empty).
    fn gather(&mut self, vars: &[usize], rank: &[usize]) -> Result<CgPot> {
        let mut with = self.holding(vars).into_iter().map(|i| self.pots[i].take().expect("a live potential"));
        let Some(first) = with.next() else {
            if vars.is_empty() {
                return Ok(CgPot::constant(&[], &[]));
            }
            return Err(invalid(format!("CLG inference: no potential holds continuous {vars:?}")));
        };
        let product = with.try_fold(first, |acc, p| acc.product(&p, rank));
        for &v in vars {
            // Whatever mentioned v is gone; what mentions it from now on is registered anew.
            self.holders[v].retain(|&i| self.pots[i].is_some());
        }
        product
    }

    /// The potentials left, in order.
    fn into_live(self) -> impl Iterator<Item = (usize, CgPot)> {
        self.pots.into_iter().enumerate().filter_map(|(i, p)| p.map(|p| (i, p)))
    }
}

impl CgPot {
    /// The potential of weight 1 over the discrete `dvars`, with no continuous variables.
    fn constant(dvars: &[usize], cards: &[usize]) -> CgPot {
        let dcards: Vec<usize> = dvars.iter().map(|&d| cards[d]).collect();
        let size = dcards.iter().product();
        CgPot {
            dvars: dvars.to_vec(),
            dcards,
            cvars: Vec::new(),
            heads: Vec::new(),
            log_w: vec![0.0; size],
            regs: vec![Vec::new(); size],
        }
    }

    /// The product of two potentials with disjoint heads: discrete weights multiply, chains merge
    /// by topological rank.
    fn product(&self, other: &CgPot, rank: &[usize]) -> Result<CgPot> {
        let mut dvars = self.dvars.clone();
        let mut dcards = self.dcards.clone();
        for (&v, &c) in other.dvars.iter().zip(&other.dcards) {
            if !dvars.contains(&v) {
                dvars.push(v);
                dcards.push(c);
            }
        }
        let mut cvars = self.cvars.clone();
        cvars.extend(other.cvars.iter().filter(|v| !self.cvars.contains(v)));
        if other.heads.iter().any(|h| self.heads.contains(h)) {
            return Err(invalid("CLG inference: two potentials share a head variable"));
        }
        let mut heads: Vec<usize> = self.heads.iter().chain(&other.heads).copied().collect();
        heads.sort_by_key(|&h| rank[h]);
        let size = dcards.iter().try_fold(1usize, |n, &c| n.checked_mul(c));
        let fits = size.and_then(|s| s.checked_mul(heads.len().max(1) * (cvars.len() + 2)));
        let size = match (size, fits) {
            (Some(s), Some(f)) if f <= MAX_POTENTIAL_SIZE => s,
            _ => {
                return Err(invalid(format!(
                    "CLG inference: a potential over {} discrete and {} continuous variables exceeds {MAX_POTENTIAL_SIZE} numbers",
                    dvars.len(),
                    cvars.len()
                )));
            }
        };
        let map_a: Vec<usize> = self.cvars.iter().map(|v| cvars.iter().position(|u| u == v).unwrap_or(0)).collect();
        let map_b: Vec<usize> = other.cvars.iter().map(|v| cvars.iter().position(|u| u == v).unwrap_or(0)).collect();
        // Where each head comes from: (from self?, index in its heads).
        let source: Vec<(bool, usize)> = heads
            .iter()
            .map(|h| match self.heads.iter().position(|u| u == h) {
                Some(i) => (true, i),
                None => (false, other.heads.iter().position(|u| u == h).unwrap_or(0)),
            })
            .collect();
        let pos_a: Vec<usize> = self.dvars.iter().map(|v| dvars.iter().position(|u| u == v).unwrap_or(0)).collect();
        let pos_b: Vec<usize> = other.dvars.iter().map(|v| dvars.iter().position(|u| u == v).unwrap_or(0)).collect();
        let index = |digits: &[usize], pos: &[usize], cards: &[usize]| {
            pos.iter().zip(cards).fold(0, |i, (&p, &c)| i * c + digits[p])
        };
        let remap = |r: &Reg, map: &[usize]| {
            let mut coef = vec![0.0; cvars.len()];
            for (&b, &m) in r.coef.iter().zip(map) {
                coef[m] = b;
            }
            Reg { intercept: r.intercept, coef, variance: r.variance }
        };
        let mut log_w = Vec::with_capacity(size);
        let mut regs = Vec::with_capacity(size);
        for config in 0..size {
            let digits = decode(config, &dcards);
            let ia = index(&digits, &pos_a, &self.dcards);
            let ib = index(&digits, &pos_b, &other.dcards);
            log_w.push(self.log_w[ia] + other.log_w[ib]);
            regs.push(
                source
                    .iter()
                    .map(|&(a, k)| if a { remap(&self.regs[ia][k], &map_a) } else { remap(&other.regs[ib][k], &map_b) })
                    .collect(),
            );
        }
        Ok(CgPot { dvars, dcards, cvars, heads, log_w, regs })
    }

    /// Moves head `v` to the end of the chain by exchanges with the heads after it, so that no
    /// other regression depends on it.
    fn move_to_end(&mut self, v: usize) -> Result<()> {
        let start = self
            .heads
            .iter()
            .position(|&h| h == v)
            .ok_or_else(|| invalid(format!("CLG inference: continuous {v} is in a tail but heads nothing")))?;
        let iv = self.cvars.iter().position(|&u| u == v).unwrap_or(0);
        for k in start..self.heads.len() - 1 {
            let h = self.heads[k + 1];
            let ih = self.cvars.iter().position(|&u| u == h).unwrap_or(0);
            for regs in &mut self.regs {
                let (before, after) = regs.split_at_mut(k + 1);
                exchange(&mut before[k], &mut after[0], iv, ih);
                regs.swap(k, k + 1);
            }
            self.heads.swap(k, k + 1);
        }
        Ok(())
    }

    /// Drops the last head (which no other regression depends on) and any continuous variable
    /// no longer mentioned.
    fn drop_last_head(&mut self) {
        self.heads.pop();
        for regs in &mut self.regs {
            regs.pop();
        }
        let used: BTreeSet<usize> = (0..self.cvars.len())
            .filter(|&i| {
                self.heads.contains(&self.cvars[i]) || self.regs.iter().any(|rs| rs.iter().any(|r| r.coef[i] != 0.0))
            })
            .collect();
        self.cvars = self.cvars.iter().enumerate().filter(|(i, _)| used.contains(i)).map(|(_, &v)| v).collect();
        for regs in &mut self.regs {
            for r in regs {
                r.coef = r.coef.iter().enumerate().filter(|(i, _)| used.contains(i)).map(|(_, &b)| b).collect();
            }
        }
    }

    /// Substitutes the observed value of `y` into every regression and forgets `y`.
    fn substitute(&mut self, y: usize, value: f64) {
        let Some(iy) = self.cvars.iter().position(|&u| u == y) else { return };
        for regs in &mut self.regs {
            for r in regs {
                r.intercept += r.coef[iy] * value;
                r.coef.remove(iy);
            }
        }
        self.cvars.remove(iy);
    }
}

/// Exchange (arc reversal) of adjacent heads `v` then `h` of one chain: from `v | t` and
/// `h | v, t` to `h | t` and `v | h, t`, in place: `rv` becomes `v | h, t` and `rh` becomes
/// `h | t` (the caller swaps their places in the chain). `iv` and `ih` index `v` and `h` in the
/// coefficient vectors. Exact for every variance, 0 included: the only division is by `h`'s new
/// variance, and only when it is positive.
fn exchange(rv: &mut Reg, rh: &mut Reg, iv: usize, ih: usize) {
    let beta = rh.coef[iv];
    if beta == 0.0 {
        return;
    }
    let (var_v, var_h) = (rv.variance, rh.variance);
    rh.intercept += beta * rv.intercept;
    for (a, b) in rh.coef.iter_mut().zip(&rv.coef) {
        *a += beta * b;
    }
    rh.coef[iv] = 0.0;
    rh.variance = var_h + beta * beta * var_v;
    if rh.variance > 0.0 {
        let k = beta * var_v / rh.variance;
        rv.intercept -= k * rh.intercept;
        for (a, b) in rv.coef.iter_mut().zip(&rh.coef) {
            *a -= k * b;
        }
        rv.coef[ih] = k;
        rv.variance = var_v * var_h / rh.variance;
    }
    rv.coef[iv] = 0.0;
}
