//! Exact inference on a junction tree: the network is compiled once (moralised, triangulated by
//! min-fill, its maximal cliques joined into a tree) and every evidence case is then two passes
//! of messages over that tree, which gives all marginals at the cost of about two
//! eliminations, where [`crate::pgm::infer::elimination::posteriors`] pays one per variable.
//!
//! Propagation is Hugin's, on the flat plan of [`crate::pgm::infer::propagation`]: tables in linear space
//! with every message rescaled to a largest entry of 1 and the logs of the scales summed, so
//! nothing underflows; the same plan runs a batch of evidence cases on the GPU.

use rayon::prelude::*;

use crate::pgm::infer::elimination::{Heuristic, impossible, resolve_evidence};
use crate::pgm::infer::propagation::{Likelihoods, Outcome, Plan, Shape};
use crate::pgm::infer::triangulation::{self, CliqueTree, clique_tree};
use crate::pgm::model::factor::{Factor, MAX_ENTRIES};
use crate::pgm::model::network::BayesNet;
use crate::runtime::{Engine, Result, invalid};

/// A compiled network: cliques, the tree joining them and each clique's product of CPTs.
#[derive(Clone, Debug)]
pub struct JunctionTree {
    /// The network a tree was built from, which names its variables and states for evidence
    /// given by name; `None` for a tree built from bare factors, which takes evidence by index.
    net: Option<BayesNet>,
    cards: Vec<usize>,
    order: Vec<usize>,
    /// Variables of each maximal clique, ascending.
    cliques: Vec<Vec<usize>>,
    /// `parent[i]` is clique `i`'s neighbour towards the root (clique `schedule[0]`).
    parent: Vec<Option<usize>>,
    /// Cliques with every parent before its children: distribute runs it forwards, collect
    /// backwards.
    schedule: Vec<usize>,
    sizes: Vec<usize>,
    plan: Plan,
}

/// The size of one clique: its number of variables and of table entries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CliqueSize {
    pub variables: usize,
    pub entries: usize,
}

/// The result of propagating one evidence case.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibrated {
    /// Natural log of the probability of the evidence (with soft evidence, of the product of the
    /// CPTs and the likelihoods summed over every state), exactly 0 without any evidence, as in
    /// [`crate::pgm::infer::elimination::Posteriors`]; from [`JunctionTree::calibrate_states`], the log of
    /// the factors' total weight agreeing with the evidence (a Markov network's `log Z(e)`).
    pub log_prob_evidence: f64,
    /// `marginals[v][s] = P(variable v is in state s | evidence)`, in the network's order.
    pub marginals: Vec<Vec<f64>>,
}

impl JunctionTree {
    /// Compiles `net`. The elimination cliques of a min-fill order over the moral graph (each
    /// CPT's family made a clique) triangulate it; the maximal ones are joined along the
    /// elimination tree ([`crate::pgm::infer::triangulation::clique_tree`]), which has the junction tree
    /// property, all in time near-linear in the size of the cliques. Each CPT goes to the
    /// smallest clique holding its family. Errors
    /// on a network that fails [`BayesNet::validate`] or has no variables, and on a clique table above
    /// [`MAX_ENTRIES`].
    pub fn build(net: &BayesNet) -> Result<JunctionTree> {
        net.validate()?;
        if net.variables.is_empty() {
            let which = if net.name.is_empty() { "the network".to_string() } else { format!("network {}", net.name) };
            return Err(invalid(format!("{which} declares no variables, so there is nothing to infer")));
        }
        Self::build_staged(net, None)
    }

    /// [`JunctionTree::build`] with one more elimination order among those tried: every
    /// variable after those of lower `stages` (one per variable), min-fill within a stage. A
    /// DBN unrolled over many slices, staged by slice, is triangulated like its filter's
    /// interface; the greedy orders alone left a 21-variable clique on a 12-variable 2TBN
    /// whose filter's largest clique holds 14.
    pub fn build_staged(net: &BayesNet, stages: Option<&[u32]>) -> Result<JunctionTree> {
        net.validate()?;
        if net.variables.is_empty() {
            let which = if net.name.is_empty() { "the network".to_string() } else { format!("network {}", net.name) };
            return Err(invalid(format!("{which} declares no variables, so there is nothing to infer")));
        }
        if stages.is_some_and(|s| s.len() != net.variables.len()) {
            return Err(invalid(format!("junction tree: stages must name one per variable of {}", net.name)));
        }
        let names: Vec<&str> = net.variables.iter().map(|v| v.name.as_str()).collect();
        let mut tree = Self::compile(&net.name, &names, net.cardinalities(), &net.factors()?, stages)?;
        tree.net = Some(net.clone());
        Ok(tree)
    }

    /// Compiles the product of `factors` over variables `0..cards.len()`, such as a Markov
    /// network's potentials, as [`JunctionTree::build`] compiles a network's CPTs (factor scopes
    /// play the part of families). Its evidence is given by index, to
    /// [`JunctionTree::calibrate_states`]. Errors when a factor names a variable out of range or
    /// disagrees with `cards`, and on a clique table above [`MAX_ENTRIES`].
    pub fn from_factors(cards: Vec<usize>, factors: &[Factor]) -> Result<JunctionTree> {
        if cards.is_empty() {
            return Err(invalid("junction tree: the model has no variables, so there is nothing to infer"));
        }
        for f in factors {
            if let Some((&v, &c)) = f.vars().iter().zip(f.cards()).find(|&(&v, &c)| cards.get(v) != Some(&c)) {
                return Err(invalid(format!(
                    "junction tree: a factor gives variable {v} cardinality {c}, but there are {} variables \
                     with cardinalities {cards:?}",
                    cards.len()
                )));
            }
        }
        let names: Vec<String> = (0..cards.len()).map(|v| v.to_string()).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        Self::compile("factors", &names, cards, factors, None)
    }

