//! The structure of a discrete Bayesian network from cases in which values may be missing:
//! tabu search over DAGs (add, delete or reverse one arc, a bound on the parents per variable,
//! acyclicity kept) scored by BIC or BDeu, with random restarts, inside structural EM
//! (Friedman, "Learning belief networks in the presence of missing values and hidden
//! variables", ICML 1997).
//!
//! Structural EM alternates an E-step, the current network's posterior over each incomplete
//! case's missing values, with a structure search on the expected counts it implies, and
//! re-fits the parameters of the structure found by parametric EM
//! ([`super::parameters::learn_parameters`]). Counts of a family that is not a clique of the
//! current network cannot be read off its junction tree, so the E-step represents the posterior
//! by completions: each incomplete case propagated once, then `completions` joint draws of its
//! missing values from the calibrated clique tables (root clique first, each next clique
//! conditioned on the variables already drawn, which is exact by the running intersection
//! property), each weighing `1 / completions`. The expected counts are therefore exact in
//! expectation (the Monte Carlo E-step of stochastic EM) rather than exact; with complete data
//! there is no E-step and the search runs once. Family scores are cached per search, keyed by
//! the child and its parent set.

use std::collections::HashMap;

use rayon::prelude::*;

use crate::pgm::infer::junction_tree::JunctionTree;
use crate::pgm::learn::parameters::{
    CasePosterior, ParameterOptions, Propagation, Start, data_log_likelihood as log_likelihood, learn_parameters,
};
use crate::pgm::model::network::{BayesNet, Cpt, Variable};
use crate::runtime::{Result, invalid};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StructureOptions {
    /// Most parents a variable may have.
    pub max_parents: usize,
    /// Restarts of the search from the best structure with `restart_moves` random legal moves
    /// applied; the best structure of all is kept.
    pub restarts: usize,
    pub restart_moves: usize,
    /// Moves in a row without a new best after which a tabu search stops.
    pub tabu_patience: usize,
    /// Structural EM iterations at most (incomplete data).
    pub iterations: usize,
    /// Draws of each incomplete case's missing values per E-step.
    pub completions: usize,
    /// Added to every CPT cell's count when the learned structure's tables are fitted (the
    /// search scores raw counts); above 0 no table has a zero for a case never seen.
    pub pseudo_count: f64,
    pub seed: u64,
    /// What the search maximises.
    pub score: Score,
}

/// A decomposable structure score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Score {
    /// The Bayesian information criterion: log-likelihood less `ln N / 2` per free parameter.
    Bic,
    /// The BDeu score (Heckerman, Geiger & Chickering 1995): the log marginal likelihood of the
    /// data under uniform Dirichlet priors of equivalent sample size `ess`, spread evenly over
    /// each family's cells, so that Markov-equivalent graphs score the same.
    Bdeu { ess: f64 },
}

impl Score {
    /// `bic`, `bdeu` (equivalent sample size 1) or `bdeu:ESS`.
    pub fn parse(text: &str) -> Result<Score> {
        match text {
            "bic" => Ok(Score::Bic),
            "bdeu" => Ok(Score::Bdeu { ess: 1.0 }),
            _ => match text.strip_prefix("bdeu:").map(str::parse::<f64>) {
                Some(Ok(ess)) if ess.is_finite() && ess > 0.0 => Ok(Score::Bdeu { ess }),
                _ => Err(invalid(format!(
                    "structure score {text:?}: use bic, bdeu or bdeu:ESS with a positive equivalent sample size"
                ))),
            },
        }
    }
}

impl Default for StructureOptions {
    fn default() -> Self {
        StructureOptions {
            max_parents: 3,
            restarts: 20,
            restart_moves: 4,
            tabu_patience: 20,
            iterations: 10,
            completions: 8,
            pseudo_count: 0.0,
            seed: 1,
            score: Score::Bic,
        }
    }
}

/// A learned network and how it was reached.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnedStructure {
    pub net: BayesNet,
    /// The score ([`StructureOptions::score`]) of [`LearnedStructure::net`]'s structure on the
    /// last E-step's counts (on the data for complete data).
    pub score: f64,
    /// Per structural EM iteration: (score of the structure it started from, score of the
    /// structure it found), both on that iteration's expected counts.
    pub iterations: Vec<(f64, f64)>,
    /// `ln P(data)` under the returned network (by its junction tree).
    pub log_likelihood: f64,
}

/// Weighted complete cases: the data, or an E-step's completions of it, identical rows merged.
/// The rows are also held by column, which is how a family's counts read them: a structure
/// search scores thousands of families, and each pass down a few columns of small integers
/// is several times faster than one through every row's whole vector.
#[derive(Clone, Debug, Default)]
pub struct Counts {
    rows: Vec<(Vec<usize>, f64)>,
    /// `columns[v][i]`: variable v's state in row i.
    columns: Vec<Vec<u32>>,
    weights: Vec<f64>,
    total: f64,
}

