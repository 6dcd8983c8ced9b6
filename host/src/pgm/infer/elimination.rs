//! Exact inference by variable elimination: posterior marginals, `log P(evidence)` and the most
//! probable explanation.
//!
//! Each marginal is its own elimination run (every other unobserved variable summed out, in a
//! greedy min-fill order found for that query), so the cost is one run per variable. That is
//! milliseconds on networks the size of alarm; a junction tree, which shares the work between
//! marginals, is the tool for large ones, and this simpler algorithm is the reference to check
//! one against. All tables are in log space ([`Factor`]), so nothing underflows.

use crate::pgm::infer::triangulation;
use crate::pgm::model::factor::Factor;
use crate::pgm::model::network::BayesNet;
use crate::runtime::{Result, invalid};

/// What inference returns for one evidence case.
#[derive(Clone, Debug, PartialEq)]
pub struct Posteriors {
    /// Natural log of the probability of the evidence: the sum of the product of the CPTs over
    /// the states that agree with it, and exactly 0 without evidence.
    pub log_prob_evidence: f64,
    /// `marginals[v][s] = P(variable v is in state s | evidence)`, in the network's variable and
    /// state order; an observed variable has all its mass on the observed state.
    pub marginals: Vec<Vec<f64>>,
}

/// Posterior marginals of every variable given hard evidence, as `(variable, state)` names.
/// Errors on an unknown variable or state, on two different states for one variable, on
/// evidence of probability 0, which has no posterior, and on a network that fails
/// [`BayesNet::validate`].
pub fn posteriors(net: &BayesNet, evidence: &[(&str, &str)]) -> Result<Posteriors> {
    net.validate()?;
    let observed = resolve_evidence(net, evidence)?;
    let cards = net.cardinalities();
    let factors = reduced_factors(net, &observed)?;
    let hidden: Vec<usize> = (0..cards.len()).filter(|&v| observed[v].is_none()).collect();

    // Without evidence P = 1 by definition, not the tables' total: published CPT rows are
    // rounded (sachs and alarm have rows off by 1e-7), which puts that total a few 1e-9 from 1.
    // The marginals are normalised, so that rounding does not reach them.
    let log_prob_evidence = if evidence.is_empty() {
        0.0
    } else {
        eliminate(factors.clone(), &min_fill_order(&factors, &hidden, &cards))?.log_total()
    };
    if log_prob_evidence == f64::NEG_INFINITY {
        return Err(impossible(evidence));
    }

    let mut marginals: Vec<Vec<f64>> = observed
        .iter()
        .zip(&cards)
        .map(|(s, &k)| (0..k).map(|i| if *s == Some(i) { 1.0 } else { 0.0 }).collect())
        .collect();
    for &q in &hidden {
        let rest: Vec<usize> = hidden.iter().copied().filter(|&v| v != q).collect();
        let joint = eliminate(factors.clone(), &min_fill_order(&factors, &rest, &cards))?;
        marginals[q] = joint.normalized()?.0.values();
    }
    Ok(Posteriors { log_prob_evidence, marginals })
}

/// A most probable explanation: a joint state of every variable that agrees with the evidence
/// and maximises the joint probability.
#[derive(Clone, Debug, PartialEq)]
pub struct Explanation {
    /// Natural log of `P(states)`, the joint probability of the whole assignment (which
    /// includes the evidence).
    pub log_prob: f64,
    /// A state index per variable, in the network's order. Where several states tie at a step
    /// of the traceback, the lowest index is taken.
    pub states: Vec<usize>,
}

/// The most probable explanation of hard evidence by max-product elimination: variables are
/// maximised out in a min-fill order, keeping each step's table, and then assigned in reverse
/// order, each to its best state given the ones already chosen. Errors as [`posteriors`] does.
pub fn most_probable_explanation(net: &BayesNet, evidence: &[(&str, &str)]) -> Result<Explanation> {
    net.validate()?;
    let observed = resolve_evidence(net, evidence)?;
    let factors = reduced_factors(net, &observed)?;
    max_product(&net.cardinalities(), factors, observed)?.ok_or_else(|| impossible(evidence))
}

