//! `bel._bel`, the extension module behind the Python package `bel`: the library's front
//! doors (`bel::pgm::infer`, `bel::dbn::run`, `bel::dbn::hybrid::run`, `bel::slam::run`,
//! `bel::quadrature`) with numpy arrays in and out and the GIL released while bel works.
//! Errors are `bel.BelError` with the message the CLI prints.

use std::path::Path;
use std::sync::{Arc, Mutex, OnceLock};

use bel::dbn::hybrid::run::{self as hybrid_run, Method as HybridMethod};
use bel::pgm::infer::junction_tree::JunctionTree;
use bel::pgm::infer::query::{Answer, How, Method, Options, Query};
use bel::pgm::io::{answer as answer_json, read_model};
use bel::pgm::model::Model;
use bel::pgm::model::evidence::ClgEvidence;
use bel::slam::run::{Algorithm, RunConfig};
use bel::{Backend, Engine};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

pyo3::create_exception!(
    _bel,
    BelError,
    PyException,
    "An error bel reports (bad input, a size past a limit, a device failure), with the CLI's message."
);

/// An array and one value per row of it: marginals and log P(e), or points and weights.
type Pair<'py, A> = (Bound<'py, A>, Bound<'py, PyArray1<f64>>);

fn fail(e: bel::BelError) -> PyErr {
    BelError::new_err(e.to_string())
}

fn usage(message: String) -> PyErr {
    fail(bel::BelError::InvalidInput(message))
}

/// The engine `backend` names (`cpu`, `gpu`, `auto`), `BEL_BACKEND` when `None`, made once
/// per process and shared: a GPU engine opens a device, which takes far longer than the
/// queries it then answers (engines are cheap clones of one handle).
fn engine(backend: Option<&str>) -> PyResult<Engine> {
    static ENGINES: OnceLock<Mutex<Vec<(Backend, Engine)>>> = OnceLock::new();
    let b = match backend {
        Some(text) => text.parse::<Backend>().map_err(fail)?,
        None => Backend::from_env().map_err(fail)?,
    };
    let mut made = ENGINES.get_or_init(Mutex::default).lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((_, e)) = made.iter().find(|(k, _)| *k == b) {
        return Ok(e.clone());
    }
    let e = Engine::new(b).map_err(fail)?;
    made.push((b, e.clone()));
    Ok(e)
}

