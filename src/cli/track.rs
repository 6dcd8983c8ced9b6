//! `bel track`, `bel sample` and `bel learn`: filtering, sampling and EM on dynamic Bayesian
//! networks (`bel_host::dbn`).
//!
//! Sequences are CSV as [`bel_host::dbn::sequences`] reads them: a header of variable names
//! (plus an optional `sequence` column that splits several sequences for `bel learn` and for a
//! batch of `bel track`), then one row per slice. One sequence is streamed: read, filtered and
//! written [`bel_host::dbn::run::CHUNK`] slices at a time, so memory stays flat however long.

use std::io::Write;
use std::path::{Path, PathBuf};

use bel::Engine;
use bel_host::dbn::boyen_koller::resolve_clusters;
use bel_host::dbn::em::{EmOptions, batch_em_with, online_em_with, random_cpts};
use bel_host::dbn::sequences::{self, SequenceReader, Slice};
use bel_host::dbn::{BkBatch, Clusters, Dbn, Method, builders, json, track_stream, track_with};
use clap::Args;
use indicatif::ProgressStyle;
use serde_json::{Value, json};

use super::chart::{write_kl_curves, write_kl_plot};
use super::engine::EngineArgs;
use super::hybrid;
use super::network_data;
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
    /// of at most 16 entries, `auto`), or pf:N[:lw] (N particles; lw: likelihood weighting,
    /// which also clamps observed hidden variables, so with only sensors observed, as `bel
    /// sample` writes, it draws the same particles as the bootstrap filter).
    /// On a hybrid DBN: exact, hybrid:K[:lag=L][:succ=M][:decompose=A+B/C+D|auto] (collapsing
    /// to K hypotheses, reductions ranked by weights smoothed over L steps, M successors per
    /// hypothesis, K per subsystem, auto: subsystems from the structure), prune:K[...], gpb2,
    /// imm or rbpf:N.
    #[arg(long, visible_alias = "algo", default_value = "bk:ff")]
    pub method: String,
    /// A particle filter's weights and resampling, and Boyen-Koller over a file of several
    /// sequences (as one batch), run on this backend; on a hybrid DBN, the particle filter's
    /// Kalman updates and, on a GPU, those of the history filters (exact, prune:K, hybrid:K,
    /// gpb2, with or without a lag), the factored filter (with or without a lag) and IMM
    /// (f32), one batch per step over every sequence.
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Particle filter seed; with --figure, the seed of the sampled sequence.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of the built-in networks' tables.
    #[arg(long, default_value_t = MODEL_SEED)]
    pub model_seed: u64,
    /// Boyen & Koller's Figure 1: exact and three BK representations on a sampled sequence.
    #[arg(long)]
    pub figure: bool,
    /// On a hybrid DBN, also write `smoothed.csv`: the exact filter's P(discrete state at t |
    /// evidence up to t + L) for this lag L.
    #[arg(long)]
    pub smooth_lag: Option<usize>,
    /// Slices sampled for --figure.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Folder for the filter's marginals and metrics.
    #[arg(long, default_value = "out/track")]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct SampleArgs {
    /// A DBN JSON file, `bat`, `water` or `rwgs`, or a network file of any format `bel infer`
    /// reads (BIF, XMLBIF, Hugin .net, UAI BAYES, bel's JSON: discrete, CLG or augmented),
    /// sampled forwards as independent cases.
    pub model: String,
    /// Time steps of each DBN sequence.
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    /// Independent cases drawn from a network file (one CSV row each).
    #[arg(long, default_value_t = 1000)]
    pub cases: usize,
    /// Share of the written cells left empty (missing completely at random), in [0, 1].
    #[arg(long, default_value_t = 0.0)]
    pub missing: f64,
    /// Seed of the first sampled sequence.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of the built-in networks' tables.
    #[arg(long, default_value_t = MODEL_SEED)]
    pub model_seed: u64,
    /// Every variable, not only the observed ones.
    #[arg(long)]
    pub all: bool,
    /// Sequences to write (seeds `seed`, `seed + 1`, ...); above 1 a `sequence` column
    /// numbers them.
    #[arg(long, default_value_t = 1)]
    pub sequences: usize,
    /// Folder for samples.csv (default: the CSV goes to standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With the model `rwgs` (the RWGS-like plant, `bel::diagnosis`): a run with injected
    /// faults instead of a draw from the model's fault priors: heater_shutdown,
    /// compressor_degradation, pressure_sensor_bias, flow_controller_and_thermocouple,
    /// nominal, nominal_with_hold, or random (one seeded scenario per sequence).
    #[arg(long)]
    pub scenario: Option<String>,
    /// The plant's bed zones with the model `rwgs` (77: 8 discrete and 176 continuous
    /// variables per slice).
    #[arg(long, default_value_t = 77)]
    pub zones: usize,
}