impl Counts {
    /// Weighted complete rows (state indices in the variables' order), identical ones merged.
    pub fn from_rows(rows: impl IntoIterator<Item = (Vec<usize>, f64)>) -> Counts {
        // Sorted (stably, so equal rows keep their order and their weights add up as they
        // came), then equal neighbours merged: a fixed order, and no hashing of whole rows.
        let mut sorted: Vec<(Vec<usize>, f64)> = rows.into_iter().collect();
        sorted.sort_by(|a, b| a.0.cmp(&b.0));
        let mut rows: Vec<(Vec<usize>, f64)> = Vec::with_capacity(sorted.len());
        for (r, w) in sorted {
            match rows.last_mut() {
                Some(last) if last.0 == r => last.1 += w,
                _ => rows.push((r, w)),
            }
        }
        let total = rows.iter().map(|r| r.1).sum();
        let width = rows.first().map_or(0, |r| r.0.len());
        let columns = (0..width).map(|v| rows.iter().map(|(x, _)| x[v] as u32).collect()).collect();
        let weights = rows.iter().map(|r| r.1).collect();
        Counts { rows, columns, weights, total }
    }

    /// The weighted rows, in a fixed order.
    pub(crate) fn rows(&self) -> &[(Vec<usize>, f64)] {
        &self.rows
    }

    /// One family's counts, `n[row_of(parents) * r + child state]`, each cell summed over the
    /// rows in their order (as the parameter learner's `family_index` on every row would).
    fn family_counts(&self, cards: &[usize], child: usize, parents: &[usize]) -> Vec<f64> {
        let q: usize = parents.iter().map(|&p| cards[p]).product();
        let mut n = vec![0.0; q * cards[child]];
        if self.weights.is_empty() {
            return n;
        }
        // 32-bit indices where the table allows (every family a search meets): the
        // multiply-adds then run eight to a vector register instead of four.
        if let Ok(cells) = u32::try_from(n.len()) {
            let mut index = vec![0u32; self.weights.len()];
            for &v in parents.iter().chain([&child]) {
                let k = cards[v] as u32;
                index.iter_mut().zip(&self.columns[v]).for_each(|(i, &s)| *i = *i * k + s);
            }
            debug_assert!(index.iter().all(|&i| i < cells));
            add_weights(&mut n, &index, &self.weights, |i| i as usize);
            return n;
        }
        let mut index = vec![0usize; self.weights.len()];
        for &v in parents.iter().chain([&child]) {
            let k = cards[v];
            index.iter_mut().zip(&self.columns[v]).for_each(|(i, &s)| *i = *i * k + s as usize);
        }
        add_weights(&mut n, &index, &self.weights, |i| i);
        n
    }

    /// One family's score. BIC: `sum N_jk ln(N_jk / N_j) - (ln N / 2) (r - 1) q`; BDeu:
    /// `sum_j [lnG(a_j) - lnG(a_j + N_j)] + sum_jk [lnG(a_jk + N_jk) - lnG(a_jk)]` with
    /// `a_j = ess / q` and `a_jk = ess / (q r)` (lnG: libm's lgamma).
    fn family_score(&self, cards: &[usize], child: usize, parents: &[usize], score: Score) -> f64 {
        let r = cards[child];
        let q: usize = parents.iter().map(|&p| cards[p]).product();
        let n = self.family_counts(cards, child, parents);
        match score {
            Score::Bic => {
                let fit: f64 = n
                    .chunks_exact(r)
                    .map(|row| {
                        let nj: f64 = row.iter().sum();
                        row.iter().filter(|&&c| c > 0.0).map(|&c| c * (c / nj).ln()).sum::<f64>()
                    })
                    .sum();
                fit - 0.5 * self.total.max(1.0).ln() * ((r - 1) * q) as f64
            }
            Score::Bdeu { ess } => {
                let (aj, ajk) = (ess / q as f64, ess / (q * r) as f64);
                n.chunks_exact(r)
                    .map(|row| {
                        let nj: f64 = row.iter().sum();
                        libm::lgamma(aj) - libm::lgamma(aj + nj)
                            + row.iter().map(|&c| libm::lgamma(ajk + c) - libm::lgamma(ajk)).sum::<f64>()
                    })
                    .sum()
            }
        }
    }
}

/// `n[index[i]] += weights[i]` for every row i, in four interleaved partial tables summed at
/// the end. The rows are sorted, so runs of them land in one cell, and one table made each add
/// wait for the one before (a chain of dependent adds was half of a BAT search's time); four
/// independent chains keep the adder busy. The order is fixed, so the sums are deterministic.
fn add_weights<T: Copy>(n: &mut [f64], index: &[T], weights: &[f64], at: impl Fn(T) -> usize) {
    let cells = n.len();
    let mut part = vec![0.0; 4 * cells];
    let (a, rest) = part.split_at_mut(cells);
    let (b, rest) = rest.split_at_mut(cells);
    let (c, d) = rest.split_at_mut(cells);
    let (rows, tail) = index.split_at(index.len() / 4 * 4);
    for (i, w) in rows.chunks_exact(4).zip(weights.chunks_exact(4)) {
        a[at(i[0])] += w[0];
        b[at(i[1])] += w[1];
        c[at(i[2])] += w[2];
        d[at(i[3])] += w[3];
    }
    for (&i, &w) in tail.iter().zip(&weights[rows.len()..]) {
        a[at(i)] += w;
    }
    for (k, x) in n.iter_mut().enumerate() {
        *x += (a[k] + b[k]) + (c[k] + d[k]);
    }
}

/// BIC of the structure given by `parents` (one parent list per variable) on `counts`.
pub fn bic(cards: &[usize], parents: &[Vec<usize>], counts: &Counts) -> f64 {
    structure_score(cards, parents, counts, Score::Bic)
}

/// `score` of the structure given by `parents` (one parent list per variable) on `counts`.
pub fn structure_score(cards: &[usize], parents: &[Vec<usize>], counts: &Counts, score: Score) -> f64 {
    families_score(cards, parents, counts, score, 0)
}

