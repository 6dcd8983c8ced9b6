//! `bel bench dbn`: Boyen-Koller throughput in sequence-steps per second, one sequence at a
//! time ([`BkFilter`]) and as batches of sequences in lockstep ([`BkBatch`]) on each backend.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use bel::dbn::{BkBatch, BkFilter, Clusters, Dbn};

use super::{CliResult, Which, bench_engines, machine, write_outputs};
use crate::cli::track::{MODEL_SEED, load_model, parse_method};

#[derive(Args, Debug)]
pub struct DbnBenchArgs {
    /// Networks: `bat`, `water` or DBN JSON files.
    #[arg(long, value_delimiter = ',', default_values_t = ["bat", "water"].map(String::from))]
    networks: Vec<String>,
    /// Boyen-Koller representations, as `bel track --method` takes them.
    #[arg(long, value_delimiter = ',', default_values_t = ["bk:ff", "bk:auto:16"].map(String::from))]
    methods: Vec<String>,
    /// Sequences per batch.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 16, 256, 4096])]
    sequences: Vec<usize>,
    /// Slices per sequence.
    #[arg(long, default_value_t = 20)]
    steps: usize,
    /// Sequences the one-at-a-time filter runs (its rate does not depend on the batch).
    #[arg(long, default_value_t = 32)]
    single_sequences: usize,
    /// Backends to measure.
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// Folder for bench_dbn.json and bench_dbn.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct DbnRow {
    network: String,
    method: String,
    clusters: usize,
    largest_clique_entries: usize,
    mode: &'static str,
    backend: String,
    sequences: usize,
    steps: usize,
    seconds: f64,
    sequence_steps_per_second: f64,
}

/// `count` sequences of `steps` slices sampled from `dbn` (seeds 1..), sensors observed.
fn sample(dbn: &Dbn, count: usize, steps: usize) -> CliResult<Vec<Vec<Vec<Option<usize>>>>> {
    (0..count).map(|i| Ok(dbn.observations(&dbn.sample(i as u64 + 1, steps)?))).collect()
}

pub fn run(a: DbnBenchArgs) -> CliResult<()> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (engines, gpu_error) = bench_engines(a.backend, &[threads])?;
    let most = a.sequences.iter().copied().max().unwrap_or(1).max(a.single_sequences);
    let mut rows = Vec::new();
    for name in &a.networks {
        let dbn = load_model(name, MODEL_SEED)?;
        let seqs = sample(&dbn, most, a.steps)?;
        for method in &a.methods {
            let bel::dbn::Method::Bk(clusters) = parse_method(&dbn, method)? else {
                return Err(super::CliError::Usage(format!("bel bench dbn measures bk methods, not {method}")));
            };
            let mut row = |mode, backend: String, sequences: usize, seconds: f64, filter: &BkFilter| {
                let r = DbnRow {
                    network: dbn.name.clone(),
                    method: method.clone(),
                    clusters: filter.clusters().len(),
                    largest_clique_entries: filter.largest_clique(),
                    mode,
                    backend,
                    sequences,
                    steps: a.steps,
                    seconds,
                    sequence_steps_per_second: (sequences * a.steps) as f64 / seconds,
                };
                say!(
                    "{:<6} {:<11} {:<7} {:<34} {:>5} sequences {:>12.0} sequence-steps/s",
                    r.network,
                    r.method,
                    r.mode,
                    r.backend,
                    r.sequences,
                    r.sequence_steps_per_second
                );
                rows.push(r);
            };
            let reference = BkFilter::new(&dbn, &clusters)?;
            let start = Instant::now();
            for seq in &seqs[..a.single_sequences] {
                let mut f = reference.clone();
                for o in seq {
                    f.step(o)?;
                }
            }
            let single = start.elapsed().as_secs_f64();
            row("single", "cpu (1 thread, f64)".into(), a.single_sequences, single, &reference);
            for (engine, _) in &engines {
                for &s in &a.sequences {
                    let seconds = time_batch(engine, &dbn, &clusters, &seqs[..s])?;
                    row("batch", engine.describe(), s, seconds, &reference);
                }
            }
        }
    }
    let doc = serde_json::json!({
        "bench": "dbn",
        "note": "Boyen-Koller filtering of sampled sequences (sensors observed); single = BkFilter one sequence \
                 after another, batch = BkBatch, every sequence's step in one table_ops batch (CPU twin f64 \
                 with sequences in parallel, GPU f32, with one upload and read-back per step), compilation not timed",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_dbn", &doc, &rows)
}

fn time_batch(
    engine: &bel::Engine,
    dbn: &Dbn,
    clusters: &Clusters,
    seqs: &[Vec<Vec<Option<usize>>>],
) -> CliResult<f64> {
    let mut batch = BkBatch::new(engine, dbn, clusters, seqs.len())?;
    let start = Instant::now();
    batch.run(seqs, |_, _| ())?;
    Ok(start.elapsed().as_secs_f64())
}
