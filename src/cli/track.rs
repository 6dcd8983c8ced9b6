//! `bel track`, `bel sample` and `bel learn`: filtering, sampling and EM on dynamic Bayesian
//! networks (`bel_host::dbn`).
//!
//! Sequences are CSV: a header of variable names (any subset of a slice's variables, plus an
//! optional `sequence` column that splits several sequences for `bel learn` and for a batch
//! of `bel track`), then one row
//! per slice; a cell is a state name, or a state index when no state has that name; an empty
//! cell is a missing value.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bel::{Backend, Engine};
use bel_host::dbn::boyen_koller::resolve_clusters;
use bel_host::dbn::em::{EmOptions, batch_em, online_em, random_cpts};
use bel_host::dbn::{BkBatch, Clusters, Dbn, Method, Track, builders, json, run::MAX_KL_ENTRIES, track_with};
use clap::Args;
use serde_json::{Value, json};

use super::chart::write_kl_plot;
use super::{CliError, CliResult, io_error};

/// Seed of the CPTs of the built-in `bat` and `water` networks unless `--model-seed` says
/// otherwise, so that `bel sample bat` and `bel track bat` see the same network.
pub const MODEL_SEED: u64 = 2024;

#[derive(Args, Debug)]
pub struct TrackArgs {
    /// A DBN JSON file, or `bat` / `water` (seeded tables, see --model-seed).
    pub model: String,
    /// Observations CSV; optional with --figure, which samples its own sequence.
    pub observations: Option<PathBuf>,
    /// exact, bk[:ff|auto|auto:ENTRIES|A+B,C+D] (bk alone: one cluster per connected group
    /// of at most 16 entries, `auto`), or pf:N[:lw] (N particles; lw: likelihood weighting).
    #[arg(long, default_value = "bk:ff")]
    pub method: String,
    /// cpu, gpu or auto: where a particle filter's weights and resampling run, and where
    /// Boyen-Koller runs a file of several sequences (as one batch).
    #[arg(long)]
    pub backend: Option<Backend>,
    /// Particle filter seed; with --figure, the seed of the sampled sequence.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of the built-in networks' tables.
    #[arg(long, default_value_t = MODEL_SEED)]
    pub model_seed: u64,
    /// Boyen & Koller's Figure 1: exact and three BK representations on a sampled sequence.
    #[arg(long)]
    pub figure: bool,
    /// Slices sampled for --figure.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    #[arg(long, default_value = "out/track")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct SampleArgs {
    /// A DBN JSON file, or `bat` / `water`.
    pub model: String,
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = MODEL_SEED)]
    pub model_seed: u64,
    /// Every variable, not only the observed ones.
    #[arg(long)]
    pub all: bool,
    /// Sequences to write (seeds `seed`, `seed + 1`, ...); above 1 a `sequence` column
    /// numbers them.
    #[arg(long, default_value_t = 1)]
    pub sequences: usize,
    /// Output CSV (default: standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct LearnArgs {
    /// The structure to learn: a DBN JSON file, or `bat` / `water`.
    pub model: String,
    /// Training sequences as CSV (a `sequence` column separates several).
    pub data: PathBuf,
    /// Where the learned network is written, as DBN JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Iterations (batch) or passes over the sequences (online).
    #[arg(long, default_value_t = 100)]
    pub iterations: usize,
    /// Stepwise online EM instead of batch EM.
    #[arg(long)]
    pub online: bool,
    /// Seed of the random starting CPTs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = MODEL_SEED)]
    pub model_seed: u64,
}

/// The network a command names: a built-in or a JSON file.
pub fn load_model(name: &str, model_seed: u64) -> CliResult<Dbn> {
    match name {
        "bat" => Ok(builders::bat(model_seed)?),
        "water" => Ok(builders::water(model_seed)?),
        path if path.ends_with(".json") || Path::new(path).exists() => {
            if !Path::new(path).exists() {
                return Err(CliError::Usage(format!("{path}: no such model file")));
            }
            Ok(json::read(Path::new(path))?)
        }
        other => Err(CliError::Usage(format!("unknown model {other:?}: give a DBN .json file, bat or water"))),
    }
}

