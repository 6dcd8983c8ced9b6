//! `bel infer`: exact inference on a discrete Bayesian network, a CLG network or a UAI Markov
//! network: posterior marginals, `log P(evidence)`, the most probable explanation, and batches of
//! evidence cases from a CSV file (JSON lines, one object per case); on Bayesian and CLG
//! networks also the anytime enumeration of discrete hypotheses and likelihood weighting
//! (`--method`).

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::{Map, Value, json};

use bel::Engine;
use bel::pgm::io::answer as answer_json;
use bel::pgm::io::cases::{Case, CaseReader, Vocabulary};
use bel::pgm::io::uai;
use bel::pgm::{
    BayesNet, ClgEvidence, ClgNet, Likelihoods, MarkovNet, Method, Model, Options, Query, most_probable_explanation,
    read_model,
};

use super::engine::EngineArgs;
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct InferArgs {
    /// The network: .bif, .xml/.xmlbif/.bifxml, .net (Hugin, discrete or CLG), .uai or .json
    /// (bel's CLG JSON), each optionally gzipped (.gz).
    pub network: PathBuf,
    /// Hard evidence, e.g. 'A=a,B=1.3': a state name (or index) for a discrete variable, a number
    /// for a continuous one. For a .uai model: 'variable=state' as indices.
    #[arg(long, allow_hyphen_values = true)]
    pub evidence: Option<String>,
    /// Soft evidence on discrete variables, one weight per state: 'A=0.2:0.8,B=1:0:0'.
    #[arg(long)]
    pub soft: Option<String>,
    /// For a .uai model, a UAI .evid file; otherwise a CSV of cases (header: variable names, an
    /// empty cell unobserved), answered as JSON lines, one object per case.
    #[arg(long)]
    pub evidence_file: Option<PathBuf>,
    /// Add the most probable explanation of the hard evidence (discrete networks).
    #[arg(long)]
    pub mpe: bool,
    /// json, csv, or the UAI competition's answers: uai-mar (marginals), uai-map (the most
    /// probable assignment), uai-pr (log10 of the probability of the evidence / Z(e)).
    #[arg(long, default_value = "json")]
    pub format: String,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// exact, enumerate:K (the K most probable discrete hypotheses a priori, with the bound on
    /// the posterior mass left out) or lw:N (likelihood weighting, N samples); Bayesian and CLG
    /// networks.
    #[arg(long, visible_alias = "algo", default_value = "exact")]
    pub method: String,
    /// Seed of likelihood weighting's samples.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Quadrature rule for softmax and nonlinear nodes: gh:N (Gauss-Hermite, N points per
    /// dimension), ut3 (unscented, degree 3), stroud5 (degree 5) or smolyak:K (sparse grid,
    /// degree 2K + 1).
    #[arg(long, default_value = "gh:20")]
    pub rule: String,
    /// With --method exact on a network with nonlinear nodes: re-linearise them this many
    /// times under their parents' posterior given the evidence (0: the prior linearisation).
    #[arg(long, default_value_t = 0)]
    pub relinearize: usize,
}

fn parse_rule(text: &str) -> CliResult<bel::quadrature::Rule> {
    text.parse().map_err(|e: bel::BelError| CliError::Usage(format!("--rule: {}", e.detail())))
}

/// What `--method` asks for.
fn parse_method(text: &str) -> CliResult<Method> {
    text.parse()
        .map_err(|_| CliError::Usage(format!("unknown --method {text:?}: exact, enumerate:K or lw:N (K, N > 0)")))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Json,
    Csv,
    UaiMar,
    UaiMap,
    UaiPr,
}

