//! Tests of the CLG model, its JSON dialects and strong-junction-tree inference.

use std::path::{Path, PathBuf};

use crate::pgm::infer::elimination;
use crate::pgm::infer::strong_junction_tree::{ClgJunctionTree, ClgPosterior};
use crate::pgm::io::bif;
use crate::pgm::io::json;
use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian};
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::network::{BayesNet, Cpt, Variable};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks").join(name)
}

fn clg(name: &str) -> ClgNet {
    json::read(&data(&format!("clg/{name}.json"))).unwrap()
}

fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!((got - want).abs() <= tol * (1.0 + want.abs()), "{what}: got {got}, want {want}");
}

fn check_reference(net: &ClgNet, post: &ClgPosterior, case: &serde_json::Value) {
    for (i, v) in net.discrete.variables.iter().enumerate() {
        for (s, state) in v.states.iter().enumerate() {
            let want = case["discrete"][&v.name][state].as_f64().unwrap();
            close(post.marginals[i][s], want, 1e-6, &format!("P({}={state})", v.name));
        }
    }
    for (j, c) in net.continuous.iter().enumerate() {
        let want = &case["continuous"][&c.name];
        close(post.mean[j], want["mean"].as_f64().unwrap(), 1e-6, &format!("mean of {}", c.name));
        close(post.variance[j].sqrt(), want["sd"].as_f64().unwrap(), 1e-6, &format!("sd of {}", c.name));
    }
    let p = case["evidence_probability_or_density"].as_f64().unwrap();
    close(post.log_prob_evidence.exp(), p, 1e-6, "P(evidence)");
}

#[test]
fn incinerator_matches_its_reference_answers() {
    let net = clg("incinerator");
    let text = std::fs::read_to_string(data("clg/incinerator.json")).unwrap();
    let reference: serde_json::Value = serde_json::from_str(&text).unwrap();
    let tree = ClgJunctionTree::build(&net).unwrap();
    let prior = tree.infer(&ClgEvidence::default()).unwrap();
    check_reference(&net, &prior, &reference["reference"]["no_evidence"]);
    assert_eq!(prior.log_prob_evidence, 0.0);

    let evidence = ClgEvidence {
        discrete: vec![("W".into(), "industrial".into())],
        soft: vec![],
        continuous: vec![("C".into(), -0.9), ("L".into(), 1.1)],
    };
    let post = tree.infer(&evidence).unwrap();
    check_reference(&net, &post, &reference["reference"]["evidence_W_industrial_C_-0.9_L_1.1"]);
    // The published numbers, to the digits the README quotes.
    let e = net.continuous_index("E").unwrap();
    assert!((post.mean[e] + 3.8983).abs() < 1e-4 && (post.variance[e].sqrt() - 0.0763).abs() < 1e-4);
    assert!((post.marginals[0][0] - 0.012253).abs() < 1e-6);
    assert!((post.marginals[1][0] - 0.999526).abs() < 1e-6);
    assert!((post.log_prob_evidence.exp() - 0.0220659).abs() < 1e-7);
    // Observed variables are their value, and the mixture of E has one component per (B, F).
    let c = net.continuous_index("C").unwrap();
    assert_eq!((post.mean[c], post.variance[c]), (-0.9, 0.0));
    let mixture = tree.mixture(&evidence, "E").unwrap();
    let total: f64 = mixture.iter().map(|m| m.0).sum();
    assert!((total - 1.0).abs() < 1e-12 && !mixture.is_empty() && mixture.len() <= 4, "{mixture:?}");
}

#[test]
fn the_elimination_order_is_strong_and_the_tree_has_a_strong_root() {
    for net in [clg("incinerator"), clg("healthcare"), clg("sangiovese")] {
        let tree = ClgJunctionTree::build(&net).unwrap();
        let nd = net.discrete.variables.len();
        let order = tree.elimination_order();
        let first_discrete = order.iter().position(|&v| v < nd).unwrap_or(order.len());
        assert!(order[first_discrete..].iter().all(|&v| v < nd), "{order:?}");
        for (i, (&v, parent)) in order.iter().zip(tree.clique_parents()).enumerate() {
            let separator: Vec<usize> = tree.cliques()[i].iter().copied().filter(|&u| u != v).collect();
            // Towards the root: the clique adds a continuous variable, or the separator is discrete.
            assert!(v >= nd || separator.iter().all(|&u| u < nd), "clique {i} of {}", net.name);
            if let Some(p) = *parent {
                assert!(p > i && separator.iter().all(|u| tree.cliques()[p].contains(u)));
            }
        }
    }
}

/// A random CLG network (continuous nodes stored in a shuffled order, so that index order is
/// not topological) and an evidence case that never observes a node of variance 0.
fn random_case(seed: u64) -> (ClgNet, ClgEvidence) {
    let mut rng = bel_kernels::philox::Sequence::new(seed);
    let nd = 2 + rng.below(3) as usize;
    let nc = 2 + rng.below(4) as usize;
    let mut variables = Vec::new();
    let mut cpts = Vec::new();
    for i in 0..nd {
        let k = 2 + rng.below(2) as usize;
        variables.push(Variable { name: format!("D{i}"), states: (0..k).map(|s| format!("s{s}")).collect() });
        let parents: Vec<usize> = (0..i).filter(|_| rng.uniform() < 0.4).take(2).collect();
        let rows: usize = parents.iter().map(|&p| variables[p].states.len()).product();
        let mut table = Vec::new();
        for _ in 0..rows {
            let row: Vec<f64> = (0..k).map(|_| rng.range(0.05, 1.0)).collect();
            let sum: f64 = row.iter().sum();
            table.extend(row.iter().map(|x| x / sum));
        }
        cpts.push(Cpt { child: i, parents, table });
    }
    let discrete = BayesNet { name: "random".into(), variables, cpts };
    // Topological position t is stored at index perm[t].
    let mut perm: Vec<usize> = (0..nc).collect();
    for i in (1..nc).rev() {
        perm.swap(i, rng.below((i + 1) as u64) as usize);
    }
    let mut nodes: Vec<Option<ContinuousNode>> = vec![None; nc];
    let mut deterministic = vec![false; nc];
    for t in 0..nc {
        let discrete_parents: Vec<usize> = (0..nd).filter(|_| rng.uniform() < 0.4).take(2).collect();
        let continuous_parents: Vec<usize> = (0..t).filter(|_| rng.uniform() < 0.6).map(|u| perm[u]).collect();
        let zero = rng.uniform() < 0.25;
        deterministic[perm[t]] = zero;
        let rows: usize = discrete_parents.iter().map(|&d| discrete.variables[d].states.len()).product();
        let table = (0..rows)
            .map(|_| LinearGaussian {
                intercept: rng.range(-2.0, 2.0),
                coefficients: continuous_parents.iter().map(|_| rng.range(-1.5, 1.5)).collect(),
                variance: if zero && rng.uniform() < 0.7 { 0.0 } else { rng.range(0.2, 2.0) },
            })
            .collect();
        nodes[perm[t]] =
            Some(ContinuousNode { name: format!("X{}", perm[t]), discrete_parents, continuous_parents, table });
    }
    let continuous: Vec<ContinuousNode> = nodes.into_iter().map(Option::unwrap).collect();
    let mut evidence = ClgEvidence::default();
    for (j, c) in continuous.iter().enumerate() {
        if !deterministic[j] && rng.uniform() < 0.4 {
            evidence.continuous.push((c.name.clone(), rng.range(-3.0, 3.0)));
        }
    }
    if rng.uniform() < 0.4 {
        let v = rng.below(nd as u64) as usize;
        let s = rng.below(discrete.variables[v].states.len() as u64) as usize;
        evidence.discrete.push((discrete.variables[v].name.clone(), discrete.variables[v].states[s].clone()));
    }
    if rng.uniform() < 0.3 {
        let v = rng.below(nd as u64) as usize;
        let l = (0..discrete.variables[v].states.len()).map(|_| rng.range(0.0, 1.0)).collect();
        evidence.soft.push((discrete.variables[v].name.clone(), l));
    }
    (ClgNet { name: "random".into(), discrete, continuous }, evidence)
}