/// Sequences from CSV text (see the module's documentation), keyed by the `sequence` column
/// in order of appearance, or one sequence without it. Errors name the line.
pub fn parse_sequences(dbn: &Dbn, text: &str, source: &str) -> CliResult<Vec<Vec<Vec<Option<usize>>>>> {
    let bad = |line: usize, what: String| CliError::Usage(format!("{source}:{line}: {what}"));
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else { return Err(bad(1, "empty file, expected a header".into())) };
    let mut columns: Vec<Option<usize>> = Vec::new();
    for name in header.split(',').map(str::trim) {
        if name == "sequence" && !columns.contains(&None) {
            columns.push(None);
            continue;
        }
        let v =
            dbn.variable_index(name).ok_or_else(|| bad(1, format!("{name:?} is not a variable of {}", dbn.name)))?;
        if columns.contains(&Some(v)) {
            return Err(bad(1, format!("{name} appears twice")));
        }
        columns.push(Some(v));
    }
    let mut order: Vec<String> = Vec::new();
    let mut seqs: BTreeMap<usize, Vec<Vec<Option<usize>>>> = BTreeMap::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != columns.len() {
            return Err(bad(i + 1, format!("{} fields, the header has {}", cells.len(), columns.len())));
        }
        let mut obs = vec![None; dbn.variables.len()];
        let mut key = String::new();
        for (j, cell) in cells.iter().enumerate() {
            match columns[j] {
                None => key = cell.to_string(),
                Some(_) if cell.is_empty() => {}
                Some(v) => {
                    let states = &dbn.variables[v].states;
                    let s = states
                        .iter()
                        .position(|s| s == cell)
                        .or_else(|| cell.parse::<usize>().ok().filter(|&s| s < states.len()))
                        .ok_or_else(|| {
                            bad(i + 1, format!("{cell:?} is not a state of {} ({states:?})", dbn.variables[v].name))
                        })?;
                    obs[v] = Some(s);
                }
            }
        }
        let idx = order.iter().position(|k| *k == key).unwrap_or_else(|| {
            order.push(key.clone());
            order.len() - 1
        });
        seqs.entry(idx).or_default().push(obs);
    }
    if seqs.is_empty() {
        return Err(bad(2, "no rows after the header".into()));
    }
    Ok(seqs.into_values().collect())
}

fn read_sequences(dbn: &Dbn, path: &Path) -> CliResult<Vec<Vec<Vec<Option<usize>>>>> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    parse_sequences(dbn, &text, &path.display().to_string())
}

/// `exact`, `bk[:..]` or `pf:N[:lw]` (see [`TrackArgs::method`]).
pub fn parse_method(dbn: &Dbn, text: &str) -> CliResult<Method> {
    let bad = || CliError::Usage(format!("unknown method {text:?}: exact, bk[:ff|auto|auto:N|A+B,C+D] or pf:N[:lw]"));
    let (head, rest) = text.split_once(':').unwrap_or((text, ""));
    match head {
        "exact" if rest.is_empty() => Ok(Method::Exact),
        "bk" => {
            let clusters = match rest {
                "" | "auto" => Clusters::Auto { max_entries: 16 },
                "ff" => Clusters::FullyFactored,
                "whole" => Clusters::Whole,
                r if r.starts_with("auto:") => {
                    Clusters::Auto { max_entries: r[5..].parse().ok().filter(|&n| n > 0).ok_or_else(bad)? }
                }
                groups => Clusters::Named(
                    groups.split(',').map(|g| g.split('+').map(|s| s.trim().to_string()).collect()).collect(),
                ),
            };
            resolve_clusters(dbn, &clusters)?;
            Ok(Method::Bk(clusters))
        }
        "pf" => {
            let (n, lw) = rest.split_once(':').unwrap_or((rest, ""));
            let particles = n.parse().ok().filter(|&n| n > 0).ok_or_else(bad)?;
            match lw {
                "" => Ok(Method::Pf { particles, likelihood_weighted: false }),
                "lw" => Ok(Method::Pf { particles, likelihood_weighted: true }),
                _ => Err(bad()),
            }
        }
        _ => Err(bad()),
    }
}

