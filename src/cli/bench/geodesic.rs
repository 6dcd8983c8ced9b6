//! `bel bench geodesic`: distance fields from 1 to 1,000 sources on the bundled meshes: along
//! the edge graph by the `geodesic` kernel per backend and by Dijkstra (f64, sources in
//! parallel), over the surface by the heat method (faer's sparse Cholesky, factorised once),
//! and with `--peer` potpourri3d's heat method on the same mesh and sources
//! (`benches/peers/potpourri3d_geodesic.py`; `pip install potpourri3d`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use rayon::prelude::*;
use serde::Serialize;

use bel::geometry::{EdgeGraph, HeatGeodesics, ply};

use super::{CliError, CliResult, Which, bench_engines, machine, python_peer, write_outputs};

#[derive(Args, Debug)]
pub struct GeodesicBenchArgs {
    /// Meshes under data/registration/meshes (or paths).
    #[arg(long, value_delimiter = ',', default_values_t = ["finger/finger0.ply", "cactus/cactus0.ply"].map(String::from))]
    meshes: Vec<String>,
    /// Source counts (evenly spaced vertex indices).
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 10, 100, 1000])]
    sources: Vec<usize>,
    /// Backends to measure.
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// Also run potpourri3d's heat method on the same mesh and sources, in this run.
    #[arg(long)]
    peer: bool,
    /// Folder for bench_geodesic.json and bench_geodesic.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct GeodesicRow {
    mesh: String,
    vertices: usize,
    method: String,
    sources: usize,
    /// One-off set-up (factorisation), not in `seconds`.
    setup_seconds: f64,
    seconds: f64,
    sources_per_second: f64,
}

fn timed<T>(f: impl FnOnce() -> CliResult<T>) -> CliResult<(T, f64)> {
    let t = Instant::now();
    let out = f()?;
    Ok((out, t.elapsed().as_secs_f64()))
}

pub fn run(a: GeodesicBenchArgs) -> CliResult<()> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (engines, gpu_error) = bench_engines(a.backend, &[threads])?;
    let geo = |e: bel_geometry::GeometryError| CliError::Failed(e.to_string());
    let mut rows = Vec::new();
    for name in &a.meshes {
        let path = if Path::new(name).exists() {
            PathBuf::from(name)
        } else {
            crate::cli::paths::data("registration/meshes").join(name)
        };
        let mesh = ply::read(&path).map_err(geo)?;
        let n = mesh.vertices.len();
        let graph = EdgeGraph::new(&mesh).map_err(geo)?;
        let (heat, heat_setup) = timed(|| HeatGeodesics::new(&mesh).map_err(geo))?;
        for &count in &a.sources {
            let sources: Vec<u32> = (0..count).map(|i| (i * n / count.max(1)) as u32).collect();
            let mut row = |method: String, setup_seconds: f64, seconds: f64| {
                say!("{name:<20} {method:<46} {count:>5} sources {:>10.1} sources/s", count as f64 / seconds);
                rows.push(GeodesicRow {
                    mesh: name.clone(),
                    vertices: n,
                    method,
                    sources: count,
                    setup_seconds,
                    seconds,
                    sources_per_second: count as f64 / seconds,
                });
            };
            for (engine, _) in &engines {
                engine.edge_geodesics(&graph, &sources[..1])?;
                let (_, s) = timed(|| Ok(engine.edge_geodesics(&graph, &sources)?))?;
                row(format!("edge sweeps, {}", engine.describe()), 0.0, s);
            }
            let (_, s) = timed(|| {
                sources.par_iter().map(|&v| graph.distances(&[v]).map(drop)).collect::<Result<Vec<_>, _>>().map_err(geo)
            })?;
            row(format!("edge Dijkstra, cpu f64 ({threads} threads)"), 0.0, s);
            let (_, s) = timed(|| heat.distances_from_each(&sources).map_err(geo))?;
            row("heat method, cpu f64 (faer)".into(), heat_setup, s);
            if a.peer {
                let list: Vec<String> = sources.iter().map(u32::to_string).collect();
                let v = python_peer(
                    "potpourri3d_geodesic.py",
                    &[path.display().to_string(), list.join(",")],
                    "potpourri3d",
                )?;
                let (b, s) =
                    (v["build_seconds"].as_f64().unwrap_or(f64::NAN), v["solve_seconds"].as_f64().unwrap_or(f64::NAN));
                row("heat method, potpourri3d".into(), b, s);
            }
        }
    }
    let doc = serde_json::json!({
        "bench": "geodesic",
        "note": "one distance field per source; edge methods give distances along mesh edges, the heat methods \
                 approximate surface geodesics; setup_seconds (factorisation) is kept out of seconds",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_geodesic", &doc, &rows)
}