/// A JSON value as the Python object `json.loads` makes of it, built directly (a round trip
/// through JSON text took half of a small query's time).
fn to_python<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match value {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match n.as_i64() {
            Some(i) => i.into_pyobject(py)?.into_any(),
            None => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(t) => t.into_pyobject(py)?.into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(to_python(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, v) in map {
                dict.set_item(k, to_python(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

/// A network read once and reused: `bel.Network(path)` for any format bel reads.
#[pyclass(frozen, module = "bel._bel")]
struct Network {
    model: Arc<Model>,
    /// A discrete network's junction tree, compiled once for every query on it.
    tree: Option<Arc<JunctionTree>>,
    path: String,
}

impl Network {
    /// The discrete network behind `self`, or a usage error naming `what` needs one.
    fn discrete(&self, what: &str) -> PyResult<&bel::pgm::BayesNet> {
        match &*self.model {
            Model::Discrete(net) => Ok(net),
            _ => Err(usage(format!("{}: {what} takes a discrete Bayesian network", self.path))),
        }
    }
}

/// Evidence from a dict: a string is a discrete state, a number a continuous value, a list of
/// numbers a likelihood vector over the variable's states (soft evidence).
fn evidence(dict: Option<&Bound<'_, PyDict>>) -> PyResult<ClgEvidence> {
    let mut e = ClgEvidence::default();
    for (k, v) in dict.into_iter().flat_map(|d| d.iter()) {
        let name: String = k.extract()?;
        if let Ok(state) = v.extract::<String>() {
            e.discrete.push((name, state));
        } else if let Ok(x) = v.extract::<f64>() {
            e.continuous.push((name, x));
        } else if let Ok(l) = v.extract::<Vec<f64>>() {
            e.soft.push((name, l));
        } else {
            return Err(usage(format!(
                "evidence on {name}: give a state name, a number or a list of likelihoods, not {}",
                v.get_type().name()?
            )));
        }
    }
    Ok(e)
}

fn kind(model: &Model) -> &'static str {
    match model {
        Model::Discrete(_) => "discrete",
        Model::Clg(_) => "clg",
        Model::Augmented(_) => "augmented",
        Model::Markov(_) => "markov",
    }
}

#[pymethods]
impl Network {
    #[new]
    fn new(py: Python<'_>, path: &str) -> PyResult<Network> {
        let (model, tree) = py
            .detach(|| {
                let model = read_model(Path::new(path))?;
                let tree = match &model {
                    Model::Discrete(_) => {
                        Query::new(&model, Method::Exact, Options::default())?.junction_tree().cloned()
                    }
                    _ => None,
                };
                Ok::<_, bel::BelError>((model, tree))
            })
            .map_err(fail)?;
        Ok(Network { model: Arc::new(model), tree: tree.map(Arc::new), path: path.to_string() })
    }

    /// `discrete`, `clg`, `augmented` or `markov`.
    #[getter]
    fn kind(&self) -> &'static str {
        kind(&self.model)
    }

    /// The discrete variables in the network's order, each `(name, [states])` (a UAI model's
    /// by index).
    #[getter]
    fn variables(&self) -> Vec<(String, Vec<String>)> {
        let net = match &*self.model {
            Model::Discrete(n) => n.clone(),
            Model::Clg(n) => n.discrete.clone(),
            Model::Augmented(n) => n.clg.discrete.clone(),
            Model::Markov(n) => n.index_names(),
        };
        net.variables.into_iter().map(|v| (v.name, v.states)).collect()
    }

    /// The posterior given `evidence`, as `bel infer` prints it: `log_prob_evidence`,
    /// `marginals` as `{variable: {state: p}}`, and for continuous nodes `continuous` as
    /// `{name: {"mean", "variance"}}`. `method`: `exact`, `enumerate:K` or `lw:N`.
    #[pyo3(signature = (evidence=None, *, method="exact", backend=None, seed=1))]
    fn infer<'py>(
        &self,
        py: Python<'py>,
        evidence: Option<&Bound<'py, PyDict>>,
        method: &str,
        backend: Option<&str>,
        seed: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let e = self::evidence(evidence)?;
        let method: Method = method.parse().map_err(fail)?;
        let engine = engine(backend)?;
        let (model, tree) = (self.model.clone(), self.tree.clone());
        let answer = py
            .detach(|| {
                let a = match (&tree, method) {
                    (Some(jt), Method::Exact) if e.continuous.is_empty() => {
                        let hard: Vec<(&str, &str)> =
                            e.discrete.iter().map(|(v, s)| (v.as_str(), s.as_str())).collect();
                        let soft: Vec<(&str, Vec<f64>)> = e.soft.iter().map(|(v, l)| (v.as_str(), l.clone())).collect();
                        Answer::from_posterior(&jt.calibrate_soft(&hard, &soft)?, How::Exact)
                    }
                    _ => Query::new(&model, method, Options { seed, ..Options::default() })?.answer(&engine, &e)?,
                };
                Ok(answer_json::answer(&model, method, &a))
            })
            .map_err(fail)?;
        to_python(py, &serde_json::Value::Object(answer))
    }

    /// Exact marginals of a discrete network for many cases at once: `evidence[i, v]` is the
    /// observed state index of variable `v` (the network's order) in case `i`, or -1. Returns
    /// `(marginals, log_prob_evidence)`: `marginals[i, v, s]` (states past a variable's own
    /// count are 0) and one log P(e) per case, `-inf` (with zero marginals) where the case's
    /// evidence is impossible. On a GPU engine the cases run in f32, many per dispatch.
    #[pyo3(signature = (evidence, *, backend=None))]
    fn infer_batch<'py>(
        &self,
        py: Python<'py>,
        evidence: PyReadonlyArray2<'py, i64>,
        backend: Option<&str>,
    ) -> PyResult<Pair<'py, PyArray3<f64>>> {
        let Model::Discrete(net) = &*self.model else {
            return Err(usage(format!("{}: infer_batch takes a discrete Bayesian network", self.path)));
        };
        let cards: Vec<usize> = net.variables.iter().map(|v| v.states.len()).collect();
        let shape = evidence.shape();
        if shape[1] != cards.len() {
            return Err(usage(format!(
                "evidence has {} columns for the {} variables of {}",
                shape[1],
                cards.len(),
                self.path
            )));
        }
        let rows: Vec<i64> = evidence.as_array().iter().copied().collect();
        let engine = engine(backend)?;
        let jt = self.tree.clone().expect("a discrete network's tree is compiled when it is read");
        let results = py
            .detach(|| {
                let cases = jt.index_cases(&rows)?;
                jt.calibrate_batch(&engine, &cases)
            })
            .map_err(fail)?;
        let zeros: Vec<Vec<f64>> = cards.iter().map(|&c| vec![0.0; c]).collect();
        let marginals: Vec<&[Vec<f64>]> =
            results.iter().map(|r| r.as_ref().map_or(zeros.as_slice(), |c| c.marginals.as_slice())).collect();
        let logs = results.iter().map(|r| r.as_ref().map_or(f64::NEG_INFINITY, |c| c.log_prob_evidence)).collect();
        Ok((padded(py, &marginals, &cards)?, PyArray1::from_vec(py, logs)))
    }

    /// `cases` joint draws of a discrete network by forward sampling (`bel sample NETWORK`'s
    /// cases, equal for equal seeds): `[cases, variables]` state indices, -1 for the share
    /// `missing` of cells left out completely at random.
    #[pyo3(signature = (cases, *, seed=1, missing=0.0))]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        cases: usize,
        seed: u64,
        missing: f64,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let net = self.discrete("sample")?;
        if !(0.0..=1.0).contains(&missing) {
            return Err(usage(format!("missing is a share of cells in [0, 1], got {missing}")));
        }
        let clg = bel::pgm::ClgNet { name: net.name.clone(), discrete: net.clone(), continuous: Vec::new() };
        let aug = bel::pgm::AugmentedClg { clg, softmax: Vec::new(), nonlinear: Vec::new() };
        let draws = py.detach(|| bel::pgm::forward_samples(&Engine::cpu(), &aug, cases, seed)).map_err(fail)?;
        let nv = net.variables.len();
        let flat: Vec<i64> = draws
            .iter()
            .enumerate()
            .flat_map(|(i, d)| {
                d.discrete
                    .iter()
                    .enumerate()
                    .map(move |(v, &s)| if bel::pgm::blanked(seed, missing, i as u64, v) { -1 } else { s as i64 })
            })
            .collect();
        PyArray1::from_vec(py, flat).reshape([cases, nv])
    }

    /// The CPTs of this discrete network learned from `data` (`[cases, variables]` state
    /// indices, -1 where missing): counts in closed form from complete data, EM otherwise
    /// (`bel learn NETWORK DATA`). Returns `(network, log_likelihoods)`, one log-likelihood per
    /// EM iteration. `start`: `given`, `uniform` or `random` (from `seed`).
    #[pyo3(signature = (data, *, pseudo_count=0.0, iterations=100, start="given", seed=1))]
    fn learn<'py>(
        &self,
        py: Python<'py>,
        data: PyReadonlyArray2<'py, i64>,
        pseudo_count: f64,
        iterations: usize,
        start: &str,
        seed: u64,
    ) -> PyResult<(Network, Bound<'py, PyArray1<f64>>)> {
        let net = self.discrete("learn")?;
        let nv = net.variables.len();
        if data.shape()[1] != nv {
            return Err(usage(format!("data has {} columns for the {nv} variables of {}", data.shape()[1], self.path)));
        }
        let start = match start {
            "given" => bel::pgm::Start::Given,
            "uniform" => bel::pgm::Start::Uniform,
            "random" => bel::pgm::Start::Random(seed),
            other => return Err(usage(format!("start {other:?}: use given, uniform or random"))),
        };
        let rows = data
            .as_array()
            .rows()
            .into_iter()
            .enumerate()
            .map(|(i, r)| {
                r.iter()
                    .map(|&s| match s {
                        -1 => Ok(None),
                        s => usize::try_from(s)
                            .map(Some)
                            .map_err(|_| usage(format!("case {i}: state {s} (use -1 for missing)"))),
                    })
                    .collect::<PyResult<Vec<Option<usize>>>>()
            })
            .collect::<PyResult<Vec<_>>>()?;
        let opts = bel::pgm::ParameterOptions { pseudo_count, iterations, start, ..Default::default() };
        let (learned, tree) = py
            .detach(|| {
                let learned = bel::pgm::learn_parameters(net, &rows, &opts)?;
                let tree = JunctionTree::build(&learned.net)?;
                Ok::<_, bel::BelError>((learned, tree))
            })
            .map_err(fail)?;
        let network = Network {
            model: Arc::new(Model::Discrete(learned.net)),
            tree: Some(Arc::new(tree)),
            path: format!("{} (learned)", self.path),
        };
        Ok((network, PyArray1::from_vec(py, learned.log_likelihoods)))
    }

    fn __repr__(&self) -> String {
        format!("bel.Network({:?}, kind={:?})", self.path, kind(&self.model))
    }
}