/// The answers by enumeration: every discrete configuration, the joint Gaussian of all
/// continuous variables under it (mean and covariance, built in topological order), and exact
/// conditioning on each observed value in turn.
fn brute_force(net: &ClgNet, evidence: &ClgEvidence) -> ClgPosterior {
    let cards = net.discrete.cardinalities();
    let nd = cards.len();
    let nc = net.continuous.len();
    let topo = net.continuous_topological_order().unwrap();
    let mut weights = Vec::new();
    let mut configs = Vec::new();
    let mut moments = Vec::new();
    let total: usize = cards.iter().product();
    for flat in 0..total {
        let mut d = vec![0; nd];
        let mut rest = flat;
        for i in (0..nd).rev() {
            d[i] = rest % cards[i];
            rest /= cards[i];
        }
        let mut logw = 0.0;
        for cpt in &net.discrete.cpts {
            let row = cpt.parents.iter().fold(0, |i, &p| i * cards[p] + d[p]);
            logw += cpt.table[row * cards[cpt.child] + d[cpt.child]].ln();
        }
        for (name, state) in &evidence.discrete {
            let v = net.discrete_index(name).unwrap();
            if net.discrete.variables[v].states[d[v]] != *state {
                logw = f64::NEG_INFINITY;
            }
        }
        for (name, l) in &evidence.soft {
            logw += l[d[net.discrete_index(name).unwrap()]].ln();
        }
        let mut mu = vec![0.0; nc];
        let mut sigma = vec![vec![0.0; nc]; nc];
        let mut done: Vec<usize> = Vec::new();
        for &x in &topo {
            let node = &net.continuous[x];
            let row = node.discrete_parents.iter().fold(0, |i, &p| i * cards[p] + d[p]);
            let lg = &node.table[row];
            mu[x] = lg.intercept
                + node.continuous_parents.iter().zip(&lg.coefficients).map(|(&p, b)| b * mu[p]).sum::<f64>();
            for &u in &done {
                let c: f64 = node.continuous_parents.iter().zip(&lg.coefficients).map(|(&p, b)| b * sigma[p][u]).sum();
                sigma[x][u] = c;
                sigma[u][x] = c;
            }
            let mut v = lg.variance;
            for (&p, b) in node.continuous_parents.iter().zip(&lg.coefficients) {
                for (&q, c) in node.continuous_parents.iter().zip(&lg.coefficients) {
                    v += b * c * sigma[p][q];
                }
            }
            sigma[x][x] = v;
            done.push(x);
        }
        for (name, y) in &evidence.continuous {
            let i = net.continuous_index(name).unwrap();
            let s = sigma[i][i];
            assert!(s > 0.0, "observed a deterministic variable");
            let z = y - mu[i];
            logw += -0.5 * (z * z / s + (2.0 * std::f64::consts::PI * s).ln());
            let k: Vec<f64> = (0..nc).map(|a| sigma[a][i] / s).collect();
            let col: Vec<f64> = (0..nc).map(|a| sigma[i][a]).collect();
            for a in 0..nc {
                mu[a] += k[a] * z;
                for b in 0..nc {
                    sigma[a][b] -= k[a] * col[b];
                }
            }
        }
        weights.push(logw);
        configs.push(d);
        moments.push((mu, sigma));
    }
    let max = weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let log_z = max + weights.iter().map(|w| (w - max).exp()).sum::<f64>().ln();
    let p: Vec<f64> = weights.iter().map(|w| (w - log_z).exp()).collect();
    let mut marginals: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
    for (d, &w) in configs.iter().zip(&p) {
        for v in 0..nd {
            marginals[v][d[v]] += w;
        }
    }
    let mean: Vec<f64> = (0..nc).map(|x| moments.iter().zip(&p).map(|((mu, _), w)| w * mu[x]).sum()).collect();
    let variance = (0..nc)
        .map(|x| moments.iter().zip(&p).map(|((mu, s), w)| w * (s[x][x].max(0.0) + (mu[x] - mean[x]).powi(2))).sum())
        .collect();
    ClgPosterior { log_prob_evidence: log_z, marginals, mean, variance, mixtures: vec![] }
}

#[test]
fn random_networks_agree_with_brute_force_enumeration() {
    let mut with_zero = 0;
    let mut observed = 0;
    for seed in 1..=300 {
        let (net, evidence) = random_case(seed);
        net.validate().unwrap();
        with_zero += net.continuous.iter().any(|c| c.table.iter().any(|lg| lg.variance == 0.0)) as usize;
        observed += !evidence.continuous.is_empty() as usize;
        let want = brute_force(&net, &evidence);
        let tree = ClgJunctionTree::build(&net).unwrap();
        let got = tree.infer(&evidence).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let what = |s: &str| format!("seed {seed}: {s}");
        if !(evidence.discrete.is_empty() && evidence.soft.is_empty() && evidence.continuous.is_empty()) {
            close(got.log_prob_evidence, want.log_prob_evidence, 1e-9, &what("log P(e)"));
        }
        for (g, w) in got.marginals.iter().flatten().zip(want.marginals.iter().flatten()) {
            close(*g, *w, 1e-9, &what("a discrete marginal"));
        }
        for x in 0..net.continuous.len() {
            close(got.mean[x], want.mean[x], 1e-9, &what(&format!("mean of X{x}")));
            close(got.variance[x], want.variance[x], 1e-9, &what(&format!("variance of X{x}")));
            let m = got.mixture(x);
            let total: f64 = m.iter().map(|c| c.0).sum();
            close(total, 1.0, 1e-12, &what("mixture weights"));
        }
    }
    assert!(with_zero > 50 && observed > 100, "{with_zero} networks with variance 0, {observed} with evidence");
}

/// Found by `fuzz/`'s clg_json target: a pgmpy file whose discrete cpd misspells "levels"
/// panicked (index out of bounds) when its CPT's first row was written.
#[test]
fn a_pgmpy_discrete_cpd_without_levels_is_refused() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/clg");
    let text = std::fs::read_to_string(dir.join("healthcare.json")).unwrap();
    let at = text.find("\"levels\"").unwrap();
    let broken = format!("{}\"levsel\"{}", &text[..at], &text[at + "\"levels\"".len()..]);
    let err = crate::pgm::io::json::parse_augmented(&broken, "h.json").unwrap_err().to_string();
    assert!(err.contains("levels is missing or empty"), "{err}");
}