/// `score` of the families of variables `fixed..`: the part of a structure a search with
/// `fixed` given roots moves (see [`search`]).
pub(crate) fn families_score(
    cards: &[usize],
    parents: &[Vec<usize>],
    counts: &Counts,
    score: Score,
    fixed: usize,
) -> f64 {
    (fixed..parents.len()).map(|v| counts.family_score(cards, v, &parents[v], score)).sum()
}

/// The structural Hamming distance between two DAGs over the same variables: the arcs one has
/// and the other lacks, a reversed arc counting once.
pub fn structural_hamming(a: &[Vec<usize>], b: &[Vec<usize>]) -> usize {
    let arcs = |g: &[Vec<usize>]| -> Vec<(usize, usize)> {
        g.iter().enumerate().flat_map(|(v, ps)| ps.iter().map(move |&p| (p, v))).collect()
    };
    let (ea, eb) = (arcs(a), arcs(b));
    let linked = |e: &[(usize, usize)], (u, v): (usize, usize)| e.contains(&(u, v)) || e.contains(&(v, u));
    let mut d = 0;
    for &(u, v) in &ea {
        if !linked(&eb, (u, v)) || !eb.contains(&(u, v)) {
            d += 1;
        }
    }
    d + eb.iter().filter(|&&(u, v)| !linked(&ea, (u, v))).count()
}

/// Learns a structure and its CPTs over `variables` from `data` (one row per case in the
/// variables' order, `None` where missing); `max_parents` 0 learns the empty graph. Errors as
/// [`learn_parameters`] does, and on zero completions.
pub fn learn_structure(
    variables: &[Variable],
    data: &[Vec<Option<usize>>],
    opts: &StructureOptions,
) -> Result<LearnedStructure> {
    let empty = vec![Vec::new(); variables.len()];
    let start = with_structure(variables, &empty);
    // The empty graph's parameters: each variable's observed frequencies (learn_parameters
    // checks the data).
    let start = learn_parameters(
        &start,
        data,
        &ParameterOptions { iterations: 1, pseudo_count: opts.pseudo_count, ..ParameterOptions::default() },
    )?
    .net;
    learn_structure_from(start, data, opts)
}

/// Structural EM from `start` (its graph and tables: the first E-step's model), which names
/// the variables; [`learn_structure`] starts from the empty graph, hidden-variable discovery
/// from a graph with the hidden variable in it.
pub fn learn_structure_from(
    start: BayesNet,
    data: &[Vec<Option<usize>>],
    opts: &StructureOptions,
) -> Result<LearnedStructure> {
    if opts.completions == 0 {
        return Err(invalid("structural EM needs at least one completion per incomplete case"));
    }
    start.validate()?;
    let variables = start.variables.clone();
    let cards = start.cardinalities();
    let mut net = start;
    let fit = |structure: &BayesNet, iterations: usize| {
        learn_parameters(
            structure,
            data,
            &ParameterOptions {
                iterations,
                start: Start::Given,
                pseudo_count: opts.pseudo_count,
                ..ParameterOptions::default()
            },
        )
    };
    let complete = data.iter().all(|r| r.iter().all(Option::is_some));
    let mut rng = bel_kernels::philox::Sequence::new(opts.seed);
    let mut history = Vec::new();
    let mut score = f64::NEG_INFINITY;
    for iteration in 0..opts.iterations.max(1) {
        let counts = if complete {
            Counts::from_rows(data.iter().map(|r| (r.iter().map(|s| s.unwrap()).collect(), 1.0)))
        } else {
            complete_cases(&net, data, opts.completions, opts.seed.wrapping_add(iteration as u64))?
        };
        let current = parents_of(&net);
        let before = structure_score(&cards, &current, &counts, opts.score);
        let (found, after) = search(&cards, &current, &counts, opts, 0, &mut rng);
        history.push((before, after));
        score = after;
        let changed = found != current;
        let fitted = with_counts(&variables, &found, &counts, opts.pseudo_count);
        // Parametric EM from the completed data's estimates.
        net = if complete { fitted } else { fit(&fitted, 20)?.net };
        if complete || !changed {
            break;
        }
    }
    let log_likelihood = log_likelihood(&net, data)?;
    Ok(LearnedStructure { net, score, iterations: history, log_likelihood })
}

fn parents_of(net: &BayesNet) -> Vec<Vec<usize>> {
    net.cpts.iter().map(|c| c.parents.clone()).collect()
}

/// A network over `variables` with these parent lists and uniform tables.
fn with_structure(variables: &[Variable], parents: &[Vec<usize>]) -> BayesNet {
    let cards: Vec<usize> = variables.iter().map(|v| v.states.len()).collect();
    let cpts = parents
        .iter()
        .enumerate()
        .map(|(v, ps)| {
            let rows: usize = ps.iter().map(|&p| cards[p]).product();
            Cpt { child: v, parents: ps.clone(), table: vec![1.0 / cards[v] as f64; rows * cards[v]] }
        })
        .collect();
    BayesNet { name: "learned".into(), variables: variables.to_vec(), cpts }
}