/// `bel.infer(path, evidence)`: [`Network::infer`] on the network in `path`.
#[pyfunction]
#[pyo3(signature = (path, evidence=None, *, method="exact", backend=None, seed=1))]
fn infer<'py>(
    py: Python<'py>,
    path: &str,
    evidence: Option<&Bound<'py, PyDict>>,
    method: &str,
    backend: Option<&str>,
    seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    Network::new(py, path)?.infer(py, evidence, method, backend, seed)
}

/// Items of per-variable probability vectors as one array `[items, variables, states]`,
/// `cards` the variables' state counts (entries past a variable's own count are 0).
fn padded<'py>(py: Python<'py>, items: &[&[Vec<f64>]], cards: &[usize]) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let width = cards.iter().copied().max().unwrap_or(0);
    let mut flat = vec![0.0; items.len() * cards.len() * width];
    for (i, item) in items.iter().enumerate() {
        for (v, p) in item.iter().enumerate() {
            let at = (i * cards.len() + v) * width;
            flat[at..at + p.len()].copy_from_slice(p);
        }
    }
    PyArray1::from_vec(py, flat).reshape([items.len(), cards.len(), width])
}

/// A track's marginals, `[steps, variables, states]`.
fn steps_array<'py>(py: Python<'py>, marginals: &[Vec<Vec<f64>>]) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let cards: Vec<usize> = marginals.first().map_or_else(Vec::new, |m| m.iter().map(Vec::len).collect());
    let items: Vec<&[Vec<f64>]> = marginals.iter().map(Vec::as_slice).collect();
    padded(py, &items, &cards)
}

fn rows_array<'py>(py: Python<'py>, rows: &[Vec<f64>]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let width = rows.first().map_or(0, Vec::len);
    PyArray1::from_vec(py, rows.concat()).reshape([rows.len(), width])
}

/// A temporal model: a DBN or a hybrid DBN.
enum Temporal {
    Discrete(bel::dbn::Dbn),
    Hybrid(bel::dbn::hybrid::HybridDbn),
}

/// The temporal model `model` names: a DBN JSON file (a hybrid one with a `continuous`
/// section), `bat` / `water` (seeded tables from `model_seed`) or `rwgs` (the diagnosis plant).
fn temporal(py: Python<'_>, model: &str, model_seed: u64) -> PyResult<Temporal> {
    py.detach(|| -> bel::Result<Temporal> {
        Ok(match model {
            "bat" => Temporal::Discrete(bel::dbn::builders::bat(model_seed)?),
            "water" => Temporal::Discrete(bel::dbn::builders::water(model_seed)?),
            "rwgs" => Temporal::Hybrid(bel::diagnosis::plant(&bel::diagnosis::PlantConfig::default())?.net),
            path => {
                let text = bel::pgm::io::source::read_text(Path::new(path))?;
                let hybrid = |v: serde_json::Value| v.get("continuous").is_some() || v.get("softmax").is_some();
                if serde_json::from_str::<serde_json::Value>(&text).is_ok_and(hybrid) {
                    Temporal::Hybrid(bel::dbn::json::parse_hybrid(&text, path)?)
                } else {
                    Temporal::Discrete(bel::dbn::json::parse(&text, path)?)
                }
            }
        })
    })
    .map_err(fail)
}

