//! CLG networks as JSON: bel's own format (read and written) and pgmpy's hybrid JSON (read).
//! [`parse`] tells them apart by content: pgmpy's files have a top-level `cpds` object.
//!
//! # bel's CLG JSON format
//!
//! ```json
//! {
//!  "name": "waste_incinerator",
//!  "description": "optional, ignored by the reader",
//!  "discrete": {
//!   "B": { "label": "optional", "states": ["stable", "unstable"], "parents": [], "cpt": [0.85, 0.15] },
//!   "F": { "states": ["intact", "defect"], "parents": ["B"], "cpt": [0.9, 0.1, 0.3, 0.7] }
//!  },
//!  "continuous": {
//!   "E": {
//!    "label": "optional",
//!    "discrete_parents": ["F"],
//!    "continuous_parents": [],
//!    "table": [
//!     { "given": { "F": "intact" }, "intercept": -3.9, "coefficients": {}, "variance": 2e-05 },
//!     { "given": { "F": "defect" }, "intercept": -0.4, "coefficients": {}, "variance": 1e-04 }
//!    ]
//!   },
//!   "D": {
//!    "discrete_parents": [], "continuous_parents": ["E"],
//!    "table": [ { "given": {}, "intercept": 6.5, "coefficients": { "E": 1.0 }, "variance": 0.03 } ]
//!   }
//!  },
//!  "reference": { "ignored": "by the reader; test data may keep expected answers here" }
//! }
//! ```
//!
//! - Variables are named by their keys; names are unique across `discrete` and `continuous`,
//!   and the variables' order is the order of the keys in the file. Either map may be missing
//!   or empty: with no continuous nodes the file is a discrete Bayesian network
//!   ([`bayes_net_from_json`], [`bayes_net_to_json`]).
//! - A discrete node has `states` (at least one, distinct), `parents` (discrete nodes only) and
//!   `cpt`, a flat list of probabilities over `(parents.., node)` row-major with the **first
//!   parent slowest and the node's own state fastest**, so every run of `len(states)` numbers is
//!   one distribution (each must sum to 1 within 1e-6).
//! - A continuous node has `discrete_parents`, `continuous_parents` and a `table` with one entry
//!   per joint state of its discrete parents, in any order, each naming that state in `given`
//!   (exactly the discrete parents). `X | given, parents ~ N(intercept + Σ coefficients[p] · p,
//!   variance)`: `coefficients` names each continuous parent exactly once, and `variance` is a
//!   **variance**, not a standard deviation; it must be finite and `>= 0` (0 is a deterministic
//!   node). The continuous graph must be acyclic.
//! - An optional top-level `softmax` map holds discrete nodes with continuous parents (an
//!   augmented CLG network, read by [`parse_augmented`]): each has `states`,
//!   `discrete_parents`, `continuous_parents` and a `table` with one entry per joint state of
//!   its discrete parents (named in `given`, as above), each with `weights` (per state, a map
//!   from each continuous parent to its weight) and `bias` (per state a number):
//!   `P(node = k | x) = exp(w_k · x + b_k) / Σ_j exp(w_j · x + b_j)`. A softmax node has no
//!   children. [`parse`] refuses a file with softmax nodes, which exact CLG inference cannot
//!   take.
//!
//!   ```json
//!   "softmax": {
//!    "Buy": {
//!     "states": ["no", "yes"], "discrete_parents": [], "continuous_parents": ["Price"],
//!     "table": [ { "given": {}, "weights": { "no": { "Price": 0 }, "yes": { "Price": -1.5 } },
//!                  "bias": { "no": 0, "yes": 9 } } ]
//!    }
//!   }
//!   ```
//! - An optional top-level `nonlinear` map holds continuous nodes with a nonlinear CPD
//!   `x = f(parents) + N(0, variance)`: `discrete_parents`, `continuous_parents` (continuous
//!   or other nonlinear nodes) and a `table` with one entry per joint state of the discrete
//!   parents (`given`), each with `f`, an expression over the continuous parents' names (the
//!   language of [`crate::pgm::model::expression`]), and `variance`. Continuous, nonlinear and softmax
//!   nodes may all name nonlinear nodes as parents; the graph of continuous nodes, nonlinear
//!   ones included, must be acyclic.
//!
//!   ```json
//!   "nonlinear": {
//!    "Range": { "discrete_parents": [], "continuous_parents": ["X", "Y"],
//!               "table": [ { "given": {}, "f": "sqrt(X^2 + Y^2)", "variance": 0.01 } ] }
//!   }
//!   ```
//! - `label` (on nodes), `description`, `type` and `reference` (top level) are ignored; any other
//!   key is an error, so that a misspelt key does not pass unnoticed.
//!
//! The writer emits the same shape, table entries with the first discrete parent slowest and
//! numbers in shortest round-trip form, so writing and reading back gives an equal network.
//!
//! # pgmpy's hybrid JSON
//!
//! `{"name", "type": "hybrid", "nodes": [...], "arcs": [...], "cpds": {...}}`, where each cpd
//! has a `type`:
//! - `discrete`: `levels`, `parents` (a string or a list) and `cpt`, a map from state to
//!   probability for a root, else from `"P1=s1, P2=s2"` to such a map. The files round
//!   probabilities to 4 decimals, so a row within [`PGMPY_ROUNDING`] of 1 is rescaled to sum
//!   to 1.
//! - `cgnode`: `parents`, with `dparents` and `gparents` 1-based positions in it (a number or a
//!   list), `dlevels` (states of each discrete parent), `coefficients` (`"(Intercept)"` and one
//!   per continuous parent, each a map from configuration index `"0".."n-1"` to value) and `sd`
//!   (a **standard deviation** per configuration). Configurations are indexed with the **first
//!   discrete parent fastest** (R's order): healthcare's `D | A, H` is 0 with sd 0 at indices
//!   0..2, which is `H = none` only under that order.
//! - `gaussian`: continuous parents only, `coefficients` a map from `"(Intercept)"` and each
//!   parent to a number, and `variance` (taken as a variance, as the key says).