fn engine(backend: Option<Backend>) -> CliResult<Engine> {
    Ok(Engine::new(match backend {
        Some(b) => b,
        None => Backend::from_env()?,
    })?)
}

fn exact_feasible(dbn: &Dbn) -> bool {
    let cards = dbn.cardinalities();
    dbn.interface().iter().try_fold(1usize, |e, &v| e.checked_mul(cards[v])).is_some_and(|e| e <= MAX_KL_ENTRIES)
}

fn write(path: &Path, text: &str) -> CliResult<()> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    std::fs::write(path, text).map_err(io_error(path))
}

fn posteriors_csv(dbn: &Dbn, t: &Track) -> String {
    let mut out = String::from("step,variable,state,probability\n");
    for (step, m) in t.marginals.iter().enumerate() {
        for (v, p) in m.iter().enumerate() {
            let var = &dbn.variables[v];
            for (s, p) in p.iter().enumerate() {
                out.push_str(&format!("{step},{},{},{p}\n", var.name, var.states[s]));
            }
        }
    }
    out
}

fn stats(kl: &[f64]) -> (f64, f64) {
    let mean = kl.iter().sum::<f64>() / kl.len().max(1) as f64;
    (mean, kl.iter().copied().fold(0.0, f64::max))
}

pub fn run_track(a: TrackArgs) -> CliResult<()> {
    let dbn = load_model(&a.model, a.model_seed)?;
    if a.figure {
        return figure(&dbn, &a);
    }
    let path = a.observations.as_ref().ok_or_else(|| CliError::Usage("bel track needs an observations CSV".into()))?;
    let mut seqs = read_sequences(&dbn, path)?;
    if seqs.len() > 1 {
        return track_batch(&a, &dbn, &seqs, path);
    }
    let obs = seqs.remove(0);
    let method = parse_method(&dbn, &a.method)?;
    let engine = if matches!(method, Method::Pf { .. }) { engine(a.backend)? } else { Engine::cpu() };
    let t = track_with(&dbn, &obs, &method, &engine, a.seed)?;
    let mut metrics = json!({
        "model": dbn.name,
        "method": a.method,
        "steps": obs.len(),
        "seconds": t.seconds,
        "log_likelihood": t.log_likelihood,
        "largest_clique": t.largest_clique,
    });
    if let Method::Pf { .. } = method {
        metrics["backend"] = Value::String(engine.describe());
    }
    let kl = if method == Method::Exact {
        metrics["seconds_exact"] = json!(t.seconds);
        Some(vec![0.0; obs.len()])
    } else if exact_feasible(&dbn) {
        let exact = track_with(&dbn, &obs, &Method::Exact, &engine, a.seed)?;
        metrics["seconds_exact"] = json!(exact.seconds);
        metrics["speedup"] = json!(exact.seconds / t.seconds.max(1e-12));
        metrics["kl_kind"] = json!(if matches!(method, Method::Pf { .. }) {
            "sum of per-variable marginal KLs"
        } else {
            "interface joint"
        });
        t.kl.clone()
    } else {
        None
    };
    if let Some(kl) = &kl {
        let (mean, max) = stats(kl);
        metrics["mean_kl"] = json!(mean);
        metrics["max_kl"] = json!(max);
        let title = format!("{}: {} vs exact filtering", dbn.name, a.method);
        write_kl_plot(&a.out.join("kl.svg"), &a.out.join("kl.png"), &title, &[(a.method.clone(), kl.clone())])?;
    }
    write(&a.out.join("posteriors.csv"), &posteriors_csv(&dbn, &t))?;
    let text = serde_json::to_string_pretty(&metrics).map_err(|e| CliError::Usage(e.to_string()))?;
    write(&a.out.join("metrics.json"), &(text.clone() + "\n"))?;
    println!("{text}");
    Ok(())
}

