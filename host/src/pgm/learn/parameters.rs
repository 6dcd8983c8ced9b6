//! The CPTs of a discrete Bayesian network of known structure from cases in which any value
//! may be missing.
//!
//! From complete cases the maximum-likelihood tables are the normalised family counts, with
//! `pseudo_count` added to every cell the posterior mean under a symmetric Dirichlet prior
//! (pgmpy's `BayesianEstimator` with `prior_type="dirichlet"`); a row no case reaches is
//! uniform. Where values are missing, EM (Dempster, Laird & Rubin 1977; Lauritzen 1995 for
//! Bayesian networks): the E-step propagates each distinct case once on a junction tree of the
//! current tables and adds its clique posteriors, projected onto each CPT's family, to the
//! expected counts; the M-step normalises them as above. Without pseudo-counts the
//! log-likelihood never decreases from one iteration to the next; with them the log posterior
//! does not, and EM stops on its gain.

use std::collections::HashMap;

use rayon::prelude::*;

use super::restricted::{self, Restricted};
use crate::pgm::infer::junction_tree::{JunctionTree, hard_evidence};
use crate::pgm::infer::propagation::Likelihoods;
use crate::pgm::model::factor::row_of;
use crate::pgm::model::network::BayesNet;
use crate::runtime::{Backend, BelError, Engine, Result, invalid};