#[test]
fn pgmpy_networks_read_and_infer() {
    let health = clg("healthcare");
    assert_eq!(health.discrete.variables.len(), 3);
    assert_eq!(health.continuous.len(), 4);
    // D | A, H: deterministic 0 when H = none, whatever A (first discrete parent fastest).
    let d = &health.continuous[health.continuous_index("D").unwrap()];
    let h = health.discrete_index("H").unwrap();
    let a = health.discrete_index("A").unwrap();
    assert_eq!(d.discrete_parents, vec![a, h]);
    let means: Vec<(f64, f64)> = d.table.iter().map(|lg| (lg.intercept, lg.variance)).collect();
    assert_eq!(means, vec![(0.0, 0.0), (1.0, 0.25), (0.0, 0.0), (4.0, 1.0), (0.0, 0.0), (7.0, 2.25)]);
    let tree = ClgJunctionTree::build(&health).unwrap();
    let prior = tree.infer(&ClgEvidence::default()).unwrap();
    assert_eq!(prior.log_prob_evidence, 0.0);
    for m in &prior.marginals {
        assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
    for (g, w) in prior.marginals[a].iter().zip([0.35, 0.45, 0.2]) {
        assert!((g - w).abs() < 1e-12);
    }
    let o = health.continuous_index("O").unwrap();
    assert!((prior.mean[o] - (0.35 * 60.0 + 0.45 * 180.0 + 0.2 * 360.0)).abs() < 1e-9);
    // P(D = 0) is the mass of H = none; its mixture keeps that spike.
    let p_none: f64 = [0.35 * 0.9, 0.45 * 0.75, 0.2 * 0.6].iter().sum();
    let spike: f64 =
        prior.mixture(health.continuous_index("D").unwrap()).iter().filter(|c| c.2 == 0.0).map(|c| c.0).sum();
    assert!((spike - p_none).abs() < 1e-12);
    let evidence = ClgEvidence { continuous: vec![("T".into(), 600.0), ("I".into(), 400.0)], ..Default::default() };
    let post = tree.infer(&evidence).unwrap();
    assert!(post.log_prob_evidence.is_finite() && post.variance.iter().all(|v| v.is_finite() && *v >= 0.0));
    for m in &post.marginals {
        assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    let sangiovese = clg("sangiovese");
    assert_eq!((sangiovese.discrete.variables.len(), sangiovese.continuous.len()), (1, 14));
    let tree = ClgJunctionTree::build(&sangiovese).unwrap();
    let prior = tree.infer(&ClgEvidence::default()).unwrap();
    let cpt = &sangiovese.discrete.cpts[0].table;
    let sum: f64 = cpt.iter().sum();
    for (g, w) in prior.marginals[0].iter().zip(cpt) {
        assert!((g - w / sum).abs() < 1e-9, "{g} vs {w}");
    }
    let sprout = &sangiovese.continuous[sangiovese.continuous_index("SproutN").unwrap()];
    let want: f64 = sprout.table.iter().zip(cpt).map(|(lg, p)| p / sum * lg.intercept).sum();
    assert!((prior.mean[sangiovese.continuous_index("SproutN").unwrap()] - want).abs() < 1e-9);
    let evidence = ClgEvidence { continuous: vec![("GrapeW".into(), 0.3), ("pH".into(), -0.01)], ..Default::default() };
    let post = tree.infer(&evidence).unwrap();
    assert!((post.marginals[0].iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(post.variance.iter().all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn json_round_trips_clg_and_discrete_networks() {
    let net = clg("incinerator");
    let text = json::write(&net).unwrap();
    assert_eq!(json::parse(&text, "written").unwrap(), net);
    let health = clg("healthcare");
    assert_eq!(json::parse(&json::write(&health).unwrap(), "written").unwrap(), health);

    let asia = bif::read(&data("asia.bif")).unwrap();
    let text = json::bayes_net_to_json(&asia).unwrap();
    assert_eq!(json::bayes_net_from_json(&text, "asia.json").unwrap(), asia);
    assert!(json::bayes_net_from_json(&json::write(&net).unwrap(), "x").is_err());

    // A discrete network through the CLG junction tree agrees with variable elimination.
    let tree = ClgJunctionTree::build(&json::parse(&text, "asia.json").unwrap()).unwrap();
    let evidence = [("xray", "yes"), ("asia", "yes")];
    let want = elimination::posteriors(&asia, &evidence).unwrap();
    let got = tree
        .infer(&ClgEvidence {
            discrete: evidence.iter().map(|(v, s)| (v.to_string(), s.to_string())).collect(),
            ..Default::default()
        })
        .unwrap();
    assert!((got.log_prob_evidence - want.log_prob_evidence).abs() < 1e-12);
    for (g, w) in got.marginals.iter().flatten().zip(want.marginals.iter().flatten()) {
        assert!((g - w).abs() < 1e-12);
    }
}

#[test]
fn bad_input_is_an_error_that_names_the_problem() {
    let good = std::fs::read_to_string(data("clg/incinerator.json")).unwrap();
    let cases: [(String, &str); 8] = [
        (
            good.replace("\"F\": {\n   \"label\"", "\"F\" {\n   \"label\""),
            "bad.json: malformed JSON: expected `:` at line",
        ),
        (
            good.replace(
                "\"continuous_parents\": [\n    \"D\",\n    \"Min\"",
                "\"continuous_parents\": [\n    \"Q\",\n    \"Min\"",
            ),
            "continuous node Mout: unknown parent Q",
        ),
        (
            good.replace("\"variance\": 0.002", "\"variance\": -1"),
            "continuous node Mout, table entry 0: variance -1 is negative",
        ),
        (
            good.replacen("\"cpt\": [\n    0.85,\n    0.15\n   ]", "\"cpt\": [\n    0.85\n   ]", 1),
            "CPT of B has 1 entries, expected 2",
        ),
        (
            good.replace(
                "\"continuous_parents\": [],\n   \"table\": [\n    {\n     \"given\": {\n      \"F\"",
                "\"continuous_parents\": [\"L\"],\n   \"table\": [\n    {\n     \"given\": {\n      \"F\"",
            ),
            "table entry 0: the coefficient of L is missing",
        ),
        (
            good.replace(
                ",\n    {\n     \"given\": {\n      \"B\": \"unstable\"\n     },\n     \"intercept\": -1.0,\n     \"coefficients\": {},\n     \"variance\": 0.3\n    }",
                "",
            ),
            "continuous node C: table has 1 entries, expected 2",
        ),
        (
            good.replace("\"variances\"", "").replace("\"variance\": 0.25", "\"variances\": 0.25"),
            "unknown key \"variances\"",
        ),
        (
            good.replace(
                "\"given\": {\n      \"B\": \"unstable\"\n     },\n     \"intercept\": -1.0",
                "\"given\": {\n      \"B\": \"stable\"\n     },\n     \"intercept\": -1.0",
            ),
            "a second entry for the same given states",
        ),
    ];
    for (text, want) in &cases {
        let got = json::parse(text, "bad.json").unwrap_err().to_string();
        assert!(got.contains("bad.json") && got.contains(want), "expected {want:?} in {got:?}");
    }
    // Wrong table size and a cycle, on networks built in code.
    let mut net = clg("incinerator");
    net.continuous[0].table.pop();
    assert!(net.validate().unwrap_err().to_string().contains("continuous node E has 3 table entries, expected 4"));
    let mut net = clg("incinerator");
    let l = net.continuous_index("L").unwrap();
    let e = net.continuous_index("E").unwrap();
    net.continuous[e].continuous_parents = vec![l];
    for lg in &mut net.continuous[e].table {
        lg.coefficients = vec![1.0];
    }
    let got = net.validate().unwrap_err().to_string();
    assert!(got.contains("cycle") && got.contains('E') && got.contains('L'), "{got}");
    // The same cycle from JSON, and a negative variance in a network built by hand.
    let cyclic = good.replacen("\"continuous_parents\": [],", "\"continuous_parents\": [\"L\"],", 1).replacen(
        "\"coefficients\": {},",
        "\"coefficients\": {\"L\": 1.0},",
        4,
    );
    let got = json::parse(&cyclic, "cyclic.json").unwrap_err().to_string();
    assert!(got.contains("cyclic.json") && got.contains("cycle"), "{got}");
    let mut net = clg("incinerator");
    net.continuous[0].table[1].variance = f64::NAN;
    assert!(ClgJunctionTree::build(&net).unwrap_err().to_string().contains("variance NaN"));
    // Evidence errors.
    let tree = ClgJunctionTree::build(&clg("incinerator")).unwrap();
    for (evidence, want) in [
        (ClgEvidence { continuous: vec![("Q".into(), 1.0)], ..Default::default() }, "no continuous variable Q"),
        (ClgEvidence { discrete: vec![("B".into(), "hot".into())], ..Default::default() }, "B has no state hot"),
        (ClgEvidence { soft: vec![("B".into(), vec![1.0])], ..Default::default() }, "soft evidence on B"),
        (ClgEvidence { continuous: vec![("C".into(), f64::NAN)], ..Default::default() }, "not finite"),
    ] {
        let got = tree.infer(&evidence).unwrap_err().to_string();
        assert!(got.contains(want), "expected {want:?} in {got:?}");
    }
    // Observing a deterministic node exactly at its value has no density.
    let health = clg("healthcare");
    let tree = ClgJunctionTree::build(&health).unwrap();
    let evidence = ClgEvidence {
        discrete: vec![("H".into(), "none".into())],
        continuous: vec![("D".into(), 0.0)],
        ..Default::default()
    };
    assert!(tree.infer(&evidence).unwrap_err().to_string().contains("deterministic"));
}

#[test]
fn hugin_cg_syntax_reads_the_incinerator() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/pgm/infer/testdata/incinerator.net");
    let net = crate::pgm::io::hugin::read(&path).unwrap();
    assert_eq!(net, clg("incinerator"));

    let text = std::fs::read_to_string(&path).unwrap();
    for (broken, want) in [
        (
            text.replace("normal ( -1, 0.3 )", "normal ( -1 0.3 )"),
            ":48: data of C: normal ( mean, variance ) lacks its ','",
        ),
        (text.replace("3 - 0.5 * D", "3 - 0.5 * Q"), ":49: data of L: the mean names Q"),
        (text.replace("normal ( -2.0, 0.1 )", "normal ( -2.0, x )"), ":48: data of C: the variance is not a number"),
        (text.replace("potential ( C | B )", "potential ( C | B Q )"), ":48: potential of C: unknown parent Q"),
        (
            text.replace("normal ( -2.0, 0.1 ) normal ( -1, 0.3 )", "normal ( -2.0, 0.1 )"),
            "continuous node C has 1 table entries",
        ),
        (text.replace("normal ( -0.5, 0.005 )", "normal ( -0.5, -0.005 )"), "variance -0.005 is negative"),
        (text.replace("potential ( B ) {", "potential ( B | E ) {"), "discrete node B has the continuous parent E"),
        (text.replace("continuous node Mout { }", "continuous node Mout {"), "cg.net:32: expected '='"),
    ] {
        let got = crate::pgm::io::hugin::parse(&broken, "cg.net").unwrap_err().to_string();
        assert!(got.contains("cg.net") && got.contains(want), "expected {want:?} in {got:?}");
    }
    // A discrete Hugin file reads as a CLG network without continuous nodes.
    let alarm = crate::pgm::io::hugin::read(&data("hugin-net/alarm.net")).unwrap();
    assert!(alarm.continuous.is_empty());
    assert_eq!(alarm.discrete.variables, bif::read(&data("alarm.bif")).unwrap().variables);
}

#[test]
fn a_purely_gaussian_network_conditions_exactly() {
    let lg =
        |intercept: f64, coefficients: Vec<f64>, variance: f64| LinearGaussian { intercept, coefficients, variance };
    let net = ClgNet {
        name: "gauss".into(),
        discrete: BayesNet { name: "gauss".into(), variables: vec![], cpts: vec![] },
        continuous: vec![
            ContinuousNode {
                name: "Y".into(),
                discrete_parents: vec![],
                continuous_parents: vec![1],
                table: vec![lg(3.0, vec![0.5], 1.0)],
            },
            ContinuousNode {
                name: "X".into(),
                discrete_parents: vec![],
                continuous_parents: vec![],
                table: vec![lg(1.0, vec![], 2.0)],
            },
        ],
    };
    let tree = ClgJunctionTree::build(&net).unwrap();
    let prior = tree.infer(&ClgEvidence::default()).unwrap();
    assert!((prior.mean[0] - 3.5).abs() < 1e-12 && (prior.variance[0] - 1.5).abs() < 1e-12);
    let post = tree.infer(&ClgEvidence { continuous: vec![("Y".into(), 4.0)], ..Default::default() }).unwrap();
    assert!((post.mean[1] - 4.0 / 3.0).abs() < 1e-12 && (post.variance[1] - 4.0 / 3.0).abs() < 1e-12);
    let log_density = -0.5 * (0.25 / 1.5 + (2.0 * std::f64::consts::PI * 1.5).ln());
    assert!((post.log_prob_evidence - log_density).abs() < 1e-12);
    assert_eq!(post.mixture(1).len(), 1);
    assert!(post.marginals.is_empty());
}

/// A chain `X0 -> X1 -> ...` in bel's JSON: `X0 ~ N(0, 1)` (or, with a discrete root `D`, `X0 |
/// D ~ N(-1, 1)` or `N(2, 1)` with `P(D) = (0.3, 0.7)`), then `Xi = a X(i-1) + 5 (1 - a) + N(0, 1 -
/// a^2)`, so that given the root every `Xi` has variance 1 and `Cov(Xi, Xj) = a^|i-j|`.
fn chain_json(n: usize, a: f64, discrete_root: bool) -> String {
    let mut nodes = Vec::with_capacity(n);
    nodes.push(if discrete_root {
        r#""X0": { "discrete_parents": ["D"], "continuous_parents": [], "table": [
            { "given": { "D": "lo" }, "intercept": -1.0, "coefficients": {}, "variance": 1.0 },
            { "given": { "D": "hi" }, "intercept": 2.0, "coefficients": {}, "variance": 1.0 } ] }"#
            .to_string()
    } else {
        r#""X0": { "continuous_parents": [], "table": [ { "intercept": 0.0, "variance": 1.0 } ] }"#.to_string()
    });
    for i in 1..n {
        nodes.push(format!(
            r#""X{i}": {{ "continuous_parents": ["X{p}"], "table": [ {{ "intercept": {c:?}, "coefficients": {{ "X{p}": {a:?} }}, "variance": {q:?} }} ] }}"#,
            p = i - 1,
            c = 5.0 * (1.0 - a),
            q = 1.0 - a * a,
        ));
    }
    let discrete =
        if discrete_root { r#""D": { "states": ["lo", "hi"], "parents": [], "cpt": [0.3, 0.7] }"# } else { "" };
    format!("{{ \"name\": \"chain\", \"discrete\": {{ {discrete} }}, \"continuous\": {{\n{} }} }}", nodes.join(",\n"))
}

#[test]
fn a_100000_node_linear_gaussian_chain_is_answered_against_its_closed_form() {
    // Before the triangulation went sparse and its Gaussian components got their own two
    // passes this was cubic: over 8 GB at this size.
    let (n, a, y) = (100_000, 0.9f64, 7.5);
    let net = json::parse(&chain_json(n, a, false), "chain").unwrap();
    let tree = ClgJunctionTree::build(&net).unwrap();
    let last = format!("X{}", n - 1);
    let post = tree.infer(&ClgEvidence { continuous: vec![(last, y)], ..Default::default() }).unwrap();
    // E[Xi] = 5 (1 - a^i); given X(n-1) = y, E[Xi | y] = E[Xi] + a^(n-1-i) (y - E[X(n-1)]) and
    // Var[Xi | y] = 1 - a^(2(n-1-i)).
    let prior_mean = |i: usize| 5.0 * (1.0 - a.powi(i as i32));
    let z = y - prior_mean(n - 1);
    close(post.log_prob_evidence, -0.5 * (z * z + (2.0 * std::f64::consts::PI).ln()), 1e-9, "log p(e)");
    for i in 0..n {
        let k = a.powi((n - 1 - i) as i32);
        close(post.mean[i], prior_mean(i) + k * z, 1e-9, &format!("mean of X{i}"));
        close(post.variance[i], 1.0 - k * k, 1e-9, &format!("variance of X{i}"));
        assert_eq!(post.mixture(i).len(), 1);
    }
    // Without evidence the prior.
    let prior = tree.infer(&ClgEvidence::default()).unwrap();
    assert_eq!(prior.log_prob_evidence, 0.0);
    for i in (0..n).step_by(997) {
        close(prior.mean[i], prior_mean(i), 1e-9, "prior mean");
        close(prior.variance[i], 1.0, 1e-9, "prior variance");
    }
}

#[test]
fn a_chain_below_a_discrete_root_has_its_exact_mixtures() {
    let (n, a, y) = (120, 0.98f64, 4.0);
    let net = json::parse(&chain_json(n, a, true), "chain").unwrap();
    let tree = ClgJunctionTree::build(&net).unwrap();
    let last = format!("X{}", n - 1);
    let post = tree.infer(&ClgEvidence { continuous: vec![(last, y)], ..Default::default() }).unwrap();
    // Given D = d, the chain of the test above with E[Xi | d] = a^i m(d) + 5 (1 - a^i).
    let mean_given = |i: usize, m: f64| a.powi(i as i32) * m + 5.0 * (1.0 - a.powi(i as i32));
    let density = |m: f64| {
        let z = y - mean_given(n - 1, m);
        (-0.5 * (z * z + (2.0 * std::f64::consts::PI).ln())).exp()
    };
    let joint = [0.3 * density(-1.0), 0.7 * density(2.0)];
    let total = joint[0] + joint[1];
    close(post.log_prob_evidence, total.ln(), 1e-12, "log p(e)");
    close(post.marginals[0][0], joint[0] / total, 1e-12, "P(D = lo | e)");
    for i in 0..n - 1 {
        let k = a.powi((n - 1 - i) as i32);
        let mut want: Vec<(f64, f64, f64)> = [(-1.0, joint[0]), (2.0, joint[1])]
            .iter()
            .map(|&(m, w)| (w / total, mean_given(i, m) + k * (y - mean_given(n - 1, m)), 1.0 - k * k))
            .collect();
        let mut got = post.mixture(i).to_vec();
        want.sort_by(|p, q| p.1.total_cmp(&q.1));
        got.sort_by(|p, q| p.1.total_cmp(&q.1));
        assert_eq!(got.len(), 2, "X{i}: {got:?}");
        for (g, w) in got.iter().zip(&want) {
            close(g.0, w.0, 1e-10, &format!("weight of X{i}"));
            close(g.1, w.1, 1e-10, &format!("mean of X{i}"));
            close(g.2, w.2, 1e-10, &format!("variance of X{i}"));
        }
    }
}

/// The exact posterior probability of each enumerated hypothesis, from the exact `P(e)`.
fn exact_weights(e: &crate::pgm::Enumerator, log_prob_evidence: f64, log_discrete: f64) -> Vec<f64> {
    e.hypotheses().iter().map(|h| (log_discrete + h.log_prior + h.log_likelihood - log_prob_evidence).exp()).collect()
}

#[test]
fn enumeration_is_ordered_bounded_and_converges_to_exact() {
    use crate::pgm::infer::enumerate::{Enumerator, Stop};
    let mut checked_bounds = 0;
    for seed in 1..=120 {
        let (net, evidence) = random_case(seed);
        let exact = ClgJunctionTree::build(&net).unwrap().infer(&evidence).unwrap();
        let mut e = match Enumerator::new(&net, &evidence) {
            Ok(e) => e,
            Err(err) => panic!("seed {seed}: {err}"),
        };
        // P(discrete evidence), for the exact weights: the same enumeration run to the end
        // covers it all.
        let mut whole = Enumerator::new(&net, &evidence).unwrap();
        whole.run(Stop::default()).unwrap();
        let full = whole.posterior().unwrap();
        assert!(full.exhausted && full.remaining_prior < 1e-9, "seed {seed}: {full:?}");
        let states: usize = net.discrete.cardinalities().iter().product();
        assert!(full.hypotheses <= states);
        for (g, w) in full.marginals.iter().flatten().zip(exact.marginals.iter().flatten()) {
            close(*g, *w, 1e-9, &format!("seed {seed}: exhausted enumeration marginal"));
        }
        for x in 0..net.continuous.len() {
            close(full.mean[x], exact.mean[x], 1e-8, &format!("seed {seed}: mean of X{x}"));
            close(full.variance[x], exact.variance[x], 1e-8, &format!("seed {seed}: variance of X{x}"));
        }
        if !(evidence.discrete.is_empty() && evidence.soft.is_empty() && evidence.continuous.is_empty()) {
            close(full.log_prob_evidence_lower, exact.log_prob_evidence, 1e-9, &format!("seed {seed}: log P(e)"));
        }
        let log_discrete = full.log_prob_evidence_lower - {
            let hs = whole.hypotheses();
            let top = hs.iter().map(|h| h.log_prior + h.log_likelihood).fold(f64::NEG_INFINITY, f64::max);
            top + hs.iter().map(|h| (h.log_prior + h.log_likelihood - top).exp()).sum::<f64>().ln()
        };
        // Step by step, resumed one hypothesis at a time: priors never increase, and the
        // bound covers the exact posterior mass left out and the L1 error.
        let mut last_prior = f64::INFINITY;
        for k in 1..=full.hypotheses {
            e.run(Stop { hypotheses: Some(k), ..Stop::default() }).unwrap();
            let post = e.posterior().unwrap();
            assert_eq!(post.hypotheses, k);
            let h = &e.hypotheses()[k - 1];
            assert!(h.log_prior <= last_prior + 1e-12, "seed {seed}: priors out of order");
            last_prior = h.log_prior;
            let inside: f64 = exact_weights(&e, exact.log_prob_evidence, log_discrete).iter().sum();
            let l1: f64 =
                post.marginals.iter().flatten().zip(exact.marginals.iter().flatten()).map(|(a, b)| (a - b).abs()).sum();
            let l1_per_variable = l1 / net.discrete.variables.len() as f64;
            if let Some(bound) = post.posterior_bound {
                assert!(
                    1.0 - inside <= bound + 1e-9,
                    "seed {seed} k {k}: outside mass {} > bound {bound}",
                    1.0 - inside
                );
                assert!(l1_per_variable <= 2.0 * bound + 1e-9, "seed {seed} k {k}: L1 {l1_per_variable} > 2 x {bound}");
                checked_bounds += 1;
            }
        }
        assert_eq!(e.posterior().unwrap(), full, "seed {seed}: resumed and one-shot runs differ");
    }
    assert!(checked_bounds > 300, "only {checked_bounds} bounds checked");
}

#[test]
fn likelihood_weighting_converges_to_exact() {
    use crate::pgm::infer::likelihood_weighting::likelihood_weighting;
    let engine = crate::runtime::Engine::cpu();
    let mut compared = 0;
    for seed in 1..=25 {
        let (net, evidence) = random_case(seed);
        let exact = ClgJunctionTree::build(&net).unwrap().infer(&evidence).unwrap();
        let lw = likelihood_weighting(&engine, &net, &evidence, 40_000, seed).unwrap();
        assert!(lw.effective_samples > 1.0 && lw.effective_samples <= 40_000.0 + 1e-6);
        // Five standard errors of a proportion, from the effective sample size.
        let tol = 5.0 * (0.25 / lw.effective_samples).sqrt() + 1e-9;
        for (g, w) in lw.marginals.iter().flatten().zip(exact.marginals.iter().flatten()) {
            assert!((g - w).abs() < tol, "seed {seed}: LW marginal {g} vs exact {w} (tol {tol})");
        }
        for x in 0..net.continuous.len() {
            let sd = exact.variance[x].sqrt();
            let tol = 6.0 * sd / lw.effective_samples.sqrt() + 1e-9;
            assert!(
                (lw.mean[x] - exact.mean[x]).abs() < tol,
                "seed {seed}: mean of X{x}: {} vs {}",
                lw.mean[x],
                exact.mean[x]
            );
        }
        let has_evidence =
            !(evidence.discrete.is_empty() && evidence.soft.is_empty() && evidence.continuous.is_empty());
        if has_evidence {
            let rel = (lw.log_prob_evidence - exact.log_prob_evidence).abs();
            assert!(
                rel < 10.0 / lw.effective_samples.sqrt() + 0.02,
                "seed {seed}: log P(e) {} vs {}",
                lw.log_prob_evidence,
                exact.log_prob_evidence
            );
        }
        compared += 1;
    }
    assert_eq!(compared, 25);
    let (net, evidence) = random_case(3);
    assert!(likelihood_weighting(&engine, &net, &evidence, 0, 1).is_err());
}

/// D -> X -> (Y observed, Z); softmax S(X, Z) with 3 states; softmax T(X) chosen by D.
fn small_augmented() -> crate::pgm::AugmentedClg {
    use crate::pgm::{Softmax, SoftmaxNode};
    let discrete = BayesNet {
        name: "aug".into(),
        variables: vec![Variable { name: "D".into(), states: vec!["d0".into(), "d1".into()] }],
        cpts: vec![Cpt { child: 0, parents: vec![], table: vec![0.6, 0.4] }],
    };
    let lg =
        |intercept: f64, coefficients: Vec<f64>, variance: f64| LinearGaussian { intercept, coefficients, variance };
    let continuous = vec![
        ContinuousNode {
            name: "X".into(),
            discrete_parents: vec![0],
            continuous_parents: vec![],
            table: vec![lg(-1.0, vec![], 1.0), lg(2.0, vec![], 0.5)],
        },
        ContinuousNode {
            name: "Z".into(),
            discrete_parents: vec![],
            continuous_parents: vec![0],
            table: vec![lg(0.2, vec![0.3], 1.0)],
        },
        ContinuousNode {
            name: "Y".into(),
            discrete_parents: vec![],
            continuous_parents: vec![0],
            table: vec![lg(1.0, vec![0.5], 0.3)],
        },
    ];
    let softmax = vec![
        SoftmaxNode {
            name: "S".into(),
            states: vec!["s0".into(), "s1".into(), "s2".into()],
            discrete_parents: vec![],
            continuous_parents: vec![0, 1],
            table: vec![Softmax { weights: vec![-2.0, 0.5, 0.0, 0.0, 1.5, -1.0], bias: vec![0.5, 0.0, -1.0] }],
        },
        SoftmaxNode {
            name: "T".into(),
            states: vec!["t0".into(), "t1".into()],
            discrete_parents: vec![0],
            continuous_parents: vec![0],
            table: vec![
                Softmax { weights: vec![1.0, -1.0], bias: vec![0.0, 0.0] },
                Softmax { weights: vec![0.5, -0.5], bias: vec![1.0, 0.0] },
            ],
        },
    ];
    crate::pgm::AugmentedClg {
        clg: ClgNet { name: "aug".into(), discrete, continuous },
        softmax,
        nonlinear: Vec::new(),
    }
}

/// Brute-force posterior of [`small_augmented`] given Y = 1.4 and optionally S = s2, by a
/// Riemann sum over a fine (X, Z) grid: P(D), E and Var of X and Z, P(T = t0), P(S = s2).
fn small_augmented_by_grid(s_observed: bool) -> (f64, [f64; 4], f64, f64) {
    use crate::quadrature::softmax_log_prob;
    let normal =
        |x: f64, m: f64, v: f64| (-(x - m).powi(2) / (2.0 * v)).exp() / (2.0 * std::f64::consts::PI * v).sqrt();
    let h = 0.02;
    let grid: Vec<f64> = (0..1200).map(|i| -12.0 + h * (i as f64 + 0.5)).collect();
    let (mut z_d, mut mx, mut mx2, mut mz, mut mz2, mut pt, mut ps) = ([0.0; 2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (prior, mu, var) = ([0.6, 0.4], [-1.0, 2.0], [1.0, 0.5]);
    let t_rows = [([1.0, -1.0], [0.0, 0.0]), ([0.5, -0.5], [1.0, 0.0])];
    for d in 0..2 {
        for &x in &grid {
            let px = prior[d] * normal(x, mu[d], var[d]) * normal(1.4, 0.5 * x + 1.0, 0.3);
            let t0 = softmax_log_prob(&t_rows[d].0, &t_rows[d].1, 0, &[x]).exp();
            for &z in &grid {
                let s2 = softmax_log_prob(&[-2.0, 0.5, 0.0, 0.0, 1.5, -1.0], &[0.5, 0.0, -1.0], 2, &[x, z]).exp();
                let w = px * normal(z, 0.3 * x + 0.2, 1.0) * if s_observed { s2 } else { 1.0 } * h * h;
                z_d[d] += w;
                mx += w * x;
                mx2 += w * x * x;
                mz += w * z;
                mz2 += w * z * z;
                pt += w * t0;
                ps += w * s2;
            }
        }
    }
    let total = z_d[0] + z_d[1];
    let (ex, ez) = (mx / total, mz / total);
    (z_d[0] / total, [ex, mx2 / total - ex * ex, ez, mz2 / total - ez * ez], pt / total, ps / total)
}

#[test]
fn augmented_clg_moments_match_brute_force_integration() {
    use crate::pgm::infer::augmented::infer;
    use crate::pgm::infer::enumerate::Stop;
    use crate::quadrature::Rule;
    let net = small_augmented();
    net.validate().unwrap();
    let engine = crate::runtime::Engine::cpu();
    let rule = Rule::GaussHermite { n: 24 };
    let tree = crate::pgm::AugmentedJunctionTree::build(&net, &rule).unwrap();
    for (s_observed, in_tree) in [(true, false), (false, false), (true, true), (false, true)] {
        let mut evidence = ClgEvidence { continuous: vec![("Y".into(), 1.4)], ..ClgEvidence::default() };
        if s_observed {
            evidence.discrete.push(("S".into(), "s2".into()));
        }
        let post = if in_tree {
            tree.infer(&engine, &evidence).unwrap()
        } else {
            infer(&engine, &net, &evidence, &rule, Stop::default()).unwrap()
        };
        let (p_d0, moments, p_t0, p_s2) = small_augmented_by_grid(s_observed);
        let what = |s: &str| format!("S observed {s_observed}, junction tree {in_tree}: {s}");
        // Two hypotheses; in the tree, the root holds X and Z over D's two states, or nothing.
        let hypotheses = if in_tree && !s_observed { 1 } else { 2 };
        assert!(post.exhausted && post.hypotheses == hypotheses, "{}", what("hypotheses"));
        close(post.marginals[0][0], p_d0, 1e-7, &what("P(D = d0)"));
        close(post.mean[0], moments[0], 1e-6, &what("E[X]"));
        close(post.variance[0], moments[1], 1e-6, &what("Var X"));
        close(post.mean[1], moments[2], 1e-6, &what("E[Z]"));
        close(post.variance[1], moments[3], 1e-6, &what("Var Z"));
        assert_eq!(post.mean[2], 1.4);
        if s_observed {
            assert_eq!(post.softmax_marginals[0], vec![0.0, 0.0, 1.0]);
        } else {
            // Without the tilt every hypothesis stays exactly Gaussian, so the softmax
            // marginals are exact up to quadrature too.
            close(post.softmax_marginals[1][0], p_t0, 1e-7, &what("P(T = t0)"));
            close(post.softmax_marginals[0][2], p_s2, 1e-7, &what("P(S = s2)"));
        }
    }
    // A low-order rule is close but not exact: the error is the quadrature's.
    let evidence = ClgEvidence {
        continuous: vec![("Y".into(), 1.4)],
        discrete: vec![("S".into(), "s2".into())],
        ..ClgEvidence::default()
    };
    let rough = infer(&engine, &net, &evidence, &Rule::Unscented3, Stop::default()).unwrap();
    let (p_d0, _, _, _) = small_augmented_by_grid(true);
    let err = (rough.marginals[0][0] - p_d0).abs();
    assert!(err > 1e-6 && err < 0.1, "unscented error {err}");
    let in_tree = crate::pgm::AugmentedJunctionTree::build(&net, &Rule::Unscented3).unwrap().infer(&engine, &evidence);
    close(in_tree.unwrap().marginals[0][0], rough.marginals[0][0], 1e-12, "unscented in the tree");
    // Bad input.
    let bad = ClgEvidence { discrete: vec![("S".into(), "s9".into())], ..ClgEvidence::default() };
    assert!(infer(&engine, &net, &bad, &rule, Stop::default()).unwrap_err().to_string().contains("no such state"));
    assert!(tree.infer(&engine, &bad).unwrap_err().to_string().contains("no such state"));
    let far = ClgEvidence { discrete: vec![("D".into(), "d7".into())], ..ClgEvidence::default() };
    assert!(tree.infer(&engine, &far).unwrap_err().to_string().contains("no state d7"));
    let mut broken = net.clone();
    broken.softmax[0].table[0].bias.pop();
    assert!(broken.validate().is_err());
}

#[test]
fn likelihood_weighting_handles_softmax_nodes() {
    use crate::pgm::infer::likelihood_weighting::likelihood_weighting_augmented;
    let net = small_augmented();
    let engine = crate::runtime::Engine::cpu();
    let evidence = ClgEvidence {
        continuous: vec![("Y".into(), 1.4)],
        discrete: vec![("S".into(), "s2".into())],
        ..ClgEvidence::default()
    };
    let lw = likelihood_weighting_augmented(&engine, &net, &evidence, 200_000, 5).unwrap();
    let (p_d0, moments, _, _) = small_augmented_by_grid(true);
    let se = (0.25 / lw.effective_samples).sqrt();
    assert!((lw.marginals[0][0] - p_d0).abs() < 5.0 * se, "{} vs {p_d0}", lw.marginals[0][0]);
    assert!((lw.mean[0] - moments[0]).abs() < 6.0 * (moments[1] / lw.effective_samples).sqrt());
    assert_eq!(lw.softmax_marginals[0], vec![0.0, 0.0, 1.0]);
    let free = ClgEvidence { continuous: vec![("Y".into(), 1.4)], ..ClgEvidence::default() };
    let lw = likelihood_weighting_augmented(&engine, &net, &free, 200_000, 6).unwrap();
    let (_, _, p_t0, p_s2) = small_augmented_by_grid(false);
    let se = (0.25 / lw.effective_samples).sqrt();
    assert!((lw.softmax_marginals[1][0] - p_t0).abs() < 5.0 * se, "{} vs {p_t0}", lw.softmax_marginals[1][0]);
    assert!((lw.softmax_marginals[0][2] - p_s2).abs() < 5.0 * se, "{} vs {p_s2}", lw.softmax_marginals[0][2]);
}

#[test]
fn augmented_json_round_trips_and_rejects_bad_softmax_nodes() {
    let net = crate::pgm::crop();
    let text = json::write_augmented(&net).unwrap();
    let back = json::parse_augmented(&text, "crop").unwrap();
    assert_eq!(back, net);
    let err = json::parse(&text, "crop.json").unwrap_err().to_string();
    assert!(err.contains("Buy is a softmax node"), "{err}");
    let small = small_augmented();
    assert_eq!(json::parse_augmented(&json::write_augmented(&small).unwrap(), "small").unwrap(), small);
    let bad = text.replace("\"bias\"", "\"biases\"");
    assert!(json::parse_augmented(&bad, "bad").unwrap_err().to_string().contains("unknown key"));
    let bad = text.replace("\"Price\": -1.5", "\"Crop\": -1.5");
    assert!(json::parse_augmented(&bad, "bad").is_err());
}

/// D -> A (linear); R = f_D(A) + noise and Q = exp(-R) + noise (nonlinear, Q a child of R).
fn nonlinear_net(f: [crate::pgm::NonlinearFn; 2]) -> crate::pgm::AugmentedClg {
    use crate::pgm::{NonlinearCpd, NonlinearFn, NonlinearNode};
    let discrete = BayesNet {
        name: "nl".into(),
        variables: vec![Variable { name: "D".into(), states: vec!["d0".into(), "d1".into()] }],
        cpts: vec![Cpt { child: 0, parents: vec![], table: vec![0.3, 0.7] }],
    };
    let a = ContinuousNode {
        name: "A".into(),
        discrete_parents: vec![0],
        continuous_parents: vec![],
        table: vec![
            LinearGaussian { intercept: 1.0, coefficients: vec![], variance: 0.5 },
            LinearGaussian { intercept: -0.5, coefficients: vec![], variance: 0.8 },
        ],
    };
    let [f0, f1] = f;
    let r = NonlinearNode {
        name: "R".into(),
        discrete_parents: vec![0],
        continuous_parents: vec![0],
        table: vec![NonlinearCpd { f: f0, variance: 0.04 }, NonlinearCpd { f: f1, variance: 0.09 }],
    };
    let exp = crate::pgm::Expr::parse("exp(-R)", &["R".to_string()]).unwrap();
    let q = NonlinearNode {
        name: "Q".into(),
        discrete_parents: vec![],
        continuous_parents: vec![1],
        table: vec![NonlinearCpd { f: NonlinearFn::Expression(exp), variance: 0.01 }],
    };
    crate::pgm::AugmentedClg {
        clg: ClgNet { name: "nl".into(), discrete, continuous: vec![a] },
        softmax: Vec::new(),
        nonlinear: vec![r, q],
    }
}

/// `clg` with R of [`nonlinear_net`]'s linear case (`2 A - 1`, `-A + 0.5`) as a CLG node.
fn with_linear_r(clg: &ClgNet) -> ClgNet {
    let mut clg = clg.clone();
    clg.continuous.push(ContinuousNode {
        name: "R".into(),
        discrete_parents: vec![0],
        continuous_parents: vec![0],
        table: vec![
            LinearGaussian { intercept: -1.0, coefficients: vec![2.0], variance: 0.04 },
            LinearGaussian { intercept: 0.5, coefficients: vec![-1.0], variance: 0.09 },
        ],
    });
    clg
}

/// The prior mean and variance of a variable of [`nonlinear_net`]'s A mixture by a Riemann
/// sum, with R's CPDs `sqrt(A^2 + 1)` (D = d0) and `sin(2 A)` (d1): `moments(a, f(a), noise)`
/// gives the variable's first and second moments given A = a.
fn nonlinear_prior_by_grid(moments: impl Fn(f64, f64, f64) -> (f64, f64)) -> (f64, f64) {
    let normal =
        |x: f64, m: f64, v: f64| (-(x - m).powi(2) / (2.0 * v)).exp() / (2.0 * std::f64::consts::PI * v).sqrt();
    let (h, grid): (f64, Vec<f64>) = (0.001, (0..20_000).map(|i| -10.0 + 0.001 * (i as f64 + 0.5)).collect());
    let (mut m1, mut m2) = (0.0, 0.0);
    for (p, m, v, f, noise) in [
        (0.3, 1.0, 0.5, Box::new(|x: f64| (x * x + 1.0).sqrt()) as Box<dyn Fn(f64) -> f64>, 0.04),
        (0.7, -0.5, 0.8, Box::new(|x: f64| (2.0 * x).sin()), 0.09),
    ] {
        for &x in &grid {
            let w = p * normal(x, m, v) * h;
            let (first, second) = moments(x, f(x), noise);
            m1 += w * first;
            m2 += w * second;
        }
    }
    (m1, m2 - m1 * m1)
}

#[test]
fn nonlinear_cpds_get_exact_moments_and_linear_ones_exact_posteriors() {
    use crate::pgm::infer::augmented::infer;
    use crate::pgm::infer::enumerate::Stop;
    use crate::pgm::{Expr, NonlinearFn};
    use crate::quadrature::Rule;
    let engine = crate::runtime::Engine::cpu();
    let a = vec!["A".to_string()];
    let sqrt = NonlinearFn::Expression(Expr::parse("sqrt(A^2 + 1)", &a).unwrap());
    let closure = NonlinearFn::Closure(std::sync::Arc::new(|x: &[f64]| (2.0 * x[0]).sin()));
    let net = nonlinear_net([sqrt, closure]);
    net.validate().unwrap();
    // No evidence: the Gaussian of each family's joint has the exact first two moments, so the
    // mixture's mean and variance of R and Q are the exact ones, up to quadrature.
    let rule = Rule::GaussHermite { n: 40 };
    let post = infer(&engine, &net, &ClgEvidence::default(), &rule, Stop::default()).unwrap();
    let tree = crate::pgm::AugmentedJunctionTree::build(&net, &rule).unwrap();
    let in_tree = tree.infer(&engine, &ClgEvidence::default()).unwrap();
    let (er, var_r) = nonlinear_prior_by_grid(|_, f, noise| (f, f * f + noise));
    close(post.mean[1], er, 1e-8, "E[R]");
    close(post.variance[1], var_r, 1e-8, "Var R");
    close(in_tree.mean[1], er, 1e-8, "E[R] in the tree");
    close(in_tree.variance[1], var_r, 1e-8, "Var R in the tree");
    for x in 0..3 {
        close(in_tree.mean[x], post.mean[x], 1e-10, "tree = enumeration, mean");
        close(in_tree.variance[x], post.variance[x], 1e-10, "tree = enumeration, variance");
    }
    // Linearised, Q (a child of R alone) takes D as a discrete parent: R's prior depends on it.
    assert_eq!(tree.linearized().continuous[2].discrete_parents, vec![0]);
    // A linear f is no approximation: the posterior equals exact CLG inference.
    let lin = |t: &str| NonlinearFn::Expression(Expr::parse(t, &a).unwrap());
    let net = nonlinear_net([lin("2 * A - 1"), lin("-A + 0.5")]);
    let evidence = ClgEvidence { continuous: vec![("R".into(), 0.7)], ..ClgEvidence::default() };
    let post = infer(&engine, &net, &evidence, &Rule::Unscented3, Stop::default()).unwrap();
    let in_tree = crate::pgm::AugmentedJunctionTree::build(&net, &Rule::Unscented3).unwrap().infer(&engine, &evidence);
    let in_tree = in_tree.unwrap();
    let clg = with_linear_r(&net.clg);
    let exact = ClgJunctionTree::build(&clg).unwrap().infer(&evidence).unwrap();
    close(post.marginals[0][1], exact.marginals[0][1], 1e-9, "P(D = d1 | R)");
    close(post.mean[0], exact.mean[0], 1e-9, "E[A | R]");
    close(post.variance[0], exact.variance[0], 1e-9, "Var A | R");
    close(post.log_prob_evidence, exact.log_prob_evidence, 1e-9, "log p(R)");
    for (got, want) in [
        (in_tree.marginals[0][1], exact.marginals[0][1]),
        (in_tree.mean[0], exact.mean[0]),
        (in_tree.variance[0], exact.variance[0]),
        (in_tree.log_prob_evidence, exact.log_prob_evidence),
    ] {
        close(got, want, 1e-9, "the tree on a linear f");
    }
    // Bad input: a cycle through nonlinear nodes, a parent out of range, a bad variance.
    let mut bad = net.clone();
    bad.nonlinear[0].continuous_parents = vec![2];
    assert!(bad.validate().unwrap_err().to_string().contains("cycle"));
    bad.nonlinear[0].continuous_parents = vec![3];
    assert!(bad.validate().unwrap_err().to_string().contains("out of range"));
    let mut bad = net;
    bad.nonlinear[1].table[0].variance = -1.0;
    assert!(bad.validate().is_err());
}

#[test]
fn likelihood_weighting_samples_nonlinear_nodes() {
    use crate::pgm::infer::likelihood_weighting::likelihood_weighting_augmented;
    use crate::pgm::{Expr, NonlinearFn};
    let a = vec!["A".to_string()];
    let f = |t: &str| NonlinearFn::Expression(Expr::parse(t, &a).unwrap());
    let net = nonlinear_net([f("sqrt(A^2 + 1)"), f("sin(2 * A)")]);
    let engine = crate::runtime::Engine::cpu();
    let lw = likelihood_weighting_augmented(&engine, &net, &ClgEvidence::default(), 200_000, 3).unwrap();
    let exact = crate::pgm::infer::augmented::infer(
        &engine,
        &net,
        &ClgEvidence::default(),
        &crate::quadrature::Rule::GaussHermite { n: 40 },
        crate::pgm::infer::enumerate::Stop::default(),
    )
    .unwrap();
    // A and R have exact moments under the quadrature; Q = exp(-R) is computed from R's
    // Gaussian approximation (R itself is not Gaussian), so only close.
    for x in 0..2 {
        let tol = 6.0 * (exact.variance[x] / lw.effective_samples).sqrt();
        assert!((lw.mean[x] - exact.mean[x]).abs() < tol, "mean {x}: {} vs {}", lw.mean[x], exact.mean[x]);
    }
    let gap = (lw.mean[2] - exact.mean[2]).abs();
    assert!(gap > 6.0 * (exact.variance[2] / lw.effective_samples).sqrt() && gap < 0.1, "Q: gap {gap}");
}

#[test]
fn nonlinear_nodes_round_trip_through_json() {
    use crate::pgm::{Expr, NonlinearFn};
    let a = vec!["A".to_string()];
    let f = |t: &str| NonlinearFn::Expression(Expr::parse(t, &a).unwrap());
    let net = nonlinear_net([f("sqrt(A^2 + 1)"), f("sin(2 * A)")]);
    let text = json::write_augmented(&net).unwrap();
    assert_eq!(json::parse_augmented(&text, "nl").unwrap(), net);
    let bad = text.replace("sqrt(A^2 + 1)", "sqrt(B)");
    let err = json::parse_augmented(&bad, "nl.json").unwrap_err().to_string();
    assert!(err.contains("B at column 6 is not a parent"), "{err}");
    let closure = nonlinear_net([NonlinearFn::Closure(std::sync::Arc::new(|x: &[f64]| x[0])), f("A")]);
    assert!(json::write_augmented(&closure).unwrap_err().to_string().contains("closure"));
}

/// A random augmented network ([`crate::pgm::random_augmented`]: 4 binary discrete, 6 continuous
/// of which 2 observed, 2 observed softmax nodes) with a nonlinear node `N` over X0 and X1, an
/// observed softmax node over `N` and X3, and an unobserved one, `U`, over X4 and `N`.
fn random_augmented(seed: u64) -> (crate::pgm::AugmentedClg, ClgEvidence) {
    use crate::pgm::{Expr, NonlinearCpd, NonlinearFn, NonlinearNode, Softmax, SoftmaxNode};
    let spec = crate::pgm::RandomClg { discrete: 4, continuous: 6, states: 2, max_parents: 2, observed: 2 };
    let (mut net, mut evidence) = crate::pgm::random_augmented(&spec, 2, seed).unwrap();
    let names: Vec<String> = ["X0", "X1"].map(String::from).to_vec();
    let expr = |t: &str| NonlinearFn::Expression(Expr::parse(t, &names).unwrap());
    net.nonlinear.push(NonlinearNode {
        name: "N".into(),
        discrete_parents: vec![1],
        continuous_parents: vec![0, 1],
        table: vec![
            NonlinearCpd { f: expr("sin(X0) + 0.3 * X1^2"), variance: 0.2 },
            NonlinearCpd { f: expr("X0 - X1"), variance: 0.5 },
        ],
    });
    let row = |w: [f64; 4], b: [f64; 2]| Softmax { weights: w.to_vec(), bias: b.to_vec() };
    net.softmax.push(SoftmaxNode {
        name: "SN".into(),
        states: vec!["s0".into(), "s1".into()],
        discrete_parents: vec![2],
        continuous_parents: vec![6, 3],
        table: vec![row([0.4, -0.7, -0.2, 0.9], [0.1, 0.0]), row([-0.6, 0.3, 0.5, 0.2], [0.0, 0.3])],
    });
    evidence.discrete.push(("SN".into(), if seed.is_multiple_of(2) { "s0" } else { "s1" }.into()));
    net.softmax.push(SoftmaxNode {
        name: "U".into(),
        states: vec!["u0".into(), "u1".into()],
        discrete_parents: vec![],
        continuous_parents: vec![4, 6],
        table: vec![row([0.5, -0.5, -0.3, 0.8], [0.2, -0.1])],
    });
    (net, evidence)
}

#[test]
fn augmented_junction_tree_agrees_with_exhaustive_enumeration() {
    use crate::pgm::infer::enumerate::Stop;
    use crate::quadrature::Rule;
    let engine = crate::runtime::Engine::cpu();
    let rule = Rule::GaussHermite { n: 6 };
    for seed in 1..=6 {
        let (net, evidence) = random_augmented(seed);
        net.validate().unwrap();
        let tree = crate::pgm::AugmentedJunctionTree::build(&net, &rule).unwrap();
        // Each observed softmax node alone (exact up to quadrature in both), then all together
        // (tilted one after another in both).
        let mut cases: Vec<ClgEvidence> = evidence
            .discrete
            .iter()
            .map(|one| ClgEvidence { discrete: vec![one.clone()], ..evidence.clone() })
            .collect();
        assert_eq!(cases.len(), 3);
        cases.push(evidence.clone());
        // The softmax evidence matters: without it the marginals are others.
        let mut plain = evidence.clone();
        plain.discrete.retain(|(n, _)| !n.starts_with('S'));
        let (with, without) = (tree.infer(&engine, &evidence).unwrap(), tree.infer(&engine, &plain).unwrap());
        let pairs = with.marginals.iter().flatten().zip(without.marginals.iter().flatten());
        let moved = pairs.chain(with.mean.iter().zip(&without.mean)).map(|(a, b)| (a - b).abs());
        let moved = moved.fold(0.0, f64::max);
        assert!(moved > 1e-2, "seed {seed}: the softmax evidence moved the posterior by {moved} only");
        for case in &cases {
            let want = crate::pgm::infer::augmented::infer(&engine, &net, case, &rule, Stop::default()).unwrap();
            let got = tree.infer(&engine, case).unwrap();
            let what = |s: &str| format!("seed {seed}, evidence {:?}: {s}", case.discrete);
            assert!(want.exhausted && want.hypotheses == 16);
            close(got.log_prob_evidence, want.log_prob_evidence, 1e-9, &what("log P(e)"));
            for (g, w) in got.marginals.iter().flatten().zip(want.marginals.iter().flatten()) {
                close(*g, *w, 1e-9, &what("discrete marginal"));
            }
            for (g, w) in got.softmax_marginals.iter().flatten().zip(want.softmax_marginals.iter().flatten()) {
                close(*g, *w, 1e-9, &what("softmax marginal"));
            }
            for x in 0..net.continuous_len() {
                close(got.mean[x], want.mean[x], 1e-8, &what(&format!("mean of {}", net.continuous_name(x))));
                close(
                    got.variance[x],
                    want.variance[x],
                    1e-8,
                    &what(&format!("variance of {}", net.continuous_name(x))),
                );
            }
            let total: f64 = got.softmax_marginals[3].iter().sum();
            close(total, 1.0, 1e-12, &what("U's marginal sums to 1"));
        }
    }
}

/// [`nonlinear_net`] without Q and with a linear child of the nonlinear R:
/// `Y = 2 R - A + 1 + N(0, 0.25)` (continuous node 1; R is node 2 in the combined numbering).
fn linear_child_net(f: [crate::pgm::NonlinearFn; 2]) -> crate::pgm::AugmentedClg {
    let mut net = nonlinear_net(f);
    net.nonlinear.truncate(1);
    net.clg.continuous.push(ContinuousNode {
        name: "Y".into(),
        discrete_parents: vec![],
        continuous_parents: vec![0, 2],
        table: vec![LinearGaussian { intercept: 1.0, coefficients: vec![-1.0, 2.0], variance: 0.25 }],
    });
    net
}

#[test]
fn linear_children_of_nonlinear_nodes() {
    use crate::pgm::infer::enumerate::Stop;
    use crate::pgm::infer::likelihood_weighting::likelihood_weighting_augmented;
    use crate::pgm::{AugmentedJunctionTree, Expr, NonlinearFn};
    use crate::quadrature::Rule;
    let engine = crate::runtime::Engine::cpu();
    let a = vec!["A".to_string()];
    let expr = |t: &str| NonlinearFn::Expression(Expr::parse(t, &a).unwrap());
    let rule = Rule::GaussHermite { n: 40 };

    // A linear f is no approximation: exact CLG inference with R as a CLG node.
    let net = linear_child_net([expr("2 * A - 1"), expr("-A + 0.5")]);
    net.validate().unwrap();
    let clg = with_linear_r(&net.clg);
    let evidence = ClgEvidence { continuous: vec![("Y".into(), 0.3)], ..ClgEvidence::default() };
    let exact = ClgJunctionTree::build(&clg).unwrap().infer(&evidence).unwrap();
    let tree = AugmentedJunctionTree::build(&net, &rule).unwrap();
    let in_tree = tree.infer(&engine, &evidence).unwrap();
    let enumerated = crate::pgm::infer::augmented::infer(&engine, &net, &evidence, &rule, Stop::default()).unwrap();
    // Re-linearising a linear f under the posterior finds the same regression.
    let relinearized = tree.clone().relinearize(3).infer(&engine, &evidence).unwrap();
    for post in [&in_tree, &enumerated, &relinearized] {
        close(post.marginals[0][1], exact.marginals[0][1], 1e-9, "P(D = d1 | Y)");
        close(post.log_prob_evidence, exact.log_prob_evidence, 1e-9, "log p(Y)");
        for x in 0..3 {
            close(post.mean[x], exact.mean[x], 1e-9, "mean");
            close(post.variance[x], exact.variance[x], 1e-9, "variance");
        }
    }
    // Sampling draws R before Y: it converges to the same posterior.
    let lw = likelihood_weighting_augmented(&engine, &net, &evidence, 200_000, 8).unwrap();
    let se = (0.25 / lw.effective_samples).sqrt();
    assert!(
        (lw.marginals[0][1] - exact.marginals[0][1]).abs() < 5.0 * se,
        "LW {} vs {}",
        lw.marginals[0][1],
        exact.marginals[0][1]
    );
    let se = (exact.variance[2] / lw.effective_samples).sqrt();
    assert!((lw.mean[2] - exact.mean[2]).abs() < 6.0 * se, "LW E[R | Y] {} vs {}", lw.mean[2], exact.mean[2]);

    // A nonlinear f: the family's Gaussian has R's exact moments and so Y's, before evidence.
    let sqrt = expr("sqrt(A^2 + 1)");
    let closure = NonlinearFn::Closure(std::sync::Arc::new(|x: &[f64]| (2.0 * x[0]).sin()));
    let net = linear_child_net([sqrt, closure]);
    let tree = AugmentedJunctionTree::build(&net, &rule).unwrap();
    let prior = tree.infer(&engine, &ClgEvidence::default()).unwrap();
    let (ey, var_y) = nonlinear_prior_by_grid(|a, f, noise| {
        let given = 2.0 * f - a + 1.0;
        (given, given * given + 4.0 * noise + 0.25)
    });
    close(prior.mean[1], ey, 1e-8, "E[Y]");
    close(prior.variance[1], var_y, 1e-8, "Var Y");
    // Given Y, the tree and the enumeration run the same approximation.
    let post = tree.infer(&engine, &evidence).unwrap();
    let enumerated = crate::pgm::infer::augmented::infer(&engine, &net, &evidence, &rule, Stop::default()).unwrap();
    close(post.marginals[0][1], enumerated.marginals[0][1], 1e-10, "P(D = d1 | Y)");
    for x in 0..3 {
        close(post.mean[x], enumerated.mean[x], 1e-10, "mean given Y");
        close(post.variance[x], enumerated.variance[x], 1e-10, "variance given Y");
    }
    // The file format carries the linear child of a nonlinear node.
    let net = linear_child_net([expr("sqrt(A^2 + 1)"), expr("sin(2 * A)")]);
    let text = json::write_augmented(&net).unwrap();
    assert_eq!(json::parse_augmented(&text, "child").unwrap(), net);
    assert!(json::parse(&text, "child").is_err(), "the CLG reader refuses a file with nonlinear nodes");
}

#[test]
fn forward_samples_follow_the_exact_prior() {
    use crate::pgm::infer::likelihood_weighting::forward_samples;
    use crate::pgm::model::augmented::AugmentedClg;
    let engine = crate::runtime::Engine::cpu();
    let n = 40_000;
    for seed in 1..=10 {
        let (net, _) = random_case(seed);
        let exact = ClgJunctionTree::build(&net).unwrap().infer(&ClgEvidence::default()).unwrap();
        let aug = AugmentedClg { clg: net.clone(), softmax: Vec::new(), nonlinear: Vec::new() };
        let draws = forward_samples(&engine, &aug, n, seed).unwrap();
        assert_eq!(draws.len(), n);
        let tol = 5.0 * (0.25 / n as f64).sqrt();
        for (v, want) in exact.marginals.iter().enumerate() {
            for (s, w) in want.iter().enumerate() {
                let got = draws.iter().filter(|d| d.discrete[v] == s).count() as f64 / n as f64;
                assert!((got - w).abs() < tol, "seed {seed}: P(D{v} = {s}) sampled {got} vs exact {w}");
            }
        }
        for x in 0..net.continuous.len() {
            let mean = draws.iter().map(|d| d.continuous[x]).sum::<f64>() / n as f64;
            let sd = exact.variance[x].sqrt();
            assert!((mean - exact.mean[x]).abs() < 6.0 * sd / (n as f64).sqrt() + 1e-9, "seed {seed}: X{x}");
            let var = draws.iter().map(|d| (d.continuous[x] - mean).powi(2)).sum::<f64>() / n as f64;
            assert!((var - exact.variance[x]).abs() < 0.1 * exact.variance[x] + 1e-9, "seed {seed}: var X{x}");
        }
    }
    let mut bad = crate::pgm::crop();
    bad.softmax[0].table[0].bias.pop();
    assert!(forward_samples(&engine, &bad, 10, 1).is_err());
}
