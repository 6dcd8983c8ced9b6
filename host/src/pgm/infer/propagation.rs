//! A compiled junction tree as a flat propagation plan: every clique table in one arena, every
//! message in another, and Hugin's two passes as a list of [`TableOp`] steps (gather a clique
//! onto a separator, scatter a message into a clique) that the CPU twin runs in f64 and the GPU
//! runs in f32 for a whole batch of evidence cases at once (`bel_kernels::table_ops`).
//!
//! Hugin propagation divides on the way down, where Shafer-Shenoy would multiply every other
//! incoming message again: one gather and one scatter per edge and direction, whatever a
//! clique's degree. Messages are scaled so their largest entry is 1, and the logs of the scales
//! are summed into `log P(evidence)`, so nothing underflows and no table is kept in logs.

use std::collections::HashMap;

use bel_kernels::table_ops::{LOG_ZERO, NONE, Step, TableOp};

use crate::pgm::model::factor::Factor;
use crate::runtime::{Engine, Result, invalid};

/// One case's evidence: a likelihood over the states of each listed variable (hard evidence is
/// one-hot), multiplied into the joint. In a plan from `Plan::from_tables` the index is an
/// input's and the table is laid out over that input's scope.
pub type Likelihoods = Vec<(usize, Vec<f64>)>;

/// One step of a plan, as the kernels take it.
type PlanStep = (Step, TableOp);

/// The flat form of a junction tree; see the module docs.
#[derive(Clone, Debug)]
pub(crate) struct Plan {
    clique_at: Vec<usize>,
    potentials: Vec<f64>,
    /// The log of the factor by which the tables were scaled down.
    log_offset: f64,
    index: Vec<u32>,
    message_len: usize,
    log_len: usize,
    /// Entries of each input's table, where it sits in a case's messages, and the step that
    /// multiplies it into its clique.
    input_len: Vec<usize>,
    input_at: Vec<usize>,
    inputs: Vec<TableOp>,
    /// Entries of each output's marginal and where it sits in a case's messages.
    output_len: Vec<usize>,
    output_at: Vec<usize>,
    /// Collect, the root's total, distribute and the outputs, for every case.
    core: Vec<PlanStep>,
}

/// The outputs' normalised marginals and the log of the total weight of one case.
pub(crate) struct Outcome {
    pub log_prob_evidence: f64,
    pub marginals: Vec<Vec<f64>>,
}

/// Offsets in a clique's table (row-major over `clique`, the last fastest) of every joint
/// state of `vars` (a subset of `clique`, in any order), the first of `vars` slowest.
fn offsets(clique: &[usize], cards: &[usize], vars: &[usize]) -> Vec<u32> {
    let mut out = Vec::with_capacity(vars.iter().map(|&v| cards[v]).product());
    append_offsets(&mut out, clique, cards, vars.iter().copied());
    out
}

/// [`offsets`], appended to `out`; returns how many.
fn append_offsets(out: &mut Vec<u32>, clique: &[usize], cards: &[usize], vars: impl Iterator<Item = usize>) -> usize {
    let start = out.len();
    out.push(0u32);
    for v in vars {
        let at = clique.iter().position(|&u| u == v).unwrap_or(0);
        let stride: usize = clique[at + 1..].iter().map(|&u| cards[u]).product();
        // Each offset so far becomes `card` of them, in place from the back.
        let (len, card) = (out.len() - start, cards[v]);
        out.resize(start + len * card, 0);
        for i in (0..len).rev() {
            let o = out[start + i];
            for d in (0..card).rev() {
                out[start + i * card + d] = o + (d * stride) as u32;
            }
        }
    }
    out.len() - start
}

/// The shape of a compiled tree: cliques (each in the order its table is laid out over, the
/// first slowest: a junction tree's ascending, a filter's step tree its own), their `parent`
/// links and a root-first `schedule` (every parent before its children).
pub(crate) struct Shape<'a> {
    pub cards: &'a [usize],
    pub cliques: &'a [Vec<usize>],
    pub parent: &'a [Option<usize>],
    pub schedule: &'a [usize],
}