/// Where EM starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// The tables of the network given as the structure.
    Given,
    /// Every row uniform.
    Uniform,
    /// Every row a draw from a flat Dirichlet, from this seed (Philox).
    Random(u64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParameterOptions {
    /// Added to every cell's (expected) count before a row is normalised; 0 is maximum
    /// likelihood.
    pub pseudo_count: f64,
    /// At most this many EM iterations (M-steps); complete data needs one, the closed form.
    /// 0 returns the starting tables with their log-likelihood: a network scored on data.
    pub iterations: usize,
    /// EM stops when the log-likelihood gains less than this per case in one iteration.
    pub tolerance: f64,
    pub start: Start,
}

impl Default for ParameterOptions {
    fn default() -> Self {
        ParameterOptions { pseudo_count: 0.0, iterations: 100, tolerance: 1e-6, start: Start::Given }
    }
}

/// A learned network and how it was reached.
#[derive(Clone, Debug, PartialEq)]
pub struct Learned {
    pub net: BayesNet,
    /// `ln P(data)` under the tables of each iteration, the start first and [`Learned::net`]'s
    /// last (one entry for complete data).
    pub log_likelihoods: Vec<f64>,
    /// EM iterations run (0 for complete data).
    pub iterations: usize,
    /// Whether EM stopped on the tolerance rather than on the iteration limit (always for
    /// complete data).
    pub converged: bool,
    /// Cases with at least one missing value.
    pub incomplete_cases: usize,
}

/// Learns the CPTs of `structure` (its graph and states; its tables only as [`Start::Given`])
/// from `data`: one row per case with one entry per variable in the network's order, `None`
/// where the value is missing. Errors on a network that does not validate, no cases, a row of
/// the wrong length, a state out of range, a pseudo-count that is negative or not finite, and
/// a case that the starting tables make impossible.
pub fn learn_parameters(structure: &BayesNet, data: &[Vec<Option<usize>>], opts: &ParameterOptions) -> Result<Learned> {
    learn_parameters_on(&Engine::cpu(), structure, data, opts)
}

/// [`learn_parameters`] with the E-step's junction-tree propagations on `engine`: on a GPU the
/// cases that need the network's whole tree go as batches through the table kernels (f32; the
/// expected counts then agree with the host's f64 ones to about 1e-5 relative), the cases that
/// a Markov blanket or a restricted tree serves stay on the host; on the CPU every case is
/// propagated on the host in f64.
pub fn learn_parameters_on(
    engine: &Engine,
    structure: &BayesNet,
    data: &[Vec<Option<usize>>],
    opts: &ParameterOptions,
) -> Result<Learned> {
    let batch = (engine.backend() == Backend::Gpu).then_some(engine);
    structure.validate()?;
    if !(opts.pseudo_count.is_finite() && opts.pseudo_count >= 0.0) {
        return Err(invalid(format!("the pseudo-count must be finite and >= 0, got {}", opts.pseudo_count)));
    }
    if !(opts.tolerance.is_finite() && opts.tolerance >= 0.0) {
        return Err(invalid(format!("the EM tolerance must be finite and >= 0, got {}", opts.tolerance)));
    }
    if data.is_empty() {
        return Err(invalid("parameter learning needs at least one case"));
    }
    let cards = structure.cardinalities();
    for (i, row) in data.iter().enumerate() {
        if row.len() != cards.len() {
            return Err(invalid(format!("case {i} has {} values for {} variables", row.len(), cards.len())));
        }
        if let Some((v, s)) = row.iter().enumerate().find_map(|(v, s)| s.filter(|&s| s >= cards[v]).map(|s| (v, s))) {
            return Err(invalid(format!(
                "case {i}: state {s} of {} is out of range 0..{}",
                structure.variables[v].name, cards[v]
            )));
        }
    }
    let cases = Cases::group(data);
    let mut net = start(structure, opts.start);
    let mut log_likelihoods = Vec::new();
    if cases.incomplete.is_empty() {
        // No iteration asked: the starting tables scored, as EM's first E-step would.
        if opts.iterations > 0 {
            let counts = cases.complete_counts(&net);
            net = maximize(&net, &counts, opts.pseudo_count);
        }
        log_likelihoods.push(cases.complete_log_likelihood(&net));
        return Ok(Learned { net, log_likelihoods, iterations: 0, converged: true, incomplete_cases: 0 });
    }
    let incomplete_cases = cases.incomplete.iter().map(|(_, n)| n).sum::<f64>() as usize;
    let per_case = opts.tolerance * data.len() as f64;
    let mut objective = f64::NEG_INFINITY;
    for iteration in 0..=opts.iterations {
        let (counts, ll) = cases.expected_counts(&net, batch)?;
        log_likelihoods.push(ll);
        // With a pseudo-count `a` the M-step is the posterior mode under Dirichlet(1 + a)
        // priors, and what EM climbs is the log posterior, `ln P(data) + a sum ln theta`;
        // `ln P(data)` alone may fall (on ALARM with a of 1 it fell at the second iteration,
        // and stopping there left EM far from its fixed point).
        let climbed = if opts.pseudo_count > 0.0 { ll + opts.pseudo_count * log_prior(&net) } else { ll };
        let gain = (iteration > 0).then_some(climbed - objective);
        objective = climbed;
        let converged = gain.is_some_and(|g| g < per_case);
        if converged || iteration == opts.iterations {
            return Ok(Learned { net, log_likelihoods, iterations: iteration, converged, incomplete_cases });
        }
        net = maximize(&net, &counts, opts.pseudo_count);
    }
    unreachable!("the loop returns at its last iteration")
}

/// `sum ln theta` over every CPT entry: times `a`, the log of a Dirichlet(1 + a) prior's
/// density up to a constant (`-inf` when an entry is 0, as the first tables' may be).
fn log_prior(net: &BayesNet) -> f64 {
    net.cpts.iter().flat_map(|c| &c.table).map(|p| p.ln()).sum()
}

/// `ln P(data)` under `net`: complete cases by their CPT entries, incomplete ones by one
/// junction-tree propagation per distinct case. Errors on rows that do not fit the network.
pub fn data_log_likelihood(net: &BayesNet, data: &[Vec<Option<usize>>]) -> Result<f64> {
    net.validate()?;
    let cards = net.cardinalities();
    if let Some(i) = data
        .iter()
        .position(|r| r.len() != cards.len() || r.iter().zip(&cards).any(|(s, &k)| s.is_some_and(|s| s >= k)))
    {
        return Err(invalid(format!("case {i} does not fit the network's {} variables and their states", cards.len())));
    }
    let cases = Cases::group(data);
    if cases.incomplete.is_empty() {
        Ok(cases.complete_log_likelihood(net))
    } else {
        Ok(cases.expected_counts(net, None)?.1)
    }
}

/// The data with identical cases merged: the distinct complete ones and the distinct
/// incomplete ones, each with its multiplicity (one propagation per distinct case).
struct Cases {
    complete: Vec<(Vec<usize>, f64)>,
    incomplete: Vec<(Vec<Option<usize>>, f64)>,
}

impl Cases {
    fn group(data: &[Vec<Option<usize>>]) -> Cases {
        let mut seen: HashMap<&[Option<usize>], f64> = HashMap::new();
        let mut order = Vec::new();
        for row in data {
            let n = seen.entry(row.as_slice()).or_insert_with(|| {
                order.push(row.as_slice());
                0.0
            });
            *n += 1.0;
        }
        let (mut complete, mut incomplete) = (Vec::new(), Vec::new());
        for row in order {
            let n = seen[row];
            match row.iter().copied().collect::<Option<Vec<usize>>>() {
                Some(full) => complete.push((full, n)),
                None => incomplete.push((row.to_vec(), n)),
            }
        }
        Cases { complete, incomplete }
    }

    fn complete_counts(&self, net: &BayesNet) -> Vec<Vec<f64>> {
        let cards = net.cardinalities();
        let mut counts = zero_counts(net);
        for (x, n) in &self.complete {
            for (cpt, c) in net.cpts.iter().zip(&mut counts) {
                c[family_index(&cpt.parents, cpt.child, &cards, x)] += n;
            }
        }
        counts
    }

    fn complete_log_likelihood(&self, net: &BayesNet) -> f64 {
        let cards = net.cardinalities();
        self.complete
            .iter()
            .map(|(x, n)| {
                n * net.cpts.iter().map(|c| c.table[family_index(&c.parents, c.child, &cards, x)].ln()).sum::<f64>()
            })
            .sum()
    }

    /// The E-step under `net`: expected family counts and `ln P(data)`. A case missing one
    /// value gets that variable's posterior from its Markov blanket ([`Blanket`]); the others
    /// one propagation each, on the network's junction tree (built only when some case needs
    /// it) or, where that tree is large, on one over the case's missing variables alone
    /// ([`Restricted`]). With `batch`, the cases for the network's tree are propagated as
    /// batches on that engine ([`JunctionTree::scope_posteriors`], reading each family).
    fn expected_counts(&self, net: &BayesNet, batch: Option<&Engine>) -> Result<(Vec<Vec<f64>>, f64)> {
        let propagation = Propagation::new(net, self.incomplete.iter().map(|(row, _)| row.as_slice()), None)?;
        let impossible = |i: usize| {
            invalid(format!(
                "distinct incomplete case {i} has probability 0 under the current tables: \
                 start from uniform or random tables"
            ))
        };
        let (on_engine, mut on_host): (Vec<usize>, Vec<usize>) = match (batch, propagation.tree()) {
            (Some(_), Some(_)) => (0..self.incomplete.len()).partition(|&i| propagation.on_tree(&self.incomplete[i].0)),
            _ => (Vec::new(), (0..self.incomplete.len()).collect()),
        };
        let mut batched = (zero_counts(net), 0.0);
        if let (Some(engine), Some(jt), false) = (batch, propagation.tree(), on_engine.is_empty()) {
            let cards = net.cardinalities();
            let families: Vec<Vec<usize>> =
                net.cpts.iter().map(|c| c.parents.iter().copied().chain([c.child]).collect()).collect();
            let cases: Vec<Likelihoods> =
                on_engine.iter().map(|&i| hard_evidence(&cards, &self.incomplete[i].0)).collect();
            // The host takes back what the engine cannot: a batch past its binding limits, and
            // a case whose f32 propagation underflowed to probability 0 (the host's f64 says
            // whether it is impossible).
            match jt.scope_posteriors(engine, &families, &cases) {
                Err(BelError::TooLarge { .. }) => on_host.extend(&on_engine),
                Err(e) => return Err(e),
                Ok(posteriors) => {
                    for (&i, posterior) in on_engine.iter().zip(posteriors) {
                        let Some(outcome) = posterior else {
                            on_host.push(i);
                            continue;
                        };
                        let n = self.incomplete[i].1;
                        for (c, t) in batched.0.iter_mut().zip(&outcome.marginals) {
                            c.iter_mut().zip(t).for_each(|(c, q)| *c += n * q);
                        }
                        batched.1 += n * outcome.log_prob_evidence;
                    }
                }
            }
        }
        let tree_on_host = on_host.iter().any(|&i| propagation.on_tree(&self.incomplete[i].0));
        let projections = propagation.tree().filter(|_| tree_on_host).map(|jt| Projection::all(net, jt));
        let zero = || (zero_counts(net), 0.0);
        let (mut counts, ll) = on_host
            .par_iter()
            .try_fold(zero, |(mut counts, ll), &i| {
                let (row, n) = &self.incomplete[i];
                let (posterior, log_prob) = propagation.case(row)?.ok_or_else(|| impossible(i))?;
                match posterior {
                    CasePosterior::Blanket { h, posterior } => {
                        propagation.blanket.add_counts(net, row, h, &posterior, *n, &mut counts)
                    }
                    CasePosterior::Restricted { tree, tables } => tree.add_counts(&tables, *n, &mut counts),
                    CasePosterior::Tree { tables } => {
                        let projections = projections.as_ref().expect("built with the tree a posterior came from");
                        for (p, c) in projections.iter().zip(&mut counts) {
                            for (&to, &q) in p.family_of.iter().zip(&tables[p.clique]) {
                                c[to] += n * q;
                            }
                        }
                    }
                }
                Ok::<_, crate::runtime::BelError>((counts, ll + n * log_prob))
            })
            .try_reduce(zero, |(mut a, la), (b, lb)| {
                a.iter_mut().flatten().zip(b.iter().flatten()).for_each(|(x, y)| *x += y);
                Ok((a, la + lb))
            })?;
        let complete = self.complete_counts(net);
        let others = complete.iter().flatten().zip(batched.0.iter().flatten());
        counts.iter_mut().flatten().zip(others).for_each(|(x, (y, z))| *x += y + z);
        let ll = ll + batched.1;
        let complete_ll = self.complete_log_likelihood(net);
        if complete_ll == f64::NEG_INFINITY {
            return Err(invalid(
                "a complete case has probability 0 under the current tables: start from uniform or random tables",
            ));
        }
        Ok((counts, ll + complete_ll))
    }
}

/// The CPTs each variable appears in: its own and its children's. When a case misses one
/// value only, every other variable (its Markov blanket with them) is observed, so its
/// posterior is the product of those CPTs' entries over its states, normalised: a few table
/// reads instead of a junction-tree propagation. That is every case of a search for a hidden
/// variable in complete data, where propagating each case was nearly all of the time.
pub(crate) struct Blanket {
    touching: Vec<Vec<usize>>,
    cards: Vec<usize>,
    /// Every CPT entry's log, taken once: a case reads every CPT, and taking the logs per case
    /// was the largest cost of a hidden-variable search.
    logs: Vec<Vec<f64>>,
}

impl Blanket {
    pub(crate) fn of(net: &BayesNet) -> Blanket {
        let mut touching = vec![Vec::new(); net.variables.len()];
        for (i, cpt) in net.cpts.iter().enumerate() {
            for &v in cpt.parents.iter().chain([&cpt.child]) {
                touching[v].push(i);
            }
        }
        let logs = net.cpts.iter().map(|c| c.table.iter().map(|p| p.ln()).collect()).collect();
        Blanket { touching, cards: net.cardinalities(), logs }
    }

    /// The variable a row does not give, when it is the only one.
    pub(crate) fn single_missing(row: &[Option<usize>]) -> Option<usize> {
        let mut missing = row.iter().enumerate().filter(|(_, s)| s.is_none()).map(|(v, _)| v);
        match (missing.next(), missing.next()) {
            (Some(h), None) => Some(h),
            _ => None,
        }
    }

    /// The posterior of `h`, the one variable `row` does not give, and `ln P` of the values
    /// it gives; `None` when that probability is 0.
    pub(crate) fn posterior(&self, net: &BayesNet, row: &[Option<usize>], h: usize) -> Option<(Vec<f64>, f64)> {
        let mut x: Vec<usize> = row.iter().map(|s| s.unwrap_or(0)).collect();
        let entry = |c: usize, x: &[usize]| {
            let cpt = &net.cpts[c];
            self.logs[c][family_index(&cpt.parents, cpt.child, &self.cards, x)]
        };
        let rest: f64 = (0..net.cpts.len()).filter(|c| !self.touching[h].contains(c)).map(|c| entry(c, &x)).sum();
        let logs: Vec<f64> = (0..self.cards[h])
            .map(|s| {
                x[h] = s;
                self.touching[h].iter().map(|&c| entry(c, &x)).sum()
            })
            .collect();
        let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if rest == f64::NEG_INFINITY || top == f64::NEG_INFINITY {
            return None;
        }
        let weights: Vec<f64> = logs.iter().map(|l| (l - top).exp()).collect();
        let total: f64 = weights.iter().sum();
        Some((weights.iter().map(|w| w / total).collect(), rest + top + total.ln()))
    }

    /// Adds `n` cases like `row` to `counts`, `h`'s states weighed by `posterior`.
    fn add_counts(
        &self,
        net: &BayesNet,
        row: &[Option<usize>],
        h: usize,
        posterior: &[f64],
        n: f64,
        counts: &mut [Vec<f64>],
    ) {
        let mut x: Vec<usize> = row.iter().map(|s| s.unwrap_or(0)).collect();
        for (c, (cpt, count)) in net.cpts.iter().zip(counts.iter_mut()).enumerate() {
            if !self.touching[h].contains(&c) {
                count[family_index(&cpt.parents, cpt.child, &self.cards, &x)] += n;
                continue;
            }
            for (s, &p) in posterior.iter().enumerate() {
                x[h] = s;
                count[family_index(&cpt.parents, cpt.child, &self.cards, &x)] += n * p;
            }
        }
    }
}

/// How the cases of one E-step are propagated, the rule EM's expected counts and structural
/// EM's completions share: a case missing one value by its Markov blanket ([`Blanket`]); one
/// missing more on the network's junction tree, built only when some case needs it, or, when
/// that tree is large, on a tree over its missing values alone ([`Restricted`]).
pub(crate) struct Propagation<'n> {
    pub(crate) net: &'n BayesNet,
    pub(crate) blanket: Blanket,
    tree: Option<JunctionTree>,
    /// Whether the tree is large enough that restricted trees pay (decided once per E-step).
    large: bool,
}

