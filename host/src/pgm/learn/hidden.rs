//! Hidden-variable discovery (Elidan, Lotner, Friedman & Koller, "Discovering hidden variables:
//! a structure-based approach", NIPS 2000): a hidden common cause of several variables leaves
//! them densely linked in a structure learned without it, a semi-clique. Each semi-clique of
//! the learned graph is a candidate: a new variable H becomes the parent of its members, the
//! arcs among them go, their parents outside it become H's parents; its cardinality is tried
//! from 2 to 4, its parameters fitted by EM from random tables and the structure refined by
//! structural EM ([`super::structure`]). A candidate is kept when it raises the BIC of the
//! observed data (its log-likelihood, H summed out, less BIC's penalty on every parameter).

use crate::pgm::learn::parameters::{ParameterOptions, Start, data_log_likelihood, learn_parameters};
use crate::pgm::learn::structure::{StructureOptions, learn_structure_from};
use crate::pgm::model::network::{BayesNet, Cpt, Variable};
use crate::runtime::Result;

/// A hidden variable found: the network with it (H is the last variable), the members of the
/// semi-clique it explains, and the BICs that decided.
#[derive(Clone, Debug, PartialEq)]
pub struct Discovered {
    pub net: BayesNet,
    pub members: Vec<usize>,
    /// BIC of the observed data without and with H.
    pub bic_without: f64,
    pub bic_with: f64,
}

/// Semi-cliques of `net`'s skeleton with at least three members: grown from each variable by
/// adding the outside neighbour linked to most members while every member stays linked to at
/// least half of the others.
pub fn semi_cliques(net: &BayesNet) -> Vec<Vec<usize>> {
    let mut parents = vec![Vec::new(); net.variables.len()];
    for c in &net.cpts {
        parents[c.child].clone_from(&c.parents);
    }
    semi_cliques_of(&parents)
}

/// [`semi_cliques`] of the graph whose variable `v` has the parents `parents[v]` (a 2TBN's
/// intra-slice graph, say).
pub fn semi_cliques_of(parents: &[Vec<usize>]) -> Vec<Vec<usize>> {
    let n = parents.len();
    let mut adj = vec![vec![false; n]; n];
    for (child, ps) in parents.iter().enumerate() {
        for &p in ps {
            adj[p][child] = true;
            adj[child][p] = true;
        }
    }
    let semi = |s: &[usize]| s.iter().all(|&a| 2 * s.iter().filter(|&&b| adj[a][b]).count() >= s.len() - 1);
    let mut found: Vec<Vec<usize>> = Vec::new();
    for seed in 0..n {
        let mut s = vec![seed];
        loop {
            let best = (0..n)
                .filter(|c| !s.contains(c))
                .map(|c| (s.iter().filter(|&&m| adj[c][m]).count(), c))
                .filter(|&(links, _)| links > 0)
                .max();
            let Some((_, c)) = best else { break };
            let mut t = s.clone();
            t.push(c);
            if !semi(&t) {
                break;
            }
            s = t;
        }
        s.sort_unstable();
        if s.len() >= 3 && !found.contains(&s) {
            found.push(s);
        }
    }
    found
}

/// BIC of the observed data under `net`: its log-likelihood less `ln N / 2` per free parameter.
pub fn observed_bic(net: &BayesNet, data: &[Vec<Option<usize>>]) -> Result<f64> {
    let cards = net.cardinalities();
    let params: usize = net.cpts.iter().map(|c| (cards[c.child] - 1) * c.table.len() / cards[c.child]).sum();
    Ok(data_log_likelihood(net, data)? - 0.5 * (data.len() as f64).ln() * params as f64)
}

