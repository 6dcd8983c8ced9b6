//! A junction tree whose structure is compiled once and whose potentials change every call: a
//! filter multiplies the same CPTs by a new belief and new evidence at each slice, so the
//! triangulation, the constant part of each clique's potential and every index map between a
//! clique and its separators and scopes are paid once per run. [`crate::pgm::JunctionTree`]
//! fixes its potentials at compile time, hence this small Hugin tree over linear tables.
//!
//! Tables are linear-space `f64` laid out row-major over their variables (the last fastest),
//! as [`Factor`] lays out its logs. Each upward message is rescaled to a largest entry of 1 and
//! the logs of the scales summed, so nothing underflows however long a product gets. Buffers
//! live in a [`Calibration`] that the caller keeps, so a step allocates nothing.

use crate::pgm::Factor;
use crate::pgm::infer::propagation::{Plan, Shape};
use crate::pgm::infer::triangulation::{CliqueTree, Heuristic, clique_tree, greedy};
use crate::runtime::{Result, invalid};

/// Cliques of a min-fill triangulation of the scopes' interaction graph, joined by a maximum
/// spanning tree on separator sizes; `slot_clique[i]` is the smallest clique holding scope `i`.
#[derive(Clone, Debug)]
pub(crate) struct StepTree {
    cliques: Vec<Vec<usize>>,
    sizes: Vec<usize>,
    /// Cliques with every parent before its children, the root first.
    schedule: Vec<usize>,
    parent: Vec<Option<usize>>,
    children: Vec<Vec<usize>>,
    slot_clique: Vec<usize>,
    scopes: Vec<Vec<usize>>,
    scope_sizes: Vec<usize>,
    /// `slot_map[i]`: the entry of scope `i` that each entry of its clique projects onto.
    slot_map: Vec<Projection>,
    /// For a non-root clique `c`, the entries of the separator with its parent that the
    /// parent's entries project onto. A child lists the separator's variables first, so its
    /// own entries project onto the separator in runs of `run[c]` (see [`StepTree::compile`]).
    down_map: Vec<Projection>,
    run: Vec<usize>,
    sep_sizes: Vec<usize>,
}

/// An index map from a table's entries onto a smaller table's, with how to sum along it.
#[derive(Clone, Debug, Default)]
struct Projection {
    map: Vec<u32>,
    /// How [`Projection::project`] sums: in runs when consecutive entries mostly share a
    /// target (the variables summed out are the fastest), else gathering each target's
    /// entries. Adding each entry where it goes instead would chain every add behind the
    /// store of the last one to the same target, a few entries back; summing one target at a
    /// time in a register keeps the targets' sums independent of each other.
    sum: Sum,
}

#[derive(Clone, Debug, Default)]
enum Sum {
    #[default]
    Runs,
    /// The entries grouped by target (`order`); target `t`'s end in `order` is `ends[t]`.
    Gather { order: Vec<u32>, ends: Vec<u32> },
}

impl Projection {
    fn new(map: Vec<u32>) -> Projection {
        let changes = map.windows(2).filter(|w| w[0] != w[1]).count();
        if 2 * changes < map.len() {
            return Projection { map, sum: Sum::Runs };
        }
        let targets = map.iter().map(|&t| t as usize + 1).max().unwrap_or(0);
        let mut ends = vec![0u32; targets];
        for &t in &map {
            ends[t as usize] += 1;
        }
        let mut next: Vec<u32> = ends.iter().scan(0, |at, &n| Some(std::mem::replace(at, *at + n))).collect();
        ends.iter_mut().zip(&next).for_each(|(e, &start)| *e += start);
        let mut order = vec![0u32; map.len()];
        for (e, &t) in map.iter().enumerate() {
            order[next[t as usize] as usize] = e as u32;
            next[t as usize] += 1;
        }
        Projection { map, sum: Sum::Gather { order, ends } }
    }

    /// `dst[t] = sum of src[e] over the entries e with map[e] = t`.
    fn project(&self, src: &[f64], dst: &mut [f64]) {
        match &self.sum {
            Sum::Gather { order, ends } => {
                let mut start = 0;
                for (d, &end) in dst.iter_mut().zip(ends) {
                    *d = order[start..end as usize].iter().map(|&e| src[e as usize]).sum::<f64>();
                    start = end as usize;
                }
            }
            Sum::Runs => {
                dst.fill(0.0);
                let Some(&first) = self.map.first() else { return };
                let (mut at, mut acc) = (first, 0.0);
                for (&x, &i) in src.iter().zip(&self.map) {
                    if i != at {
                        dst[at as usize] += acc;
                        (at, acc) = (i, 0.0);
                    }
                    acc += x;
                }
                dst[at as usize] += acc;
            }
        }
    }

