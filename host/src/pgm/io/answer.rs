//! An inference [`Answer`] as JSON, by the model's names: the shape `bel infer` prints and the
//! Python module returns. `log_prob_evidence`; `marginals` as `{variable: {state: p}}` for the
//! discrete variables; for a CLG or augmented network `continuous` as `{name: {mean,
//! variance}}` (an augmented network's nonlinear nodes included) and an augmented network's
//! `softmax` nodes as marginals; and what an approximate method adds ([`how`]). [`csv`] is the
//! same answer as `variable,state,probability` rows.

use serde_json::{Map, Value, json};

use crate::pgm::infer::query::{Answer, How, Method};
use crate::pgm::model::Model;
use crate::pgm::model::network::BayesNet;

/// `{variable: {state: p}}` in the network's order.
pub fn marginals(net: &BayesNet, marginals: &[Vec<f64>]) -> Value {
    let mut m = Map::new();
    for (var, p) in net.variables.iter().zip(marginals) {
        let states: Map<String, Value> = var.states.iter().zip(p).map(|(s, &p)| (s.clone(), json!(p))).collect();
        m.insert(var.name.clone(), Value::Object(states));
    }
    Value::Object(m)
}

/// `log_prob_evidence` and the discrete marginals.
pub fn discrete(net: &BayesNet, log_prob_evidence: f64, p: &[Vec<f64>]) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("log_prob_evidence".into(), json!(log_prob_evidence));
    m.insert("marginals".into(), marginals(net, p));
    m
}

fn moments<'a>(names: impl Iterator<Item = &'a str>, answer: &Answer) -> Value {
    let m: Map<String, Value> = names
        .enumerate()
        .map(|(j, name)| (name.to_string(), json!({"mean": answer.mean[j], "variance": answer.variance[j]})))
        .collect();
    Value::Object(m)
}

/// What an approximate method adds: the enumeration's hypotheses, remaining prior mass and
/// bound, or likelihood weighting's samples and effective sample size.
pub fn how(how: &How, method: Method) -> Map<String, Value> {
    let mut extra = Map::new();
    match (how, method) {
        (How::Enumerated { hypotheses, exhausted, remaining_prior, posterior_bound }, Method::Enumerate(k)) => {
            extra.insert("method".into(), json!(format!("enumerate:{k}")));
            extra.insert("hypotheses".into(), json!(hypotheses));
            extra.insert("remaining_prior".into(), json!(remaining_prior));
            extra.insert("posterior_bound".into(), json!(posterior_bound));
            extra.insert("exhausted".into(), json!(exhausted));
        }
        (How::Sampled { samples, effective_samples }, Method::LikelihoodWeighting(n)) => {
            extra.insert("method".into(), json!(format!("lw:{n}")));
            extra.insert("samples".into(), json!(samples));
            extra.insert("effective_samples".into(), json!(effective_samples));
        }
        _ => {}
    }
    extra
}

/// The whole answer of `method` on `model`. A UAI model's variables and states are named by
/// their indices.
pub fn answer(model: &Model, method: Method, answer: &Answer) -> Map<String, Value> {
    let mut m = match model {
        Model::Discrete(net) => discrete(net, answer.log_prob_evidence, &answer.marginals),
        Model::Markov(net) => discrete(&net.index_names(), answer.log_prob_evidence, &answer.marginals),
        Model::Clg(net) => {
            let mut m = discrete(&net.discrete, answer.log_prob_evidence, &answer.marginals);
            m.insert("continuous".into(), moments(net.continuous.iter().map(|c| c.name.as_str()), answer));
            m
        }
        Model::Augmented(net) => {
            let mut m = discrete(&net.clg.discrete, answer.log_prob_evidence, &answer.marginals);
            m.insert("continuous".into(), moments((0..net.continuous_len()).map(|j| net.continuous_name(j)), answer));
            let nodes: Map<String, Value> = net
                .softmax
                .iter()
                .zip(&answer.softmax_marginals)
                .map(|(node, p)| {
                    let states: Map<String, Value> =
                        node.states.iter().zip(p).map(|(s, p)| (s.clone(), json!(p))).collect();
                    (node.name.clone(), Value::Object(states))
                })
                .collect();
            m.insert("softmax".into(), Value::Object(nodes));
            m
        }
    };
    m.extend(how(&answer.how, method));
    m
}

/// A JSON number as Rust prints the f64 (`0`, not `0.0`), as the CSV always had it.
fn number(v: &Value) -> String {
    v.as_f64().map_or_else(|| v.to_string(), |x| x.to_string())
}

/// The CSV form of an answer's JSON ([`answer`]): a `variable,state,probability` row per state of every
/// discrete and softmax node, and `name,mean,x` and `name,variance,y` rows per continuous and
/// nonlinear one. Made from the JSON so that the two formats always name the same nodes.
pub fn csv(m: &Map<String, Value>) -> String {
    let mut out = String::from("variable,state,probability\n");
    for key in ["marginals", "softmax"] {
        for (var, states) in m.get(key).and_then(Value::as_object).into_iter().flatten() {
            for (s, p) in states.as_object().into_iter().flatten() {
                out.push_str(&format!("{var},{s},{}\n", number(p)));
            }
        }
    }
    for (var, moments) in m.get("continuous").and_then(Value::as_object).into_iter().flatten() {
        for key in ["mean", "variance"] {
            out.push_str(&format!("{var},{key},{}\n", number(&moments[key])));
        }
    }
    out
}
