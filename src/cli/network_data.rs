//! `bel sample` and `bel learn` on a network without time (a file `bel infer` reads): forward
//! sampling of discrete, CLG and augmented networks, and learning the CPTs of a discrete one.
//! The commands' DBN forms are in [`super::track`]; this module only parses, dispatches to
//! `bel::pgm` and writes.

use std::io::Write;
use std::path::{Path, PathBuf};

use bel::pgm::io::cases::{CaseReader, Vocabulary};
use bel::pgm::io::{bif, json, source};
use bel::pgm::learn::{StructureOptions, structural_hamming};
use bel::pgm::{AugmentedClg, BayesNet, ClgNet, Model, ParameterOptions, Start, forward_samples, learn_parameters_on};
use serde_json::Value;

use super::track::{LearnArgs, NetworkFormat, SampleArgs, create, write_error};
use super::{CliError, CliResult, io_error};

/// The network at `name` when it is a file of a static network: any format `bel infer`
/// reads, a JSON file counting as one unless it has a DBN's `variables` or `nodes_per_slice`.
/// `None` for a DBN file or a built-in model's name.
pub fn network(name: &str) -> CliResult<Option<Model>> {
    let path = Path::new(name);
    if !path.is_file() {
        return Ok(None);
    }
    if source::format_extension(path).as_deref() == Some("json") {
        let text = source::read_text(path)?;
        let dbn = serde_json::from_str::<Value>(&text)
            .is_ok_and(|v| v.get("variables").is_some() || v.get("nodes_per_slice").is_some());
        if dbn {
            return Ok(None);
        }
    }
    Ok(Some(bel::pgm::read_model(path)?))
}

/// Checks `--missing` before any work.
pub fn check_missing(missing: f64) -> CliResult<()> {
    if (0.0..=1.0).contains(&missing) {
        Ok(())
    } else {
        Err(CliError::Usage(format!("--missing is a share of cells in [0, 1], got {missing}")))
    }
}

/// `bel sample NETWORK`: `--cases` joint draws by forward sampling, one CSV row each (state
/// names, and numbers for continuous variables), a share `--missing` of cells left empty.
pub fn sample(a: &SampleArgs, model: Model) -> CliResult<()> {
    check_missing(a.missing)?;
    if a.sequences != 1 || a.all || a.scenario.is_some() {
        return Err(CliError::Usage(
            "--sequences, --all and --scenario are for DBNs; a network's cases are set by --cases".into(),
        ));
    }
    let net = match model {
        Model::Discrete(discrete) => AugmentedClg {
            clg: ClgNet { name: discrete.name.clone(), discrete, continuous: Vec::new() },
            softmax: Vec::new(),
            nonlinear: Vec::new(),
        },
        Model::Clg(clg) => AugmentedClg { clg, softmax: Vec::new(), nonlinear: Vec::new() },
        Model::Augmented(net) => net,
        Model::Markov(_) => {
            return Err(CliError::Usage(
                "a Markov network (UAI MARKOV) has no order to sample it forwards in: give a Bayesian network".into(),
            ));
        }
    };
    // Draws are identical on every backend (Philox), so the CPU makes them.
    let draws = forward_samples(&bel::Engine::cpu(), &net, a.cases, a.seed)?;
    let discrete = &net.clg.discrete.variables;
    let mut header: Vec<&str> = discrete.iter().map(|v| v.name.as_str()).collect();
    header.extend(net.softmax.iter().map(|s| s.name.as_str()));
    header.extend((0..net.continuous_len()).map(|j| net.continuous_name(j)));
    let (out_name, sink) = a.sink()?;
    let mut w = csv::Writer::from_writer(sink);
    let csv_error = |e: csv::Error| CliError::Failed(format!("{}: {e}", out_name.display()));
    w.write_record(&header).map_err(csv_error)?;
    for (i, d) in draws.iter().enumerate() {
        let cells = d
            .discrete
            .iter()
            .zip(discrete)
            .map(|(&s, v)| v.states[s].clone())
            .chain(d.softmax.iter().zip(&net.softmax).map(|(&s, n)| n.states[s].clone()))
            .chain(d.continuous.iter().map(|x| x.to_string()))
            .enumerate()
            .map(|(c, cell)| if bel::pgm::blanked(a.seed, a.missing, i as u64, c) { String::new() } else { cell });
        w.write_record(cells).map_err(csv_error)?;
    }
    w.flush().map_err(io_error(&out_name))
}

