//! `bel bench infer`: junction-tree compile and propagation times per network, single cases
//! and batches of sampled evidence on each backend, beside pyAgrum run in the same process
//! tree (`--peer`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use bel::pgm::io::{bif, uai};
use bel::pgm::{JunctionTree, Likelihoods};
use bel::{Backend, Engine};

use super::{CliError, CliResult, Which, machine, median_timed, python_peer, write_outputs};

#[derive(Args, Debug)]
pub struct InferBenchArgs {
    /// Networks: names of bundled BIF files (data/bayesian-networks/<name>.bif[.gz]) or UAI
    /// problems (data/uai2014/<name>.uai), or paths.
    #[arg(long, value_delimiter = ',', default_values_t = [
        "alarm", "hailfinder", "insurance", "water", "win95pts", "andes", "pigs", "pathfinder", "munin1",
        "Grids_12", "Pedigree_12", "Segmentation_11", "Segmentation_12", "CSP_12",
    ].map(String::from))]
    networks: Vec<String>,
    /// Backends for the batches (single cases always run on the CPU twin in f64).
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// Evidence cases per batch (fewer where one case would make the batch take longer than
    /// `--batch-seconds`).
    #[arg(long, default_value_t = 1000)]
    batch: usize,
    /// The longest a batch may take (s): larger networks get smaller batches.
    #[arg(long, default_value_t = 5.0)]
    batch_seconds: f64,
    /// Timed repetitions of compile and of single propagation (the median is reported).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Also time pyAgrum's LazyPropagation (benches/peers/pyagrum_infer.py; needs `pip install
    /// pyagrum`) on the BIF networks, in this run.
    #[arg(long)]
    peer: bool,
    /// Folder for bench_infer.json and bench_infer.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct InferRow {
    network: String,
    variables: usize,
    cliques: usize,
    largest_clique_entries: usize,
    compile_ms: f64,
    propagate_ms: f64,
    all_posteriors_ms: f64,
    pyagrum_ms: Option<f64>,
    speedup_vs_pyagrum: Option<f64>,
    backend: String,
    batch_cases: usize,
    batch_cases_per_second: Option<f64>,
    error: Option<String>,
}

/// The last result and the median milliseconds of `reps` runs after one untimed run, as the
/// pyAgrum script times its own. A first run pays for faulting its memory in: on the 2-core
/// VM, pigs' first compile after the machine idled took 30-43 ms where the next ones took
/// 5-7 ms, and a median of 5 kept such a start about one run in three.
fn timed<T>(reps: usize, f: impl FnMut() -> bel::Result<T>) -> bel::Result<(T, f64)> {
    median_timed(reps, true, f).map(|(out, s)| (out, s * 1e3))
}

/// A network to bench: its file and how to compile it.
enum Source {
    Bif(PathBuf),
    Uai(PathBuf),
}

fn locate(name: &str) -> CliResult<Source> {
    let path = Path::new(name);
    if path.exists() {
        return Ok(if name.ends_with(".uai") { Source::Uai(path.into()) } else { Source::Bif(path.into()) });
    }
    for candidate in [format!("bayesian-networks/{name}.bif"), format!("bayesian-networks/{name}.bif.gz")] {
        let candidate = crate::cli::paths::data(candidate);
        if candidate.exists() {
            return Ok(Source::Bif(candidate));
        }
    }
    let uai = crate::cli::paths::data(format!("uai2014/{name}.uai"));
    if uai.exists() {
        return Ok(Source::Uai(uai));
    }
    Err(CliError::Usage(format!(
        "bench infer: no network {name} (not a path, not in data/bayesian-networks or data/uai2014)"
    )))
}

/// Batch cases: forward samples of a Bayesian network observing every fourth variable; for a
/// Markov network, its UAI evidence repeated.
fn cases(source: &Source, n: usize) -> CliResult<Vec<Likelihoods>> {
    let one_hot = |k: usize, s: usize| (0..k).map(|t| if t == s { 1.0 } else { 0.0 }).collect::<Vec<f64>>();
    match source {
        Source::Bif(path) => {
            let net = bif::read(path)?;
            Ok(net
                .sample(1, n)?
                .iter()
                .enumerate()
                .map(|(c, x)| {
                    (c % 4..x.len()).step_by(4).map(|v| (v, one_hot(net.variables[v].states.len(), x[v]))).collect()
                })
                .collect())
        }
        Source::Uai(path) => {
            let evid = uai::read_evidence(&PathBuf::from(format!("{}.evid", path.display())))?;
            let cards: Vec<usize> = uai::read_model(path)?.cards;
            let case: Likelihoods = evid.iter().map(|&(v, s)| (v, one_hot(cards[v], s))).collect();
            Ok(vec![case; n])
        }
    }
}

