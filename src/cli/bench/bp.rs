//! `bel bench bp`: one loopy-BP sweep (every directed edge's message, the `loopy_bp` kernel)
//! against the number of labels, on the Markov network correlated correspondence builds for
//! the bundled finger pair, per backend.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use bel::Engine;
use bel::geometry::read_mesh;
use bel::registration::{CorrelatedParams, register};

use super::{CliError, CliResult, Which, bench_engines, machine, median_timed, write_outputs};

#[derive(Args, Debug)]
pub struct BpBenchArgs {
    /// Labels per node (candidates, one of them "missing"), at most 64.
    #[arg(long, value_delimiter = ',', default_values_t = [4usize, 8, 16, 32, 64])]
    labels: Vec<usize>,
    /// Model sample points (nodes).
    #[arg(long, default_value_t = 150)]
    samples: usize,
    /// Backends to measure.
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// Timed sweeps per case (the median is kept), after one warm-up.
    #[arg(long, default_value_t = 10)]
    reps: usize,
    /// Folder for bench_bp.json and bench_bp.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct BpRow {
    labels: usize,
    nodes: usize,
    directed_edges: usize,
    backend: String,
    seconds_per_sweep: f64,
    message_entries_per_second: f64,
}

pub fn run(a: BpBenchArgs) -> CliResult<()> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (engines, gpu_error) = bench_engines(a.backend, &[threads])?;
    let geo = |e: bel::geometry::GeometryError| CliError::Failed(e.to_string());
    let model = read_mesh(crate::cli::paths::data("registration/meshes/finger/finger0.ply")).map_err(geo)?;
    let scan = read_mesh(crate::cli::paths::data("registration/meshes/finger/finger1.ply")).map_err(geo)?;
    let mut rows = Vec::new();
    for &labels in &a.labels {
        let params = CorrelatedParams { labels, samples: a.samples, sweeps: 1, ..CorrelatedParams::default() };
        let problem = register(&Engine::cpu(), &model, &scan, &params)?.problem;
        let zeros = vec![0f32; problem.message_len()];
        let p = problem.params();
        for (engine, _) in &engines {
            let (_, s) = median_timed(a.reps, true, || engine.loopy_bp_sweep(&problem, &zeros, 1))?;
            let row = BpRow {
                labels: p.labels as usize,
                nodes: a.samples,
                directed_edges: p.edges as usize,
                backend: engine.describe(),
                seconds_per_sweep: s,
                message_entries_per_second: f64::from(p.edges) * f64::from(p.labels) / s,
            };
            say!(
                "{:>3} labels {:>6} edges  {:<44} {:>10.6} s/sweep",
                row.labels,
                row.directed_edges,
                row.backend,
                row.seconds_per_sweep
            );
            rows.push(row);
        }
    }
    let doc = serde_json::json!({
        "bench": "bp",
        "note": "one damped min-sum sweep over every directed edge of the correlated-correspondence MRF of \
                 finger0 -> finger1 (each message entry minimises over the source's labels: work ~ edges x labels^2), \
                 end to end per call with upload and read-back on the GPU",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_bp", &doc, &rows)
}