/// One case's posterior, in the form its propagation gives it.
pub(crate) enum CasePosterior {
    /// The one missing variable and its posterior.
    Blanket { h: usize, posterior: Vec<f64> },
    /// The case's restricted tree and its calibrated clique tables.
    Restricted { tree: Box<Restricted>, tables: Vec<Vec<f64>> },
    /// The network's tree's calibrated clique tables.
    Tree { tables: Vec<Vec<f64>> },
}

impl<'n> Propagation<'n> {
    /// For cases like `rows` under `net`; `tree` is the network's junction tree when the caller
    /// has built it (a DBN's, triangulated slice by slice), else it is built here if needed.
    pub(crate) fn new<'r>(
        net: &'n BayesNet,
        rows: impl IntoIterator<Item = &'r [Option<usize>]>,
        tree: Option<JunctionTree>,
    ) -> Result<Propagation<'n>> {
        let needs_tree = || rows.into_iter().any(|r| r.contains(&None) && Blanket::single_missing(r).is_none());
        let tree = match tree {
            Some(jt) => Some(jt),
            None if needs_tree() => Some(JunctionTree::build(net)?),
            None => None,
        };
        let large = tree.as_ref().is_some_and(|jt| restricted::large(jt, &net.cardinalities()));
        Ok(Propagation { net, blanket: Blanket::of(net), tree, large })
    }

    /// The network's junction tree, where some case needs it.
    pub(crate) fn tree(&self) -> Option<&JunctionTree> {
        self.tree.as_ref()
    }

    /// Whether [`Propagation::case`] propagates `row` on the network's tree: it misses two
    /// values or more, and the tree is small or the case misses too many for a restricted one.
    pub(crate) fn on_tree(&self, row: &[Option<usize>]) -> bool {
        let missing = row.iter().filter(|s| s.is_none()).count();
        missing >= 2 && !(self.large && restricted::few(missing))
    }

    /// The posterior of an incomplete case and `ln P` of its observed values; `None` when that
    /// probability is 0.
    pub(crate) fn case(&self, row: &[Option<usize>]) -> Result<Option<(CasePosterior, f64)>> {
        if let Some(h) = Blanket::single_missing(row) {
            return Ok(self
                .blanket
                .posterior(self.net, row, h)
                .map(|(posterior, l)| (CasePosterior::Blanket { h, posterior }, l)));
        }
        let jt = self
            .tree
            .as_ref()
            .ok_or_else(|| invalid("a case missing two values or more needs the network's junction tree"))?;
        if !self.on_tree(row) {
            let tree = Box::new(Restricted::of(self.net, row)?);
            return Ok(tree.calibrate()?.map(|(tables, l)| (CasePosterior::Restricted { tree, tables }, l)));
        }
        let cards = self.net.cardinalities();
        let case = hard_evidence(&cards, row);
        Ok(jt.clique_tables(&case)?.map(|(tables, l)| (CasePosterior::Tree { tables }, l)))
    }
}