/// The tables of a structure on weighted complete rows, `pseudo_count` added to every cell
/// (0: maximum likelihood; a row no case reaches is uniform).
pub(crate) fn with_counts(
    variables: &[Variable],
    parents: &[Vec<usize>],
    counts: &Counts,
    pseudo_count: f64,
) -> BayesNet {
    let mut net = with_structure(variables, parents);
    let cards: Vec<usize> = variables.iter().map(|v| v.states.len()).collect();
    for cpt in &mut net.cpts {
        let r = cards[cpt.child];
        let n = counts.family_counts(&cards, cpt.child, &cpt.parents);
        for (row, c) in cpt.table.chunks_exact_mut(r).zip(n.chunks_exact(r)) {
            let total: f64 = c.iter().map(|x| x + pseudo_count).sum();
            if total > 0.0 {
                row.iter_mut().zip(c).for_each(|(p, x)| *p = (x + pseudo_count) / total);
            }
        }
    }
    net
}

/// The E-step: every distinct incomplete case's missing values drawn `k` times from `net`'s
/// posterior, each completion weighing `multiplicity / k`; complete cases as they are.
pub(crate) fn complete_cases(net: &BayesNet, data: &[Vec<Option<usize>>], k: usize, seed: u64) -> Result<Counts> {
    complete_cases_on(&Propagation::new(net, data.iter().map(Vec::as_slice), None)?, data, k, seed)
}

/// [`complete_cases`] with the cases propagated by `propagation`: one missing value drawn from
/// its Markov blanket (the draw the tree's clique would give, up to rounding), several from a
/// restricted tree or the network's, clique by clique.
pub(crate) fn complete_cases_on(
    propagation: &Propagation,
    data: &[Vec<Option<usize>>],
    k: usize,
    seed: u64,
) -> Result<Counts> {
    let cards = propagation.net.cardinalities();
    let mut distinct: HashMap<&[Option<usize>], f64> = HashMap::new();
    for r in data {
        *distinct.entry(r.as_slice()).or_insert(0.0) += 1.0;
    }
    let mut cases: Vec<(&[Option<usize>], f64)> = distinct.into_iter().collect();
    cases.sort_by(|a, b| a.0.cmp(b.0));
    let rows: Vec<Vec<(Vec<usize>, f64)>> = cases
        .par_iter()
        .enumerate()
        .map(|(i, &(row, n))| {
            if let Some(full) = row.iter().copied().collect::<Option<Vec<usize>>>() {
                return Ok(vec![(full, n)]);
            }
            let mut rng = bel_kernels::philox::Sequence::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let (posterior, _) = propagation
                .case(row)?
                .ok_or_else(|| invalid(format!("distinct case {i} has probability 0 under the current network")))?;
            let given: Vec<usize> = row.iter().map(|s| s.unwrap_or(0)).collect();
            let mut draw = || match &posterior {
                CasePosterior::Blanket { h, posterior } => {
                    let mut x = given.clone();
                    x[*h] = pick(posterior, &mut rng);
                    x
                }
                CasePosterior::Restricted { tree, tables } => {
                    let mut x = given.clone();
                    let drawn = draw_completion(&tree.jt, &tree.cards, tables, &mut rng);
                    tree.missing.iter().zip(drawn).for_each(|(&v, s)| x[v] = s);
                    x
                }
                CasePosterior::Tree { tables } => draw_completion(
                    propagation.tree().expect("the tree a posterior came from"),
                    &cards,
                    tables,
                    &mut rng,
                ),
            };
            Ok((0..k).map(|_| (draw(), n / k as f64)).collect())
        })
        .collect::<Result<_>>()?;
    Ok(Counts::from_rows(rows.into_iter().flatten()))
}

/// An index drawn with probability proportional to `weights` (not all zero) from one uniform.
fn pick(weights: &[f64], rng: &mut bel_kernels::philox::Sequence) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = rng.uniform() * total;
    // The last entry of positive weight, if rounding leaves u above the total.
    let mut chosen = weights.iter().rposition(|&w| w > 0.0).unwrap_or(0);
    for (k, &w) in weights.iter().enumerate() {
        if w > 0.0 {
            u -= w;
            if u <= 0.0 {
                chosen = k;
                break;
            }
        }
    }
    chosen
}

/// One joint draw of every variable from calibrated clique tables: cliques root first, each
/// entry chosen among those agreeing with the variables already drawn. Those entries are one
/// strided block of the clique's table (the drawn variables' states fix their digits), so a
/// clique costs the states of its new variables, not its whole table: on a DBN unrolled over
/// 100 slices the whole-table scan was all of the E-step's time.
fn draw_completion(
    jt: &JunctionTree,
    cards: &[usize],
    tables: &[Vec<f64>],
    rng: &mut bel_kernels::philox::Sequence,
) -> Vec<usize> {
    let mut x: Vec<Option<usize>> = vec![None; cards.len()];
    let mut weights = Vec::new();
    for &c in jt.schedule() {
        let vars = &jt.cliques()[c];
        // Row-major, the last variable fastest.
        let mut strides = vec![1usize; vars.len()];
        for i in (0..vars.len().saturating_sub(1)).rev() {
            strides[i] = strides[i + 1] * cards[vars[i + 1]];
        }
        let base: usize = vars.iter().zip(&strides).filter_map(|(&v, &s)| x[v].map(|state| state * s)).sum();
        let free: Vec<usize> = (0..vars.len()).filter(|&i| x[vars[i]].is_none()).collect();
        if free.is_empty() {
            continue;
        }
        // The block's entries in mixed-radix order over the free variables, the last fastest.
        let block: usize = free.iter().map(|&i| cards[vars[i]]).product();
        weights.clear();
        let mut digits = vec![0usize; free.len()];
        let mut offset = base;
        for _ in 0..block {
            weights.push(tables[c][offset]);
            for (d, &i) in free.iter().enumerate().rev() {
                digits[d] += 1;
                offset += strides[i];
                if digits[d] < cards[vars[i]] {
                    break;
                }
                offset -= digits[d] * strides[i];
                digits[d] = 0;
            }
        }
        let mut chosen = pick(&weights, rng);
        for &i in free.iter().rev() {
            let k = cards[vars[i]];
            x[vars[i]] = Some(chosen % k);
            chosen /= k;
        }
    }
    x.into_iter().map(|s| s.unwrap_or(0)).collect()
}