/// The formats `bel learn` writes a network in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NetworkFormat {
    /// BIF (bnlearn's dialect).
    Bif,
    /// bel's JSON.
    Json,
}

#[derive(Args, Debug)]
pub struct LearnArgs {
    /// The structure to learn: a DBN JSON file, `bat` / `water`, or a discrete Bayesian
    /// network file (BIF, XMLBIF, Hugin .net, UAI BAYES, bel's JSON).
    pub model: String,
    /// Training data as CSV: DBN sequences (a `sequence` column separates several), or a
    /// network's cases (a header naming any of its variables); an empty cell is missing.
    pub data: PathBuf,
    /// Folder for the learned model and metrics.json (the log-likelihood of every iteration): a
    /// DBN as learned.json, a network as learned.bif or learned.json (`--format`), with
    /// `--structure` also its graph against the given one as learned.dot, learned.svg and
    /// learned.png.
    #[arg(long)]
    pub out: PathBuf,
    /// The learned model's file format: bif (the default for a network) or json (a network, or
    /// a DBN, which is always written as bel's JSON).
    #[arg(long, value_enum)]
    pub format: Option<NetworkFormat>,
    /// A network, or a DBN with --structure: added to every CPT cell's count (0: maximum likelihood; a > 0: the
    /// posterior mean under a symmetric Dirichlet prior of a).
    #[arg(long, default_value_t = 0.0)]
    pub pseudo_count: f64,
    /// Network only: where EM starts when values are missing: given (the file's tables),
    /// uniform, or random (from --seed).
    #[arg(long, default_value = "given")]
    pub start: String,
    /// Learn the graph too (structural EM with tabu search): the network or DBN gives the
    /// variables and their states, and its own graph is the truth the learned one is measured
    /// against (metrics.json says how far the learned one is). A DBN's prior graph is learned
    /// from the sequences' first slices, its transition (intra- and inter-slice arcs) from
    /// every pair of consecutive slices.
    #[arg(long)]
    pub structure: bool,
    /// With --structure: then look for a hidden common cause (Elidan et al.'s semi-cliques):
    /// the best candidate is added to the learned network when it raises the observed data's BIC, and
    /// metrics.json says what was found. For a DBN the structure is learned over the variables
    /// DATA observes, and the candidate is a persistent hidden variable of each slice.
    #[arg(long, requires = "structure")]
    pub hidden: bool,
    /// With --structure: the score the search maximises: bic, bdeu (equivalent sample size 1)
    /// or bdeu:ESS.
    #[arg(long, default_value = "bic", requires = "structure")]
    pub score: String,
    /// With --structure: held-out data in DATA's layout; metrics.json adds its
    /// log-likelihood under the learned and the given model.
    #[arg(long, requires = "structure")]
    pub test: Option<PathBuf>,
    /// With --structure: most parents per variable.
    #[arg(long, default_value_t = 3)]
    pub max_parents: usize,
    /// With --structure: random restarts of the tabu search.
    #[arg(long, default_value_t = 20)]
    pub restarts: usize,
    /// Iterations (batch) or passes over the sequences (online).
    #[arg(long, default_value_t = 100)]
    pub iterations: usize,
    /// A DBN's batch E-step: exact (forward-backward over the interface), or Boyen-Koller
    /// smoothing on the clusters --method names (bk, bk:ff, bk:auto:N, bk:A+B,C+D), for DBNs
    /// whose exact belief state is too large; the log-likelihoods recorded are then its
    /// approximation.
    #[arg(long, default_value = "exact")]
    pub e_step: String,
    /// Stepwise online EM instead of batch EM: the tables re-estimated after every slice
    /// from fixed-lag smoothed statistics while the sequences are filtered.
    #[arg(long)]
    pub online: bool,
    /// With --online: slices after each slice its statistics are smoothed over before it is
    /// counted (0: filtered statistics).
    #[arg(long, default_value_t = 4, requires = "online")]
    pub lag: usize,
    /// Seed of the random starting CPTs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of the built-in networks' tables.
    #[arg(long, default_value_t = MODEL_SEED)]
    pub model_seed: u64,
    /// Where parameter EM's E-step on a network (not --structure; a DBN's runs on the CPU)
    /// propagates the cases that need the network's whole junction tree: on a GPU as batches
    /// through the table kernels (f32), on the CPU one by one in f64.
    #[command(flatten)]
    pub engine: EngineArgs,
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

fn read_sequences(dbn: &Dbn, path: &Path) -> CliResult<Vec<Vec<Slice>>> {
    Ok(sequences::read_sequences(dbn, path)?)
}

/// `exact`, `bk[:..]` or `pf:N[:lw]` (see [`TrackArgs::method`]), a usage error otherwise.
pub fn parse_method(dbn: &Dbn, text: &str) -> CliResult<Method> {
    Method::parse(dbn, text).map_err(|e| CliError::Usage(e.detail()))
}

pub(super) fn write(path: &Path, text: &str) -> CliResult<()> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    std::fs::write(path, text).map_err(io_error(path))
}