impl Plan {
    /// Lays out a network's tree: each variable's `home` clique takes its likelihood and gives
    /// its marginal, and the factors `assigned` to each clique make its table.
    pub(super) fn new(shape: &Shape, home: &[usize], assigned: &[Vec<&Factor>]) -> Result<Plan> {
        let cards = shape.cards;
        let sizes: Vec<usize> = shape.cliques.iter().map(|c| c.iter().map(|&v| cards[v]).product()).collect();
        // One arena, filled in place: the largest networks' tables run to gigabytes, and
        // building them apart and then concatenating them touched every page twice more.
        let mut potentials = vec![1.0; sizes.iter().sum()];
        let mut clique_at = Vec::with_capacity(sizes.len());
        let mut at = 0;
        for ((c, factors), &size) in shape.cliques.iter().zip(assigned).zip(&sizes) {
            clique_at.push(at);
            let table = &mut potentials[at..at + size];
            at += size;
            for f in factors {
                // The factor's entries in its own order are the clique's `base` offsets, each
                // spread over the clique's other variables, as `absorb` spreads a message.
                let rest: Vec<usize> = c.iter().copied().filter(|v| !f.vars().contains(v)).collect();
                let comp = offsets(c, cards, &rest);
                for (&b, &l) in offsets(c, cards, f.vars()).iter().zip(f.log_values()) {
                    let p = l.exp();
                    comp.iter().for_each(|&k| table[(b + k) as usize] *= p);
                }
            }
        }
        let singles: Vec<(usize, Vec<usize>)> = home.iter().enumerate().map(|(v, &c)| (c, vec![v])).collect();
        Self::from_arena(shape, potentials, clique_at, &singles, &singles)
    }

    /// Lays out a tree whose clique tables are given (row-major over each clique), with
    /// `inputs`, per-case tables multiplied in before propagation, and `outputs`, marginals
    /// read after it; each is a `(clique, scope)` pair with the scope (in any order, the first
    /// slowest) inside the clique. Errors when the arena would not be indexable in `u32`.
    pub(crate) fn from_tables(
        shape: &Shape,
        tables: Vec<Vec<f64>>,
        inputs: &[(usize, Vec<usize>)],
        outputs: &[(usize, Vec<usize>)],
    ) -> Result<Plan> {
        let mut clique_at = Vec::with_capacity(tables.len());
        let mut potentials = Vec::with_capacity(tables.iter().map(Vec::len).sum());
        for table in &tables {
            clique_at.push(potentials.len());
            potentials.extend_from_slice(table);
        }
        Self::from_arena(shape, potentials, clique_at, inputs, outputs)
    }

    /// This plan's tree and tables with `outputs` read instead of its own, `inputs` the same
    /// evidence slots its own were (for batches that read more than single marginals: EM's
    /// family posteriors).
    pub(crate) fn reading(
        &self,
        shape: &Shape,
        inputs: &[(usize, Vec<usize>)],
        outputs: &[(usize, Vec<usize>)],
    ) -> Result<Plan> {
        let mut plan = Self::from_arena(shape, self.potentials.clone(), self.clique_at.clone(), inputs, outputs)?;
        // The tables were scaled already: the first scaling's offset is what they lack.
        plan.log_offset += self.log_offset;
        Ok(plan)
    }

    /// Entries of one case's messages: what a batch of cases holds per case.
    pub(crate) fn case_len(&self) -> usize {
        self.message_len
    }