/// [`most_probable_explanation`] of a product of factors (a Markov network) over variables
/// `0..cards.len()`, with hard evidence as `(variable, state)` indices; `log_prob` is then the
/// log of the unnormalised product at the assignment. Errors on an index out of range and on
/// evidence of total weight 0.
pub fn max_product_assignment(cards: &[usize], factors: &[Factor], evidence: &[(usize, usize)]) -> Result<Explanation> {
    max_product_or_none(cards, factors, evidence)?
        .ok_or_else(|| invalid("the evidence has total weight 0: no assignment"))
}

/// [`max_product_assignment`], with `None` where every assignment has weight 0.
pub(crate) fn max_product_or_none(
    cards: &[usize],
    factors: &[Factor],
    evidence: &[(usize, usize)],
) -> Result<Option<Explanation>> {
    let mut observed = vec![None; cards.len()];
    // The factors take each variable's first state given, `observed` its last.
    let mut first = vec![None; cards.len()];
    for &(v, s) in evidence {
        if v >= cards.len() || s >= cards[v] {
            return Err(invalid(format!("evidence {v}={s}: out of range for {} variables", cards.len())));
        }
        observed[v] = Some(s);
        first[v] = first[v].or(Some(s));
    }
    let mut reduced = factors.to_vec();
    for f in &mut reduced {
        reduce(f, &first)?;
    }
    max_product(cards, reduced, observed)
}

/// Max-product elimination of `factors` (evidence already applied) and the traceback; `None`
/// when every assignment has weight 0.
fn max_product(cards: &[usize], factors: Vec<Factor>, observed: Vec<Option<usize>>) -> Result<Option<Explanation>> {
    let hidden: Vec<usize> = (0..cards.len()).filter(|&v| observed[v].is_none()).collect();
    let order = min_fill_order(&factors, &hidden, cards);
    let mut tables = Vec::with_capacity(order.len());
    let factors = eliminate_each(factors, &order, |v, with| {
        let table = with.iter().try_fold(Factor::one(), |acc, f| acc.product(f))?;
        let out = table.max_out(v)?;
        tables.push(table);
        Ok(Some(out))
    })?;
    let log_prob = factors.iter().try_fold(Factor::one(), |acc, f| acc.product(f))?.log_total();
    if log_prob == f64::NEG_INFINITY {
        return Ok(None);
    }
    let mut states: Vec<Option<usize>> = observed;
    for (&v, table) in order.iter().zip(&tables).rev() {
        // Every other variable of this table was eliminated later, so it is assigned already.
        let mut slice = table.clone();
        for &u in table.vars().iter().filter(|&&u| u != v) {
            let s = states[u].ok_or_else(|| invalid(format!("MPE traceback reached variable {u} unassigned")))?;
            slice = slice.reduce(u, s)?;
        }
        let best =
            slice.log_values().iter().enumerate().fold(0, |b, (i, x)| if *x > slice.log_values()[b] { i } else { b });
        states[v] = Some(best);
    }
    let states = states.into_iter().map(|s| s.unwrap_or(0)).collect();
    Ok(Some(Explanation { log_prob, states }))
}

pub(super) fn impossible(evidence: &[(&str, &str)]) -> crate::runtime::BelError {
    let names: Vec<String> = evidence.iter().map(|(v, s)| format!("{v}={s}")).collect();
    invalid(format!("evidence {} is impossible: P(evidence) = 0", names.join(", ")))
}

/// The network's CPT factors with the evidence applied, observed variables dropped.
fn reduced_factors(net: &BayesNet, observed: &[Option<usize>]) -> Result<Vec<Factor>> {
    let mut factors = net.factors()?;
    for f in &mut factors {
        reduce(f, observed)?;
    }
    Ok(factors)
}

/// `f` with each of its variables that `observed` gives a state fixed there (and dropped).
fn reduce(f: &mut Factor, observed: &[Option<usize>]) -> Result<()> {
    for v in f.vars().to_vec() {
        if let Some(s) = observed.get(v).copied().flatten() {
            *f = f.reduce(v, s)?;
        }
    }
    Ok(())
}

/// Evidence as a state index (or `None`) per variable.
pub(super) fn resolve_evidence(net: &BayesNet, evidence: &[(&str, &str)]) -> Result<Vec<Option<usize>>> {
    let mut observed = vec![None; net.variables.len()];
    for &(name, state) in evidence {
        let v = net
            .variable_index(name)
            .ok_or_else(|| invalid(format!("evidence {name}={state}: the network has no variable {name}")))?;
        let var = &net.variables[v];
        let s = var.state_index(state).ok_or_else(|| {
            invalid(format!("evidence {name}={state}: {name} has no state {state} (states: {})", var.states.join(", ")))
        })?;
        match observed[v].replace(s) {
            Some(t) if t != s => {
                return Err(invalid(format!("evidence gives {name} two states: {} and {state}", var.states[t])));
            }
            _ => {}
        }
    }
    Ok(observed)
}

