//! Exact filtering and smoothing, the reference for the approximations.
//!
//! The belief state is the joint distribution over the interface (the variables of slice `t`
//! with a child in slice `t + 1`), one [`Factor`]: it d-separates the past from the future, so
//! each step multiplies it by the transition CPTs and the slice's observations and keeps the
//! marginal over the next interface. The product is propagated on a junction tree compiled once
//! (min-fill over the two slices' factor scopes), which also gives every variable's marginal in
//! the same two passes. Smoothing is forward-backward over the interface: the backward message
//! `beta_t(I_t) ∝ P(y_{t+1..} | I_t)` enters the same tree as one more factor.

use std::cell::RefCell;

use super::model::{Dbn, TemporalCpt};
use super::tree::{Calibration, StepTree, to_factor};
use crate::pgm::Factor;
use crate::runtime::{Result, invalid};

/// The two slices of one step as a compiled tree. Variable ids: `v` is variable `v` of the
/// previous slice, `n + v` of the current one. Scope slots: the `inputs` (over the previous
/// slice), then each variable's family, each current variable alone (evidence, marginals), then
/// the `outputs` (over the current slice, also where a backward message enters). Tables that
/// go in and out are linear, laid out over their scope in the order it was given.
///
/// A sensor that is a leaf (observed, no child in either slice, in no output) never enters
/// the tree: observed, its CPT's column for the reading is a likelihood over its parents;
/// missing, its CPT sums to 1 and drops out. Its family and single slots are then its parents,
/// which is where its predictive distribution is read. A slice's worth of small sensor cliques
/// is most of the work of a factored belief.
#[derive(Clone, Debug)]
pub(crate) struct SliceModel {
    tree: StepTree,
    /// Cardinalities of both slices' variables, the tree's variable ids.
    cards: Vec<usize>,
    n: usize,
    n_in: usize,
    /// Each clique's product of the CPTs assigned to it, the same at every step.
    base: Vec<Vec<f64>>,
    /// `evidence[v][s]`: the likelihood of `v = s` in the current slice: one-hot over `v`, or
    /// for a leaf sensor its CPT's column `s` over its parents.
    evidence: Vec<Vec<Vec<f64>>>,
    /// The CPT of each leaf sensor, `None` for the other variables.
    leaf: Vec<Option<Vec<f64>>>,
    /// Propagation buffers, reused from step to step.
    scratch: RefCell<Calibration>,
}

impl SliceModel {
    /// The prior slice when `first`, else a transition step; `inputs` and `outputs` are lists
    /// of slice variables (indices into [`Dbn::variables`]).
    pub(crate) fn new(dbn: &Dbn, first: bool, inputs: &[Vec<usize>], outputs: &[Vec<usize>]) -> Result<SliceModel> {
        let n = dbn.variables.len();
        let slice = dbn.cardinalities();
        let cards: Vec<usize> = slice.iter().chain(&slice).copied().collect();
        let cpts = if first { &dbn.prior } else { &dbn.transition };
        let interface = dbn.interface();
        let leaf: Vec<Option<Vec<f64>>> = (0..n)
            .map(|v| {
                let is_leaf = dbn.variables[v].observed
                    && !interface.contains(&v)
                    && !cpts.iter().any(|c| c.current.contains(&v))
                    && !outputs.iter().any(|o| o.contains(&v));
                is_leaf.then(|| cpts[v].table.clone())
            })
            .collect();
        let parents: Vec<Vec<usize>> =
            cpts.iter().map(|c| c.previous.iter().copied().chain(c.current.iter().map(|&p| n + p)).collect()).collect();
        let mut scopes: Vec<Vec<usize>> = inputs.to_vec();
        for v in 0..n {
            let mut family = parents[v].clone();
            if leaf[v].is_none() {
                family.push(n + v);
            }
            scopes.push(family);
        }
        scopes.extend((0..n).map(|v| if leaf[v].is_some() { parents[v].clone() } else { vec![n + v] }));
        scopes.extend(outputs.iter().map(|o| o.iter().map(|&v| n + v).collect()));
        let tree = StepTree::compile(&cards, &scopes)?;
        let mut model = SliceModel {
            tree,
            cards,
            n,
            n_in: inputs.len(),
            base: Vec::new(),
            evidence: Vec::new(),
            leaf,
            scratch: RefCell::new(Calibration::default()),
        };
        model.fill(cpts)?;
        Ok(model)
    }