use crate::pgm::model::factor::decode;
use std::path::Path;

use std::collections::HashMap;

use serde_json::{Map, Value, json};

use crate::pgm::model::augmented::{AugmentedClg, NonlinearCpd, NonlinearFn, NonlinearNode, Softmax, SoftmaxNode};
use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian, joint_states};
use crate::pgm::model::expression::Expr;
use crate::pgm::model::network::{BayesNet, Cpt, Variable};
use crate::runtime::{Result, invalid};

/// Reads a CLG network from a JSON file in either dialect; errors name the file.
pub fn read(path: &Path) -> Result<ClgNet> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses a CLG network from JSON text in either dialect; `source` names it in errors, and a
/// syntax error also gives serde_json's line and column. A file with softmax or nonlinear
/// nodes is refused ([`parse_augmented`] reads it).
pub fn parse(text: &str, source: &str) -> Result<ClgNet> {
    let net = parse_augmented(text, source)?;
    if let Some(s) = net.softmax.first() {
        return Err(invalid(format!(
            "{source}: {} is a softmax node (a discrete child of continuous parents), which exact CLG inference \
             cannot take: read the file as an augmented network",
            s.name
        )));
    }
    if let Some(n) = net.nonlinear.first() {
        return Err(invalid(format!(
            "{source}: {} is a nonlinear node, which exact CLG inference cannot take: read the file as an \
             augmented network",
            n.name
        )));
    }
    Ok(net.clg)
}

/// Parses a CLG network with optional softmax nodes (bel's dialect; pgmpy's has none).
pub fn parse_augmented(text: &str, source: &str) -> Result<AugmentedClg> {
    let value: Value = serde_json::from_str(text).map_err(|e| invalid(format!("{source}: malformed JSON: {e}")))?;
    let top = value.as_object().ok_or_else(|| invalid(format!("{source}: the top level is not a JSON object")))?;
    let net = if top.contains_key("cpds") {
        AugmentedClg {
            clg: parse_pgmpy(top).map_err(|e| invalid(format!("{source}: {e}")))?,
            softmax: Vec::new(),
            nonlinear: Vec::new(),
        }
    } else {
        // Continuous nodes may name nonlinear ones as parents: `nc + i` is the i-th of the map.
        let nonlinear_names: Vec<String> =
            top.get("nonlinear").and_then(Value::as_object).map(|m| m.keys().cloned().collect()).unwrap_or_default();
        let clg = parse_bel(top, &nonlinear_names).map_err(|e| invalid(format!("{source}: {e}")))?;
        let mut net = AugmentedClg { clg, softmax: Vec::new(), nonlinear: Vec::new() };
        if let Some(v) = top.get("nonlinear") {
            net.nonlinear =
                parse_nonlinear(v, &net.clg, &nonlinear_names).map_err(|e| invalid(format!("{source}: {e}")))?;
        }
        if let Some(v) = top.get("softmax") {
            net.softmax = parse_softmax(v, &net).map_err(|e| invalid(format!("{source}: {e}")))?;
        }
        net
    };
    net.validate().map_err(|e| invalid(format!("{source}: {}", e.detail())))?;
    Ok(net)
}

/// [`parse_augmented`] of a file.
pub fn read_augmented(path: &Path) -> Result<AugmentedClg> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse_augmented(&text, &path.display().to_string())
}

/// A discrete network from bel's JSON format; errors if the file has continuous nodes.
pub fn bayes_net_from_json(text: &str, source: &str) -> Result<BayesNet> {
    let net = parse(text, source)?;
    if let Some(c) = net.continuous.first() {
        return Err(invalid(format!("{source}: {} is continuous, so this is not a discrete network", c.name)));
    }
    Ok(net.discrete)
}

/// A discrete network in bel's JSON format (a CLG network without continuous nodes).
pub fn bayes_net_to_json(net: &BayesNet) -> Result<String> {
    write(&ClgNet { name: net.name.clone(), discrete: net.clone(), continuous: Vec::new() })
}

/// The network in bel's format (see the module documentation). Errors on a network that fails
/// [`ClgNet::validate`].
pub fn write(net: &ClgNet) -> Result<String> {
    write_augmented(&AugmentedClg { clg: net.clone(), softmax: Vec::new(), nonlinear: Vec::new() })
}

