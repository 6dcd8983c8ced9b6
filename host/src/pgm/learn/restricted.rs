//! One case's inference over only the variables it misses: every CPT restricted to the case's
//! observed values becomes a factor over its missing variables, and a junction tree of those
//! factors alone gives the case's family posteriors and `ln P(observed values)`.
//!
//! The network's own junction tree propagates every clique whatever the case observes. On a
//! network whose cliques are large (WATER's largest holds 1.7 million entries) and a case that
//! misses a few values, that is millions of entries per case where the restricted tree holds a
//! few hundred; on small networks compiling a tree per case costs more than propagating the
//! shared one, hence [`large`] and [`few`].

use crate::pgm::infer::junction_tree::JunctionTree;
use crate::pgm::model::factor::Factor;
use crate::pgm::model::network::BayesNet;
use crate::runtime::Result;

/// Above this many clique entries the network's tree costs more per case than a restricted one.
const SHARED_TREE_ENTRIES: f64 = (1u64 << 15) as f64;

/// Restricted trees stop paying when a case misses this many values or more (a DBN unrolled
/// over its sequence, whose holes make a tree nearly the network's own).
const MAX_MISSING: usize = 64;

/// Whether `jt`, a network's junction tree, is large enough that a case missing a
/// [`few`] values is better propagated on its own restricted tree.
pub(crate) fn large(jt: &JunctionTree, cards: &[usize]) -> bool {
    let entries: f64 = jt.cliques().iter().map(|c| c.iter().map(|&v| cards[v] as f64).product::<f64>()).sum();
    entries > SHARED_TREE_ENTRIES
}

/// Whether a case missing `missing` values is one a restricted tree serves.
pub(crate) fn few(missing: usize) -> bool {
    missing < MAX_MISSING
}

/// A case's restricted model: the tree over its missing variables (renumbered `0..`), the
/// cardinalities, and for each CPT the family cells its restricted factor's entries stand for.
pub(crate) struct Restricted {
    pub(crate) missing: Vec<usize>,
    pub(crate) cards: Vec<usize>,
    pub(crate) jt: JunctionTree,
    /// Per CPT: its restricted factor's variables (renumbered) and, per entry of that factor,
    /// the CPT cell it is.
    families: Vec<(Vec<usize>, Vec<usize>)>,
    /// `ln` of the product of the CPT entries the observed values fix alone.
    log_fixed: f64,
}

impl Restricted {
    /// The restricted model of `row` (which misses at least one value) under `net`.
    pub(crate) fn of(net: &BayesNet, row: &[Option<usize>]) -> Result<Restricted> {
        let cards = net.cardinalities();
        let missing: Vec<usize> = (0..row.len()).filter(|&v| row[v].is_none()).collect();
        let mut local = vec![usize::MAX; row.len()];
        for (i, &v) in missing.iter().enumerate() {
            local[v] = i;
        }
        let mut factors = Vec::new();
        let mut families = Vec::with_capacity(net.cpts.len());
        let mut log_fixed = 0.0;
        let mut x: Vec<usize> = row.iter().map(|s| s.unwrap_or(0)).collect();
        for cpt in &net.cpts {
            let family: Vec<usize> = cpt.parents.iter().copied().chain([cpt.child]).collect();
            let free: Vec<usize> = family.iter().copied().filter(|&v| row[v].is_none()).collect();
            let size: usize = free.iter().map(|&v| cards[v]).product();
            let mut cells = Vec::with_capacity(size);
            let mut logs = Vec::with_capacity(size);
            // The free variables' joint states in row-major order (the last fastest), each
            // CPT cell read with the observed values fixed.
            for e in 0..size {
                let mut rest = e;
                for &v in free.iter().rev() {
                    x[v] = rest % cards[v];
                    rest /= cards[v];
                }
                let cell = family.iter().fold(0, |r, &v| r * cards[v] + x[v]);
                cells.push(cell);
                logs.push(cpt.table[cell].ln());
            }
            let vars: Vec<usize> = free.iter().map(|&v| local[v]).collect();
            if free.is_empty() {
                log_fixed += logs[0];
            } else {
                factors.push(Factor::new(vars.clone(), free.iter().map(|&v| cards[v]).collect(), logs)?);
            }
            families.push((vars, cells));
        }
        let local_cards: Vec<usize> = missing.iter().map(|&v| cards[v]).collect();
        let jt = JunctionTree::from_factors(local_cards.clone(), &factors)?;
        Ok(Restricted { missing, cards: local_cards, jt, families, log_fixed })
    }

    /// The calibrated clique tables and `ln P(observed values)`; `None` when that is 0.
    pub(crate) fn calibrate(&self) -> Result<Option<(Vec<Vec<f64>>, f64)>> {
        if self.log_fixed == f64::NEG_INFINITY {
            return Ok(None);
        }
        Ok(self.jt.clique_tables(&Vec::new())?.map(|(tables, log_z)| (tables, self.log_fixed + log_z)))
    }

    /// Adds `n` times each CPT's posterior over its cells, from calibrated `tables`, to `counts`.
    pub(crate) fn add_counts(&self, tables: &[Vec<f64>], n: f64, counts: &mut [Vec<f64>]) {
        for ((vars, cells), count) in self.families.iter().zip(counts.iter_mut()) {
            if vars.is_empty() {
                count[cells[0]] += n;
                continue;
            }
            // A clique holding the family's free variables, its entries summed onto them.
            let (c, clique) = self
                .jt
                .cliques()
                .iter()
                .enumerate()
                .find(|(_, k)| vars.iter().all(|v| k.contains(v)))
                .expect("a junction tree has a clique holding each factor's variables");
            let at: Vec<usize> = vars.iter().map(|v| clique.iter().position(|u| u == v).expect("held")).collect();
            let mut digits = vec![0usize; clique.len()];
            for &q in &tables[c] {
                let entry = at.iter().fold(0, |r, &i| r * self.cards[clique[i]] + digits[i]);
                count[cells[entry]] += n * q;
                for i in (0..clique.len()).rev() {
                    digits[i] += 1;
                    if digits[i] < self.cards[clique[i]] {
                        break;
                    }
                    digits[i] = 0;
                }
            }
        }
    }
}