    /// [`Plan::from_tables`] with the tables already in one arena, clique `c`'s from
    /// `clique_at[c]`.
    fn from_arena(
        shape: &Shape,
        mut potentials: Vec<f64>,
        clique_at: Vec<usize>,
        inputs: &[(usize, Vec<usize>)],
        outputs: &[(usize, Vec<usize>)],
    ) -> Result<Plan> {
        let Shape { cards, cliques, parent, schedule } = *shape;
        let mut log_offset = 0.0;
        let ends = clique_at.iter().skip(1).copied().chain([potentials.len()]);
        for (start, end) in clique_at.iter().copied().zip(ends) {
            // Each table scaled to a largest entry of 1, the scale kept in `log_offset`: a
            // product of many small CPT entries is below f32's range before any evidence.
            let table = &mut potentials[start..end];
            let top = table.iter().fold(0.0f64, |m, &p| m.max(p));
            if top > 0.0 {
                log_offset += top.ln();
                table.iter_mut().for_each(|p| *p /= top);
            }
        }
        let scope_len = |s: &[usize]| s.iter().map(|&v| cards[v]).product::<usize>();
        let mut plan = Plan {
            clique_at,
            potentials,
            log_offset,
            index: Vec::new(),
            message_len: bel_kernels::table_ops::SCRATCH + 1,
            log_len: 0,
            input_len: inputs.iter().map(|(_, s)| scope_len(s)).collect(),
            input_at: Vec::new(),
            inputs: Vec::new(),
            output_len: outputs.iter().map(|(_, s)| scope_len(s)).collect(),
            output_at: Vec::new(),
            core: Vec::new(),
        };
        let mut message = |len: usize| {
            plan.message_len += len;
            plan.message_len - len
        };
        let input_at: Vec<usize> = inputs.iter().map(|(_, s)| message(scope_len(s))).collect();
        let output_at: Vec<usize> = outputs.iter().map(|(_, s)| message(scope_len(s))).collect();
        let separator = |i: usize, j: usize| -> Vec<usize> {
            cliques[i].iter().copied().filter(|v| cliques[j].contains(v)).collect()
        };
        let separators: Vec<Vec<usize>> =
            parent.iter().enumerate().map(|(i, p)| p.map_or_else(Vec::new, |p| separator(i, p))).collect();
        let mut up_at = vec![0; cliques.len()];
        let mut down_at = vec![0; cliques.len()];
        for (i, p) in parent.iter().enumerate() {
            if p.is_some() {
                let len = scope_len(&separators[i]);
                up_at[i] = message(len);
                down_at[i] = message(len);
            }
        }
        let root_at = message(1);
        plan.input_at = input_at.clone();
        plan.output_at = output_at.clone();
        if plan.message_len > u32::MAX as usize || plan.potentials.len() > u32::MAX as usize {
            return Err(invalid("junction tree: its tables are too large to index in 32 bits"));
        }

        // Each separator is summed onto and multiplied in from both of its cliques, once each
        // way: the offsets of a clique and a set of its variables are laid out once and shared
        // by every op over them, which halves the index a propagation streams through.
        let mut laid_out: HashMap<(usize, Vec<usize>), [usize; 4]> = HashMap::new();
        let mut op = |plan: &mut Plan, clique: usize, vars: &[usize], message: usize| -> TableOp {
            let c = &cliques[clique];
            let [base_at, base_len, comp_at, comp_len] =
                *laid_out.entry((clique, vars.to_vec())).or_insert_with(|| {
                    let base_at = plan.index.len();
                    let base_len = append_offsets(&mut plan.index, c, cards, vars.iter().copied());
                    let comp_at = plan.index.len();
                    let comp_len =
                        append_offsets(&mut plan.index, c, cards, c.iter().copied().filter(|v| !vars.contains(v)));
                    [base_at, base_len, comp_at, comp_len]
                });
            TableOp {
                clique: plan.clique_at[clique] as u32,
                sep_len: base_len as u32,
                comp_len: comp_len as u32,
                base_at: base_at as u32,
                comp_at: comp_at as u32,
                message: message as u32,
                divisor: NONE,
                log_slot: NONE,
                ..TableOp::default()
            }
        };
        plan.inputs = inputs.iter().zip(&input_at).map(|((c, s), &at)| op(&mut plan, *c, s, at)).collect();
        let mut core = Vec::new();
        let mut slot = 0u32;
        for &i in schedule.iter().rev() {
            if let Some(p) = parent[i] {
                let sep = &separators[i];
                core.push((Step::Marginalize, TableOp { log_slot: slot, ..op(&mut plan, i, sep, up_at[i]) }));
                core.push((Step::Absorb, op(&mut plan, p, sep, up_at[i])));
                slot += 1;
            }
        }
        let root = schedule.first().copied().unwrap_or(0);
        core.push((Step::Marginalize, TableOp { log_slot: slot, ..op(&mut plan, root, &[], root_at) }));
        for &i in schedule {
            if let Some(p) = parent[i] {
                let sep = &separators[i];
                core.push((Step::Marginalize, op(&mut plan, p, sep, down_at[i])));
                core.push((Step::Absorb, TableOp { divisor: up_at[i] as u32, ..op(&mut plan, i, sep, down_at[i]) }));
            }
        }
        for ((c, s), &at) in outputs.iter().zip(&output_at) {
            core.push((Step::Marginalize, op(&mut plan, *c, s, at)));
        }
        plan.log_len = slot as usize + 1;
        if plan.index.len() > u32::MAX as usize {
            return Err(invalid("junction tree: its index tables are too large to address in 32 bits"));
        }
        let (message_len, log_len, arena_len) =
            (plan.message_len as u32, plan.log_len as u32, plan.potentials.len() as u32);
        let sized = |op: TableOp| TableOp { message_len, log_len, arena_len, ..op };
        plan.inputs = plan.inputs.iter().map(|&op| sized(op)).collect();
        plan.core = core.into_iter().map(|(s, op)| (s, sized(op))).collect();
        Ok(plan)
    }