/// The `given` object of table row `row` of a node with these discrete parents.
fn given_json(dparents: &[&Variable], row: usize) -> Map<String, Value> {
    let cards: Vec<usize> = dparents.iter().map(|v| v.states.len()).collect();
    dparents.iter().zip(decode(row, &cards)).map(|(v, s)| (v.name.clone(), json!(v.states[s]))).collect()
}

/// An augmented network in bel's format; without softmax nodes the `softmax` key is left out.
pub fn write_augmented(aug: &AugmentedClg) -> Result<String> {
    aug.validate()?;
    let net = &aug.clg;
    let vars = &net.discrete.variables;
    let mut discrete = Map::new();
    for (v, cpt) in vars.iter().zip(&net.discrete.cpts) {
        let parents: Vec<&str> = cpt.parents.iter().map(|&p| vars[p].name.as_str()).collect();
        discrete.insert(v.name.clone(), json!({ "states": v.states, "parents": parents, "cpt": cpt.table }));
    }
    let mut continuous = Map::new();
    for node in &net.continuous {
        let dparents: Vec<&Variable> = node.discrete_parents.iter().map(|&d| &vars[d]).collect();
        let cparents: Vec<&str> = node.continuous_parents.iter().map(|&p| aug.continuous_name(p)).collect();
        let table: Vec<Value> = node
            .table
            .iter()
            .enumerate()
            .map(|(i, lg)| {
                let given = given_json(&dparents, i);
                let mut coefficients = Map::new();
                for (p, b) in cparents.iter().zip(&lg.coefficients) {
                    coefficients.insert(p.to_string(), json!(b));
                }
                json!({ "given": given, "intercept": lg.intercept, "coefficients": coefficients, "variance": lg.variance })
            })
            .collect();
        let dnames: Vec<&str> = dparents.iter().map(|v| v.name.as_str()).collect();
        continuous.insert(
            node.name.clone(),
            json!({ "discrete_parents": dnames, "continuous_parents": cparents, "table": table }),
        );
    }
    let mut doc = json!({ "name": net.name, "discrete": discrete, "continuous": continuous });
    if !aug.softmax.is_empty() {
        let mut softmax = Map::new();
        for node in &aug.softmax {
            let dparents: Vec<&Variable> = node.discrete_parents.iter().map(|&d| &vars[d]).collect();
            let cparents: Vec<&str> = node.continuous_parents.iter().map(|&p| aug.continuous_name(p)).collect();
            let p = cparents.len();
            let table: Vec<Value> = node
                .table
                .iter()
                .enumerate()
                .map(|(i, cpd)| {
                    let weights: Map<String, Value> = node
                        .states
                        .iter()
                        .enumerate()
                        .map(|(k, st)| {
                            let w: Map<String, Value> = cparents
                                .iter()
                                .enumerate()
                                .map(|(j, c)| (c.to_string(), json!(cpd.weights[k * p + j])))
                                .collect();
                            (st.clone(), Value::Object(w))
                        })
                        .collect();
                    let bias: Map<String, Value> =
                        node.states.iter().zip(&cpd.bias).map(|(st, b)| (st.clone(), json!(b))).collect();
                    json!({ "given": given_json(&dparents, i), "weights": weights, "bias": bias })
                })
                .collect();
            let dnames: Vec<&str> = dparents.iter().map(|v| v.name.as_str()).collect();
            softmax.insert(
                node.name.clone(),
                json!({ "states": node.states, "discrete_parents": dnames, "continuous_parents": cparents, "table": table }),
            );
        }
        doc["softmax"] = Value::Object(softmax);
    }
    if !aug.nonlinear.is_empty() {
        let mut nonlinear = Map::new();
        for node in &aug.nonlinear {
            let dparents: Vec<&Variable> = node.discrete_parents.iter().map(|&d| &vars[d]).collect();
            let cparents: Vec<&str> = node.continuous_parents.iter().map(|&p| aug.continuous_name(p)).collect();
            let table = node
                .table
                .iter()
                .enumerate()
                .map(|(i, cpd)| match &cpd.f {
                    NonlinearFn::Expression(e) => {
                        Ok(json!({ "given": given_json(&dparents, i), "f": e.text(), "variance": cpd.variance }))
                    }
                    NonlinearFn::Closure(_) => {
                        Err(invalid(format!("nonlinear node {}: a closure CPD cannot be written as JSON", node.name)))
                    }
                })
                .collect::<Result<Vec<Value>>>()?;
            let dnames: Vec<&str> = dparents.iter().map(|v| v.name.as_str()).collect();
            nonlinear.insert(
                node.name.clone(),
                json!({ "discrete_parents": dnames, "continuous_parents": cparents, "table": table }),
            );
        }
        doc["nonlinear"] = Value::Object(nonlinear);
    }
    serde_json::to_string_pretty(&doc).map_err(|e| invalid(format!("writing JSON: {e}")))
}

/// How far from 1 a pgmpy CPT row may sum and still be rescaled to 1.
pub const PGMPY_ROUNDING: f64 = 1e-3;