fn stats(kl: &[f64]) -> (f64, f64) {
    let mean = kl.iter().sum::<f64>() / kl.len().max(1) as f64;
    (mean, kl.iter().copied().fold(0.0, f64::max))
}

/// A file created before the work starts (so an unwritable `--out` fails at once), written
/// through a buffer.
pub(super) fn create(path: &Path) -> CliResult<std::io::BufWriter<std::fs::File>> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    Ok(std::io::BufWriter::new(std::fs::File::create(path).map_err(io_error(path))?))
}

/// A series kept to at most `2 * KEEP` points however long it runs: when full, neighbouring
/// points merge into their maximum (a plot of a million slices shows the peaks, not noise).
struct Decimated {
    points: Vec<(f64, f64)>,
    /// Slices per point, and the point being filled.
    width: usize,
    open: Option<(f64, f64, usize)>,
    sum: f64,
    count: usize,
    max: f64,
}

impl Decimated {
    const KEEP: usize = 2048;

    fn new() -> Self {
        Decimated { points: Vec::new(), width: 1, open: None, sum: 0.0, count: 0, max: 0.0 }
    }

    fn push(&mut self, t: usize, v: f64) {
        self.sum += v;
        self.count += 1;
        self.max = self.max.max(v);
        let (x, y, n) = self.open.unwrap_or((t as f64, v, 0));
        let open = (x, y.max(v), n + 1);
        if open.2 < self.width {
            self.open = Some(open);
            return;
        }
        self.open = None;
        self.points.push((open.0, open.1));
        if self.points.len() == 2 * Self::KEEP {
            self.points =
                self.points.chunks(2).map(|p| (p[0].0, p[0].1.max(p.get(1).map_or(p[0].1, |q| q.1)))).collect();
            self.width *= 2;
        }
    }

    fn series(&self) -> Vec<(f64, f64)> {
        self.points.iter().copied().chain(self.open.map(|(x, y, _)| (x, y))).collect()
    }
}