/// Tabu search from `start` with random restarts; returns the best structure and its score.
/// Variables below `fixed` are given roots: they get no parents and their families are not
/// scored, but they may be parents of the others. A 2TBN's transition is such a search over
/// two slices, the previous slice's variables fixed (see [`crate::dbn::structure`]).
pub(crate) fn search(
    cards: &[usize],
    start: &[Vec<usize>],
    counts: &Counts,
    opts: &StructureOptions,
    fixed: usize,
    rng: &mut bel_kernels::philox::Sequence,
) -> (Vec<Vec<usize>>, f64) {
    let mut cache = FamilyCache { scores: vec![HashMap::new(); cards.len()], counts, cards, score: opts.score };
    let mut best = climb(start.to_vec(), opts, fixed, &mut cache);
    for _ in 0..opts.restarts {
        let mut g = best.0.clone();
        for _ in 0..opts.restart_moves {
            let moves = legal_moves(&g, opts.max_parents, fixed);
            if moves.is_empty() {
                break;
            }
            g = apply(&g, moves[rng.below(moves.len() as u64) as usize]);
        }
        let found = climb(g, opts, fixed, &mut cache);
        if found.1 > best.1 + 1e-9 {
            best = found;
        }
    }
    best
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Move {
    Add(usize, usize),
    Delete(usize, usize),
    Reverse(usize, usize),
}

fn apply(g: &[Vec<usize>], m: Move) -> Vec<Vec<usize>> {
    let mut g = g.to_vec();
    let add = |g: &mut Vec<Vec<usize>>, u: usize, v: usize| {
        g[v].push(u);
        g[v].sort_unstable();
    };
    match m {
        Move::Add(u, v) => add(&mut g, u, v),
        Move::Delete(u, v) => g[v].retain(|&p| p != u),
        Move::Reverse(u, v) => {
            g[v].retain(|&p| p != u);
            add(&mut g, v, u);
        }
    }
    g
}

/// `reach[a][b]`: whether `b` is reachable from `a` along one or more arcs of `g` (parent
/// lists); one depth-first search per variable, so that the legality of all of a graph's
/// moves costs one pass instead of one search per move.
fn reachability(g: &[Vec<usize>]) -> Vec<Vec<bool>> {
    let n = g.len();
    let mut children = vec![Vec::new(); n];
    for (v, ps) in g.iter().enumerate() {
        for &p in ps {
            children[p].push(v);
        }
    }
    (0..n)
        .map(|from| {
            let mut seen = vec![false; n];
            let mut stack = children[from].clone();
            while let Some(a) = stack.pop() {
                if !std::mem::replace(&mut seen[a], true) {
                    stack.extend(&children[a]);
                }
            }
            seen
        })
        .collect()
}

/// The moves that keep `g` acyclic, within `max_parents`, and the variables below `fixed`
/// without parents.
fn legal_moves(g: &[Vec<usize>], max_parents: usize, fixed: usize) -> Vec<Move> {
    let n = g.len();
    let reach = reachability(g);
    let mut out = Vec::new();
    for v in fixed..n {
        for u in 0..n {
            if u == v {
                continue;
            }
            if g[v].contains(&u) {
                out.push(Move::Delete(u, v));
                // Reversing u -> v makes a cycle when u reaches v another way: through another
                // child of u (in a DAG no path from a child of u comes back through u -> v).
                let around = (0..n).any(|c| c != v && g[c].contains(&u) && reach[c][v]);
                if u >= fixed && g[u].len() < max_parents && !around {
                    out.push(Move::Reverse(u, v));
                }
            } else if !g[u].contains(&v) && g[v].len() < max_parents && !reach[v][u] {
                out.push(Move::Add(u, v));
            }
        }
    }
    out
}

/// A search's family scores, by child and parent set, on one set of counts.
struct FamilyCache<'a> {
    scores: Vec<HashMap<ParentSet, f64>>,
    counts: &'a Counts,
    cards: &'a [usize],
    score: Score,
}

/// A parent set as a cache key: a bit mask where the network has at most 64 variables (no
/// allocation, and hashing and comparing one word instead of a list: comparing lists was a
/// tenth of a BAT search's time), else the sorted list.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum ParentSet {
    Mask(u64),
    List(Vec<usize>),
}

impl ParentSet {
    fn of(ps: &[usize], variables: usize) -> ParentSet {
        if variables <= 64 {
            ParentSet::Mask(ps.iter().fold(0, |m, &p| m | 1 << p))
        } else {
            ParentSet::List(ps.to_vec())
        }
    }
}