    /// The potentials, evidence tables and leaf sensors' CPTs from `cpts`, which have the
    /// graphs this model was compiled for: how new parameters reach a compiled tree without
    /// compiling it again.
    pub(crate) fn fill(&mut self, cpts: &[TemporalCpt]) -> Result<()> {
        for (leaf, cpt) in self.leaf.iter_mut().zip(cpts) {
            if let Some(table) = leaf {
                table.clone_from(&cpt.table);
            }
        }
        let tables: Vec<(usize, &[f64])> = cpts
            .iter()
            .enumerate()
            .filter(|&(v, _)| self.leaf[v].is_none())
            .map(|(v, c)| (self.n_in + v, c.table.as_slice()))
            .collect();
        self.base = self.tree.potentials(&tables)?;
        self.evidence = (0..self.n)
            .map(|v| {
                let k = self.cards[v];
                (0..k)
                    .map(|s| match &self.leaf[v] {
                        Some(table) => table.iter().skip(s).step_by(k).copied().collect(),
                        None => (0..k).map(|j| f64::from(u8::from(j == s))).collect(),
                    })
                    .collect()
            })
            .collect();
        Ok(())
    }

    /// Propagates `inputs` (one table per input scope, or none at all for all-ones) times the
    /// CPTs, `observation` and `backward` (tables over output scopes, given with the output's
    /// index), then hands the calibrated tree to `read`; returns the log of the product's total
    /// weight and what `read` returned.
    pub(crate) fn run<T>(
        &self,
        inputs: &[&[f64]],
        observation: &[Option<usize>],
        backward: &[(usize, &[f64])],
        read: impl FnOnce(&SliceModel, &Calibration) -> T,
    ) -> Result<(f64, T)> {
        let factors = self.factors(inputs, observation, backward)?;
        let mut cal = self.scratch.borrow_mut();
        self.tree.calibrate(&mut cal, &self.base, &factors)?;
        Ok((cal.log_z, read(self, &cal)))
    }