    /// `table[e] *= values[map[e]]` for every entry.
    fn multiply(&self, table: &mut [f64], values: &[f64]) {
        for (x, &i) in table.iter_mut().zip(&self.map) {
            *x *= values[i as usize];
        }
    }
}

/// Buffers and results of one propagation: each clique's normalised belief and the log of the
/// total weight of the product of the factors.
#[derive(Clone, Debug, Default)]
pub(crate) struct Calibration {
    beliefs: Vec<Vec<f64>>,
    up: Vec<Vec<f64>>,
    ratio: Vec<Vec<f64>>,
    /// The factor each upward message was divided by, so that the downward pass can undo it
    /// on the separator instead of renormalising every clique.
    scales: Vec<f64>,
    pub log_z: f64,
}

/// For each entry of a table over `vars` (with `cards`), the entry of the table over `target`
/// (a subset of `vars`, in its own order) that it projects onto.
fn index_map(vars: &[usize], cards: &[usize], target: &[usize]) -> Vec<u32> {
    let mut stride = vec![0usize; vars.len()];
    let mut s = 1;
    for &t in target.iter().rev() {
        if let Some(i) = vars.iter().position(|&v| v == t) {
            stride[i] = s;
        }
        s *= cards[t];
    }
    let local: Vec<usize> = vars.iter().map(|&v| cards[v]).collect();
    let size: usize = local.iter().product();
    let mut out = Vec::with_capacity(size);
    let mut digits = vec![0; vars.len()];
    let mut at = 0usize;
    for _ in 0..size {
        out.push(at as u32);
        for d in (0..vars.len()).rev() {
            digits[d] += 1;
            at += stride[d];
            if digits[d] < local[d] {
                break;
            }
            digits[d] = 0;
            at -= stride[d] * local[d];
        }
    }
    out
}