type Plain<T> = std::result::Result<T, String>;

fn object<'a>(v: &'a Value, what: &str) -> Plain<&'a Map<String, Value>> {
    v.as_object().ok_or_else(|| format!("{what} is not a JSON object"))
}

fn number(v: Option<&Value>, what: &str) -> Plain<f64> {
    match v {
        Some(x) => x.as_f64().ok_or_else(|| format!("{what} is not a number: {x}")),
        None => Err(format!("{what} is missing")),
    }
}

fn strings(v: Option<&Value>, what: &str) -> Plain<Vec<String>> {
    match v {
        None | Some(Value::Null) => Ok(Vec::new()),
        Some(Value::String(s)) => Ok(vec![s.clone()]),
        Some(Value::Array(items)) => items
            .iter()
            .map(|x| x.as_str().map(str::to_string).ok_or_else(|| format!("{what}: {x} is not a string")))
            .collect(),
        Some(x) => Err(format!("{what} is not a list of strings: {x}")),
    }
}

fn check_keys(map: &Map<String, Value>, allowed: &[&str], what: &str) -> Plain<()> {
    match map.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(k) => Err(format!("{what}: unknown key {k:?} (expected one of {})", allowed.join(", "))),
        None => Ok(()),
    }
}

/// The table row an entry's `given` names (the discrete parents `dps`, indices `parents`).
fn given_index(
    entry: &Map<String, Value>,
    dps: &[String],
    parents: &[usize],
    discrete: &BayesNet,
    what: &str,
) -> Plain<usize> {
    let empty = Map::new();
    let given = match entry.get("given") {
        None => &empty,
        Some(g) => object(g, &format!("{what}: given"))?,
    };
    if let Some(k) = given.keys().find(|k| !dps.contains(k)) {
        return Err(format!("{what}: given names {k}, which is not a discrete parent"));
    }
    let mut index = 0;
    for (&d, p) in parents.iter().zip(dps) {
        let var = &discrete.variables[d];
        let state =
            given.get(p).and_then(Value::as_str).ok_or_else(|| format!("{what}: given lacks a state of {p}"))?;
        let s = var
            .state_index(state)
            .ok_or_else(|| format!("{what}: {p} has no state {state} (states: {})", var.states.join(", ")))?;
        index = index * var.states.len() + s;
    }
    Ok(index)
}

/// A node's discrete parents (indices) and its `table`, one CPD per joint state of them, each
/// entry (with `given` and `keys`) parsed by `cpd`; errors on a missing, repeated or
/// misshapen entry, naming the node and the entry.
fn parse_rows<T: Clone>(
    node: &Map<String, Value>,
    clg: &ClgNet,
    what: &str,
    keys: &[&str],
    mut cpd: impl FnMut(&Map<String, Value>, &str) -> Plain<T>,
) -> Plain<(Vec<usize>, Vec<T>)> {
    let dps = strings(node.get("discrete_parents"), &format!("{what}: discrete_parents"))?;
    let discrete_parents = dps
        .iter()
        .map(|p| clg.discrete_index(p).ok_or_else(|| format!("{what}: unknown discrete parent {p}")))
        .collect::<Plain<Vec<_>>>()?;
    let cards = discrete_parents.iter().map(|&d| clg.discrete.variables[d].states.len());
    let rows = joint_states(cards).ok_or(format!("{what}: its discrete parents have too many joint states"))?;
    let entries = match node.get("table") {
        Some(Value::Array(xs)) if xs.len() == rows => xs,
        Some(Value::Array(xs)) => return Err(format!("{what}: table has {} entries, expected {rows}", xs.len())),
        Some(x) => return Err(format!("{what}: table is not a list: {x}")),
        None => return Err(format!("{what}: table is missing")),
    };
    let allowed: Vec<&str> = ["given"].iter().chain(keys).copied().collect();
    let mut table: Vec<Option<T>> = vec![None; rows];
    for (r, entry) in entries.iter().enumerate() {
        let what = format!("{what}, table entry {r}");
        let entry = object(entry, &what)?;
        check_keys(entry, &allowed, &what)?;
        let index = given_index(entry, &dps, &discrete_parents, &clg.discrete, &what)?;
        if table[index].replace(cpd(entry, &what)?).is_some() {
            return Err(format!("{what}: a second entry for the same given states"));
        }
    }
    let table = table.into_iter().collect::<Option<Vec<_>>>().ok_or(format!("{what}: a given state is missing"))?;
    Ok((discrete_parents, table))
}