/// The best hidden variable over the semi-cliques of `base` (a network learned from `data`
/// over its own variables), or `None` when no candidate raises the observed-data BIC.
pub fn discover_hidden(
    base: &BayesNet,
    data: &[Vec<Option<usize>>],
    opts: &StructureOptions,
) -> Result<Option<Discovered>> {
    let bic_without = observed_bic(base, data)?;
    let extended: Vec<Vec<Option<usize>>> = data.iter().map(|r| r.iter().copied().chain([None]).collect()).collect();
    let mut best: Option<Discovered> = None;
    for members in semi_cliques(base) {
        // The members' parents outside the semi-clique, moved onto H.
        let mut outside: Vec<usize> = members
            .iter()
            .flat_map(|&m| base.cpts[m].parents.iter().copied())
            .filter(|p| !members.contains(p))
            .collect();
        outside.sort_unstable();
        outside.dedup();
        // An outside parent that descends from a member would close a cycle through H.
        if outside.len() > opts.max_parents || with_hidden(base, &members, &outside, 2).find_cycle().is_some() {
            continue;
        }
        for k in 2..=4 {
            let proposal = with_hidden(base, &members, &outside, k);
            let fitted = learn_parameters(
                &proposal,
                &extended,
                &ParameterOptions {
                    iterations: 100,
                    start: Start::Random(opts.seed + k as u64),
                    pseudo_count: opts.pseudo_count,
                    ..ParameterOptions::default()
                },
            )?
            .net;
            let refined = learn_structure_from(fitted, &extended, opts)?.net;
            let bic_with = observed_bic(&refined, &extended)?;
            if bic_with > best.as_ref().map_or(bic_without, |b| b.bic_with) {
                best = Some(Discovered { net: refined, members: members.clone(), bic_without, bic_with });
            }
        }
    }
    Ok(best)
}

/// `base` with a hidden variable of `k` states (last) as the only parent of `members`, whose
/// outside parents `outside` become its own; tables uniform (EM starts them at random).
fn with_hidden(base: &BayesNet, members: &[usize], outside: &[usize], k: usize) -> BayesNet {
    let h = base.variables.len();
    let mut variables = base.variables.clone();
    variables.push(Variable { name: unique_name(base), states: (0..k).map(|s| format!("h{s}")).collect() });
    let cards: Vec<usize> = variables.iter().map(|v| v.states.len()).collect();
    let mut parents: Vec<Vec<usize>> = base.cpts.iter().map(|c| c.parents.clone()).collect();
    for &m in members {
        parents[m] = vec![h];
    }
    parents.push(outside.to_vec());
    let cpts = parents
        .into_iter()
        .enumerate()
        .map(|(v, ps)| {
            let rows: usize = ps.iter().map(|&p| cards[p]).product();
            Cpt { child: v, parents: ps, table: vec![1.0 / cards[v] as f64; rows * cards[v]] }
        })
        .collect();
    BayesNet { name: base.name.clone(), variables, cpts }
}

