//! Many independent sequences filtered in lockstep by Boyen-Koller, on a backend.
//!
//! On a GPU one step of every sequence is one batch of the `table_ops` kernel (sequences x
//! clique entries, f32): the compiled two-slice tree of [`BkFilter`](super::BkFilter) (its
//! `SliceModel`) is lowered once to a flat propagation plan, and each sequence's case is its
//! cluster beliefs and observation, the very tables [`BkFilter::step`](super::BkFilter::step)
//! multiplies in. On the CPU the sequences run in parallel on that tree itself (f64), whose
//! specialised propagation is about twice as fast per case as the plan's generic index lists;
//! the plan's own CPU twin is held to the GPU in `tests/table_ops.rs`. The belief stays
//! factored between steps on the host: a step reads back only the current variables' marginals
//! and the cluster marginals, which are the next step's inputs.

use rayon::prelude::*;

use super::boyen_koller::{Clusters, resolve_clusters};
use super::exact::SliceModel;
use super::model::Dbn;
use super::tree::{Calibration, StepTree};
use crate::pgm::infer::propagation::{Likelihoods, Outcome, Plan};
use crate::runtime::{Engine, Result, invalid};

/// A slice model with its plan.
#[derive(Clone)]
struct Lowered {
    model: SliceModel,
    plan: Plan,
}

impl Lowered {
    fn new(model: SliceModel) -> Result<Lowered> {
        Ok(Lowered { plan: model.plan()?, model })
    }
}

/// With overlapping clusters, what totals the product of the cluster beliefs (as
/// [`BkFilter`](super::BkFilter) renormalises it): the tree over the cluster scopes with its
/// all-ones tables, and its plan.
#[derive(Clone)]
struct Overlap {
    tree: StepTree,
    ones: Vec<Vec<f64>>,
    plan: Plan,
}

/// One sequence's step: `log P(y_t | ..)` before the overlap correction, its marginals and
/// its cluster beliefs.
type Stepped = (f64, Vec<Vec<f64>>, Vec<Vec<f64>>);

/// Boyen-Koller filtering of a batch of sequences at once; see the module docs.
pub struct BkBatch<'e> {
    engine: &'e Engine,
    clusters: Vec<Vec<usize>>,
    first: Lowered,
    step: Lowered,
    /// With overlapping clusters, the plan that totals the product of the cluster beliefs,
    /// as [`BkFilter`](super::BkFilter) renormalises it.
    overlap: Option<Overlap>,
    sequences: usize,
    /// `beliefs[i][c]`: sequence `i`'s marginal over cluster `c`; empty before the first step.
    beliefs: Vec<Vec<Vec<f64>>>,
    marginals: Vec<Vec<Vec<f64>>>,
    log_likelihood: Vec<f64>,
    steps: usize,
}