/// The `nonlinear` map of bel's format (whose keys are `names`), over an already parsed CLG
/// part.
fn parse_nonlinear(v: &Value, clg: &ClgNet, names: &[String]) -> Plain<Vec<NonlinearNode>> {
    let mut out: Vec<NonlinearNode> = Vec::new();
    for (name, node) in object(v, "nonlinear")? {
        let what = format!("nonlinear node {name}");
        let node = object(node, &what)?;
        check_keys(node, &["label", "discrete_parents", "continuous_parents", "table"], &what)?;
        let cps = strings(node.get("continuous_parents"), &format!("{what}: continuous_parents"))?;
        let nc = clg.continuous.len();
        let continuous_parents = cps
            .iter()
            .map(|p| {
                clg.continuous_index(p)
                    .or_else(|| names.iter().position(|n| n == p).map(|i| nc + i))
                    .ok_or_else(|| format!("{what}: unknown continuous parent {p}"))
            })
            .collect::<Plain<Vec<_>>>()?;
        let (discrete_parents, table) = parse_rows(node, clg, &what, &["f", "variance"], |entry, what| {
            let text = entry.get("f").and_then(Value::as_str).ok_or(format!("{what}: f is missing or not a string"))?;
            let f = Expr::parse(text, &cps).map_err(|e| format!("{what}: {}", e.detail()))?;
            let variance = number(entry.get("variance"), &format!("{what}: variance"))?;
            Ok(NonlinearCpd { f: NonlinearFn::Expression(f), variance })
        })?;
        out.push(NonlinearNode { name: name.clone(), discrete_parents, continuous_parents, table });
    }
    Ok(out)
}

/// The `softmax` map of bel's format, over an already parsed CLG part and nonlinear nodes.
fn parse_softmax(v: &Value, net: &AugmentedClg) -> Plain<Vec<SoftmaxNode>> {
    let clg = &net.clg;
    let mut out = Vec::new();
    for (name, node) in object(v, "softmax")? {
        let what = format!("softmax node {name}");
        let node = object(node, &what)?;
        check_keys(node, &["label", "states", "discrete_parents", "continuous_parents", "table"], &what)?;
        let states = strings(node.get("states"), &format!("{what}: states"))?;
        let cps = strings(node.get("continuous_parents"), &format!("{what}: continuous_parents"))?;
        let continuous_parents = cps
            .iter()
            .map(|p| net.continuous_index(p).ok_or_else(|| format!("{what}: unknown continuous parent {p}")))
            .collect::<Plain<Vec<_>>>()?;
        let (discrete_parents, table) = parse_rows(node, clg, &what, &["weights", "bias"], |entry, what| {
            let weights_of = object(entry.get("weights").unwrap_or(&Value::Null), &format!("{what}: weights"))?;
            let bias_of = object(entry.get("bias").unwrap_or(&Value::Null), &format!("{what}: bias"))?;
            if let Some(k) = weights_of.keys().chain(bias_of.keys()).find(|k| !states.contains(k)) {
                return Err(format!("{what}: {k} is not a state of {name}"));
            }
            let mut weights = Vec::with_capacity(states.len() * cps.len());
            let mut bias = Vec::with_capacity(states.len());
            for st in &states {
                let w = object(weights_of.get(st).unwrap_or(&Value::Null), &format!("{what}: the weights of {st}"))?;
                if let Some(k) = w.keys().find(|k| !cps.contains(k)) {
                    return Err(format!("{what}: a weight for {k}, which is not a continuous parent"));
                }
                for p in &cps {
                    weights.push(number(w.get(p), &format!("{what}: the weight of {p} for {st}"))?);
                }
                bias.push(number(bias_of.get(st), &format!("{what}: the bias of {st}"))?);
            }
            Ok(Softmax { weights, bias })
        })?;
        out.push(SoftmaxNode { name: name.clone(), states, discrete_parents, continuous_parents, table });
    }
    Ok(out)
}