impl FamilyCache<'_> {
    fn key(&self, ps: &[usize]) -> ParentSet {
        ParentSet::of(ps, self.cards.len())
    }

    /// Scores the families not yet cached, in parallel.
    fn fill<'f>(&mut self, families: impl IntoIterator<Item = (usize, &'f [usize])>) {
        let mut missing: Vec<(usize, &[usize])> =
            families.into_iter().filter(|(v, ps)| !self.scores[*v].contains_key(&self.key(ps))).collect();
        missing.sort_unstable();
        missing.dedup();
        let (counts, cards, score) = (self.counts, self.cards, self.score);
        let scored: Vec<f64> = missing.par_iter().map(|&(v, ps)| counts.family_score(cards, v, ps, score)).collect();
        for ((v, ps), x) in missing.into_iter().zip(scored) {
            let key = self.key(ps);
            self.scores[v].insert(key, x);
        }
    }

    fn get(&mut self, v: usize, ps: &[usize]) -> f64 {
        let key = self.key(ps);
        if let Some(&x) = self.scores[v].get(&key) {
            return x;
        }
        let x = self.counts.family_score(self.cards, v, ps, self.score);
        self.scores[v].insert(key, x);
        x
    }
}

/// A structure's hash, so that the tabu list compares one word before whole graphs.
fn fingerprint(g: &[Vec<usize>]) -> u64 {
    use std::hash::{BuildHasher, BuildHasherDefault, DefaultHasher};
    BuildHasherDefault::<DefaultHasher>::default().hash_one(g)
}

/// The families a move gives new parents: (child, its parents after the move), the reversed
/// arc's parent first.
fn moved_families(g: &[Vec<usize>], m: Move) -> Vec<(usize, Vec<usize>)> {
    let with = |v: usize, u: usize| {
        let mut ps = g[v].clone();
        ps.push(u);
        ps.sort_unstable();
        ps
    };
    let without = |v: usize, u: usize| g[v].iter().copied().filter(|&p| p != u).collect();
    match m {
        Move::Add(u, v) => vec![(v, with(v, u))],
        Move::Delete(u, v) => vec![(v, without(v, u))],
        Move::Reverse(u, v) => vec![(u, with(u, v)), (v, without(v, u))],
    }
}

/// Tabu search (the hill climbing of bnlearn's `tabu`): the best-scoring legal move whose
/// result is not among the last [`TABU_LENGTH`] structures visited, taken even when it lowers
/// the BIC, until `tabu_patience` moves in a row have not beaten the best structure seen,
/// which is returned. Plain greedy ascent stops at the first local optimum; on ALARM it left
/// the BIC 580 below the true graph's. Each step scores the families its moves make in
/// parallel first; the choice then reads the cache in the moves' order.
fn climb(
    mut g: Vec<Vec<usize>>,
    opts: &StructureOptions,
    fixed: usize,
    cache: &mut FamilyCache<'_>,
) -> (Vec<Vec<usize>>, f64) {
    let mut score: f64 = (fixed..g.len()).map(|v| cache.get(v, &g[v])).sum();
    let mut best = (g.clone(), score);
    let mut recent: std::collections::VecDeque<(u64, Vec<Vec<usize>>)> =
        std::collections::VecDeque::from([(fingerprint(&g), g.clone())]);
    let mut stale = 0;
    while stale <= opts.tabu_patience {
        let moves = legal_moves(&g, opts.max_parents, fixed);
        let made: Vec<Vec<(usize, Vec<usize>)>> = moves.iter().map(|&m| moved_families(&g, m)).collect();
        cache.fill(made.iter().flatten().map(|(v, ps)| (*v, ps.as_slice())));
        let mut ranked: Vec<(f64, usize)> = made
            .iter()
            .enumerate()
            .map(|(i, families)| (families.iter().map(|(v, ps)| cache.get(*v, ps) - cache.get(*v, &g[*v])).sum(), i))
            .collect();
        // The best move first, the earliest of equals; the first not tabu is taken.
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let pick = ranked.into_iter().map(|(delta, i)| (delta, apply(&g, moves[i]))).find(|(_, h)| {
            let f = fingerprint(h);
            !recent.iter().any(|(rf, r)| *rf == f && r == h)
        });
        let Some((delta, h)) = pick else { break };
        g = h;
        score += delta;
        recent.push_back((fingerprint(&g), g.clone()));
        if recent.len() > TABU_LENGTH {
            recent.pop_front();
        }
        if score > best.1 + 1e-9 {
            best = (g.clone(), score);
            stale = 0;
        } else {
            stale += 1;
        }
    }
    // The best structure's score summed afresh, free of the running sum's rounding.
    let exact = (fixed..best.0.len()).map(|v| cache.get(v, &best.0[v])).sum();
    (best.0, exact)
}

/// Structures a tabu search remembers and does not return to.
const TABU_LENGTH: usize = 100;

#[cfg(test)]
mod tests {
    use super::*;

    fn net(name: &str) -> BayesNet {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks").join(name);
        crate::pgm::io::bif::read(&path).unwrap()
    }

    fn rows(net: &BayesNet, seed: u64, n: usize) -> Vec<Vec<Option<usize>>> {
        net.sample(seed, n).unwrap().into_iter().map(|x| x.into_iter().map(Some).collect()).collect()
    }

    #[test]
    fn on_complete_data_the_learned_structure_scores_at_least_the_truth() {
        for (name, n) in [("asia.bif", 20_000), ("cancer.bif", 5_000), ("sachs.bif", 5_000)] {
            let truth = net(name);
            let data = rows(&truth, 3, n);
            let learned = learn_structure(&truth.variables, &data, &StructureOptions::default()).unwrap();
            let counts = Counts::from_rows(data.iter().map(|r| (r.iter().map(|s| s.unwrap()).collect(), 1.0)));
            let cards = truth.cardinalities();
            let true_score = bic(&cards, &parents_of(&truth), &counts);
            assert!(learned.score >= true_score - 1e-6, "{name}: learned {} < true {true_score}", learned.score);
            learned.net.validate().unwrap();
            assert!(learned.net.cpts.iter().all(|c| c.parents.len() <= 3));
            let shd = structural_hamming(&parents_of(&learned.net), &parents_of(&truth));
            assert!(shd <= truth.cpts.iter().map(|c| c.parents.len()).sum::<usize>() / 2 + 2, "{name}: SHD {shd}");
        }
    }