    /// The tables [`SliceModel::run`] multiplies into the tree, with their scope slots.
    pub(crate) fn factors<'a>(
        &'a self,
        inputs: &[&'a [f64]],
        observation: &[Option<usize>],
        backward: &[(usize, &'a [f64])],
    ) -> Result<Vec<(usize, &'a [f64])>> {
        let n = self.n;
        if observation.len() != n {
            return Err(invalid(format!("an observation of {} entries for {n} variables", observation.len())));
        }
        let mut factors: Vec<(usize, &[f64])> = Vec::with_capacity(self.n_in + n + backward.len());
        factors.extend(inputs.iter().enumerate().map(|(k, f)| (k, *f)));
        for (v, s) in observation.iter().enumerate() {
            if let Some(s) = *s {
                let f = self.evidence[v].get(s).ok_or_else(|| invalid(format!("state {s} of variable {v}")))?;
                let slot = if self.leaf[v].is_some() { self.n_in + v } else { self.n_in + n + v };
                factors.push((slot, f));
            }
        }
        factors.extend(backward.iter().map(|&(k, f)| (self.n_in + 2 * n + k, f)));
        Ok(factors)
    }

    /// This slice as a flat plan for a batch of cases (see [`StepTree::plan`]), whose outputs
    /// are each current variable's single slot, then the output scopes: what
    /// [`SliceModel::marginals_from`] and the next step's inputs need.
    pub(crate) fn plan(&self) -> Result<crate::pgm::infer::propagation::Plan> {
        let first_single = self.n_in + self.n;
        let slots: Vec<usize> = (first_single..self.tree.slots()).collect();
        self.tree.plan(&self.cards, &self.base, &slots)
    }

    /// Marginal over input `k`.
    pub(crate) fn input(&self, cal: &Calibration, k: usize) -> Vec<f64> {
        self.tree.marginal(cal, k)
    }

    /// Every current variable's marginal distribution; an observed one's is its one-hot
    /// observation, which needs no projection.
    pub(crate) fn marginals(&self, cal: &Calibration, observation: &[Option<usize>]) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        self.marginals_into(cal, observation, &mut out);
        out
    }

    /// [`SliceModel::marginals`] into `out`, reusing its tables: a filter step then allocates
    /// nothing for them.
    pub(crate) fn marginals_into(&self, cal: &Calibration, observation: &[Option<usize>], out: &mut Vec<Vec<f64>>) {
        let single = |v: usize, m: &mut Vec<f64>| self.tree.marginal_into(cal, self.n_in + self.n + v, m);
        self.marginals_from(observation, single, out);
    }

    /// Every current variable's marginal from `single(v, out)`, which writes the normalised
    /// marginal of variable `v`'s single slot (for a leaf sensor, over its parents).
    pub(crate) fn marginals_from(
        &self,
        observation: &[Option<usize>],
        single: impl Fn(usize, &mut Vec<f64>),
        out: &mut Vec<Vec<f64>>,
    ) {
        out.resize_with(self.n, Vec::new);
        let mut parents = Vec::new();
        for (v, m) in out.iter_mut().enumerate() {
            let k = self.evidence[v].len();
            match (observation[v], &self.leaf[v]) {
                (Some(s), _) => {
                    m.clear();
                    m.resize(k, 0.0);
                    m[s] = 1.0;
                }
                (None, None) => single(v, m),
                (None, Some(table)) => {
                    // The predictive distribution: the parents' marginal times the CPT rows.
                    single(v, &mut parents);
                    m.clear();
                    m.resize(k, 0.0);
                    for (&w, row) in parents.iter().zip(table.chunks_exact(k)) {
                        m.iter_mut().zip(row).for_each(|(o, p)| *o += w * p);
                    }
                }
            }
        }
    }

    /// The marginal over output `k`, laid out as the next step's input `k`, into `out`.
    pub(crate) fn output_into(&self, cal: &Calibration, k: usize, out: &mut Vec<f64>) {
        self.tree.marginal_into(cal, self.n_in + 2 * self.n + k, out)
    }

    /// The posterior of variable `v`'s family laid out as its CPT table (parents.., child):
    /// the family slot's marginal, or for a leaf sensor the marginal of its parents spread
    /// over the child by the observation (one-hot) or, when it is missing, by the CPT row.
    pub(crate) fn family(&self, cal: &Calibration, v: usize, observation: &[Option<usize>]) -> Vec<f64> {
        let m = self.tree.marginal(cal, self.n_in + v);
        let Some(table) = &self.leaf[v] else { return m };
        let k = self.evidence[v].len();
        let mut out = vec![0.0; table.len()];
        for (row, &w) in m.iter().enumerate() {
            match observation[v] {
                Some(s) => out[row * k + s] = w,
                None => (0..k).for_each(|j| out[row * k + j] = w * table[row * k + j]),
            }
        }
        out
    }

    /// Variables per slice.
    pub(crate) fn variables(&self) -> usize {
        self.n
    }

    pub(crate) fn largest_clique(&self) -> usize {
        self.tree.largest_clique()
    }
}

/// Filtered marginals of every variable per slice (`marginals[t][v][s] = P(X_v^t = s |
/// y_0..y_t)`; an observed variable's is its one-hot observation) and `log P(y_0..y_{T-1})`.
#[derive(Clone, Debug, PartialEq)]
pub struct Filtered {
    pub marginals: Vec<Vec<Vec<f64>>>,
    pub log_likelihood: f64,
}

/// Smoothed marginals, `marginals[t][v][s] = P(X_v^t = s | y_0..y_{T-1})`, and the
/// log-likelihood of the whole sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Smoothed {
    pub marginals: Vec<Vec<Vec<f64>>>,
    pub log_likelihood: f64,
}

/// Exact filtering one slice at a time, for callers that interleave it with something else
/// (the KL divergence of an approximation, a live stream).
#[derive(Clone, Debug)]
pub struct ExactFilter {
    interface: Vec<usize>,
    cards: Vec<usize>,
    first: SliceModel,
    step: SliceModel,
    /// `P(I_t | y_0..y_t)` laid out over the interface; `None` before the first observation.
    belief: Option<Vec<f64>>,
    /// The previous belief's table, reused for the next one.
    spare: Vec<f64>,
    marginals: Vec<Vec<f64>>,
    log_likelihood: f64,
}