/// How one CPT's family sits in its home clique: for each entry of the clique's table, the
/// entry of the CPT it adds to.
struct Projection {
    clique: usize,
    family_of: Vec<usize>,
}

impl Projection {
    fn all(net: &BayesNet, jt: &JunctionTree) -> Vec<Projection> {
        let cards = net.cardinalities();
        net.cpts
            .iter()
            .map(|cpt| {
                let family: Vec<usize> = cpt.parents.iter().copied().chain([cpt.child]).collect();
                // The junction tree makes every family a subset of some clique.
                let clique = jt
                    .cliques()
                    .iter()
                    .position(|c| family.iter().all(|v| c.contains(v)))
                    .expect("a junction tree has a clique holding each CPT's family");
                let vars = &jt.cliques()[clique];
                let size: usize = vars.iter().map(|&v| cards[v]).product();
                let mut states = vec![0usize; cards.len()];
                let family_of = (0..size)
                    .map(|mut e| {
                        for &v in vars.iter().rev() {
                            states[v] = e % cards[v];
                            e /= cards[v];
                        }
                        family_index(&cpt.parents, cpt.child, &cards, &states)
                    })
                    .collect();
                Projection { clique, family_of }
            })
            .collect()
    }
}

/// The entry of a CPT over `parents` and `child` that the joint state `x` selects.
pub(super) fn family_index(parents: &[usize], child: usize, cards: &[usize], x: &[usize]) -> usize {
    row_of(parents, cards, x) * cards[child] + x[child]
}