    /// With equivalent sample size 2 a binary variable's BDeu is the Beta(1, 1) marginal
    /// likelihood, N0! N1! / (N + 1)!; Markov-equivalent graphs score the same (BDeu's point),
    /// and on sampled data the search with BDeu scores at least the true graph.
    #[test]
    fn bdeu_is_the_dirichlet_marginal_likelihood_and_score_equivalent() {
        let one = Counts::from_rows([(vec![0], 2.0), (vec![1], 1.0)]);
        let got = structure_score(&[2], &[vec![]], &one, Score::Bdeu { ess: 2.0 });
        assert!((got - (2.0f64 / 24.0).ln()).abs() < 1e-12, "{got}");
        let truth = net("cancer.bif");
        let data = rows(&truth, 3, 3000);
        let counts = Counts::from_rows(data.iter().map(|r| (r.iter().map(|s| s.unwrap()).collect(), 1.0)));
        let cards = truth.cardinalities();
        let score = Score::Bdeu { ess: 10.0 };
        // Smoker -> Cancer -> Xray and its reversal Xray -> Cancer -> Smoker: one equivalence
        // class (the same skeleton, no v-structure).
        let (sm, c, x) = ["Smoker", "Cancer", "Xray"].map(|v| truth.variable_index(v).unwrap()).into();
        let mut chain = vec![Vec::new(); cards.len()];
        let mut reversed = chain.clone();
        (chain[c], chain[x]) = (vec![sm], vec![c]);
        (reversed[c], reversed[sm]) = (vec![x], vec![c]);
        let (a, b) =
            (structure_score(&cards, &chain, &counts, score), structure_score(&cards, &reversed, &counts, score));
        assert!((a - b).abs() < 1e-9 * a.abs(), "{a} vs {b}");
        let a = structure_score(&cards, &parents_of(&truth), &counts, score);
        let opts = StructureOptions { score, ..StructureOptions::default() };
        let learned = learn_structure(&truth.variables, &data, &opts).unwrap();
        assert!(learned.score >= a - 1e-6, "learned {} < true {a}", learned.score);
        assert!(Score::parse("bdeu:0").is_err() && Score::parse("bde").is_err());
        assert_eq!(Score::parse("bdeu:4").unwrap(), Score::Bdeu { ess: 4.0 });
    }

    #[test]
    fn structural_em_never_lowers_the_expected_score_and_finds_asia_from_holed_data() {
        let truth = net("asia.bif");
        let mut data = rows(&truth, 5, 10_000);
        let mut rng = bel_kernels::philox::Sequence::new(9);
        for cell in data.iter_mut().flatten() {
            if rng.uniform() < 0.2 {
                *cell = None;
            }
        }
        let learned = learn_structure(&truth.variables, &data, &StructureOptions::default()).unwrap();
        assert!(!learned.iterations.is_empty());
        for (i, (before, after)) in learned.iterations.iter().enumerate() {
            assert!(after >= before, "iteration {i}: {after} < {before}");
        }
        // Better than the empty graph and within a little of the true network on the data.
        let empty =
            learn_structure(&truth.variables, &data, &StructureOptions { max_parents: 0, ..Default::default() })
                .unwrap();
        let true_ll = log_likelihood(&truth, &data).unwrap();
        assert!(
            learned.log_likelihood > empty.log_likelihood + 1000.0,
            "{} vs {}",
            learned.log_likelihood,
            empty.log_likelihood
        );
        assert!(
            learned.log_likelihood > true_ll - 0.01 * true_ll.abs(),
            "{} vs true {true_ll}",
            learned.log_likelihood
        );
    }

    #[test]
    fn completions_follow_the_posterior() {
        // Asia with dysp = yes observed: completions' frequency of bronc = yes against the
        // junction tree's marginal.
        let truth = net("asia.bif");
        let dysp = truth.variable_index("dysp").unwrap();
        let bronc = truth.variable_index("bronc").unwrap();
        let mut row = vec![None; truth.variables.len()];
        row[dysp] = Some(truth.variables[dysp].state_index("yes").unwrap());
        let counts = complete_cases(&truth, &[row], 20_000, 3).unwrap();
        let yes = truth.variables[bronc].state_index("yes").unwrap();
        let got: f64 = counts.rows.iter().filter(|(x, _)| x[bronc] == yes).map(|(_, w)| w).sum();
        let want = JunctionTree::build(&truth).unwrap().calibrate(&[("dysp", "yes")]).unwrap().marginals[bronc][yes];
        assert!((got - want).abs() < 0.015, "{got} vs {want}");
        assert!(counts.rows.iter().all(|(x, _)| x[dysp] == row_state(&truth, "dysp", "yes")));
    }