    /// The compilation behind both constructors; `names` label variables in errors only.
    fn compile(
        name: &str,
        names: &[&str],
        cards: Vec<usize>,
        families: &[Factor],
        stages: Option<&[u32]>,
    ) -> Result<JunctionTree> {
        let n = cards.len();
        let all: Vec<usize> = (0..n).collect();
        // The elimination cliques' total size is what propagation costs; keep the order with the
        // smallest (computed in f64 so that a hopeless order cannot overflow).
        let total = |e: &[(usize, Vec<usize>)]| -> f64 {
            e.iter().map(|(v, around)| around.iter().chain([v]).map(|&u| cards[u] as f64).product::<f64>()).sum()
        };
        // The searches are independent: one per core.
        let staged = stages.map(|s| (Heuristic::MinFill, Some(s)));
        let searches: Vec<(Heuristic, Option<&[u32]>)> =
            [Heuristic::MinFill, Heuristic::WeightedMinFill, Heuristic::MinWeight]
                .map(|h| (h, None))
                .into_iter()
                .chain(staged)
                .collect();
        let eliminated = searches
            .into_par_iter()
            .map(|(h, s)| triangulation::greedy(families.iter().map(Factor::vars), &all, &cards, h, s))
            .collect::<Vec<_>>()
            .into_iter()
            .min_by(|a, b| total(a).total_cmp(&total(b)))
            .unwrap_or_default();
        let order: Vec<usize> = eliminated.iter().map(|(v, _)| *v).collect();
        let tree = clique_tree(&eliminated);
        let holding = tree.holding(n);
        let CliqueTree { cliques, parent } = tree;
        let schedule: Vec<usize> = (0..cliques.len()).collect();
        let m = cliques.len();
        let sizes: Vec<usize> = cliques
            .iter()
            .map(|c| {
                let entries = c.iter().try_fold(1usize, |e, &v| e.checked_mul(cards[v])).filter(|&e| e <= MAX_ENTRIES);
                entries.ok_or_else(|| {
                    let members: Vec<&str> = c.iter().map(|&v| names[v]).collect();
                    invalid(format!(
                        "junction tree of {name}: the clique {{{}}} needs more than {MAX_ENTRIES} entries",
                        members.join(", ")
                    ))
                })
            })
            .collect::<Result<_>>()?;

        // The smallest clique holding every one of `vars` (the first such of equal size), looked
        // up among the cliques of the one of them in fewest.
        let smallest_holding = |vars: &[usize]| {
            let rarest = vars.iter().min_by_key(|&&v| holding[v].len())?;
            holding[*rarest]
                .iter()
                .copied()
                .filter(|&i| vars.iter().all(|v| cliques[i].binary_search(v).is_ok()))
                .min_by_key(|&i| sizes[i])
        };
        let home: Vec<usize> = (0..n).map(|v| smallest_holding(&[v]).unwrap_or(0)).collect();
        let mut assigned: Vec<Vec<&Factor>> = vec![Vec::new(); m];
        for family in families {
            let i = if family.vars().is_empty() {
                // A constant: every clique holds its (empty) scope.
                (0..m).min_by_key(|&i| sizes[i])
            } else {
                smallest_holding(family.vars())
            };
            let i =
                i.ok_or_else(|| invalid(format!("junction tree: no clique holds the family {:?}", family.vars())))?;
            assigned[i].push(family);
        }
        let shape = Shape { cards: &cards, cliques: &cliques, parent: &parent, schedule: &schedule };
        let plan = Plan::new(&shape, &home, &assigned)?;
        Ok(JunctionTree { net: None, cards, order, cliques, parent, schedule, sizes, plan })
    }

    /// The min-fill elimination order that triangulated the moral graph.
    pub fn elimination_order(&self) -> &[usize] {
        &self.order
    }

    /// Clique indices root first, each clique after its parent.
    pub fn schedule(&self) -> &[usize] {
        &self.schedule
    }

    /// The variables of each clique, ascending.
    pub fn cliques(&self) -> &[Vec<usize>] {
        &self.cliques
    }

