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
use bel::pgm::io::cases::{CaseReader, Vocabulary, pairs};
use bel::pgm::io::uai;
use bel::pgm::{Answer, BayesNet, ClgEvidence, Method, Model, Options, Query, most_probable_explanation, read_model};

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

fn parse_format(text: &str) -> CliResult<Format> {
    match text.trim().to_ascii_lowercase().as_str() {
        "json" => Ok(Format::Json),
        "csv" => Ok(Format::Csv),
        "uai-mar" | "mar" => Ok(Format::UaiMar),
        "uai-map" | "map" => Ok(Format::UaiMap),
        "uai-pr" | "pr" => Ok(Format::UaiPr),
        other => Err(CliError::Usage(format!("unknown --format {other:?}: use json, csv, uai-mar, uai-map or uai-pr"))),
    }
}

/// Refuses combinations of flags that no model and method answer.
fn check_flags(a: &InferArgs, format: Format, model: &Model, method: Method) -> CliResult<()> {
    let usage = |m: &str| Err(CliError::Usage(m.into()));
    let discrete = matches!(model, Model::Discrete(_) | Model::Markov(_));
    let uai_format = matches!(format, Format::UaiMar | Format::UaiMap | Format::UaiPr);
    if a.mpe && format != Format::Json {
        return usage("--mpe is printed in JSON only: use --format json");
    }
    if method != Method::Exact && a.mpe {
        return usage("--mpe is exact: leave out --method or use --method exact");
    }
    if a.mpe && !discrete {
        return usage("--mpe needs a discrete network; this one has continuous nodes");
    }
    if uai_format && !(discrete && method == Method::Exact) {
        return usage("the --format uai-* answers are for exact inference on a discrete network");
    }
    if a.relinearize > 0 && !(matches!(model, Model::Augmented(_)) && method == Method::Exact) {
        return usage("--relinearize is for --method exact (the augmented junction tree)");
    }
    if matches!(model, Model::Markov(_)) && method != Method::Exact {
        return usage("--method enumerate and lw take Bayesian and CLG networks, not .uai models");
    }
    if a.evidence_file.is_some() && format != Format::Json && !matches!(model, Model::Markov(_)) {
        return usage("a CSV of cases is answered as JSON lines: use --format json");
    }
    Ok(())
}

pub fn run(a: InferArgs) -> CliResult<()> {
    let format = parse_format(&a.format)?;
    let model = read_model(&a.network)?;
    let method = parse_method(&a.method)?;
    check_flags(&a, format, &model, method)?;
    let options = Options { seed: a.seed, rule: parse_rule(&a.rule)?, relinearize: a.relinearize };
    let query = Query::new(&model, method, options)?;
    let engine = if query.uses_engine() { a.engine.engine()? } else { Engine::cpu() };
    if matches!(model, Model::Markov(_)) {
        return run_uai(&a, format, &model, &query);
    }
    let names = Vocabulary::of_model(&model);
    let base = names.parse(a.evidence.as_deref(), a.soft.as_deref()).map_err(|e| CliError::Usage(e.detail()))?;
    let to_json = |case: &ClgEvidence, answer: &Answer| -> CliResult<Map<String, Value>> {
        let mut m = answer_json::answer(&model, method, answer);
        if matches!(model, Model::Augmented(_)) {
            m.insert("method".into(), json!(a.method));
            if !matches!(method, Method::LikelihoodWeighting(_)) {
                m.insert("rule".into(), json!(a.rule));
            }
        }
        if let (true, Model::Discrete(net)) = (a.mpe, &model) {
            m.insert("mpe".into(), mpe_json(net, case)?);
        }
        Ok(m)
    };
    if let Some(file) = &a.evidence_file {
        return answer_file(file, &names, &base, |cases| Ok(query.answer_batch(&engine, cases)?), to_json);
    }
    let answer = query.answer(&engine, &base)?;
    match (format, &model) {
        (Format::Json, _) => emit(&pretty(&Value::Object(to_json(&base, &answer)?))),
        (Format::Csv, _) => emit(&answer_json::csv(&answer_json::answer(&model, method, &answer))),
        (_, Model::Discrete(net)) => emit(&uai_answer(format, &answer, || {
            if !base.soft.is_empty() {
                return Err(CliError::Usage("--format uai-map explains hard evidence only: leave out --soft".into()));
            }
            Ok(most_probable_explanation(net, &base.hard_refs())?.states)
        })?),
        _ => unreachable!("check_flags keeps the uai-* formats to discrete networks"),
    }
}

/// Cases a batch reads, answers and writes at a time: memory stays flat however many.
const CASE_CHUNK: usize = 4096;