impl<'e> BkBatch<'e> {
    /// Compiles the prior slice and the transition for `clusters`, for `sequences` sequences
    /// propagated on `engine`. Errors as [`BkFilter::new`](super::BkFilter::new) does.
    pub fn new(engine: &'e Engine, dbn: &Dbn, clusters: &Clusters, sequences: usize) -> Result<BkBatch<'e>> {
        dbn.validate()?;
        let clusters = resolve_clusters(dbn, clusters)?;
        let mut seen = vec![false; dbn.variables.len()];
        let disjoint = clusters.iter().flatten().all(|&v| !std::mem::replace(&mut seen[v], true));
        let overlap = if disjoint {
            None
        } else {
            let cards = dbn.cardinalities();
            let tree = StepTree::compile(&cards, &clusters)?;
            let ones = tree.potentials(&[])?;
            let plan = tree.plan(&cards, &ones, &[])?;
            Some(Overlap { tree, ones, plan })
        };
        Ok(BkBatch {
            engine,
            first: Lowered::new(SliceModel::new(dbn, true, &[], &clusters)?)?,
            step: Lowered::new(SliceModel::new(dbn, false, &clusters, &clusters)?)?,
            clusters,
            overlap,
            sequences,
            beliefs: Vec::new(),
            marginals: vec![Vec::new(); sequences],
            log_likelihood: vec![0.0; sequences],
            steps: 0,
        })
    }

    /// Advances every sequence by one slice; `observations[i]` is sequence `i`'s slice (an
    /// entry per variable). Returns each sequence's `log P(y_t | y_0..y_{t-1})` under its
    /// factored belief. Errors on a wrong number of observations, a state out of range and
    /// evidence a sequence's factored belief makes impossible (naming the sequence).
    pub fn step(&mut self, observations: &[Vec<Option<usize>>]) -> Result<Vec<f64>> {
        if observations.len() != self.sequences {
            return Err(invalid(format!(
                "a batch step of {} sequences got {} observations",
                self.sequences,
                observations.len()
            )));
        }
        let lowered = if self.beliefs.is_empty() { &self.first } else { &self.step };
        let stepped = if self.engine.device().is_some() {
            self.gpu_step(lowered, observations)?
        } else {
            self.cpu_step(lowered, observations)?
        };
        let mut beliefs = Vec::with_capacity(self.sequences);
        let mut log_predictive = Vec::with_capacity(self.sequences);
        for (i, step) in stepped.into_iter().enumerate() {
            let (lp, marginals, b) = step.map_err(|e| invalid(format!("sequence {i}: slice {}: {e}", self.steps)))?;
            self.marginals[i] = marginals;
            self.log_likelihood[i] += lp;
            log_predictive.push(lp);
            beliefs.push(b);
        }
        self.beliefs = beliefs;
        self.steps += 1;
        Ok(log_predictive)
    }

    /// Every sequence on its own copy of the step's tree, in parallel, as
    /// [`BkFilter::step`](super::BkFilter::step) runs one.
    fn cpu_step(&self, lowered: &Lowered, observations: &[Vec<Option<usize>>]) -> Result<Vec<Result<Stepped>>> {
        let beliefs = &self.beliefs;
        let clusters = self.clusters.len();
        let one = |(model, overlap): &mut (SliceModel, Option<(Overlap, Calibration)>), i: usize| -> Result<Stepped> {
            let observation = &observations[i];
            let inputs: Vec<&[f64]> = beliefs.get(i).map_or(Vec::new(), |b| b.iter().map(Vec::as_slice).collect());
            let read = |m: &SliceModel, cal: &Calibration| {
                let marginals = m.marginals(cal, observation);
                let mut outputs = vec![Vec::new(); clusters];
                outputs.iter_mut().enumerate().for_each(|(c, out)| m.output_into(cal, c, out));
                (marginals, outputs)
            };
            let (log_z, (marginals, outputs)) = model.run(&inputs, observation, &[], read)?;
            let total = match overlap {
                Some((o, cal)) if !inputs.is_empty() => {
                    let slots: Vec<(usize, &[f64])> = inputs.iter().copied().enumerate().collect();
                    o.tree.calibrate(cal, &o.ones, &slots)?;
                    cal.log_z
                }
                _ => 0.0,
            };
            Ok((log_z - total, marginals, outputs))
        };
        // The model's propagation buffers are a `RefCell`, so each thread takes its own copy.
        let template = std::sync::Mutex::new(lowered.model.clone());
        let overlap = &self.overlap;
        let init = || {
            let model = template.lock().map_or_else(|e| e.into_inner().clone(), |m| m.clone());
            (model, overlap.clone().map(|o| (o, Calibration::default())))
        };
        let sequences = self.sequences;
        Ok(self.engine.on_cpu(|| (0..sequences).into_par_iter().map_init(init, one).collect()))
    }

    /// Every sequence as one case of one `table_ops` batch.
    fn gpu_step(&self, lowered: &Lowered, observations: &[Vec<Option<usize>>]) -> Result<Vec<Result<Stepped>>> {
        let mut cases: Vec<Likelihoods> = Vec::with_capacity(self.sequences);
        for (i, observation) in observations.iter().enumerate() {
            let inputs: Vec<&[f64]> = self.beliefs.get(i).map_or(Vec::new(), |b| b.iter().map(Vec::as_slice).collect());
            let factors = lowered.model.factors(&inputs, observation, &[])?;
            cases.push(factors.into_iter().map(|(slot, t)| (slot, t.to_vec())).collect());
        }
        let outcomes = lowered.plan.run(self.engine, &cases)?;
        let totals: Vec<Option<f64>> = match (&self.overlap, self.beliefs.is_empty()) {
            (Some(o), false) => {
                let cases: Vec<Likelihoods> =
                    self.beliefs.iter().map(|b| b.iter().cloned().enumerate().collect()).collect();
                o.plan.run(self.engine, &cases)?.into_iter().map(|o| o.map(|o| o.log_prob_evidence)).collect()
            }
            _ => vec![Some(0.0); self.sequences],
        };
        let variables = lowered.model.variables();
        Ok(outcomes
            .into_iter()
            .zip(totals)
            .zip(observations)
            .map(|((outcome, total), observation)| {
                let (Some(Outcome { log_prob_evidence, marginals }), Some(total)) = (outcome, total) else {
                    return Err(invalid("the evidence is impossible under the factored belief"));
                };
                let single = |v: usize, out: &mut Vec<f64>| {
                    out.clear();
                    out.extend_from_slice(&marginals[v]);
                };
                let mut m = Vec::new();
                lowered.model.marginals_from(observation, single, &mut m);
                Ok((log_prob_evidence - total, m, marginals.into_iter().skip(variables).collect()))
            })
            .collect())
    }

    /// Runs [`BkBatch::step`] over whole sequences of one length (`sequences[i][t]`: sequence
    /// `i`'s slice `t`), calling `each(t, batch)` after every slice.
    pub fn run(&mut self, sequences: &[Vec<Vec<Option<usize>>>], mut each: impl FnMut(usize, &Self)) -> Result<()> {
        let steps = sequences.first().map_or(0, Vec::len);
        if let Some(i) = sequences.iter().position(|s| s.len() != steps) {
            return Err(invalid(format!(
                "sequence {i} has {} slices, sequence 0 has {steps}: a batch runs sequences of one length",
                sequences[i].len()
            )));
        }
        for t in 0..steps {
            let slice: Vec<Vec<Option<usize>>> = sequences.iter().map(|s| s[t].clone()).collect();
            self.step(&slice)?;
            each(t, self);
        }
        Ok(())
    }

    /// `marginals()[i][v][s]`: sequence `i`'s filtered marginals after the last step.
    pub fn marginals(&self) -> &[Vec<Vec<f64>>] {
        &self.marginals
    }

    /// Each sequence's estimated log-likelihood so far.
    pub fn log_likelihood(&self) -> &[f64] {
        &self.log_likelihood
    }

    pub fn clusters(&self) -> &[Vec<usize>] {
        &self.clusters
    }

    pub fn sequences(&self) -> usize {
        self.sequences
    }
}