/// `bel learn NETWORK DATA --out DIR`: the CPTs of a discrete network from a cases CSV (the
/// evidence CSV of `bel infer`: a header naming any of the variables, an empty cell missing),
/// in closed form when nothing is missing and by EM otherwise, written as learned.bif or
/// learned.json (`--format`) beside metrics.json.
pub fn learn(a: &LearnArgs, model: Model) -> CliResult<()> {
    let structure: BayesNet = match model {
        Model::Discrete(net) => net,
        _ => {
            return Err(CliError::Usage(format!(
                "{}: bel learn learns discrete Bayesian networks (and DBNs); this network has continuous or Markov parts",
                a.model
            )));
        }
    };
    if a.e_step != "exact" {
        return Err(CliError::Usage(format!(
            "--e-step {}: a network's E-step is its junction tree; Boyen-Koller E-steps are for DBNs",
            a.e_step
        )));
    }
    if a.structure {
        return learn_structure(a, &structure);
    }
    if a.online {
        return Err(CliError::Usage("--online is EM on DBN sequences; a network's cases are learned in batch".into()));
    }
    let start = match a.start.as_str() {
        "given" => Start::Given,
        "uniform" => Start::Uniform,
        "random" => Start::Random(a.seed),
        other => return Err(CliError::Usage(format!("--start {other}: use given, uniform or random"))),
    };
    super::writable_dir(&a.out)?;
    let data = read_cases(&a.data, &structure)?;
    let opts = ParameterOptions { pseudo_count: a.pseudo_count, iterations: a.iterations, start, ..Default::default() };
    let engine = a.engine.engine()?;
    let learned = learn_parameters_on(&engine, &structure, &data, &opts)?;
    let net_path = write_network(&learned.net, &a.out, a.format.unwrap_or(NetworkFormat::Bif))?;
    let metrics = serde_json::json!({
        "cases": data.len(),
        "incomplete_cases": learned.incomplete_cases,
        "iterations": learned.iterations,
        "converged": learned.converged,
        "log_likelihood": learned.log_likelihoods,
        "pseudo_count": a.pseudo_count,
        "start": a.start,
        "backend": engine.describe(),
    });
    let metrics_path = write_metrics(&a.out, &metrics)?;
    let first = learned.log_likelihoods.first().copied().unwrap_or(f64::NAN);
    let last = learned.log_likelihoods.last().copied().unwrap_or(f64::NAN);
    let how = if a.iterations == 0 {
        format!("as given (no iteration asked), log-likelihood {last:.4}")
    } else if learned.incomplete_cases == 0 {
        format!("in closed form, log-likelihood {last:.4}")
    } else {
        format!(
            "by EM ({} cases with missing values): {} iterations{}, log-likelihood {first:.4} -> {last:.4}",
            learned.incomplete_cases,
            learned.iterations,
            if learned.converged { "" } else { " (the limit, not converged)" }
        )
    };
    say!(
        "learned {} CPTs from {} cases {how}; wrote {}, {}",
        learned.net.cpts.len(),
        data.len(),
        net_path.display(),
        metrics_path.display()
    );
    Ok(())
}

/// `metrics` as `dir/metrics.json`; the path written.
pub(super) fn write_metrics(dir: &Path, metrics: &Value) -> CliResult<PathBuf> {
    let path = dir.join("metrics.json");
    let text = serde_json::to_string_pretty(metrics).map_err(|e| CliError::Failed(e.to_string()))?;
    std::fs::write(&path, text).map_err(io_error(&path))?;
    Ok(path)
}

/// `net` as `dir/learned.bif` or `dir/learned.json`; the path written.
fn write_network(net: &BayesNet, dir: &Path, format: NetworkFormat) -> CliResult<PathBuf> {
    let (path, text) = match format {
        NetworkFormat::Bif => (dir.join("learned.bif"), bif::write(net)?),
        NetworkFormat::Json => (dir.join("learned.json"), json::bayes_net_to_json(net)?),
    };
    let mut f = create(&path)?;
    f.write_all(text.as_bytes()).map_err(write_error(&path))?;
    f.flush().map_err(io_error(&path))?;
    Ok(path)
}