impl ExactFilter {
    /// Compiles the prior slice and the transition. Errors on a network that fails
    /// [`Dbn::validate`] and on a clique too large to tabulate.
    pub fn new(dbn: &Dbn) -> Result<ExactFilter> {
        dbn.validate()?;
        let interface = dbn.interface();
        let one = std::slice::from_ref(&interface);
        Ok(ExactFilter {
            first: SliceModel::new(dbn, true, &[], one)?,
            step: SliceModel::new(dbn, false, one, one)?,
            interface,
            cards: dbn.cardinalities(),
            belief: None,
            spare: Vec::new(),
            marginals: Vec::new(),
            log_likelihood: 0.0,
        })
    }

    /// Advances by one slice with its observation (one entry per variable, `None` where it
    /// was not observed); returns `log P(y_t | y_0..y_{t-1})`. Errors on impossible evidence.
    pub fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        let (marginals, spare) = (&mut self.marginals, &mut self.spare);
        let read = |m: &SliceModel, cal: &Calibration| {
            m.marginals_into(cal, observation, marginals);
            m.output_into(cal, 0, spare);
        };
        let log_z = match &self.belief {
            None => self.first.run(&[], observation, &[], read)?.0,
            Some(b) => self.step.run(&[b], observation, &[], read)?.0,
        };
        // The new belief goes in, the old one's table waits for the next step.
        let new = std::mem::take(&mut self.spare);
        if let Some(old) = self.belief.replace(new) {
            self.spare = old;
        }
        self.log_likelihood += log_z;
        Ok(log_z)
    }

    /// `P(I_t | y_0..y_t)` laid out over the interface, `None` before the first step.
    pub(crate) fn belief_table(&self) -> Option<&[f64]> {
        self.belief.as_deref()
    }

    /// Starts a new sequence: the next step is a first slice.
    pub(crate) fn restart(&mut self) {
        self.belief = None;
        self.log_likelihood = 0.0;
    }

    /// The same filter on `dbn`'s tables (a 2TBN of the same graphs), its trees and belief
    /// kept: how an online learner hands the filter parameters as they change.
    pub(crate) fn retabulate(&mut self, dbn: &Dbn) -> Result<()> {
        if dbn.interface() != self.interface || dbn.cardinalities() != self.cards {
            return Err(invalid("a filter's tables can only be replaced by a network of the same graphs"));
        }
        self.first.fill(&dbn.prior)?;
        self.step.fill(&dbn.transition)
    }

    /// The family tables (one per variable, laid out as its CPT) of the first slice of a
    /// window given every observation in the window: fixed-lag smoothing. `before` is the
    /// belief before that slice (`None` when it is a sequence's first).
    pub(crate) fn window_families<'a>(
        &self,
        before: Option<&[f64]>,
        window: impl Iterator<Item = &'a [Option<usize>]>,
    ) -> Result<Vec<Vec<f64>>> {
        let window: Vec<&[Option<usize>]> = window.collect();
        let Some((&first, later)) = window.split_first() else {
            return Err(invalid("an empty window has no first slice"));
        };
        let mut beta: Option<Vec<f64>> = None;
        for obs in later.iter().rev() {
            let back: Vec<(usize, &[f64])> = beta.iter().map(|b| (0, b.as_slice())).collect();
            beta = Some(self.step.run(&[], obs, &back, |m, cal| m.input(cal, 0))?.1);
        }
        let back: Vec<(usize, &[f64])> = beta.iter().map(|b| (0, b.as_slice())).collect();
        let (model, inputs) = match before {
            None => (&self.first, Vec::new()),
            Some(b) => (&self.step, vec![b]),
        };
        Ok(model.run(&inputs, first, &back, |m, cal| (0..m.n).map(|v| m.family(cal, v, first)).collect())?.1)
    }

    /// The interface variables, ascending.
    pub fn interface(&self) -> &[usize] {
        &self.interface
    }

    /// `P(I_t | y_0..y_t)` as a factor over the interface, `None` before the first step.
    pub fn belief(&self) -> Result<Option<Factor>> {
        self.belief.as_ref().map(|b| to_factor(&self.interface, &self.cards, b)).transpose()
    }

    /// Every variable's filtered marginal after the last step.
    pub fn marginals(&self) -> &[Vec<f64>] {
        &self.marginals
    }

    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// Entries of the largest clique of the transition's tree: the cost of one step.
    pub fn largest_clique(&self) -> usize {
        self.step.largest_clique()
    }
}