pub fn run_track(a: TrackArgs) -> CliResult<()> {
    super::writable_dir(&a.out)?;
    if let Some(net) = hybrid::model(&a.model)? {
        return hybrid::track(&a, &net);
    }
    let dbn = load_model(&a.model, a.model_seed)?;
    if a.smooth_lag.is_some() {
        return Err(CliError::Usage("--smooth-lag is for hybrid DBNs".into()));
    }
    if a.figure {
        return figure(&dbn, &a);
    }
    let path = a.observations.as_ref().ok_or_else(|| CliError::Usage("bel track needs an observations CSV".into()))?;
    let method = parse_method(&dbn, &a.method)?;
    let reader = SequenceReader::open(&dbn, path)?;
    let slices: Box<dyn Iterator<Item = bel::Result<Slice>>> = if reader.has_sequence_column() {
        let mut seqs = sequences::collect_sequences(reader)?;
        if seqs.len() > 1 {
            return track_batch(&a, &dbn, &seqs, path);
        }
        Box::new(seqs.remove(0).into_iter().map(Ok))
    } else {
        Box::new(reader.map(|row| row.map(|(_, slice)| slice)))
    };
    let engine = if matches!(method, Method::Pf { .. }) { a.engine.engine()? } else { Engine::cpu() };
    let posteriors_path = a.out.join("posteriors.csv");
    let mut posteriors = create(&posteriors_path)?;
    let mut kl = Decimated::new();
    let exact_method = method == Method::Exact;
    let summary = {
        let mut write_step = |t: usize, m: &[Vec<f64>], d: Option<f64>| -> bel::Result<()> {
            if t == 0 {
                writeln!(posteriors, "step,variable,state,probability").map_err(write_error(&posteriors_path))?;
            }
            for (v, p) in m.iter().enumerate() {
                let var = &dbn.variables[v];
                for (s, p) in p.iter().enumerate() {
                    writeln!(posteriors, "{t},{},{},{p}", var.name, var.states[s])
                        .map_err(write_error(&posteriors_path))?;
                }
            }
            // Exact filtering is its own reference: a KL of 0 at every slice.
            if let Some(d) = if exact_method { Some(0.0) } else { d } {
                kl.push(t, d);
            }
            Ok(())
        };
        track_stream(&dbn, slices, &method, &engine, a.seed, &mut write_step)?
    };
    posteriors.flush().map_err(io_error(&posteriors_path))?;
    if summary.steps == 0 {
        return Err(CliError::Failed(format!("{}:2: no rows after the header", path.display())));
    }
    let mut metrics = json!({
        "model": dbn.name,
        "method": a.method,
        "steps": summary.steps,
        "seconds": summary.seconds,
        "log_likelihood": summary.log_likelihood,
        "largest_clique": summary.largest_clique,
    });
    if let Method::Pf { .. } = method {
        metrics["backend"] = Value::String(engine.describe());
    }
    if exact_method {
        metrics["seconds_exact"] = json!(summary.seconds);
    } else if summary.compared {
        // The exact filter alone over the same slices, for its time (the one run beside the
        // approximation shares the cache with it).
        let again = SequenceReader::open(&dbn, path)?;
        let slices = again.map(|row| row.map(|(_, slice)| slice));
        let exact = track_stream(&dbn, slices, &Method::Exact, &engine, a.seed, |_, _, _| Ok(()))?;
        metrics["seconds_exact"] = json!(exact.seconds);
        metrics["speedup"] = json!(exact.seconds / summary.seconds.max(1e-12));
        metrics["kl_kind"] = json!(if matches!(method, Method::Pf { .. }) {
            "sum of per-variable marginal KLs"
        } else {
            "interface joint"
        });
    }
    if exact_method || summary.compared {
        metrics["mean_kl"] = json!(kl.sum / kl.count.max(1) as f64);
        metrics["max_kl"] = json!(kl.max);
        let title = format!("{}: {} vs exact filtering", dbn.name, a.method);
        write_kl_curves(&a.out.join("kl.svg"), &a.out.join("kl.png"), &title, &[(a.method.clone(), kl.series())])?;
    }
    let text = serde_json::to_string_pretty(&metrics).map_err(|e| CliError::Failed(e.to_string()))?;
    write(&a.out.join("metrics.json"), &(text + "\n"))?;
    let kl_note = metrics["mean_kl"].as_f64().map_or(String::new(), |k| format!(", mean KL from exact {k:.3e}"));
    say!(
        "{}: {} over {} steps in {:.3} s, log-likelihood {:.4}{kl_note}; wrote metrics.json, posteriors.csv{} in {}",
        dbn.name,
        a.method,
        summary.steps,
        summary.seconds,
        summary.log_likelihood,
        if metrics.get("mean_kl").is_some() { ", kl.svg, kl.png" } else { "" },
        a.out.display()
    );
    Ok(())
}