/// Answers each case of the CSV `file` (on top of the command line's `base`) as a JSON line,
/// `CASE_CHUNK` cases to a batch; a case that cannot be answered gets an `error` line.
fn answer_file(
    file: &Path,
    names: &Vocabulary,
    base: &ClgEvidence,
    batch: impl Fn(&[ClgEvidence]) -> CliResult<Vec<bel::Result<Answer>>>,
    to_json: impl Fn(&ClgEvidence, &Answer) -> CliResult<Map<String, Value>>,
) -> CliResult<()> {
    let mut cases = CaseReader::open(file, names)?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut index = 0;
    loop {
        let mut lines = Vec::with_capacity(CASE_CHUNK);
        let mut chunk = Vec::with_capacity(CASE_CHUNK);
        for read in cases.by_ref().take(CASE_CHUNK) {
            let (line, case) = read?;
            let mut c = base.clone();
            c.extend(&case);
            lines.push(line);
            chunk.push(c);
        }
        if chunk.is_empty() {
            return out.flush().map_err(io_error(Path::new("<stdout>")));
        }
        for ((answer, case), line) in batch(&chunk)?.into_iter().zip(&chunk).zip(lines) {
            let value = match answer {
                Ok(answer) => {
                    let mut m = Map::new();
                    m.insert("case".into(), json!(index));
                    m.extend(to_json(case, &answer)?);
                    Value::Object(m)
                }
                Err(e) => json!({"case": index, "error": format!("line {line}: {}", e.detail())}),
            };
            serde_json::to_writer(&mut out, &value).map_err(|e| CliError::Failed(format!("<stdout>: {e}")))?;
            out.write_all(b"\n").map_err(io_error(Path::new("<stdout>")))?;
            index += 1;
        }
    }
}

fn emit(text: &str) -> CliResult<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|_| out.flush()).map_err(io_error(Path::new("<stdout>")))
}

fn pretty(v: &Value) -> String {
    format!("{}\n", serde_json::to_string_pretty(v).expect("JSON values serialise"))
}

fn mpe_json(net: &BayesNet, case: &ClgEvidence) -> CliResult<Value> {
    if !case.soft.is_empty() {
        return Err(CliError::Usage("--mpe explains hard evidence only: leave out --soft".into()));
    }
    let e = most_probable_explanation(net, &case.hard_refs())?;
    let states: Map<String, Value> =
        net.variables.iter().zip(&e.states).map(|(v, &s)| (v.name.clone(), json!(v.states[s]))).collect();
    Ok(json!({"log_prob": e.log_prob, "states": states}))
}

/// The UAI competition's answer files: MAR (the marginals), MAP (the most probable states,
/// from `map`) and PR (`log10` of the probability of the evidence, or of Z(e)).
fn uai_answer(format: Format, answer: &Answer, map: impl FnOnce() -> CliResult<Vec<usize>>) -> CliResult<String> {
    Ok(match format {
        Format::UaiMar => uai::write_marginals(&answer.marginals),
        Format::UaiMap => uai::write_map(&map()?),
        _ => uai::write_pr(answer.log_prob_evidence),
    })
}

/// A .uai model: evidence by index, from `--evidence` and a UAI `.evid` file (`--evidence-file`).
fn run_uai(a: &InferArgs, format: Format, model: &Model, query: &Query) -> CliResult<()> {
    let Model::Markov(net) = model else { unreachable!("run calls run_uai on Markov networks") };
    if a.soft.is_some() {
        return Err(CliError::Usage("--soft is not available for .uai models: give --evidence by index".into()));
    }
    let mut evidence = match &a.evidence_file {
        Some(f) => uai::read_evidence(f)?,
        None => Vec::new(),
    };
    for (v, s) in pairs(a.evidence.as_deref().unwrap_or_default()).map_err(|e| CliError::Usage(e.detail()))? {
        match (v.parse::<usize>(), s.parse::<usize>()) {
            (Ok(v), Ok(s)) => evidence.push((v, s)),
            _ => {
                return Err(CliError::Usage(format!(
                    "--evidence {v}={s}: a .uai model's variables and states are indices, e.g. 3=1"
                )));
            }
        }
    }
    let hard = evidence.iter().map(|&(v, s)| (v.to_string(), s.to_string())).collect();
    let answer = query.answer(&Engine::cpu(), &ClgEvidence { discrete: hard, ..ClgEvidence::default() })?;
    let doc = answer_json::answer(model, Method::Exact, &answer);
    match format {
        Format::Json if a.mpe => {
            // The competition's MAP task: the states by index, and the log of the
            // unnormalised product of the factors there.
            let mpe = net.most_probable_explanation(&evidence)?;
            let mut doc = doc;
            doc.insert("mpe".into(), json!({ "log_prob": mpe.log_prob, "states": mpe.states }));
            emit(&pretty(&Value::Object(doc)))
        }
        Format::Json => emit(&pretty(&Value::Object(doc))),
        Format::Csv => emit(&answer_json::csv(&doc)),
        // MAP: the states of the largest product of the factors; PR: `ln Z(e)`, the log of
        // the factors' product summed over what agrees with the evidence.
        _ => emit(&uai_answer(format, &answer, || Ok(net.most_probable_explanation(&evidence)?.states))?),
    }
}