    /// The steps for a batch whose cases observe (some of) `observed`, and each case's
    /// messages with its likelihoods in place (ones where a case leaves a variable out).
    fn prepare(&self, cases: &[Likelihoods]) -> Result<(Vec<PlanStep>, Vec<f64>)> {
        let n = self.input_len.len();
        let mut observed = vec![false; n];
        for (v, l) in cases.iter().flatten() {
            let card = *self
                .input_len
                .get(*v)
                .ok_or_else(|| invalid(format!("evidence on variable {v}: there are only {n} variables")))?;
            if l.len() != card {
                return Err(invalid(format!("evidence on variable {v}: {} weights for {card} states", l.len())));
            }
            observed[*v] = true;
        }
        let mut messages = vec![0.0; cases.len() * self.message_len];
        for (case, msg) in cases.iter().zip(messages.chunks_mut(self.message_len.max(1))) {
            for v in (0..n).filter(|&v| observed[v]) {
                msg[self.input_at[v]..][..self.input_len[v]].fill(1.0);
            }
            for (v, l) in case {
                let at = &mut msg[self.input_at[*v]..][..l.len()];
                at.iter_mut().zip(l).for_each(|(m, &w)| *m *= w);
            }
        }
        let steps = (0..n)
            .filter(|&v| observed[v])
            .map(|v| (Step::Absorb, self.inputs[v]))
            .chain(self.core.iter().copied())
            .collect();
        Ok((steps, messages))
    }

    /// Propagates every case: on the CPU in f64, on a GPU engine in f32. `None` for a case
    /// whose evidence has probability 0.
    pub(crate) fn run(&self, engine: &Engine, cases: &[Likelihoods]) -> Result<Vec<Option<Outcome>>> {
        let (steps, mut messages) = self.prepare(cases)?;
        let mut logs = vec![0.0; cases.len() * self.log_len];
        engine.table_plan(
            &steps,
            &self.index,
            &self.potentials,
            self.message_len,
            self.log_len,
            &mut messages,
            &mut logs,
        )?;
        let impossible = f64::from(LOG_ZERO) / 2.0;
        Ok(messages
            .chunks(self.message_len.max(1))
            .zip(logs.chunks(self.log_len.max(1)))
            .map(|(msg, log)| {
                if log.iter().any(|&l| l <= impossible) {
                    return None;
                }
                let marginals = self
                    .output_len
                    .iter()
                    .zip(&self.output_at)
                    .map(|(&k, &at)| {
                        let m = &msg[at..at + k];
                        let total: f64 = m.iter().sum();
                        m.iter().map(|p| p / total).collect()
                    })
                    .collect();
                Some(Outcome { log_prob_evidence: self.log_offset + log.iter().sum::<f64>(), marginals })
            })
            .take(cases.len())
            .collect())
    }

    /// Each clique's calibrated table for one case, normalised (the arena after both passes),
    /// and the case's `ln P(evidence)` (the scales the collect pass took out, as in
    /// [`Plan::run`]); `None` when the evidence is impossible.
    pub(super) fn beliefs(&self, case: &Likelihoods) -> Result<Option<(Vec<Vec<f64>>, f64)>> {
        let (steps, mut messages) = self.prepare(std::slice::from_ref(case))?;
        let mut arena = self.potentials.clone();
        let mut log_prob = self.log_offset;
        for (step, op) in &steps {
            match step {
                Step::Marginalize => {
                    let Some(log_top) = bel_kernels::table_ops::marginalize(op, &self.index, &arena, &mut messages)
                    else {
                        return Ok(None);
                    };
                    if op.log_slot != NONE {
                        log_prob += log_top;
                    }
                }
                Step::Absorb => bel_kernels::table_ops::absorb(op, &self.index, &mut arena, &messages),
            }
        }
        let mut bounds = self.clique_at.clone();
        bounds.push(arena.len());
        let tables = bounds
            .windows(2)
            .map(|w| {
                let table = &arena[w[0]..w[1]];
                let total: f64 = table.iter().sum();
                table.iter().map(|p| p / total).collect()
            })
            .collect();
        Ok(Some((tables, log_prob)))
    }
}