pub(super) fn write_error(path: &Path) -> impl Fn(std::io::Error) -> bel::BelError + '_ {
    move |e| bel::BelError::InvalidInput(format!("{}: {e}", path.display()))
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
        let kl = t.kl.clone().ok_or_else(|| CliError::Failed("the interface is too large for exact KL".into()))?;
        let (mean, max) = stats(&kl);
        let seconds = best_seconds(dbn, &obs, &Method::Bk(clusters.clone()))?.min(t.seconds);
        let names: Vec<Vec<&str>> = resolve_clusters(dbn, &clusters)?
            .iter()
            .map(|c| c.iter().map(|&v| dbn.variables[v].name.as_str()).collect())
            .collect();
        say!(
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
    let text = serde_json::to_string_pretty(&doc).map_err(|e| CliError::Failed(e.to_string()))?;
    write(&a.out.join("figure1.json"), &(text + "\n"))?;
    say!("exact: {exact_seconds:.4} s; wrote {}", a.out.join("figure1.png").display());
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

/// The file `bel sample --out DIR` writes in DIR.
pub const SAMPLES: &str = "samples.csv";

impl SampleArgs {
    /// Where the samples go: `--out`'s samples.csv (the folder made and checked for writing
    /// first), or standard output; with the name errors give it.
    pub fn sink(&self) -> CliResult<(PathBuf, Box<dyn Write>)> {
        match &self.out {
            Some(dir) => {
                super::writable_dir(dir)?;
                let path = dir.join(SAMPLES);
                let file = create(&path)?;
                Ok((path, Box::new(file)))
            }
            None => Ok((PathBuf::from("<stdout>"), Box::new(std::io::BufWriter::new(std::io::stdout().lock())))),
        }
    }
}

pub fn run_sample(a: SampleArgs) -> CliResult<()> {
    sample_any(&a)?;
    if let Some(dir) = &a.out {
        say!("wrote {}", dir.join(SAMPLES).display());
    }
    Ok(())
}

fn sample_any(a: &SampleArgs) -> CliResult<()> {
    if let Some(model) = network_data::network(&a.model)? {
        return network_data::sample(a, model);
    }
    network_data::check_missing(a.missing)?;
    let hybrid_net = if a.model == hybrid::PLANT { None } else { hybrid::model(&a.model)? };
    if (a.model == hybrid::PLANT || hybrid_net.is_some()) && a.missing > 0.0 {
        return Err(CliError::Usage(format!(
            "--missing blanks discrete DBN sequences and network cases, not the hybrid model {}",
            a.model
        )));
    }
    if a.model == hybrid::PLANT {
        return hybrid::sample_plant(a);
    }
    if a.scenario.is_some() {
        return Err(CliError::Usage(format!("--scenario runs the model {}, not {}", hybrid::PLANT, a.model)));
    }
    if let Some(net) = hybrid_net {
        return hybrid::sample(a, &net, |seed| Ok(net.sample(seed, a.steps)?));
    }
    let dbn = load_model(&a.model, a.model_seed)?;
    let keep: Vec<usize> = (0..dbn.variables.len()).filter(|&v| a.all || dbn.variables[v].observed).collect();
    let many = a.sequences > 1;
    let (out_name, mut out) = sample_output(a, keep.iter().map(|&v| dbn.variables[v].name.as_str()))?;
    // Drawn and written one slice at a time: memory stays flat whatever --steps says.
    let mut rows = 0u64;
    for i in 0..a.sequences {
        dbn.sample_each(a.seed + i as u64, a.steps, |x| {
            let row_index = rows;
            rows += 1;
            let mut row: Vec<&str> = keep
                .iter()
                .enumerate()
                .map(|(c, &v)| {
                    if bel::pgm::blanked(a.seed, a.missing, row_index, c) {
                        ""
                    } else {
                        dbn.variables[v].states[x[v]].as_str()
                    }
                })
                .collect();
            let id = i.to_string();
            if many {
                row.insert(0, &id);
            }
            writeln!(out, "{}", row.join(",")).map_err(write_error(&out_name))
        })?;
    }
    out.flush().map_err(io_error(&out_name))
}

/// `bel sample`'s output (`--out` or standard output) with its header written: a `sequence`
/// column when there are several, then `columns`.
pub(super) fn sample_output<'c>(
    a: &SampleArgs,
    columns: impl Iterator<Item = &'c str>,
) -> CliResult<(PathBuf, Box<dyn Write>)> {
    let (out_name, mut out) = a.sink()?;
    let mut header: Vec<&str> = if a.sequences > 1 { vec!["sequence"] } else { Vec::new() };
    header.extend(columns);
    writeln!(out, "{}", header.join(",")).map_err(io_error(&out_name))?;
    Ok((out_name, out))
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
    let engine = a.engine.engine()?;
    let mut batch = BkBatch::new(&engine, dbn, &clusters, seqs.len())?;
    // Streamed to the file slice by slice: the posteriors are several times the input's size.
    let posteriors_path = a.out.join("posteriors.csv");
    let mut posteriors = create(&posteriors_path)?;
    writeln!(posteriors, "sequence,step,variable,state,probability").map_err(write_error(&posteriors_path))?;
    let start = std::time::Instant::now();
    let mut copying = 0.0;
    let mut written: std::io::Result<()> = Ok(());
    batch.run(seqs, |t, b| {
        let copy = std::time::Instant::now();
        for (i, m) in b.marginals().iter().enumerate() {
            for (v, p) in m.iter().enumerate() {
                let var = &dbn.variables[v];
                for (s, p) in p.iter().enumerate() {
                    if written.is_ok() {
                        written = writeln!(posteriors, "{i},{t},{},{},{p}", var.name, var.states[s]);
                    }
                }
            }
        }
        copying += copy.elapsed().as_secs_f64();
    })?;
    written.map_err(write_error(&posteriors_path))?;
    posteriors.flush().map_err(io_error(&posteriors_path))?;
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
    let text = serde_json::to_string_pretty(&metrics).map_err(|e| CliError::Failed(e.to_string()))?;
    write(&a.out.join("metrics.json"), &(text + "\n"))?;
    say!(
        "{}: {} sequences x {steps} steps by {} on {} in {seconds:.3} s ({:.0} sequence-steps/s); wrote metrics.json, posteriors.csv in {}",
        dbn.name,
        seqs.len(),
        a.method,
        engine.describe(),
        metrics["sequence_steps_per_second"].as_f64().unwrap_or(0.0),
        a.out.display()
    );
    Ok(())
}