pub fn run(a: InferArgs) -> CliResult<()> {
    let format = match a.format.trim().to_ascii_lowercase().as_str() {
        "json" => Format::Json,
        "csv" => Format::Csv,
        "uai-mar" | "mar" => Format::UaiMar,
        "uai-map" | "map" => Format::UaiMap,
        "uai-pr" | "pr" => Format::UaiPr,
        other => {
            return Err(CliError::Usage(format!(
                "unknown --format {other:?}: use json, csv, uai-mar, uai-map or uai-pr"
            )));
        }
    };
    let model = read_model(&a.network)?;
    if a.mpe && format != Format::Json {
        return Err(CliError::Usage("--mpe is printed in JSON only: use --format json".into()));
    }
    let method = parse_method(&a.method)?;
    if method != Method::Exact && a.mpe {
        return Err(CliError::Usage("--mpe is exact: leave out --method or use --method exact".into()));
    }
    if a.relinearize > 0 && !(matches!(model, Model::Augmented(_)) && method == Method::Exact) {
        return Err(CliError::Usage("--relinearize is for --method exact (the augmented junction tree)".into()));
    }
    let options = Options { seed: a.seed, rule: parse_rule(&a.rule)?, relinearize: a.relinearize };
    let query = match (&model, method) {
        (Model::Markov(_), Method::Enumerate(_) | Method::LikelihoodWeighting(_)) => {
            return Err(CliError::Usage(
                "--method enumerate and lw take Bayesian and CLG networks, not .uai models".into(),
            ));
        }
        _ => Query::new(&model, method, options)?,
    };
    match &model {
        Model::Markov(net) => run_uai(&a, format, net, &query),
        Model::Discrete(net) if method == Method::Exact => run_discrete(&a, format, net, &query),
        // A discrete network is a CLG network without continuous nodes.
        Model::Discrete(discrete) => {
            let net = ClgNet { name: discrete.name.clone(), discrete: discrete.clone(), continuous: Vec::new() };
            let names = Vocabulary::of_clg(&net);
            answer_cases(clg_engine(&a, method)?, &a, format, &Model::Clg(net), &names, &query, Map::new())
        }
        Model::Clg(net) => {
            answer_cases(clg_engine(&a, method)?, &a, format, &model, &Vocabulary::of_clg(net), &query, Map::new())
        }
        Model::Augmented(net) => {
            let names = Vocabulary::of_augmented(net);
            answer_cases(a.engine.engine()?, &a, format, &model, &names, &query, augmented_json(&a))
        }
    }
}

/// `NAME=VALUE` items separated by commas.
fn pairs(spec: &str, flag: &str) -> CliResult<Vec<(String, String)>> {
    spec.split(',')
        .map(str::trim)
        .filter(|item| !item.is_empty())
        .map(|item| match item.split_once('=') {
            Some((name, value)) if !name.trim().is_empty() && !value.trim().is_empty() => {
                Ok((name.trim().to_string(), value.trim().to_string()))
            }
            _ => Err(CliError::Usage(format!("{flag}: expected NAME=VALUE, got {item:?}"))),
        })
        .collect()
}

fn soft_evidence(spec: &str) -> CliResult<Vec<(String, Vec<f64>)>> {
    pairs(spec, "--soft")?
        .into_iter()
        .map(|(name, weights)| {
            let w =
                weights.split(':').map(|x| x.trim().parse::<f64>()).collect::<Result<Vec<f64>, _>>().map_err(|_| {
                    CliError::Usage(format!("--soft {name}={weights}: expected weights separated by ':', e.g. 0.2:0.8"))
                })?;
            Ok((name, w))
        })
        .collect()
}

/// The case given by `--evidence` and `--soft`.
fn command_line_case(a: &InferArgs, names: &Vocabulary) -> CliResult<Case> {
    let mut case = match &a.evidence {
        Some(spec) => names.case(pairs(spec, "--evidence")?)?,
        None => Case::default(),
    };
    if let Some(spec) = &a.soft {
        case.soft = soft_evidence(spec)?;
    }
    Ok(case)
}

/// Cases a batch reads, answers and writes at a time: memory stays flat however many.
const CASE_CHUNK: usize = 4096;

fn emit(text: &str) -> CliResult<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|_| out.flush()).map_err(io_error(Path::new("<stdout>")))
}

fn pretty(v: &Value) -> String {
    format!("{}\n", serde_json::to_string_pretty(v).expect("JSON values serialise"))
}

fn mpe_json(net: &BayesNet, case: &Case) -> CliResult<Value> {
    if !case.soft.is_empty() {
        return Err(CliError::Usage("--mpe explains hard evidence only: leave out --soft".into()));
    }
    let e = most_probable_explanation(net, &case.hard_refs())?;
    let states: Map<String, Value> =
        net.variables.iter().zip(&e.states).map(|(v, &s)| (v.name.clone(), json!(v.states[s]))).collect();
    Ok(json!({"log_prob": e.log_prob, "states": states}))
}

fn csv_rows(net: &BayesNet, marginals: &[Vec<f64>]) -> String {
    let mut out = String::from("variable,state,probability\n");
    for (var, p) in net.variables.iter().zip(marginals) {
        for (s, p) in var.states.iter().zip(p) {
            out.push_str(&format!("{},{s},{p}\n", var.name));
        }
    }
    out
}