/// Boyen & Koller (UAI-98), Figure 1: on a sequence sampled from the network, the KL
/// divergence of three factored representations from the exact belief, slice by slice.
fn figure(dbn: &Dbn, a: &TrackArgs) -> CliResult<()> {
    let obs = dbn.observations(&dbn.sample(a.seed, a.steps)?);
    if obs.is_empty() {
        return Err(CliError::Usage("--figure needs --steps of at least 1".into()));
    }
    let engine = Engine::cpu();
    let exact = track_with(dbn, &obs, &Method::Exact, &engine, a.seed)?;
    let exact_seconds = best_seconds(dbn, &obs, &Method::Exact)?.min(exact.seconds);
    let reps = [
        ("fully factored", Clusters::FullyFactored),
        ("auto clusters (<= 16 entries)", Clusters::Auto { max_entries: 16 }),
        ("auto clusters (<= 64 entries)", Clusters::Auto { max_entries: 64 }),
    ];
    let mut curves = Vec::new();
    let mut rows = Vec::new();
    for (label, clusters) in reps {
        let t = track_with(dbn, &obs, &Method::Bk(clusters.clone()), &engine, a.seed)?;
        let kl = t.kl.clone().ok_or_else(|| CliError::Usage("the interface is too large for exact KL".into()))?;
        let (mean, max) = stats(&kl);
        let seconds = best_seconds(dbn, &obs, &Method::Bk(clusters.clone()))?.min(t.seconds);
        let names: Vec<Vec<&str>> = resolve_clusters(dbn, &clusters)?
            .iter()
            .map(|c| c.iter().map(|&v| dbn.variables[v].name.as_str()).collect())
            .collect();
        println!(
            "{label}: mean KL {mean:.5}, max KL {max:.5}, {:.4} s ({:.1}x faster than exact), largest clique {}",
            seconds,
            exact_seconds / seconds.max(1e-12),
            t.largest_clique
        );
        rows.push(json!({
            "representation": label,
            "clusters": names,
            "mean_kl": mean,
            "max_kl": max,
            "seconds": seconds,
            "speedup": exact_seconds / seconds.max(1e-12),
            "largest_clique": t.largest_clique,
            "log_likelihood": t.log_likelihood,
        }));
        curves.push((format!("{label}: mean {mean:.5}, max {max:.4}"), kl));
    }
    let doc = json!({
        "model": dbn.name,
        "steps": obs.len(),
        "seed": a.seed,
        "seconds_exact": exact_seconds,
        "largest_clique_exact": exact.largest_clique,
        "log_likelihood_exact": exact.log_likelihood,
        "representations": rows,
    });
    let title = format!("{}: Boyen-Koller vs exact filtering, {} slices", dbn.name, obs.len());
    write_kl_plot(&a.out.join("figure1.svg"), &a.out.join("figure1.png"), &title, &curves)?;
    let text = serde_json::to_string_pretty(&doc).map_err(|e| CliError::Usage(e.to_string()))?;
    write(&a.out.join("figure1.json"), &(text + "\n"))?;
    println!("exact: {exact_seconds:.4} s; wrote {}", a.out.join("figure1.png").display());
    Ok(())
}

/// The fastest of three more runs of the filter alone (the machine may be shared): the
/// figure's speed-ups compare the filters, not the neighbours' load.
fn best_seconds(dbn: &Dbn, obs: &[Vec<Option<usize>>], method: &Method) -> CliResult<f64> {
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        // As `Track::seconds`: compilation and steps, the reading of each step's marginals
        // (which the step computes) left out.
        let t = track_with(dbn, obs, method, &Engine::cpu(), 0)?;
        best = best.min(t.seconds);
    }
    Ok(best)
}