/// Filters every sequence of an observations CSV through a DBN or a hybrid DBN (a DBN JSON
/// file, with a `continuous` section for a hybrid one; `bat` / `water`, the seeded DBNs of
/// `bel track`, tables from `model_seed`; or `rwgs`, the diagnosis plant). `method`: for a DBN `exact`, `bk[..]`
/// or `pf:N[:lw]`; for a hybrid DBN `exact`, `hybrid:K[..]`, `prune:K[..]`, `gpb2`, `imm` or
/// `rbpf:N`, as `bel track` takes them. Returns one dict per sequence: `marginals`
/// `[steps, variables, states]`, `log_likelihood`, `seconds`, and for a hybrid DBN the
/// continuous `means` and `variances` `[steps, variables]` and, when it has softmax sensors,
/// their `sensors` `[steps, sensors, states]` (one-hot where read, predicted where not).
#[pyfunction]
#[pyo3(signature = (model, observations, *, method="exact", backend=None, seed=1, model_seed=2024))]
fn track<'py>(
    py: Python<'py>,
    model: &str,
    observations: &str,
    method: &str,
    backend: Option<&str>,
    seed: u64,
    model_seed: u64,
) -> PyResult<Bound<'py, PyList>> {
    let net = temporal(py, model, model_seed)?;
    let engine = engine(backend)?;
    let out = PyList::empty(py);
    match net {
        Temporal::Hybrid(net) => {
            let m: HybridMethod = method.parse().map_err(fail)?;
            let tracks = py
                .detach(|| {
                    let seqs = bel::dbn::hybrid::sequences::read(&net, Path::new(observations))?;
                    hybrid_run::track_many(&net, &m, &engine, seed, &seqs)
                })
                .map_err(fail)?;
            for t in tracks {
                let d = PyDict::new(py);
                d.set_item("marginals", steps_array(py, &t.marginals)?)?;
                d.set_item("means", rows_array(py, &t.means)?)?;
                d.set_item("variances", rows_array(py, &t.variances)?)?;
                if !net.softmax.is_empty() {
                    d.set_item("sensors", steps_array(py, &t.sensors)?)?;
                }
                d.set_item("log_likelihood", t.log_likelihood)?;
                d.set_item("seconds", t.seconds)?;
                out.append(d)?;
            }
        }
        Temporal::Discrete(dbn) => {
            let m = bel::dbn::Method::parse(&dbn, method).map_err(fail)?;
            let tracks = py
                .detach(|| {
                    let seqs = bel::dbn::sequences::read_sequences(&dbn, Path::new(observations))?;
                    seqs.iter()
                        .map(|s| bel::dbn::track_with(&dbn, s, &m, &engine, seed))
                        .collect::<bel::Result<Vec<_>>>()
                })
                .map_err(fail)?;
            for t in tracks {
                let d = PyDict::new(py);
                d.set_item("marginals", steps_array(py, &t.marginals)?)?;
                d.set_item("log_likelihood", t.log_likelihood)?;
                d.set_item("seconds", t.seconds)?;
                out.append(d)?;
            }
        }
    }
    Ok(out)
}