fn batch_format(format: Format) -> CliResult<()> {
    if format == Format::Json {
        Ok(())
    } else {
        Err(CliError::Usage("a CSV of cases is answered as JSON lines: use --format json".into()))
    }
}

fn run_discrete(a: &InferArgs, format: Format, net: &BayesNet, query: &Query) -> CliResult<()> {
    let names = Vocabulary::of_discrete(net);
    let base = command_line_case(a, &names)?;
    let jt = query.junction_tree().expect("an exact query on a discrete network has its junction tree");
    if let Some(file) = &a.evidence_file {
        batch_format(format)?;
        let engine = a.engine.engine()?;
        let mut cases = CaseReader::open(file, &names)?;
        let mut out = std::io::BufWriter::new(std::io::stdout().lock());
        let mut index = 0;
        loop {
            let mut likelihoods: Vec<Likelihoods> = Vec::with_capacity(CASE_CHUNK);
            let mut full = Vec::with_capacity(CASE_CHUNK);
            for read in cases.by_ref().take(CASE_CHUNK) {
                let (line, case) = read?;
                let mut c = base.clone();
                c.extend(&case);
                let l = jt
                    .likelihoods(&c.hard_refs(), &c.soft_refs())
                    .map_err(|e| CliError::Failed(format!("{}:{line}: {}", file.display(), e.detail())))?;
                likelihoods.push(l);
                full.push((line, c));
            }
            if full.is_empty() {
                break;
            }
            let results = jt.calibrate_batch(&engine, &likelihoods)?;
            for (result, (line, c)) in results.iter().zip(&full) {
                let value = match result {
                    Some(cal) => {
                        let mut m = Map::new();
                        m.insert("case".into(), json!(index));
                        m.extend(answer_json::discrete(net, cal.log_prob_evidence, &cal.marginals));
                        if a.mpe {
                            m.insert("mpe".into(), mpe_json(net, c)?);
                        }
                        Value::Object(m)
                    }
                    None => json!({"case": index, "error": format!(
                        "line {line}: the evidence is impossible: P(evidence) = 0")}),
                };
                json_line(&mut out, &value)?;
                index += 1;
            }
        }
        return out.flush().map_err(io_error(Path::new("<stdout>")));
    }
    let cal = query.answer(&Engine::cpu(), &clg_evidence(&base))?;
    match format {
        Format::Json => {
            let mut m = answer_json::discrete(net, cal.log_prob_evidence, &cal.marginals);
            if a.mpe {
                m.insert("mpe".into(), mpe_json(net, &base)?);
            }
            emit(&pretty(&Value::Object(m)))
        }
        Format::Csv => emit(&csv_rows(net, &cal.marginals)),
        Format::UaiMar => emit(&uai::write_marginals(&cal.marginals)),
        Format::UaiMap => {
            if !base.soft.is_empty() {
                return Err(CliError::Usage("--format uai-map explains hard evidence only: leave out --soft".into()));
            }
            emit(&uai::write_map(&most_probable_explanation(net, &base.hard_refs())?.states))
        }
        Format::UaiPr => emit(&uai::write_pr(cal.log_prob_evidence)),
    }
}

/// A CLG network's engine: only likelihood weighting's random numbers run on a backend.
fn clg_engine(a: &InferArgs, method: Method) -> CliResult<Engine> {
    if matches!(method, Method::LikelihoodWeighting(_)) { a.engine.engine() } else { Ok(Engine::cpu()) }
}

fn clg_evidence(c: &Case) -> ClgEvidence {
    ClgEvidence { discrete: c.hard.clone(), soft: c.soft.clone(), continuous: c.continuous.clone() }
}

/// What `bel infer` adds to an augmented network's answer: the method and rule it was given.
fn augmented_json(a: &InferArgs) -> Map<String, Value> {
    let mut extra = Map::new();
    extra.insert("method".into(), json!(a.method));
    if !a.method.starts_with("lw:") {
        extra.insert("rule".into(), json!(a.rule));
    }
    extra
}