/// A cases CSV as rows of state indices over `net`'s variables, `None` where a cell is empty
/// or the column absent.
fn read_cases(path: &Path, net: &BayesNet) -> CliResult<Vec<Vec<Option<usize>>>> {
    let names = Vocabulary::of_discrete(net);
    let mut data = Vec::new();
    for read in CaseReader::open(path, &names)? {
        let (_, case) = read?;
        let mut row = vec![None; net.variables.len()];
        for (name, state) in &case.discrete {
            // The reader checked both names against the network.
            let v = net.variable_index(name).expect("a checked column");
            row[v] = net.variables[v].state_index(state);
        }
        data.push(row);
    }
    Ok(data)
}

/// The structure search `bel learn --structure` asks for (a network's or a DBN's).
pub(super) fn structure_options(a: &LearnArgs) -> CliResult<StructureOptions> {
    let score = bel::pgm::learn::structure::Score::parse(&a.score).map_err(|e| CliError::Usage(e.detail()))?;
    Ok(StructureOptions {
        score,
        max_parents: a.max_parents,
        restarts: a.restarts,
        iterations: a.iterations.min(50),
        pseudo_count: a.pseudo_count,
        seed: a.seed,
        ..StructureOptions::default()
    })
}

/// `bel learn NETWORK DATA --structure --out DIR`: structural EM over NETWORK's variables;
/// writes the learned network, its graph against NETWORK's (learned.dot, and drawn as
/// learned.svg and learned.png) and metrics.json (its score, log-likelihood, seconds, and the
/// structural Hamming distance to NETWORK's own graph).
fn learn_structure(a: &LearnArgs, truth: &BayesNet) -> CliResult<()> {
    super::writable_dir(&a.out)?;
    let data = read_cases(&a.data, truth)?;
    let opts = structure_options(a)?;
    let score = opts.score;
    let start = std::time::Instant::now();
    let learned = bel::pgm::learn_structure(&truth.variables, &data, &opts)?;
    let seconds = start.elapsed().as_secs_f64();
    let graph = |n: &BayesNet| n.cpts.iter().map(|c| c.parents.clone()).collect::<Vec<_>>();
    let shd = structural_hamming(&graph(&learned.net), &graph(truth));
    let true_ll = bel::pgm::data_log_likelihood(truth, &data)?;
    let test = a.test.as_ref().map(|path| read_cases(path, truth)).transpose()?;
    // A hidden variable found is the learned network's last, missing from every test case.
    let held_out = |net: &BayesNet| {
        test.as_ref()
            .map(|t| {
                let padded: Vec<_> =
                    t.iter().map(|r| [r.as_slice(), &vec![None; net.variables.len() - r.len()]].concat()).collect();
                bel::pgm::data_log_likelihood(net, &padded).map_err(|e| {
                    CliError::Failed(format!(
                        "--test data under {}: {} (a --pseudo-count above 0 keeps every case possible)",
                        net.name,
                        e.detail()
                    ))
                })
            })
            .transpose()
    };
    // NETWORK's own graph scored as the search scores: on the data when it is complete, else
    // on the last E-step's completions (not kept), so only for complete data.
    let true_score = data.iter().all(|r| r.iter().all(Option::is_some)).then(|| {
        let counts = bel::pgm::learn::structure::Counts::from_rows(
            data.iter().map(|r| (r.iter().map(|s| s.expect("complete")).collect(), 1.0)),
        );
        bel::pgm::learn::structure::structure_score(&truth.cardinalities(), &graph(truth), &counts, score)
    });
    let hidden = if a.hidden { bel::pgm::learn::hidden::discover_hidden(&learned.net, &data, &opts)? } else { None };
    let mut net = hidden.as_ref().map_or_else(|| learned.net.clone(), |h| h.net.clone());
    net.name = format!("{}_learned", truth.name);
    let bif_path = write_network(&net, &a.out, a.format.unwrap_or(NetworkFormat::Bif))?;
    let dot_path = a.out.join("learned.dot");
    std::fs::write(&dot_path, compared_dot(&net, truth)).map_err(io_error(&dot_path))?;
    let arcs = |g: Vec<Vec<usize>>| g.iter().map(Vec::len).sum::<usize>();
    let metrics = serde_json::json!({
        "cases": data.len(),
        "incomplete_cases": data.iter().filter(|r| r.iter().any(Option::is_none)).count(),
        "arcs": arcs(graph(&learned.net)),
        "true_arcs": arcs(graph(truth)),
        "structural_hamming_distance": shd,
        "score": a.score,
        "score_value": learned.score,
        "true_score_value": true_score,
        "log_likelihood": learned.log_likelihood,
        "true_log_likelihood": true_ll,
        "test_cases": test.as_ref().map(Vec::len),
        "held_out_log_likelihood": held_out(&net)?,
        "true_held_out_log_likelihood": held_out(truth)?,
        "iterations": learned.iterations.len(),
        "seconds": seconds,
        "hidden": hidden.as_ref().map(|h| {
            let v = h.net.variables.last().expect("the hidden variable is last");
            serde_json::json!({
                "name": v.name,
                "states": v.states.len(),
                "children": h.members.iter().map(|&m| h.net.variables[m].name.clone()).collect::<Vec<_>>(),
                "observed_bic_without": h.bic_without,
                "observed_bic_with": h.bic_with,
            })
        }),
        "hidden_searched": a.hidden,
    });
    let metrics_path = write_metrics(&a.out, &metrics)?;
    let (svg_path, png_path) = (a.out.join("learned.svg"), a.out.join("learned.png"));
    super::graph_picture::write_compared_graph(&svg_path, &png_path, &net, truth)?;
    let found = match (&hidden, a.hidden) {
        (Some(h), _) => format!(
            "; a hidden parent of {} ({} states) raises the BIC from {:.1} to {:.1}",
            metrics["hidden"]["children"].as_array().map_or(0, Vec::len),
            h.net.variables.last().map_or(0, |v| v.states.len()),
            h.bic_without,
            h.bic_with
        ),
        (None, true) => "; no hidden variable raises the BIC".into(),
        (None, false) => String::new(),
    };
    say!(
        "learned {} arcs ({} in the given network, SHD {shd}) from {} cases in {seconds:.2} s{found}; wrote {}, {}",
        metrics["arcs"],
        metrics["true_arcs"],
        data.len(),
        bif_path.display(),
        metrics_path.display()
    );
    Ok(())
}