impl StepTree {
    /// Compiles a tree in which each of `scopes` (sets of variable ids below `cards.len()`) lies
    /// in one clique. Errors when a clique table would exceed [`crate::pgm::model::factor::MAX_ENTRIES`].
    pub(crate) fn compile(cards: &[usize], scopes: &[Vec<usize>]) -> Result<StepTree> {
        let n = cards.len();
        let mut present = vec![false; n];
        for s in scopes {
            for &a in s {
                if a >= n {
                    return Err(invalid(format!("scope {s:?} names variable {a} of {n}")));
                }
                present[a] = true;
            }
        }
        // Min-fill over the variables the scopes name; ties go to the smaller clique, then the
        // lower index.
        let present: Vec<usize> = (0..n).filter(|&v| present[v]).collect();
        let eliminated = greedy(scopes.iter().map(Vec::as_slice), &present, cards, Heuristic::MinFill, None);
        // The junction tree of the elimination's maximal cliques, root first (the one builder
        // every junction tree in bel uses).
        let CliqueTree { mut cliques, mut parent } = clique_tree(&eliminated);
        if cliques.is_empty() {
            cliques.push(Vec::new());
            parent.push(None);
        }
        let mut sizes = Vec::with_capacity(cliques.len());
        for c in &cliques {
            match c.iter().try_fold(1usize, |e, &v| e.checked_mul(cards[v])) {
                Some(e) if e <= crate::pgm::model::factor::MAX_ENTRIES && e <= u32::MAX as usize => sizes.push(e),
                _ => return Err(invalid(format!("a clique over {} variables is too large to tabulate", c.len()))),
            }
        }
        let k = cliques.len();
        let schedule: Vec<usize> = (0..k).collect();
        let mut children = vec![Vec::new(); k];
        let mut down_map = vec![Projection::default(); k];
        let mut run = vec![1; k];
        let mut sep_sizes = vec![1; k];
        // Parents come first in the schedule, so a parent's order is final before its
        // children's maps are made from it.
        for &c in &schedule[1..] {
            if let Some(p) = parent[c] {
                children[p].push(c);
                // The child lists the variables it shares with its parent first: its table is
                // then `run` consecutive entries per separator entry, so the message up is a
                // sum over each run and the update down scales each run by one number, with
                // no index map at all.
                let (s, own): (Vec<usize>, Vec<usize>) = cliques[c].iter().partition(|v| cliques[p].contains(v));
                down_map[c] = Projection::new(index_map(&cliques[p], cards, &s));
                sep_sizes[c] = s.iter().map(|&v| cards[v]).product();
                run[c] = sizes[c] / sep_sizes[c];
                cliques[c] = [s, own].concat();
            }
        }
        let slot_clique = scopes
            .iter()
            .map(|s| {
                (0..k)
                    .filter(|&c| s.iter().all(|v| cliques[c].contains(v)))
                    .min_by_key(|&c| sizes[c])
                    .ok_or_else(|| invalid(format!("no clique holds scope {s:?}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let slot_map =
            scopes.iter().zip(&slot_clique).map(|(s, &c)| Projection::new(index_map(&cliques[c], cards, s))).collect();
        let scope_sizes = scopes.iter().map(|s| s.iter().map(|&v| cards[v]).product()).collect();
        Ok(StepTree {
            cliques,
            sizes,
            schedule,
            parent,
            children,
            slot_clique,
            scopes: scopes.to_vec(),
            scope_sizes,
            slot_map,
            down_map,
            run,
            sep_sizes,
        })
    }

    /// This tree as a flat plan for `bel_kernels::table_ops`, to propagate a batch of cases
    /// at once: `base` (from [`StepTree::potentials`]) makes the clique tables, every scope
    /// slot is an input (multiplied in for the cases that give it a table, as
    /// [`StepTree::calibrate`]'s factors are) and the slots `outputs` are read back.
    pub(crate) fn plan(&self, cards: &[usize], base: &[Vec<f64>], outputs: &[usize]) -> Result<Plan> {
        let shape = Shape { cards, cliques: &self.cliques, parent: &self.parent, schedule: &self.schedule };
        let slot = |s: usize| (self.slot_clique[s], self.scopes[s].clone());
        let inputs: Vec<_> = (0..self.scopes.len()).map(slot).collect();
        let outputs: Vec<_> = outputs.iter().map(|&s| slot(s)).collect();
        Plan::from_tables(&shape, base.to_vec(), &inputs, &outputs)
    }

    /// Number of scope slots.
    pub(crate) fn slots(&self) -> usize {
        self.scopes.len()
    }

    /// Largest clique table, in entries.
    pub(crate) fn largest_clique(&self) -> usize {
        self.sizes.iter().copied().max().unwrap_or(1)
    }

    /// Each clique's product of `factors` (linear tables laid out over their slot's scope),
    /// for the part of the potentials that stays the same from call to call.
    pub(crate) fn potentials(&self, factors: &[(usize, &[f64])]) -> Result<Vec<Vec<f64>>> {
        let mut out: Vec<Vec<f64>> = self.sizes.iter().map(|&s| vec![1.0; s]).collect();
        self.multiply(&mut out, factors)?;
        Ok(out)
    }

    fn multiply(&self, tables: &mut [Vec<f64>], factors: &[(usize, &[f64])]) -> Result<()> {
        for &(slot, values) in factors {
            let size = *self.scope_sizes.get(slot).ok_or_else(|| invalid(format!("no scope slot {slot}")))?;
            if values.len() != size {
                return Err(invalid(format!(
                    "a table for scope {:?} has {} entries, not {size}",
                    self.scopes[slot],
                    values.len()
                )));
            }
            self.slot_map[slot].multiply(&mut tables[self.slot_clique[slot]], values);
        }
        Ok(())
    }

    /// Propagates `base` (from [`StepTree::potentials`]) times `factors` into `cal`. Errors
    /// when the product is 0 everywhere (impossible evidence) and on a table of the wrong size.
    pub(crate) fn calibrate(
        &self,
        cal: &mut Calibration,
        base: &[Vec<f64>],
        factors: &[(usize, &[f64])],
    ) -> Result<()> {
        let k = self.cliques.len();
        if cal.beliefs.len() != k {
            cal.beliefs = self.sizes.iter().map(|&s| vec![0.0; s]).collect();
            cal.up = self.sep_sizes.iter().map(|&s| vec![0.0; s]).collect();
            cal.ratio = cal.up.clone();
            cal.scales = vec![1.0; k];
        }
        for (b, p) in cal.beliefs.iter_mut().zip(base) {
            b.copy_from_slice(p);
        }
        self.multiply(&mut cal.beliefs, factors)?;
        let impossible = || invalid("the evidence is impossible: its probability is 0");
        // Collect: each clique times its children's messages, then its message to its parent.
        // The scales' product, with its log moved into `log_z` before it can under- or
        // overflow: one `ln` per step instead of one per clique.
        let (mut log_z, mut product) = (0.0, 1.0f64);
        for &c in self.schedule.iter().rev() {
            let (beliefs, up) = (&mut cal.beliefs, &mut cal.up);
            for &ch in &self.children[c] {
                self.down_map[ch].multiply(&mut beliefs[c], &up[ch]);
            }
            if self.parent[c].is_some() {
                let m = &mut up[c];
                sum_runs(&beliefs[c], self.run[c], m);
                let scale = m.iter().copied().fold(0.0, f64::max);
                if scale.is_nan() || scale <= 0.0 {
                    return Err(impossible());
                }
                let inv = 1.0 / scale;
                m.iter_mut().for_each(|x| *x *= inv);
                cal.scales[c] = scale;
                product *= scale;
                if !(1e-150..=1e150).contains(&product) {
                    log_z += product.ln();
                    product = 1.0;
                }
            }
        }
        let root = self.schedule[0];
        let total: f64 = cal.beliefs[root].iter().sum();
        if total.is_nan() || total <= 0.0 || total.is_infinite() {
            return Err(impossible());
        }
        cal.log_z = log_z + product.ln() + total.ln();
        cal.beliefs[root].iter_mut().for_each(|x| *x /= total);
        // Distribute (Hugin): a child's belief so far lacks only the rest of the tree, which is
        // the parent's belief on the separator divided by the child's own message (0/0 = 0).
        // The message was the child's separator marginal divided by its scale, so dividing by
        // the scale too leaves the child summing to its parent's total, 1: no pass over the
        // clique to renormalise it.
        for &c in &self.schedule {
            for &ch in &self.children[c] {
                let r = &mut cal.ratio[ch];
                self.down_map[ch].project(&cal.beliefs[c], r);
                let inv = 1.0 / cal.scales[ch];
                for (r, &u) in r.iter_mut().zip(&cal.up[ch]) {
                    *r = if u > 0.0 { *r / u * inv } else { 0.0 };
                }
                scale_runs(&mut cal.beliefs[ch], self.run[ch], r);
            }
        }
        Ok(())
    }

    /// The normalised marginal over scope `slot` (laid out over that scope), written to `out`.
    pub(crate) fn marginal_into(&self, cal: &Calibration, slot: usize, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.scope_sizes[slot], 0.0);
        self.slot_map[slot].project(&cal.beliefs[self.slot_clique[slot]], out);
        let sum: f64 = out.iter().sum();
        if sum > 0.0 {
            out.iter_mut().for_each(|x| *x /= sum);
        }
    }

    pub(crate) fn marginal(&self, cal: &Calibration, slot: usize) -> Vec<f64> {
        let mut out = Vec::new();
        self.marginal_into(cal, slot, &mut out);
        out
    }
}

/// `dst[i] = sum of src's run i`, runs of `run` consecutive entries. Binary and ternary
/// variables make runs of 2, 3 and 4 in every tree: a length known at compile time turns each
/// run's sum into a few adds instead of a loop of its own (BAT's exact filter 46 -> 38 ms per
/// 1,000 slices, Boyen-Koller fully factored 2.2 -> 1.7 ms).
fn sum_runs(src: &[f64], run: usize, dst: &mut [f64]) {
    fn fixed<const N: usize>(src: &[f64], dst: &mut [f64]) {
        for (d, r) in dst.iter_mut().zip(src.as_chunks::<N>().0) {
            *d = r.iter().sum();
        }
    }
    match run {
        1 => dst.copy_from_slice(&src[..dst.len()]),
        2 => fixed::<2>(src, dst),
        3 => fixed::<3>(src, dst),
        4 => fixed::<4>(src, dst),
        _ => dst.iter_mut().zip(src.chunks_exact(run)).for_each(|(d, r)| *d = r.iter().sum()),
    }
}

/// `table`'s run `i` (of `run` consecutive entries) times `by[i]`, with [`sum_runs`]' constant
/// lengths.
fn scale_runs(table: &mut [f64], run: usize, by: &[f64]) {
    fn fixed<const N: usize>(table: &mut [f64], by: &[f64]) {
        for (r, &b) in table.as_chunks_mut::<N>().0.iter_mut().zip(by) {
            r.iter_mut().for_each(|x| *x *= b);
        }
    }
    match run {
        1 => table.iter_mut().zip(by).for_each(|(x, &b)| *x *= b),
        2 => fixed::<2>(table, by),
        3 => fixed::<3>(table, by),
        4 => fixed::<4>(table, by),
        _ => table.chunks_exact_mut(run).zip(by).for_each(|(r, &b)| r.iter_mut().for_each(|x| *x *= b)),
    }
}

/// A factor over `vars` from a linear table laid out over them.
pub(crate) fn to_factor(vars: &[usize], cards: &[usize], values: &[f64]) -> Result<Factor> {
    Factor::from_values(vars.to_vec(), vars.iter().map(|&v| cards[v]).collect(), values)
}