/// Filters a batch of runs of a hybrid DBN (as [`track`] names it) given as arrays:
/// `discrete` `[runs, steps, discrete entries]` state indices (-1 unobserved; the 2TBN's
/// variables, then any softmax sensors), `continuous` `[runs, steps, continuous variables]`
/// values (NaN unobserved), what `sample(..., observed_only=True)` gives stacked. The runs are
/// filtered in parallel, the particle filter's seed `seed + i` for run `i`. Returns `marginals`
/// `[runs, steps, variables, states]` of the 2TBN's discrete variables (padded with zeros),
/// `means` and `variances` `[runs, steps, continuous variables]`, `log_likelihood` `[runs]` and
/// `seconds`.
#[pyfunction]
#[pyo3(signature = (model, discrete, continuous, *, method="exact", backend=None, seed=1))]
fn track_runs<'py>(
    py: Python<'py>,
    model: &str,
    discrete: PyReadonlyArray3<'py, i64>,
    continuous: PyReadonlyArray3<'py, f64>,
    method: &str,
    backend: Option<&str>,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let Temporal::Hybrid(net) = temporal(py, model, 0)? else {
        return Err(usage(format!("{model}: track_runs filters a hybrid DBN; bel.track takes a DBN")));
    };
    let m: HybridMethod = method.parse().map_err(fail)?;
    let engine = engine(backend)?;
    let ([runs, steps, ne], [c_runs, c_steps, nc]) = (dims3(&discrete), dims3(&continuous));
    let entries = net.evidence_cardinalities().len();
    if (runs, steps, ne, nc) != (c_runs, c_steps, entries, net.continuous.len()) {
        return Err(usage(format!(
            "{}: discrete is {runs} x {steps} x {ne} and continuous {c_runs} x {c_steps} x {nc}; the model has {entries} discrete and {} continuous variables (softmax sensors count as discrete)",
            net.discrete.name,
            net.continuous.len()
        )));
    }
    let nd = net.discrete.variables.len();
    // Copied in logical order, so arrays of any strides are read right.
    let d: Vec<i64> = discrete.as_array().iter().copied().collect();
    let c: Vec<f64> = continuous.as_array().iter().copied().collect();
    let start = std::time::Instant::now();
    let tracks = py
        .detach(|| {
            let seqs = (0..runs)
                .map(|i| {
                    let evidence = bel::dbn::hybrid::sequences::from_arrays(
                        &net,
                        steps,
                        &d[i * steps * ne..(i + 1) * steps * ne],
                        &c[i * steps * nc..(i + 1) * steps * nc],
                    )
                    .map_err(|e| bel::runtime::invalid(format!("run {i}: {}", e.detail())))?;
                    Ok(bel::dbn::hybrid::sequences::HybridSequence { evidence, truth: Vec::new() })
                })
                .collect::<bel::Result<Vec<_>>>()?;
            hybrid_run::track_many(&net, &m, &engine, seed, &seqs)
        })
        .map_err(fail)?;
    let cards = net.discrete.cardinalities();
    let width = cards.iter().copied().max().unwrap_or(0);
    let mut flat = vec![0.0; runs * steps * nd * width];
    for (i, t) in tracks.iter().enumerate() {
        for (k, step) in t.marginals.iter().enumerate() {
            for (v, p) in step.iter().enumerate() {
                let at = ((i * steps + k) * nd + v) * width;
                flat[at..at + p.len()].copy_from_slice(p);
            }
        }
    }
    let moments = |pick: fn(&hybrid_run::Track) -> &Vec<Vec<f64>>| -> PyResult<Bound<'py, PyArray3<f64>>> {
        let flat: Vec<f64> = tracks.iter().flat_map(|t| pick(t).concat()).collect();
        PyArray1::from_vec(py, flat).reshape([runs, steps, nc])
    };
    let out = PyDict::new(py);
    out.set_item("marginals", PyArray1::from_vec(py, flat).reshape([runs, steps, nd, width])?)?;
    out.set_item("means", moments(|t| &t.means)?)?;
    out.set_item("variances", moments(|t| &t.variances)?)?;
    out.set_item("log_likelihood", PyArray1::from_vec(py, tracks.iter().map(|t| t.log_likelihood).collect()))?;
    out.set_item("seconds", start.elapsed().as_secs_f64())?;
    Ok(out)
}

fn dims3<T: numpy::Element>(a: &PyReadonlyArray3<'_, T>) -> [usize; 3] {
    let s = a.shape();
    [s[0], s[1], s[2]]
}

/// A sequence of `steps` slices drawn from a DBN or hybrid DBN (as [`track`] names them),
/// every variable included: `discrete` `[steps, variables]` state indices with
/// `discrete_names` (a hybrid DBN's softmax sensors after its 2TBN's variables), and for a hybrid DBN `continuous` `[steps, variables]` with
/// `continuous_names`. The draws are `bel sample --all`'s for the same seed.
/// With `observed_only` the variables the model does not observe are hidden (-1 and NaN):
/// the evidence a tracker sees of the same run.
#[pyfunction]
#[pyo3(signature = (model, steps, *, seed=1, model_seed=2024, observed_only=false))]
fn sample<'py>(
    py: Python<'py>,
    model: &str,
    steps: usize,
    seed: u64,
    model_seed: u64,
    observed_only: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let net = temporal(py, model, model_seed)?;
    let d = PyDict::new(py);
    // `seen[v]`: whether entry `v` is a sensor (kept under `observed_only`).
    let states = |rows: Vec<Vec<usize>>, seen: &[bool]| -> PyResult<Bound<'py, PyArray2<i64>>> {
        let flat: Vec<i64> = rows
            .iter()
            .flat_map(|r| r.iter().zip(seen).map(|(&s, &seen)| if observed_only && !seen { -1 } else { s as i64 }))
            .collect();
        PyArray1::from_vec(py, flat).reshape([rows.len(), seen.len()])
    };
    match net {
        Temporal::Discrete(dbn) => {
            let rows = py.detach(|| dbn.sample(seed, steps)).map_err(fail)?;
            d.set_item("discrete", states(rows, &dbn.variables.iter().map(|v| v.observed).collect::<Vec<_>>())?)?;
            d.set_item("discrete_names", dbn.variables.iter().map(|v| v.name.clone()).collect::<Vec<_>>())?;
        }
        Temporal::Hybrid(net) => {
            let run = py.detach(|| net.sample(seed, steps)).map_err(fail)?;
            let (discrete, mut continuous): (Vec<Vec<usize>>, Vec<Vec<f64>>) = run.into_iter().unzip();
            for row in &mut continuous {
                for (x, c) in row.iter_mut().zip(&net.continuous) {
                    if observed_only && !c.observed {
                        *x = f64::NAN;
                    }
                }
            }
            // The 2TBN's variables, then any softmax sensors, as a slice's evidence holds them.
            let entries: Vec<(&str, &[String], bool)> =
                (0..net.evidence_cardinalities().len()).map(|v| net.evidence_entry(v)).collect();
            d.set_item("discrete", states(discrete, &entries.iter().map(|e| e.2).collect::<Vec<_>>())?)?;
            d.set_item("discrete_names", entries.iter().map(|e| e.0.to_string()).collect::<Vec<_>>())?;
            d.set_item("continuous", rows_array(py, &continuous)?)?;
            d.set_item("continuous_names", net.continuous.iter().map(|c| c.name.clone()).collect::<Vec<_>>())?;
        }
    }
    Ok(d)
}