/// The CLG part of bel's format; continuous parents may also be the nonlinear nodes
/// `nonlinear` (numbered after the continuous nodes).
fn parse_bel(top: &Map<String, Value>, nonlinear: &[String]) -> Plain<ClgNet> {
    check_keys(
        top,
        &["name", "description", "type", "discrete", "continuous", "nonlinear", "softmax", "reference"],
        "top level",
    )?;
    let name = match top.get("name") {
        None => String::new(),
        Some(v) => v.as_str().ok_or("name is not a string")?.to_string(),
    };
    let empty = Map::new();
    let dmap = match top.get("discrete") {
        None => &empty,
        Some(v) => object(v, "discrete")?,
    };
    let cmap = match top.get("continuous") {
        None => &empty,
        Some(v) => object(v, "continuous")?,
    };
    // Names to positions, the first of a name (the maps' keys are unique, so only the lists'
    // order matters).
    let positions = |names: &mut dyn Iterator<Item = &'_ str>| -> HashMap<String, usize> {
        let mut at = HashMap::new();
        for (i, n) in names.enumerate() {
            at.entry(n.to_string()).or_insert(i);
        }
        at
    };
    let dnames = positions(&mut dmap.keys().map(String::as_str));
    let cnames = positions(&mut cmap.keys().map(String::as_str));
    let nonlinear_at = positions(&mut nonlinear.iter().map(String::as_str));
    let dindex = |owner: &str, p: &str| -> Plain<usize> {
        dnames.get(p).copied().ok_or_else(|| {
            if cnames.contains_key(p) {
                format!("{owner}: parent {p} is continuous but is listed as a discrete parent")
            } else {
                format!("{owner}: unknown parent {p}")
            }
        })
    };
    let mut variables = Vec::new();
    let mut cpts = Vec::new();
    for (i, (vname, node)) in dmap.iter().enumerate() {
        let what = format!("discrete node {vname}");
        let node = object(node, &what)?;
        check_keys(node, &["label", "states", "parents", "cpt"], &what)?;
        let states = strings(node.get("states"), &format!("{what}: states"))?;
        if node.get("states").is_none() {
            return Err(format!("{what}: states is missing"));
        }
        let parents = strings(node.get("parents"), &format!("{what}: parents"))?
            .iter()
            .map(|p| dindex(&what, p))
            .collect::<Plain<Vec<_>>>()?;
        let table = match node.get("cpt") {
            Some(Value::Array(xs)) => {
                xs.iter().map(|x| number(Some(x), &format!("{what}: a cpt entry"))).collect::<Plain<Vec<_>>>()?
            }
            Some(x) => return Err(format!("{what}: cpt is not a list of numbers: {x}")),
            None => return Err(format!("{what}: cpt is missing")),
        };
        variables.push(Variable { name: vname.clone(), states });
        cpts.push(Cpt { child: i, parents, table });
    }
    let discrete = BayesNet { name: name.clone(), variables, cpts };
    let mut continuous = Vec::new();
    for (cname, node) in cmap {
        let what = format!("continuous node {cname}");
        let node = object(node, &what)?;
        check_keys(node, &["label", "discrete_parents", "continuous_parents", "table"], &what)?;
        let dps = strings(node.get("discrete_parents"), &format!("{what}: discrete_parents"))?;
        let discrete_parents = dps.iter().map(|p| dindex(&what, p)).collect::<Plain<Vec<_>>>()?;
        let cps = strings(node.get("continuous_parents"), &format!("{what}: continuous_parents"))?;
        let continuous_parents = cps
            .iter()
            .map(|p| {
                cnames
                    .get(p.as_str())
                    .copied()
                    .or_else(|| nonlinear_at.get(p.as_str()).map(|i| cmap.len() + i))
                    .ok_or_else(|| {
                        if dnames.contains_key(p.as_str()) {
                            format!("{what}: parent {p} is discrete but is listed as a continuous parent")
                        } else {
                            format!("{what}: unknown parent {p}")
                        }
                    })
            })
            .collect::<Plain<Vec<_>>>()?;
        let cards: Vec<usize> = discrete_parents.iter().map(|&d| discrete.variables[d].states.len()).collect();
        let rows = joint_states(cards.iter().copied())
            .ok_or(format!("{what}: its discrete parents have too many joint states"))?;
        let entries = match node.get("table") {
            Some(Value::Array(xs)) => xs,
            Some(x) => return Err(format!("{what}: table is not a list: {x}")),
            None => return Err(format!("{what}: table is missing")),
        };
        if entries.len() != rows {
            return Err(format!(
                "{what}: table has {} entries, expected {rows} (one per state of the discrete parents {})",
                entries.len(),
                dps.join(", ")
            ));
        }
        let mut table: Vec<Option<LinearGaussian>> = vec![None; rows];
        for (r, entry) in entries.iter().enumerate() {
            let what = format!("{what}, table entry {r}");
            let entry = object(entry, &what)?;
            check_keys(entry, &["given", "intercept", "coefficients", "variance"], &what)?;
            let empty = Map::new();
            let index = given_index(entry, &dps, &discrete_parents, &discrete, &what)?;
            let coefs = match entry.get("coefficients") {
                None => &empty,
                Some(c) => object(c, &format!("{what}: coefficients"))?,
            };
            if let Some(k) = coefs.keys().find(|k| !cps.contains(k)) {
                return Err(format!("{what}: a coefficient for {k}, which is not a continuous parent"));
            }
            let coefficients = cps
                .iter()
                .map(|p| number(coefs.get(p), &format!("{what}: the coefficient of {p}")))
                .collect::<Plain<Vec<_>>>()?;
            let lg = LinearGaussian {
                intercept: number(entry.get("intercept"), &format!("{what}: intercept"))?,
                coefficients,
                variance: number(entry.get("variance"), &format!("{what}: variance"))?,
            };
            if table[index].replace(lg).is_some() {
                return Err(format!("{what}: a second entry for the same given states"));
            }
        }
        let table = table.into_iter().collect::<Option<Vec<_>>>().ok_or(format!("{what}: a given state is missing"))?;
        continuous.push(ContinuousNode { name: cname.clone(), discrete_parents, continuous_parents, table });
    }
    Ok(ClgNet { name, discrete, continuous })
}

fn indices(v: Option<&Value>, what: &str) -> Plain<Vec<usize>> {
    let one = |x: &Value| {
        x.as_u64().filter(|&i| i >= 1).map(|i| i as usize - 1).ok_or(format!("{what}: {x} is not a 1-based index"))
    };
    match v {
        None | Some(Value::Null) => Ok(Vec::new()),
        Some(Value::Array(xs)) => xs.iter().map(one).collect(),
        Some(x) => Ok(vec![one(x)?]),
    }
}