/// Answers the command line's case, or each case of `--evidence-file` as a JSON line, with
/// `infer` (the posterior and what its method adds to the JSON).
fn answer_cases(
    engine: Engine,
    a: &InferArgs,
    format: Format,
    model: &Model,
    names: &Vocabulary,
    query: &Query,
    extra: Map<String, Value>,
) -> CliResult<()> {
    let infer = |c: &Case| -> bel::Result<Map<String, Value>> {
        let answer = query.answer(&engine, &clg_evidence(c))?;
        let mut m = answer_json::answer(model, query.method(), &answer);
        m.extend(extra.clone());
        Ok(m)
    };
    if a.mpe {
        return Err(CliError::Usage("--mpe needs a discrete network; this one has continuous nodes".into()));
    }
    if matches!(format, Format::UaiMar | Format::UaiMap | Format::UaiPr) {
        return Err(CliError::Usage("the --format uai-* answers are for exact inference on a discrete network".into()));
    }
    let base = command_line_case(a, names)?;
    if let Some(file) = &a.evidence_file {
        batch_format(format)?;
        let mut out = std::io::BufWriter::new(std::io::stdout().lock());
        for (i, read) in CaseReader::open(file, names)?.enumerate() {
            let (line, case) = read?;
            let mut c = base.clone();
            c.extend(&case);
            let value = match infer(&c) {
                Ok(answer) => {
                    let mut m = Map::new();
                    m.insert("case".into(), json!(i));
                    m.extend(answer);
                    Value::Object(m)
                }
                Err(e) => json!({"case": i, "error": format!("line {line}: {}", e.detail())}),
            };
            json_line(&mut out, &value)?;
        }
        return out.flush().map_err(io_error(Path::new("<stdout>")));
    }
    let m = infer(&base)?;
    match format {
        Format::Json => emit(&pretty(&Value::Object(m))),
        _ => emit(&csv_of_json(&m)),
    }
}

/// A JSON number as Rust prints the f64 (`0`, not `0.0`), as the CSV always had it.
fn number(v: &Value) -> String {
    v.as_f64().map_or_else(|| v.to_string(), |x| x.to_string())
}

/// One JSON value on a line of `out`.
fn json_line(out: &mut impl Write, value: &Value) -> CliResult<()> {
    serde_json::to_writer(&mut *out, value).map_err(|e| CliError::Failed(format!("<stdout>: {e}")))?;
    out.write_all(b"\n").map_err(io_error(Path::new("<stdout>")))
}

/// The CSV form of an answer's JSON: a `variable,state,probability` row per state of every
/// discrete and softmax node, and `name,mean,x` and `name,variance,y` rows per continuous and
/// nonlinear one. Made from the JSON so that the two formats always name the same nodes.
fn csv_of_json(m: &Map<String, Value>) -> String {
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

fn run_uai(a: &InferArgs, format: Format, net: &MarkovNet, query: &Query) -> CliResult<()> {
    if a.soft.is_some() {
        return Err(CliError::Usage("--soft is not available for .uai models: give --evidence by index".into()));
    }
    let mut evidence = match &a.evidence_file {
        Some(f) => uai::read_evidence(f)?,
        None => Vec::new(),
    };
    if let Some(spec) = &a.evidence {
        for (v, s) in pairs(spec, "--evidence")? {
            match (v.parse::<usize>(), s.parse::<usize>()) {
                (Ok(v), Ok(s)) => evidence.push((v, s)),
                _ => {
                    return Err(CliError::Usage(format!(
                        "--evidence {v}={s}: a .uai model's variables and states are indices, e.g. 3=1"
                    )));
                }
            }
        }
    }
    let hard = evidence.iter().map(|&(v, s)| (v.to_string(), s.to_string())).collect();
    let cal = query.answer(&Engine::cpu(), &ClgEvidence { discrete: hard, ..ClgEvidence::default() })?;
    let names = net.index_names();
    match format {
        Format::Json => {
            let mut doc = answer_json::discrete(&names, cal.log_prob_evidence, &cal.marginals);
            if a.mpe {
                // The competition's MAP task: the states by index, and the log of the
                // unnormalised product of the factors there.
                let mpe = net.most_probable_explanation(&evidence)?;
                doc.insert("mpe".into(), serde_json::json!({ "log_prob": mpe.log_prob, "states": mpe.states }));
            }
            emit(&pretty(&Value::Object(doc)))
        }
        Format::Csv => emit(&csv_rows(&names, &cal.marginals)),
        Format::UaiMar => emit(&uai::write_marginals(&cal.marginals)),
        // The competition's MAP task: the states of the largest product of the factors.
        Format::UaiMap => emit(&uai::write_map(&net.most_probable_explanation(&evidence)?.states)),
        // `ln Z(e)`: the log of the factors' product summed over what agrees with the evidence.
        Format::UaiPr => emit(&uai::write_pr(cal.log_prob_evidence)),
    }
}