/// EM from partially observed sequences (an observations CSV, a `sequence` column separating
/// several) on a DBN's structure (as [`track`] names it), from CPTs drawn with `seed`: batch
/// EM (its E-step `e_step`: `exact` or `bk[:...]`, as `bel learn --e-step`), or online EM
/// slice by slice with `online`. Returns `model` (the learned DBN as bel's JSON, what `bel
/// learn` writes; `bel.track` reads it back from a file), `log_likelihood` (one entry per
/// iteration and one after the last) and `sequences`. With `structure`, the graphs too, by
/// structural EM as `bel learn --structure` runs it (at most `max_parents` parents): then
/// `log_likelihood` has one entry, and `score`, `prior_shd` and `transition_shd` (the
/// structural Hamming distances to `model`'s own graphs) are added.
#[pyfunction]
#[pyo3(signature = (model, observations, *, iterations=100, online=false, seed=1, model_seed=2024, e_step="exact", structure=false, max_parents=3))]
#[allow(clippy::too_many_arguments)]
fn learn<'py>(
    py: Python<'py>,
    model: &str,
    observations: &str,
    iterations: usize,
    online: bool,
    seed: u64,
    model_seed: u64,
    e_step: &str,
    structure: bool,
    max_parents: usize,
) -> PyResult<Bound<'py, PyDict>> {
    use bel::dbn::em::{EmOptions, batch_em, online_em, random_cpts};
    use bel::dbn::structure::{Graphs, learn_dbn_structure};
    let Temporal::Discrete(given) = temporal(py, model, model_seed)? else {
        return Err(usage(format!("{model}: EM learns a discrete DBN's CPTs, not a hybrid DBN's")));
    };
    let clusters = match bel::dbn::Method::parse(&given, e_step).map_err(fail)? {
        bel::dbn::Method::Exact => bel::dbn::Clusters::Whole,
        bel::dbn::Method::Bk(clusters) if !online && !structure => clusters,
        _ => {
            return Err(usage(format!(
                "e_step {e_step:?}: batch EM's is exact or bk[:...], online and structural EM's exact"
            )));
        }
    };
    let d = PyDict::new(py);
    let data = py.detach(|| bel::dbn::sequences::read_sequences(&given, Path::new(observations))).map_err(fail)?;
    d.set_item("sequences", data.len())?;
    if structure {
        let opts = bel::pgm::learn::StructureOptions {
            max_parents,
            iterations: iterations.min(50),
            seed,
            ..bel::pgm::learn::StructureOptions::default()
        };
        let learned = py.detach(|| learn_dbn_structure(&given, &data, &opts)).map_err(fail)?;
        let (prior, transition) = Graphs::of(&learned.dbn).hamming(&Graphs::of(&given));
        d.set_item("model", bel::dbn::json::write(&learned.dbn, None).map_err(fail)?)?;
        d.set_item("log_likelihood", PyArray1::from_vec(py, vec![learned.log_likelihood]))?;
        d.set_item("score", learned.score)?;
        d.set_item("prior_shd", prior)?;
        d.set_item("transition_shd", transition)?;
        return Ok(d);
    }
    let (text, logs) = py
        .detach(|| {
            let init = random_cpts(&given, seed)?;
            let opts = EmOptions { iterations, clusters, ..EmOptions::default() };
            let r = if online { online_em(&init, &data, &opts)? } else { batch_em(&init, &data, &opts)? };
            Ok::<_, bel::BelError>((bel::dbn::json::write(&r.dbn, None)?, r.log_likelihood))
        })
        .map_err(fail)?;
    d.set_item("model", text)?;
    d.set_item("log_likelihood", PyArray1::from_vec(py, logs))?;
    Ok(d)
}

/// Correlated-correspondence registration of the model mesh onto the scan mesh (PLY, OBJ, OFF
/// or STL), as `bel register` runs it with `samples` MRF nodes (default: `bel register`'s).
/// Returns `correspondence` `[model vertices]` (the scan vertex of each, -1 where the scan
/// lacks it), `deformed` `[model vertices, 3]` (the model moved into the scan's pose),
/// `completed` `[vertices, 3]` and `completed_faces` `[faces, 3]` (the scan with its missing
/// surface filled in), `energy` and `bp_iterations`.
#[pyfunction]
#[pyo3(signature = (model, scan, *, samples=None, backend=None))]
fn register<'py>(
    py: Python<'py>,
    model: &str,
    scan: &str,
    samples: Option<usize>,
    backend: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    use bel::registration::{CorrelatedParams, register};
    let engine = engine(backend)?;
    let read =
        |path: &str| bel::geometry::read_mesh(path).map_err(|e| bel::BelError::InvalidInput(format!("{path}: {e}")));
    let r = py
        .detach(|| {
            let (m, s) = (read(model)?, read(scan)?);
            let defaults = CorrelatedParams::default();
            let params = CorrelatedParams { samples: samples.unwrap_or(defaults.samples), ..defaults };
            register(&engine, &m, &s, &params)
        })
        .map_err(fail)?;
    let points = |mesh: &bel::geometry::TriMesh| -> Vec<Vec<f64>> {
        mesh.vertices.iter().map(|v| vec![f64::from(v.x), f64::from(v.y), f64::from(v.z)]).collect()
    };
    let d = PyDict::new(py);
    let correspondence: Vec<i64> = r.correspondence.iter().map(|c| c.map_or(-1, i64::from)).collect();
    d.set_item("correspondence", PyArray1::from_vec(py, correspondence))?;
    d.set_item("deformed", rows_array(py, &points(&r.deformed))?)?;
    d.set_item("completed", rows_array(py, &points(&r.completed))?)?;
    let faces: Vec<i64> = r.completed.faces.iter().flatten().map(|&v| i64::from(v)).collect();
    d.set_item("completed_faces", PyArray1::from_vec(py, faces).reshape([r.completed.faces.len(), 3])?)?;
    d.set_item("energy", r.energy)?;
    d.set_item("bp_iterations", r.bp_iterations)?;
    Ok(d)
}