    /// On WATER, whose tree is large, a case missing three values draws them from a tree over
    /// those three alone: each one's frequencies against the network's tree's marginals, and
    /// the observed values kept.
    #[test]
    fn completions_on_a_restricted_tree_follow_the_posterior() {
        let water = net("water.bif");
        let x = water.sample(21, 1).unwrap().remove(0);
        let hidden = [3, 11, 17];
        let row: Vec<Option<usize>> = x.iter().enumerate().map(|(v, &s)| (!hidden.contains(&v)).then_some(s)).collect();
        let counts = complete_cases(&water, std::slice::from_ref(&row), 20_000, 5).unwrap();
        let given: Vec<(usize, usize)> = row.iter().enumerate().filter_map(|(v, s)| s.map(|s| (v, s))).collect();
        let want = JunctionTree::build(&water).unwrap().calibrate_states(&given).unwrap();
        for &h in &hidden {
            for (s, p) in want.marginals[h].iter().enumerate() {
                let got: f64 = counts.rows.iter().filter(|(x, _)| x[h] == s).map(|(_, w)| w).sum();
                assert!((got - p).abs() < 0.015, "variable {h} state {s}: {got} vs {p}");
            }
        }
        assert!(counts.rows.iter().all(|(y, _)| given.iter().all(|&(v, s)| y[v] == s)));
    }

    fn row_state(net: &BayesNet, v: &str, s: &str) -> usize {
        net.variables[net.variable_index(v).unwrap()].state_index(s).unwrap()
    }

    #[test]
    fn hamming_distance_counts_missing_extra_and_reversed_arcs() {
        let a = vec![vec![], vec![0], vec![1]];
        assert_eq!(structural_hamming(&a, &a), 0);
        assert_eq!(structural_hamming(&a, &[vec![], vec![0], vec![]]), 1);
        assert_eq!(structural_hamming(&a, &[vec![1], vec![], vec![1]]), 1);
        assert_eq!(structural_hamming(&a, &[vec![], vec![0], vec![0, 1]]), 1);
    }

    fn acyclic(g: &[Vec<usize>]) -> bool {
        // Kahn's algorithm: every variable leaves once its parents have.
        let mut left: Vec<usize> = g.iter().map(Vec::len).collect();
        let mut ready: Vec<usize> = (0..g.len()).filter(|&v| left[v] == 0).collect();
        let mut done = 0;
        while let Some(u) = ready.pop() {
            done += 1;
            for (v, ps) in g.iter().enumerate() {
                if ps.contains(&u) {
                    left[v] -= 1;
                    if left[v] == 0 {
                        ready.push(v);
                    }
                }
            }
        }
        done == g.len()
    }

    /// The one-pass legality (a reachability table instead of a search per move) against its
    /// definition on random DAGs: every add, delete and reverse whose result is acyclic, within
    /// the parent bound and leaves the fixed variables without parents, in the search's order.
    #[test]
    fn legal_moves_are_exactly_the_acyclic_bounded_ones() {
        let mut rng = bel_kernels::philox::Sequence::new(5);
        for trial in 0..200 {
            let n = 3 + trial % 7;
            let fixed = trial % 3;
            let max_parents = 1 + trial % 3;
            // Arcs from lower to higher in a random order: a DAG.
            let mut order: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                order.swap(i, rng.below(i as u64 + 1) as usize);
            }
            let mut g = vec![Vec::new(); n];
            for j in 0..n {
                for i in 0..j {
                    let (u, v) = (order[i], order[j]);
                    if v >= fixed && g[v].len() < max_parents && rng.uniform() < 0.4 {
                        g[v].push(u);
                        g[v].sort_unstable();
                    }
                }
            }
            let mut want = Vec::new();
            for v in fixed..n {
                for u in (0..n).filter(|&u| u != v) {
                    let candidates = if g[v].contains(&u) {
                        vec![Move::Delete(u, v), Move::Reverse(u, v)]
                    } else if g[u].contains(&v) {
                        vec![]
                    } else {
                        vec![Move::Add(u, v)]
                    };
                    for m in candidates {
                        let h = apply(&g, m);
                        let fixed_roots = h[..fixed].iter().all(Vec::is_empty);
                        if acyclic(&h) && fixed_roots && h.iter().all(|ps| ps.len() <= max_parents) {
                            want.push(m);
                        }
                    }
                }
            }
            assert_eq!(legal_moves(&g, max_parents, fixed), want, "{g:?}, fixed {fixed}, at most {max_parents}");
        }
    }

    /// The column-wise counts equal the row-wise definition (to rounding: the column-wise sum
    /// runs in four interleaved parts), on more rows than the parts' stride and a tail.
    #[test]
    fn family_counts_by_column_equal_the_counts_by_row() {
        let alarm = net("alarm.bif");
        let cards = alarm.cardinalities();
        let mut rng = bel_kernels::philox::Sequence::new(3);
        let counts = Counts::from_rows(
            alarm.sample(11, 403).unwrap().into_iter().map(|x| (x, 0.25 + rng.uniform())).collect::<Vec<_>>(),
        );
        for cpt in &alarm.cpts {
            let mut by_row = vec![0.0; cpt.table.len()];
            for (x, w) in counts.rows() {
                by_row[crate::pgm::learn::parameters::family_index(&cpt.parents, cpt.child, &cards, x)] += w;
            }
            let by_column = counts.family_counts(&cards, cpt.child, &cpt.parents);
            assert!(by_row.iter().zip(&by_column).all(|(a, b)| (a - b).abs() <= 1e-12 * a.abs()), "{}", cpt.child);
        }
        assert!(Counts::default().family_counts(&cards, 0, &[1]).iter().all(|&c| c == 0.0));
    }
}