fn zero_counts(net: &BayesNet) -> Vec<Vec<f64>> {
    net.cpts.iter().map(|c| vec![0.0; c.table.len()]).collect()
}

/// The M-step: each row's counts plus the pseudo-count, normalised; uniform where that is 0.
fn maximize(net: &BayesNet, counts: &[Vec<f64>], pseudo_count: f64) -> BayesNet {
    let mut out = net.clone();
    let cards = net.cardinalities();
    for (cpt, c) in out.cpts.iter_mut().zip(counts) {
        let k = cards[cpt.child];
        for (row, n) in cpt.table.chunks_exact_mut(k).zip(c.chunks_exact(k)) {
            let total: f64 = n.iter().map(|x| x + pseudo_count).sum();
            for (p, x) in row.iter_mut().zip(n) {
                *p = if total > 0.0 { (x + pseudo_count) / total } else { 1.0 / k as f64 };
            }
        }
    }
    out
}

fn start(structure: &BayesNet, start: Start) -> BayesNet {
    let mut net = structure.clone();
    let cards = net.cardinalities();
    let mut rng = match start {
        Start::Random(seed) => Some(bel_kernels::philox::Sequence::new(seed)),
        Start::Given | Start::Uniform => None,
    };
    if start == Start::Given {
        return net;
    }
    for cpt in &mut net.cpts {
        let k = cards[cpt.child];
        for row in cpt.table.chunks_exact_mut(k) {
            match rng.as_mut() {
                // Exponential draws normalised: a flat Dirichlet.
                Some(r) => row.iter_mut().for_each(|p| *p = -r.uniform().ln()),
                None => row.fill(1.0),
            }
            let total: f64 = row.iter().sum();
            row.iter_mut().for_each(|p| *p /= total);
        }
    }
    net
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pgm::model::network::{Cpt, Variable};

    fn var(name: &str, k: usize) -> Variable {
        Variable { name: name.into(), states: (0..k).map(|s| format!("s{s}")).collect() }
    }

    /// A -> B <- C, A -> C: a loop, so the junction tree has a clique of three.
    fn triangle() -> BayesNet {
        BayesNet {
            name: "triangle".into(),
            variables: vec![var("A", 2), var("B", 3), var("C", 2)],
            cpts: vec![
                Cpt { child: 0, parents: vec![], table: vec![0.3, 0.7] },
                Cpt {
                    child: 1,
                    parents: vec![0, 2],
                    table: vec![0.2, 0.5, 0.3, 0.6, 0.3, 0.1, 0.1, 0.1, 0.8, 0.4, 0.4, 0.2],
                },
                Cpt { child: 2, parents: vec![0], table: vec![0.9, 0.1, 0.25, 0.75] },
            ],
        }
    }

    fn full(net: &BayesNet, seed: u64, n: usize) -> Vec<Vec<Option<usize>>> {
        net.sample(seed, n).unwrap().into_iter().map(|x| x.into_iter().map(Some).collect()).collect()
    }

    /// The bundled ALARM network.
    fn alarm() -> BayesNet {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/alarm.bif");
        crate::pgm::io::bif::read(&path).unwrap()
    }

    /// `n` cases sampled from `net` with seed `seed`, each cell missing with probability
    /// `rate` (draws from `holes`).
    fn holed(net: &BayesNet, seed: u64, n: usize, holes: u64, rate: f64) -> Vec<Vec<Option<usize>>> {
        let mut rng = bel_kernels::philox::Sequence::new(holes);
        let mut data = full(net, seed, n);
        for s in data.iter_mut().flatten() {
            if rng.uniform() < rate {
                *s = None;
            }
        }
        data
    }

    #[test]
    fn complete_data_gives_the_normalised_counts() {
        let net = triangle();
        let data = full(&net, 3, 500);
        for alpha in [0.0, 1.5] {
            let opts = ParameterOptions { pseudo_count: alpha, ..ParameterOptions::default() };
            let learned = learn_parameters(&net, &data, &opts).unwrap();
            assert_eq!(learned.iterations, 0);
            // P(C = s1 | A = s0) counted by hand.
            let a0: Vec<_> = data.iter().filter(|x| x[0] == Some(0)).collect();
            let c1 = a0.iter().filter(|x| x[2] == Some(1)).count() as f64;
            let want = (c1 + alpha) / (a0.len() as f64 + 2.0 * alpha);
            assert!((learned.net.cpts[2].table[1] - want).abs() < 1e-12, "{alpha}: {want}");
            // The log-likelihood is that of the learned tables.
            let cards = net.cardinalities();
            let ll: f64 = data
                .iter()
                .map(|x| {
                    let x: Vec<usize> = x.iter().map(|s| s.unwrap()).collect();
                    learned
                        .net
                        .cpts
                        .iter()
                        .map(|c| c.table[family_index(&c.parents, c.child, &cards, &x)].ln())
                        .sum::<f64>()
                })
                .sum();
            assert!((learned.log_likelihoods[0] - ll).abs() < 1e-9 * ll.abs());
        }
    }

    #[test]
    fn no_iteration_scores_the_given_tables() {
        let net = triangle();
        let data = full(&net, 4, 200);
        let opts = ParameterOptions { iterations: 0, ..ParameterOptions::default() };
        let scored = learn_parameters(&net, &data, &opts).unwrap();
        assert_eq!(scored.net, net);
        let want = data_log_likelihood(&net, &data).unwrap();
        assert_eq!(scored.log_likelihoods, vec![want]);
        // The ML tables fit the data at least as well.
        let ml = learn_parameters(&net, &data, &ParameterOptions::default()).unwrap();
        assert!(ml.log_likelihoods[0] > want);
    }

    #[test]
    fn a_row_no_case_reaches_is_uniform() {
        let net = triangle();
        let data = vec![vec![Some(0), Some(1), Some(0)]; 4];
        let learned = learn_parameters(&net, &data, &ParameterOptions::default()).unwrap();
        // B's row for A = s1, C = s1 is never seen.
        assert_eq!(&learned.net.cpts[1].table[9..12], &[1.0 / 3.0; 3]);
        assert_eq!(&learned.net.cpts[1].table[0..3], &[0.0, 1.0, 0.0]);
    }

    /// The E-step's expected counts against brute force: P(family state | case) summed over
    /// the cases, by enumerating every joint state.
    #[test]
    fn expected_counts_equal_enumeration() {
        let net = triangle();
        let cards = net.cardinalities();
        let mut data = full(&net, 5, 40);
        for (i, row) in data.iter_mut().enumerate() {
            row[i % 3] = None;
            if i % 4 == 0 {
                row[(i + 1) % 3] = None;
            }
        }
        let (counts, ll) = Cases::group(&data).expected_counts(&net, None).unwrap();
        let mut want = zero_counts(&net);
        let mut want_ll = 0.0;
        for row in &data {
            let mut joint = Vec::new();
            for a in 0..2 {
                for b in 0..3 {
                    for c in 0..2 {
                        let x = [a, b, c];
                        if row.iter().zip(&x).all(|(o, s)| o.is_none_or(|o| o == *s)) {
                            let p: f64 = net
                                .cpts
                                .iter()
                                .map(|cpt| cpt.table[family_index(&cpt.parents, cpt.child, &cards, &x)])
                                .product();
                            joint.push((x, p));
                        }
                    }
                }
            }
            let total: f64 = joint.iter().map(|(_, p)| p).sum();
            want_ll += total.ln();
            for (x, p) in joint {
                for (cpt, w) in net.cpts.iter().zip(&mut want) {
                    w[family_index(&cpt.parents, cpt.child, &cards, &x)] += p / total;
                }
            }
        }
        for (c, w) in counts.iter().flatten().zip(want.iter().flatten()) {
            assert!((c - w).abs() < 1e-12, "{c} vs {w}");
        }
        assert!((ll - want_ll).abs() < 1e-10, "{ll} vs {want_ll}");
    }

    /// A case missing one value: its Markov blanket's posterior and `ln P` equal the
    /// junction tree's on ALARM, for every variable of 30 sampled cases.
    #[test]
    fn one_missing_value_is_its_markov_blankets_posterior() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/alarm.bif");
        let net = crate::pgm::io::bif::read(&path).unwrap();
        let jt = JunctionTree::build(&net).unwrap();
        let blanket = Blanket::of(&net);
        for x in net.sample(9, 30).unwrap() {
            for h in 0..x.len() {
                let row: Vec<Option<usize>> = x.iter().enumerate().map(|(v, &s)| (v != h).then_some(s)).collect();
                assert_eq!(Blanket::single_missing(&row), Some(h));
                let (posterior, log_prob) = blanket.posterior(&net, &row, h).unwrap();
                let given: Vec<(usize, usize)> =
                    row.iter().enumerate().filter_map(|(v, s)| s.map(|s| (v, s))).collect();
                let want = jt.calibrate_states(&given).unwrap();
                assert!(
                    (log_prob - want.log_prob_evidence).abs() < 1e-9,
                    "{h}: {log_prob} vs {}",
                    want.log_prob_evidence
                );
                for (p, q) in posterior.iter().zip(&want.marginals[h]) {
                    assert!((p - q).abs() < 1e-12, "{h}: {posterior:?} vs {:?}", want.marginals[h]);
                }
            }
        }
        assert_eq!(Blanket::single_missing(&[None, Some(0), None]), None);
        assert_eq!(Blanket::single_missing(&[Some(1), Some(0)]), None);
    }

    /// With a pseudo-count EM climbs the log posterior to its fixed point: one more iteration
    /// from the learned tables gains less than the tolerance. It stopped at the second
    /// iteration on ALARM before, where `ln P(data)` first fell.
    #[test]
    fn with_a_pseudo_count_em_runs_to_the_posteriors_fixed_point() {
        let net = alarm();
        let data = holed(&net, 8, 2000, 4, 0.2);
        let opts = ParameterOptions { pseudo_count: 1.0, ..ParameterOptions::default() };
        let learned = learn_parameters(&net, &data, &opts).unwrap();
        assert!(learned.converged);
        let objective = |n: &BayesNet| data_log_likelihood(n, &data).unwrap() + log_prior(n);
        let once_more = learn_parameters(&learned.net, &data, &ParameterOptions { iterations: 1, ..opts }).unwrap().net;
        let gain = objective(&once_more) - objective(&learned.net);
        assert!((0.0..opts.tolerance * data.len() as f64).contains(&gain), "one more iteration gains {gain}");
        assert!(learned.iterations > 5, "{} iterations", learned.iterations);
    }

    /// Cases missing several values on a junction tree over those values alone: the same
    /// expected counts and `ln P` as ALARM's own tree (which ALARM's cases use, its tree being
    /// small), and WATER's large tree is where the restricted ones are used.
    #[test]
    fn restricted_trees_give_the_networks_expected_counts() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks");
        let alarm = crate::pgm::io::bif::read(&dir.join("alarm.bif")).unwrap();
        let mut rng = bel_kernels::philox::Sequence::new(6);
        let mut data = full(&alarm, 12, 40);
        for row in &mut data {
            let holes = 2 + rng.below(7) as usize;
            for _ in 0..holes {
                let v = rng.below(row.len() as u64) as usize;
                row[v] = None;
            }
        }
        let cards = alarm.cardinalities();
        let jt = JunctionTree::build(&alarm).unwrap();
        assert!(!restricted::large(&jt, &cards) && restricted::few(3));
        let (want, want_ll) = Cases::group(&data).expected_counts(&alarm, None).unwrap();
        let mut counts = zero_counts(&alarm);
        let mut ll = 0.0;
        for row in &data {
            let r = Restricted::of(&alarm, row).unwrap();
            let (tables, log_prob) = r.calibrate().unwrap().unwrap();
            r.add_counts(&tables, 1.0, &mut counts);
            ll += log_prob;
        }
        for (c, w) in counts.iter().flatten().zip(want.iter().flatten()) {
            assert!((c - w).abs() < 1e-9, "{c} vs {w}");
        }
        assert!((ll - want_ll).abs() < 1e-9 * want_ll.abs(), "{ll} vs {want_ll}");
        let water = crate::pgm::io::bif::read(&dir.join("water.bif")).unwrap();
        assert!(restricted::large(&JunctionTree::build(&water).unwrap(), &water.cardinalities()));
    }

    /// The E-step's cases for the network's tree as one batch on the engine's plan (here its
    /// f64 twin, on ALARM, a mix of cases missing one value and several): the same expected
    /// counts and `ln P(data)` as propagating each on the host.
    #[test]
    fn batched_cases_give_the_hosts_expected_counts() {
        let alarm = alarm();
        let cases = Cases::group(&holed(&alarm, 13, 300, 9, 0.1));
        let propagation = Propagation::new(&alarm, cases.incomplete.iter().map(|(r, _)| r.as_slice()), None).unwrap();
        let batched = cases.incomplete.iter().filter(|(r, _)| propagation.on_tree(r)).count();
        assert!(batched > 50 && batched < cases.incomplete.len(), "{batched} of {}", cases.incomplete.len());
        let (want, want_ll) = cases.expected_counts(&alarm, None).unwrap();
        let (got, ll) = cases.expected_counts(&alarm, Some(&Engine::cpu())).unwrap();
        for (c, w) in got.iter().flatten().zip(want.iter().flatten()) {
            assert!((c - w).abs() < 1e-9, "{c} vs {w}");
        }
        assert!((ll - want_ll).abs() < 1e-9 * want_ll.abs(), "{ll} vs {want_ll}");
    }

    #[test]
    fn em_climbs_and_recovers_the_tables_from_data_with_holes() {
        let net = triangle();
        let mut data = full(&net, 11, 20_000);
        // A third of the cells missing, completely at random.
        let mut rng = bel_kernels::philox::Sequence::new(2);
        for cell in data.iter_mut().flatten() {
            if rng.uniform() < 1.0 / 3.0 {
                *cell = None;
            }
        }
        let opts = ParameterOptions { start: Start::Random(4), tolerance: 1e-9, ..ParameterOptions::default() };
        let learned = learn_parameters(&net, &data, &opts).unwrap();
        assert!(learned.converged && learned.iterations > 2, "{} iterations", learned.iterations);
        for w in learned.log_likelihoods.windows(2) {
            assert!(w[1] >= w[0] - 1e-9 * w[0].abs(), "{:?}", learned.log_likelihoods);
        }
        let err = learned
            .net
            .cpts
            .iter()
            .flat_map(|c| &c.table)
            .zip(net.cpts.iter().flat_map(|c| &c.table))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 0.03, "largest CPT error {err}");
    }

    #[test]
    fn complete_data_is_one_m_step_of_em() {
        let net = triangle();
        let data = full(&net, 8, 300);
        let closed = learn_parameters(&net, &data, &ParameterOptions::default()).unwrap();
        // One extra case with everything missing changes no count's ratio but forces EM.
        let mut holes = data.clone();
        holes.push(vec![None; 3]);
        let em = learn_parameters(
            &closed.net,
            &holes,
            &ParameterOptions { iterations: 1, tolerance: 0.0, ..ParameterOptions::default() },
        )
        .unwrap();
        // The empty case's expected counts are the tables themselves, so the ML tables are a
        // fixed point: one iteration returns them.
        for (a, b) in em.net.cpts.iter().flat_map(|c| &c.table).zip(closed.net.cpts.iter().flat_map(|c| &c.table)) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let net = triangle();
        let opts = ParameterOptions::default();
        assert!(learn_parameters(&net, &[], &opts).is_err());
        assert!(learn_parameters(&net, &[vec![Some(0), Some(0)]], &opts).is_err());
        let e = learn_parameters(&net, &[vec![Some(0), Some(3), Some(0)]], &opts).unwrap_err();
        assert!(e.to_string().contains("state 3 of B"), "{e}");
        let neg = ParameterOptions { pseudo_count: -1.0, ..opts };
        assert!(learn_parameters(&net, &[vec![Some(0), Some(0), Some(0)]], &neg).is_err());
        // Starting tables that rule a case out: P(B = s0 | A = s0, C = s0) = 0.
        let mut zero = net.clone();
        zero.cpts[1].table[0..3].copy_from_slice(&[0.0, 0.5, 0.5]);
        let data = [vec![Some(0), Some(0), Some(0)], vec![Some(1), None, None]];
        let e = learn_parameters(&zero, &data, &opts).unwrap_err();
        assert!(e.to_string().contains("probability 0"), "{e}");
    }
}