/// An articulated model from meshes of one object in several poses (PLY, OBJ, OFF or STL; the first
/// the rest pose, vertex i the same point in each), as `bel articulate` fits it; `parts` given,
/// or chosen by the penalised score. Returns `labels` `[vertices]` (the part of each),
/// `rotations` `[parts, meshes, 3, 3]` and `translations` `[parts, meshes, 3]` (each part's
/// motion from the rest pose to each mesh), `joints` (a list of dicts: `parts`, `point`,
/// `contacts`, `movement`, `in_tree`), `rms` `[meshes]` and `parts`.
#[pyfunction]
#[pyo3(signature = (meshes, *, parts=None, backend=None))]
fn articulate<'py>(
    py: Python<'py>,
    meshes: Vec<String>,
    parts: Option<usize>,
    backend: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    use bel::articulate::{ArticulateParams, articulate};
    let engine = engine(backend)?;
    let m = py
        .detach(|| {
            let read =
                |p: &String| bel::geometry::read_mesh(p).map_err(|e| bel::BelError::InvalidInput(format!("{p}: {e}")));
            let meshes = meshes.iter().map(read).collect::<bel::Result<Vec<_>>>()?;
            articulate(&engine, &meshes, &ArticulateParams { parts, ..ArticulateParams::default() })
        })
        .map_err(fail)?;
    let (k, n) = (m.parts(), m.rms.len());
    let d = PyDict::new(py);
    d.set_item("labels", PyArray1::from_vec(py, m.labels.iter().map(|&l| i64::from(l)).collect()))?;
    let rot: Vec<f64> = m.motions.iter().flatten().flat_map(|x| x.rotation.into_iter().flatten()).collect();
    d.set_item("rotations", PyArray1::from_vec(py, rot).reshape([k, n, 3, 3])?)?;
    let tr: Vec<f64> = m.motions.iter().flatten().flat_map(|x| x.translation).collect();
    d.set_item("translations", PyArray1::from_vec(py, tr).reshape([k, n, 3])?)?;
    let joints = pyo3::types::PyList::empty(py);
    for j in &m.joints {
        let jd = PyDict::new(py);
        jd.set_item("parts", (j.parts[0], j.parts[1]))?;
        jd.set_item("point", PyArray1::from_vec(py, j.point.to_vec()))?;
        jd.set_item("contacts", j.contacts)?;
        jd.set_item("movement", j.movement)?;
        jd.set_item("in_tree", j.in_tree)?;
        joints.append(jd)?;
    }
    d.set_item("joints", joints)?;
    d.set_item("rms", PyArray1::from_vec(py, m.rms.clone()))?;
    d.set_item("parts", k)?;
    Ok(d)
}

/// An object map of walls and doors, as `bel map` builds it: `inputs` is `["sim:SEED"]` (the
/// office simulator) or CARMEN logs (`.log`/`.log.gz`, one visit each). Returns `segments`
/// `[segments, 4]` (x1, y1, x2, y2), `classes` (`"wall"` or `"door"` per segment),
/// `probabilities` `[segments]`, `doors` (a list of dicts: `hinge`, `width`, `moved`,
/// `angles` per visit, None where unseen), `rms` and, for the simulator, `score` (the dict of
/// precision and recall `bel map` writes).
#[pyfunction]
#[pyo3(signature = (inputs, *, appearance=true, backend=None))]
fn object_map<'py>(
    py: Python<'py>,
    inputs: Vec<String>,
    appearance: bool,
    backend: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    use bel::objectmap::{Class, MapParams, Observations, build, carmen, score, sim};
    let engine = engine(backend)?;
    let (map, scored) = py
        .detach(|| {
            let params = MapParams { appearance, ..MapParams::default() };
            match inputs.as_slice() {
                [one] if one.starts_with("sim:") => {
                    let seed: u64 = one[4..]
                        .parse()
                        .map_err(|_| bel::BelError::InvalidInput(format!("{one}: the seed is not a whole number")))?;
                    let office = sim::simulate(seed, &sim::OfficeParams::default())?;
                    let map = build(&engine, &office.observations, &params)?;
                    let s = score::score(&map, &office);
                    Ok::<_, bel::BelError>((map, Some(s)))
                }
                _ => {
                    let logs = inputs
                        .iter()
                        .enumerate()
                        .map(|(v, p)| carmen::read(Path::new(p), v))
                        .collect::<bel::Result<Vec<_>>>()?;
                    Ok((build(&engine, &Observations::concat(logs)?, &params)?, None))
                }
            }
        })
        .map_err(fail)?;
    let d = PyDict::new(py);
    let rows: Vec<Vec<f64>> = map.segments.iter().map(|s| vec![s.a.x, s.a.y, s.b.x, s.b.y]).collect();
    d.set_item("segments", rows_array(py, &rows)?)?;
    let classes: Vec<&str> =
        map.segments.iter().map(|s| if s.class == Class::Wall { "wall" } else { "door" }).collect();
    d.set_item("classes", classes)?;
    d.set_item("probabilities", PyArray1::from_vec(py, map.segments.iter().map(|s| s.probability).collect()))?;
    let doors = pyo3::types::PyList::empty(py);
    for door in &map.doors {
        let dd = PyDict::new(py);
        dd.set_item("hinge", (door.hinge.x, door.hinge.y))?;
        dd.set_item("width", door.width)?;
        dd.set_item("moved", door.moved)?;
        dd.set_item("angles", door.angles.clone())?;
        doors.append(dd)?;
    }
    d.set_item("doors", doors)?;
    d.set_item("rms", map.rms)?;
    if let Some(s) = scored {
        let sd = PyDict::new(py);
        sd.set_item("wall_precision", s.wall_precision)?;
        sd.set_item("wall_recall", s.wall_recall)?;
        sd.set_item("door_precision", s.door_precision)?;
        sd.set_item("door_recall_moved", s.door_recall_moved)?;
        sd.set_item("door_recall_never_moved", s.door_recall_never_moved)?;
        d.set_item("score", sd)?;
    }
    Ok(d)
}