fn unique_name(net: &BayesNet) -> String {
    (0..).map(|i| format!("Hidden{i}")).find(|n| net.variable_index(n).is_none()).expect("an unused name")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pgm::infer::junction_tree::JunctionTree;
    use crate::pgm::learn::structure::learn_structure;

    /// H (hidden, two states) -> A, B, C, D; D -> E. A's, B's, C's and D's tables depend
    /// strongly on H.
    fn planted() -> BayesNet {
        let v = |name: &str| Variable { name: name.into(), states: vec!["0".into(), "1".into()] };
        let child = |c: usize| Cpt { child: c, parents: vec![0], table: vec![0.9, 0.1, 0.15, 0.85] };
        BayesNet {
            name: "planted".into(),
            variables: ["H", "A", "B", "C", "D", "E"].iter().map(|n| v(n)).collect(),
            cpts: vec![
                Cpt { child: 0, parents: vec![], table: vec![0.4, 0.6] },
                child(1),
                child(2),
                child(3),
                child(4),
                Cpt { child: 5, parents: vec![4], table: vec![0.7, 0.3, 0.2, 0.8] },
            ],
        }
    }

    #[test]
    fn a_planted_hidden_common_cause_is_recovered() {
        let truth = planted();
        let full = truth.sample(4, 4000).unwrap();
        // H is never observed.
        let observed: Vec<Vec<Option<usize>>> =
            full.iter().map(|x| x[1..].iter().map(|&s| Some(s)).collect()).collect();
        let variables = truth.variables[1..].to_vec();
        let opts = StructureOptions::default();
        let base = learn_structure(&variables, &observed, &opts).unwrap().net;
        assert!(
            semi_cliques(&base).iter().any(|s| [0, 1, 2].iter().all(|m| s.contains(m))),
            "{:?}",
            semi_cliques(&base)
        );
        let found = discover_hidden(&base, &observed, &opts).unwrap().expect("a hidden variable raises the BIC");
        assert!(found.bic_with > found.bic_without);
        assert!(found.members.len() >= 3, "{:?}", found.members);
        // The learned H's most probable state given each case against the true H, up to a
        // renaming of the states.
        let net = &found.net;
        let h = net.variables.len() - 1;
        let jt = JunctionTree::build(net).unwrap();
        let mut agree = [[0usize; 4]; 2];
        for (x, o) in full.iter().zip(&observed) {
            let ev: Vec<(&str, &str)> = o
                .iter()
                .enumerate()
                .map(|(v, s)| (net.variables[v].name.as_str(), net.variables[v].states[s.unwrap()].as_str()))
                .collect();
            let m = &jt.calibrate(&ev).unwrap().marginals[h];
            let map = (0..m.len()).max_by(|&a, &b| m[a].total_cmp(&m[b])).unwrap();
            agree[x[0]][map] += 1;
        }
        let k = net.variables[h].states.len();
        // The best one-to-one match of true to learned states.
        let best =
            (0..k).flat_map(|a| (0..k).filter(move |&b| b != a).map(move |b| agree[0][a] + agree[1][b])).max().unwrap();
        let accuracy = best as f64 / full.len() as f64;
        assert!(
            accuracy > 0.9,
            "the learned hidden variable matches the true one in {accuracy} of the cases ({agree:?})"
        );
    }

    /// A..E densely linked, and X a child of A that is also a parent of E: moving E's outside
    /// parent X onto H would make H -> A -> X -> H. Such a candidate is skipped, not an error
    /// (it was one: "the graph has a cycle through Hidden0, ...").
    #[test]
    fn a_candidate_that_would_close_a_cycle_is_skipped() {
        let v = |name: &str| Variable { name: name.into(), states: vec!["0".into(), "1".into()] };
        let cpt = |child: usize, parents: Vec<usize>| {
            let table = (0..1usize << parents.len())
                .flat_map(|r| {
                    let p = 0.15 + 0.07 * ((r * 7 % 11) as f64);
                    [p, 1.0 - p]
                })
                .collect();
            Cpt { child, parents, table }
        };
        let base = BayesNet {
            name: "loop".into(),
            variables: ["A", "B", "C", "D", "E", "X"].iter().map(|n| v(n)).collect(),
            cpts: vec![
                cpt(0, vec![]),
                cpt(1, vec![0]),
                cpt(2, vec![0, 1]),
                cpt(3, vec![0, 1, 2]),
                cpt(4, vec![0, 1, 2, 3, 5]),
                cpt(5, vec![0]),
            ],
        };
        base.validate().unwrap();
        assert!(semi_cliques(&base).contains(&vec![0, 1, 2, 3, 4]), "{:?}", semi_cliques(&base));
        assert!(with_hidden(&base, &[0, 1, 2, 3, 4], &[5], 2).find_cycle().is_some());
        let data: Vec<Vec<Option<usize>>> =
            base.sample(2, 500).unwrap().into_iter().map(|x| x.into_iter().map(Some).collect()).collect();
        let found = discover_hidden(&base, &data, &StructureOptions::default()).unwrap();
        assert!(found.is_none_or(|f| f.net.find_cycle().is_none()));
    }

    #[test]
    fn no_hidden_variable_is_kept_where_there_is_no_common_cause() {
        // A chain A -> B -> C -> D: its learned graph has no semi-clique to explain.
        let v = |name: &str| Variable { name: name.into(), states: vec!["0".into(), "1".into()] };
        let link = |c: usize| Cpt { child: c, parents: vec![c - 1], table: vec![0.8, 0.2, 0.3, 0.7] };
        let chain = BayesNet {
            name: "chain".into(),
            variables: ["A", "B", "C", "D"].iter().map(|n| v(n)).collect(),
            cpts: vec![Cpt { child: 0, parents: vec![], table: vec![0.5, 0.5] }, link(1), link(2), link(3)],
        };
        let data: Vec<Vec<Option<usize>>> =
            chain.sample(2, 3000).unwrap().into_iter().map(|x| x.into_iter().map(Some).collect()).collect();
        let opts = StructureOptions::default();
        let base = learn_structure(&chain.variables, &data, &opts).unwrap().net;
        assert!(discover_hidden(&base, &data, &opts).unwrap().is_none());
    }
}