    /// The tree's edges as `(child, parent)` pairs of clique indices.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.parent.iter().enumerate().filter_map(|(i, p)| p.map(|p| (i, p)))
    }

    /// The clique with the largest table, which bounds the cost of propagation.
    pub fn largest_clique(&self) -> CliqueSize {
        self.cliques
            .iter()
            .zip(&self.sizes)
            .map(|(c, &entries)| CliqueSize { variables: c.len(), entries })
            .max_by_key(|s| (s.entries, s.variables))
            .unwrap_or(CliqueSize { variables: 0, entries: 1 })
    }

    /// Posterior marginals and `log P(evidence)` given hard evidence as `(variable, state)`
    /// names. Errors as [`crate::pgm::infer::elimination::posteriors`] does.
    pub fn calibrate(&self, evidence: &[(&str, &str)]) -> Result<Calibrated> {
        self.calibrate_soft(evidence, &[])
    }

    /// As [`JunctionTree::calibrate`], with soft evidence too: `(variable, likelihood)` pairs,
    /// one non-negative weight per state (not all zero), multiplied into the joint as a virtual
    /// child observed with `P(observation | state) ∝ likelihood` would be. A one-hot likelihood
    /// is the same as hard evidence.
    pub fn calibrate_soft(&self, hard: &[(&str, &str)], soft: &[(&str, Vec<f64>)]) -> Result<Calibrated> {
        let case = self.likelihoods(hard, soft)?;
        self.propagate(&Engine::cpu(), std::slice::from_ref(&case))?
            .pop()
            .flatten()
            .ok_or_else(|| impossible_soft(hard, soft))
    }

    /// Evidence given by name as likelihoods, ready for [`JunctionTree::calibrate_batch`]:
    /// hard `(variable, state)` pairs become one-hot, soft ones are checked (one finite,
    /// non-negative weight per state, not all 0). Errors name the variable and what is wrong.
    pub fn likelihoods(&self, hard: &[(&str, &str)], soft: &[(&str, Vec<f64>)]) -> Result<Likelihoods> {
        let net = self.net.as_ref().ok_or_else(|| {
            invalid("this junction tree was compiled from bare factors: give evidence by index to calibrate_states")
        })?;
        let cards = &self.cards;
        let observed = resolve_evidence(net, hard)?;
        let mut likelihoods = hard_evidence(cards, &observed);
        for (name, likelihood) in soft {
            let v = net
                .variable_index(name)
                .ok_or_else(|| invalid(format!("soft evidence on {name}: the network has no variable {name}")))?;
            if likelihood.len() != cards[v] {
                return Err(invalid(format!(
                    "soft evidence on {name}: {} weights for {} states",
                    likelihood.len(),
                    cards[v]
                )));
            }
            if likelihood.iter().any(|p| !(p.is_finite() && *p >= 0.0)) || likelihood.iter().all(|&p| p == 0.0) {
                return Err(invalid(format!(
                    "soft evidence on {name}: {likelihood:?} is not a list of finite non-negative weights, not all 0"
                )));
            }
            likelihoods.push((v, likelihood.clone()));
        }
        Ok(likelihoods)
    }

    /// Marginals given hard evidence as `(variable, state)` indices, for a tree from
    /// [`JunctionTree::from_factors`] (or any other). Unlike [`JunctionTree::calibrate`],
    /// `log_prob_evidence` is always the log of the factors' product summed over the states
    /// that agree with the evidence: for a Markov network that is `log Z(e)`, which is not 0
    /// without evidence. Errors on an index out of range, two states for one variable and
    /// evidence of total weight 0.
    pub fn calibrate_states(&self, hard: &[(usize, usize)]) -> Result<Calibrated> {
        let mut observed: Vec<Option<usize>> = vec![None; self.cards.len()];
        for &(v, s) in hard {
            let card = self.cards.get(v).ok_or_else(|| {
                invalid(format!("evidence on variable {v}: there are only {} variables", self.cards.len()))
            })?;
            if s >= *card {
                return Err(invalid(format!("evidence on variable {v}: state {s} of {card}")));
            }
            if let Some(t) = observed[v].replace(s)
                && t != s
            {
                return Err(invalid(format!("evidence gives variable {v} two states: {t} and {s}")));
            }
        }
        let case: Likelihoods =
            observed.iter().enumerate().filter_map(|(v, s)| s.map(|s| (v, one_hot(self.cards[v], s)))).collect();
        let out = self.plan.run(&Engine::cpu(), std::slice::from_ref(&case))?.pop().flatten().ok_or_else(|| {
            let pairs: Vec<String> = hard.iter().map(|(v, s)| format!("{v}={s}")).collect();
            invalid(format!("evidence {} is impossible: its total weight is 0", pairs.join(", ")))
        })?;
        Ok(Calibrated { log_prob_evidence: out.log_prob_evidence, marginals: out.marginals })
    }

    /// Evidence cases given as state indices, row by row with one entry per variable in the
    /// network's order, -1 where a variable is unobserved: each case's likelihoods for
    /// [`Self::calibrate_batch`] (the form in which numpy arrays and C callers hand them over).
    /// Errors on a length that is not whole rows and on a state out of range, naming the case
    /// and the variable.
    pub fn index_cases(&self, evidence: &[i64]) -> Result<Vec<Likelihoods>> {
        let nv = self.cards.len();
        if nv == 0 || !evidence.len().is_multiple_of(nv) {
            return Err(invalid(format!("{} evidence entries are not whole rows of {nv} variables", evidence.len())));
        }
        let name = |v: usize| self.net.as_ref().map_or_else(|| v.to_string(), |n| n.variables[v].name.clone());
        evidence
            .chunks(nv)
            .enumerate()
            .map(|(i, row)| {
                row.iter()
                    .enumerate()
                    .filter(|(_, s)| **s != -1)
                    .map(|(v, &s)| match usize::try_from(s) {
                        Ok(s) if s < self.cards[v] => Ok((v, one_hot(self.cards[v], s))),
                        _ => Err(invalid(format!(
                            "case {i}: state {s} of {} is out of range 0..{} (or -1 for unobserved)",
                            name(v),
                            self.cards[v]
                        ))),
                    })
                    .collect()
            })
            .collect()
    }

    /// Many evidence cases against this one compiled tree, on `engine`: the CPU twin in f64
    /// (cases in parallel), or a GPU in f32, many cases per dispatch (within the tolerance of
    /// `bel_kernels::table_ops`). `None` for a case whose evidence is impossible. For a tree
    /// built from a network, a case without evidence has `log_prob_evidence` 0 exactly, as in
    /// [`JunctionTree::calibrate`].
    pub fn calibrate_batch(&self, engine: &Engine, cases: &[Likelihoods]) -> Result<Vec<Option<Calibrated>>> {
        self.propagate(engine, cases)
    }

    /// Each clique's posterior joint given hard evidence, normalised, over the variables of
    /// [`JunctionTree::cliques`] in that order.
    pub fn clique_beliefs(&self, hard: &[(&str, &str)]) -> Result<Vec<Factor>> {
        let case = self.likelihoods(hard, &[])?;
        let (tables, _) = self.clique_tables(&case)?.ok_or_else(|| impossible(hard))?;
        self.cliques
            .iter()
            .zip(tables)
            .map(|(c, t)| Factor::from_values(c.clone(), c.iter().map(|&v| self.cards[v]).collect(), &t))
            .collect()
    }

    /// Each clique's posterior joint given one case's likelihoods, normalised, as a flat table
    /// over [`JunctionTree::cliques`]' variables (the first slowest), with the case's
    /// `ln P(evidence)` (0 without evidence for a tree from a network, as in
    /// [`JunctionTree::calibrate`]): one propagation, on the CPU in f64, what parameter
    /// learning's expected counts need. `None` when the evidence is impossible.
    pub fn clique_tables(&self, case: &Likelihoods) -> Result<Option<(Vec<Vec<f64>>, f64)>> {
        let out = self.plan.beliefs(case)?;
        Ok(out.map(|(t, l)| (t, if case.is_empty() && self.net.is_some() { 0.0 } else { l })))
    }

    /// Every case's posterior over each of `scopes` (each inside some clique, laid out with
    /// the first of its variables slowest) and `ln P(evidence)`, `None` for a case of
    /// probability 0: the cases propagated in batches on `engine` (the table kernels in f32 on
    /// a GPU, their f64 twin on the CPU), as many per batch as keep its messages near
    /// [`BATCH_ENTRIES`]. Errors on a scope no clique holds.
    pub(crate) fn scope_posteriors(
        &self,
        engine: &Engine,
        scopes: &[Vec<usize>],
        cases: &[Likelihoods],
    ) -> Result<Vec<Option<Outcome>>> {
        let holding = |vars: &[usize]| {
            (0..self.cliques.len())
                .filter(|&c| vars.iter().all(|v| self.cliques[c].binary_search(v).is_ok()))
                .min_by_key(|&c| self.sizes[c])
        };
        let inputs = (0..self.cards.len())
            .map(|v| holding(&[v]).map(|c| (c, vec![v])))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| invalid("junction tree: a variable is in no clique"))?;
        let outputs = scopes
            .iter()
            .map(|s| holding(s).map(|c| (c, s.clone())).ok_or_else(|| invalid(format!("no clique holds {s:?}"))))
            .collect::<Result<Vec<_>>>()?;
        let shape =
            Shape { cards: &self.cards, cliques: &self.cliques, parent: &self.parent, schedule: &self.schedule };
        let plan = self.plan.reading(&shape, &inputs, &outputs)?;
        let per_batch = (BATCH_ENTRIES / plan.case_len().max(1)).max(1);
        let mut out = Vec::with_capacity(cases.len());
        for batch in cases.chunks(per_batch) {
            let outcomes = plan.run(engine, batch)?.into_iter().zip(batch);
            // Without evidence P = 1, as `propagate` and `clique_tables` have it.
            out.extend(outcomes.map(|(o, case)| {
                o.map(|o| Outcome {
                    log_prob_evidence: if case.is_empty() && self.net.is_some() { 0.0 } else { o.log_prob_evidence },
                    ..o
                })
            }));
        }
        Ok(out)
    }

    fn propagate(&self, engine: &Engine, cases: &[Likelihoods]) -> Result<Vec<Option<Calibrated>>> {
        let outcomes = self.plan.run(engine, cases)?;
        Ok(outcomes
            .into_iter()
            .zip(cases)
            .map(|(out, case)| {
                out.map(|Outcome { log_prob_evidence, marginals }| Calibrated {
                    // Without evidence P = 1 by definition, as in `posteriors`: rounded CPT rows
                    // would put the tables' total a few 1e-9 from 1.
                    log_prob_evidence: if case.is_empty() && self.net.is_some() { 0.0 } else { log_prob_evidence },
                    marginals,
                })
            })
            .collect())
    }
}