fn peer_times(sources: &[(String, Source)]) -> CliResult<std::collections::HashMap<String, f64>> {
    let paths: Vec<String> = sources
        .iter()
        .filter_map(|(_, s)| match s {
            Source::Bif(p) => Some(p.display().to_string()),
            Source::Uai(_) => None,
        })
        .collect();
    let doc = python_peer("pyagrum_infer.py", &paths, "pyagrum")?;
    Ok(doc.as_object().into_iter().flatten().filter_map(|(k, v)| Some((k.clone(), v.as_f64()?))).collect())
}

pub fn run(a: InferBenchArgs) -> CliResult<()> {
    let sources: Vec<(String, Source)> =
        a.networks.iter().map(|n| Ok((n.clone(), locate(n)?))).collect::<CliResult<_>>()?;
    let peer = if a.peer { peer_times(&sources)? } else { Default::default() };
    let mut engines = Vec::new();
    if a.backend != Which::Gpu {
        engines.push(Engine::cpu());
    }
    if a.backend != Which::Cpu {
        match Engine::new(Backend::Gpu) {
            Ok(e) => engines.push(e),
            Err(e) if a.backend == Which::All => eprintln!("bel bench infer: no GPU measured: {e}"),
            Err(e) => return Err(e.into()),
        }
    }
    let mut rows = Vec::new();
    for (name, source) in &sources {
        let (variables, build): (usize, Box<dyn Fn() -> bel::Result<JunctionTree>>) = match source {
            Source::Bif(p) => {
                let net = bif::read(p)?;
                (net.variables.len(), Box::new(move || JunctionTree::build(&net)))
            }
            Source::Uai(p) => {
                let mn = uai::read_model(p)?;
                (mn.cards.len(), Box::new(move || mn.junction_tree()))
            }
        };
        let (jt, compile_ms) = match timed(a.reps, &build) {
            Ok(x) => x,
            Err(e) => {
                eprintln!("{name}: {e}");
                rows.push(InferRow {
                    network: name.clone(),
                    variables,
                    cliques: 0,
                    largest_clique_entries: 0,
                    compile_ms: f64::NAN,
                    propagate_ms: f64::NAN,
                    all_posteriors_ms: f64::NAN,
                    pyagrum_ms: None,
                    speedup_vs_pyagrum: None,
                    backend: String::new(),
                    batch_cases: 0,
                    batch_cases_per_second: None,
                    error: Some(e.to_string()),
                });
                continue;
            }
        };
        let (_, propagate_ms) = timed(a.reps, || jt.calibrate_states(&[]))?;
        let pyagrum_ms = match source {
            Source::Bif(p) => peer.get(&p.display().to_string()).copied(),
            Source::Uai(_) => None,
        };
        let all = compile_ms + propagate_ms;
        let n = a.batch.min(((a.batch_seconds * 1e3 / propagate_ms.max(1e-3)) as usize).max(2));
        let batch = cases(source, n)?;
        for engine in &engines {
            let start = Instant::now();
            let result = jt.calibrate_batch(engine, &batch);
            let seconds = start.elapsed().as_secs_f64();
            let (rate, error) = match result {
                Ok(_) => (Some(n as f64 / seconds), None),
                Err(e) => (None, Some(e.to_string())),
            };
            let row = InferRow {
                network: name.clone(),
                variables,
                cliques: jt.cliques().len(),
                largest_clique_entries: jt.largest_clique().entries,
                compile_ms,
                propagate_ms,
                all_posteriors_ms: all,
                pyagrum_ms,
                speedup_vs_pyagrum: pyagrum_ms.map(|p| p / all),
                backend: engine.describe(),
                batch_cases: n,
                batch_cases_per_second: rate,
                error,
            };
            say!(
                "{:<16} compile {:>9.2} ms  propagate {:>9.2} ms  all {:>9.2} ms  pyAgrum {:>9}  {:<28} batch {:>5} cases {:>10} cases/s",
                row.network,
                row.compile_ms,
                row.propagate_ms,
                row.all_posteriors_ms,
                row.pyagrum_ms.map_or("-".into(), |p| format!("{p:.2} ms")),
                row.backend,
                row.batch_cases,
                row.batch_cases_per_second.map_or_else(|| row.error.clone().unwrap_or_default(), |r| format!("{r:.1}")),
            );
            rows.push(row);
        }
    }
    let doc = serde_json::json!({
        "bench": "infer",
        "note": "all_posteriors_ms = compile + one propagation with no evidence (CPU, f64), the work pyAgrum's \
                 LazyPropagation does for every posterior; batches are forward-sampled cases observing every \
                 fourth variable (UAI problems: their evidence), end to end per call",
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_infer", &doc, &rows)
}