pub fn run_sample(a: SampleArgs) -> CliResult<()> {
    let dbn = load_model(&a.model, a.model_seed)?;
    let keep: Vec<usize> = (0..dbn.variables.len()).filter(|&v| a.all || dbn.variables[v].observed).collect();
    let many = a.sequences > 1;
    let mut header: Vec<&str> = if many { vec!["sequence"] } else { Vec::new() };
    header.extend(keep.iter().map(|&v| dbn.variables[v].name.as_str()));
    let mut out = header.join(",");
    out.push('\n');
    for i in 0..a.sequences {
        for x in &dbn.sample(a.seed + i as u64, a.steps)? {
            let mut row: Vec<&str> = keep.iter().map(|&v| dbn.variables[v].states[x[v]].as_str()).collect();
            let id = i.to_string();
            if many {
                row.insert(0, &id);
            }
            out.push_str(&row.join(","));
            out.push('\n');
        }
    }
    match &a.out {
        Some(path) => write(path, &out),
        None => {
            print!("{out}");
            Ok(())
        }
    }
}

/// Many sequences at once: Boyen-Koller on a [`BkBatch`] on the chosen backend.
fn track_batch(a: &TrackArgs, dbn: &Dbn, seqs: &[Vec<Vec<Option<usize>>>], path: &Path) -> CliResult<()> {
    let Method::Bk(clusters) = parse_method(dbn, &a.method)? else {
        return Err(CliError::Usage(format!(
            "{}: {} sequences are tracked together by Boyen-Koller only: use --method bk[:..]",
            path.display(),
            seqs.len()
        )));
    };
    let engine = engine(a.backend)?;
    let mut batch = BkBatch::new(&engine, dbn, &clusters, seqs.len())?;
    let mut posteriors = String::from("sequence,step,variable,state,probability\n");
    let start = std::time::Instant::now();
    let mut copying = 0.0;
    batch.run(seqs, |t, b| {
        let copy = std::time::Instant::now();
        for (i, m) in b.marginals().iter().enumerate() {
            for (v, p) in m.iter().enumerate() {
                let var = &dbn.variables[v];
                for (s, p) in p.iter().enumerate() {
                    posteriors.push_str(&format!("{i},{t},{},{},{p}\n", var.name, var.states[s]));
                }
            }
        }
        copying += copy.elapsed().as_secs_f64();
    })?;
    let seconds = start.elapsed().as_secs_f64() - copying;
    let steps = seqs.first().map_or(0, Vec::len);
    let metrics = json!({
        "model": dbn.name,
        "method": a.method,
        "backend": engine.describe(),
        "sequences": seqs.len(),
        "steps": steps,
        "seconds": seconds,
        "sequence_steps_per_second": (seqs.len() * steps) as f64 / seconds.max(1e-12),
        "log_likelihood": batch.log_likelihood(),
        "note": "a batch reports no KL divergence: run one sequence to compare it with exact filtering",
    });
    write(&a.out.join("posteriors.csv"), &posteriors)?;
    let text = serde_json::to_string_pretty(&metrics).map_err(|e| CliError::Usage(e.to_string()))?;
    write(&a.out.join("metrics.json"), &(text.clone() + "\n"))?;
    println!("{text}");
    Ok(())
}

pub fn run_learn(a: LearnArgs) -> CliResult<()> {
    let structure = load_model(&a.model, a.model_seed)?;
    let data = read_sequences(&structure, &a.data)?;
    let init = random_cpts(&structure, a.seed)?;
    let opts = EmOptions { iterations: a.iterations, ..EmOptions::default() };
    let r = if a.online { online_em(&init, &data, &opts)? } else { batch_em(&init, &data, &opts)? };
    let description = format!(
        "learned by {} EM from {} ({} sequences), {} iterations, log-likelihood {:.4}",
        if a.online { "online" } else { "batch" },
        a.data.display(),
        data.len(),
        r.log_likelihood.len() - 1,
        r.log_likelihood.last().copied().unwrap_or(f64::NAN)
    );
    write(&a.out, &json::write(&r.dbn, Some(&description))?)?;
    let text = serde_json::to_string_pretty(&json!({
        "sequences": data.len(),
        "iterations": r.log_likelihood.len() - 1,
        "log_likelihood": r.log_likelihood,
        "out": a.out.display().to_string(),
    }))
    .map_err(|e| CliError::Usage(e.to_string()))?;
    println!("{text}");
    Ok(())
}