/// A value per configuration from pgmpy's `{"0": x, "1": y, ...}` (or one plain number).
fn per_config(v: Option<&Value>, n: usize, what: &str) -> Plain<Vec<f64>> {
    match v {
        Some(Value::Object(m)) => {
            (0..n).map(|i| number(m.get(&i.to_string()), &format!("{what} at index {i}"))).collect()
        }
        Some(x @ Value::Number(_)) => Ok(vec![number(Some(x), what)?; n]),
        Some(x) => Err(format!("{what} is not a map from configuration index to number: {x}")),
        None => Err(format!("{what} is missing")),
    }
}

fn parse_pgmpy(top: &Map<String, Value>) -> Plain<ClgNet> {
    let name = top.get("name").and_then(Value::as_str).unwrap_or("").to_string();
    let cpds = object(&top["cpds"], "cpds")?;
    let nodes: Vec<String> = match top.get("nodes") {
        Some(v) => strings(Some(v), "nodes")?,
        None => cpds.keys().cloned().collect(),
    };
    let kind = |n: &str| -> Plain<&str> {
        let cpd = cpds.get(n).ok_or(format!("node {n} has no cpd"))?;
        cpd.get("type").and_then(Value::as_str).ok_or(format!("cpd of {n}: type is missing or not a string"))
    };
    let mut dnames = Vec::new();
    let mut cnames = Vec::new();
    for n in &nodes {
        match kind(n)? {
            "discrete" => dnames.push(n.as_str()),
            "cgnode" | "gaussian" => cnames.push(n.as_str()),
            t => return Err(format!("cpd of {n}: unknown type {t:?} (expected discrete, cgnode or gaussian)")),
        }
    }
    if let Some(k) = cpds.keys().find(|k| !nodes.contains(k)) {
        return Err(format!("cpd of {k}, which is not listed in nodes"));
    }
    let mut variables = Vec::new();
    for n in &dnames {
        let states = strings(cpds[*n].get("levels"), &format!("cpd of {n}: levels"))?;
        // Found by fuzzing: a misspelt "levels" left a variable without states, and its CPT
        // without rows, which panicked when the first row was written.
        if states.is_empty() {
            return Err(format!("cpd of {n}: levels is missing or empty; a discrete variable needs its states"));
        }
        variables.push(Variable { name: n.to_string(), states });
    }
    let dindex = |owner: &str, p: &str| -> Plain<usize> {
        dnames.iter().position(|n| *n == p).ok_or_else(|| {
            if cnames.contains(&p) {
                format!("cpd of {owner}: parent {p} is continuous where a discrete one is needed")
            } else {
                format!("cpd of {owner}: unknown parent {p}")
            }
        })
    };
    let mut cpts = Vec::new();
    for (i, n) in dnames.iter().enumerate() {
        let cpd = object(&cpds[*n], &format!("cpd of {n}"))?;
        let parents = strings(cpd.get("parents"), &format!("cpd of {n}: parents"))?
            .iter()
            .map(|p| dindex(n, p))
            .collect::<Plain<Vec<_>>>()?;
        let states = &variables[i].states;
        let cpt = object(cpd.get("cpt").ok_or(format!("cpd of {n}: cpt is missing"))?, &format!("cpd of {n}: cpt"))?;
        let row = |m: &Value, what: &str| -> Plain<Vec<f64>> {
            let m = object(m, what)?;
            if let Some(k) = m.keys().find(|k| !states.contains(k)) {
                return Err(format!("{what}: {k} is not a state of {n}"));
            }
            states.iter().map(|s| number(m.get(s), &format!("{what}: P({n}={s})"))).collect()
        };
        let cards: Vec<usize> = parents.iter().map(|&p| variables[p].states.len()).collect();
        let rows = joint_states(cards.iter().copied().chain([states.len()]))
            .ok_or(format!("cpd of {n}: the cpt has too many entries"))?
            / states.len().max(1);
        let mut table: Vec<Option<Vec<f64>>> = vec![None; rows];
        if parents.is_empty() {
            table[0] = Some(row(&Value::Object(cpt.clone()), &format!("cpd of {n}: cpt"))?);
        } else {
            for (key, m) in cpt {
                let what = format!("cpd of {n}: cpt row {key:?}");
                let mut digits: Vec<Option<usize>> = vec![None; parents.len()];
                for part in key.split(',') {
                    let (p, s) = part.trim().split_once('=').ok_or(format!("{what}: {part:?} is not PARENT=STATE"))?;
                    let j = parents
                        .iter()
                        .position(|&q| variables[q].name == p.trim())
                        .ok_or(format!("{what}: {p} is not a parent of {n}"))?;
                    let var = &variables[parents[j]];
                    digits[j] = Some(var.state_index(s.trim()).ok_or(format!("{what}: {p} has no state {s}"))?);
                }
                let digits = digits
                    .into_iter()
                    .collect::<Option<Vec<_>>>()
                    .ok_or(format!("{what}: a parent's state is missing"))?;
                let index = digits.iter().zip(&cards).fold(0, |i, (&d, &c)| i * c + d);
                if table[index].replace(row(m, &what)?).is_some() {
                    return Err(format!("{what}: a second row for the same parent states"));
                }
            }
        }
        let mut table: Vec<f64> = table
            .into_iter()
            .collect::<Option<Vec<_>>>()
            .ok_or(format!("cpd of {n}: a row of the cpt is missing"))?
            .concat();
        // pgmpy's files print probabilities to 4 decimals (sangiovese's 16-state root sums to
        // 1.0002): a row that far from 1 is rescaled; one further off is left to be refused.
        for row in table.chunks_mut(states.len()) {
            let sum: f64 = row.iter().sum();
            if (sum - 1.0).abs() <= PGMPY_ROUNDING && row.iter().all(|p| p.is_finite() && *p >= 0.0) {
                row.iter_mut().for_each(|p| *p /= sum);
            }
        }
        cpts.push(Cpt { child: i, parents, table });
    }
    let discrete = BayesNet { name: name.clone(), variables, cpts };
    let mut continuous = Vec::new();
    for n in &cnames {
        let cpd = object(&cpds[*n], &format!("cpd of {n}"))?;
        let parents = strings(cpd.get("parents"), &format!("cpd of {n}: parents"))?;
        let cindex = |p: &str| -> Plain<usize> {
            cnames.iter().position(|q| *q == p).ok_or_else(|| {
                if dnames.contains(&p) {
                    format!("cpd of {n}: parent {p} is discrete where a continuous one is needed")
                } else {
                    format!("cpd of {n}: unknown parent {p}")
                }
            })
        };
        let coefs = object(
            cpd.get("coefficients").ok_or(format!("cpd of {n}: coefficients is missing"))?,
            &format!("cpd of {n}: coefficients"),
        )?;
        if kind(n)? == "gaussian" {
            let continuous_parents = parents.iter().map(|p| cindex(p)).collect::<Plain<Vec<_>>>()?;
            let coefficients = parents
                .iter()
                .map(|p| number(coefs.get(p), &format!("cpd of {n}: the coefficient of {p}")))
                .collect::<Plain<Vec<_>>>()?;
            let lg = LinearGaussian {
                intercept: number(coefs.get("(Intercept)"), &format!("cpd of {n}: (Intercept)"))?,
                coefficients,
                variance: number(cpd.get("variance"), &format!("cpd of {n}: variance"))?,
            };
            continuous.push(ContinuousNode {
                name: n.to_string(),
                discrete_parents: vec![],
                continuous_parents,
                table: vec![lg],
            });
            continue;
        }
        let at = |i: usize, what: &str| {
            parents.get(i).cloned().ok_or(format!("cpd of {n}: {what} index {} is past the parents", i + 1))
        };
        let dps = indices(cpd.get("dparents"), &format!("cpd of {n}: dparents"))?
            .into_iter()
            .map(|i| at(i, "dparents"))
            .collect::<Plain<Vec<_>>>()?;
        let gps = indices(cpd.get("gparents"), &format!("cpd of {n}: gparents"))?
            .into_iter()
            .map(|i| at(i, "gparents"))
            .collect::<Plain<Vec<_>>>()?;
        let discrete_parents = dps.iter().map(|p| dindex(n, p)).collect::<Plain<Vec<_>>>()?;
        let continuous_parents = gps.iter().map(|p| cindex(p)).collect::<Plain<Vec<_>>>()?;
        if let Some(dl) = cpd.get("dlevels") {
            let dl = object(dl, &format!("cpd of {n}: dlevels"))?;
            for (p, &d) in dps.iter().zip(&discrete_parents) {
                let levels = strings(dl.get(p), &format!("cpd of {n}: dlevels of {p}"))?;
                if levels != discrete.variables[d].states {
                    return Err(format!("cpd of {n}: dlevels of {p} {levels:?} differ from its levels"));
                }
            }
        }
        let cards: Vec<usize> = discrete_parents.iter().map(|&d| discrete.variables[d].states.len()).collect();
        let rows = joint_states(cards.iter().copied()).ok_or(format!("cpd of {n}: too many discrete parent states"))?;
        let intercepts = per_config(coefs.get("(Intercept)"), rows, &format!("cpd of {n}: (Intercept)"))?;
        let slopes = gps
            .iter()
            .map(|p| per_config(coefs.get(p), rows, &format!("cpd of {n}: the coefficient of {p}")))
            .collect::<Plain<Vec<_>>>()?;
        let sds = per_config(cpd.get("sd"), rows, &format!("cpd of {n}: sd"))?;
        if let Some(s) = sds.iter().find(|s| !(s.is_finite() && **s >= 0.0)) {
            return Err(format!("cpd of {n}: sd {s} is negative or not finite"));
        }
        // pgmpy index i has the first discrete parent fastest; ours has it slowest.
        let mut table = Vec::with_capacity(rows);
        for ours in 0..rows {
            let digits = decode(ours, &cards);
            let theirs = digits.iter().zip(&cards).rev().fold(0, |i, (&d, &c)| i * c + d);
            table.push(LinearGaussian {
                intercept: intercepts[theirs],
                coefficients: slopes.iter().map(|s| s[theirs]).collect(),
                variance: sds[theirs] * sds[theirs],
            });
        }
        continuous.push(ContinuousNode { name: n.to_string(), discrete_parents, continuous_parents, table });
    }
    Ok(ClgNet { name, discrete, continuous })
}