/// The learned graph in Graphviz DOT against NETWORK's own (`dot -Tpng learned.dot`): arcs of
/// both solid, learned only red, reversed orange, missed dashed grey; a hidden variable found
/// (not in NETWORK) is a dashed node.
pub(super) fn compared_dot(learned: &BayesNet, truth: &BayesNet) -> String {
    let name = |n: &BayesNet, v: usize| n.variables[v].name.clone();
    let arcs = |n: &BayesNet| -> Vec<(String, String)> {
        n.cpts.iter().flat_map(|c| c.parents.iter().map(|&p| (name(n, p), name(n, c.child)))).collect()
    };
    let (got, want) = (arcs(learned), arcs(truth));
    let mut dot = format!("digraph \"{}\" {{\n  node [shape=ellipse];\n", learned.name);
    for v in &learned.variables {
        let hidden = truth.variable_index(&v.name).is_none();
        dot.push_str(&format!("  \"{}\"{};\n", v.name, if hidden { " [style=dashed]" } else { "" }));
    }
    for (p, c) in &got {
        let style = if want.contains(&(p.clone(), c.clone())) {
            ""
        } else if want.contains(&(c.clone(), p.clone())) {
            " [color=orange]"
        } else {
            " [color=red]"
        };
        dot.push_str(&format!("  \"{p}\" -> \"{c}\"{style};\n"));
    }
    for (p, c) in &want {
        if !got.contains(&(p.clone(), c.clone())) && !got.contains(&(c.clone(), p.clone())) {
            dot.push_str(&format!("  \"{p}\" -> \"{c}\" [style=dashed, color=grey];\n"));
        }
    }
    dot.push_str("}\n");
    dot
}