/// A SLAM run: `dataset` is `victoria-park` (the bundled data), `sim:SEED`,
/// `robots:R:SEED` (R robots mapping the simulated field together), `world:DIFFICULTY:SEED` or
/// a folder in the Victoria Park CSV layout; `algo` `fastslam2`, `fastslam1`, `ekf` or
/// `tjtf[:width=W]`. Returns `trajectory` `[poses, 4]` (t, x, y, heading; one pose per scan,
/// of the robot that made it), `robots` `[poses]` (that robot), `landmarks` `[landmarks, 2]`,
/// `rms_gps_m`, `rms_truth_m` and `mean_nees` (None where the data set has no GPS or truth),
/// `scans` and `seconds`.
#[pyfunction]
#[pyo3(signature = (dataset="victoria-park", *, algo="fastslam2", particles=1, seed=1, backend=None, scans=None))]
fn slam<'py>(
    py: Python<'py>,
    dataset: &str,
    algo: &str,
    particles: usize,
    seed: u64,
    backend: Option<&str>,
    scans: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let algorithm: Algorithm = algo.parse().map_err(fail)?;
    let engine = engine(backend)?;
    let r = py
        .detach(|| {
            // The checkout's bundled data; a folder may be given instead.
            let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/victoria-park");
            let mut ds = bel::slam::source::open(dataset, None, &bundled)?;
            if let Some(n) = scans {
                ds = ds.first_scans(n);
            }
            let r = bel::slam::run::run(&engine, &ds, &RunConfig::new(algorithm, particles, seed), |_, _| {})?;
            Ok::<_, bel::BelError>((r, ds.scan_robots()))
        })
        .map_err(fail)?;
    let (r, robots) = r;
    let d = PyDict::new(py);
    let traj: Vec<Vec<f64>> = r.trajectory.iter().map(|(t, p)| vec![*t, p[0], p[1], p[2]]).collect();
    d.set_item("trajectory", rows_array(py, &traj)?)?;
    d.set_item("robots", robots)?;
    let lms: Vec<Vec<f64>> = r.landmarks.iter().map(|l| l.xy.to_vec()).collect();
    d.set_item("landmarks", rows_array(py, &lms)?)?;
    d.set_item("rms_gps_m", r.gps_fit.as_ref().map(|f| f.rms_m))?;
    d.set_item("rms_truth_m", r.rms_truth_m)?;
    d.set_item("mean_nees", r.mean_nees)?;
    d.set_item("scans", r.scans)?;
    d.set_item("seconds", r.seconds)?;
    Ok(d)
}

/// The nodes and weights of a quadrature rule for the standard normal in `dim` dimensions:
/// `gh:N` (Gauss-Hermite, N points per dimension), `ut3`, `stroud5` or `smolyak:K`, as
/// `bel infer --rule` takes them. Returns `(points [n, dim], weights [n])`.
#[pyfunction]
fn quadrature<'py>(py: Python<'py>, rule: &str, dim: usize) -> PyResult<Pair<'py, PyArray2<f64>>> {
    let rule: bel::quadrature::Rule = rule.parse().map_err(fail)?;
    let (points, weights) = py.detach(|| rule.points_and_weights(dim)).map_err(fail)?;
    let n = points.len();
    Ok((PyArray1::from_vec(py, points.concat()).reshape([n, dim])?, PyArray1::from_vec(py, weights)))
}

#[pymodule]
fn _bel(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("BelError", m.py().get_type::<BelError>())?;
    m.add_class::<Network>()?;
    m.add_function(wrap_pyfunction!(infer, m)?)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add_function(wrap_pyfunction!(track_runs, m)?)?;
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    m.add_function(wrap_pyfunction!(learn, m)?)?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(slam, m)?)?;
    m.add_function(wrap_pyfunction!(articulate, m)?)?;
    m.add_function(wrap_pyfunction!(object_map, m)?)?;
    m.add_function(wrap_pyfunction!(quadrature, m)?)?;
    Ok(())
}