/// Exact filtering of a whole sequence. Errors on bad observations (see
/// [`Dbn::check_observations`]) and on impossible evidence.
pub fn filter(dbn: &Dbn, observations: &[Vec<Option<usize>>]) -> Result<Filtered> {
    dbn.check_observations(observations)?;
    let mut f = ExactFilter::new(dbn)?;
    let mut marginals = Vec::with_capacity(observations.len());
    for obs in observations {
        f.step(obs)?;
        marginals.push(f.marginals().to_vec());
    }
    Ok(Filtered { marginals, log_likelihood: f.log_likelihood })
}

/// Forward-backward smoothing. The forward pass keeps each filtered interface belief; going
/// back, slice `t` is propagated with the belief of `t - 1` and the backward message of `t`
/// for its marginals, and once more without the belief to get the backward message of `t - 1`
/// (a second propagation instead of dividing the smoothed marginal by the filtered one, which
/// would be 0/0 wherever the filter has ruled a state out).
pub fn smooth(dbn: &Dbn, observations: &[Vec<Option<usize>>]) -> Result<Smoothed> {
    let (marginals, log_likelihood) = forward_backward(dbn, observations, |m, cal, obs| m.marginals(cal, obs))?;
    Ok(Smoothed { marginals, log_likelihood })
}

/// Expected sufficient statistics of one sequence for EM: `prior[v]` and `transition[v]` are
/// laid out as the CPT tables of [`Dbn::prior`] and [`Dbn::transition`], each entry the
/// posterior expected number of times the variable and its parents took that row and state.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpectedCounts {
    pub prior: Vec<Vec<f64>>,
    pub transition: Vec<Vec<f64>>,
    /// `log P(observations)` under the network the counts were taken with.
    pub log_likelihood: f64,
}

/// The posterior family marginals of every CPT at every slice (`P(X_v^t, pa(X_v^t) | y)`),
/// summed over the slices: the E-step of EM. The families are scopes of the step's tree, so
/// they come out of the same propagations as the smoothed marginals.
pub fn expected_counts(dbn: &Dbn, observations: &[Vec<Option<usize>>]) -> Result<ExpectedCounts> {
    let (families, log_likelihood) =
        forward_backward(dbn, observations, |m, cal, obs| (0..m.n).map(|v| m.family(cal, v, obs)).collect::<Vec<_>>())?;
    Ok(summed_counts(dbn, families, log_likelihood))
}

/// Per-slice family tables summed into count tables: slice 0 the prior's, the rest the
/// transition's.
pub(crate) fn summed_counts(dbn: &Dbn, families: Vec<Vec<Vec<f64>>>, log_likelihood: f64) -> ExpectedCounts {
    let zeros = |cpts: &[super::model::TemporalCpt]| cpts.iter().map(|c| vec![0.0; c.table.len()]).collect::<Vec<_>>();
    let mut prior = zeros(&dbn.prior);
    let mut transition = zeros(&dbn.transition);
    for (t, f) in families.into_iter().enumerate() {
        let target = if t == 0 { &mut prior } else { &mut transition };
        for (acc, f) in target.iter_mut().zip(f) {
            acc.iter_mut().zip(f).for_each(|(a, x)| *a += x);
        }
    }
    ExpectedCounts { prior, transition, log_likelihood }
}