/// Sums out `order` one variable at a time and multiplies what is left into one factor.
fn eliminate(factors: Vec<Factor>, order: &[usize]) -> Result<Factor> {
    eliminate_each(factors, order, sum_out_product)?.iter().try_fold(Factor::one(), |acc, f| acc.product(f))
}

/// The product of the factors that hold `v` with `v` summed out; `None` when none does.
pub(crate) fn sum_out_product(v: usize, with: Vec<Factor>) -> Result<Option<Factor>> {
    let Some((first, others)) = with.split_first() else { return Ok(None) };
    let product = others.iter().try_fold(first.clone(), |acc, f| acc.product(f))?;
    product.sum_out(v).map(Some)
}

/// Bucket elimination: for each variable of `order` in turn, `step` takes the factors that hold
/// it (in the order a list that drops them and appends each result would hold them) and returns
/// the factor that replaces them, if any; returns the factors left, in that list's order. Each
/// factor waits in the bucket of its first variable to go, so a step costs its own factors only.
pub(crate) fn eliminate_each(
    factors: Vec<Factor>,
    order: &[usize],
    mut step: impl FnMut(usize, Vec<Factor>) -> Result<Option<Factor>>,
) -> Result<Vec<Factor>> {
    let n = order.iter().max().map_or(0, |&v| v + 1);
    let mut position = vec![usize::MAX; n];
    for (i, &v) in order.iter().enumerate() {
        position[v] = position[v].min(i);
    }
    let mut buckets: Vec<Vec<Factor>> = vec![Vec::new(); order.len()];
    let mut rest = Vec::new();
    let mut place = |f: Factor, buckets: &mut Vec<Vec<Factor>>| match f
        .vars()
        .iter()
        .filter_map(|&v| position.get(v))
        .copied()
        .min()
        .filter(|&p| p != usize::MAX)
    {
        Some(p) => buckets[p].push(f),
        None => rest.push(f),
    };
    for f in factors {
        place(f, &mut buckets);
    }
    for (i, &v) in order.iter().enumerate() {
        let with = std::mem::take(&mut buckets[i]);
        if let Some(f) = step(v, with)? {
            place(f, &mut buckets);
        }
    }
    Ok(rest)
}

/// A greedy elimination order for `eliminate` over the interaction graph of `factors`: at each
/// step the variable whose elimination adds the fewest fill-in edges, ties broken by the
/// smallest table it creates (min-weight), then by the lowest index so the order is
/// reproducible. Variables not in `eliminate` stay in the graph and are never chosen.
fn min_fill_order(factors: &[Factor], eliminate: &[usize], cards: &[usize]) -> Vec<usize> {
    min_fill_elimination(factors, eliminate, cards).into_iter().map(|(v, _)| v).collect()
}

/// [`greedy_elimination`] by min-fill.
pub(super) fn min_fill_elimination(
    factors: &[Factor],
    eliminate: &[usize],
    cards: &[usize],
) -> Vec<(usize, Vec<usize>)> {
    greedy_elimination(factors, eliminate, cards, Heuristic::MinFill)
}

pub use crate::pgm::infer::triangulation::Heuristic;