pub fn run_learn(a: LearnArgs) -> CliResult<()> {
    if let Some(model) = network_data::network(&a.model)? {
        return network_data::learn(&a, model);
    }
    if a.format == Some(NetworkFormat::Bif) {
        return Err(CliError::Usage("--format bif: a DBN is written as bel's JSON, learned.json".into()));
    }
    super::writable_dir(&a.out)?;
    let structure = load_model(&a.model, a.model_seed)?;
    let data = read_sequences(&structure, &a.data)?;
    if a.structure {
        return super::dbn_learn::run(&a, &structure, &data);
    }
    let init = random_cpts(&structure, a.seed)?;
    let clusters = match parse_method(&structure, &a.e_step)? {
        Method::Exact => Clusters::Whole,
        Method::Bk(clusters) if !a.online => clusters,
        _ => {
            return Err(CliError::Usage(format!(
                "--e-step {}: batch EM's E-step is exact or bk[:...]; online EM's is exact",
                a.e_step
            )));
        }
    };
    let opts = EmOptions { iterations: a.iterations, lag: a.lag, clusters, ..EmOptions::default() };
    // One tick per iteration (batch EM may stop early, when the bar is cleared).
    let bar = crate::cli::progress(a.iterations as u64)
        .with_style(ProgressStyle::with_template("{bar:30} {pos}/{len} iterations, {msg}").expect("a fixed template"));
    let each = |ll: f64| {
        bar.inc(1);
        bar.set_message(format!("log-likelihood {ll:.4}"));
    };
    let r =
        if a.online { online_em_with(&init, &data, &opts, each)? } else { batch_em_with(&init, &data, &opts, each)? };
    bar.finish_and_clear();
    let description = format!(
        "learned by {} EM from {} ({} sequences), {} iterations, log-likelihood {:.4}",
        if a.online { "online" } else { "batch" },
        a.data.display(),
        data.len(),
        r.log_likelihood.len() - 1,
        r.log_likelihood.last().copied().unwrap_or(f64::NAN)
    );
    let model_path = a.out.join("learned.json");
    write(&model_path, &json::write(&r.dbn, Some(&description))?)?;
    // The log-likelihood of every iteration beside the model, stdout one line.
    let metrics_path = a.out.join("metrics.json");
    let text = serde_json::to_string_pretty(&json!({
        "sequences": data.len(),
        "iterations": r.log_likelihood.len() - 1,
        "log_likelihood": r.log_likelihood,
        "model": model_path.display().to_string(),
    }))
    .map_err(|e| CliError::Failed(e.to_string()))?;
    write(&metrics_path, &(text + "\n"))?;
    say!("{description}; wrote {} and {}", model_path.display(), metrics_path.display());
    Ok(())
}