/// The backward pass of [`smooth`] with the calibrated tree of each slice handed to `read`
/// (with the slice's observation); returns what `read` gave per slice and the log-likelihood.
fn forward_backward<T>(
    dbn: &Dbn,
    observations: &[Vec<Option<usize>>],
    read: impl Fn(&SliceModel, &Calibration, &[Option<usize>]) -> T,
) -> Result<(Vec<T>, f64)> {
    let steps = dbn.check_observations(observations)?;
    let mut f = ExactFilter::new(dbn)?;
    let mut beliefs = Vec::with_capacity(steps);
    for obs in observations {
        f.step(obs)?;
        beliefs.push(f.belief.clone().unwrap_or_default());
    }
    let mut out: Vec<Option<T>> = (0..steps).map(|_| None).collect();
    let mut beta: Option<Vec<f64>> = None;
    for t in (0..steps).rev() {
        let model = if t == 0 { &f.first } else { &f.step };
        let inputs: Vec<&[f64]> = if t == 0 { vec![] } else { vec![&beliefs[t - 1]] };
        let back: Vec<(usize, &[f64])> = beta.iter().map(|b| (0, b.as_slice())).collect();
        out[t] = Some(model.run(&inputs, &observations[t], &back, |m, cal| read(m, cal, &observations[t]))?.1);
        if t > 0 {
            beta = Some(model.run(&[], &observations[t], &back, |m, cal| m.input(cal, 0))?.1);
        }
    }
    Ok((out.into_iter().flatten().collect(), f.log_likelihood))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pgm::JunctionTree;
    use crate::pgm::model::factor::row_of;

    /// Marginals per slice, per variable, per state.
    pub(crate) type Marginals = Vec<Vec<Vec<f64>>>;

    /// Three variables per slice: A (binary, persistent), B (ternary, driven by A and itself)
    /// and a sensor O of B and A; plus a sensor-like C fed by A in the previous slice.
    pub(crate) fn tiny(seed: u64) -> Dbn {
        let structure = r#"{
          "name": "tiny",
          "nodes_per_slice": ["A", "B", "O"],
          "arity": {"A": 2, "B": 3, "O": 2},
          "observed": ["O"],
          "intra_slice_edges": [["A", "B"], ["B", "O"], ["A", "O"]],
          "inter_slice_edges_from_t_to_t_plus_1": [["A", "A"], ["B", "B"], ["A", "B"], ["B", "A"]]
        }"#;
        crate::dbn::builders::from_structure(structure, "tiny", seed).unwrap()
    }

    /// Filtered and smoothed marginals and log P(all evidence) by summing the unrolled joint
    /// over every trajectory.
    pub(crate) fn brute_force(dbn: &Dbn, obs: &[Vec<Option<usize>>]) -> (Marginals, Marginals, f64) {
        let net = dbn.unroll(obs.len()).unwrap();
        let cards = net.cardinalities();
        let n = dbn.variables.len();
        let steps = obs.len();
        let total: usize = cards.iter().product();
        let zero = || -> Vec<Vec<Vec<f64>>> {
            (0..steps).map(|_| dbn.cardinalities().iter().map(|&k| vec![0.0; k]).collect()).collect()
        };
        // filt[t] accumulates the joint restricted to evidence 0..=t.
        let mut filt = vec![zero(); steps];
        let mut smooth = zero();
        let mut evidence_total = 0.0;
        let mut x = vec![0; cards.len()];
        for index in 0..total {
            let mut rest = index;
            for i in (0..cards.len()).rev() {
                x[i] = rest % cards[i];
                rest /= cards[i];
            }
            let p: f64 = net
                .cpts
                .iter()
                .map(|c| {
                    let row = row_of(&c.parents, &cards, &x);
                    c.table[row * cards[c.child] + x[c.child]]
                })
                .product();
            let agrees = |t: usize| (0..n).all(|v| obs[t][v].is_none_or(|s| s == x[t * n + v]));
            let consistent = (0..steps).take_while(|&t| agrees(t)).count();
            for (t, f) in filt.iter_mut().enumerate().take(consistent) {
                for v in 0..n {
                    f[t][v][x[t * n + v]] += p;
                }
            }
            if consistent == steps {
                evidence_total += p;
                for t in 0..steps {
                    for v in 0..n {
                        smooth[t][v][x[t * n + v]] += p;
                    }
                }
            }
        }
        let normalise = |m: &mut Vec<f64>| {
            let s: f64 = m.iter().sum();
            m.iter_mut().for_each(|p| *p /= s);
        };
        let filtered: Vec<Vec<Vec<f64>>> = (0..steps)
            .map(|t| {
                let mut m = filt[t][t].clone();
                m.iter_mut().for_each(normalise);
                m
            })
            .collect();
        smooth.iter_mut().flatten().for_each(normalise);
        (filtered, smooth, evidence_total.ln())
    }

    pub(crate) fn assert_close(a: &[Vec<Vec<f64>>], b: &[Vec<Vec<f64>>], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (t, (x, y)) in a.iter().zip(b).enumerate() {
            for (v, (p, q)) in x.iter().zip(y).enumerate() {
                for (s, (p, q)) in p.iter().zip(q).enumerate() {
                    assert!((p - q).abs() < tol, "slice {t} variable {v} state {s}: {p} vs {q}");
                }
            }
        }
    }

    pub(crate) fn tiny_observations(dbn: &Dbn, seed: u64, steps: usize) -> Vec<Vec<Option<usize>>> {
        let mut obs = dbn.observations(&dbn.sample(seed, steps).unwrap());
        // A missing reading, and a hidden variable observed directly.
        obs[2][2] = None;
        obs[1][0] = Some(1);
        obs
    }

    #[test]
    fn filtering_and_smoothing_equal_brute_force_enumeration() {
        for seed in [1, 2, 3] {
            let dbn = tiny(seed);
            let obs = tiny_observations(&dbn, seed + 10, 5);
            let (filtered, smoothed, log_evidence) = brute_force(&dbn, &obs);
            let f = filter(&dbn, &obs).unwrap();
            let s = smooth(&dbn, &obs).unwrap();
            assert_close(&f.marginals, &filtered, 1e-10);
            assert_close(&s.marginals, &smoothed, 1e-10);
            assert!((f.log_likelihood - log_evidence).abs() < 1e-10, "{} vs {log_evidence}", f.log_likelihood);
            assert!((s.log_likelihood - log_evidence).abs() < 1e-10);
            // Smoothing differs from filtering before the last slice: the future informs it.
            let gap = (s.marginals[0][1][0] - f.marginals[0][1][0]).abs();
            assert!(gap > 1e-6, "seed {seed}: smoothing equals filtering at slice 0 ({gap})");
            assert_close(&s.marginals[4..], &f.marginals[4..], 1e-12);
        }
    }

    #[test]
    fn smoothing_agrees_with_a_junction_tree_on_the_unrolled_network() {
        for (dbn, steps) in [(tiny(4), 6), (crate::dbn::builders::water(2).unwrap(), 4)] {
            let obs = dbn.observations(&dbn.sample(9, steps).unwrap());
            let net = dbn.unroll(steps).unwrap();
            let n = dbn.variables.len();
            let evidence: Vec<(String, String)> = (0..steps)
                .flat_map(|t| (0..n).map(move |v| (t, v)))
                .filter_map(|(t, v)| {
                    obs[t][v]
                        .map(|s| (net.variables[t * n + v].name.clone(), net.variables[t * n + v].states[s].clone()))
                })
                .collect();
            let pairs: Vec<(&str, &str)> = evidence.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
            let reference = JunctionTree::build(&net).unwrap().calibrate(&pairs).unwrap();
            let s = smooth(&dbn, &obs).unwrap();
            let want: Vec<Vec<Vec<f64>>> = reference.marginals.chunks(n).map(|c| c.to_vec()).collect();
            assert_close(&s.marginals, &want, 1e-10);
            assert!((s.log_likelihood - reference.log_prob_evidence).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_observations_and_impossible_evidence_are_errors() {
        let dbn = tiny(1);
        assert!(filter(&dbn, &[vec![None, None]]).unwrap_err().to_string().contains("2 entries for the 3"));
        assert!(filter(&dbn, &[vec![None, Some(3), None]]).unwrap_err().to_string().contains("state 3 of B"));
        // A deterministic sensor makes contradicting readings impossible.
        let mut det = crate::dbn::model::tests::umbrella();
        det.transition[1].table = vec![1.0, 0.0, 0.0, 1.0];
        det.prior[1].table = vec![1.0, 0.0, 0.0, 1.0];
        det.transition[0].table = vec![1.0, 0.0, 0.0, 1.0];
        let obs = vec![vec![None, Some(0)], vec![None, Some(1)]];
        assert!(filter(&det, &obs).unwrap_err().to_string().contains("impossible"));
    }
}