/// The search behind [`min_fill_order`] ([`triangulation::greedy`] over the factors'
/// scopes), returning with each eliminated variable its neighbours at that moment: variable
/// elimination needs only the order, a junction tree builds its cliques from these sets (with
/// every variable eliminated they triangulate the graph).
pub(super) fn greedy_elimination(
    factors: &[Factor],
    eliminate: &[usize],
    cards: &[usize],
    heuristic: Heuristic,
) -> Vec<(usize, Vec<usize>)> {
    triangulation::greedy(factors.iter().map(Factor::vars), eliminate, cards, heuristic, None)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::pgm::model::factor::row_of;

    use crate::pgm::io::bif::bundled::network;

    /// Largest absolute error over every marginal and P(evidence) of every case in
    /// `bif_reference_marginals.json` for one network.
    fn max_error_against_reference(name: &str) -> f64 {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/bif_reference_marginals.json");
        let reference: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let net = network(name);
        let mut worst: f64 = 0.0;
        let mut elapsed = std::time::Duration::ZERO;
        let cases = reference["networks"][name].as_array().unwrap();
        assert!(!cases.is_empty());
        for case in cases {
            let evidence: Vec<(&str, &str)> =
                case["evidence"].as_object().unwrap().iter().map(|(v, s)| (v.as_str(), s.as_str().unwrap())).collect();
            let start = std::time::Instant::now();
            let post = posteriors(&net, &evidence).unwrap();
            elapsed = elapsed.max(start.elapsed());
            worst = worst.max((post.log_prob_evidence.exp() - case["prob_evidence"].as_f64().unwrap()).abs());
            let marginals = case["marginals"].as_object().unwrap();
            assert_eq!(marginals.len(), net.variables.len(), "{name}");
            for (var, states) in marginals {
                let v = net.variable_index(var).unwrap();
                let states = states.as_object().unwrap();
                assert_eq!(states.len(), net.variables[v].states.len(), "{name} {var}");
                for (state, p) in states {
                    let s = net.variables[v].state_index(state).unwrap();
                    worst = worst.max((post.marginals[v][s] - p.as_f64().unwrap()).abs());
                }
            }
        }
        println!("{name}: {} cases, max error {worst:e}, slowest case {elapsed:?}", cases.len());
        worst
    }

    #[test]
    fn matches_reference_marginals_and_evidence_probabilities() {
        for name in ["asia", "cancer", "earthquake", "survey", "sachs", "child", "insurance", "alarm"] {
            let worst = max_error_against_reference(name);
            assert!(worst <= 1e-9, "{name}: max error {worst:e}");
        }
    }

    /// P(x) for every joint state by the chain rule, straight from the CPT tables.
    fn enumerate(net: &BayesNet, evidence: &[Option<usize>]) -> (f64, Vec<Vec<f64>>) {
        let cards = net.cardinalities();
        let mut marginals: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
        let mut total = 0.0;
        let mut x = vec![0; cards.len()];
        loop {
            if x.iter().zip(evidence).all(|(s, e)| e.is_none_or(|e| e == *s)) {
                let p: f64 = net
                    .cpts
                    .iter()
                    .map(|c| {
                        let row = row_of(&c.parents, &cards, &x);
                        c.table[row * cards[c.child] + x[c.child]]
                    })
                    .product();
                total += p;
                for (v, &s) in x.iter().enumerate() {
                    marginals[v][s] += p;
                }
            }
            let Some(d) = (0..x.len()).rev().find(|&d| x[d] + 1 < cards[d]) else { break };
            x[d] += 1;
            x[d + 1..].fill(0);
        }
        marginals.iter_mut().flatten().for_each(|p| *p /= total);
        (total, marginals)
    }

    #[test]
    fn equals_brute_force_enumeration_on_the_small_networks() {
        for (name, evidence) in [
            ("asia", vec![("dysp", "yes"), ("asia", "no")]),
            ("cancer", vec![("Dyspnoea", "True")]),
            ("earthquake", vec![("JohnCalls", "True"), ("MaryCalls", "False")]),
            ("survey", vec![("T", "train")]),
        ] {
            let net = network(name);
            let observed = resolve_evidence(&net, &evidence).unwrap();
            let (p, want) = enumerate(&net, &observed);
            let got = posteriors(&net, &evidence).unwrap();
            assert!((got.log_prob_evidence - p.ln()).abs() < 1e-12, "{name}");
            for (g, w) in got.marginals.iter().flatten().zip(want.iter().flatten()) {
                assert!((g - w).abs() < 1e-12, "{name}: {g} vs {w}");
            }
        }
    }

    /// `ln P(x)` by the chain rule.
    fn log_joint(net: &BayesNet, x: &[usize]) -> f64 {
        let cards = net.cardinalities();
        net.cpts
            .iter()
            .map(|c| {
                let row = row_of(&c.parents, &cards, x);
                c.table[row * cards[c.child] + x[c.child]].ln()
            })
            .sum()
    }

    #[test]
    fn most_probable_explanation_equals_brute_force_maximisation() {
        for (name, evidence) in [
            ("asia", vec![("dysp", "yes"), ("xray", "yes")]),
            ("cancer", vec![("Xray", "positive")]),
            ("earthquake", vec![("JohnCalls", "True"), ("MaryCalls", "True")]),
            ("survey", vec![]),
        ] {
            let net = network(name);
            let observed = resolve_evidence(&net, &evidence).unwrap();
            let cards = net.cardinalities();
            let mut best = f64::NEG_INFINITY;
            let mut x = vec![0; cards.len()];
            loop {
                if x.iter().zip(&observed).all(|(s, e)| e.is_none_or(|e| e == *s)) {
                    best = best.max(log_joint(&net, &x));
                }
                let Some(d) = (0..x.len()).rev().find(|&d| x[d] + 1 < cards[d]) else { break };
                x[d] += 1;
                x[d + 1..].fill(0);
            }
            let mpe = most_probable_explanation(&net, &evidence).unwrap();
            assert!((mpe.log_prob - best).abs() < 1e-12, "{name}: {} vs {best}", mpe.log_prob);
            assert!((log_joint(&net, &mpe.states) - best).abs() < 1e-12, "{name}");
            assert!(observed.iter().zip(&mpe.states).all(|(e, s)| e.is_none_or(|e| e == *s)), "{name}");
        }
        // On alarm, too large to enumerate, the explanation is at least self-consistent.
        let net = network("alarm");
        let mpe = most_probable_explanation(&net, &[("HRBP", "HIGH"), ("BP", "LOW")]).unwrap();
        assert!((log_joint(&net, &mpe.states) - mpe.log_prob).abs() < 1e-12);
        let err = most_probable_explanation(&network("asia"), &[("tub", "yes"), ("either", "no")]).unwrap_err();
        assert!(err.to_string().contains("impossible"));
    }

    #[test]
    fn bad_evidence_is_a_typed_error() {
        let net = network("asia");
        let err = |e: &[(&str, &str)]| match posteriors(&net, e) {
            Err(crate::runtime::BelError::InvalidInput(msg)) => msg,
            other => panic!("expected invalid input, got {other:?}"),
        };
        assert_eq!(err(&[("xray", "maybe")]), "evidence xray=maybe: xray has no state maybe (states: yes, no)");
        assert_eq!(err(&[("weather", "rain")]), "evidence weather=rain: the network has no variable weather");
        assert_eq!(err(&[("xray", "yes"), ("xray", "no")]), "evidence gives xray two states: yes and no");
        // `either` is the logical OR of tub and lung.
        assert_eq!(
            err(&[("tub", "yes"), ("either", "no")]),
            "evidence tub=yes, either=no is impossible: P(evidence) = 0"
        );
    }

    #[test]
    fn evidence_on_every_variable_gives_the_joint_probability() {
        let net = network("cancer");
        let evidence: Vec<(&str, &str)> =
            net.variables.iter().map(|v| (v.name.as_str(), v.states[0].as_str())).collect();
        let observed = resolve_evidence(&net, &evidence).unwrap();
        let got = posteriors(&net, &evidence).unwrap();
        assert!((got.log_prob_evidence - enumerate(&net, &observed).0.ln()).abs() < 1e-12);
        assert!(got.marginals.iter().all(|m| m[0] == 1.0));
    }

    #[test]
    fn min_fill_eliminates_leaves_before_the_middle_of_a_chain() {
        // Chain 0 - 1 - 2 - 3: removing an end adds no edge, removing 1 or 2 adds one.
        let f = |a, b| Factor::from_values(vec![a, b], vec![2, 2], &[1.0; 4]).unwrap();
        let order = min_fill_order(&[f(0, 1), f(1, 2), f(2, 3)], &[0, 1, 2, 3], &[2; 4]);
        assert_eq!(order, [0, 1, 2, 3]);
        // A 4-cycle 0-1-2-3-0 with 0 kept: every choice fills one edge, so the tie goes to the
        // smallest table; variable 1 has 3 states, which makes eliminating 1 or 2 heavier.
        let g = |a, b, ka, kb| Factor::from_values(vec![a, b], vec![ka, kb], &vec![1.0; ka * kb]).unwrap();
        let order =
            min_fill_order(&[g(0, 1, 2, 3), g(1, 2, 3, 2), g(2, 3, 2, 2), g(3, 0, 2, 2)], &[1, 2, 3], &[2, 3, 2, 2]);
        assert_eq!(order[0], 3);
    }
}