/// Message entries a batch of [`JunctionTree::scope_posteriors`] holds at most (one case more
/// when a single case is larger): 2^24, 128 MB of f64 on the host and half that in f32 on a
/// GPU.
pub(crate) const BATCH_ENTRIES: usize = 1 << 24;

/// Hard evidence on a variable with `card` states as a likelihood.
/// The error of a case whose hard and soft evidence together have probability 0.
pub(crate) fn impossible_soft(hard: &[(&str, &str)], soft: &[(&str, Vec<f64>)]) -> crate::runtime::BelError {
    if soft.is_empty() {
        return impossible(hard);
    }
    let names: Vec<&str> = soft.iter().map(|(v, _)| *v).collect();
    invalid(format!("evidence {hard:?} with soft evidence on {} is impossible: P(evidence) = 0", names.join(", ")))
}

pub(crate) fn one_hot(card: usize, state: usize) -> Vec<f64> {
    (0..card).map(|t| if t == state { 1.0 } else { 0.0 }).collect()
}

/// A row of states (`None` where a variable is not observed) as one-hot likelihoods.
pub(crate) fn hard_evidence(cards: &[usize], row: &[Option<usize>]) -> Likelihoods {
    row.iter().enumerate().filter_map(|(v, s)| s.map(|s| (v, one_hot(cards[v], s)))).collect()
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::pgm::io::bif;
    use crate::pgm::model::factor::row_of;
    use crate::pgm::model::network::{Cpt, Variable};
    use crate::pgm::posteriors;

    use crate::pgm::io::bif::bundled::{NETWORKS as BUNDLED, network};

    fn reference() -> serde_json::Value {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/bif_reference_marginals.json");
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn cliques_form_a_junction_tree_on_every_bundled_network() {
        for name in BUNDLED {
            let net = network(name);
            let jt = JunctionTree::build(&net).unwrap();
            let cliques = jt.cliques();
            let edges: Vec<(usize, usize)> = jt.edges().collect();
            assert_eq!(edges.len() + 1, cliques.len(), "{name}: a tree");
            let mut sorted_order = jt.elimination_order().to_vec();
            sorted_order.sort_unstable();
            assert_eq!(sorted_order, (0..net.variables.len()).collect::<Vec<_>>(), "{name}");
            let holds = |i: usize, v: usize| cliques[i].binary_search(&v).is_ok();
            for (i, c) in cliques.iter().enumerate() {
                assert!(c.windows(2).all(|w| w[0] < w[1]), "{name}");
                for (j, d) in cliques.iter().enumerate() {
                    assert!(i == j || !c.iter().all(|v| d.binary_search(v).is_ok()), "{name}: {c:?} is not maximal");
                }
            }
            for v in 0..net.variables.len() {
                // A subgraph of a tree on k nodes is connected exactly when it has k - 1 edges.
                let k = (0..cliques.len()).filter(|&i| holds(i, v)).count();
                let inside = edges.iter().filter(|&&(a, b)| holds(a, v) && holds(b, v)).count();
                assert!(
                    k >= 1 && inside == k - 1,
                    "{name}: the cliques of {} are not a subtree",
                    net.variables[v].name
                );
            }
            for cpt in &net.cpts {
                let family: Vec<usize> = cpt.parents.iter().copied().chain([cpt.child]).collect();
                assert!((0..cliques.len()).any(|i| family.iter().all(|&v| holds(i, v))), "{name}: family lost");
            }
            // Running intersection: in the root-first schedule each clique meets the union of
            // those before it only inside its parent.
            let mut seen: Vec<usize> = Vec::new();
            for &i in &jt.schedule {
                if let Some(p) = jt.parent[i] {
                    for v in cliques[i].iter().filter(|v| seen.contains(v)) {
                        assert!(holds(p, *v), "{name}: running intersection fails at clique {i}");
                    }
                }
                seen.extend(&cliques[i]);
            }
            let largest = jt.largest_clique();
            let entries = |c: &[usize]| c.iter().map(|&v| net.variables[v].states.len()).product::<usize>();
            assert_eq!(largest.entries, cliques.iter().map(|c| entries(c)).max().unwrap(), "{name}");
            println!(
                "{name}: {} cliques, largest {} variables / {} entries",
                cliques.len(),
                largest.variables,
                largest.entries
            );
        }
    }

    #[test]
    fn reports_the_largest_clique_of_alarm() {
        let net = network("alarm");
        let jt = JunctionTree::build(&net).unwrap();
        let largest = jt.largest_clique();
        let at = jt.sizes.iter().position(|&e| e == largest.entries).unwrap();
        let names: Vec<&str> = jt.cliques[at].iter().map(|&v| net.variables[v].name.as_str()).collect();
        println!(
            "alarm: largest clique {{{}}}: {} variables, {} entries",
            names.join(", "),
            largest.variables,
            largest.entries
        );
        // Pinned: a change here is a change in the triangulation, to be looked at.
        assert_eq!(largest, CliqueSize { variables: 4, entries: 144 });
    }

    fn evidence_of(case: &serde_json::Value) -> Vec<(&str, &str)> {
        case["evidence"].as_object().unwrap().iter().map(|(v, s)| (v.as_str(), s.as_str().unwrap())).collect()
    }

    #[test]
    fn agrees_with_variable_elimination_and_the_reference() {
        let reference = reference();
        for name in BUNDLED {
            let net = network(name);
            let start = std::time::Instant::now();
            let jt = JunctionTree::build(&net).unwrap();
            let compiled = start.elapsed();
            let (mut to_reference, mut to_elimination) = (0f64, 0f64);
            let cases = reference["networks"][name].as_array().unwrap();
            for case in cases {
                let evidence = evidence_of(case);
                let got = jt.calibrate(&evidence).unwrap();
                to_reference =
                    to_reference.max((got.log_prob_evidence.exp() - case["prob_evidence"].as_f64().unwrap()).abs());
                for (var, states) in case["marginals"].as_object().unwrap() {
                    let v = net.variable_index(var).unwrap();
                    for (state, p) in states.as_object().unwrap() {
                        let s = net.variables[v].state_index(state).unwrap();
                        to_reference = to_reference.max((got.marginals[v][s] - p.as_f64().unwrap()).abs());
                    }
                }
                // Variable elimination runs once per variable; on water that is seconds, so
                // there the reference alone is the check.
                if name != "water" {
                    let want = posteriors(&net, &evidence).unwrap();
                    to_elimination = to_elimination.max((got.log_prob_evidence - want.log_prob_evidence).abs());
                    for (g, w) in got.marginals.iter().flatten().zip(want.marginals.iter().flatten()) {
                        to_elimination = to_elimination.max((g - w).abs());
                    }
                }
                // Calibration: neighbouring beliefs agree on their separator.
                let beliefs = jt.clique_beliefs(&evidence).unwrap();
                for (i, p) in jt.edges() {
                    let sep: Vec<usize> = jt.cliques[i].iter().copied().filter(|v| jt.cliques[p].contains(v)).collect();
                    let onto = |b: &Factor| {
                        let f =
                            b.vars().iter().filter(|v| !sep.contains(v)).fold(b.clone(), |f, &v| f.sum_out(v).unwrap());
                        f.values()
                    };
                    for (x, y) in onto(&beliefs[i]).iter().zip(onto(&beliefs[p])) {
                        assert!((x - y).abs() < 1e-10, "{name}: clique {i} and {p} disagree");
                    }
                }
            }
            println!(
                "{name}: {} cases, compiled in {compiled:?}, max error {to_reference:e} to the reference, \
                 {to_elimination:e} to variable elimination",
                cases.len()
            );
            assert!(to_reference <= 1e-9, "{name}: {to_reference:e}");
            assert!(to_elimination <= 1e-10, "{name}: {to_elimination:e}");
        }
    }

    #[test]
    fn log_prob_evidence_is_zero_without_evidence_and_the_joint_with_every_variable_observed() {
        let net = network("alarm");
        let jt = JunctionTree::build(&net).unwrap();
        assert_eq!(jt.calibrate(&[]).unwrap().log_prob_evidence, 0.0);
        // The most probable explanation is a joint state of non-zero probability, known exactly.
        let mpe = crate::pgm::most_probable_explanation(&net, &[]).unwrap();
        let every: Vec<(&str, &str)> =
            net.variables.iter().zip(&mpe.states).map(|(v, &s)| (v.name.as_str(), v.states[s].as_str())).collect();
        let got = jt.calibrate(&every).unwrap();
        assert!((got.log_prob_evidence - mpe.log_prob).abs() < 1e-12, "{} vs {}", got.log_prob_evidence, mpe.log_prob);
        assert!(got.marginals.iter().zip(&mpe.states).all(|(m, &s)| m[s] == 1.0));
    }

    #[test]
    fn bad_evidence_is_a_typed_error() {
        let jt = JunctionTree::build(&network("asia")).unwrap();
        let err = |hard: &[(&str, &str)], soft: &[(&str, Vec<f64>)]| match jt.calibrate_soft(hard, soft) {
            Err(crate::runtime::BelError::InvalidInput(msg)) => msg,
            other => panic!("expected invalid input, got {other:?}"),
        };
        assert_eq!(
            err(&[("tub", "yes"), ("either", "no")], &[]),
            "evidence tub=yes, either=no is impossible: P(evidence) = 0"
        );
        assert_eq!(err(&[("xray", "maybe")], &[]), "evidence xray=maybe: xray has no state maybe (states: yes, no)");
        assert!(err(&[], &[("weather", vec![1.0])]).contains("no variable weather"));
        assert!(err(&[], &[("xray", vec![1.0])]).contains("1 weights for 2 states"));
        assert!(err(&[], &[("xray", vec![0.0, 0.0])]).contains("not all 0"));
        assert!(err(&[], &[("xray", vec![-1.0, 1.0])]).contains("non-negative"));
        assert!(err(&[], &[("xray", vec![f64::NAN, 1.0])]).contains("non-negative"));
        // tub = yes forces either = yes; a likelihood that rules that out is impossible evidence.
        assert!(err(&[("tub", "yes")], &[("either", vec![0.0, 1.0])]).contains("is impossible"));
    }

    #[test]
    fn a_clique_too_large_is_refused() {
        // A 20 x 20 grid, each node a child of its left and upper neighbours: treewidth 20, so
        // some clique holds at least 21 four-state variables, 4^21 entries.
        let side = 20;
        let id = |r: usize, c: usize| r * side + c;
        let mut variables = Vec::new();
        let mut cpts = Vec::new();
        for r in 0..side {
            for c in 0..side {
                variables.push(Variable { name: format!("x{r}_{c}"), states: (0..4).map(|s| s.to_string()).collect() });
                let parents: Vec<usize> =
                    [(r > 0).then(|| id(r - 1, c)), (c > 0).then(|| id(r, c - 1))].into_iter().flatten().collect();
                let rows = 4usize.pow(parents.len() as u32);
                cpts.push(Cpt { child: id(r, c), parents, table: vec![0.25; rows * 4] });
            }
        }
        let net = BayesNet { name: "grid".into(), variables, cpts };
        match JunctionTree::build(&net) {
            Err(crate::runtime::BelError::InvalidInput(msg)) => {
                assert!(msg.starts_with("junction tree of grid: the clique {") && msg.contains("entries"), "{msg}")
            }
            other => panic!("expected invalid input, got {other:?}"),
        }
    }

    /// `sum_x P(x) prod_v weight_v(x_v)` and the weighted marginals, by enumerating every joint
    /// state of `net` as a mixed-radix number.
    fn enumerate(net: &BayesNet, weight: &[Vec<f64>]) -> (f64, Vec<Vec<f64>>) {
        let cards = net.cardinalities();
        let mut marginals: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
        let mut total = 0.0;
        for code in 0..cards.iter().product::<usize>() {
            let mut rest = code;
            let x: Vec<usize> = cards
                .iter()
                .map(|&k| {
                    let s = rest % k;
                    rest /= k;
                    s
                })
                .collect();
            let mut p: f64 = x.iter().enumerate().map(|(v, &s)| weight[v][s]).product();
            for cpt in &net.cpts {
                let row = row_of(&cpt.parents, &cards, &x);
                p *= cpt.table[row * cards[cpt.child] + x[cpt.child]];
            }
            total += p;
            for (v, &s) in x.iter().enumerate() {
                marginals[v][s] += p;
            }
        }
        marginals.iter_mut().flatten().for_each(|p| *p /= total);
        (total, marginals)
    }

    fn assert_close(got: &Calibrated, want: (f64, &[Vec<f64>]), tol: f64, what: &str) {
        assert!((got.log_prob_evidence - want.0).abs() < tol, "{what}: {} vs {}", got.log_prob_evidence, want.0);
        for (g, w) in got.marginals.iter().flatten().zip(want.1.iter().flatten()) {
            assert!((g - w).abs() < tol, "{what}: {g} vs {w}");
        }
    }

    #[test]
    fn cases_by_index_are_the_cases_by_name() {
        let net = network("asia");
        let jt = JunctionTree::build(&net).unwrap();
        let nv = net.variables.len();
        let at = |name: &str| net.variables.iter().position(|v| v.name == name).unwrap();
        let mut rows = vec![-1i64; 2 * nv];
        rows[at("xray")] = net.variables[at("xray")].states.iter().position(|s| s == "yes").unwrap() as i64;
        let cases = jt.index_cases(&rows).unwrap();
        assert_eq!(cases[0], jt.likelihoods(&[("xray", "yes")], &[]).unwrap());
        assert!(cases[1].is_empty());
        rows[nv] = 5;
        assert!(jt.index_cases(&rows).unwrap_err().to_string().contains("case 1: state 5 of asia"));
        assert!(jt.index_cases(&rows[..nv + 1]).unwrap_err().to_string().contains("whole rows"));
    }

    #[test]
    fn one_hot_soft_evidence_is_hard_evidence() {
        for name in ["asia", "alarm"] {
            let net = network(name);
            let jt = JunctionTree::build(&net).unwrap();
            let (a, b) = (&net.variables[1], &net.variables[net.variables.len() - 1]);
            let hard = jt.calibrate(&[(&a.name, &a.states[0]), (&b.name, &b.states[1])]).unwrap();
            let one_hot = |k: usize, s: usize| (0..k).map(|t| if t == s { 1.0 } else { 0.0 }).collect::<Vec<_>>();
            let soft = jt
                .calibrate_soft(&[(&a.name, &a.states[0])], &[(b.name.as_str(), one_hot(b.states.len(), 1))])
                .unwrap();
            assert_close(&soft, (hard.log_prob_evidence, &hard.marginals), 1e-12, name);
        }
    }

    #[test]
    fn soft_evidence_equals_a_virtual_child_observation_on_asia() {
        let net = network("asia");
        let jt = JunctionTree::build(&net).unwrap();
        let either = net.variable_index("either").unwrap();
        let likelihood = vec![0.7, 0.2];
        let got = jt.calibrate_soft(&[("dysp", "yes")], &[("either", likelihood.clone())]).unwrap();

        // The same evidence as a weight on every joint state of asia...
        let mut weight: Vec<Vec<f64>> = net.cardinalities().iter().map(|&k| vec![1.0; k]).collect();
        weight[either] = likelihood.clone();
        let dysp = net.variable_index("dysp").unwrap();
        weight[dysp] = vec![1.0, 0.0];
        assert_eq!(net.variables[dysp].states[0], "yes");
        let (total, marginals) = enumerate(&net, &weight);
        assert_close(&got, (total.ln(), &marginals), 1e-12, "weighted joint");

        // ...and as a child of `either` with P(seen | either) = likelihood, observed seen.
        let mut child = net.clone();
        child.variables.push(Variable { name: "seen".into(), states: vec!["yes".into(), "no".into()] });
        let table = likelihood.iter().flat_map(|&p| [p, 1.0 - p]).collect();
        child.cpts.push(Cpt { child: net.variables.len(), parents: vec![either], table });
        let mut weight: Vec<Vec<f64>> = child.cardinalities().iter().map(|&k| vec![1.0; k]).collect();
        weight[dysp] = vec![1.0, 0.0];
        weight[net.variables.len()] = vec![1.0, 0.0];
        let (total, marginals) = enumerate(&child, &weight);
        assert_close(&got, (total.ln(), &marginals[..net.variables.len()]), 1e-12, "virtual child");
        let hard = JunctionTree::build(&child).unwrap().calibrate(&[("dysp", "yes"), ("seen", "yes")]).unwrap();
        assert_close(&got, (hard.log_prob_evidence, &hard.marginals[..net.variables.len()]), 1e-12, "child tree");

        // Soft evidence alone has a probability too: it is not the no-evidence case.
        let alone = jt.calibrate_soft(&[], &[("either", likelihood)]).unwrap();
        assert!(alone.log_prob_evidence < 0.0);
    }

    /// A random network on `n` variables (2 to 4 states, up to 3 parents among the earlier
    /// variables, rows drawn from a Philox sequence), some rows with exact zeros.
    fn random_network(seed: u64, n: usize) -> BayesNet {
        let mut rng = bel_kernels::philox::Sequence::new(seed);
        let mut next = move || rng.uniform();
        let mut variables = Vec::new();
        let mut cpts = Vec::new();
        for v in 0..n {
            let k = 2 + (next() * 3.0) as usize;
            variables.push(Variable { name: format!("v{v}"), states: (0..k).map(|s| format!("s{s}")).collect() });
            let mut parents: Vec<usize> = (0..v).filter(|_| next() < 0.45).collect();
            parents.truncate(3);
            let rows: usize = parents.iter().map(|&p| variables[p].states.len()).product();
            let mut table = Vec::new();
            for _ in 0..rows {
                let mut row: Vec<f64> = (0..k).map(|_| if next() < 0.1 { 0.0 } else { next() + 0.01 }).collect();
                if row.iter().all(|&p| p == 0.0) {
                    row[0] = 1.0;
                }
                let total: f64 = row.iter().sum();
                table.extend(row.iter().map(|p| p / total));
            }
            cpts.push(Cpt { child: v, parents, table });
        }
        BayesNet { name: format!("random{seed}"), variables, cpts }
    }

    #[test]
    fn junction_tree_equals_elimination_and_enumeration_on_random_networks() {
        let mut compared = 0;
        for seed in 1..=60u64 {
            let net = random_network(seed, 4 + (seed % 5) as usize);
            let jt = JunctionTree::build(&net).unwrap();
            // Evidence on up to two variables, at states of a forward sample so P(e) > 0.
            let x = &net.sample(seed, 1).unwrap()[0];
            let observed: Vec<usize> =
                (0..net.variables.len()).filter(|v| (v + seed as usize).is_multiple_of(3)).take(2).collect();
            let evidence: Vec<(&str, &str)> = observed
                .iter()
                .map(|&v| (net.variables[v].name.as_str(), net.variables[v].states[x[v]].as_str()))
                .collect();
            let mut weight: Vec<Vec<f64>> = net.cardinalities().iter().map(|&k| vec![1.0; k]).collect();
            for &v in &observed {
                weight[v] = (0..weight[v].len()).map(|s| if s == x[v] { 1.0 } else { 0.0 }).collect();
            }
            let (total, marginals) = enumerate(&net, &weight);
            let want = (if evidence.is_empty() { 0.0 } else { total.ln() }, marginals.as_slice());
            assert_close(&jt.calibrate(&evidence).unwrap(), want, 1e-12, &net.name);
            let ve = posteriors(&net, &evidence).unwrap();
            let ve = Calibrated { log_prob_evidence: ve.log_prob_evidence, marginals: ve.marginals };
            assert_close(&ve, want, 1e-12, &net.name);
            compared += 1;
        }
        assert_eq!(compared, 60);
    }

    /// A binary chain `X0 -> X1 -> ...` with `P(X0 = a) = 0.6` and `P(Xi = X(i-1)) = 0.9`, as
    /// BIF text.
    fn chain_bif(n: usize) -> String {
        use std::fmt::Write;
        let mut text = format!("network chain{n} {{\n}}\n");
        for i in 0..n {
            let _ = writeln!(text, "variable X{i} {{\n  type discrete [ 2 ] {{ a, b }};\n}}");
        }
        text.push_str("probability ( X0 ) {\n  table 0.6, 0.4;\n}\n");
        for i in 1..n {
            let _ = writeln!(text, "probability ( X{i} | X{} ) {{\n  (a) 0.9, 0.1;\n  (b) 0.1, 0.9;\n}}", i - 1);
        }
        text
    }

    #[test]
    fn a_200000_variable_chain_is_compiled_and_answered_against_its_closed_form() {
        // Before the triangulation and the tree went sparse this took minutes (a bit matrix of
        // n^2 bits, a scan of every variable per step, a dense Prim over the cliques).
        let n = 200_000;
        let net = bif::parse(&chain_bif(n), "chain").unwrap();
        let jt = JunctionTree::build(&net).unwrap();
        assert_eq!(jt.cliques().len(), n - 1);
        assert_eq!(jt.largest_clique(), CliqueSize { variables: 2, entries: 4 });
        // P(Xi = a) = 0.5 + 0.1 * 0.8^i; given X(n-1) = a, Bayes' rule with
        // P(X(n-1) = a | Xi = a) = 0.5 + 0.5 * 0.8^(n-1-i).
        let last = format!("X{}", n - 1);
        let got = jt.calibrate(&[(&last, "a")]).unwrap();
        let p_end = 0.5 + 0.1 * 0.8f64.powi(n as i32 - 1);
        assert!((got.log_prob_evidence - p_end.ln()).abs() < 1e-9, "{}", got.log_prob_evidence);
        for (i, m) in got.marginals.iter().enumerate() {
            let prior = 0.5 + 0.1 * 0.8f64.powi(i as i32);
            let want = prior * (0.5 + 0.5 * 0.8f64.powi((n - 1 - i) as i32)) / p_end;
            assert!((m[0] - want).abs() < 1e-9 && (m[0] + m[1] - 1.0).abs() < 1e-12, "X{i}: {m:?} vs {want}");
        }
        // The explanation by max-product elimination: every variable stays at a.
        let mpe = crate::pgm::most_probable_explanation(&net, &[(&last, "a")]).unwrap();
        assert!(mpe.states.iter().all(|&s| s == 0));
        let want = 0.6f64.ln() + (n - 1) as f64 * 0.9f64.ln();
        assert!((mpe.log_prob - want).abs() < 1e-9 * want.abs(), "{} vs {want}", mpe.log_prob);
    }
}
